//! Motion-distortion removal: every point of a sweep is moved into the sensor frame at a
//! reference time under a constant twist (from wheel odometry and the gyro, or from the
//! last registrations), as KISS-ICP does with its constant-velocity model (SE(3)'s
//! exponential of the twist times each point's time).

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, Vector3};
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
    /// The constant body twist that moves through `delta` (`T_prev←cur`) in `dt` seconds:
    /// SE(3)'s logarithm over `dt` (the inverse of [`Twist::motion`]).
    pub fn from_motion(delta: &Isometry3<f64>, dt: f64) -> Twist {
        if dt.is_nan() || dt <= 0.0 {
            return Twist::default();
        }
        let w = delta.rotation.scaled_axis();
        let v = v_inverse(&w) * delta.translation.vector;
        Twist { v: v / dt, w: w / dt }
    }

    /// The motion over `dt` seconds under this constant body twist: SE(3)'s exponential
    /// of `(v, w)·dt`, so that a sweep on an arc (a constant forward speed and turn rate)
    /// is followed along the arc, not along its chord.
    pub fn motion(&self, dt: f64) -> Isometry3<f64> {
        let w = self.w * dt;
        Isometry3::from_parts(Translation3::from(v_matrix(&w) * (self.v * dt)), Rotation3::new(w).into())
    }
}

/// `[w]×`.
fn skew(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// SE(3)'s left Jacobian of rotation `w` (the exponential's translation is `V·ρ`):
/// `I + (1 − cos θ)/θ²·K + (θ − sin θ)/θ³·K²`, `K = [w]×`, by its series near θ = 0.
fn v_matrix(w: &Vector3<f64>) -> Matrix3<f64> {
    let (k, th) = (skew(w), w.norm());
    let (a, b) = if th < 1e-4 {
        (0.5 - th * th / 24.0, 1.0 / 6.0 - th * th / 120.0)
    } else {
        ((1.0 - th.cos()) / (th * th), (th - th.sin()) / (th * th * th))
    };
    Matrix3::identity() + k * a + k * k * b
}

/// The inverse of [`v_matrix`]: `I − K/2 + (1/θ²)(1 − θ sin θ / (2(1 − cos θ)))·K²`.
fn v_inverse(w: &Vector3<f64>) -> Matrix3<f64> {
    let (k, th) = (skew(w), w.norm());
    let c = if th < 1e-4 {
        1.0 / 12.0 + th * th / 720.0
    } else {
        (1.0 - th * th.sin() / (2.0 * (1.0 - th.cos()))) / (th * th)
    };
    Matrix3::identity() - k * 0.5 + k * k * c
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
    // One motion per 10 µs bin of firing time (a 0.1 s sweep: 10 000 bins; longer spans
    // get wider bins, at most `MAX_BINS`), taken at the time of the first point that falls
    // in it: exact where a column's points share one time (Ouster), within 10 µs of
    // motion elsewhere. The exponential map runs per bin, not per point.
    const MAX_BINS: f64 = 20_000.0;
    let bin_s = (1e-5f64).max((t1 - t0) / MAX_BINS);
    let bins = ((t1 - t0) / bin_s) as usize + 1;
    let mut cache: Vec<Option<(nalgebra::Matrix3<f64>, Vector3<f64>)>> = vec![None; bins];
    let out = points
        .iter()
        .zip(t)
        .map(|(p, &ti)| {
            let b = (((ti as f64 - t0) / bin_s) as usize).min(bins - 1);
            let (r, tr) = *cache[b].get_or_insert_with(|| {
                let m = twist.motion(ti as f64 - t_ref);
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
            // One time per point here: exact but for f32 rounding.
            assert!(d < 2e-6, "{p:?}");
        }
        let (same, ok) = deskew(&[[1.0, 2.0, 3.0]], &[], &tw, 0.0);
        assert!(!ok && same == vec![[1.0, 2.0, 3.0]]);
    }

    /// `motion` is SE(3)'s exponential: a planar twist (v along x, w about z) traces the
    /// circle of radius v / w (the closed form), and `from_motion` is its inverse, for
    /// general 3D motions and near-zero rotations (the series branch) too.
    #[test]
    fn motion_is_the_exponential_and_from_motion_its_logarithm() {
        let (v, w) = (1.5, 1.0);
        let tw = Twist { v: Vector3::new(v, 0.0, 0.0), w: Vector3::new(0.0, 0.0, w) };
        for t in [0.0, 0.01, 0.05, 0.1, 1.0, 3.0] {
            let m = tw.motion(t);
            let (x, y) = (v / w * (w * t).sin(), v / w * (1.0 - (w * t).cos()));
            let e = (m.translation.vector - Vector3::new(x, y, 0.0)).norm();
            assert!(e < 1e-12 && (m.rotation.angle() - w * t).abs() < 1e-12, "t {t}: {e}");
        }
        let cases = [
            Isometry3::new(Vector3::new(0.3, -0.1, 0.05), Vector3::new(0.1, -0.2, 0.7)),
            Isometry3::new(Vector3::new(0.1, 0.0, 0.0), Vector3::new(0.0, 0.0, 1e-7)),
            Isometry3::new(Vector3::new(-2.0, 1.0, 0.5), Vector3::new(0.0, 0.0, 2.5)),
            Isometry3::new(Vector3::new(0.2, 0.0, 0.0), Vector3::zeros()),
        ];
        for d in cases {
            let back = Twist::from_motion(&d, 0.1).motion(0.1);
            let (et, er) =
                ((back.translation.vector - d.translation.vector).norm(), back.rotation.angle_to(&d.rotation));
            assert!(et < 1e-12 && er < 1e-12, "{d}: {et} m, {er} rad");
        }
        assert_eq!(Twist::from_motion(&cases[0], 0.0), Twist::default());
    }
}
