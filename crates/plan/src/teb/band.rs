//! The timed elastic band itself: poses (x, y, θ) with the time intervals ΔT between
//! them (Rösmann et al. 2012, section II), initialised along the global route, resized
//! towards a reference ΔT with hysteresis, and pruned behind the robot between cycles.

use storey_cloud::pose::wrap;

/// A planar pose in the map frame of the current floor: x, y (m), heading θ (rad).
pub type Pose = [f64; 3];

/// Shortest time interval a band may hold (s): the optimiser's steps are clamped here.
pub(crate) const DT_MIN_S: f64 = 0.01;

/// Poses and the time intervals between them: `dts.len() == poses.len() - 1`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Band {
    /// Poses in the map frame of the current floor (m, m, rad). The first is the robot,
    /// the last the local goal; both are held fixed by the optimiser.
    pub poses: Vec<Pose>,
    /// Time from pose `i` to pose `i + 1` (s).
    pub dts: Vec<f64>,
}

impl Band {
    /// A band from `start` along `path` (points after the start, the last one the local
    /// goal) to `goal`: one pose every `spacing_m`, headings along the way (turned half a
    /// turn when `reverse`), each interval the time at `speeds` = (v m/s, ω rad/s) (teb's
    /// `estimateDeltaT`), at least `min_poses` poses.
    pub fn along(
        start: Pose,
        path: &[[f64; 2]],
        goal: Pose,
        spacing_m: f64,
        speeds: [f64; 2],
        reverse: bool,
        min_poses: usize,
    ) -> Band {
        let [v_mps, w_rps] = speeds;
        let mut pts: Vec<[f64; 2]> = vec![[start[0], start[1]]];
        let mut since = 0.0;
        let mut prev = pts[0];
        let way: Vec<[f64; 2]> = path.iter().copied().chain(std::iter::once([goal[0], goal[1]])).collect();
        for &p in &way {
            let mut d = (p[0] - prev[0]).hypot(p[1] - prev[1]);
            // Points every `spacing_m` along the polyline.
            while since + d >= spacing_m && d > 0.0 {
                let f = (spacing_m - since) / d;
                let q = [prev[0] + f * (p[0] - prev[0]), prev[1] + f * (p[1] - prev[1])];
                pts.push(q);
                (prev, since) = (q, 0.0);
                d = (p[0] - prev[0]).hypot(p[1] - prev[1]);
            }
            since += d;
            prev = p;
        }
        let g = [goal[0], goal[1]];
        // Drop a last sample that nearly coincides with the goal, then end at the goal.
        if pts.len() > 1 && pts.last().is_some_and(|l| (l[0] - g[0]).hypot(l[1] - g[1]) < 0.5 * spacing_m) {
            pts.pop();
        }
        pts.push(g);
        while pts.len() < min_poses.max(2) {
            // Too short a way: split the longest interval.
            let i = (0..pts.len() - 1)
                .max_by(|&a, &b| dist(pts[a], pts[a + 1]).total_cmp(&dist(pts[b], pts[b + 1])))
                .unwrap_or(0);
            pts.insert(i + 1, [(pts[i][0] + pts[i + 1][0]) / 2.0, (pts[i][1] + pts[i + 1][1]) / 2.0]);
        }
        let n = pts.len();
        let flip = if reverse { std::f64::consts::PI } else { 0.0 };
        let mut poses: Vec<Pose> = (0..n)
            .map(|i| {
                let (a, b) = if i + 1 < n { (pts[i], pts[i + 1]) } else { (pts[i - 1], pts[i]) };
                let heading = if dist(a, b) > 1e-9 { wrap((b[1] - a[1]).atan2(b[0] - a[0]) + flip) } else { goal[2] };
                [pts[i][0], pts[i][1], heading]
            })
            .collect();
        poses[0] = start;
        poses[n - 1] = goal;
        let dts = poses.windows(2).map(|w| interval(w[0], w[1], v_mps, w_rps)).collect();
        Band { poses, dts }
    }

    /// Number of poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// A band with no poses.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Length of the band's polyline (m).
    pub fn length_m(&self) -> f64 {
        self.poses.windows(2).map(|w| dist([w[0][0], w[0][1]], [w[1][0], w[1][1]])).sum()
    }

    /// Time to drive it (s).
    pub fn duration_s(&self) -> f64 {
        self.dts.iter().sum()
    }

    /// Time at which each pose is reached (s from now).
    pub fn times(&self) -> Vec<f64> {
        let mut t = 0.0;
        std::iter::once(0.0)
            .chain(self.dts.iter().map(|d| {
                t += d;
                t
            }))
            .collect()
    }

    /// teb's `autoResize`: an interval longer than `dt_ref + hyst` gets a pose in its
    /// middle, one shorter than `dt_ref − hyst` is merged with the next, within
    /// `[min_poses, max_poses]` poses; repeated until nothing changes (at most 100 rounds).
    pub fn resize(&mut self, dt_ref: f64, hyst: f64, min_poses: usize, max_poses: usize) {
        for _ in 0..100 {
            let mut changed = false;
            let mut i = 0;
            while i < self.dts.len() {
                if self.dts[i] > dt_ref + hyst && self.poses.len() < max_poses {
                    let (a, b) = (self.poses[i], self.poses[i + 1]);
                    let mid = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0, wrap(a[2] + wrap(b[2] - a[2]) / 2.0)];
                    let half = self.dts[i] / 2.0;
                    self.poses.insert(i + 1, mid);
                    self.dts[i] = half;
                    self.dts.insert(i + 1, half);
                    changed = true;
                    i += 2;
                } else if self.dts[i] < dt_ref - hyst && self.poses.len() > min_poses && i + 1 < self.dts.len() {
                    // Remove pose i+1; its two intervals become one.
                    self.dts[i] += self.dts[i + 1];
                    self.dts.remove(i + 1);
                    self.poses.remove(i + 1);
                    changed = true;
                    i += 1;
                } else {
                    i += 1;
                }
            }
            if !changed {
                break;
            }
        }
    }

    /// teb's `updateAndPruneTEB`: poses behind the one nearest `start` (searched among the
    /// first `look` poses) are dropped, and the first pose becomes `start`.
    pub fn prune_to(&mut self, start: Pose, look: usize, min_poses: usize) {
        let hi = look.min(self.poses.len().saturating_sub(1));
        let near = (0..hi).min_by(|&a, &b| dist2(self.poses[a], start).total_cmp(&dist2(self.poses[b], start)));
        if let Some(k) = near {
            let k = k.min(self.poses.len().saturating_sub(min_poses));
            self.poses.drain(..k);
            self.dts.drain(..k);
        }
        if let Some(p) = self.poses.first_mut() {
            *p = start;
        }
    }
}

/// teb's `estimateDeltaT`: the longer of the drive and the turn between two poses (s).
pub(crate) fn interval(a: Pose, b: Pose, v_mps: f64, w_rps: f64) -> f64 {
    let d = dist([a[0], a[1]], [b[0], b[1]]) / v_mps;
    let t = wrap(b[2] - a[2]).abs() / w_rps;
    d.max(t).max(DT_MIN_S)
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn dist2(a: Pose, b: Pose) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_band_along_a_straight_path_is_evenly_spaced_and_timed() {
        let path: Vec<[f64; 2]> = (1..=10).map(|i| [i as f64 * 0.3, 0.0]).collect();
        let b = Band::along([0.0, 0.0, 0.0], &path, [3.0, 0.0, 0.0], 0.36, [1.2, 1.5], false, 3);
        assert_eq!(b.poses.len(), b.dts.len() + 1);
        assert!((b.length_m() - 3.0).abs() < 1e-9);
        assert!(b.poses.windows(2).all(|w| (w[1][0] - w[0][0]) <= 1.5 * 0.36 + 1e-9 && w[1][0] > w[0][0]));
        assert!((b.duration_s() - 2.5).abs() < 1e-9, "{}", b.duration_s());
        assert!(b.poses.iter().all(|p| p[2] == 0.0));
        let r = Band::along([0.0, 0.0, 0.0], &[[-1.0, 0.0]], [-1.0, 0.0, 0.0], 0.2, [0.5, 1.0], true, 3);
        assert!(r.poses.iter().all(|p| wrap(p[2]).abs() < 1e-9), "reversing keeps the heading: {:?}", r.poses);
    }

    #[test]
    fn resizing_moves_intervals_towards_the_reference() {
        let mut b = Band { poses: vec![[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]], dts: vec![2.4] };
        b.resize(0.3, 0.1, 3, 100);
        assert_eq!(b.poses.len(), 9);
        assert!(b.dts.iter().all(|&d| (d - 0.3).abs() < 1e-9));
        let mut b = Band { poses: (0..10).map(|i| [i as f64 * 0.01, 0.0, 0.0]).collect(), dts: vec![0.05; 9] };
        b.resize(0.3, 0.1, 3, 100);
        assert!(b.poses.len() >= 3 && b.poses.len() < 10);
        assert!((b.duration_s() - 0.45).abs() < 1e-9, "time is kept");
        assert_eq!(b.poses.last(), Some(&[0.09, 0.0, 0.0]));
    }

    #[test]
    fn pruning_drops_the_poses_behind_the_robot() {
        let mut b = Band { poses: (0..10).map(|i| [i as f64 * 0.3, 0.0, 0.0]).collect(), dts: vec![0.3; 9] };
        b.prune_to([0.95, 0.02, 0.1], 10, 3);
        assert_eq!(b.poses.len(), 7);
        assert_eq!(b.poses[0], [0.95, 0.02, 0.1]);
        assert_eq!(b.dts.len(), 6);
    }
}
