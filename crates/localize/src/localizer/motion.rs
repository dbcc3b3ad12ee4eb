//! The motion model: what the next scan's odometry guess and deskew assume.

use super::*;

impl Localizer {
    /// The motion to assume for the next scan (its odometry guess and deskew): the NDT
    /// step where the accepted map pose confirms it (smooth, and free of map-registration
    /// noise), the map pose difference where they disagree, and never faster than the
    /// base can move (a bad step fed back through the deskew would feed on itself).
    pub(super) fn motion_model(
        &self,
        step: Option<Isometry3<f64>>,
        diff: Isometry3<f64>,
        accepted: bool,
        scan: &ScanInput,
    ) -> Isometry3<f64> {
        let dt = scan.last_stamp_gap(self.last_stamp).max(1e-3);
        let plausible = |m: &Isometry3<f64>| {
            m.translation.vector.norm() <= self.o.max_speed_mps * dt && m.rotation.angle() <= self.o.max_turn_rps * dt
        };
        let close = |a: &Isometry3<f64>, b: &Isometry3<f64>| {
            let d = a.inverse() * b;
            d.translation.vector.norm() < 0.1 && d.rotation.angle() < 3f64.to_radians()
        };
        let m = match step {
            Some(s) if accepted => {
                if close(&s, &diff) {
                    s
                } else {
                    diff
                }
            }
            Some(s) => s,
            None if accepted => diff,
            None => Isometry3::identity(),
        };
        if plausible(&m) { m } else { Isometry3::identity() }
    }
}

impl ScanInput<'_> {
    pub(super) fn last_stamp_gap(&self, last: Option<f64>) -> f64 {
        match last {
            Some(l) if self.stamp > l => self.stamp - l,
            _ => 0.1,
        }
    }
}
