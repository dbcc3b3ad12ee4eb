//! Writes the training set of storey's segmentation network: seeded simulator views
//! (`tests/common/views.rs`) at the network's input size, with their true labels.
//!
//! ```text
//! cargo run --release -p storey-perceive --example segmentation_dataset -- OUT_DIR [COUNT] [SEED]
//! ```
//!
//! `OUT_DIR/images.u8` holds COUNT (default 4000, the shipped network's) images of 160 × 120 gray levels, each
//! the camera's 640 × 480 image resized as `OnnxSegmenter` resizes it (the box filter of
//! `storey_perceive::onnx::resize_area`); `OUT_DIR/labels.u8` the labels at the same size,
//! each the most common label of the 4 × 4 pixels it covers; `OUT_DIR/meta.json` the
//! count and size. `scripts/train_segmenter.py` reads them.

#[path = "../tests/common/views.rs"]
#[allow(dead_code)]
mod views;

use std::io::Write;
use storey_perceive::apriltag::GrayImage;
use storey_perceive::onnx::resize_area;

const W: usize = 160;
const H: usize = 120;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = std::path::PathBuf::from(args.next().ok_or("usage: segmentation_dataset OUT_DIR [COUNT] [SEED]")?);
    let count: usize = args.next().map_or(Ok(4000), |s| s.parse())?;
    let seed: u64 = args.next().map_or(Ok(1), |s| s.parse())?;
    std::fs::create_dir_all(&out)?;
    let mut images = std::io::BufWriter::new(std::fs::File::create(out.join("images.u8"))?);
    let mut labels = std::io::BufWriter::new(std::fs::File::create(out.join("labels.u8"))?);
    let mut counts = [0usize; 3];
    // In batches, so the views of one seed do not all sit in memory.
    let batch = 100;
    let mut done = 0;
    while done < count {
        let n = batch.min(count - done);
        for img in views::views(seed.wrapping_mul(1_000_003).wrapping_add(done as u64), n) {
            let small = resize_area(&GrayImage::new(img.width, img.height, &img.pixels)?, W, H);
            images.write_all(&small.iter().map(|&v| v.round().clamp(0.0, 255.0) as u8).collect::<Vec<_>>())?;
            let (fx, fy) = (img.width / W, img.height / H);
            let mut small_labels = vec![0u8; W * H];
            for y in 0..H {
                for x in 0..W {
                    let mut votes = [0usize; 3];
                    for dy in 0..fy {
                        for dx in 0..fx {
                            let l = img.labels[(y * fy + dy) * img.width + x * fx + dx] as usize;
                            votes[l.min(2)] += 1;
                        }
                    }
                    let best = (0..3).max_by_key(|&l| (votes[l], l)).unwrap_or(0);
                    small_labels[y * W + x] = best as u8;
                    counts[best] += 1;
                }
            }
            labels.write_all(&small_labels)?;
        }
        done += n;
        eprintln!("{done} of {count} views");
    }
    images.flush()?;
    labels.flush()?;
    std::fs::write(
        out.join("meta.json"),
        format!("{{\"count\": {count}, \"width\": {W}, \"height\": {H}, \"seed\": {seed}, \"pixels\": {counts:?}}}\n"),
    )?;
    eprintln!("labels (background, elevator_door, robot): {counts:?}");
    Ok(())
}
