//! Pictures of the integrated navigation map: per floor a top view of its cloud with the
//! graph (nodes coloured by kind), and a side view of the stacked building.

use crate::graph::{Graph, NodeKind};
use image::{ImageEncoder, Rgb, RgbImage};
use storey_cloud::Point;

/// Pixels per metre of the views (5 cm per pixel).
pub const PX_PER_M: f64 = 20.0;
/// Largest image side (px); bigger maps are drawn at a coarser scale.
const MAX_SIDE: f64 = 4000.0;
const MARGIN_PX: f64 = 20.0;

/// Colour of a node kind in the pictures (documented in the README).
pub fn kind_colour(k: &NodeKind) -> [u8; 3] {
    match k {
        NodeKind::EndPoint => [220, 40, 40],
        NodeKind::Intersection { .. } => [240, 150, 0],
        NodeKind::Ordinary => [90, 90, 90],
        NodeKind::Elevator { .. } => [150, 40, 200],
        NodeKind::Destination { .. } => [30, 160, 60],
        NodeKind::Dock => [0, 170, 210],
    }
}

struct Canvas {
    img: RgbImage,
    lo: [f64; 2],
    scale: f64,
    height: u32,
}

impl Canvas {
    fn new(points: impl Iterator<Item = [f64; 2]> + Clone) -> Canvas {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in points {
            for a in 0..2 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        if lo[0] > hi[0] {
            (lo, hi) = ([0.0; 2], [1.0; 2]);
        }
        let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-3);
        let scale = PX_PER_M.min((MAX_SIDE - 2.0 * MARGIN_PX) / span);
        let w = ((hi[0] - lo[0]) * scale + 2.0 * MARGIN_PX).ceil() as u32;
        let h = ((hi[1] - lo[1]) * scale + 2.0 * MARGIN_PX).ceil() as u32;
        Canvas { img: RgbImage::from_pixel(w.max(1), h.max(1), Rgb([255, 255, 255])), lo, scale, height: h.max(1) }
    }

    fn px(&self, p: [f64; 2]) -> (i64, i64) {
        let x = (p[0] - self.lo[0]) * self.scale + MARGIN_PX;
        let y = self.height as f64 - ((p[1] - self.lo[1]) * self.scale + MARGIN_PX);
        (x.round() as i64, y.round() as i64)
    }

    fn dot(&mut self, (x, y): (i64, i64), r: i64, c: [u8; 3]) {
        for dy in -r..=r {
            for dx in -r..=r {
                let (px, py) = (x + dx, y + dy);
                if px >= 0 && py >= 0 && (px as u32) < self.img.width() && (py as u32) < self.img.height() {
                    self.img.put_pixel(px as u32, py as u32, Rgb(c));
                }
            }
        }
    }

    fn line(&mut self, a: [f64; 2], b: [f64; 2], c: [u8; 3]) {
        self.wide_line(a, b, c, 0);
    }

    fn wide_line(&mut self, a: [f64; 2], b: [f64; 2], c: [u8; 3], r: i64) {
        let (pa, pb) = (self.px(a), self.px(b));
        let n = (pb.0 - pa.0).abs().max((pb.1 - pa.1).abs()).max(1);
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let p =
                (pa.0 + ((pb.0 - pa.0) as f64 * t).round() as i64, pa.1 + ((pb.1 - pa.1) as f64 * t).round() as i64);
            self.dot(p, r, c);
        }
    }
}

/// Top view of floor `floor` of `g` over its cloud (in the floor's frame `M_k`).
pub fn render_floor(g: &Graph, floor: usize, cloud: &[Point]) -> RgbImage {
    render_floor_tracks(g, floor, cloud, &[])
}

/// Where a floor's map frame lands in its top view: pixel column
/// `margin_px + (x - origin_m[0]) * px_per_m`, row `height_px - margin_px - (y - origin_m[1]) * px_per_m`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PlanView {
    /// Map-frame point at the margin's corner (m).
    pub origin_m: [f64; 2],
    /// Scale (px per m).
    pub px_per_m: f64,
    /// Margin (px).
    pub margin_px: f64,
    /// Image width (px).
    pub width_px: u32,
    /// Image height (px).
    pub height_px: u32,
}

/// [`render_floor`] and the transform from the floor's map frame to its pixels (to draw
/// live positions over it, as the control center's dashboard does).
pub fn render_floor_view(g: &Graph, floor: usize, cloud: &[Point]) -> (RgbImage, PlanView) {
    let img = render_floor(g, floor, cloud);
    let nodes = (0..g.nodes.len()).filter(|&i| g.nodes[i].floor.0 as usize == floor).map(|i| g.nodes[i].position);
    let c = Canvas::new(cloud.iter().map(|p| [p[0] as f64, p[1] as f64]).chain(nodes));
    let view = PlanView {
        origin_m: c.lo,
        px_per_m: c.scale,
        margin_px: MARGIN_PX,
        width_px: img.width(),
        height_px: c.height,
    };
    (img, view)
}

/// [`render_floor`] with polylines drawn over it (trajectories: truth, estimate), each
/// with its colour, in the floor's frame.
pub fn render_floor_tracks(g: &Graph, floor: usize, cloud: &[Point], tracks: &[(&[[f64; 2]], [u8; 3])]) -> RgbImage {
    let nodes: Vec<usize> = (0..g.nodes.len()).filter(|&i| g.nodes[i].floor.0 as usize == floor).collect();
    let pts = cloud.iter().map(|p| [p[0] as f64, p[1] as f64]).chain(nodes.iter().map(|&i| g.nodes[i].position));
    let mut c = Canvas::new(pts);
    for p in cloud {
        let q = c.px([p[0] as f64, p[1] as f64]);
        c.dot(q, 0, [185, 185, 185]);
    }
    for e in g.edges.iter().filter(|e| g.nodes[e.from].floor.0 as usize == floor) {
        c.line(g.nodes[e.from].position, g.nodes[e.to].position, [40, 70, 160]);
    }
    for &i in &nodes {
        let q = c.px(g.nodes[i].position);
        c.dot(q, 3, kind_colour(&g.nodes[i].kind));
    }
    for (track, colour) in tracks {
        for w in track.windows(2) {
            c.wide_line(w[0], w[1], *colour, 1);
        }
    }
    c.img
}

/// Side view (x horizontal, z up) of points in the building frame, one colour per floor.
pub fn render_side(floors: &[Vec<Point>]) -> RgbImage {
    let all = floors.iter().flat_map(|f| f.iter().map(|p| [p[0] as f64, p[2] as f64]));
    let mut c = Canvas::new(all);
    let palette = [
        [200, 60, 60],
        [60, 140, 60],
        [60, 80, 200],
        [200, 140, 0],
        [140, 60, 180],
        [0, 150, 160],
        [120, 120, 120],
        [200, 80, 150],
    ];
    for (k, f) in floors.iter().enumerate() {
        for p in f {
            let q = c.px([p[0] as f64, p[2] as f64]);
            c.dot(q, 0, palette[k % palette.len()]);
        }
    }
    c.img
}

/// PNG bytes of an image.
pub fn png_bytes(img: &RgbImage) -> crate::Result<Vec<u8>> {
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(img.as_raw(), img.width(), img.height(), image::ExtendedColorType::Rgb8)
        .map_err(|e| crate::Error::Element { file: "png".into(), element: "image".into(), message: e.to_string() })?;
    Ok(out)
}

/// The same top view as SVG, with each named node labelled (names, room numbers, banks).
pub fn render_floor_svg(g: &Graph, floor: usize, cloud: &[Point]) -> String {
    let nodes: Vec<usize> = (0..g.nodes.len()).filter(|&i| g.nodes[i].floor.0 as usize == floor).collect();
    let pts = cloud.iter().map(|p| [p[0] as f64, p[1] as f64]).chain(nodes.iter().map(|&i| g.nodes[i].position));
    let c = Canvas::new(pts);
    let (w, h) = (c.img.width(), c.img.height());
    let esc = |s: &str| s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;");
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    );
    svg.push_str("<g fill=\"#b9b9b9\">\n");
    for p in cloud {
        let (x, y) = c.px([p[0] as f64, p[1] as f64]);
        svg.push_str(&format!("<rect x=\"{x}\" y=\"{y}\" width=\"1\" height=\"1\"/>\n"));
    }
    svg.push_str("</g>\n<g stroke=\"#2846a0\" stroke-width=\"1.5\">\n");
    for e in g.edges.iter().filter(|e| g.nodes[e.from].floor.0 as usize == floor) {
        let ((x1, y1), (x2, y2)) = (c.px(g.nodes[e.from].position), c.px(g.nodes[e.to].position));
        svg.push_str(&format!("<line x1=\"{x1}\" y1=\"{y1}\" x2=\"{x2}\" y2=\"{y2}\"/>\n"));
    }
    svg.push_str("</g>\n<g font-family=\"sans-serif\" font-size=\"11\">\n");
    for &i in &nodes {
        let n = &g.nodes[i];
        let (x, y) = c.px(n.position);
        let [r, gg, b] = kind_colour(&n.kind);
        svg.push_str(&format!(
            "<circle cx=\"{x}\" cy=\"{y}\" r=\"4\" fill=\"rgb({r},{gg},{b})\"><title>node {}</title></circle>\n",
            n.id
        ));
        let label = match (&n.name, &n.kind) {
            (Some(name), _) => Some(name.clone()),
            (None, NodeKind::Destination { room }) => Some(room.clone()),
            (None, NodeKind::Elevator { car, .. }) => Some(car.clone()),
            _ => None,
        };
        if let Some(l) = label {
            svg.push_str(&format!("<text x=\"{}\" y=\"{}\">{}</text>\n", x + 6, y - 6, esc(&l)));
        }
    }
    svg.push_str("</g>\n</svg>\n");
    svg
}
