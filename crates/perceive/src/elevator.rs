//! Where the elevator is (seed paper IV.C.1, Fig. 6, eq. 9-10): a camera's per-pixel labels
//! (a segmentation network's output: `elevator_door`, `robot`) fused with the 3D LiDAR.
//!
//! Each LiDAR return (in the base frame) is moved into the camera's frame and put on the
//! image by the inverse of eq. (9)-(10) (`u = w/2 · (1 + x / (z tan(θ/2)))`, likewise `v`
//! with α); the returns that land on pixels of the class form its 3D region of interest
//! (with [`Roi::BoundingBox`], the returns inside the mask's bounding box: the YOLO-style
//! box the paper argues against). The ROI's returns are clustered (Euclidean, single
//! linkage) and the largest cluster's centre is the class's position: `P_elev` for the
//! door, `P_reflected_robot` for the robot seen in a mirror door.
//!
//! The mirror rule: a mirror anywhere shows the robot to itself, so a detection counts as
//! an elevator only when the mirror it is seen in is within a set distance of an elevator
//! node of the integrated navigation map ([`mirror_rule`]; where the mirror is, from the
//! reflection's returns: [`mirror_at`]).

use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// The label of elevator-door pixels in a mask.
pub const LABEL_ELEVATOR_DOOR: u8 = 1;
/// The label of pixels showing the robot itself (in a mirror).
pub const LABEL_ROBOT: u8 = 2;

/// A camera as eq. (9)-(10) see it: image size, fields of view, and its pose on the base.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FovCamera {
    /// Image width `w` (px).
    pub width: usize,
    /// Image height `h` (px).
    pub height: usize,
    /// Horizontal field of view θ (degrees).
    pub hfov_deg: f64,
    /// Vertical field of view α (degrees).
    pub vfov_deg: f64,
    /// Rotation camera → base (row-major; the camera's x right, y down, z forward).
    pub rotation: [[f64; 3]; 3],
    /// The camera's origin in the base frame (m).
    pub translation: [f64; 3],
}

impl FovCamera {
    /// A level camera at `[x, y, z]` on the base looking along `yaw` (rad from the base's
    /// x axis, counter-clockwise).
    pub fn level(width: usize, height: usize, hfov_deg: f64, vfov_deg: f64, position: [f64; 3], yaw: f64) -> FovCamera {
        let (s, c) = yaw.sin_cos();
        // Columns: the camera's x (right), y (down), z (forward) in the base frame.
        let (x, y, z) = ([s, -c, 0.0], [0.0, 0.0, -1.0], [c, s, 0.0]);
        FovCamera {
            width,
            height,
            hfov_deg,
            vfov_deg,
            rotation: [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]],
            translation: position,
        }
    }

    /// [`FovCamera::level`] for a pinhole camera of focal lengths `fx`, `fy` (px): its
    /// fields of view are `2·atan(width / 2 / fx)` and `2·atan(height / 2 / fy)`.
    pub fn pinhole(width: usize, height: usize, fx: f64, fy: f64, position: [f64; 3], yaw: f64) -> FovCamera {
        let fov = |n: usize, f: f64| 2.0 * (n as f64 / 2.0 / f).atan().to_degrees();
        FovCamera::level(width, height, fov(width, fx), fov(height, fy), position, yaw)
    }

    /// Checks the geometry.
    pub fn validate(&self) -> Result<()> {
        let fov = |v: f64| v > 0.0 && v < 180.0;
        if self.width == 0 || self.height == 0 || !fov(self.hfov_deg) || !fov(self.vfov_deg) {
            return Err(Error::Setting {
                name: "camera",
                value: format!("{}×{} px, {}° × {}°", self.width, self.height, self.hfov_deg, self.vfov_deg),
                expected: "a non-empty image and fields of view in (0, 180)°",
            });
        }
        Ok(())
    }

    /// Eq. (9)-(10): the point of pixel position `(u, v)` at depth `z_cam` (camera frame).
    pub fn unproject(&self, u: f64, v: f64, z_cam: f64) -> [f64; 3] {
        let (w, h) = (self.width as f64, self.height as f64);
        let (tx, ty) = self.half_tans();
        [tx * (2.0 * u - w) / w * z_cam, ty * (2.0 * v - h) / h * z_cam, z_cam]
    }

    /// `tan(θ/2)` and `tan(α/2)`.
    fn half_tans(&self) -> (f64, f64) {
        ((self.hfov_deg.to_radians() / 2.0).tan(), (self.vfov_deg.to_radians() / 2.0).tan())
    }

    /// The inverse of eq. (9)-(10): where a base-frame point lands on the image (pixel
    /// position, continuous), or `None` behind the camera.
    pub fn project(&self, p_base: [f64; 3]) -> Option<[f64; 2]> {
        self.project_with(p_base, self.half_tans())
    }

    /// [`FovCamera::project`] with [`FovCamera::half_tans`] computed once for many points.
    fn project_with(&self, p_base: [f64; 3], (tx, ty): (f64, f64)) -> Option<[f64; 2]> {
        let d = [p_base[0] - self.translation[0], p_base[1] - self.translation[1], p_base[2] - self.translation[2]];
        let r = &self.rotation;
        // Camera = Rᵀ · (p - t).
        let c = [0, 1, 2].map(|j| r[0][j] * d[0] + r[1][j] * d[1] + r[2][j] * d[2]);
        if c[2] <= 1e-6 {
            return None;
        }
        let (w, h) = (self.width as f64, self.height as f64);
        Some([w / 2.0 * (1.0 + c[0] / (c[2] * tx)), h / 2.0 * (1.0 + c[1] / (c[2] * ty))])
    }
}

/// How the image detection selects LiDAR returns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Roi {
    /// Returns on pixels of the class (the paper's choice).
    Mask,
    /// Returns inside the bounding box of the class's pixels (an object detector's box).
    BoundingBox,
}

/// Settings of the fusion.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FusionOptions {
    /// Which returns the detection selects.
    pub roi: Roi,
    /// Returns closer than this are one cluster (m).
    pub link_m: f64,
    /// Fewest returns of a cluster that counts.
    pub min_points: usize,
    /// Fewest pixels of a class that count as a detection.
    pub min_pixels: usize,
    /// Returns lower than this above the floor are ground, not door (m, base frame z).
    pub min_height_m: f64,
    /// ... and higher than this are ceiling (m).
    pub max_height_m: f64,
    /// Returns farther than this from the camera are ignored (m).
    pub max_range_m: f64,
}

impl Default for FusionOptions {
    fn default() -> Self {
        FusionOptions {
            roi: Roi::Mask,
            link_m: 0.15,
            min_points: 8,
            min_pixels: 200,
            min_height_m: 0.1,
            max_height_m: 2.2,
            max_range_m: 8.0,
        }
    }
}

impl FusionOptions {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, value: f64, expected: &'static str| {
            Err(Error::Setting { name, value: value.to_string(), expected })
        };
        if !(self.link_m > 0.0 && self.link_m < 5.0) {
            return bad("link_m", self.link_m, "in (0, 5) m");
        }
        if !(self.max_range_m > 0.0 && self.max_range_m.is_finite()) {
            return bad("max_range_m", self.max_range_m, "> 0 m");
        }
        if self.min_height_m.is_nan() || self.max_height_m.is_nan() || self.min_height_m >= self.max_height_m {
            return bad("max_height_m", self.max_height_m, "above min_height_m");
        }
        if self.min_points == 0 {
            return bad("min_points", 0.0, "at least 1");
        }
        Ok(())
    }
}

/// Where one class is.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Located {
    /// The largest cluster's centre (base frame, m).
    pub centre: [f64; 3],
    /// Returns in that cluster.
    pub points: usize,
    /// Returns in the region of interest.
    pub roi_points: usize,
    /// Pixels of the class.
    pub pixels: usize,
}

/// The returns of `points` (base frame) that the class `class` of `mask` selects, by
/// `o.roi`, within the height band and range.
fn roi_points(
    points: &[[f64; 3]],
    mask: &[u8],
    cam: &FovCamera,
    class: u8,
    o: &FusionOptions,
) -> (Vec<[f64; 3]>, usize) {
    let (w, h) = (cam.width, cam.height);
    let mut pixels = 0;
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0usize, 0usize);
    for (i, &l) in mask.iter().enumerate() {
        if l == class {
            pixels += 1;
            let (x, y) = (i % w, i / w);
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if pixels < o.min_pixels.max(1) {
        return (Vec::new(), pixels);
    }
    let t = cam.translation;
    let tans = cam.half_tans();
    let sel = points
        .iter()
        .filter(|p| p.iter().all(|v| v.is_finite()) && p[2] >= o.min_height_m && p[2] <= o.max_height_m)
        .filter(|p| ((p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2) + (p[2] - t[2]).powi(2)).sqrt() <= o.max_range_m)
        .filter(|p| {
            let Some([u, v]) = cam.project_with(**p, tans) else {
                return false;
            };
            if !(u >= 0.0 && v >= 0.0 && u < w as f64 && v < h as f64) {
                return false;
            }
            let (px, py) = (u as usize, v as usize);
            match o.roi {
                Roi::Mask => mask[py * w + px] == class,
                Roi::BoundingBox => px >= x0 && px <= x1 && py >= y0 && py <= y1,
            }
        })
        .copied()
        .collect();
    (sel, pixels)
}

/// Single-linkage Euclidean clusters of `pts` (link `link`), largest first.
fn clusters(pts: &[[f64; 3]], link: f64) -> Vec<Vec<usize>> {
    let key = |p: &[f64; 3]| [0, 1, 2].map(|k| (p[k] / link).floor() as i64);
    let mut grid: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    for (i, p) in pts.iter().enumerate() {
        grid.entry(key(p)).or_default().push(i);
    }
    let mut seen = vec![false; pts.len()];
    let mut out: Vec<Vec<usize>> = Vec::new();
    for start in 0..pts.len() {
        if seen[start] {
            continue;
        }
        seen[start] = true;
        let mut cluster = vec![start];
        let mut k = 0;
        while k < cluster.len() {
            let p = pts[cluster[k]];
            let c = key(&p);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let Some(cell) = grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) else {
                            continue;
                        };
                        for &j in cell {
                            if !seen[j] {
                                let q = pts[j];
                                if (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2) <= link * link
                                {
                                    seen[j] = true;
                                    cluster.push(j);
                                }
                            }
                        }
                    }
                }
            }
            k += 1;
        }
        out.push(cluster);
    }
    // Largest first; equal sizes by their first point (deterministic).
    out.sort_by(|a, b| b.len().cmp(&a.len()).then(a[0].cmp(&b[0])));
    out
}

/// Where class `class` of `mask` (the camera's `width × height` labels) is, from the LiDAR
/// returns `points` in the base frame: the centre of the largest cluster of its region of
/// interest or, given `near` (base frame `[x, y]`: where the map expects it, e.g. the
/// allocated car's node), of the cluster nearest to that among those of `min_points` or
/// more (two doors of a bank in one view). `None` when too few pixels or returns.
pub fn locate(
    points: &[[f64; 3]],
    mask: &[u8],
    cam: &FovCamera,
    class: u8,
    o: &FusionOptions,
    near: Option<[f64; 2]>,
) -> Result<Option<Located>> {
    cam.validate()?;
    o.validate()?;
    if mask.len() != cam.width * cam.height {
        return Err(Error::Setting {
            name: "mask",
            value: format!("{} labels", mask.len()),
            expected: "width × height labels",
        });
    }
    let (roi, pixels) = roi_points(points, mask, cam, class, o);
    let centre = |c: &[usize]| {
        let n = c.len() as f64;
        [0, 1, 2].map(|k| c.iter().map(|&i| roi[i][k]).sum::<f64>() / n)
    };
    let found: Vec<(usize, [f64; 3])> = clusters(&roi, o.link_m)
        .into_iter()
        .take_while(|c| c.len() >= o.min_points)
        .map(|c| (c.len(), centre(&c)))
        .collect();
    let pick = match near {
        None => found.first(),
        Some(q) => found.iter().min_by(|a, b| {
            let d = |p: &[f64; 3]| (p[0] - q[0]).hypot(p[1] - q[1]);
            d(&a.1).total_cmp(&d(&b.1))
        }),
    };
    Ok(pick.map(|&(n, c)| Located { centre: c, points: n, roi_points: roi.len(), pixels }))
}

/// The mirror rule: whether `reflected_robot` (map frame, `[x, y]`) is within `radius_m`
/// of one of `elevator_nodes` (map frame).
pub fn mirror_rule(reflected_robot: [f64; 2], elevator_nodes: &[[f64; 2]], radius_m: f64) -> bool {
    elevator_nodes.iter().any(|n| (n[0] - reflected_robot[0]).hypot(n[1] - reflected_robot[1]) <= radius_m)
}

/// Where the mirror that shows the robot to itself may be, from the fused reflection `r`
/// (base frame): on the surface the LiDAR returns from (polished metal that reflects
/// light but returns the laser, as landing doors do: the reflection lies on it), or half
/// way to it (a mirror to the laser too, as a mirror car's walls are: the returns lie as
/// far behind the mirror as the robot stands before it).
pub fn mirror_at(r: [f64; 3]) -> [[f64; 3]; 2] {
    [r, [r[0] / 2.0, r[1] / 2.0, r[2]]]
}

/// An elevator detection from one camera image's labels and a LiDAR sweep.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ElevatorDetection {
    /// The door (`P_elev`), base frame.
    pub p_elev: Option<Located>,
    /// The robot seen in a mirror (`P_reflected_robot`), base frame.
    pub p_reflected_robot: Option<Located>,
    /// The mirror rule held: the reflection is near an elevator node (or no reflection was
    /// seen and the door was, as through an open, non-mirror doorway).
    pub accepted: bool,
}

/// What the map says around the robot, for [`detect_elevator`].
#[derive(Clone, Debug, PartialEq)]
pub struct MapContext {
    /// The robot's pose `[x, y, yaw]` on the floor's map.
    pub base_in_map: [f64; 3],
    /// The map's elevator nodes on this floor (map frame).
    pub elevator_nodes: Vec<[f64; 2]>,
    /// The mirror rule's distance (m).
    pub mirror_radius_m: f64,
    /// The node of the car the robot waits for, if one was allocated (map frame): of two
    /// doors in view, the one nearer to it is `P_elev`.
    pub target: Option<[f64; 2]>,
}

/// Both classes located and the mirror rule applied.
pub fn detect_elevator(
    points: &[[f64; 3]],
    mask: &[u8],
    cam: &FovCamera,
    o: &FusionOptions,
    map: &MapContext,
) -> Result<ElevatorDetection> {
    let [bx, by, yaw] = map.base_in_map;
    let (s, c) = yaw.sin_cos();
    let to_map = |p: [f64; 3]| [bx + c * p[0] - s * p[1], by + s * p[0] + c * p[1]];
    let to_base = |q: [f64; 2]| [c * (q[0] - bx) + s * (q[1] - by), -s * (q[0] - bx) + c * (q[1] - by)];
    let near = map.target.map(to_base);
    let p_elev = locate(points, mask, cam, LABEL_ELEVATOR_DOOR, o, near)?;
    let p_reflected_robot = locate(points, mask, cam, LABEL_ROBOT, o, near)?;
    let (elevator_nodes, mirror_radius_m) = (&map.elevator_nodes, map.mirror_radius_m);
    let accepted = match (&p_reflected_robot, &p_elev) {
        (Some(r), _) => mirror_at(r.centre).iter().any(|&m| mirror_rule(to_map(m), elevator_nodes, mirror_radius_m)),
        (None, Some(e)) => mirror_rule(to_map(e.centre), elevator_nodes, mirror_radius_m),
        (None, None) => false,
    };
    Ok(ElevatorDetection { p_elev, p_reflected_robot, accepted })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq_9_10_round_trip() {
        let cam = FovCamera::level(640, 480, 90.0, 73.74, [0.36, 0.0, 0.8], 0.3);
        for (u, v, z) in [(0.5, 0.5, 1.0), (320.0, 240.0, 3.0), (600.2, 17.9, 7.5)] {
            let c = cam.unproject(u, v, z);
            // Camera → base.
            let r = &cam.rotation;
            let p = [0, 1, 2].map(|i| r[i][0] * c[0] + r[i][1] * c[1] + r[i][2] * c[2] + cam.translation[i]);
            let [u2, v2] = cam.project(p).unwrap();
            assert!((u2 - u).abs() < 1e-9 && (v2 - v).abs() < 1e-9, "{u2} {v2}");
        }
        // The image centre looks along the yaw, level.
        let c = cam.unproject(320.0, 240.0, 2.0);
        assert_eq!(c, [0.0, 0.0, 2.0]);
    }

    #[test]
    fn a_wall_of_points_behind_a_mask_is_located() {
        let cam = FovCamera::level(64, 48, 90.0, 73.74, [0.0, 0.0, 1.0], 0.0);
        // A plane 2 m ahead, points every 5 cm; the mask marks the middle third.
        let mut pts = Vec::new();
        for i in -40..=40 {
            for j in 2..=40 {
                pts.push([2.0, i as f64 * 0.05, j as f64 * 0.05]);
            }
        }
        let mut mask = vec![0u8; 64 * 48];
        for y in 0..48 {
            for x in 24..40 {
                mask[y * 64 + x] = LABEL_ELEVATOR_DOOR;
            }
        }
        let o = FusionOptions { min_pixels: 10, ..FusionOptions::default() };
        let l = locate(&pts, &mask, &cam, LABEL_ELEVATOR_DOOR, &o, None).unwrap().unwrap();
        // Columns 24..40 of 64 at 2 m: y from -(40-32)/32·2 to (32-24)/32·2 → centred on 0.
        assert!(l.centre[0] > 1.99 && l.centre[0] < 2.01, "{:?}", l.centre);
        assert!(l.centre[1].abs() < 0.05, "{:?}", l.centre);
        assert!(locate(&pts, &mask, &cam, LABEL_ROBOT, &o, None).unwrap().is_none());
        assert!(locate(&pts, &mask[1..], &cam, LABEL_ROBOT, &o, None).is_err());
        assert!(mirror_rule([1.0, 1.0], &[[1.5, 1.5]], 1.0));
        assert!(!mirror_rule([1.0, 1.0], &[[3.0, 1.0]], 1.0));
        // Returns 5.2 m ahead, behind a laser mirror 2.8 m ahead: the mirror is half way.
        assert_eq!(mirror_at([5.2, 0.4, 0.6]), [[5.2, 0.4, 0.6], [2.6, 0.2, 0.6]]);
    }
}
