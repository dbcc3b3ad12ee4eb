//! Times storey's ONNX runtime on its own segmentation network: `--views` seeded simulator
//! views (`tests/common/views.rs`, held out from training) resized and normalised as
//! `OnnxSegmenter` does, one warm-up run, then `--runs` passes over them. Writes the input
//! tensors (`OUT/inputs.f32`, little-endian, N × 1 × 120 × 160) and the logits
//! (`OUT/logits.f32`, N × 3 × 480 × 640) for a peer runtime to be timed and checked on,
//! and prints one JSON object: the median and minimum milliseconds a view. Used by
//! `bench/segment_vs_onnxruntime.sh`.
//!
//! `cargo run --release -p storey-perceive --example segment_timing -- --out DIR [--views 8] [--runs 5]`

#[path = "../tests/common/views.rs"]
#[allow(dead_code)]
mod views;

use std::io::Write;
use std::time::Instant;
use storey_perceive::OnnxSegmenter;
use storey_perceive::apriltag::GrayImage;
use storey_perceive::onnx::{ELEVATOR_SEG_MODEL, Model};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let arg = |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let out = std::path::PathBuf::from(arg("--out").ok_or("--out DIR")?);
    let n: usize = arg("--views").map_or(Ok(8), |s| s.parse())?;
    let runs: usize = arg("--runs").map_or(Ok(5), |s| s.parse())?;
    std::fs::create_dir_all(&out)?;
    let net = OnnxSegmenter::builtin()?;
    let model = Model::from_bytes(ELEVATOR_SEG_MODEL, "models/elevator-seg.onnx")?;
    let inputs: Vec<_> = views::views(0xBE7C_0000, n)
        .iter()
        .map(|v| GrayImage::new(v.width, v.height, &v.pixels).map(|g| net.input(&g)))
        .collect::<Result<_, _>>()?;
    let mut file = std::io::BufWriter::new(std::fs::File::create(out.join("inputs.f32"))?);
    for t in &inputs {
        file.write_all(&t.data.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<_>>())?;
    }
    file.flush()?;
    let mut logits = std::io::BufWriter::new(std::fs::File::create(out.join("logits.f32"))?);
    for t in &inputs {
        let y = model.run(t.clone())?;
        logits.write_all(&y.data.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<_>>())?;
    }
    logits.flush()?;
    let mut times = Vec::new();
    for _ in 0..runs {
        for t in &inputs {
            let input = t.clone();
            let start = Instant::now();
            std::hint::black_box(model.run(input)?);
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    times.sort_by(f64::total_cmp);
    println!(
        "{{\"views\": {n}, \"runs\": {runs}, \"median_ms\": {:.3}, \"min_ms\": {:.3}}}",
        times[times.len() / 2],
        times[0]
    );
    Ok(())
}
