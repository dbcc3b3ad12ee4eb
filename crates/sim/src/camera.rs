//! Cameras on the robot: pinhole models rendering 8-bit grayscale images of the world by
//! ray casting, with the world's light (the docking station's blackout curtains make it
//! dark), mirrors (the car walls above the kick plate, and the landing doors of mirror
//! banks and polished walls, in which the robot sees itself: seed paper Fig. 6), the docking markers as real
//! tag36h11 bitmaps, blur and sensor noise; and per-pixel label masks, the ground truth a
//! segmentation network is trained to give, with an error model of what such a network
//! gets wrong.
//!
//! Frames: the camera's x right, y down, z forward (its optical axis, level, at the mount's
//! yaw on the base). Pixel (u, v) covers [u, u+1) × [v, v+1); its centre's ray is
//! `((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1)`.

use crate::raycast::{Column, FanHit, Scene, Surface, ray_segment};
use crate::rng::{fast_normal, hash_uniform, mix};
use crate::spec::MarkerSpec;
use rayon::prelude::*;

/// The robot's body as the cameras see it (and its reflection): a box `[length, width,
/// height]` (m) centred on the base's origin, standing on the floor.
pub const ROBOT_BODY_M: [f64; 3] = [0.7, 0.5, 1.1];
/// Illuminance in the building outside the docking station (lx).
pub const BUILDING_LUX: f64 = 300.0;
/// Height of the car doorways the labels mark (m).
pub const DOOR_HEIGHT_M: f64 = 2.1;
/// Farthest a camera ray goes (m).
const REACH_M: f64 = 100.0;

/// Per-pixel labels of a [`CameraImage`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Label {
    /// Anything else.
    Background = 0,
    /// The first surface is a landing door of a car, or the ray enters a car through its
    /// open doorway.
    ElevatorDoor = 1,
    /// The ray meets the robot's own body after a mirror bounce.
    Robot = 2,
}

/// A pinhole camera on the robot.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraModel {
    /// Preset name.
    pub name: String,
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// Focal length along x (px).
    pub fx: f64,
    /// Focal length along y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
    /// Mount `[x forward, y left, z above the floor, yaw]` on the base (m, rad); the
    /// optical axis is level.
    pub mount: [f64; 4],
    /// Illuminance at which a white wall facing the camera reaches full scale at gain 1
    /// (lx): the base exposure.
    pub full_scale_lux: f64,
    /// Auto-exposure: the gain rises until the image's mean reaches `target_mean` (0-1 of
    /// full scale), but no higher than this; the sensor noise is added after the gain, so
    /// a dark scene (the docking station) comes out darker and noisier, not black.
    pub max_gain: f64,
    /// The mean the auto-exposure aims at (0-1).
    pub target_mean: f64,
    /// Sensor noise, 1σ (gray levels).
    pub noise_sigma: f64,
    /// Optical blur, Gaussian σ (px; 0: none).
    pub blur_sigma_px: f64,
    /// Mirror reflections followed.
    pub bounces: usize,
    /// Rays per pixel side: `n × n` samples averaged over the pixel's area (1: one ray
    /// through the centre, edges fall on pixel boundaries; 2 or 3: edges at their sub-pixel
    /// place, as a sensor's pixel integrates light, at n² the cost).
    pub supersample: usize,
}

impl CameraModel {
    /// 640 × 480, 90° horizontal field of view, 0.8 m above the floor at the front of the
    /// body, looking ahead.
    pub fn front() -> CameraModel {
        CameraModel {
            name: "front".into(),
            width: 640,
            height: 480,
            fx: 320.0,
            fy: 320.0,
            cx: 320.0,
            cy: 240.0,
            mount: [ROBOT_BODY_M[0] / 2.0 + 0.01, 0.0, 0.8, 0.0],
            full_scale_lux: 400.0,
            max_gain: 16.0,
            target_mean: 0.35,
            noise_sigma: 2.0,
            blur_sigma_px: 0.5,
            bounces: 2,
            supersample: 1,
        }
    }

    /// The same at the back, looking back.
    pub fn rear() -> CameraModel {
        CameraModel {
            name: "rear".into(),
            mount: [-(ROBOT_BODY_M[0] / 2.0 + 0.01), 0.0, 0.8, std::f64::consts::PI],
            ..CameraModel::front()
        }
    }

    /// The same on the left side, looking left.
    pub fn left() -> CameraModel {
        CameraModel {
            name: "left".into(),
            mount: [0.0, ROBOT_BODY_M[1] / 2.0 + 0.01, 0.8, std::f64::consts::FRAC_PI_2],
            ..CameraModel::front()
        }
    }

    /// The same on the right side, looking right.
    pub fn right() -> CameraModel {
        CameraModel {
            name: "right".into(),
            mount: [0.0, -(ROBOT_BODY_M[1] / 2.0 + 0.01), 0.8, -std::f64::consts::FRAC_PI_2],
            ..CameraModel::front()
        }
    }

    /// The four cameras of the paper's robot: front, rear, left, right.
    pub fn robot_set() -> [CameraModel; 4] {
        [CameraModel::front(), CameraModel::rear(), CameraModel::left(), CameraModel::right()]
    }

    /// The camera's pose in the building: origin and the world directions of its x, y, z
    /// axes, for the base at `base` (`[x, y, yaw]`) on a floor at `floor_z`.
    pub fn frame(&self, base: [f64; 3], floor_z: f64) -> ([f64; 3], [[f64; 3]; 3]) {
        let (s, c) = base[2].sin_cos();
        let o = [
            base[0] + c * self.mount[0] - s * self.mount[1],
            base[1] + s * self.mount[0] + c * self.mount[1],
            floor_z + self.mount[2],
        ];
        let yaw = base[2] + self.mount[3];
        let (sy, cy) = yaw.sin_cos();
        let z = [cy, sy, 0.0];
        let x = [sy, -cy, 0.0];
        let y = [0.0, 0.0, -1.0];
        (o, [x, y, z])
    }

    /// The camera as eq. (9)-(10) and the elevator detection see it.
    pub fn fov_camera(&self) -> storey_perceive::elevator::FovCamera {
        let [x, y, z, yaw] = self.mount;
        storey_perceive::elevator::FovCamera::pinhole(self.width, self.height, self.fx, self.fy, [x, y, z], yaw)
    }

    /// Its pinhole intrinsics (for a marker's pose).
    pub fn intrinsics(&self) -> storey_perceive::apriltag::Intrinsics {
        storey_perceive::apriltag::Intrinsics { fx: self.fx, fy: self.fy, cx: self.cx, cy: self.cy }
    }

    /// Where a building point appears in the image (px), or `None` behind the camera.
    pub fn project(&self, base: [f64; 3], floor_z: f64, p: [f64; 3]) -> Option<[f64; 2]> {
        let (o, [x, y, z]) = self.frame(base, floor_z);
        let d = [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
        let dot = |a: [f64; 3]| a[0] * d[0] + a[1] * d[1] + a[2] * d[2];
        let (cx, cy, cz) = (dot(x), dot(y), dot(z));
        (cz > 1e-9).then(|| [self.fx * cx / cz + self.cx, self.fy * cy / cz + self.cy])
    }

    fn validate(&self) -> crate::Result<()> {
        let ok = self.width > 0
            && self.height > 0
            && self.width <= 8192
            && self.height <= 8192
            && self.fx > 0.0
            && self.fy > 0.0
            && self.cx.is_finite()
            && self.cy.is_finite()
            && self.mount.iter().all(|v| v.is_finite())
            && self.full_scale_lux > 0.0
            && self.max_gain >= 1.0
            && self.max_gain <= 1000.0
            && self.target_mean > 0.0
            && self.target_mean < 1.0
            && self.noise_sigma >= 0.0
            && (0.0..=10.0).contains(&self.blur_sigma_px)
            && self.bounces <= 8
            && (1..=8).contains(&self.supersample);
        if ok {
            Ok(())
        } else {
            Err(crate::Error::Request(format!(
                "camera `{}`: width and height 1-8192, fx, fy, full_scale_lux > 0, max_gain 1-1000, target_mean in (0, 1), noise ≥ 0, blur 0-10 px, bounces ≤ 8, supersample 1-8 (got {self:?})",
                self.name
            )))
        }
    }
}

/// A rendered image with its label mask.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraImage {
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// Gray levels, row-major.
    pub pixels: Vec<u8>,
    /// [`Label`]s as `u8`, row-major (the truth; see [`MaskErrors`] for a network's).
    pub labels: Vec<u8>,
    /// Simulation time of the exposure (s).
    pub stamp: f64,
}

impl CameraImage {
    /// Mean gray level.
    pub fn mean(&self) -> f64 {
        self.pixels.iter().map(|&v| v as f64).sum::<f64>() / self.pixels.len().max(1) as f64
    }

    /// Pixels with label `l`.
    pub fn count(&self, l: Label) -> usize {
        self.labels.iter().filter(|&&v| v == l as u8).count()
    }
}

/// What a segmentation network gets wrong, applied to a true mask (seeded, so the same
/// seed gives the same errors).
#[derive(Clone, Debug, PartialEq)]
pub struct MaskErrors {
    /// Chance that a labelled pixel on the edge of its region is missed (background).
    pub edge_miss: f64,
    /// False blobs per image, each a disc of one label where there is none.
    pub false_blobs: usize,
    /// Radius of a false blob (px).
    pub blob_radius_px: f64,
}

impl Default for MaskErrors {
    fn default() -> Self {
        MaskErrors { edge_miss: 0.3, false_blobs: 2, blob_radius_px: 4.0 }
    }
}

impl MaskErrors {
    /// `labels` (`width` × `height`) as a network with these errors would give them.
    pub fn apply(&self, labels: &[u8], width: usize, height: usize, seed: u64) -> Vec<u8> {
        let mut out = labels.to_vec();
        if width == 0 || labels.len() != width * height {
            return out;
        }
        for y in 0..height {
            for x in 0..width {
                let i = y * width + x;
                let l = labels[i];
                if l == Label::Background as u8 {
                    continue;
                }
                let edge = [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)].iter().any(|&(dx, dy)| {
                    let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                    nx < 0
                        || ny < 0
                        || nx >= width as i64
                        || ny >= height as i64
                        || labels[ny as usize * width + nx as usize] != l
                });
                if edge && hash_uniform(mix(seed ^ (i as u64).wrapping_mul(0x9E37_79B9))) < self.edge_miss {
                    out[i] = Label::Background as u8;
                }
            }
        }
        for b in 0..self.false_blobs as u64 {
            let k = mix(seed ^ 0xB10B ^ (b << 40));
            let cx = hash_uniform(k) * width as f64;
            let cy = hash_uniform(mix(k ^ 1)) * height as f64;
            let label = if hash_uniform(mix(k ^ 2)) < 0.5 { Label::ElevatorDoor } else { Label::Robot };
            let r = self.blob_radius_px;
            for y in (cy - r).max(0.0) as usize..((cy + r).ceil() as usize).min(height) {
                for x in (cx - r).max(0.0) as usize..((cx + r).ceil() as usize).min(width) {
                    if (x as f64 + 0.5 - cx).powi(2) + (y as f64 + 0.5 - cy).powi(2) <= r * r {
                        let i = y * width + x;
                        if out[i] == Label::Background as u8 {
                            out[i] = label as u8;
                        }
                    }
                }
            }
        }
        out
    }
}

/// The simulator's segmentation: the true labels of the images it rendered, with a
/// network's errors ([`MaskErrors`]). Give it each [`CameraImage`] with
/// [`SimSegmenter::saw`] before asking for that image's labels; an image it did not
/// render is an error.
#[derive(Clone, Debug)]
pub struct SimSegmenter {
    /// The error model.
    pub errors: MaskErrors,
    seed: u64,
    frames: u64,
    last: Option<CameraImage>,
}

impl SimSegmenter {
    /// A segmenter with `errors`, seeded.
    pub fn new(errors: MaskErrors, seed: u64) -> SimSegmenter {
        SimSegmenter { errors, seed, frames: 0, last: None }
    }

    /// The image the next [`storey_perceive::Segmenter::segment`] call is about.
    pub fn saw(&mut self, image: &CameraImage) {
        self.last = Some(image.clone());
    }
}

impl storey_perceive::Segmenter for SimSegmenter {
    fn segment(&mut self, image: &storey_perceive::apriltag::GrayImage) -> storey_perceive::Result<Vec<u8>> {
        let Some(last) = self
            .last
            .as_ref()
            .filter(|l| l.width == image.width() && l.height == image.height() && l.pixels == image.data())
        else {
            return Err(storey_perceive::Error::Setting {
                name: "image",
                value: format!("{}×{}", image.width(), image.height()),
                expected: "the image the simulator rendered last (SimSegmenter::saw)",
            });
        };
        self.frames += 1;
        Ok(self.errors.apply(&last.labels, last.width, last.height, mix(self.seed ^ (self.frames << 20))))
    }
}

/// A docking marker as the renderer draws it.
struct Marker {
    /// Centre of the black square (building frame).
    c: [f64; 3],
    /// Unit normal (the way it faces).
    n: [f64; 3],
    /// Unit vector along the bitmap's rows (its right, seen from the front).
    right: [f64; 3],
    /// One bitmap cell (m): the black square is 8 cells.
    cell: f64,
    /// The 10 × 10 bitmap, white = true.
    bits: [[bool; 10]; 10],
}

impl Marker {
    fn new(m: &MarkerSpec, floor_z: f64) -> Option<Marker> {
        let bits = storey_perceive::apriltag::tag_bitmap(m.id).ok()?;
        let (s, c) = m.facing_deg.to_radians().sin_cos();
        // 2 mm in front of the wall it hangs on.
        let n = [c, s, 0.0];
        Some(Marker {
            c: [m.position[0] + 0.002 * c, m.position[1] + 0.002 * s, floor_z + m.position[2]],
            n,
            right: [-s, c, 0.0],
            cell: m.size_m / 8.0,
            bits,
        })
    }

    /// Distance along the ray to the marker and its albedo there.
    fn hit(&self, o: [f64; 3], d: [f64; 3]) -> Option<(f64, f64)> {
        let dn = dot(d, self.n);
        if dn >= -1e-9 {
            return None;
        }
        let t = dot(sub(self.c, o), self.n) / dn;
        if t <= 1e-6 {
            return None;
        }
        let p = add(o, scale(d, t));
        let q = sub(p, self.c);
        let col = dot(q, self.right) / self.cell + 5.0;
        let row = -q[2] / self.cell + 5.0;
        if !(0.0..10.0).contains(&col) || !(0.0..10.0).contains(&row) {
            return None;
        }
        Some((t, if self.bits[row as usize][col as usize] { 0.9 } else { 0.04 }))
    }

    /// Whether the plane ray from `o` along `u` passes under or over the marker.
    fn in_column(&self, o: [f64; 3], u: [f64; 2]) -> bool {
        let half = 5.0 * self.cell;
        let a = [self.c[0] - self.right[0] * half, self.c[1] - self.right[1] * half];
        let b = [self.c[0] + self.right[0] * half, self.c[1] + self.right[1] * half];
        ray_segment(a, b, o, u).is_some()
    }
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// Everything the renderer needs of one floor at one moment.
pub(crate) struct View<'a> {
    pub(crate) scene: Scene<'a>,
    /// Open car doorways: the opening between the leaves (building frame).
    pub(crate) openings: Vec<[[f64; 2]; 2]>,
    markers: Vec<Marker>,
    /// The dark area (the docking station) and its light.
    pub(crate) dark: Option<([f64; 4], f64)>,
    /// The robot: `[x, y, yaw]`.
    pub(crate) robot: [f64; 3],
    pub(crate) floor_z: f64,
}

/// What a ray meets first: a surface of the scene or a marker (albedo, normal).
enum Thing {
    Scene(FanHit),
    Marker(f64, [f64; 3]),
}

/// The rays of one image column's sub-rows, top to bottom: plane slope (`tan` of the
/// elevation), and the elevation's cosine and sine.
struct Rows {
    tan: Vec<f64>,
    ce: Vec<f64>,
    se: Vec<f64>,
}

/// One fan's working rows (reused from column to column).
#[derive(Default)]
struct FanBuf {
    tans: Vec<f64>,
    caps: Vec<f64>,
    depth: Vec<f64>,
    what: Vec<u32>,
}

/// Rows of a fan that meet one mirror: the mirror (its column item and plane distance),
/// and each row with its weight.
struct Bounce {
    item: u32,
    s: f64,
    rows: Vec<usize>,
    weight: Vec<f64>,
}

impl<'a> View<'a> {
    /// The view of `scene` with its open doorways, markers and dark area.
    pub(crate) fn new(
        scene: Scene<'a>,
        openings: Vec<[[f64; 2]; 2]>,
        markers: &[MarkerSpec],
        dark: Option<([f64; 4], f64)>,
        robot: [f64; 3],
        floor_z: f64,
    ) -> View<'a> {
        let markers = markers.iter().filter_map(|m| Marker::new(m, floor_z)).collect();
        View { scene, openings, markers, dark, robot, floor_z }
    }

    fn lux_at(&self, p: [f64; 3]) -> f64 {
        match self.dark {
            Some((r, lux)) if p[0] >= r[0] && p[0] <= r[2] && p[1] >= r[1] && p[1] <= r[3] => lux,
            _ => BUILDING_LUX,
        }
    }

    /// Shades rows `rows` (sub-row indices, ascending) of the vertical fan `column`: the
    /// fan from the column's origin along the plane direction `u`, beyond plane distance
    /// `start` (0 for the camera; a mirror's distance for the camera's mirror image). Each
    /// row's first surface (or marker) adds its light, times `weight[j]`, to `gray[k]` and
    /// sets its label; rows that meet a mirror go on, while `bounce < bounces`, as the fan
    /// of the camera's image in that mirror: a vertical mirror keeps each ray's elevation,
    /// so the rays it reflects are again one fan, and every reflection is one more
    /// column traversal, not a cast per ray.
    #[allow(clippy::too_many_arguments)]
    fn fan(
        &self,
        column: &Column,
        u: [f64; 2],
        start: f64,
        (rows, weight): (&[usize], &[f64]),
        geo: &Rows,
        (bounce, bounces): (usize, usize),
        bufs: &mut [FanBuf],
        (gray, label): (&mut [f64], &mut [Label]),
    ) {
        let o = column.origin();
        let Some((buf, deeper)) = bufs.split_first_mut() else { return };
        buf.tans.clear();
        buf.tans.extend(rows.iter().map(|&k| geo.tan[k]));
        buf.caps.clear();
        buf.caps.extend(rows.iter().map(|&k| start + REACH_M * geo.ce[k]));
        self.scene.column_paint(column, &buf.tans, &buf.caps, &mut buf.depth, &mut buf.what);
        let tans = &buf.tans;
        let markers: Vec<&Marker> = self.markers.iter().filter(|m| m.in_column(o, u)).collect();
        // Where the fan crosses an open car doorway (the camera's own rays only).
        let doorways: Vec<f64> = if bounce == 0 {
            self.openings.iter().filter_map(|&[a, b]| ray_segment(a, b, o, u)).collect()
        } else {
            Vec::new()
        };
        let mut bounced: Vec<Bounce> = Vec::new();
        for (j, &k) in rows.iter().enumerate() {
            let (ce, se, tan) = (geo.ce[k], geo.se[k], tans[j]);
            let d = [u[0] * ce, u[1] * ce, se];
            let mut best = column.hit(buf.what[j], buf.depth[j], tan).map(|h| (h.s, Thing::Scene(h)));
            for m in &markers {
                if let Some((t, albedo)) = m.hit(o, d) {
                    let s = t * ce;
                    if s > start + 1e-6 && best.as_ref().is_none_or(|b| s < b.0) {
                        best = Some((s, Thing::Marker(albedo, m.n)));
                    }
                }
            }
            let Some((s, thing)) = best else { continue };
            if bounce == 0 {
                let in_doorway = |sd: f64| sd < s && (0.0..=DOOR_HEIGHT_M).contains(&(o[2] + sd * tan - self.floor_z));
                if doorways.iter().any(|&sd| in_doorway(sd))
                    || matches!(thing, Thing::Scene(FanHit { surface: Surface::LandingDoor(_), .. }))
                {
                    label[k] = Label::ElevatorDoor;
                }
            } else if matches!(thing, Thing::Scene(FanHit { surface: Surface::Body, .. })) {
                // The reflection of the robot wins over the door it is seen in.
                label[k] = Label::Robot;
            }
            let p = [o[0] + u[0] * s, o[1] + u[1] * s, o[2] + s * tan];
            let (albedo, normal, reflect) = match thing {
                Thing::Scene(h) => {
                    let reflect = if h.mirror {
                        0.85
                    } else if h.polished {
                        0.6
                    } else {
                        0.0
                    };
                    (albedo(h.surface, p, self.floor_z), h.normal, reflect)
                }
                Thing::Marker(a, n) => (a, n, 0.0),
            };
            let lambert = 0.35 + 0.65 * dot(normal, d).abs();
            // The light on the side the ray came from (walls are thin).
            let lux = if self.dark.is_some() { self.lux_at(sub(p, scale(d, 0.02))) } else { BUILDING_LUX };
            gray[k] += weight[j] * (1.0 - reflect) * albedo * lambert * lux;
            if reflect == 0.0 || bounce == bounces {
                continue;
            }
            let Thing::Scene(FanHit { item: Some(item), .. }) = thing else { continue };
            let w = weight[j] * reflect;
            match bounced.iter_mut().find(|b| b.item == item) {
                Some(b) => {
                    b.rows.push(k);
                    b.weight.push(w);
                }
                None => bounced.push(Bounce { item, s, rows: vec![k], weight: vec![w] }),
            }
        }
        for b in bounced {
            // The camera's image in the mirror, and the reflected plane direction.
            let n = column.item_normal(b.item);
            let q = [o[0] + u[0] * b.s, o[1] + u[1] * b.s];
            let un = u[0] * n[0] + u[1] * n[1];
            let u2 = [u[0] - 2.0 * un * n[0], u[1] - 2.0 * un * n[1]];
            let o2 = [q[0] - u2[0] * b.s, q[1] - u2[1] * b.s, o[2]];
            let mut mirrored = self.scene.column_from(o2, u2, b.s, b.s + REACH_M);
            if let Some((t0, t1, normal)) = self.scene.body_footprint(o2, u2)
                && t0 > b.s + 1e-6
            {
                let z = [self.floor_z, self.floor_z + ROBOT_BODY_M[2]];
                mirrored.push_solid(t0, t1, z, normal, Surface::Body);
            }
            self.fan(&mirrored, u2, b.s, (&b.rows, &b.weight), geo, (bounce + 1, bounces), deeper, (gray, label));
        }
    }
}

/// The albedo of a surface at building point `p`: tiles on the floor, a dark skirting at
/// the foot of the walls.
fn albedo(s: Surface, p: [f64; 3], floor_z: f64) -> f64 {
    match s {
        Surface::Floor => {
            // floor() is a libm call on baseline x86-64: the tile parity by hand.
            let cell = |v: f64| {
                let i = v as i64;
                if (i as f64) > v { i - 1 } else { i }
            };
            const PER_M: f64 = 1.0 / 0.6;
            if (cell(p[0] * PER_M) + cell(p[1] * PER_M)).rem_euclid(2) == 0 { 0.30 } else { 0.38 }
        }
        Surface::Ceiling => 0.85,
        Surface::Wall => {
            if p[2] - floor_z < 0.1 {
                0.25
            } else {
                0.7
            }
        }
        Surface::LandingDoor(_) => 0.5,
        Surface::Furniture => 0.45,
        Surface::Person => 0.22,
        Surface::Body => 0.55,
    }
}

/// Renders `model`'s image of `view` (the robot at `view.robot`), seeded by `key`.
pub(crate) fn render(model: &CameraModel, view: &View, key: u64) -> crate::Result<(Vec<u8>, Vec<u8>)> {
    model.validate()?;
    let (w, h) = (model.width, model.height);
    let (o, [ax, _, az]) = model.frame(view.robot, view.floor_z);
    // A level camera's image column is one azimuth: its rays are one vertical fan,
    // which shares one plane traversal of the scene (as a LiDAR column's beams do).
    let n = model.supersample;
    let rows = h * n;
    // The rays' offsets below the axis: the same in every column.
    let py: Vec<f64> =
        (0..rows).map(|k| ((k / n) as f64 + ((k % n) as f64 + 0.5) / n as f64 - model.cy) / model.fy).collect();
    let all: Vec<usize> = (0..rows).collect();
    let ones = vec![1.0; rows];
    let kernel = (model.blur_sigma_px > 0.0).then(|| gaussian(model.blur_sigma_px));
    // Column by column (column-major), with the blur's vertical pass while the column
    // is at hand.
    let mut cols = vec![0f32; w * h];
    let mut col_labels = vec![0u8; w * h];
    let scratch = || {
        let geo = Rows { tan: vec![0.0; rows], ce: vec![0.0; rows], se: vec![0.0; rows] };
        let fans: Vec<FanBuf> = (0..=model.bounces).map(|_| FanBuf::default()).collect();
        (geo, fans, vec![0f64; rows], vec![Label::Background; rows], vec![0f32; h], vec![[0u16; 3]; h])
    };
    let columns = cols.par_chunks_mut(h).zip(col_labels.par_chunks_mut(h)).enumerate();
    columns.for_each_init(scratch, |(geo, fans, gray, label, sum, votes), (u, (g, l))| {
        // Votes per label and pixel: the pixel's label is its samples' most common.
        votes.iter_mut().for_each(|v| *v = [0; 3]);
        sum.iter_mut().for_each(|s| *s = 0.0);
        for su in 0..n {
            let px = (u as f64 + (su as f64 + 0.5) / n as f64 - model.cx) / model.fx;
            let horiz = add(scale(ax, px), az);
            let hn2 = horiz[0] * horiz[0] + horiz[1] * horiz[1];
            let hn = hn2.sqrt();
            let plane = [horiz[0] / hn, horiz[1] / hn];
            for (k, &py) in py.iter().enumerate() {
                // The ray `horiz + py·ay` (ay is straight down), normalised.
                let inv = 1.0 / (hn2 + py * py).sqrt();
                geo.ce[k] = hn * inv;
                geo.se[k] = -py * inv;
                geo.tan[k] = -py / hn;
            }
            gray.iter_mut().for_each(|g| *g = 0.0);
            label.iter_mut().for_each(|l| *l = Label::Background);
            let column = view.scene.column(o, plane, REACH_M);
            view.fan(&column, plane, 0.0, (&all, &ones), geo, (0, model.bounces), fans, (gray, label));
            for v in 0..h {
                for k in v * n..(v + 1) * n {
                    sum[v] += (gray[k] / model.full_scale_lux) as f32;
                    votes[v][label[k] as usize] += 1;
                }
            }
        }
        let samples = (n * n) as f32;
        sum.iter_mut().for_each(|x| *x /= samples);
        match &kernel {
            Some(k) => blur_line(sum, g, k),
            None => g.copy_from_slice(sum),
        }
        for (l, c) in l.iter_mut().zip(votes.iter()) {
            let mut best = 0;
            for k in 1..3 {
                if c[k] > c[best] {
                    best = k;
                }
            }
            *l = best as u8;
        }
    });
    // Row by row: the blur's horizontal pass, and each row's sum for the exposure.
    let mut gray = vec![0f32; w * h];
    let mut labels = vec![0u8; w * h];
    let sums: Vec<f64> = gray
        .par_chunks_mut(w)
        .zip(labels.par_chunks_mut(w))
        .enumerate()
        .map_init(
            || vec![0f32; w],
            |line, (v, (row, lrow))| {
                for (u, x) in line.iter_mut().enumerate() {
                    *x = cols[u * h + v];
                }
                for (u, l) in lrow.iter_mut().enumerate() {
                    *l = col_labels[u * h + v];
                }
                match &kernel {
                    Some(k) => blur_line(line, row, k),
                    None => row.copy_from_slice(line),
                }
                row.iter().map(|&g| g as f64).sum::<f64>()
            },
        )
        .collect();
    let mean = sums.iter().sum::<f64>() / (w * h) as f64;
    let gain = if mean > 0.0 { (model.target_mean / mean).clamp(1.0, model.max_gain) } else { model.max_gain };
    let mut pixels = vec![0u8; w * h];
    pixels.par_chunks_mut(w).zip(gray.par_chunks(w)).enumerate().for_each(|(v, (p, g))| {
        for (x, (p, &g)) in p.iter_mut().zip(g).enumerate() {
            let i = (v * w + x) as u64;
            let noise = model.noise_sigma * fast_normal(mix(key ^ (i << 1)));
            // round() is a libm call on baseline x86-64.
            *p = ((g as f64 * gain * 255.0 + noise).clamp(0.0, 255.0) + 0.5) as u8;
        }
    });
    Ok((pixels, labels))
}

/// A normalised Gaussian kernel of `sigma` (px), 3σ either side.
fn gaussian(sigma: f64) -> Vec<f32> {
    let r = (3.0 * sigma).ceil() as i64;
    let k: Vec<f32> = (-r..=r).map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32).collect();
    let sum: f32 = k.iter().sum();
    k.iter().map(|v| v / sum).collect()
}

/// One pass of the blur along a line of the image (`src` into `dst`, edges clamped):
/// the separable Gaussian is this along the columns, then along the rows.
fn blur_line(src: &[f32], dst: &mut [f32], k: &[f32]) {
    let n = src.len().min(dst.len());
    let r = k.len() / 2;
    let tap =
        |x: usize| -> f32 { k.iter().enumerate().map(|(j, &kj)| src[(x + j).saturating_sub(r).min(n - 1)] * kj).sum() };
    if n <= 2 * r {
        (0..n).for_each(|x| dst[x] = tap(x));
        return;
    }
    for x in (0..r).chain(n - r..n) {
        dst[x] = tap(x);
    }
    // Inside, no clamping: tap by tap over the whole line (each pixel's sum in the same
    // order as at the edges).
    let inner = &mut dst[r..n - r];
    inner.iter_mut().for_each(|d| *d = 0.0);
    for (j, &kj) in k.iter().enumerate() {
        for (d, &s) in inner.iter_mut().zip(&src[j..j + n - 2 * r]) {
            *d += s * kj;
        }
    }
}
