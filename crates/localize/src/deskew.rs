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
    /// The constant body twist that carries the sensor through `delta` (`T_prev←cur`) in
    /// `dt` seconds: the SE(3) logarithm of `delta` over `dt` (so `motion(dt)` gives
    /// `delta` back exactly, arcs included).
    pub fn from_motion(delta: &Isometry3<f64>, dt: f64) -> Twist {
        if dt.is_nan() || dt <= 0.0 {
            return Twist::default();
        }
        let phi = delta.rotation.scaled_axis();
        let rho = v_inverse(&phi) * delta.translation.vector;
        Twist { v: rho / dt, w: phi / dt }
    }

    /// The motion over `dt` seconds under this constant body twist: the SE(3) exponential
    /// (rotation `exp(w dt)`, translation `V(w dt) v dt`, the arc a base driving at constant
    /// `v` and `w` follows).
    pub fn motion(&self, dt: f64) -> Isometry3<f64> {
        let phi = self.w * dt;
        let t = v_matrix(&phi) * (self.v * dt);
        Isometry3::from_parts(Translation3::from(t), Rotation3::new(phi).into())
    }
}

/// SE(3)'s left Jacobian of SO(3), `V(φ) = I + (1 - cos θ)/θ² [φ]× + (θ - sin θ)/θ³ [φ]×²`
/// (series below 1e-4 rad).
fn v_matrix(phi: &Vector3<f64>) -> nalgebra::Matrix3<f64> {
    let th = phi.norm();
    let k = phi.cross_matrix();
    let (a, b) = if th < 1e-4 {
        (0.5 - th * th / 24.0, 1.0 / 6.0 - th * th / 120.0)
    } else {
        ((1.0 - th.cos()) / (th * th), (th - th.sin()) / (th * th * th))
    };
    nalgebra::Matrix3::identity() + k * a + k * k * b
}

/// The inverse of [`v_matrix`]: `I - ½[φ]× + (1/θ²)(1 - θ sin θ / (2(1 - cos θ))) [φ]×²`.
fn v_inverse(phi: &Vector3<f64>) -> nalgebra::Matrix3<f64> {
    let th = phi.norm();
    let k = phi.cross_matrix();
    let c = if th < 1e-4 {
        1.0 / 12.0 + th * th / 720.0
    } else {
        (1.0 - th * th.sin() / (2.0 * (1.0 - th.cos()))) / (th * th)
    };
    nalgebra::Matrix3::identity() - k * 0.5 + k * k * c
}

/// Moves each point (fired at `t[i]` seconds into the sweep) into the sensor frame at
/// `t_ref`. `t` must be as long as `points` (else the points are returned unchanged and
/// `false`).
pub fn deskew(points: &[Point], t: &[f32], twist: &Twist, t_ref: f64) -> (Vec<Point>, bool) {
    if t.len() != points.len() {
        return (points.to_vec(), false);
    }
    let t0 = t.iter().copied().fold(f32::INFINITY, f32::min) as f64;
    let t1 = t.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    if !(t0.is_finite() && t1.is_finite()) || t1 - t0 > 10.0 {
        return (points.to_vec(), false);
    }
    // One motion per bin of firing time, evaluated exactly at the first time seen in it:
    // 20 µs bins (at most 10,000 per sweep) hold one Ouster column each (48.8 µs apart at
    // 2048x10), so its points are moved exactly; a sensor with a time per point is moved
    // by its bin's motion (at 1 rad/s and 30 m, within 0.6 mm).
    let bin_s = (2e-5f64).max((t1 - t0) / 10_000.0);
    let bins = ((t1 - t0) / bin_s) as usize + 1;
    // Per bin an index into the motions computed so far (u32::MAX: none yet).
    let mut slot = vec![u32::MAX; bins];
    let mut motions: Vec<(nalgebra::Matrix3<f64>, Vector3<f64>)> = Vec::new();
    let out = points
        .iter()
        .zip(t)
        .map(|(p, &ti)| {
            let b = (((ti as f64 - t0) / bin_s) as usize).min(bins - 1);
            if slot[b] == u32::MAX {
                let m = twist.motion(ti as f64 - t_ref);
                slot[b] = motions.len() as u32;
                motions.push((m.rotation.to_rotation_matrix().into_inner(), m.translation.vector));
            }
            let (r, tr) = motions[slot[b] as usize];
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
            // 10 ms apart: each time has its own bin, moved exactly.
            assert!(d < 1e-5, "{p:?}");
        }
        let (same, ok) = deskew(&[[1.0, 2.0, 3.0]], &[], &tw, 0.0);
        assert!(!ok && same == vec![[1.0, 2.0, 3.0]]);
    }

    #[test]
    fn from_motion_and_motion_are_inverse_on_arcs_and_straight_lines() {
        for (t, axis, angle) in [
            ([0.15, 0.02, 0.0], [0.0, 0.0, 1.0], 0.1),
            ([0.3, 0.0, 0.0], [0.0, 0.0, 1.0], 0.0),
            ([0.1, -0.2, 0.05], [0.3, 0.1, 1.0], 2.5),
        ] {
            let d = Isometry3::from_parts(
                Translation3::new(t[0], t[1], t[2]),
                nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(Vector3::from(axis)), angle),
            );
            let back = Twist::from_motion(&d, 0.1).motion(0.1);
            assert!((back.translation.vector - d.translation.vector).norm() < 1e-12, "{t:?}");
            assert!(back.rotation.angle_to(&d.rotation) < 1e-12);
        }
    }
}
