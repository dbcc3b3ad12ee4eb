//! `storey tags`: AprilTag tag36h11 markers in a photo (PNG or JPEG), with each tag's pose
//! when the camera's intrinsics and the tag's size are given.

use anyhow::{Context, Result, bail};
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;
use storey_perceive::apriltag::{GrayImage, Intrinsics, TagDetector, TagOptions, decode_gray, tag_pose};

/// `storey tags` arguments.
#[derive(Args, Debug)]
pub struct TagsArgs {
    /// A PNG or JPEG image.
    image: PathBuf,
    /// The tag family (tag36h11, the docking markers').
    #[arg(long, default_value = "tag36h11")]
    family: String,
    /// The tag's size: the side of its black border (m); with --intrinsics, each tag's pose.
    #[arg(long, value_name = "M")]
    size: Option<f64>,
    /// The camera's intrinsics in pixels.
    #[arg(long, value_name = "FX,FY,CX,CY")]
    intrinsics: Option<String>,
    /// Find quads on every N-th pixel of every N-th row (faster, misses small tags).
    #[arg(long, default_value_t = 1, value_name = "N")]
    quad_decimate: usize,
    /// Keep the corners where the edge clusters put them (the reference test's setting).
    #[arg(long)]
    no_refine_edges: bool,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

fn intrinsics(s: &str) -> Result<Intrinsics> {
    let v = crate::args::numbers(s, "--intrinsics", "FX,FY,CX,CY in pixels", 4, 4)?;
    Ok(Intrinsics { fx: v[0], fy: v[1], cx: v[2], cy: v[3] })
}

pub fn run(a: TagsArgs) -> Result<()> {
    if a.family != "tag36h11" {
        bail!("--family {}: only tag36h11 is supported", a.family);
    }
    let camera = match (&a.intrinsics, a.size) {
        (Some(k), Some(size)) => Some((intrinsics(k)?, size)),
        (None, None) => None,
        _ => bail!("--size and --intrinsics go together (a pose needs both)"),
    };
    let src = a.image.display().to_string();
    let bytes = std::fs::read(&a.image).with_context(|| src.clone())?;
    let (w, h, gray) = decode_gray(&bytes, &src)?;
    let im = GrayImage::new(w, h, &gray)?;
    let options =
        TagOptions { quad_decimate: a.quad_decimate, refine_edges: !a.no_refine_edges, ..TagOptions::default() };
    let mut det = TagDetector::new(options).context("detector settings")?;
    let t0 = Instant::now();
    let tags = det.detect(&im);
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    let mut rows = Vec::new();
    for t in &tags {
        let pose = match &camera {
            Some((k, size)) => Some(tag_pose(t, k, *size).with_context(|| format!("pose of tag {}", t.id))?),
            None => None,
        };
        if !a.json {
            let c: Vec<String> = t.corners.iter().map(|p| format!("({:.2}, {:.2})", p[0], p[1])).collect();
            let mut line = format!(
                "tag {:>3}  hamming {}  margin {:6.1}  centre ({:.2}, {:.2})  corners {}",
                t.id,
                t.hamming,
                t.decision_margin,
                t.center[0],
                t.center[1],
                c.join(" ")
            );
            if let Some(p) = &pose {
                line += &format!(
                    "  distance {:.3} m  bearing {:+.2}°  yaw {:+.2}°  rms {:.2} px",
                    p.distance_m(),
                    p.bearing_deg(),
                    p.yaw_deg(),
                    p.rms_px
                );
            }
            outln!("{line}");
        }
        let mut row = json!({
            "id": t.id,
            "hamming": t.hamming,
            "decision_margin": t.decision_margin,
            "corners": t.corners,
            "center": t.center,
        });
        if let Some(p) = pose {
            row["pose"] = json!({
                "translation_m": p.translation,
                "rotation": p.rotation,
                "distance_m": p.distance_m(),
                "bearing_deg": p.bearing_deg(),
                "yaw_deg": p.yaw_deg(),
                "rms_px": p.rms_px,
            });
        }
        rows.push(row);
    }
    if a.json {
        outln!("{}", json!({"image": a.image, "width": w, "height": h, "family": a.family, "tags": rows, "ms": ms}));
    } else {
        outln!("{} tag(s) in {}×{} ({}) in {ms:.1} ms", tags.len(), w, h, a.image.display());
    }
    Ok(())
}
