//! The few pose helpers every crate needs, in one place: a planar isometry from x, y, z and
//! yaw, an isometry's yaw, angle wrapping, and the row-major 4×4 that map manifests and
//! `truth.json` store transforms as.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// The isometry at `(x, y, z)` turned by `yaw` (rad) about z.
pub fn planar(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw))
}

/// `[x, y, yaw]` of an isometry (its yaw about z; roll and pitch dropped).
pub fn xy_yaw(t: &Isometry3<f64>) -> [f64; 3] {
    let (_, _, yaw) = t.rotation.euler_angles();
    [t.translation.vector.x, t.translation.vector.y, yaw]
}

/// `a` wrapped into `[-π, π)` (rad).
pub fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// The isometry of a row-major homogeneous 4×4 (its rotation block taken to the nearest
/// rotation; check rigidity first where the matrix comes from a file).
pub fn from_rows(m: &[[f64; 4]; 4]) -> Isometry3<f64> {
    let r = Matrix3::from_fn(|i, j| m[i][j]);
    let rot = Rotation3::from_matrix(&r);
    Isometry3::from_parts(Translation3::new(m[0][3], m[1][3], m[2][3]), rot.into())
}

/// The row-major homogeneous 4×4 of an isometry.
pub fn to_rows(t: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let h = t.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| h[(r, c)]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_round_trip_and_yaw_reads_back() {
        let t = planar(1.0, -2.0, 3.5, 2.5);
        let back = from_rows(&to_rows(&t));
        assert!((back.translation.vector - t.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&t.rotation) < 1e-12);
        let p = xy_yaw(&t);
        assert!((p[0] - 1.0).abs() < 1e-12 && (p[1] + 2.0).abs() < 1e-12 && (p[2] - 2.5).abs() < 1e-12);
        assert!((wrap(3.0 * std::f64::consts::PI) + std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap(-0.5) + 0.5).abs() < 1e-12);
    }
}
