//! `storey replay --lidar-pcap FILE --metadata JSON`: decodes a recording and runs NDT LiDAR
//! odometry between consecutive frames (the prediction step of the paper's Fig. 5), printing
//! per-frame timing and pose. An adapter over storey-drivers and storey-register.

use anyhow::Result;
use clap::Args;
use nalgebra::Isometry3;
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;
use storey_register::{NdtMap, NdtMapOptions, NdtOptions, VoxelNeighbors, align_ndt};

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
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Runs `storey replay`.
pub fn run(a: ReplayArgs) -> Result<()> {
    let info = storey_drivers::SensorInfo::from_file(&a.metadata)?;
    let t0 = Instant::now();
    let replay = storey_drivers::read_pcap(&a.lidar_pcap, &info)?;
    let decode_ms = t0.elapsed().as_secs_f64() * 1e3 / replay.frames.len().max(1) as f64;
    let mut pose = Isometry3::identity();
    let mut velocity = Isometry3::identity();
    let mut previous: Option<NdtMap> = None;
    let mut rows = Vec::new();
    for (frame, cloud) in replay.frames.iter().zip(&replay.clouds).filter(|(f, _)| f.complete) {
        let t = Instant::now();
        let valid = storey_cloud::remove_invalid(cloud, a.min_range, f32::INFINITY);
        let source = storey_cloud::voxel_downsample(valid.points(), a.voxel)?;
        let mut step = None;
        if let Some(map) = &previous {
            // Constant-velocity prediction; the registration corrects it.
            let r = align_ndt(map, &source, &velocity, &NdtOptions::default())?;
            velocity = r.transform;
            pose *= r.transform;
            step = Some(r);
        }
        let target = storey_cloud::voxel_downsample(valid.points(), a.target_voxel)?;
        // Consecutive scans with a constant-velocity prediction start inside the fine
        // grid's basin: no coarse layers, and the seven nearest cells suffice.
        previous = Some(NdtMap::new(
            &target,
            &NdtMapOptions { coarse_layers: 0, neighbors: VoxelNeighbors::Seven, ..NdtMapOptions::default() },
        )?);
        let odom_ms = t.elapsed().as_secs_f64() * 1e3;
        let tr = pose.translation.vector;
        let (roll, pitch, yaw) = pose.rotation.euler_angles();
        let s = step.map(|r| {
            let d = r.transform.translation.vector;
            json!({"dx": d.x, "dy": d.y, "dz": d.z, "rot_deg": r.transform.rotation.angle().to_degrees(),
                   "converged": r.converged, "iterations": r.iterations, "fitness": r.fitness})
        });
        rows.push(json!({
            "frame_id": frame.frame_id, "points": cloud.len(), "odometry_ms": odom_ms,
            "pose": {"x": tr.x, "y": tr.y, "z": tr.z, "roll": roll, "pitch": pitch, "yaw": yaw},
            "step": s,
        }));
    }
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
    println!("{:>8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9}", "frame", "points", "odom ms", "x m", "y m", "z m", "yaw deg");
    for r in &rows {
        let p = &r["pose"];
        println!(
            "{:>8} {:>8} {:>9.2} {:>9.3} {:>9.3} {:>9.3} {:>9.3}",
            r["frame_id"],
            r["points"],
            r["odometry_ms"].as_f64().unwrap_or(0.0),
            p["x"].as_f64().unwrap_or(0.0),
            p["y"].as_f64().unwrap_or(0.0),
            p["z"].as_f64().unwrap_or(0.0),
            p["yaw"].as_f64().unwrap_or(0.0).to_degrees()
        );
    }
    Ok(())
}
