//! Planar poses and the robot's short memory of wheel odometry and gyro, from which it
//! propagates a LiDAR estimate (stamped at its sweep's start) to the moment it steers,
//! measures the motion between sweeps (the prediction's seed) and the twist inside one
//! (the deskew).

use crate::frame::{ImuSample, WheelOdometry};
use nalgebra::Isometry3;
use std::collections::VecDeque;

/// A pose `[x, y, yaw]` (m, rad) in a plane.
pub type Pose2 = [f64; 3];

pub use storey_cloud::pose::{wrap, xy_yaw as flatten};

/// The 3D isometry of a planar pose at height `z`.
pub fn planar(p: Pose2, z: f64) -> Isometry3<f64> {
    storey_cloud::pose::planar(p[0], p[1], z, p[2])
}

/// `a · b`: `b` (in `a`'s frame) moved into `a`'s parent frame.
pub fn compose(a: Pose2, b: Pose2) -> Pose2 {
    let (s, c) = a[2].sin_cos();
    [a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], wrap(a[2] + b[2])]
}

/// `a⁻¹ · b`: `b` seen from `a`.
pub fn between(a: Pose2, b: Pose2) -> Pose2 {
    let (s, c) = a[2].sin_cos();
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    [c * dx + s * dy, -s * dx + c * dy, wrap(b[2] - a[2])]
}

/// Recent wheel odometry and gyro messages.
#[derive(Clone, Debug, Default)]
pub struct MotionTrack {
    odometry: VecDeque<WheelOdometry>,
    imu: VecDeque<ImuSample>,
}

/// Longest extrapolation past the newest odometry message (s): beyond it the base's
/// motion is unknown and the pose is held.
const MAX_EXTRAPOLATION_S: f64 = 0.5;

impl MotionTrack {
    /// Adds messages (out-of-order or non-finite ones are dropped) and forgets those older
    /// than `keep_s` before the newest.
    pub fn push(&mut self, odometry: &[WheelOdometry], imu: &[ImuSample], keep_s: f64) {
        for o in odometry {
            let finite =
                o.stamp.is_finite() && o.pose.iter().all(|v| v.is_finite()) && o.v.is_finite() && o.w.is_finite();
            if finite && self.odometry.back().is_none_or(|b| o.stamp > b.stamp) {
                self.odometry.push_back(*o);
            }
        }
        for m in imu {
            if m.stamp.is_finite() && m.gyro_z.is_finite() && self.imu.back().is_none_or(|b| m.stamp > b.stamp) {
                self.imu.push_back(*m);
            }
        }
        if let Some(last) = self.odometry.back().map(|o| o.stamp) {
            while self.odometry.len() > 2 && self.odometry[1].stamp < last - keep_s {
                self.odometry.pop_front();
            }
        }
        if let Some(last) = self.imu.back().map(|m| m.stamp) {
            while self.imu.len() > 2 && self.imu[1].stamp < last - keep_s {
                self.imu.pop_front();
            }
        }
    }

    /// Whether any odometry has arrived.
    pub fn has_odometry(&self) -> bool {
        !self.odometry.is_empty()
    }

    /// The odometry-frame pose at `t`: interpolated between messages, extrapolated at the
    /// newest one's velocities for up to [`MAX_EXTRAPOLATION_S`]. `None` before the first
    /// message kept.
    pub fn pose_at(&self, t: f64) -> Option<Pose2> {
        let first = self.odometry.front()?;
        if t < first.stamp {
            return None;
        }
        let i = self.odometry.partition_point(|o| o.stamp <= t);
        if i < self.odometry.len() {
            let (a, b) = (&self.odometry[i - 1], &self.odometry[i]);
            let f = (t - a.stamp) / (b.stamp - a.stamp);
            let d = between(a.pose, b.pose);
            return Some(compose(a.pose, [f * d[0], f * d[1], f * d[2]]));
        }
        let last = self.odometry.back()?;
        let dt = (t - last.stamp).min(MAX_EXTRAPOLATION_S);
        Some(compose(last.pose, arc(last.v, last.w, dt)))
    }

    /// The base's motion from `t0` to `t1`, `T_base(t0)←base(t1)`.
    pub fn motion(&self, t0: f64, t1: f64) -> Option<Pose2> {
        Some(between(self.pose_at(t0)?, self.pose_at(t1)?))
    }

    /// The mean gyro rate over `[t0, t1]` (the messages stamped in it; the nearest one
    /// when none is).
    pub fn gyro(&self, t0: f64, t1: f64) -> Option<f64> {
        let (sum, n) = self
            .imu
            .iter()
            .filter(|m| m.stamp >= t0 && m.stamp <= t1)
            .fold((0.0, 0usize), |(s, n), m| (s + m.gyro_z, n + 1));
        if n > 0 {
            return Some(sum / n as f64);
        }
        let mid = 0.5 * (t0 + t1);
        self.imu.iter().min_by(|a, b| (a.stamp - mid).abs().total_cmp(&(b.stamp - mid).abs())).map(|m| m.gyro_z)
    }

    /// The newest measured velocities `(v, w)`.
    pub fn velocity(&self) -> Option<(f64, f64)> {
        self.odometry.back().map(|o| (o.v, o.w))
    }
}

/// The motion of a base at constant `(v, w)` for `dt` seconds.
pub fn arc(v: f64, w: f64, dt: f64) -> Pose2 {
    let th = w * dt;
    if th.abs() < 1e-9 {
        return [v * dt, 0.0, 0.0];
    }
    let r = v / w;
    [r * th.sin(), r * (1.0 - th.cos()), th]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn odo(stamp: f64, pose: Pose2, v: f64, w: f64) -> WheelOdometry {
        WheelOdometry { stamp, pose, v, w }
    }

    #[test]
    fn compose_and_between_are_inverse() {
        let a = [1.0, -2.0, 0.7];
        let b = [0.3, 0.4, -2.9];
        let c = between(a, compose(a, b));
        for i in 0..3 {
            assert!((c[i] - b[i]).abs() < 1e-12, "{c:?}");
        }
        let t = flatten(&(planar(a, 0.0) * planar(b, 0.0)));
        let d = compose(a, b);
        for i in 0..3 {
            assert!((wrap(t[i] - d[i])).abs() < 1e-12);
        }
    }

    #[test]
    fn the_track_interpolates_and_extrapolates_on_the_arc() {
        // A base turning on a circle of radius 2 m at 1 m/s (w = 0.5 rad/s), sampled at 50 Hz.
        let at = |t: f64| compose([0.0, 0.0, 0.0], arc(1.0, 0.5, t));
        let mut track = MotionTrack::default();
        let msgs: Vec<_> = (0..=50).map(|i| i as f64 * 0.02).map(|t| odo(t, at(t), 1.0, 0.5)).collect();
        track.push(&msgs, &[], 10.0);
        // Between messages: at most the sagitta of a 2 cm chord of the 2 m circle, L²/8R.
        let p = track.pose_at(0.511).expect("inside");
        let q = at(0.511);
        assert!((p[0] - q[0]).hypot(p[1] - q[1]) <= 0.02f64.powi(2) / 16.0 + 1e-9, "{p:?} {q:?}");
        // Past the newest message (t = 1.0) on its arc, exactly.
        let p = track.pose_at(1.2).expect("extrapolated");
        let q = at(1.2);
        assert!((p[0] - q[0]).hypot(p[1] - q[1]) < 1e-9 && (p[2] - q[2]).abs() < 1e-9, "{p:?} {q:?}");
        // Held beyond the extrapolation limit.
        assert_eq!(track.pose_at(9.0), track.pose_at(1.0 + MAX_EXTRAPOLATION_S));
        assert!(track.pose_at(-0.1).is_none());
        let m = track.motion(0.2, 0.7).expect("motion");
        let e = arc(1.0, 0.5, 0.5);
        assert!((m[0] - e[0]).abs() < 1e-5 && (m[1] - e[1]).abs() < 1e-5 && (m[2] - e[2]).abs() < 1e-9);
    }

    #[test]
    fn old_and_out_of_order_messages_are_dropped() {
        let mut track = MotionTrack::default();
        let msgs: Vec<_> = (0..100).map(|i| odo(i as f64 * 0.1, [i as f64 * 0.1, 0.0, 0.0], 1.0, 0.0)).collect();
        track.push(&msgs, &[], 2.0);
        assert!(track.odometry.len() <= 22, "{} kept", track.odometry.len());
        track.push(&[odo(5.0, [0.0; 3], 0.0, 0.0), odo(f64::NAN, [0.0; 3], 0.0, 0.0)], &[], 2.0);
        assert_eq!(track.odometry.back().map(|o| o.stamp), Some(9.9));
        let imu: Vec<_> = (0..10).map(|i| ImuSample { stamp: i as f64 * 0.01, gyro_z: i as f64 }).collect();
        track.push(&[], &imu, 2.0);
        assert_eq!(track.gyro(0.0, 0.045), Some(2.0));
    }
}
