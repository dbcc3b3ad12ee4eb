//! `storey replay --lidar-pcap FILE --metadata JSON [--map DIR]` or `storey replay --bag BAG
//! --points TOPIC [--imu TOPIC] [--odom TOPIC] [--map DIR]`: decodes a recording (an Ouster
//! capture, or a ROS 2 bag's `sensor_msgs/PointCloud2` topic) and runs NDT LiDAR odometry
//! between consecutive frames (the prediction step of the paper's Fig. 5) or, with a map, the
//! whole localizer on it, printing per-frame timing and pose; `--record FILE.mcap` writes the
//! run for Foxglove. An adapter over storey-drivers, storey-record, storey-register and
//! storey-localize.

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
    #[arg(long, required_unless_present = "bag", conflicts_with = "bag", requires = "metadata")]
    lidar_pcap: Option<PathBuf>,
    /// Sensor metadata JSON (with `--lidar-pcap`).
    #[arg(long)]
    metadata: Option<PathBuf>,
    /// A ROS 2 bag: its directory (with `metadata.yaml`) or one `.mcap` / `.db3` file.
    #[arg(long, requires = "points")]
    bag: Option<PathBuf>,
    /// With `--bag`: the `sensor_msgs/msg/PointCloud2` topic of the LiDAR.
    #[arg(long)]
    points: Option<String>,
    /// With `--bag`: a `sensor_msgs/msg/Imu` topic; its yaw rate deskews each sweep.
    #[arg(long, requires = "bag")]
    imu: Option<String>,
    /// With `--bag`: a `nav_msgs/msg/Odometry` topic of the sensor's frame (wheel or other
    /// odometry); the motion between sweeps seeds each registration.
    #[arg(long, requires = "bag")]
    odom: Option<String>,
    #[command(flatten)]
    record: crate::args::RecordArgs,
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
struct Decoded {
    /// The Ouster frame id, or the message's index in the bag's topic.
    frame_id: u64,
    /// Time of its first column (s).
    stamp: f64,
    cloud: storey_cloud::PointCloud,
    /// From `--odom`: the sensor's motion since the frame before, `T_prev←cur`.
    odometry: Option<Isometry3<f64>>,
    /// From `--imu`: the yaw rate over the sweep (rad/s).
    gyro_z: Option<f64>,
}

impl Decoded {
    /// The localizer's input, with the motion since the frame before if known (`lead`
    /// stands in when the recording has no odometry).
    fn scan(&self, lead: Option<Isometry3<f64>>) -> storey_localize::ScanInput<'_> {
        let c = &self.cloud;
        storey_localize::ScanInput {
            stamp: self.stamp,
            points: c.points(),
            t: c.field_f32("t"),
            odometry: self.odometry.or(lead),
            gyro_z: self.gyro_z,
            twist: None,
        }
    }
}

/// What was read, for the report.
struct Read {
    frames: Vec<Decoded>,
    decode_ms: f64,
    /// Source statistics (packets and partial frames, or the bag's storage and topics), an
    /// object whose entries join the JSON report's.
    stats: serde_json::Value,
    /// One line for the text report.
    summary: String,
    source: String,
}

/// An Ouster capture's complete frames.
fn read_pcap(pcap: &Path, metadata: &Path) -> Result<Read> {
    let info = storey_drivers::SensorInfo::from_file(metadata)?;
    let t0 = Instant::now();
    let replay = storey_drivers::read_pcap(pcap, &info)?;
    let decode_ms = t0.elapsed().as_secs_f64() * 1e3 / replay.frames.len().max(1) as f64;
    let frames = replay
        .frames
        .iter()
        .zip(replay.clouds)
        .filter(|(f, _)| f.complete)
        .map(|(f, cloud)| Decoded {
            frame_id: f.frame_id.into(),
            stamp: f.timestamp_ns().map_or(0.0, |t| t as f64 * 1e-9),
            cloud,
            odometry: None,
            gyro_z: None,
        })
        .collect();
    let s = &replay.stats;
    Ok(Read {
        frames,
        decode_ms,
        stats: json!({"packets": s.packets, "partial_frames": s.partial_frames, "dropped_packets": s.errors}),
        summary: format!("{} packets, {} partial frames, dropped {:?}", s.packets, s.partial_frames, s.errors),
        source: pcap.display().to_string(),
    })
}

/// A bag's point clouds, with the odometry and IMU of `--odom` and `--imu` matched to each.
fn read_bag(a: &ReplayArgs, bag_path: &Path, topic: &str) -> Result<Read> {
    let t0 = Instant::now();
    let bag = storey_record::Bag::open(bag_path)?;
    let messages = bag.messages(topic, storey_record::POINT_CLOUD2)?;
    let mut frames = Vec::with_capacity(messages.len());
    for (i, m) in messages.iter().enumerate() {
        let c = storey_record::cdr::point_cloud2(&m.data).map_err(|detail| storey_record::Error::Message {
            topic: topic.into(),
            index: i,
            detail,
        })?;
        frames.push(Decoded { frame_id: i as u64, stamp: c.stamp, cloud: c.cloud, odometry: None, gyro_z: None });
    }
    let decode_ms = t0.elapsed().as_secs_f64() * 1e3 / frames.len().max(1) as f64;
    if let Some(odom) = &a.odom {
        let poses = decode_all(&bag, odom, storey_record::ODOMETRY, storey_record::cdr::odometry)?;
        let at = |t: f64| poses.iter().min_by(|p, q| (p.stamp - t).abs().total_cmp(&(q.stamp - t).abs()));
        for k in 1..frames.len() {
            let (p, q) = (at(frames[k - 1].stamp), at(frames[k].stamp));
            if let (Some(p), Some(q)) = (p, q)
                && (p.stamp - frames[k - 1].stamp).abs() < 0.05
                && (q.stamp - frames[k].stamp).abs() < 0.05
            {
                frames[k].odometry = Some(p.pose.inverse() * q.pose);
            }
        }
    }
    if let Some(imu) = &a.imu {
        let samples = decode_all(&bag, imu, storey_record::IMU, storey_record::cdr::imu)?;
        for k in 0..frames.len() {
            // The sweep runs until the next frame's start (or 0.1 s for the last one).
            let start = frames[k].stamp;
            let end = frames.get(k + 1).map_or(start + 0.1, |f| f.stamp);
            let inside: Vec<f64> =
                samples.iter().filter(|s| s.stamp >= start && s.stamp <= end).map(|s| s.angular_velocity.z).collect();
            if !inside.is_empty() {
                frames[k].gyro_z = Some(inside.iter().sum::<f64>() / inside.len() as f64);
            }
        }
    }
    let topics: Vec<serde_json::Value> =
        bag.topics().iter().map(|t| json!({"topic": t.name, "type": t.type_name, "messages": t.count})).collect();
    let storage = match bag.storage() {
        storey_record::StorageId::Mcap => "mcap",
        storey_record::StorageId::Sqlite3 => "sqlite3",
    };
    Ok(Read {
        summary: format!("{storage} bag, {} point clouds on {topic}", frames.len()),
        frames,
        decode_ms,
        stats: json!({"storage": storage, "topics": topics}),
        source: bag_path.display().to_string(),
    })
}

/// Every message of `topic` decoded by `decode`, an error naming the message that fails.
fn decode_all<T>(
    bag: &storey_record::Bag,
    topic: &str,
    type_name: &str,
    decode: fn(&[u8]) -> Result<T, String>,
) -> Result<Vec<T>> {
    let mut out = Vec::new();
    for (i, m) in bag.messages(topic, type_name)?.iter().enumerate() {
        out.push(decode(&m.data).map_err(|detail| storey_record::Error::Message {
            topic: topic.into(),
            index: i,
            detail,
        })?);
    }
    Ok(out)
}

fn pose_json(pose: &Isometry3<f64>) -> serde_json::Value {
    let tr = pose.translation.vector;
    let (roll, pitch, yaw) = pose.rotation.euler_angles();
    json!({"x": tr.x, "y": tr.y, "z": tr.z, "roll": roll, "pitch": pitch, "yaw": yaw})
}

/// Runs `storey replay`.
pub fn run(a: ReplayArgs) -> Result<()> {
    let read = match (&a.lidar_pcap, &a.metadata, &a.bag, &a.points) {
        (Some(pcap), Some(meta), None, _) => read_pcap(pcap, meta)?,
        (None, _, Some(bag), Some(topic)) => read_bag(&a, bag, topic)?,
        _ => bail!("give --lidar-pcap FILE --metadata JSON, or --bag BAG --points TOPIC"),
    };
    let frames = &read.frames;
    if frames.is_empty() {
        bail!("{}: no complete frame", read.source);
    }
    let run = match &a.map {
        Some(dir) => localize(&a, dir, frames)?,
        None => odometry(&a, frames)?,
    };
    if let Some(path) = &a.record.record {
        let w = record(&a, path, frames, &run)?;
        a.record.report(&w);
    }
    let rows = run.rows;
    let decode_ms = read.decode_ms;
    if a.json {
        // The source's statistics beside the rows (a pcap's packets, partial frames and
        // dropped packets, as before bags; a bag's storage and topics).
        let mut out = json!({"frames": rows, "decode_ms_per_frame": decode_ms});
        if let (Some(o), serde_json::Value::Object(stats)) = (out.as_object_mut(), read.stats) {
            o.extend(stats);
        }
        outln!("{out}");
        return Ok(());
    }
    outln!("decode {decode_ms:.2} ms/frame, {}", read.summary);
    outln!(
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
        outln!(
            "{:>8} {:>8} {:>9.2} {:>9.3} {:>9.3} {:>9.3} {:>9.3}  {state}",
            r["frame_id"].as_u64().unwrap_or(0),
            r["points"].as_u64().unwrap_or(0),
            r["total_ms"].as_f64().or(r["odometry_ms"].as_f64()).unwrap_or(0.0),
            p["x"].as_f64().unwrap_or(0.0),
            p["y"].as_f64().unwrap_or(0.0),
            p["z"].as_f64().unwrap_or(0.0),
            p["yaw"].as_f64().unwrap_or(0.0).to_degrees()
        );
    }
    Ok(())
}

/// What seeded a frame's registration: the recording's odometry (`--odom`) or the motion
/// model.
fn seed(f: &Decoded) -> &'static str {
    if f.odometry.is_some() { "odometry" } else { "motion model" }
}

/// What a replay measured: a row and a pose per frame, and (on a map, when recording) the
/// cloud of the floor it ran on.
struct Run {
    rows: Vec<serde_json::Value>,
    poses: Vec<Isometry3<f64>>,
    map: Option<Vec<storey_cloud::Point>>,
}

/// NDT odometry frame to frame with a constant-velocity prediction.
fn odometry(a: &ReplayArgs, frames: &[Decoded]) -> Result<Run> {
    let mut pose = Isometry3::identity();
    // The localizer's odometry grid (1 m and one coarse layer, a point scored in its own
    // cell), with the fitness tree: the rows report the fitness.
    let grid = NdtMapOptions { fitness_tree: true, ..storey_localize::odometry_map_options(1.0) };
    let mut odometry = NdtOdometry::new(grid, storey_localize::odometry_options());
    let (mut rows, mut poses) = (Vec::new(), Vec::new());
    for f in frames {
        let (frame_id, cloud) = (f.frame_id, &f.cloud);
        let t = Instant::now();
        let valid = storey_cloud::remove_invalid(cloud, a.min_range, f32::INFINITY);
        let source = storey_cloud::voxel_downsample(valid.points(), a.voxel)?;
        let target = storey_cloud::voxel_downsample(valid.points(), a.target_voxel)?;
        let step = odometry.push(&source, Some(&target), f.odometry.as_ref())?;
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
            "seed": seed(f),
        }));
        poses.push(pose);
    }
    Ok(Run { rows, poses, map: None })
}

/// The localizer on a map: the first frame placed by a search around `--at`, then every
/// frame registered on the floor's window with NDT odometry as the prediction.
fn localize(a: &ReplayArgs, dir: &Path, frames: &[Decoded]) -> Result<Run> {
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
    let Some(first) = frames.first() else { bail!("no complete frame") };
    let t = Instant::now();
    // A recording may start in motion, and a frame is deskewed with the motion since the
    // one before: for the first frame that is unknown, so the first step is measured
    // ahead by NDT odometry onto the second frame (what a robot's wheel odometry gives).
    let lead = frames.get(1).and_then(|next| {
        let usable = |c: &storey_cloud::PointCloud| storey_cloud::remove_invalid(c, a.min_range, f32::INFINITY);
        let (p, q) = (usable(&first.cloud), usable(&next.cloud));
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
        "pose": pose_json(&loc.pose()), "accepted": true, "events": ["initialized"], "seed": seed(first),
    })];
    let mut poses = vec![loc.pose()];
    for (k, f) in frames.iter().enumerate().skip(1) {
        let e = loc.update(&f.scan(if k == 1 { lead } else { None }));
        rows.push(json!({
            "frame_id": f.frame_id, "points": f.cloud.len(), "floor": loc.floors()[e.floor].name,
            "total_ms": e.times.total(), "odometry_ms": e.times.odometry, "registration_ms": e.times.registration,
            "pose": pose_json(&e.pose), "accepted": e.accepted, "overlap": e.overlap, "rmse_m": e.rmse_m, "seed": seed(f),
            "confidence": format!("{:?}", e.confidence), "lost": e.lost,
            "events": e.events.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>(),
        }));
        poses.push(e.pose);
    }
    let map = a.record.record.is_some().then(|| loc.floors()[floor].points.clone());
    Ok(Run { rows, poses, map })
}

/// `--record`: each frame's sweep (decimated) in the sensor frame and its pose in `map`
/// (odometry: in the first frame's), the rows as log lines and the pose as plot values.
fn record(a: &ReplayArgs, path: &Path, frames: &[Decoded], run: &Run) -> Result<storey_record::Written> {
    let mut r = storey_record::Recorder::create(path, a.record.options(1))?;
    if let Some(cloud) = &run.map {
        r.map_cloud("/map", frames[0].stamp, "map", cloud)?;
    }
    for ((f, row), pose) in frames.iter().zip(&run.rows).zip(&run.poses) {
        r.transform("/tf", f.stamp, "map", "os_sensor", pose)?;
        r.point_cloud("/lidar/points", f.stamp, "os_sensor", f.cloud.points())?;
        let (v, yaw) = (pose.translation.vector, pose.rotation.euler_angles().2);
        r.values("/pose", f.stamp, &[("x", v.x), ("y", v.y), ("z", v.z), ("yaw_deg", yaw.to_degrees())])?;
        r.log(f.stamp, storey_record::Level::Info, "replay", &format!("frame {}: {row}", f.frame_id))?;
    }
    Ok(r.finish()?)
}
