//! `storey register SOURCE TARGET`: one registration with stage timings (an adapter over
//! `storey_register::register`).

use anyhow::{Result, bail};
use clap::{Args, ValueEnum};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use serde_json::json;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;
use storey_register::{MethodKind, Settings, Stage, register};

/// Registration method names on the command line.
#[derive(Clone, Copy, ValueEnum)]
pub enum Method {
    /// Generalized ICP (KD-tree target).
    Gicp,
    /// Voxelized GICP.
    Vgicp,
    /// Normal distributions transform (coarse-to-fine cells).
    Ndt,
}

/// `storey register` arguments.
#[derive(Args)]
pub struct RegisterArgs {
    /// The cloud to move (PCD or PLY).
    source: PathBuf,
    /// The cloud to align onto.
    target: PathBuf,
    /// Method.
    #[arg(long, value_enum, default_value = "vgicp")]
    method: Method,
    /// Voxel-grid leaf for both clouds (m); 0 keeps every point. Default 0.25, for NDT 0.5.
    #[arg(long)]
    voxel: Option<f32>,
    /// Voxel-grid leaf for the target only (m). Default --voxel, for NDT 0.25 (NDT works
    /// best with a finer target).
    #[arg(long)]
    target_voxel: Option<f32>,
    /// VGICP voxel / finest NDT cell (m).
    #[arg(long, default_value_t = 1.0)]
    resolution: f64,
    /// Initial guess `x,y,z,roll,pitch,yaw` (m, rad) of T_target_source.
    #[arg(long, value_name = "X,Y,Z,R,P,Y", allow_hyphen_values = true)]
    guess: Option<String>,
    /// Run the pipeline after loading N times; report each stage's median and minimum.
    #[arg(long, default_value_t = 1)]
    repeat: usize,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Default voxel leaf for GICP and VGICP (m).
const VOXEL_M: f32 = 0.25;
/// NDT's default source leaf (m) ...
const NDT_VOXEL_M: f32 = 0.5;
/// ... and target leaf (m).
const NDT_TARGET_VOXEL_M: f32 = 0.25;

fn parse_guess(s: &str) -> Result<Isometry3<f64>> {
    let v = crate::args::numbers(s, "--guess", "6 numbers: x,y,z,roll,pitch,yaw", 6, 6)?;
    let [x, y, z, roll, pitch, yaw] = v[..] else { bail!("--guess takes 6 numbers") };
    Ok(Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(roll, pitch, yaw)))
}

fn stats(v: &[f64]) -> (f64, f64) {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    (s[s.len() / 2], s[0])
}

/// Runs `storey register`.
pub fn run(a: RegisterArgs) -> Result<()> {
    if a.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    let guess = a.guess.as_deref().map(parse_guess).transpose()?.unwrap_or_else(Isometry3::identity);
    let t0 = Instant::now();
    let source = storey_cloud::read(&a.source)?.into_points();
    let target = storey_cloud::read(&a.target)?.into_points();
    let load_ms = t0.elapsed().as_secs_f64() * 1e3;
    let method = match a.method {
        Method::Gicp => MethodKind::Gicp,
        Method::Vgicp => MethodKind::Vgicp,
        Method::Ndt => MethodKind::Ndt,
    };
    // The recommended settings per method (NDT: a coarse source on a finer target).
    let (voxel, target_voxel) = match method {
        MethodKind::Ndt => (a.voxel.unwrap_or(NDT_VOXEL_M), a.target_voxel.or(Some(NDT_TARGET_VOXEL_M))),
        _ => (a.voxel.unwrap_or(VOXEL_M), a.target_voxel),
    };
    let settings = Settings {
        method,
        downsample_m: voxel,
        target_downsample_m: target_voxel,
        resolution_m: a.resolution,
        ..Settings::default()
    };
    let mut times: BTreeMap<&'static str, Vec<f64>> = BTreeMap::new();
    let mut result = None;
    for _ in 0..a.repeat {
        let start = Instant::now();
        let r = register(&target, &source, &guess, &settings, &mut |stage: Stage, d| {
            times.entry(stage.name()).or_default().push(d.as_secs_f64() * 1e3)
        })?;
        times.entry("total").or_default().push(start.elapsed().as_secs_f64() * 1e3);
        result = Some(r);
    }
    let Some(r) = result else { bail!("no run") };
    let m = r.transform.to_homogeneous();
    let rows: Vec<[f64; 4]> = (0..4).map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)], m[(i, 3)]]).collect();
    let mut stage_json = serde_json::Map::new();
    stage_json.insert("load".into(), json!({"median": load_ms, "min": load_ms}));
    for (k, v) in &times {
        let (med, min) = stats(v);
        stage_json.insert((*k).into(), json!({"median": med, "min": min}));
    }
    if a.json {
        let out = json!({
            "voxel_m": voxel,
            "target_voxel_m": target_voxel.unwrap_or(voxel),
            "transform": rows,
            "converged": r.converged,
            "iterations": r.iterations,
            "fitness": r.fitness,
            "num_inliers": r.num_inliers,
            "overlap": r.overlap,
            "degenerate": r.degenerate,
            "transformation_probability": r.transformation_probability,
            "times_ms": stage_json,
        });
        outln!("{out}");
        return Ok(());
    }
    outln!("T_target_source (maps source points into the target frame):");
    for row in &rows {
        outln!("  {:>11.6} {:>11.6} {:>11.6} {:>11.6}", row[0], row[1], row[2], row[3]);
    }
    outln!(
        "converged {}  iterations {}  fitness {:.5} m²  inliers {}  overlap {:.1} %  degenerate {}",
        r.converged,
        r.iterations,
        r.fitness,
        r.num_inliers,
        100.0 * r.overlap,
        r.degenerate
    );
    outln!("times (ms, median / min over {} runs):", a.repeat);
    outln!("  {:<10} {load_ms:>8.2}", "load");
    for k in ["filter", "downsample", "prepare", "align", "total"] {
        if let Some(v) = times.get(k) {
            let (med, min) = stats(v);
            outln!("  {k:<10} {med:>8.2} / {min:.2}");
        }
    }
    Ok(())
}
