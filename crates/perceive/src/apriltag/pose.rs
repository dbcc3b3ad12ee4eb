//! The 6-DoF pose of a detected tag from a pinhole camera: an initial pose from the
//! homography (K⁻¹H = [s·r1, s·r2, t] up to scale), refined by Gauss-Newton on the four
//! corners' reprojection error.
//!
//! Frames, as the reference library's `estimate_tag_pose`: the camera's x right, y down,
//! z forward; the tag's origin at its centre, x right and y down its bitmap, z into the
//! tag (away from a camera that sees it), so a tag facing the camera squarely has the
//! identity rotation. The planar-pose ambiguity (two minima for small, frontal tags) is
//! not resolved: the refinement starts from the homography's pose and keeps its minimum.

use super::TagDetection;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Pinhole intrinsics in pixels (the pixel convention of [`TagDetection`]: the centre of
/// pixel (x, y) is at (x + 0.5, y + 0.5)).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x.
    pub fx: f64,
    /// Focal length along y.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
}

/// A tag's pose in the camera frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TagPose {
    /// Rotation tag → camera, row-major.
    pub rotation: [[f64; 3]; 3],
    /// The tag's centre in the camera frame (m).
    pub translation: [f64; 3],
    /// RMS reprojection error of the four corners (px).
    pub rms_px: f64,
}

impl TagPose {
    /// Distance from the camera to the tag's centre (m).
    pub fn distance_m(&self) -> f64 {
        let [x, y, z] = self.translation;
        (x * x + y * y + z * z).sqrt()
    }

    /// Horizontal angle of the tag's centre from the optical axis, positive to the right
    /// (degrees).
    pub fn bearing_deg(&self) -> f64 {
        self.translation[0].atan2(self.translation[2]).to_degrees()
    }

    /// The tag's turn about the camera's vertical axis: 0 when it faces the camera
    /// squarely, positive when its right edge is farther away (degrees).
    pub fn yaw_deg(&self) -> f64 {
        // The tag's z axis in the camera frame, projected on the camera's x-z plane.
        let z = [self.rotation[0][2], self.rotation[2][2]];
        z[0].atan2(z[1]).to_degrees()
    }
}

/// A rotation matrix, row-major.
type Rot = [[f64; 3]; 3];

fn mat_vec(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2])
}

fn mat_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    a.map(|v| v * s)
}

/// Rodrigues: the rotation of axis-angle `w`.
fn exp_so3(w: [f64; 3]) -> [[f64; 3]; 3] {
    let th = norm(w);
    let k = if th < 1e-12 { [0.0; 3] } else { scale(w, 1.0 / th) };
    let (s, c) = th.sin_cos();
    let kx = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
    let kx2 = mat_mul(&kx, &kx);
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = f64::from(u8::from(i == j)) + s * kx[i][j] + (1.0 - c) * kx2[i][j];
        }
    }
    r
}

/// The tag's 6-DoF pose from its detection, the camera's intrinsics and the tag's size
/// (the side of its black border, m).
pub fn tag_pose(det: &TagDetection, k: &Intrinsics, tag_size_m: f64) -> Result<TagPose> {
    if !(k.fx > 0.0 && k.fy > 0.0 && k.cx.is_finite() && k.cy.is_finite()) {
        return Err(Error::Setting {
            name: "intrinsics",
            value: format!("{k:?}"),
            expected: "fx, fy > 0 and a finite principal point",
        });
    }
    if !(tag_size_m > 0.0 && tag_size_m.is_finite()) {
        return Err(Error::Setting { name: "tag size", value: tag_size_m.to_string(), expected: "> 0 m" });
    }
    let s = tag_size_m / 2.0;
    let h = &det.homography;
    // K⁻¹ H, column by column.
    let kinv = |v: [f64; 3]| [(v[0] - k.cx * v[2]) / k.fx, (v[1] - k.cy * v[2]) / k.fy, v[2]];
    let col = |j: usize| kinv([h[0][j], h[1][j], h[2][j]]);
    let (m1, m2, m3) = (col(0), col(1), col(2));
    let mut lambda = (norm(m1) + norm(m2)) / (2.0 * s);
    if !(lambda > 0.0 && lambda.is_finite()) {
        return Err(Error::Setting {
            name: "detection",
            value: format!("homography {h:?}"),
            expected: "a non-degenerate tag",
        });
    }
    if m3[2] < 0.0 {
        lambda = -lambda;
    }
    let r1 = scale(m1, 1.0 / (lambda * s));
    let r2 = scale(m2, 1.0 / (lambda * s));
    let t = scale(m3, 1.0 / lambda);
    // Nearest rotation (Gram-Schmidt, symmetric in r1 and r2).
    let (a, b) = (scale(r1, 1.0 / norm(r1)), scale(r2, 1.0 / norm(r2)));
    let (sum, diff) = ([a[0] + b[0], a[1] + b[1], a[2] + b[2]], [a[0] - b[0], a[1] - b[1], a[2] - b[2]]);
    let (sum, diff) = (scale(sum, 1.0 / norm(sum)), scale(diff, 1.0 / norm(diff)));
    let x = scale([sum[0] + diff[0], sum[1] + diff[1], sum[2] + diff[2]], std::f64::consts::FRAC_1_SQRT_2);
    let y = scale([sum[0] - diff[0], sum[1] - diff[1], sum[2] - diff[2]], std::f64::consts::FRAC_1_SQRT_2);
    let z = cross(x, y);
    let r = [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]];

    const OBJ: [[f64; 2]; 4] = [[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]];
    let residuals = |r: &[[f64; 3]; 3], t: [f64; 3]| -> Option<[f64; 8]> {
        let mut e = [0.0; 8];
        for (i, [u, v]) in OBJ.iter().enumerate() {
            let p = mat_vec(r, [u * s, v * s, 0.0]);
            let p = [p[0] + t[0], p[1] + t[1], p[2] + t[2]];
            if p[2] <= 1e-9 {
                return None;
            }
            e[2 * i] = k.fx * p[0] / p[2] + k.cx - det.corners[i][0];
            e[2 * i + 1] = k.fy * p[1] / p[2] + k.cy - det.corners[i][1];
        }
        Some(e)
    };
    let cost = |e: &[f64; 8]| e.iter().map(|v| v * v).sum::<f64>();
    // Levenberg-Marquardt from the homography's pose and from it turned about the tag's
    // x and y axes: under weak perspective the homography's pose loses the tag's tilt
    // (its sign and size are only seen through perspective), and both tilts are minima.
    let mut best: Option<(Rot, [f64; 3], [f64; 8])> = None;
    for turn in
        [[0.0, 0.0], [0.6, 0.0], [-0.6, 0.0], [0.0, 0.6], [0.0, -0.6], [1.1, 0.0], [-1.1, 0.0], [0.0, 1.1], [0.0, -1.1]]
    {
        let r0 = mat_mul(&r, &exp_so3([turn[0], turn[1], 0.0]));
        let Some(e0) = residuals(&r0, t) else {
            continue;
        };
        let (r1, t1, e1) = refine(r0, t, e0, residuals);
        if best.as_ref().is_none_or(|b| cost(&e1) < cost(&b.2)) {
            best = Some((r1, t1, e1));
        }
    }
    let (r, t, e) = best.ok_or_else(|| Error::Setting {
        name: "detection",
        value: "tag behind the camera".into(),
        expected: "a tag in front of the camera",
    })?;
    Ok(TagPose { rotation: r, translation: t, rms_px: (cost(&e) / 4.0).sqrt() })
}

/// Levenberg-Marquardt on the 8 corner residuals over (rotation increment, translation).
fn refine(
    mut r: Rot,
    mut t: [f64; 3],
    mut e: [f64; 8],
    residuals: impl Fn(&Rot, [f64; 3]) -> Option<[f64; 8]>,
) -> (Rot, [f64; 3], [f64; 8]) {
    let cost = |e: &[f64; 8]| e.iter().map(|v| v * v).sum::<f64>();
    let mut mu = 1e-3;
    for _ in 0..50 {
        // Numerical Jacobian (forward differences).
        let mut jac = [[0.0; 6]; 8];
        const D: f64 = 1e-7;
        for p in 0..6 {
            let mut w = [0.0; 3];
            let mut tt = t;
            if p < 3 {
                w[p] = D;
            } else {
                tt[p - 3] += D;
            }
            let Some(e2) = residuals(&mat_mul(&exp_so3(w), &r), tt) else {
                return (r, t, e);
            };
            for i in 0..8 {
                jac[i][p] = (e2[i] - e[i]) / D;
            }
        }
        let mut a = [[0.0; 7]; 6];
        for i in 0..6 {
            for j in 0..6 {
                a[i][j] = (0..8).map(|n| jac[n][i] * jac[n][j]).sum();
            }
            a[i][6] = -(0..8).map(|n| jac[n][i] * e[n]).sum::<f64>();
        }
        let mut improved = false;
        while mu < 1e8 {
            let mut damped = a;
            for (i, row) in damped.iter_mut().enumerate() {
                row[i] += mu * (1.0 + a[i][i]);
            }
            let Some(d) = super::decode::solve_augmented(damped, 1e-15) else {
                mu *= 10.0;
                continue;
            };
            let rr = mat_mul(&exp_so3([d[0], d[1], d[2]]), &r);
            let tt = [t[0] + d[3], t[1] + d[4], t[2] + d[5]];
            match residuals(&rr, tt) {
                Some(e2) if cost(&e2) < cost(&e) => {
                    let gain = cost(&e) - cost(&e2);
                    r = rr;
                    t = tt;
                    e = e2;
                    mu = (mu / 10.0).max(1e-9);
                    improved = gain > 1e-14;
                    break;
                }
                _ => mu *= 10.0,
            }
        }
        if !improved {
            break;
        }
    }
    (r, t, e)
}
