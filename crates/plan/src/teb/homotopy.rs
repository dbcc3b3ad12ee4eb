//! Bands in distinctive topologies (Rösmann et al. 2017, "Integrated online trajectory
//! planning and optimization in distinctive topologies"), kept small: the band along the
//! route is joined by one band passing left and one passing right of the first obstacle
//! that blocks the route, so the optimiser is never left pushing a band against an
//! obstacle straight ahead whose pushes cancel. teb's planner explores a graph of such
//! keypoints and tells the classes apart by H-signatures; here the classes are the side
//! each band passes the blocking obstacle on.

use super::band::Pose;
use super::planner::DynamicObstacle;
use super::points::PointGrid;

/// Which way a candidate band passes the blocking obstacle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Side {
    /// Along the route.
    Route,
    /// Left of the obstacle (seen along the route).
    Left,
    /// Right of it.
    Right,
}

/// Points linked into one obstacle when this close (m): a person's legs, a box's sides,
/// not the wall a metre away.
const LINK_M: f64 = 0.2;
/// Route samples checked for blocking (m).
const SAMPLE_M: f64 = 0.1;
/// The detour reaches its full offset this far either side of the obstacle (m) ...
const PLATEAU_M: f64 = 0.5;
/// ... and blends back into the route over this much more (m).
const BLEND_M: f64 = 1.5;
/// Detours offset more than this from the route are not tried (m).
const MAX_OFFSET_M: f64 = 2.0;

/// Where the route (`start` then `local`) is first blocked, and the two detours round
/// what blocks it: `clear_m` is the half-width kept free (half the footprint plus the
/// clearance), `v_mps` the speed used to place people along the route. A detour round a
/// static blocker that runs within `fit_m` (half the footprint) of a static point is no
/// way round: the base does not fit there (the walls of an elevator car, round which
/// there is nothing to pass), and it is not tried. Detours round a person are always
/// tried: the band shapes them between the person and the walls.
pub(crate) fn detours(
    start: Pose,
    local: &[[f64; 2]],
    grid: &PointGrid,
    people: &[DynamicObstacle],
    clear_m: f64,
    fit_m: f64,
    v_mps: f64,
) -> Vec<(Side, Vec<[f64; 2]>)> {
    let mut pts = vec![[start[0], start[1]]];
    pts.extend_from_slice(local);
    // Route samples with their arc length and direction.
    let mut samples = Vec::new();
    let mut s0 = 0.0;
    for w in pts.windows(2) {
        let l = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
        if l < 1e-9 {
            continue;
        }
        let dir = [(w[1][0] - w[0][0]) / l, (w[1][1] - w[0][1]) / l];
        let mut t = 0.0;
        while t < l {
            samples.push(([w[0][0] + dir[0] * t, w[0][1] + dir[1] * t], s0 + t, dir));
            t += SAMPLE_M;
        }
        s0 += l;
    }
    // The first sample with something within `clear_m`: a static point, or a person where
    // they will be when the robot gets there.
    let mut blocker: Option<(usize, Vec<[f64; 2]>, bool)> = None;
    'find: for (i, &(p, s, _)) in samples.iter().enumerate() {
        let hit = grid
            .near_indexed(p, clear_m)
            .filter(|(_, o)| (o[0] - p[0]).hypot(o[1] - p[1]) < clear_m)
            .map(|(j, _)| j)
            .min();
        if let Some(j) = hit {
            blocker = Some((i, cluster(grid, j), true));
            break 'find;
        }
        let t = s / v_mps;
        for q in people {
            let c = [q.position[0] + q.velocity[0] * t, q.position[1] + q.velocity[1] * t];
            if (c[0] - p[0]).hypot(c[1] - p[1]) < clear_m + q.radius_m {
                // The person as a ring of points at their radius.
                let ring = (0..8).map(|k| {
                    let a = k as f64 * std::f64::consts::FRAC_PI_4;
                    [c[0] + q.radius_m * a.cos(), c[1] + q.radius_m * a.sin()]
                });
                blocker = Some((i, ring.collect(), false));
                break 'find;
            }
        }
    }
    let Some((b, blob, fixed)) = blocker else { return Vec::new() };
    let (at, s_b, dir) = samples[b];
    let normal = [-dir[1], dir[0]];
    let lateral = |o: &[f64; 2]| (o[0] - at[0]) * normal[0] + (o[1] - at[1]) * normal[1];
    let along = |o: &[f64; 2]| (o[0] - at[0]) * dir[0] + (o[1] - at[1]) * dir[1];
    let left = blob.iter().map(lateral).fold(f64::NEG_INFINITY, f64::max) + clear_m;
    let right = blob.iter().map(lateral).fold(f64::INFINITY, f64::min) - clear_m;
    let centre = s_b + blob.iter().map(along).fold(0.0, |a, b| a + b) / blob.len() as f64;
    let mut out = Vec::new();
    for (side, offset) in [(Side::Left, left), (Side::Right, right)] {
        if offset.abs() > MAX_OFFSET_M {
            continue;
        }
        let path = samples.iter().skip(1).map(|&(p, s, d)| {
            let u = ((s - centre).abs() - PLATEAU_M).max(0.0) / BLEND_M;
            // Raised cosine from full offset to none.
            let w = if u >= 1.0 { 0.0 } else { 0.5 * (1.0 + (std::f64::consts::PI * u).cos()) };
            [p[0] - d[1] * offset * w, p[1] + d[0] * offset * w]
        });
        let mut path: Vec<[f64; 2]> = path.collect();
        if let Some(&last) = local.last() {
            path.push(last);
        }
        let fits = |p: &[f64; 2]| grid.near(*p, fit_m).all(|o| (o[0] - p[0]).hypot(o[1] - p[1]) >= fit_m);
        if fixed && !path.iter().all(fits) {
            continue;
        }
        out.push((side, path));
    }
    out
}

/// The obstacle point `seed` and every point linked to it within [`LINK_M`].
fn cluster(grid: &PointGrid, seed: usize) -> Vec<[f64; 2]> {
    let points = grid.points();
    let mut taken = vec![false; points.len()];
    let mut stack = vec![seed];
    taken[seed] = true;
    let mut out = Vec::new();
    while let Some(i) = stack.pop() {
        out.push(points[i]);
        let mut near: Vec<usize> = grid
            .near_indexed(points[i], LINK_M)
            .filter(|&(j, q)| !taken[j] && (q[0] - points[i][0]).hypot(q[1] - points[i][1]) < LINK_M)
            .map(|(j, _)| j)
            .collect();
        near.sort_unstable();
        for j in near {
            taken[j] = true;
            stack.push(j);
        }
    }
    out
}
