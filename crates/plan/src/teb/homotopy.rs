//! Bands in distinctive topologies (Rösmann et al. 2017, "Integrated online trajectory
//! planning and optimization in distinctive topologies"; teb_local_planner's
//! `HomotopyClassPlanner`).
//!
//! Each cycle the obstacles that block the route ahead are found, up to [`MAX_BLOCKERS`]
//! of them in order along it: a static cluster within the kept clearance of the route with
//! a way round it the base fits through (not a person's own laser returns, nor the walls
//! of the car the robot stands in), or a person where they will be when the robot gets
//! there. A small keypoint graph joins the robot to the local goal through a keypoint left
//! or right of each blocker (teb's left-right keypoint graph, `lrKeyPointGraph`); the
//! paths through it seed candidate bands, beside the band from the route itself. Paths and
//! bands are told apart by their H-signature: for each blocker, the angle the path winds
//! round it from the robot to the goal, taken for a person in the person's own moving
//! frame (the path at each time less where they are then: teb's space-time
//! `HSignature3d`), so that passing in front of someone and letting them pass first are
//! two classes. Two paths with the same ends are homotopic among point obstacles exactly
//! when every winding angle agrees (they then differ by whole turns, so agreement within π
//! is the test): teb's complex-valued 2-D H-signature carries the same information.

use super::band::Pose;
use super::planner::DynamicObstacle;
use super::points::PointGrid;

/// Points linked into one obstacle when this close (m): a person's legs, a box's sides,
/// not the wall a metre away.
const LINK_M: f64 = 0.2;
/// Route samples checked for blocking (m).
const SAMPLE_M: f64 = 0.1;
/// A detour reaches its full offset this far either side of the obstacle (m) ...
const PLATEAU_M: f64 = 0.5;
/// ... and blends back into the route over this much more (m).
const BLEND_M: f64 = 1.5;
/// Detours offset more than this from the route are not tried (m).
const MAX_OFFSET_M: f64 = 2.0;
/// Obstacles along the route that take part in the exploration: with each passed on
/// either side there are at most 2³ keypoint paths.
const MAX_BLOCKERS: usize = 3;

/// What the exploration found this cycle: the blockers (the H-signature's point
/// obstacles, each a position now and a velocity) and the keypoint paths round them from
/// the shortest, no two in the same homotopy class, each with its H-signature (timed
/// along its length at the speed given). Each path runs from just after the robot to the
/// local goal (the route's last point). The route itself is not among them: it runs
/// through the blockers, so its class is no guide.
#[derive(Clone, Debug, Default)]
pub(crate) struct Exploration {
    pub(crate) obstacles: Vec<Moving>,
    pub(crate) paths: Vec<(Vec<[f64; 2]>, Vec<f64>)>,
}

/// A point obstacle of the H-signature: where it is now and its velocity (zero for a
/// static cluster).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Moving {
    pub(crate) position: [f64; 2],
    pub(crate) velocity: [f64; 2],
}

/// The H-signature of `path` from `origin`, timed along its length at `v_mps`.
fn path_signature(origin: [f64; 2], path: &[[f64; 2]], v_mps: f64, obstacles: &[Moving]) -> Vec<f64> {
    let mut prev = origin;
    let mut t = 0.0;
    let timed: Vec<([f64; 2], f64)> = path
        .iter()
        .map(|&p| {
            t += (p[0] - prev[0]).hypot(p[1] - prev[1]) / v_mps;
            prev = p;
            (p, t)
        })
        .collect();
    signature(origin, &timed, obstacles)
}

/// One obstacle in the way: where the route meets it, the offsets of the ways round it
/// that can be tried, and its reference point.
struct Blocker {
    obstacle: Moving,
    /// Arc length along the route of the obstacle's middle (m).
    s: f64,
    /// Lateral offsets (left positive) of the ways round it that can be tried.
    offsets: Vec<f64>,
}

/// The blockers of the route (`start` then `local`) and the paths round them:
/// `clear_m` is the half-width kept free (half the footprint plus the clearance), `v_mps`
/// the speed used to place people along the route. A way round a static blocker that
/// runs within `fit_m` (half the footprint) of a static point is no way round: the base
/// does not fit there, and a static blocker with no way round (the walls of an elevator
/// car round the robot inside it) is left out. Ways round a person are always tried: the
/// band shapes them between the person and the walls.
pub(crate) fn explore(
    start: Pose,
    local: &[[f64; 2]],
    grid: &PointGrid,
    people: &[DynamicObstacle],
    clear_m: f64,
    fit_m: f64,
    v_mps: f64,
) -> Exploration {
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
    let fits = |p: &[f64; 2]| grid.near(*p, fit_m).all(|o| (o[0] - p[0]).hypot(o[1] - p[1]) >= fit_m);
    let mut blockers: Vec<Blocker> = Vec::new();
    let mut taken = vec![false; grid.points().len()];
    let mut person_taken = vec![false; people.len()];
    for &(p, s, dir) in &samples {
        if blockers.len() == MAX_BLOCKERS {
            break;
        }
        // Something within `clear_m` of this sample not yet part of a blocker: a static
        // point, or a person where they will be when the robot gets there.
        let hit = grid
            .near_indexed(p, clear_m)
            .filter(|&(j, o)| !taken[j] && (o[0] - p[0]).hypot(o[1] - p[1]) < clear_m)
            .map(|(j, _)| j)
            .min();
        let mut found: Vec<(Vec<[f64; 2]>, Option<Moving>)> = Vec::new();
        if let Some(j) = hit {
            // A person's own laser returns are among the static points: that cluster is
            // the person, found below where they will be.
            let blob = cluster(grid, j, &mut taken);
            let c = centroid(&blob);
            let someone =
                people.iter().any(|q| (q.position[0] - c[0]).hypot(q.position[1] - c[1]) < q.radius_m + LINK_M);
            if !someone {
                found.push((blob, None));
            }
        }
        let t = s / v_mps;
        for (k, q) in people.iter().enumerate() {
            let c = [q.position[0] + q.velocity[0] * t, q.position[1] + q.velocity[1] * t];
            if !person_taken[k] && (c[0] - p[0]).hypot(c[1] - p[1]) < clear_m + q.radius_m {
                person_taken[k] = true;
                // The person as a ring of points at their radius.
                let ring = (0..8).map(|k| {
                    let a = k as f64 * std::f64::consts::FRAC_PI_4;
                    [c[0] + q.radius_m * a.cos(), c[1] + q.radius_m * a.sin()]
                });
                found.push((ring.collect(), Some(Moving { position: q.position, velocity: q.velocity })));
            }
        }
        for (blob, person) in found {
            let fixed = person.is_none();
            if blockers.len() == MAX_BLOCKERS {
                break;
            }
            let normal = [-dir[1], dir[0]];
            let lateral = |o: &[f64; 2]| (o[0] - p[0]) * normal[0] + (o[1] - p[1]) * normal[1];
            let along = |o: &[f64; 2]| (o[0] - p[0]) * dir[0] + (o[1] - p[1]) * dir[1];
            let n = blob.len() as f64;
            let left = blob.iter().map(lateral).fold(f64::NEG_INFINITY, f64::max) + clear_m;
            let right = blob.iter().map(lateral).fold(f64::INFINITY, f64::min) - clear_m;
            let s_mid = s + blob.iter().map(along).sum::<f64>() / n;
            let obstacle = person.unwrap_or(Moving { position: centroid(&blob), velocity: [0.0, 0.0] });
            let mut b = Blocker { obstacle, s: s_mid, offsets: Vec::new() };
            for offset in [left, right] {
                if offset.abs() > MAX_OFFSET_M {
                    continue;
                }
                if fixed && !detour(&samples, local, &[(&b, offset)]).iter().all(fits) {
                    continue;
                }
                b.offsets.push(offset);
            }
            if !b.offsets.is_empty() || !fixed {
                blockers.push(b);
            }
        }
    }
    let obstacles: Vec<Moving> = blockers.iter().map(|b| b.obstacle).collect();
    let origin = [start[0], start[1]];
    let mut out = Exploration { obstacles, paths: Vec::new() };
    if blockers.is_empty() {
        return out;
    }
    // Every choice of a way round each blocker: a path through the keypoint graph.
    let mut paths: Vec<(f64, Vec<[f64; 2]>)> = Vec::new();
    let mut choice = vec![0usize; blockers.len()];
    loop {
        let chosen: Vec<(&Blocker, f64)> =
            blockers.iter().zip(&choice).filter_map(|(b, &c)| b.offsets.get(c).map(|&o| (b, o))).collect();
        let path = detour(&samples, local, &chosen);
        paths.push((polyline_m(origin, &path), path));
        // The next choice (an odometer over each blocker's ways round).
        let mut k = 0;
        while k < blockers.len() {
            choice[k] += 1;
            if choice[k] < blockers[k].offsets.len().max(1) {
                break;
            }
            choice[k] = 0;
            k += 1;
        }
        if k == blockers.len() {
            break;
        }
    }
    paths.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (_, path) in paths {
        let h = path_signature(origin, &path, v_mps, &out.obstacles);
        if !out.paths.iter().any(|(_, g)| same_class(g, &h)) {
            out.paths.push((path, h));
        }
    }
    out
}

/// The route's samples after the robot, moved sideways through a keypoint beside each
/// `(blocker, offset)`: the full offset over a plateau round the blocker, a raised-cosine
/// turn from one blocker's offset to the next between plateaus (narrowed when blockers
/// are close), and the same blend into the route before the first and after the last;
/// ending at the local goal.
fn detour(samples: &[([f64; 2], f64, [f64; 2])], local: &[[f64; 2]], chosen: &[(&Blocker, f64)]) -> Vec<[f64; 2]> {
    let mut keys: Vec<(f64, f64)> = chosen.iter().map(|(b, o)| (b.s, *o)).collect();
    keys.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Each keypoint's plateau half-length: at most a third of the gap to a neighbour.
    let plateau: Vec<f64> = (0..keys.len())
        .map(|k| {
            let before = if k > 0 { keys[k].0 - keys[k - 1].0 } else { f64::INFINITY };
            let after = keys.get(k + 1).map_or(f64::INFINITY, |n| n.0 - keys[k].0);
            PLATEAU_M.min(before / 3.0).min(after / 3.0)
        })
        .collect();
    // Raised cosine from 1 at u = 0 to 0 at u = 1.
    let bump = |u: f64| if u >= 1.0 { 0.0 } else { 0.5 * (1.0 + (std::f64::consts::PI * u.max(0.0)).cos()) };
    let offset_at = |s: f64| {
        let Some((&(s_first, o_first), &(s_last, o_last))) = keys.first().zip(keys.last()) else { return 0.0 };
        let (p_first, p_last) = (plateau[0], plateau[keys.len() - 1]);
        if s <= s_first - p_first {
            return o_first * bump((s_first - p_first - s) / BLEND_M);
        }
        if s >= s_last + p_last {
            return o_last * bump((s - s_last - p_last) / BLEND_M);
        }
        for k in 0..keys.len() {
            let (sk, ok) = keys[k];
            if s <= sk + plateau[k] {
                return ok;
            }
            if let Some(&(sn, on)) = keys.get(k + 1) {
                let (from, to) = (sk + plateau[k], sn - plateau[k + 1]);
                if s < to {
                    let f = (s - from) / (to - from).max(1e-9);
                    return on + (ok - on) * bump(f);
                }
            }
        }
        o_last
    };
    let mut path: Vec<[f64; 2]> = samples
        .iter()
        .skip(1)
        .map(|&(p, s, d)| {
            let offset = offset_at(s);
            [p[0] - d[1] * offset, p[1] + d[0] * offset]
        })
        .collect();
    if let Some(&last) = local.last() {
        path.push(last);
    }
    path
}

/// The H-signature of the timed path from `origin` (at time 0) through `path` (points
/// with their times, the last the goal): for each obstacle, the angle the path winds
/// round it (rad, counter-clockwise positive), measured in the obstacle's own frame (the
/// path less the obstacle's position at each point's time). For a static obstacle this is
/// the plane's winding angle; for a person it tells a band that passes them from one that
/// waits for them to pass (teb's space-time H-signature, `HSignature3d`, for obstacles at
/// constant velocity).
pub(crate) fn signature(origin: [f64; 2], path: &[([f64; 2], f64)], obstacles: &[Moving]) -> Vec<f64> {
    obstacles
        .iter()
        .map(|o| {
            let at = |p: [f64; 2], t: f64| {
                let (x, y) = (p[0] - o.position[0] - o.velocity[0] * t, p[1] - o.position[1] - o.velocity[1] * t);
                y.atan2(x)
            };
            let mut prev = at(origin, 0.0);
            let mut total = 0.0;
            for &(p, t) in path {
                let a = at(p, t);
                total += storey_cloud::pose::wrap(a - prev);
                prev = a;
            }
            total
        })
        .collect()
}

/// Whether two H-signatures of paths with the same ends are the same class: their
/// winding angles then differ by whole turns, so within π of each other.
pub(crate) fn same_class(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < std::f64::consts::PI)
}

/// The mean of some points (one at least).
fn centroid(points: &[[f64; 2]]) -> [f64; 2] {
    let n = points.len().max(1) as f64;
    [points.iter().map(|o| o[0]).sum::<f64>() / n, points.iter().map(|o| o[1]).sum::<f64>() / n]
}

/// Length of the polyline from `origin` through `pts` (m).
pub(crate) fn polyline_m(origin: [f64; 2], pts: &[[f64; 2]]) -> f64 {
    let mut prev = origin;
    let mut l = 0.0;
    for p in pts {
        l += (p[0] - prev[0]).hypot(p[1] - prev[1]);
        prev = *p;
    }
    l
}

/// The obstacle point `seed` and every point linked to it within [`LINK_M`], each marked
/// in `taken` (a point belongs to one cluster).
fn cluster(grid: &PointGrid, seed: usize, taken: &mut [bool]) -> Vec<[f64; 2]> {
    let points = grid.points();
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

#[cfg(test)]
mod tests {
    use super::*;

    fn person(x: f64, y: f64) -> DynamicObstacle {
        DynamicObstacle { position: [x, y], velocity: [0.0, 0.0], radius_m: 0.25 }
    }

    fn straight(to: f64) -> Vec<[f64; 2]> {
        (1..=(to * 10.0) as usize).map(|i| [i as f64 * 0.1, 0.0]).collect()
    }

    fn timed(path: &[[f64; 2]]) -> Vec<([f64; 2], f64)> {
        path.iter().enumerate().map(|(i, &p)| (p, 1.0 + i as f64)).collect()
    }

    #[test]
    fn winding_angles_tell_the_sides_of_a_point_apart() {
        let c = [Moving { position: [1.0, 0.0], velocity: [0.0, 0.0] }];
        let left = signature([0.0, 0.0], &timed(&[[1.0, 1.0], [2.0, 0.0]]), &c);
        let right = signature([0.0, 0.0], &timed(&[[1.0, -1.0], [2.0, 0.0]]), &c);
        // Left of the point the path turns clockwise round it: −π; right, +π.
        assert!((left[0] + std::f64::consts::PI).abs() < 1e-9, "{left:?}");
        assert!((right[0] - std::f64::consts::PI).abs() < 1e-9, "{right:?}");
        assert!(!same_class(&left, &right));
        // A wider way round on the same side is the same class.
        let wide = signature([0.0, 0.0], &timed(&[[0.5, 2.0], [1.5, 2.0], [2.0, 0.0]]), &c);
        assert!(same_class(&left, &wide));
        // A loop round the point is another class again.
        let looped = [[1.0, 1.0], [2.0, 0.0], [1.0, -1.0], [0.5, 0.0], [1.0, 1.0], [2.0, 0.0]];
        let looped = signature([0.0, 0.0], &timed(&looped), &c);
        assert!(!same_class(&left, &looped) && !same_class(&right, &looped), "{looped:?}");
    }

    #[test]
    fn a_person_crossing_is_passed_before_or_after_them() {
        // A person crossing the way at x = 2 from y = −2 at 1 m/s, there at t = 2.
        let crossing = [Moving { position: [2.0, -2.0], velocity: [0.0, 1.0] }];
        let way: Vec<[f64; 2]> = (1..=8).map(|i| [i as f64 * 0.5, 0.0]).collect();
        // Through x = 2 at t = 1 (ahead of them) or at t = 3.5 (after them): the same
        // line in the plane, two classes in space-time.
        let early: Vec<([f64; 2], f64)> = way.iter().map(|&p| (p, p[0] / 2.0)).collect();
        let late: Vec<([f64; 2], f64)> =
            way.iter().map(|&p| (p, if p[0] <= 1.5 { p[0] / 2.0 } else { 3.0 + (p[0] - 1.5) })).collect();
        let (a, b) = (signature([0.0, 0.0], &early, &crossing), signature([0.0, 0.0], &late, &crossing));
        assert!(!same_class(&a, &b), "{a:?} {b:?}");
        // Two ways ahead of them, one a little slower, are one class.
        let also_early: Vec<([f64; 2], f64)> = way.iter().map(|&p| (p, p[0] / 1.6)).collect();
        assert!(same_class(&a, &signature([0.0, 0.0], &also_early, &crossing)));
    }

    #[test]
    fn two_people_give_four_classes_and_the_route() {
        let local = straight(3.0);
        let grid = PointGrid::new(&[]);
        let people = [person(1.0, 0.0), person(2.2, 0.1)];
        let e = explore([0.0, 0.0, 0.0], &local, &grid, &people, 0.55, 0.3, 1.0);
        assert_eq!(e.obstacles.len(), 2);
        // A way left or right of each person: four classes.
        assert_eq!(e.paths.len(), 4, "{:?}", e.paths.len());
        let sigs: Vec<Vec<f64>> =
            e.paths.iter().map(|(p, _)| path_signature([0.0, 0.0], p, 1.0, &e.obstacles)).collect();
        for ((_, stored), h) in e.paths.iter().zip(&sigs) {
            assert_eq!(stored, h);
        }
        for (i, a) in sigs.iter().enumerate() {
            for b in &sigs[i + 1..] {
                assert!(!same_class(a, b), "{a:?} {b:?}");
            }
        }
        // Each keypoint path keeps the clearance from both people at their sides.
        for (p, _) in &e.paths {
            for q in &people {
                let d =
                    p.iter().map(|x| (x[0] - q.position[0]).hypot(x[1] - q.position[1])).fold(f64::INFINITY, f64::min);
                // The person's radius and half the base: room to pass, even in the turn
                // between two people on opposite sides.
                assert!(d >= 0.25 + 0.3, "{d}");
            }
        }
    }

    #[test]
    fn a_clear_route_has_one_class_and_car_walls_are_no_blocker() {
        let local = straight(3.0);
        let walls: Vec<[f64; 2]> = (0..=60).flat_map(|i| [[i as f64 * 0.05, 1.2], [i as f64 * 0.05, -1.2]]).collect();
        let e = explore([0.0, 0.0, 0.0], &local, &PointGrid::new(&walls), &[], 0.55, 0.3, 1.0);
        assert!(e.obstacles.is_empty() && e.paths.is_empty());
        // A car 0.8 m wide round the route: its walls are within the clearance, but no way
        // round them fits the base.
        let car: Vec<[f64; 2]> = (0..=60).flat_map(|i| [[i as f64 * 0.05, 0.4], [i as f64 * 0.05, -0.4]]).collect();
        let e = explore([0.0, 0.0, 0.0], &local, &PointGrid::new(&car), &[], 0.55, 0.3, 1.0);
        assert!(e.obstacles.is_empty() && e.paths.is_empty(), "{:?}", e.obstacles);
    }
}
