//! Exact nearest neighbours for the fit measures, fast where the queries lie on the
//! target's surfaces (the usual case after a registration).
//!
//! The target's points are bucketed into cubes of side `s`, each holding every point
//! within `s / 2` of its cube (so each point is in eight buckets, copied in bucket order).
//! A query scans the bucket of its cube; when the nearest point found is closer than the
//! nearest face of the widened cube, no point outside the bucket can be closer, and that
//! is the answer. Otherwise (a query far from the target, or an empty or crowded bucket)
//! the KD-tree answers, bounded by what the bucket found. Either way the result is the
//! one the tree alone gives (the same squared distance, computed the same way).

use crate::voxelmap::Buckets;
use nalgebra::Vector3;
use storey_cloud::{KdTree, NearestNeighbors, Neighbor, Point, floor_i64};

/// Buckets larger than this go to the tree (its search is faster than a long scan).
const MAX_SCAN: usize = 96;
/// Bucket side in median point spacings: about twenty points in a bucket on a surface,
/// and a certain answer for queries up to 1.25 spacings from it.
const SIDE_IN_SPACINGS: f64 = 2.5;
/// Points whose spacing the bucket side is taken from.
const SPACING_SAMPLE: usize = 512;

/// A KD-tree with a bucket grid in front of it.
#[derive(Clone, Debug)]
pub(crate) struct FitIndex {
    tree: KdTree,
    grid: Option<Grid>,
}

#[derive(Clone, Debug)]
struct Grid {
    buckets: Buckets,
    /// Cube side (m); a bucket holds the points within half of it of its cube.
    side: f64,
    /// The bucketed points' coordinates, bucket by bucket.
    xyz: [Vec<f32>; 3],
}

fn finite(p: &Point) -> bool {
    p.iter().all(|v| v.is_finite())
}

/// The median distance from a sample of `points` to their nearest other point (`None`
/// when it is zero or undefined: duplicates, a single point).
fn median_spacing(points: &[Point], tree: &KdTree) -> Option<f64> {
    let step = (points.len() / SPACING_SAMPLE).max(1);
    let mut out = Vec::with_capacity(2);
    let mut d: Vec<f32> = points
        .iter()
        .step_by(step)
        .filter(|p| finite(p))
        .filter_map(|p| {
            tree.knn(p, 2, &mut out);
            out.get(1).map(|n| n.sq_dist)
        })
        .collect();
    if d.is_empty() {
        return None;
    }
    let mid = d.len() / 2;
    let (_, m, _) = d.select_nth_unstable_by(mid, f32::total_cmp);
    let m = (*m as f64).sqrt();
    (m.is_finite() && m > 0.0).then_some(m)
}

impl FitIndex {
    /// Indexes `points` (non-finite ones are left out), whose tree is `tree`.
    pub fn new(points: &[Point], tree: KdTree) -> Self {
        let grid = median_spacing(points, &tree).map(|spacing| Grid::new(points, spacing * SIDE_IN_SPACINGS));
        FitIndex { tree, grid }
    }
}

impl Grid {
    fn new(points: &[Point], side: f64) -> Self {
        let inv = 1.0 / side;
        // A hair wider than the half side, so rounding can only add points to a bucket
        // (harmless), never leave one out.
        let wide = 0.5 * side * (1.0 + 1e-6);
        let mut pairs = Vec::with_capacity(points.len() * 8);
        for (i, p) in points.iter().enumerate().filter(|(_, p)| finite(p)) {
            let lo = p.map(|v| floor_i64((v as f64 - wide) * inv));
            let hi = p.map(|v| floor_i64((v as f64 + wide) * inv));
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        pairs.push(([x, y, z], i as u32));
                    }
                }
            }
        }
        let buckets = Buckets::new(side, pairs.iter().copied(), pairs.len(), points.len() * 2);
        let mut xyz =
            [Vec::with_capacity(pairs.len()), Vec::with_capacity(pairs.len()), Vec::with_capacity(pairs.len())];
        for &i in &buckets.items {
            let p = points[i as usize];
            for a in 0..3 {
                xyz[a].push(p[a]);
            }
        }
        Grid { buckets, side, xyz }
    }

    /// The nearest point in the query's bucket and whether it is certainly the nearest
    /// of all; `None` when the bucket is empty or too crowded to scan.
    fn nearest(&self, q: &Point) -> Option<(Neighbor, bool)> {
        let v = Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64);
        let c = self.buckets.coord(&v);
        let range = self.buckets.range(c);
        if range.is_empty() || range.len() > MAX_SCAN {
            return None;
        }
        let (xs, ys, zs) = (&self.xyz[0][range.clone()], &self.xyz[1][range.clone()], &self.xyz[2][range.clone()]);
        let (mut best, mut at) = (f32::INFINITY, 0);
        for j in 0..xs.len() {
            let (dx, dy, dz) = (xs[j] - q[0], ys[j] - q[1], zs[j] - q[2]);
            let d = dx * dx + dy * dy + dz * dz;
            if d < best {
                (best, at) = (d, j);
            }
        }
        // Distance from the query to the widened cube's nearest face, less a rounding
        // allowance (f32 coordinates).
        let mut room = f64::INFINITY;
        for a in 0..3 {
            let lo = (c[a] as f64 - 0.5) * self.side;
            let hi = lo + 2.0 * self.side;
            room = room.min(v[a] - lo).min(hi - v[a]);
        }
        let room = room - 1e-5 * (1.0 + v.abs().max());
        let sure = room > 0.0 && (best as f64) < room * room;
        Some((Neighbor { index: self.buckets.items[range.start + at], sq_dist: best }, sure))
    }
}

impl NearestNeighbors for FitIndex {
    fn nearest(&self, query: &Point, max_sq_dist: f32) -> Option<Neighbor> {
        let found = if finite(query) { self.grid.as_ref().and_then(|g| g.nearest(query)) } else { None };
        match found {
            Some((n, true)) => (n.sq_dist < max_sq_dist).then_some(n),
            Some((n, false)) if n.sq_dist < max_sq_dist => self.tree.nearest(query, n.sq_dist).or(Some(n)),
            _ => self.tree.nearest(query, max_sq_dist),
        }
    }

    fn knn(&self, query: &Point, k: usize, out: &mut Vec<Neighbor>) {
        self.tree.knn(query, k, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use storey_cloud::BruteForce;

    fn lcg(seed: &mut u64) -> f32 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 40) as f32 / (1u64 << 24) as f32) - 0.5
    }

    /// Points on three walls of a room and a floor, 0.25 m apart, with noise.
    fn room(seed: &mut u64) -> Vec<Point> {
        let mut pts = Vec::new();
        for i in 0..40 {
            for j in 0..12 {
                let (u, v) = (i as f32 * 0.25, j as f32 * 0.25);
                pts.push([u, 0.02 * lcg(seed), v]);
                pts.push([0.02 * lcg(seed), u, v]);
                pts.push([u, u * 0.3 + v, 0.02 * lcg(seed)]);
            }
        }
        pts
    }

    #[test]
    fn answers_as_the_tree_does_near_and_far() {
        let mut seed = 7;
        let pts = room(&mut seed);
        let index = FitIndex::new(&pts, KdTree::build(&pts));
        assert!(index.grid.is_some());
        let brute = BruteForce(&pts);
        let mut sure = 0;
        for n in 0..4000 {
            // Near the surfaces (most certified) and far away (the tree's).
            let scale = if n % 4 == 0 { 40.0 } else { 0.6 };
            let base = pts[(n * 37) % pts.len()];
            let q =
                [base[0] + scale * lcg(&mut seed), base[1] + scale * lcg(&mut seed), base[2] + scale * lcg(&mut seed)];
            sure += index.grid.as_ref().and_then(|g| g.nearest(&q)).is_some_and(|(_, s)| s) as usize;
            for max in [f32::INFINITY, 0.04] {
                let got = index.nearest(&q, max).map(|n| n.sq_dist);
                let want = brute.nearest(&q, max).map(|n| n.sq_dist);
                assert_eq!(got, want, "query {q:?} max {max}");
            }
        }
        // The near queries are what the grid is for: most must be answered by it.
        assert!(sure > 2000, "{sure} of 3000 near queries answered by the grid");
    }

    #[test]
    fn degenerate_clouds_fall_back_to_the_tree() {
        for pts in [
            vec![],
            vec![[1.0, 2.0, 3.0]],
            vec![[1.0, 1.0, 1.0]; 5],
            vec![[f32::NAN, 0.0, 0.0], [0.0; 3], [0.1, 0.0, 0.0]],
        ] {
            let index = FitIndex::new(&pts, KdTree::build(&pts));
            for q in [[0.0, 0.0, 0.0], [1.0, 1.0, 1.2], [f32::NAN, 0.0, 0.0]] {
                let want = BruteForce(&pts).nearest(&q, f32::INFINITY).map(|n| n.sq_dist);
                let got = index.nearest(&q, f32::INFINITY).map(|n| n.sq_dist);
                assert_eq!(got, want, "{pts:?} {q:?}");
            }
        }
    }
}
