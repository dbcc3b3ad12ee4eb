//! A 3D KD-tree for nearest, k-nearest and radius queries, and the
//! [`NearestNeighbors`] trait that registration searches through.
//!
//! Median splits on the axis of largest extent down to leaves of [`LEAF_SIZE`] points;
//! the points are copied in leaf order so a leaf is one contiguous run in memory. Queries
//! prune with the incremental distance to the cell (as nanoflann does) and never
//! allocate: results go into a caller's reusable `Vec`. The top of the tree is built in
//! parallel.

use crate::cloud::Point;
use rayon::prelude::*;

/// Most points in a leaf.
pub const LEAF_SIZE: usize = 16;
/// Subtrees at least this large are built on two threads.
const PAR_BUILD_MIN: usize = 2_048;
/// Marks a leaf in `Node::axis`.
const LEAF: u32 = 3;

/// One query result: the point's index in the cloud the tree was built from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Neighbor {
    /// Index into the original points.
    pub index: u32,
    /// Squared Euclidean distance to the query (m²).
    pub sq_dist: f32,
}

/// Nearest-neighbour search over a fixed set of points.
pub trait NearestNeighbors: Sync {
    /// The nearest point strictly closer than `sqrt(max_sq_dist)`.
    fn nearest(&self, query: &Point, max_sq_dist: f32) -> Option<Neighbor>;
    /// The `k` nearest points, closest first, into `out` (cleared first; fewer when the
    /// set is smaller).
    fn knn(&self, query: &Point, k: usize, out: &mut Vec<Neighbor>);
}

#[derive(Clone, Copy, Debug)]
struct Node {
    /// 0..3 for an inner node's split axis, [`LEAF`] for a leaf.
    axis: u32,
    /// Split coordinate (inner nodes).
    split: f32,
    /// Inner: index of the right child (the left child follows the node). Leaf: start.
    a: u32,
    /// Leaf: end (exclusive).
    b: u32,
}

/// A KD-tree over a copy of the points.
#[derive(Clone, Debug)]
pub struct KdTree {
    nodes: Vec<Node>,
    /// Coordinates in leaf order, one array per axis, so a leaf's distances vectorize.
    xyz: [Vec<f32>; 3],
    indices: Vec<u32>,
}

fn sq_dist(a: &Point, b: &Point) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

/// Builds the subtree of `perm` (indices into `points`; `base` is its offset in the whole
/// permutation) into `nodes`, child links relative to the start of `nodes`.
fn build_into(points: &[Point], perm: &mut [u32], base: usize, nodes: &mut Vec<Node>) {
    let n = perm.len();
    if n <= LEAF_SIZE {
        nodes.push(Node { axis: LEAF, split: 0.0, a: base as u32, b: (base + n) as u32 });
        return;
    }
    let (axis, mid) = split(points, perm);
    let split_value = points[perm[mid] as usize][axis];
    let me = nodes.len();
    nodes.push(Node { axis: axis as u32, split: split_value, a: 0, b: 0 });
    let (left, right) = perm.split_at_mut(mid);
    build_into(points, left, base, nodes);
    nodes[me].a = nodes.len() as u32;
    build_into(points, right, base + mid, nodes);
}

/// The parallel top of the build: subtrees are built separately and concatenated.
fn build_par(points: &[Point], perm: &mut [u32], base: usize) -> Vec<Node> {
    let n = perm.len();
    let mut nodes = Vec::new();
    if n < PAR_BUILD_MIN {
        build_into(points, perm, base, &mut nodes);
        return nodes;
    }
    let (axis, mid) = split(points, perm);
    let split_value = points[perm[mid] as usize][axis];
    let (left, right) = perm.split_at_mut(mid);
    let (l, r) = rayon::join(|| build_par(points, left, base), || build_par(points, right, base + mid));
    let right_at = 1 + l.len();
    nodes.reserve(right_at + r.len());
    nodes.push(Node { axis: axis as u32, split: split_value, a: right_at as u32, b: 0 });
    for (sub, offset) in [(l, 1), (r, right_at as u32)] {
        nodes.extend(sub.into_iter().map(|mut nd| {
            if nd.axis != LEAF {
                nd.a += offset;
            }
            nd
        }));
    }
    nodes
}

/// Chooses the split axis (largest extent) and partitions `perm` around its median.
fn split(points: &[Point], perm: &mut [u32]) -> (usize, usize) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for &i in perm.iter() {
        let p = &points[i as usize];
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    let axis = if ext[0] >= ext[1] && ext[0] >= ext[2] {
        0
    } else if ext[1] >= ext[2] {
        1
    } else {
        2
    };
    let mid = perm.len() / 2;
    perm.select_nth_unstable_by(mid, |&i, &j| points[i as usize][axis].total_cmp(&points[j as usize][axis]));
    (axis, mid)
}

/// What a search collects: it offers every point closer than `worst()`.
trait Collector {
    fn worst(&self) -> f32;
    fn offer(&mut self, index: u32, sq_dist: f32);
}

/// The k best so far, closest first, in the caller's buffer.
struct KBest<'a> {
    k: usize,
    worst: f32,
    out: &'a mut Vec<Neighbor>,
}

impl Collector for KBest<'_> {
    #[inline]
    fn worst(&self) -> f32 {
        self.worst
    }

    #[inline]
    fn offer(&mut self, index: u32, sq_dist: f32) {
        let out = &mut *self.out;
        let mut i = if out.len() < self.k {
            out.push(Neighbor { index, sq_dist });
            out.len() - 1
        } else {
            self.k - 1
        };
        while i > 0 && out[i - 1].sq_dist > sq_dist {
            out[i] = out[i - 1];
            i -= 1;
        }
        out[i] = Neighbor { index, sq_dist };
        if out.len() == self.k {
            self.worst = out[self.k - 1].sq_dist;
        }
    }
}

/// The single nearest point.
struct Best {
    worst: f32,
    index: u32,
}

impl Collector for Best {
    #[inline]
    fn worst(&self) -> f32 {
        self.worst
    }

    #[inline]
    fn offer(&mut self, index: u32, sq_dist: f32) {
        (self.worst, self.index) = (sq_dist, index);
    }
}

/// Every point within a radius (`worst` is the next float above r², so `d < worst`
/// means `d <= r²`).
struct Within<'a> {
    worst: f32,
    out: &'a mut Vec<Neighbor>,
}

impl Collector for Within<'_> {
    #[inline]
    fn worst(&self) -> f32 {
        self.worst
    }

    #[inline]
    fn offer(&mut self, index: u32, sq_dist: f32) {
        self.out.push(Neighbor { index, sq_dist });
    }
}

impl KdTree {
    /// Builds a tree over the finite `points` (copied); non-finite points are left out,
    /// so they are never found.
    pub fn build(points: &[Point]) -> KdTree {
        let finite = |p: &Point| p.iter().all(|c| c.is_finite());
        let mut perm: Vec<u32> = (0..points.len() as u32).filter(|&i| finite(&points[i as usize])).collect();
        let nodes = if perm.is_empty() { Vec::new() } else { build_par(points, &mut perm, 0) };
        let axis = |a: usize| -> Vec<f32> {
            if perm.len() >= PAR_BUILD_MIN {
                perm.par_iter().map(|&i| points[i as usize][a]).collect()
            } else {
                perm.iter().map(|&i| points[i as usize][a]).collect()
            }
        };
        let xyz = [axis(0), axis(1), axis(2)];
        KdTree { nodes, xyz, indices: perm }
    }

    /// Number of (finite) points in the tree.
    pub fn len(&self) -> usize {
        self.indices.len()
    }

    /// True when built over no points.
    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }

    /// The indices of the (finite) points in leaf order: neighbouring entries are
    /// neighbours in space.
    pub fn leaf_order(&self) -> &[u32] {
        &self.indices
    }

    /// All points within `radius` metres of `query`, closest first, into `out`.
    pub fn radius(&self, query: &Point, radius: f32, out: &mut Vec<Neighbor>) {
        out.clear();
        let r2 = radius * radius;
        if !self.nodes.is_empty() && r2 >= 0.0 {
            let worst = if r2.is_finite() { f32::from_bits(r2.to_bits() + 1) } else { r2 };
            self.search(0, query, &mut Within { worst, out }, [0.0; 3], 0.0);
        }
        out.sort_unstable_by(|a, b| a.sq_dist.total_cmp(&b.sq_dist).then(a.index.cmp(&b.index)));
    }

    /// Depth-first search with nanoflann's incremental cell distance `rd` (squared
    /// distance from the query to the cell, from the per-axis offsets `off`).
    fn search<C: Collector>(&self, at: usize, q: &Point, c: &mut C, mut off: [f32; 3], rd: f32) {
        let nd = self.nodes[at];
        if nd.axis == LEAF {
            let (lo, hi) = (nd.a as usize, nd.b as usize);
            let (xs, ys, zs) = (&self.xyz[0][lo..hi], &self.xyz[1][lo..hi], &self.xyz[2][lo..hi]);
            let mut d = [0f32; LEAF_SIZE];
            let d = &mut d[..xs.len()];
            for j in 0..d.len() {
                let (dx, dy, dz) = (xs[j] - q[0], ys[j] - q[1], zs[j] - q[2]);
                d[j] = dx * dx + dy * dy + dz * dz;
            }
            for (j, &dj) in d.iter().enumerate() {
                if dj < c.worst() {
                    c.offer(self.indices[lo + j], dj);
                }
            }
            return;
        }
        let ax = nd.axis as usize;
        let diff = q[ax] - nd.split;
        let (near, far) = if diff < 0.0 { (at + 1, nd.a as usize) } else { (nd.a as usize, at + 1) };
        self.search(near, q, c, off, rd);
        let rd_far = rd - off[ax] * off[ax] + diff * diff;
        if rd_far < c.worst() {
            off[ax] = diff;
            self.search(far, q, c, off, rd_far);
        }
    }
}

impl NearestNeighbors for KdTree {
    fn nearest(&self, query: &Point, max_sq_dist: f32) -> Option<Neighbor> {
        if self.nodes.is_empty() {
            return None;
        }
        let mut best = Best { worst: max_sq_dist, index: u32::MAX };
        self.search(0, query, &mut best, [0.0; 3], 0.0);
        (best.index != u32::MAX).then_some(Neighbor { index: best.index, sq_dist: best.worst })
    }

    fn knn(&self, query: &Point, k: usize, out: &mut Vec<Neighbor>) {
        out.clear();
        if k == 0 || self.nodes.is_empty() {
            return;
        }
        self.search(0, query, &mut KBest { k, worst: f32::INFINITY, out }, [0.0; 3], 0.0);
    }
}

/// Exhaustive search: the oracle the tree is tested against.
#[derive(Clone, Copy, Debug)]
pub struct BruteForce<'a>(pub &'a [Point]);

impl NearestNeighbors for BruteForce<'_> {
    fn nearest(&self, query: &Point, max_sq_dist: f32) -> Option<Neighbor> {
        let mut best: Option<Neighbor> = None;
        for (i, p) in self.0.iter().enumerate() {
            let d = sq_dist(query, p);
            if d < best.map_or(max_sq_dist, |b| b.sq_dist) {
                best = Some(Neighbor { index: i as u32, sq_dist: d });
            }
        }
        best
    }

    fn knn(&self, query: &Point, k: usize, out: &mut Vec<Neighbor>) {
        out.clear();
        out.extend(self.0.iter().enumerate().map(|(i, p)| Neighbor { index: i as u32, sq_dist: sq_dist(query, p) }));
        out.retain(|n| !n.sq_dist.is_nan());
        out.sort_by(|a, b| a.sq_dist.total_cmp(&b.sq_dist).then(a.index.cmp(&b.index)));
        out.truncate(k);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn cloud(n: usize, seed: u64) -> Vec<Point> {
        let mut s = seed;
        let mut r = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32 * 10.0 - 5.0
        };
        (0..n).map(|_| [r(), r(), r() * 0.2]).collect()
    }

    #[test]
    fn knn_matches_brute_force() {
        for n in [1, 5, 13, 200, 20_000] {
            let pts = cloud(n, n as u64);
            let tree = KdTree::build(&pts);
            let brute = BruteForce(&pts);
            let (mut a, mut b) = (Vec::new(), Vec::new());
            for q in cloud(200, 99) {
                for k in [1, 7, 20] {
                    tree.knn(&q, k, &mut a);
                    brute.knn(&q, k, &mut b);
                    let da: Vec<f32> = a.iter().map(|x| x.sq_dist).collect();
                    let db: Vec<f32> = b.iter().map(|x| x.sq_dist).collect();
                    assert_eq!(da, db, "n={n} k={k}");
                    for x in &a {
                        assert_eq!(sq_dist(&q, &pts[x.index as usize]), x.sq_dist);
                    }
                }
                let (na, nb) = (tree.nearest(&q, 0.5), brute.nearest(&q, 0.5));
                assert_eq!(na.map(|x| x.sq_dist), nb.map(|x| x.sq_dist));
                tree.radius(&q, 0.8, &mut a);
                let mut inside: Vec<f32> = pts.iter().map(|p| sq_dist(&q, p)).filter(|&d| d <= 0.64).collect();
                inside.sort_by(f32::total_cmp);
                assert_eq!(a.iter().map(|x| x.sq_dist).collect::<Vec<_>>(), inside);
            }
        }
    }

    #[test]
    fn empty_and_nan_are_harmless() {
        let tree = KdTree::build(&[]);
        let mut out = vec![Neighbor { index: 0, sq_dist: 0.0 }];
        tree.knn(&[0.0; 3], 3, &mut out);
        assert!(out.is_empty());
        assert!(tree.nearest(&[0.0; 3], f32::INFINITY).is_none());
        let mut pts = cloud(100, 3);
        pts[10] = [f32::NAN; 3];
        let tree = KdTree::build(&pts);
        tree.knn(&[0.0; 3], 100, &mut out);
        assert_eq!(out.len(), 99);
        assert!(out.iter().all(|n| n.index != 10));
    }

    #[test]
    fn parallel_build_equals_serial_queries() {
        let pts = cloud(50_000, 7);
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let t1 = one.install(|| KdTree::build(&pts));
        let t2 = KdTree::build(&pts);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for q in cloud(100, 5) {
            t1.knn(&q, 10, &mut a);
            t2.knn(&q, 10, &mut b);
            assert_eq!(a, b);
        }
    }

    proptest! {
        #[test]
        fn nearest_is_exact(pts in proptest::collection::vec(proptest::array::uniform3(-100f32..100.0), 1..300),
                            q in proptest::array::uniform3(-120f32..120.0)) {
            let tree = KdTree::build(&pts);
            let got = tree.nearest(&q, f32::INFINITY).unwrap();
            let want = BruteForce(&pts).nearest(&q, f32::INFINITY).unwrap();
            prop_assert_eq!(got.sq_dist, want.sq_dist);
        }
    }
}
