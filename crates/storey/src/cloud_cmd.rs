//! `storey cloud …`: inspect, convert and downsample point-cloud files (an adapter over
//! `storey-cloud`; no algorithms here).

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;
use storey_cloud::{Encoding, Format, PointCloud, ScalarType};

/// The `cloud` subcommands.
#[derive(Subcommand)]
pub enum CloudCommand {
    /// Points, fields, organized shape, bounds and invalid points of a PCD or PLY file.
    Info {
        /// The file (PCD or PLY; the format is read from the content).
        file: PathBuf,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Converts between PCD and PLY and their encodings (output format from its extension).
    Convert {
        /// Input file.
        input: PathBuf,
        /// Output file (.pcd or .ply), written atomically.
        output: PathBuf,
        #[command(flatten)]
        encoding: EncodingArgs,
    },
    /// Decodes an Ouster capture (pcap/pcapng) and writes each complete frame as a binary
    /// PCD (`x y z intensity t ring`, sensor frame) named by its frame id.
    FromPcap {
        /// The capture.
        pcap: PathBuf,
        /// The sensor metadata JSON.
        #[arg(long)]
        metadata: PathBuf,
        /// Output folder (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Voxel-grid downsampling (centroid per voxel); drops invalid points first.
    Downsample {
        /// Input file.
        input: PathBuf,
        /// Output file (.pcd or .ply), written atomically.
        output: PathBuf,
        /// Voxel edge length in metres.
        #[arg(long, default_value_t = 0.25)]
        voxel: f32,
        #[command(flatten)]
        encoding: EncodingArgs,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
}

/// Output encoding flags (default: binary).
#[derive(Args)]
#[group(multiple = false)]
pub struct EncodingArgs {
    /// Text (PCD `ascii`, PLY `ascii`).
    #[arg(long)]
    ascii: bool,
    /// Binary (PCD `binary`, PLY `binary_little_endian`); the default.
    #[arg(long)]
    binary: bool,
    /// PCD `binary_compressed` (LZF); PCD only.
    #[arg(long)]
    compressed: bool,
    /// PLY `binary_big_endian`; PLY only.
    #[arg(long)]
    big_endian: bool,
}

impl EncodingArgs {
    fn encoding(&self) -> Encoding {
        match (self.ascii, self.compressed, self.big_endian) {
            (true, _, _) => Encoding::Ascii,
            (_, true, _) => Encoding::Compressed,
            (_, _, true) => Encoding::BinaryBigEndian,
            _ => Encoding::Binary,
        }
    }
}

/// Runs one `cloud` subcommand.
pub fn run(cmd: CloudCommand) -> Result<()> {
    match cmd {
        CloudCommand::Info { file, json } => info(&file, json),
        CloudCommand::Convert { input, output, encoding } => {
            let cloud = storey_cloud::read(&input)?;
            storey_cloud::write(&output, &cloud, encoding.encoding())?;
            outln!("{}: {} points written", output.display(), cloud.len());
            Ok(())
        }
        CloudCommand::Downsample { input, output, voxel, encoding, json } => {
            downsample(&input, &output, voxel, encoding.encoding(), json)
        }
        CloudCommand::FromPcap { pcap, metadata, out, json } => from_pcap(&pcap, &metadata, &out, json),
    }
}

fn type_name(t: ScalarType) -> &'static str {
    match t {
        ScalarType::I8 => "i8",
        ScalarType::U8 => "u8",
        ScalarType::I16 => "i16",
        ScalarType::U16 => "u16",
        ScalarType::I32 => "i32",
        ScalarType::U32 => "u32",
        ScalarType::I64 => "i64",
        ScalarType::U64 => "u64",
        ScalarType::F32 => "f32",
        ScalarType::F64 => "f64",
    }
}

fn info(file: &Path, as_json: bool) -> Result<()> {
    let (cloud, format) = storey_cloud::read_detect(file)?;
    let (width, height) = cloud.shape().unwrap_or((cloud.len(), 1));
    let invalid = cloud.count_invalid();
    let bounds = cloud.bounds();
    let format = match format {
        Format::Pcd => "pcd",
        Format::Ply => "ply",
    };
    if as_json {
        let fields: Vec<_> = cloud
            .fields()
            .iter()
            .map(|f| json!({"name": f.name, "type": type_name(f.data.scalar_type()), "count": f.count}))
            .collect();
        let out = json!({
            "file": file.display().to_string(),
            "format": format,
            "points": cloud.len(),
            "fields": fields,
            "width": width,
            "height": height,
            "organized": cloud.shape().is_some(),
            "bounds": bounds.map(|(min, max)| json!({"min": min, "max": max})),
            "invalid": invalid,
        });
        outln!("{out}");
        return Ok(());
    }
    let fields: Vec<String> = cloud
        .fields()
        .iter()
        .map(|f| {
            let count = if f.count > 1 { format!("[{}]", f.count) } else { String::new() };
            format!("{}:{}{count}", f.name, type_name(f.data.scalar_type()))
        })
        .collect();
    outln!("file     {} ({format})", file.display());
    outln!("points   {} ({invalid} invalid: non-finite or exactly at the origin)", cloud.len());
    outln!("fields   x y z {}", fields.join(" "));
    let kind = if cloud.shape().is_some() { "organized" } else { "unorganized" };
    outln!("shape    {width} x {height} ({kind})");
    match bounds {
        Some((lo, hi)) => outln!(
            "bounds   x {:.3} .. {:.3}, y {:.3} .. {:.3}, z {:.3} .. {:.3} m",
            lo[0],
            hi[0],
            lo[1],
            hi[1],
            lo[2],
            hi[2]
        ),
        None => outln!("bounds   none (no valid points)"),
    }
    Ok(())
}

fn downsample(input: &Path, output: &Path, voxel: f32, encoding: Encoding, as_json: bool) -> Result<()> {
    let cloud = storey_cloud::read(input)?;
    let t0 = Instant::now();
    let valid = storey_cloud::remove_invalid(&cloud, 0.0, f32::INFINITY);
    let down = storey_cloud::voxel_downsample(valid.points(), voxel).with_context(|| format!("--voxel {voxel}"))?;
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    let out = PointCloud::from_points(down);
    storey_cloud::write(output, &out, encoding)?;
    if as_json {
        let j = json!({
            "input_points": cloud.len(),
            "invalid_dropped": cloud.len() - valid.len(),
            "output_points": out.len(),
            "voxel_m": voxel,
            "time_ms": ms,
            "output": output.display().to_string(),
        });
        outln!("{j}");
    } else {
        outln!(
            "{} -> {}: {} points ({} invalid dropped) -> {} at {voxel} m in {ms:.1} ms",
            input.display(),
            output.display(),
            cloud.len(),
            cloud.len() - valid.len(),
            out.len()
        );
    }
    Ok(())
}

fn from_pcap(pcap: &Path, metadata: &Path, out: &Path, as_json: bool) -> Result<()> {
    let info = storey_drivers::SensorInfo::from_file(metadata)?;
    let replay = storey_drivers::read_pcap(pcap, &info)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut frames = Vec::new();
    for (frame, cloud) in replay.frames.iter().zip(&replay.clouds).filter(|(f, _)| f.complete) {
        let file = out.join(format!("frame_{:06}.pcd", frame.frame_id));
        storey_cloud::write(&file, cloud, Encoding::Binary)?;
        frames.push(json!({"file": file.display().to_string(), "frame_id": frame.frame_id, "points": cloud.len()}));
    }
    let s = &replay.stats;
    if as_json {
        let j = json!({
            "frames": frames,
            "packets": s.packets,
            "partial_frames": s.partial_frames,
            "dropped_packets": s.errors,
        });
        outln!("{j}");
    } else {
        for f in &frames {
            outln!("{} frame {} {} points", f["file"].as_str().unwrap_or_default(), f["frame_id"], f["points"]);
        }
        outln!(
            "{} packets, {} complete frames written, {} partial frames skipped, dropped packets: {:?}",
            s.packets,
            s.complete_frames,
            s.partial_frames,
            s.errors
        );
    }
    Ok(())
}
