//! `storey replay --lidar-pcap FILE --metadata JSON [--map DIR]`: decodes a recording and
//! runs NDT LiDAR odometry between consecutive frames (the prediction step of the paper's
//! Fig. 5) or, with a map, the whole localizer on it, printing per-frame timing and pose.
//! An adapter over storey-drivers, storey-register and storey-localize.

use anyhow::{Context, Result, bail};
use clap::Args;
use nalgebra::Isometry3;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;
use storey_localize::NdtOdometry;
use storey_register::NdtMapOptions;

/// `storey replay` arguments.
#[derive(Args)]
pub struct ReplayArgs {
    /// Ouster capture (pcap or pcapng).
    #[arg(long)]
    lidar_pcap: PathBuf,
    /// Sensor metadata JSON.
    #[arg(long)]
    metadata: PathBuf,
    /// Voxel leaf of the scan being registered (m).
    #[arg(long, default_value_t = 0.5)]
    voxel: f32,
    /// Voxel leaf of the previous scan, the NDT target (m).
    #[arg(long, default_value_t = 0.25)]
    target_voxel: f32,
    /// Returns closer than this are dropped (m; the sensor housing and the platform).
    #[arg(long, default_value_t = 1.0)]
    min_range: f32,
    /// Localize on this map bundle (`storey map build` output) instead of odometry only.
    #[arg(long)]
    map: Option<PathBuf>,
    /// With `--map`: the floor the recording starts on (default: the first with a cloud).
    #[arg(long)]
    floor: Option<String>,
    /// With `--map`: where the first frame is, `X,Y` or `X,Y,YAW_DEG` in the floor's frame;
    /// without a yaw every heading is tried.
    #[arg(long, default_value = "0,0")]
    at: String,
    /// With `--map`: the sensor's height above the floor's frame origin (m).
    #[arg(long, default_value_t = 0.0)]
    z: f64,
    /// With `--map`: how far from `--at` the first frame is searched (m).
    #[arg(long, default_value_t = 5.0)]
    search_radius: f64,
    /// With `--map`: the localizer's sliding-window radius (m; also its range limit).
    #[arg(long, default_value_t = 25.0)]
    window_radius: f64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// `X,Y` or `X,Y,YAW_DEG`.
fn parse_at(s: &str) -> Result<([f64; 2], Option<f64>)> {
    let v = crate::args::numbers(s, "--at", "X,Y or X,Y,YAW_DEG", 2, 3)?;
    Ok(([v[0], v[1]], v.get(2).map(|yaw| yaw.to_radians())))
}

/// A complete frame of the recording.
struct Decoded<'a> {
    frame_id: u16,
    /// Time of its first column (s).
    stamp: f64,
    cloud: &'a storey_cloud::PointCloud,
}

impl Decoded<'_> {
    /// The localizer's input, with the motion since the frame before if known.
    fn scan(&self, odometry: Option<Isometry3<f64>>) -> storey_localize::ScanInput<'_> {
        let c = self.cloud;
        storey_localize::ScanInput {
            stamp: self.stamp,
            points: c.points(),
            t: c.field_f32("t"),
            odometry,
            gyro_z: None,
            twist: None,
        }
    }
}

fn pose_json(pose: &Isometry3<f64>) -> serde_json::Value {
    let tr = pose.translation.vector;
    let (roll, pitch, yaw) = pose.rotation.euler_angles();
    json!({"x": tr.x, "y": tr.y, "z": tr.z, "roll": roll, "pitch": pitch, "yaw": yaw})
}

/// Runs `storey replay`.
pub fn run(a: ReplayArgs) -> Result<()> {
    let info = storey_drivers::SensorInfo::from_file(&a.metadata)?;
    let t0 = Instant::now();
    let replay = storey_drivers::read_pcap(&a.lidar_pcap, &info)?;
    let decode_ms = t0.elapsed().as_secs_f64() * 1e3 / replay.frames.len().max(1) as f64;
    let frames: Vec<Decoded> = replay
        .frames
        .iter()
        .zip(&replay.clouds)
        .filter(|(f, _)| f.complete)
        .map(|(f, cloud)| Decoded {
            frame_id: f.frame_id,
            stamp: f.timestamp_ns().map_or(0.0, |t| t as f64 * 1e-9),
            cloud,
        })
        .collect();
    let rows = match &a.map {
        Some(dir) => localize(&a, dir, &frames)?,
        None => odometry(&a, &frames)?,
    };
    let stats = &replay.stats;
    if a.json {
        println!(
            "{}",
            json!({"frames": rows, "decode_ms_per_frame": decode_ms, "packets": stats.packets,
                               "partial_frames": stats.partial_frames, "dropped_packets": stats.errors})
        );
        return Ok(());
    }
    println!(
        "decode {decode_ms:.2} ms/frame, {} packets, {} partial frames, dropped {:?}",
        stats.packets, stats.partial_frames, stats.errors
    );
    println!(
        "{:>8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9}  {}",
        "frame",
        "points",
        if a.map.is_some() { "total ms" } else { "odom ms" },
        "x m",
        "y m",
        "z m",
        "yaw deg",
        if a.map.is_some() { "registration" } else { "" }
    );
    for r in &rows {
        let p = &r["pose"];
        let state = match (&a.map, r["accepted"].as_bool()) {
            (None, _) => String::new(),
            (Some(_), Some(true)) => format!("accepted {}", r["events"]),
            (Some(_), _) => format!("rejected {}", r["events"]),
        };
        println!(
            "{:>8} {:>8} {:>9.2} {:>9.3} {:>9.3} {:>9.3} {:>9.3}  {state}",
            r["frame_id"],
            r["points"],
            r["total_ms"].as_f64().or(r["odometry_ms"].as_f64()).unwrap_or(0.0),
            p["x"].as_f64().unwrap_or(0.0),
            p["y"].as_f64().unwrap_or(0.0),
            p["z"].as_f64().unwrap_or(0.0),
            p["yaw"].as_f64().unwrap_or(0.0).to_degrees()
        );
    }
    Ok(())
}

/// NDT odometry frame to frame with a constant-velocity prediction.
fn odometry(a: &ReplayArgs, frames: &[Decoded]) -> Result<Vec<serde_json::Value>> {
    let mut pose = Isometry3::identity();
    // The localizer's odometry grid (1 m and one coarse layer, a point scored in its own
    // cell), with the fitness tree: the rows report the fitness.
    let grid = NdtMapOptions { fitness_tree: true, ..storey_localize::odometry_map_options(1.0) };
    let mut odometry = NdtOdometry::new(grid, storey_localize::odometry_options());
    let mut rows = Vec::new();
    for &Decoded { frame_id, cloud, .. } in frames {
        let t = Instant::now();
        let valid = storey_cloud::remove_invalid(cloud, a.min_range, f32::INFINITY);
        let source = storey_cloud::voxel_downsample(valid.points(), a.voxel)?;
        let target = storey_cloud::voxel_downsample(valid.points(), a.target_voxel)?;
        let step = odometry.push(&source, Some(&target), None)?;
        if let Some(r) = &step {
            pose *= r.transform;
        }
        let odom_ms = t.elapsed().as_secs_f64() * 1e3;
        let s = step.map(|r| {
            let d = r.transform.translation.vector;
            json!({"dx": d.x, "dy": d.y, "dz": d.z, "rot_deg": r.transform.rotation.angle().to_degrees(),
                   "converged": r.converged, "iterations": r.iterations, "fitness": r.fitness})
        });
        rows.push(json!({
            "frame_id": frame_id, "points": cloud.len(), "odometry_ms": odom_ms, "pose": pose_json(&pose), "step": s,
        }));
    }
    Ok(rows)
}

/// The localizer on a map: the first frame placed by a search around `--at`, then every
/// frame registered on the floor's window with NDT odometry as the prediction.
fn localize(a: &ReplayArgs, dir: &Path, frames: &[Decoded]) -> Result<Vec<serde_json::Value>> {
    let (xy, yaw) = parse_at(&a.at)?;
    let bundle = storey_map::Bundle::load(dir)?;
    let o = storey_localize::LocalizerOptions {
        window_radius_m: a.window_radius,
        max_range_m: a.window_radius as f32,
        min_range_m: a.min_range,
        ..Default::default()
    };
    let mut loc =
        storey_localize::Localizer::from_bundle(&bundle, o).with_context(|| format!("map {}", dir.display()))?;
    let floor = match &a.floor {
        Some(name) => loc.floor_index(name).with_context(|| {
            let names: Vec<&str> = loc.floors().iter().map(|f| f.name.as_str()).collect();
            format!("--floor {name}: the map's floors with clouds are {names:?}")
        })?,
        None => 0,
    };
    let Some(first) = frames.first() else { bail!("{}: no complete frame", a.lidar_pcap.display()) };
    let t = Instant::now();
    // A recording may start in motion, and a frame is deskewed with the motion since the
    // one before: for the first frame that is unknown, so the first step is measured
    // ahead by NDT odometry onto the second frame (what a robot's wheel odometry gives).
    let lead = frames.get(1).and_then(|next| {
        let usable = |c: &storey_cloud::PointCloud| storey_cloud::remove_invalid(c, a.min_range, f32::INFINITY);
        let (p, q) = (usable(first.cloud), usable(next.cloud));
        storey_localize::ndt_odometry(p.points(), q.points(), &Isometry3::identity(), 0.5, 1.0)
            .ok()
            .map(|r| r.transform)
    });
    if !loc.initialize(floor, &first.scan(lead), xy, a.z, yaw, a.search_radius)? {
        bail!(
            "frame {}: not found on floor {} within {} m of {:?} (give --at nearer, or a larger --search-radius)",
            first.frame_id,
            loc.floors()[floor].name,
            a.search_radius,
            xy
        );
    }
    let mut rows = vec![json!({
        "frame_id": first.frame_id, "points": first.cloud.len(), "floor": loc.floors()[floor].name, "total_ms": t.elapsed().as_secs_f64() * 1e3,
        "pose": pose_json(&loc.pose()), "accepted": true, "events": ["initialized"],
    })];
    for (k, f) in frames.iter().enumerate().skip(1) {
        let e = loc.update(&f.scan(if k == 1 { lead } else { None }));
        rows.push(json!({
            "frame_id": f.frame_id, "points": f.cloud.len(), "floor": loc.floors()[e.floor].name,
            "total_ms": e.times.total(), "odometry_ms": e.times.odometry, "registration_ms": e.times.registration,
            "pose": pose_json(&e.pose), "accepted": e.accepted, "overlap": e.overlap, "rmse_m": e.rmse_m,
            "confidence": format!("{:?}", e.confidence), "lost": e.lost,
            "events": e.events.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>(),
        }));
    }
    Ok(rows)
}
