//! AprilTag detection, family tag36h11: the docking markers of the seed paper (IV.D.4,
//! Fig. 10-11).
//!
//! The detector is the AprilTag 3 pipeline of the reference C library (AprilRobotics,
//! Wang & Olson 2016) written in Rust: adaptive threshold, connected components, edge
//! clusters between black and white components, quads fitted by weighted lines, decoding
//! by a homography with a black/white level model and a sharpened bit grid, and overlapping
//! detections of one id reduced to the best. Corners come in the reference's order and
//! pixel convention (pixel (x, y) covers [x, x+1) × [y, y+1)): the tag's bottom-left,
//! bottom-right, top-right, top-left as its bitmap is drawn, i.e. the tag coordinates
//! (-1, 1), (1, 1), (1, -1), (-1, -1).
//!
//! [`tag_pose`] gives the 6-DoF pose of a detected tag from the camera intrinsics and the
//! tag's size, and from it the distance and bearing that Algorithm 2's docking uses.
//!
//! ```
//! use storey_perceive::apriltag::{GrayImage, TagDetector, TagOptions, render_tag};
//! // Tag 7 drawn 20 px per cell on a white page.
//! let (w, h) = (300, 300);
//! let mut page = vec![255u8; w * h];
//! render_tag(7, 20, &mut page, w, 50, 50).unwrap();
//! let mut det = TagDetector::new(TagOptions::default()).unwrap();
//! let tags = det.detect(&GrayImage::new(w, h, &page).unwrap());
//! assert_eq!(tags.len(), 1);
//! assert_eq!(tags[0].id, 7);
//! // The tag's top-left outer corner (its black border) is at (70, 70).
//! let [x, y] = tags[0].corners[3];
//! assert!((x - 70.0).abs() < 0.1 && (y - 70.0).abs() < 0.1);
//! ```

mod decode;
mod pose;
mod quad;
mod tag36h11;

pub use pose::{Intrinsics, TagPose, tag_pose};

use crate::{Error, Result};
use decode::{Homography, project};
use serde::{Deserialize, Serialize};

/// The number of tags in tag36h11.
pub const TAG36H11_COUNT: usize = tag36h11::CODES.len();

/// A borrowed 8-bit grayscale image, row-major without padding.
#[derive(Clone, Copy, Debug)]
pub struct GrayImage<'a> {
    width: usize,
    height: usize,
    data: &'a [u8],
}

impl<'a> GrayImage<'a> {
    /// The largest side the detector takes (its boundary points are kept at half-pixel
    /// resolution in 16 bits).
    pub const MAX_SIDE: usize = 32_000;

    /// Wraps `data` (`width × height` bytes, each side at most [`Self::MAX_SIDE`]).
    pub fn new(width: usize, height: usize, data: &'a [u8]) -> Result<Self> {
        if width > Self::MAX_SIDE || height > Self::MAX_SIDE {
            return Err(Error::Setting {
                name: "image",
                value: format!("{width}×{height}"),
                expected: "at most 32000 px a side",
            });
        }
        if width.checked_mul(height) != Some(data.len()) {
            return Err(Error::Setting {
                name: "image",
                value: format!("{width}×{height} with {} bytes", data.len()),
                expected: "width × height bytes",
            });
        }
        Ok(GrayImage { width, height, data })
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The pixels.
    pub fn data(&self) -> &'a [u8] {
        self.data
    }
}

/// The widest and tallest image [`decode_gray`] accepts (pixels).
pub const MAX_IMAGE_SIDE: u32 = 16_384;

/// The most pixels [`decode_gray`] accepts (64 Mpx, e.g. 8192 × 8192; a camera's
/// frame is a few).
pub const MAX_IMAGE_PIXELS: u64 = 64 << 20;

/// Most bytes the decoder may allocate for one image (64 Mpx of 16-bit RGBA).
pub const MAX_IMAGE_BYTES: u64 = 512 << 20;

/// A PNG or JPEG (the bytes of a file named `src`) as 8-bit gray, by [`luma_601`]:
/// `(width, height, pixels)`. An image wider or taller than [`MAX_IMAGE_SIDE`], larger
/// than [`MAX_IMAGE_PIXELS`] or decoding into more than [`MAX_IMAGE_BYTES`] is an error
/// read from its header, before anything that large is allocated; so are other formats
/// and broken files, each naming `src`.
pub fn decode_gray(bytes: &[u8], src: &str) -> crate::Result<(usize, usize, Vec<u8>)> {
    let bad = |message: String| crate::Error::Image { src: src.to_owned(), message };
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| bad(format!("reading: {e}")))?;
    if reader.format().is_none() {
        return Err(bad("not a PNG or JPEG image".into()));
    }
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    limits.max_alloc = Some(MAX_IMAGE_BYTES);
    use image::ImageDecoder;
    let mut decoder = reader.into_decoder().map_err(|e| bad(e.to_string()))?;
    decoder.set_limits(limits).map_err(|e| bad(e.to_string()))?;
    let (w, h) = decoder.dimensions();
    if w as u64 * h as u64 > MAX_IMAGE_PIXELS {
        return Err(bad(format!("{w} x {h} pixels; at most {MAX_IMAGE_PIXELS}")));
    }
    let img = image::DynamicImage::from_decoder(decoder).map_err(|e| bad(e.to_string()))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let gray = match img {
        image::DynamicImage::ImageLuma8(g) => g.into_raw(),
        other => luma_601(other.to_rgb8().as_raw()),
    };
    Ok((w, h, gray))
}

/// The luma of packed RGB pixels by ITU-R BT.601 (0.299 R + 0.587 G + 0.114 B, rounded):
/// the Y a JPEG stores, which the reference library's own test reads from its photos.
/// A trailing partial pixel is ignored.
pub fn luma_601(rgb: &[u8]) -> Vec<u8> {
    rgb.chunks_exact(3)
        .map(|p| (0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64).round() as u8)
        .collect()
}

/// Settings of the [`TagDetector`]; the defaults are the reference library's, but for
/// `quad_decimate` (1: quads on the full image, where the reference uses 2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TagOptions {
    /// Find quads on every n-th pixel of every n-th row (1, 2, 3, ...): n² times fewer
    /// pixels for small loss on small tags; decoding always uses the full image.
    pub quad_decimate: usize,
    /// Weight of the Laplacian sharpening of the sampled bit grid.
    pub decode_sharpening: f64,
    /// Most bit errors corrected (tag36h11 has distance 11: 0-3 are safe, 2 is usual).
    pub max_hamming: u32,
    /// Tiles whose neighbourhood spans fewer gray levels are not thresholded.
    pub min_white_black_diff: u8,
    /// Edge clusters with fewer points are skipped.
    pub min_cluster_pixels: usize,
    /// Corner candidates kept per cluster.
    pub max_nmaxima: usize,
    /// Quads with a corner sharper than this or flatter than 180° minus this are
    /// rejected (degrees).
    pub critical_angle_deg: f64,
    /// Largest mean squared distance of an edge's points from its line (px²).
    pub max_line_fit_mse: f64,
    /// Moves each edge onto the strongest gradient across it in the full image before
    /// decoding: the edge clusters sit on pixel boundaries, so an edge along a pixel row
    /// or column is otherwise off by up to half a pixel (the reference's
    /// `refine_edges`, on by default there too).
    pub refine_edges: bool,
}

impl Default for TagOptions {
    fn default() -> Self {
        TagOptions {
            quad_decimate: 1,
            decode_sharpening: 0.25,
            max_hamming: 2,
            min_white_black_diff: 5,
            min_cluster_pixels: 5,
            max_nmaxima: 10,
            critical_angle_deg: 10.0,
            max_line_fit_mse: 10.0,
            refine_edges: true,
        }
    }
}

impl TagOptions {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |name: &'static str, value: String, expected: &'static str| Err(Error::Setting { name, value, expected });
        if !(1..=8).contains(&self.quad_decimate) {
            return bad("quad_decimate", self.quad_decimate.to_string(), "1 to 8");
        }
        if !(0.0..=10.0).contains(&self.decode_sharpening) {
            return bad("decode_sharpening", self.decode_sharpening.to_string(), "0 to 10");
        }
        if self.max_hamming > 3 {
            return bad("max_hamming", self.max_hamming.to_string(), "0 to 3 (tag36h11 has distance 11)");
        }
        if self.max_nmaxima < 4 {
            return bad("max_nmaxima", self.max_nmaxima.to_string(), "at least 4");
        }
        if !(self.critical_angle_deg > 0.0 && self.critical_angle_deg < 90.0) {
            return bad("critical_angle_deg", self.critical_angle_deg.to_string(), "in (0, 90)");
        }
        if self.max_line_fit_mse.is_nan() || self.max_line_fit_mse <= 0.0 {
            return bad("max_line_fit_mse", self.max_line_fit_mse.to_string(), "> 0");
        }
        Ok(())
    }
}

/// A detected tag.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TagDetection {
    /// The tag's id in tag36h11.
    pub id: u32,
    /// Bits corrected.
    pub hamming: u32,
    /// Mean distance of the bits from the black/white threshold (gray levels; low values
    /// are doubtful detections).
    pub decision_margin: f64,
    /// Corners in pixels: tag coordinates (-1, 1), (1, 1), (1, -1), (-1, -1).
    pub corners: [[f64; 2]; 4],
    /// The tag's centre in pixels.
    pub center: [f64; 2],
    /// Tag coordinates ([-1, 1]², x right and y down the bitmap) to pixels.
    pub homography: [[f64; 3]; 3],
}

/// A tag36h11 detector with its buffers, for one image after another.
pub struct TagDetector {
    options: TagOptions,
    stage: quad::QuadStage,
    decimated: Vec<u8>,
}

impl TagDetector {
    /// A detector with `options` (checked).
    pub fn new(options: TagOptions) -> Result<Self> {
        options.validate()?;
        Ok(TagDetector { options, stage: quad::QuadStage::default(), decimated: Vec::new() })
    }

    /// The detector's settings.
    pub fn options(&self) -> &TagOptions {
        &self.options
    }

    /// The tags in `im`, sorted by id and then by centre (row, then column).
    pub fn detect(&mut self, im: &GrayImage) -> Vec<TagDetection> {
        self.detect_below(im, 0)
    }

    /// The tags whose quads lie in rows `first_row..` of `im` (where tags of known height
    /// can appear to a level camera above them): only those rows are searched for quads,
    /// while the edges are refined and the bits decoded on the whole image, so a tag found
    /// is found exactly as [`TagDetector::detect`] finds it.
    pub fn detect_below(&mut self, im: &GrayImage, first_row: usize) -> Vec<TagDetection> {
        let (w, h, f) = (im.width, im.height, self.options.quad_decimate);
        // On the threshold's tile grid (4 pixels, of the decimated image): the band's tiles
        // are the whole image's.
        let top = first_row.min(h) / (4 * f) * (4 * f);
        let (band, bh) = (&im.data[top * w..], h - top);
        let mut quads = if f > 1 {
            let (dw, dh) = (w / f, bh / f);
            self.decimated.clear();
            for y in 0..dh {
                self.decimated.extend((0..dw).map(|x| band[y * f * w + x * f]));
            }
            let mut q = self.stage.quads(&self.decimated, dw, dh, &self.options);
            for quad in &mut q {
                for p in &mut quad.p {
                    for c in p.iter_mut() {
                        *c = (*c - 0.5) * f as f64 + 0.5;
                    }
                }
            }
            q
        } else {
            self.stage.quads(band, w, bh, &self.options)
        };
        for quad in &mut quads {
            for p in &mut quad.p {
                p[1] += top as f64;
            }
        }
        let mut out: Vec<TagDetection> = Vec::new();
        for mut q in quads.drain(..) {
            if self.options.refine_edges {
                refine_edges(&mut q, im, f);
            }
            let Some(hm) = decode::homography(&q.p) else {
                continue;
            };
            let Some(d) = decode::decode(im.data, w, h, &hm, self.options.decode_sharpening, self.options.max_hamming)
            else {
                continue;
            };
            if d.decision_margin < 0.0 {
                continue;
            }
            out.push(detection(&hm, &d));
        }
        dedup(&mut out);
        out.sort_by(|a, b| {
            a.id.cmp(&b.id).then(a.center[1].total_cmp(&b.center[1])).then(a.center[0].total_cmp(&b.center[0]))
        });
        out
    }
}

/// Moves each edge of `q` onto the gradient across it: along the edge, 16 or more points
/// each take the gradient-weighted mean position of a search across the edge (in quarter
/// pixel steps, as far as the decimation plus one pixel), and a line is fitted to them; the corners are the new
/// lines' crossings (the reference's `refine_edges`). Unlike the reference, the image is
/// sampled bilinearly, not at the pixel the point falls in: nearest-pixel samples make
/// each point's estimate jump by an eighth of a pixel as the search grid slides over a
/// pixel boundary, which tilts a sharp edge's line (0.2 px at the corners of a clean
/// bitmap, measured).
fn refine_edges(q: &mut quad::Quad, im: &GrayImage, decimate: usize) {
    let mut lines = [[0f64; 4]; 4];
    for (edge, line) in lines.iter_mut().enumerate() {
        let (a, b) = (q.p[edge], q.p[(edge + 1) & 3]);
        let (mut nx, mut ny) = (b[1] - a[1], a[0] - b[0]);
        let mag = (nx * nx + ny * ny).sqrt();
        if mag < 1e-9 {
            return;
        }
        nx /= mag;
        ny /= mag;
        let samples = 16usize.max((mag / 8.0) as usize);
        let (mut mx, mut my, mut mxx, mut mxy, mut myy, mut n) = (0f64, 0f64, 0f64, 0f64, 0f64, 0f64);
        let range = decimate as f64 + 1.0;
        let steps = (range * 8.0).round() as i32;
        for s in 0..samples {
            let alpha = (1.0 + s as f64) / (samples as f64 + 1.0);
            let x0 = alpha * a[0] + (1.0 - alpha) * b[0];
            let y0 = alpha * a[1] + (1.0 - alpha) * b[1];
            let (mut mn, mut count) = (0f64, 0f64);
            for k in 0..=steps {
                let d = -range + k as f64 * 0.25;
                let g1 = decode::bilinear(im.data, im.width, im.height, x0 + (d + 1.0) * nx, y0 + (d + 1.0) * ny);
                let g2 = decode::bilinear(im.data, im.width, im.height, x0 + (d - 1.0) * nx, y0 + (d - 1.0) * ny);
                let (Some(g1), Some(g2)) = (g1, g2) else {
                    continue;
                };
                // Only gradients from the black border out to white count.
                if g1 < g2 {
                    continue;
                }
                let wgt = (g2 - g1) * (g2 - g1);
                mn += wgt * d;
                count += wgt;
            }
            if count == 0.0 {
                continue;
            }
            let n0 = mn / count;
            let (bx, by) = (x0 + n0 * nx, y0 + n0 * ny);
            mx += bx;
            my += by;
            mxx += bx * bx;
            mxy += bx * by;
            myy += by * by;
            n += 1.0;
        }
        if n < 2.0 {
            return;
        }
        let (ex, ey) = (mx / n, my / n);
        let (cxx, cxy, cyy) = (mxx / n - ex * ex, mxy / n - ex * ey, myy / n - ey * ey);
        let theta = 0.5 * (-2.0 * cxy).atan2(cyy - cxx);
        *line = [ex, ey, theta.cos(), theta.sin()];
    }
    for i in 0..4 {
        // A near-parallel pair leaves the corner where it was.
        if let Some(c) = quad::crossing(&lines[i], &lines[(i + 1) & 3]) {
            q.p[i] = c;
        }
    }
}

/// The detection of a decoded quad: its homography turned to the family's orientation.
fn detection(hm: &Homography, d: &decode::Decoded) -> TagDetection {
    let theta = d.rotation as f64 * std::f64::consts::FRAC_PI_2;
    let (s, c) = theta.sin_cos();
    // H · R with R the rotation by theta about the tag's centre.
    let r = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
    let mut h = [[0f64; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            h[i][j] = (0..3).map(|k| hm[i][k] * r[k][j]).sum();
        }
    }
    const CORNERS: [[f64; 2]; 4] = [[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]];
    TagDetection {
        id: d.id,
        hamming: d.hamming,
        decision_margin: d.decision_margin,
        corners: CORNERS.map(|[x, y]| project(&h, x, y)),
        center: project(&h, 0.0, 0.0),
        homography: h,
    }
}

/// Of overlapping detections of one id keeps the one with fewer bit errors, then the
/// larger decision margin (the reference's rule; non-overlapping duplicates stay).
fn dedup(d: &mut Vec<TagDetection>) {
    let mut keep = vec![true; d.len()];
    for i in 0..d.len() {
        for j in i + 1..d.len() {
            if !keep[i] || !keep[j] || d[i].id != d[j].id || !overlap(&d[i].corners, &d[j].corners) {
                continue;
            }
            let better_j = (d[j].hamming, -d[j].decision_margin) < (d[i].hamming, -d[i].decision_margin);
            if better_j {
                keep[i] = false;
            } else {
                keep[j] = false;
            }
        }
    }
    let mut k = keep.into_iter();
    d.retain(|_| k.next().unwrap_or(false));
}

/// Whether two convex quads overlap (separating axes).
fn overlap(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> bool {
    for poly in [a, b] {
        for i in 0..4 {
            let (p, q) = (poly[i], poly[(i + 1) % 4]);
            let n = [q[1] - p[1], p[0] - q[0]];
            let proj = |s: &[[f64; 2]; 4]| {
                s.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                    let d = v[0] * n[0] + v[1] * n[1];
                    (lo.min(d), hi.max(d))
                })
            };
            let (a0, a1) = proj(a);
            let (b0, b1) = proj(b);
            if a1 < b0 || b1 < a0 {
                return false;
            }
        }
    }
    true
}

/// The bitmap of tag `id`: 10 × 10 cells, row-major, `true` = white (a white margin
/// cell, the black border, the 6 × 6 data bits), as the family's images draw it.
pub fn tag_bitmap(id: u32) -> Result<[[bool; 10]; 10]> {
    let code = *tag36h11::CODES.get(id as usize).ok_or_else(|| Error::Setting {
        name: "tag id",
        value: id.to_string(),
        expected: "0 to 586 (tag36h11)",
    })?;
    let mut b = [[true; 10]; 10];
    for (y, row) in b.iter_mut().enumerate().take(9).skip(1) {
        for (x, cell) in row.iter_mut().enumerate().take(9).skip(1) {
            *cell = if (2..8).contains(&x) && (2..8).contains(&y) {
                (code >> (35 - ((y - 2) * 6 + (x - 2)))) & 1 == 1
            } else {
                false
            };
        }
    }
    Ok(b)
}

/// Draws tag `id` into `page` (row-major, `stride` wide) with its top-left white margin
/// cell at (`x0`, `y0`) and `cell` pixels per cell (black 0, white 255). Errors when it
/// does not fit.
pub fn render_tag(id: u32, cell: usize, page: &mut [u8], stride: usize, x0: usize, y0: usize) -> Result<()> {
    let b = tag_bitmap(id)?;
    let side = 10 * cell;
    if cell == 0 || stride == 0 || x0 + side > stride || (y0 + side) * stride > page.len() {
        return Err(Error::Setting {
            name: "render_tag",
            value: format!("{side} px square at ({x0}, {y0})"),
            expected: "inside the page",
        });
    }
    for (y, row) in b.iter().enumerate() {
        for (x, &white) in row.iter().enumerate() {
            let v = if white { 255 } else { 0 };
            for py in 0..cell {
                let start = (y0 + y * cell + py) * stride + x0 + x * cell;
                page[start..start + cell].fill(v);
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_family_keeps_distance_11_under_rotation() {
        let codes = &tag36h11::CODES;
        assert_eq!(codes.len(), 587);
        let mut least = u32::MAX;
        for (i, &a) in codes.iter().enumerate() {
            let mut r = a;
            for turn in 0..4 {
                if turn > 0 {
                    // A tag must not look like itself turned.
                    least = least.min((a ^ r).count_ones());
                }
                for &b in &codes[i + 1..] {
                    least = least.min((b ^ r).count_ones());
                }
                r = decode::rotate90(r);
            }
            assert_eq!(r, a, "four quarter turns are the identity");
        }
        assert_eq!(least, 11);
    }

    #[test]
    fn every_rotation_and_id_decodes() {
        for id in [0u32, 1, 100, 586] {
            let mut c = tag36h11::CODES[id as usize];
            for turn in 0..4u32 {
                let (got, ham, rot) = decode::nearest_code(c).unwrap();
                assert_eq!((got, ham), (id, 0));
                assert_eq!((rot + turn) % 4, 0, "turn {turn}: {rot}");
                c = decode::rotate90(c);
            }
        }
        // Two flipped bits are corrected.
        let c = tag36h11::CODES[42] ^ (1 << 3) ^ (1 << 30);
        assert_eq!(decode::nearest_code(c).unwrap().0, 42);
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(GrayImage::new(10, 10, &[0; 99]).is_err());
        assert!(tag_bitmap(587).is_err());
        let mut page = [0u8; 100];
        assert!(render_tag(0, 2, &mut page, 10, 0, 0).is_err());
        for o in [
            TagOptions { quad_decimate: 0, ..TagOptions::default() },
            TagOptions { max_hamming: 4, ..TagOptions::default() },
            TagOptions { critical_angle_deg: f64::NAN, ..TagOptions::default() },
        ] {
            assert!(TagDetector::new(o).is_err());
        }
    }

    #[test]
    fn blank_and_tiny_images_give_nothing() {
        let mut d = TagDetector::new(TagOptions::default()).unwrap();
        for (w, h) in [(0, 0), (1, 1), (2, 7), (64, 48)] {
            let px = vec![128u8; w * h];
            assert!(d.detect(&GrayImage::new(w, h, &px).unwrap()).is_empty());
        }
    }
}
