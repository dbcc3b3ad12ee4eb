//! Motion-distortion removal: every point of a sweep is moved into the sensor frame at a
//! reference time under a constant twist (from wheel odometry and the gyro, or from the
//! last registrations), as KISS-ICP does with its constant-velocity model.

use nalgebra::{Isometry3, Rotation3, Translation3, Vector3};
use storey_cloud::Point;

/// A constant body twist over the sweep: linear `v` (m/s) and angular `w` (rad/s) in the
/// sensor frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Twist {
    /// Linear velocity (m/s).
    pub v: Vector3<f64>,
    /// Angular velocity (rad/s).
    pub w: Vector3<f64>,
}

impl Twist {
    /// The twist of a relative motion `delta` (`T_prev←cur`) that took `dt` seconds.
    pub fn from_motion(delta: &Isometry3<f64>, dt: f64) -> Twist {
        if !(dt > 0.0) {
            return Twist::default();
        }
        Twist { v: delta.translation.vector / dt, w: delta.rotation.scaled_axis() / dt }
    }

    /// The motion over `dt` seconds (first order in translation, exact in rotation).
    pub fn motion(&self, dt: f64) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.v * dt), Rotation3::new(self.w * dt).into())
    }
}

/// Moves each point (fired at `t[i]` seconds into the sweep) into the sensor frame at
/// `t_ref`. `t` must be as long as `points` (else the points are returned unchanged and
/// `false`).
pub fn deskew(points: &[Point], t: &[f32], twist: &Twist, t_ref: f64) -> (Vec<Point>, bool) {
    if t.len() != points.len() {
        return (points.to_vec(), false);
    }
    let out = points
        .iter()
        .zip(t)
        .map(|(p, &ti)| {
            let m = twist.motion(ti as f64 - t_ref);
            let q = m * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect();
    (out, true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_moving_sweep_of_a_static_point_collapses_onto_one_point() {
        // The sensor drives at 2 m/s along x and turns at 0.5 rad/s; a fixed world point
        // seen at different times appears at different sensor-frame positions.
        let tw = Twist { v: Vector3::new(2.0, 0.0, 0.0), w: Vector3::new(0.0, 0.0, 0.5) };
        let world = nalgebra::Point3::new(5.0, 1.0, 0.3);
        let ts: Vec<f32> = (0..10).map(|i| i as f32 * 0.01).collect();
        let pts: Vec<Point> = ts
            .iter()
            .map(|&t| {
                let q = tw.motion(t as f64).inverse() * world;
                [q.x as f32, q.y as f32, q.z as f32]
            })
            .collect();
        let (fixed, ok) = deskew(&pts, &ts, &tw, 0.0);
        assert!(ok);
        for p in fixed {
            let d = ((p[0] - 5.0).powi(2) + (p[1] - 1.0).powi(2) + (p[2] - 0.3).powi(2)).sqrt();
            assert!(d < 1e-5, "{p:?}");
        }
        let (same, ok) = deskew(&[[1.0, 2.0, 3.0]], &[], &tw, 0.0);
        assert!(!ok && same == vec![[1.0, 2.0, 3.0]]);
    }
}
