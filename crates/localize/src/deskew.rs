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
        if dt.is_nan() || dt <= 0.0 {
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
    // One motion per 0.1 ms bin of firing time (an Ouster column lasts 0.1 ms at 1024x10;
    // at 3 m/s the bin is 0.3 mm): the exponential map runs per bin, not per point.
    const BIN_S: f64 = 1e-4;
    let t0 = t.iter().copied().fold(f32::INFINITY, f32::min) as f64;
    let t1 = t.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    if !(t0.is_finite() && t1.is_finite()) || t1 - t0 > 10.0 {
        return (points.to_vec(), false);
    }
    let bins = ((t1 - t0) / BIN_S) as usize + 1;
    let mut cache: Vec<Option<(nalgebra::Matrix3<f64>, Vector3<f64>)>> = vec![None; bins];
    let out = points
        .iter()
        .zip(t)
        .map(|(p, &ti)| {
            let b = (((ti as f64 - t0) / BIN_S) as usize).min(bins - 1);
            let (r, tr) = *cache[b].get_or_insert_with(|| {
                let m = twist.motion(t0 + (b as f64 + 0.5) * BIN_S - t_ref);
                (m.rotation.to_rotation_matrix().into_inner(), m.translation.vector)
            });
            let q = r * Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) + tr;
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
            // Binned at 0.1 ms: 2 m/s x 0.05 ms at most.
            assert!(d < 2e-4, "{p:?}");
        }
        let (same, ok) = deskew(&[[1.0, 2.0, 3.0]], &[], &tw, 0.0);
        assert!(!ok && same == vec![[1.0, 2.0, 3.0]]);
    }
}
