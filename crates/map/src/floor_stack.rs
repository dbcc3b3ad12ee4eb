//! Multi-floor stacking (paper section IV.A.1, eq. 1): floor k is registered by NDT onto
//! the shared areas (a stairwell, an atrium) of floor k-1 as already stacked, then lifted
//! by its declared height `z_bias`; the merged map `U_{1:n}` is built from all of them.
//!
//! The paper registers onto the accumulated `U_{1:k-1}`. Measured on the simulator's
//! surveys with NDT alone in 6 DoF (before the two steps below), the shared areas of
//! every floor below as the target did worse: building B's worst floor 2.9 -> 5.0 cm,
//! building C's (a test spec with a small corner stairwell) top floor 9.9 cm / 0.30 ->
//! 3.9 cm / 0.90 deg; so floor k-1 it is, and errors chain.
//!
//! Both sides of a registration are brought to floor level first (the shared points below
//! are lowered by that floor's height), so NDT solves the in-plane pose of the shared
//! structure; `T_B←M_k` is that pose raised by `z_bias` (`t_new = t_k + z_bias`).
//!
//! Beyond the paper, two things make a small shared area enough ([`StackOptions::planar`],
//! [`StackOptions::refine_voxel_m`]): the floors are level, so the registration moves in
//! x, y, z and yaw only (a 4 m stairwell cannot tell a tenth of a degree of tilt from
//! yaw); and GICP on the shared points at a 0.1 m leaf refines NDT's 1 m grid. On building
//! C (a 4 m x 4 m corner stairwell the only shared structure, three survey seeds) NDT
//! alone left floors 2-16 cm / 0.1-0.24° off; with both, at most 3.8 cm / 0.11°.

use crate::error::{Error, Result};
use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use storey_cloud::{CovarianceOptions, Point, voxel_downsample};
use storey_register::{
    GaussianCloud, GicpOptions, NdtMap, NdtMapOptions, NdtOptions, Registration, align_gicp, align_ndt,
};

/// An axis-aligned box in a floor's own frame `M_k`: `[xmin, ymin, zmin, xmax, ymax, zmax]` (m).
pub type Region = [f64; 6];

/// One floor to stack.
#[derive(Clone, Debug)]
pub struct FloorInput {
    /// Floor name.
    pub name: String,
    /// The floor's map, in its own frame `M_k`.
    pub cloud: Vec<Point>,
    /// Declared height of the floor above the building frame's origin (m): `z_bias`.
    pub z_bias_m: f64,
    /// The areas of this floor that adjacent floors also see (a stairwell, an atrium),
    /// in `M_k`; every floor declares its own.
    pub shared: Vec<Region>,
    /// A rough `T_B←M_k` in the plane (z ignored) to start NDT from. Without one, the
    /// guess comes from `anchors` the floor shares with the floor below, else identity.
    pub guess: Option<Isometry3<f64>>,
    /// Named points of this floor in `M_k` that stand at the same place in the building on
    /// every floor (elevator cars: `storey map build` uses each car's stop and hall on the
    /// floor). Two or more shared with the floor below give the in-plane guess.
    pub anchors: Vec<(String, [f64; 2])>,
}

/// The in-plane rigid transform taking `from` points onto `to` points (2D Kabsch; one
/// pair gives a translation only); `None` without a pair.
fn anchor_transform(from: &[(String, [f64; 2])], to: &[(String, [f64; 2])]) -> Option<Isometry3<f64>> {
    let pairs: Vec<([f64; 2], [f64; 2])> =
        from.iter().filter_map(|(n, p)| to.iter().find(|(m, _)| m == n).map(|(_, q)| (*p, *q))).collect();
    if pairs.is_empty() {
        return None;
    }
    let k = pairs.len() as f64;
    let sum = pairs.iter().fold([0.0; 4], |a, (p, q)| [a[0] + p[0], a[1] + p[1], a[2] + q[0], a[3] + q[1]]);
    let (cp, cq) = ([sum[0] / k, sum[1] / k], [sum[2] / k, sum[3] / k]);
    let (mut sxx, mut sxy) = (0.0, 0.0);
    for (p, q) in &pairs {
        let (a, b) = ([p[0] - cp[0], p[1] - cp[1]], [q[0] - cq[0], q[1] - cq[1]]);
        sxx += a[0] * b[0] + a[1] * b[1];
        sxy += a[0] * b[1] - a[1] * b[0];
    }
    let yaw = if pairs.len() >= 2 { sxy.atan2(sxx) } else { 0.0 };
    let (s, c) = yaw.sin_cos();
    let t = [cq[0] - (c * cp[0] - s * cp[1]), cq[1] - (s * cp[0] + c * cp[1])];
    Some(Isometry3::from_parts(
        Translation3::new(t[0], t[1], 0.0),
        nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    ))
}

/// Stacking settings (deserialisable: `storey map build --options FILE` names only what
/// it changes, e.g. `score_threshold = 0.3` or `[ndt_map] resolution_m = 0.5`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StackOptions {
    /// A registration is accepted when its fitness (PCL's score, m²) is below this
    /// (the paper's convergence score: 0.2).
    pub score_threshold: f64,
    /// Voxel leaf of the shared-area points (m).
    pub voxel_m: f32,
    /// NDT grid of the accumulated shared area.
    pub ndt_map: NdtMapOptions,
    /// NDT settings.
    pub ndt: NdtOptions,
    /// [`crate::Bundle::build`] writes a stack in which a floor failed (its transform
    /// flagged in the manifest) instead of refusing it.
    pub allow_failed_floors: bool,
    /// Register in x, y, z and yaw only, roll and pitch kept the guess's (level floors).
    /// It decides for the NDT and the GICP step both (`ndt.optimizer.planar` is not read).
    pub planar: bool,
    /// After NDT, GICP on the shared areas voxel-downsampled at this leaf (m) from NDT's
    /// pose; 0 turns it off. Its pose and fitness replace NDT's when it converges.
    pub refine_voxel_m: f32,
    /// The GICP step's largest correspondence distance (m).
    pub refine_max_correspondence_m: f64,
}

impl StackOptions {
    /// Reads a TOML file of stacking settings: the fields it names replace the defaults;
    /// an unknown field, a wrong type or a value out of range is an error naming the file
    /// and the field.
    pub fn from_toml(text: &str, src: &str) -> std::result::Result<StackOptions, String> {
        let o: StackOptions = toml::from_str(text).map_err(|e| format!("{src}: {e}"))?;
        let bad = |field: &str, v: f64, want: &str| Err(format!("{src}: {field} = {v}: {want}"));
        if !(o.score_threshold.is_finite() && o.score_threshold > 0.0) {
            return bad("score_threshold", o.score_threshold, "must be a positive fitness (m²)");
        }
        if !(o.voxel_m.is_finite() && o.voxel_m > 0.0) {
            return bad("voxel_m", o.voxel_m as f64, "must be a positive voxel leaf (m)");
        }
        if !(o.ndt_map.resolution_m.is_finite() && o.ndt_map.resolution_m > 0.0) {
            return bad("ndt_map.resolution_m", o.ndt_map.resolution_m, "must be a positive cell edge (m)");
        }
        if !(0.0..1.0).contains(&o.ndt.outlier_ratio) {
            return bad("ndt.outlier_ratio", o.ndt.outlier_ratio, "must be a share in [0, 1)");
        }
        if o.ndt.optimizer.max_iterations == 0 {
            return bad("ndt.optimizer.max_iterations", 0.0, "must be at least 1");
        }
        if !(o.refine_voxel_m.is_finite() && o.refine_voxel_m >= 0.0) {
            return bad("refine_voxel_m", o.refine_voxel_m as f64, "must be a voxel leaf (m), or 0 for no GICP step");
        }
        if !(o.refine_max_correspondence_m.is_finite() && o.refine_max_correspondence_m > 0.0) {
            return bad(
                "refine_max_correspondence_m",
                o.refine_max_correspondence_m,
                "must be a positive distance (m)",
            );
        }
        Ok(o)
    }
}

impl Default for StackOptions {
    fn default() -> Self {
        StackOptions {
            score_threshold: 0.2,
            voxel_m: 0.25,
            ndt_map: NdtMapOptions::default(),
            ndt: NdtOptions::default(),
            allow_failed_floors: false,
            planar: true,
            refine_voxel_m: 0.1,
            refine_max_correspondence_m: 0.5,
        }
    }
}

/// The outcome for one floor.
#[derive(Clone, Debug)]
pub struct FloorStack {
    /// Floor name.
    pub name: String,
    /// `T_B←M_k`.
    pub t_b_m: Isometry3<f64>,
    /// Registration fitness (m²; 0 for the first floor, which defines the frame).
    pub score: f64,
    /// Points of this floor's shared areas used.
    pub overlap_points: usize,
    /// Set when the score misses the threshold or registration failed: the transform is
    /// then the guess, not a measurement.
    pub warning: Option<String>,
    /// Why the GICP step did not refine NDT's pose ([`StackOptions::refine_voxel_m`]:
    /// off, too few points, not converged); `None` when it did, and for the first floor.
    pub unrefined: Option<String>,
}

fn inside(r: &Region, p: &Point3<f64>) -> bool {
    p.x >= r[0] && p.y >= r[1] && p.z >= r[2] && p.x <= r[3] && p.y <= r[4] && p.z <= r[5]
}

fn pick(cloud: &[Point], regions: &[Region], t: &Isometry3<f64>, dz: f64) -> Vec<Point> {
    cloud
        .iter()
        .filter_map(|p| {
            let local = Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            regions.iter().any(|r| inside(r, &local)).then(|| {
                let b = t * local;
                [b.x as f32, b.y as f32, (b.z - dz) as f32]
            })
        })
        .collect()
}

/// NDT's registration `r` of `source` onto `target` refined by GICP at
/// [`StackOptions::refine_voxel_m`]; `r` itself when that is off, a cloud is too thin
/// for covariances, or GICP does not converge, with why.
fn refine(target: &[Point], source: &[Point], r: Registration, o: &StackOptions) -> (Registration, Option<String>) {
    if o.refine_voxel_m <= 0.0 {
        return (r, Some("off (refine_voxel_m = 0)".into()));
    }
    let cloud = |p: &[Point], what| {
        let points = voxel_downsample(p, o.refine_voxel_m).map_err(|e| e.to_string())?;
        GaussianCloud::new(points, &CovarianceOptions::default(), what).map_err(|e| e.to_string())
    };
    let mut g = GicpOptions { max_correspondence_m: o.refine_max_correspondence_m, ..GicpOptions::default() };
    g.optimizer.planar = o.planar;
    let refined = cloud(target, "shared area below")
        .and_then(|t| cloud(source, "shared area").map(|s| (t, s)))
        .and_then(|(t, s)| align_gicp(&t, &s, &r.transform, &g).map_err(|e| e.to_string()));
    match refined {
        Ok(g) if g.converged && g.fitness.is_finite() => (g, None),
        Ok(g) => (r, Some(format!("GICP did not converge in {} iterations", g.iterations))),
        Err(e) => (r, Some(format!("no GICP step: {e}"))),
    }
}

/// Stacks `floors` (lowest first; the first defines the building frame, raised by its
/// `z_bias`) and returns each floor's transform and diagnostics.
pub fn stack_floors(floors: &[FloorInput], o: &StackOptions) -> Result<Vec<FloorStack>> {
    let mut out: Vec<FloorStack> = Vec::with_capacity(floors.len());
    for (k, f) in floors.iter().enumerate() {
        let lift = |t: Isometry3<f64>| {
            let v = t.translation.vector;
            Isometry3::from_parts(Translation3::from(Vector3::new(v.x, v.y, f.z_bias_m)), t.rotation) // t_new = t_k + z_bias (after eq. 1)
        };
        let from_anchors = || {
            let below = k.checked_sub(1)?;
            let rel = anchor_transform(&f.anchors, &floors[below].anchors)?;
            let t = out[below].t_b_m;
            let flat = Isometry3::from_parts(
                Translation3::new(t.translation.vector.x, t.translation.vector.y, 0.0),
                t.rotation,
            );
            Some(flat * rel)
        };
        let guess = f.guess.or_else(from_anchors).unwrap_or_else(Isometry3::identity);
        if k == 0 {
            out.push(FloorStack {
                name: f.name.clone(),
                t_b_m: lift(guess),
                score: 0.0,
                overlap_points: 0,
                warning: None,
                unrefined: None,
            });
            continue;
        }
        let below = &floors[k - 1];
        let t_below = out[k - 1].t_b_m;
        // U's shared area, from the floor below's regions, at floor level.
        let target = pick(&below.cloud, &below.shared, &t_below, below.z_bias_m);
        let source = pick(&f.cloud, &f.shared, &Isometry3::identity(), 0.0);
        let overlap_points = source.len();
        let down = |p: &[Point]| {
            voxel_downsample(p, o.voxel_m).map_err(|e| Error::Element {
                file: f.name.clone(),
                element: "shared area".into(),
                message: e.to_string(),
            })
        };
        let registered = if source.is_empty() || target.is_empty() {
            Err(format!("no points in the shared area (floor {}: {}, below: {})", f.name, source.len(), target.len()))
        } else {
            let (t, s) = (down(&target)?, down(&source)?);
            let mut ndt = o.ndt;
            ndt.optimizer.planar = o.planar;
            // eq. (1): R_k, t_k minimise the distances between the shared areas' points.
            NdtMap::new(&t, &o.ndt_map)
                .and_then(|map| align_ndt(&map, &s, &guess, &ndt))
                .map_err(|e| format!("registration failed: {e}"))
                .map(|r| refine(&target, &source, r, o))
        };
        let entry = match registered {
            Ok((r, unrefined)) if r.fitness < o.score_threshold && r.converged => FloorStack {
                name: f.name.clone(),
                t_b_m: lift(r.transform),
                score: r.fitness,
                overlap_points,
                warning: None,
                unrefined,
            },
            Ok((r, unrefined)) => FloorStack {
                name: f.name.clone(),
                t_b_m: lift(r.transform),
                score: r.fitness,
                overlap_points,
                warning: Some(format!(
                    "floor {}: score {:.3} m² misses the threshold {} (converged {}): check the shared areas",
                    f.name, r.fitness, o.score_threshold, r.converged
                )),
                unrefined,
            },
            Err(message) => FloorStack {
                name: f.name.clone(),
                t_b_m: lift(guess),
                score: f64::INFINITY,
                overlap_points,
                warning: Some(format!("floor {}: {message}; kept the guess", f.name)),
                unrefined: None,
            },
        };
        out.push(entry);
    }
    Ok(out)
}

/// All floors in the building frame, voxel-downsampled (the merged map `U_{1:n}`).
pub fn merge(floors: &[FloorInput], stacks: &[FloorStack], voxel_m: f32) -> Result<Vec<Point>> {
    let mut all = Vec::new();
    for (f, s) in floors.iter().zip(stacks) {
        all.extend(f.cloud.iter().map(|p| {
            let b = s.t_b_m * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            [b.x as f32, b.y as f32, b.z as f32]
        }));
    }
    voxel_downsample(&all, voxel_m).map_err(|e| Error::Element {
        file: "building".into(),
        element: "merge".into(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use storey_register::{Method, VoxelNeighbors};

    /// A file names only what it changes; a nested `[ndt.optimizer]` table keeps NDT's own
    /// defaults (Levenberg-Marquardt, 35 iterations), not the generic optimizer's.
    #[test]
    fn stack_options_from_a_file_keep_the_defaults_they_do_not_name() {
        assert_eq!(StackOptions::from_toml("", "s.toml"), Ok(StackOptions::default()));
        let o = StackOptions::from_toml(
            "voxel_m = 0.5\n[ndt_map]\nneighbors = \"seven\"\n[ndt.optimizer]\ntranslation_eps_m = 1e-4\n",
            "s.toml",
        )
        .expect("valid");
        let d = StackOptions::default();
        assert_eq!((o.voxel_m, o.score_threshold), (0.5, d.score_threshold));
        assert_eq!((o.ndt_map.neighbors, o.ndt_map.coarse_neighbors), (VoxelNeighbors::Seven, VoxelNeighbors::One));
        assert_eq!(o.ndt.optimizer.translation_eps_m, 1e-4);
        assert_eq!(o.ndt.optimizer.max_iterations, d.ndt.optimizer.max_iterations);
        assert!(matches!(o.ndt.optimizer.method, Method::LevenbergMarquardt { .. }), "{:?}", o.ndt.optimizer);
        let gn = StackOptions::from_toml("[ndt.optimizer]\nmethod = \"gauss_newton\"\n", "s.toml").expect("valid");
        assert_eq!(gn.ndt.optimizer.method, Method::GaussNewton);
        let lm = "[ndt.optimizer.method.levenberg_marquardt]\ninitial_lambda = 0.01\n";
        let lm = StackOptions::from_toml(lm, "s.toml").expect("valid");
        assert_eq!(lm.ndt.optimizer.method, Method::LevenbergMarquardt { initial_lambda: 0.01 });
        for (text, says) in [
            ("voxel_m = 0.0\n", "voxel_m"),
            ("[ndt.optimizer]\nmax_iterations = 0\n", "max_iterations"),
            ("[ndt.optimizer]\nmax_iteration = 9\n", "max_iteration"),
            ("[ndt_map]\nneighbors = \"eight\"\n", "eight"),
        ] {
            let e = StackOptions::from_toml(text, "s.toml").expect_err(text);
            assert!(e.contains("s.toml") && e.contains(says), "{text}: {e}");
        }
    }
}
