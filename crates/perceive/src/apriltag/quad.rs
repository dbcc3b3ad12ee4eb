//! From a grayscale image to candidate quads: the first half of the AprilTag 3 pipeline
//! (Wang & Olson, "AprilTag 2: Efficient and robust fiducial detection", IROS 2016).
//!
//! 1. Adaptive threshold over 4×4 tiles: each pixel is white above the midpoint of the
//!    extremes of its 3×3 tile neighbourhood, black below, and "unknown" where the
//!    neighbourhood's contrast is under `min_white_black_diff`.
//! 2. Connected components of black (4-connected) and white (8-connected) pixels.
//! 3. Every black pixel next to a white one adds the point half-way between them to the
//!    cluster of that (black component, white component) pair, with the direction of the
//!    white side: the boundary between a tag's border and the paper around it.
//! 4. Each cluster is sorted by angle around its centre and cut into four runs that are
//!    each best fitted by a line (weighted by the image gradient); the lines' crossings are
//!    the quad's corners. Clusters that are too small, too far from straight edges, or give
//!    too sharp corners are dropped.
//!
//! Coordinates are pixels with pixel (x, y) covering [x, x+1) × [y, y+1), as the reference
//! C library reports them.

use super::TagOptions;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// A multiplicative hash for the cluster keys (two component roots): SipHash's
/// resistance to chosen keys buys nothing here and cost 5 % of a detection.
#[derive(Default)]
struct MulHasher(u64);

impl Hasher for MulHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
    }

    fn write_u64(&mut self, v: u64) {
        let h = (v ^ (v >> 29)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        self.0 = h ^ (h >> 32);
    }
}

/// The threshold image's "not enough contrast here" value.
const UNKNOWN: u8 = 127;
/// Tile size of the adaptive threshold (pixels).
const TILE: usize = 4;
/// Components smaller than this do not make edge clusters (pixels).
const MIN_COMPONENT: u32 = 25;

/// A candidate quad: corners in the order the line fit found them.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Quad {
    pub(crate) p: [[f64; 2]; 4],
}

/// Reusable buffers of the quad stage.
#[derive(Default)]
pub(crate) struct QuadStage {
    threshold: Vec<u8>,
    tile_min: Vec<u8>,
    tile_max: Vec<u8>,
    parent: Vec<u32>,
    size: Vec<u32>,
}

/// A boundary point in doubled coordinates with the gradient sign towards white.
#[derive(Clone, Copy, Debug)]
struct Pt {
    x: u16,
    y: u16,
    gx: i16,
    gy: i16,
    slope: f32,
}

/// Prefix sums of the weighted moments of the sorted boundary points.
#[derive(Clone, Copy, Default)]
struct Moments {
    mx: f64,
    my: f64,
    mxx: f64,
    mxy: f64,
    myy: f64,
    w: f64,
}

impl QuadStage {
    /// The candidate quads of `im` (`w` × `h`, row-major).
    pub(crate) fn quads(&mut self, im: &[u8], w: usize, h: usize, o: &TagOptions) -> Vec<Quad> {
        if w < 3 || h < 3 {
            return Vec::new();
        }
        self.threshold(im, w, h, o.min_white_black_diff);
        self.components(w, h);
        let clusters = self.clusters(w, h);
        let tag_width = (8 / o.quad_decimate.max(1)).max(3) as f64;
        let cos_critical = o.critical_angle_deg.to_radians().cos();
        let max_points = 2 * (2 * w + 2 * h);
        let mut quads = Vec::new();
        for mut c in clusters {
            if c.len() < o.min_cluster_pixels || c.len() > max_points {
                continue;
            }
            if let Some(q) = fit_quad(&mut c, im, w, h, tag_width, cos_critical, o) {
                quads.push(q);
            }
        }
        quads
    }

    fn threshold(&mut self, im: &[u8], w: usize, h: usize, min_diff: u8) {
        let (tw, th) = (w / TILE, h / TILE);
        self.threshold.clear();
        self.threshold.resize(w * h, UNKNOWN);
        if tw == 0 || th == 0 {
            return;
        }
        // Extremes of each tile: first down the tile's rows per column, then across.
        let mut tmin = vec![255u8; tw * th];
        let mut tmax = vec![0u8; tw * th];
        let (mut col_min, mut col_max) = (vec![0u8; tw * TILE], vec![0u8; tw * TILE]);
        for ty in 0..th {
            col_min.copy_from_slice(&im[ty * TILE * w..][..tw * TILE]);
            col_max.copy_from_slice(&col_min);
            for dy in 1..TILE {
                let row = &im[(ty * TILE + dy) * w..][..tw * TILE];
                for ((lo, hi), &v) in col_min.iter_mut().zip(col_max.iter_mut()).zip(row) {
                    *lo = (*lo).min(v);
                    *hi = (*hi).max(v);
                }
            }
            for tx in 0..tw {
                let c = tx * TILE;
                tmin[ty * tw + tx] = col_min[c..c + TILE].iter().copied().fold(255, u8::min);
                tmax[ty * tw + tx] = col_max[c..c + TILE].iter().copied().fold(0, u8::max);
            }
        }
        // The extremes over each tile's 3×3 neighbourhood.
        self.tile_min.clear();
        self.tile_min.resize(tw * th, 255);
        self.tile_max.clear();
        self.tile_max.resize(tw * th, 0);
        for ty in 0..th {
            for tx in 0..tw {
                let (mut lo, mut hi) = (255u8, 0u8);
                for ny in ty.saturating_sub(1)..(ty + 2).min(th) {
                    for nx in tx.saturating_sub(1)..(tx + 2).min(tw) {
                        lo = lo.min(tmin[ny * tw + nx]);
                        hi = hi.max(tmax[ny * tw + nx]);
                    }
                }
                self.tile_min[ty * tw + tx] = lo;
                self.tile_max[ty * tw + tx] = hi;
            }
        }
        // Per tile row, each column's threshold (pixels past the last whole tile use the
        // nearest tile); 0 marks too little contrast. Then one branch-free pass per row.
        let mut thresh = vec![0u8; w];
        let mut known = vec![0u8; w];
        for y in 0..h {
            let ty = (y / TILE).min(th - 1);
            if y == 0 || (y % TILE == 0 && y / TILE < th) {
                for x in 0..w {
                    let tx = (x / TILE).min(tw - 1);
                    let (lo, hi) = (self.tile_min[ty * tw + tx], self.tile_max[ty * tw + tx]);
                    known[x] = if hi - lo < min_diff { 0 } else { 255 };
                    thresh[x] = lo + (hi - lo) / 2;
                }
            }
            let row = &im[y * w..][..w];
            let out = &mut self.threshold[y * w..][..w];
            for (((o, &v), &t), &k) in out.iter_mut().zip(row).zip(&thresh).zip(&known) {
                let white = if v > t { 255u8 } else { 0 };
                // known: 255 → white or black; 0 → UNKNOWN.
                *o = (white & k) | (UNKNOWN & !k);
            }
        }
    }

    fn components(&mut self, w: usize, h: usize) {
        let n = w * h;
        self.parent.clear();
        self.parent.extend(0..n as u32);
        self.size.clear();
        self.size.resize(n, 1);
        let t = std::mem::take(&mut self.threshold);
        for x in 1..w {
            if t[x] != UNKNOWN && t[x] == t[x - 1] {
                self.union(x, x - 1);
            }
        }
        for y in 1..h {
            let (up_row, row) = (&t[(y - 1) * w..][..w], &t[y * w..][..w]);
            let base = y * w;
            if row[0] != UNKNOWN {
                if up_row[0] == row[0] {
                    self.union(base, base - w);
                }
                if row[0] == 255 && w > 1 && up_row[1] == 255 && up_row[0] != 255 {
                    self.union(base, base - w + 1);
                }
            }
            for x in 1..w {
                let v = row[x];
                if v == UNKNOWN {
                    continue;
                }
                let i = base + x;
                let left_same = row[x - 1] == v;
                let (ul, up) = (up_row[x - 1], up_row[x]);
                if left_same {
                    self.union(i, i - 1);
                }
                // The reference's shortcuts: skip a union that an earlier one implies.
                if up == v && !(left_same && ul == v) {
                    self.union(i, i - w);
                }
                if v == 255 {
                    // Up-left joined already through the left or the up neighbour.
                    if ul == v && !(left_same || up == v) {
                        self.union(i, i - w - 1);
                    }
                    // Up-right is joined to up when they are equal.
                    if x + 1 < w && up_row[x + 1] == v && up != v {
                        self.union(i, i - w + 1);
                    }
                }
            }
        }
        // Every pixel points at its component's root from here on.
        for i in 0..n as u32 {
            let r = self.find(i);
            self.parent[i as usize] = r;
        }
        self.threshold = t;
    }

    fn find(&mut self, mut i: u32) -> u32 {
        while self.parent[i as usize] != i {
            let p = self.parent[i as usize];
            let gp = self.parent[p as usize];
            self.parent[i as usize] = gp;
            i = gp;
        }
        i
    }

    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a as u32), self.find(b as u32));
        if ra == rb {
            return;
        }
        let (sa, sb) = (self.size[ra as usize], self.size[rb as usize]);
        if sa >= sb {
            self.parent[rb as usize] = ra;
            self.size[ra as usize] = sa + sb;
        } else {
            self.parent[ra as usize] = rb;
            self.size[rb as usize] = sa + sb;
        }
    }

    /// The boundary clusters, in the order their first point was met (deterministic).
    /// The boundary clusters, in the order their first point was met (deterministic).
    fn clusters(&mut self, w: usize, h: usize) -> Vec<Vec<Pt>> {
        let t = &self.threshold;
        let mut index: HashMap<u64, usize, BuildHasherDefault<MulHasher>> = HashMap::default();
        let mut last: (u64, usize) = (u64::MAX, 0);
        let mut clusters: Vec<Vec<Pt>> = Vec::new();
        for y in 1..h - 1 {
            let (row, down) = (&t[y * w..][..w], &t[(y + 1) * w..][..w]);
            for x in 1..w - 1 {
                let v0 = row[x];
                if v0 == UNKNOWN {
                    continue;
                }
                let opp = 255 - v0;
                // Most pixels have no opposite neighbour: one test for the four.
                if row[x + 1] != opp && down[x - 1] != opp && down[x] != opp && down[x + 1] != opp {
                    continue;
                }
                let i = y * w + x;
                let r0 = self.parent[i];
                if self.size[r0 as usize] < MIN_COMPONENT {
                    continue;
                }
                for (dx, dy, v1) in
                    [(1i32, 0i32, row[x + 1]), (0, 1, down[x]), (-1, 1, down[x - 1]), (1, 1, down[x + 1])]
                {
                    if v1 != opp {
                        continue;
                    }
                    let j = (i as isize + dy as isize * w as isize + dx as isize) as usize;
                    let r1 = self.parent[j];
                    if self.size[r1 as usize] < MIN_COMPONENT {
                        continue;
                    }
                    let key = if r0 < r1 { ((r1 as u64) << 32) | r0 as u64 } else { ((r0 as u64) << 32) | r1 as u64 };
                    // Neighbouring boundary points mostly belong to the same cluster.
                    let k = if last.0 == key {
                        last.1
                    } else {
                        let k = *index.entry(key).or_insert_with(|| {
                            clusters.push(Vec::new());
                            clusters.len() - 1
                        });
                        last = (key, k);
                        k
                    };
                    let d = v1 as i16 - v0 as i16;
                    clusters[k].push(Pt {
                        x: (2 * x as i32 + dx) as u16,
                        y: (2 * y as i32 + dy) as u16,
                        gx: dx as i16 * d,
                        gy: dy as i16 * d,
                        slope: 0.0,
                    });
                }
            }
        }
        clusters
    }
}

/// Fits a quad to one boundary cluster (the reference library's `fit_quad`).
fn fit_quad(
    c: &mut Vec<Pt>,
    im: &[u8],
    w: usize,
    h: usize,
    tag_width: f64,
    cos_critical: f64,
    o: &TagOptions,
) -> Option<Quad> {
    if c.len() < 24 {
        return None;
    }
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (u16::MAX, 0u16, u16::MAX, 0u16);
    for p in c.iter() {
        xmin = xmin.min(p.x);
        xmax = xmax.max(p.x);
        ymin = ymin.min(p.y);
        ymax = ymax.max(p.y);
    }
    if ((xmax - xmin) as f64) * ((ymax - ymin) as f64) < tag_width {
        return None;
    }
    // A little offset from the box centre so that points spread over more angles.
    let cx = (xmin as f32 + xmax as f32) * 0.5 + 0.05118;
    let cy = (ymin as f32 + ymax as f32) * 0.5 - 0.028581;
    let mut dot = 0f32;
    for p in c.iter_mut() {
        let mut dx = p.x as f32 - cx;
        let mut dy = p.y as f32 - cy;
        dot += dx * p.gx as f32 + dy * p.gy as f32;
        let quadrant = match (dy > 0.0, dx > 0.0) {
            (false, false) => -65536.0,
            (false, true) => 0.0,
            (true, false) => 131072.0,
            (true, true) => 65536.0,
        };
        if dy < 0.0 {
            dy = -dy;
            dx = -dx;
        }
        if dx < 0.0 {
            let t = dx;
            dx = dy;
            dy = -t;
        }
        p.slope = quadrant + dy / dx;
    }
    // The white side must be outside: tag36h11 has a black border on white.
    if dot < 0.0 {
        return None;
    }
    c.sort_unstable_by(|a, b| a.slope.total_cmp(&b.slope));
    c.dedup_by(|b, a| a.x == b.x && a.y == b.y);
    let sz = c.len();
    if sz < 24 {
        return None;
    }
    let lfps = moments(c, im, w, h);
    let idx = segment_maxima(&lfps, o)?;
    let mut lines = [[0f64; 4]; 4];
    for i in 0..4 {
        let (line, _, mse) = fit_line(&lfps, idx[i], idx[(i + 1) & 3]);
        if mse > o.max_line_fit_mse {
            return None;
        }
        lines[i] = line;
    }
    let mut p = [[0f64; 2]; 4];
    for i in 0..4 {
        p[i] = crossing(&lines[i], &lines[(i + 1) & 3])?;
    }
    // Too small (two triangles by Heron's formula).
    let area = triangle(p[0], p[1], p[2]) + triangle(p[2], p[3], p[0]);
    if area < 0.95 * tag_width * tag_width {
        return None;
    }
    // Corners neither too sharp nor too flat, all turning the same way.
    for i in 0..4 {
        let (p0, p1, p2) = (p[i], p[(i + 1) & 3], p[(i + 2) & 3]);
        let (dx1, dy1) = (p1[0] - p0[0], p1[1] - p0[1]);
        let (dx2, dy2) = (p2[0] - p1[0], p2[1] - p1[1]);
        let cos = (dx1 * dx2 + dy1 * dy2) / ((dx1 * dx1 + dy1 * dy1) * (dx2 * dx2 + dy2 * dy2)).sqrt();
        if cos.is_nan() || cos.abs() > cos_critical || dx1 * dy2 < dy1 * dx2 {
            return None;
        }
    }
    Some(Quad { p })
}

/// Where two lines `[x, y, nx, ny]` (a point and the unit normal) cross; `None` when they
/// are near parallel (the reference's 0.001 determinant).
pub(crate) fn crossing(a: &[f64; 4], b: &[f64; 4]) -> Option<[f64; 2]> {
    // The directions are the normals turned by 90°.
    let (a00, a01, a10, a11) = (a[3], -b[3], -a[2], b[2]);
    let det = a00 * a11 - a10 * a01;
    if det.abs() < 0.001 {
        return None;
    }
    let l0 = (a11 * (b[0] - a[0]) - a01 * (b[1] - a[1])) / det;
    Some([a[0] + l0 * a00, a[1] + l0 * a10])
}

fn triangle(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let l = |p: [f64; 2], q: [f64; 2]| ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt();
    let (la, lb, lc) = (l(a, b), l(b, c), l(c, a));
    let s = (la + lb + lc) / 2.0;
    (s * (s - la) * (s - lb) * (s - lc)).max(0.0).sqrt()
}

/// Prefix sums of the moments, each point weighted by the image gradient at it plus one.
fn moments(c: &[Pt], im: &[u8], w: usize, h: usize) -> Vec<Moments> {
    let mut out = Vec::with_capacity(c.len());
    let mut acc = Moments::default();
    for p in c {
        let x = p.x as f64 * 0.5 + 0.5;
        let y = p.y as f64 * 0.5 + 0.5;
        let (ix, iy) = (x as usize, y as usize);
        let mut wgt = 1.0;
        if ix > 0 && ix + 1 < w && iy > 0 && iy + 1 < h {
            let gx = im[iy * w + ix + 1] as f64 - im[iy * w + ix - 1] as f64;
            let gy = im[(iy + 1) * w + ix] as f64 - im[(iy - 1) * w + ix] as f64;
            wgt += (gx * gx + gy * gy).sqrt();
        }
        acc.mx += wgt * x;
        acc.my += wgt * y;
        acc.mxx += wgt * x * x;
        acc.mxy += wgt * x * y;
        acc.myy += wgt * y * y;
        acc.w += wgt;
        out.push(acc);
    }
    out
}

/// The weighted line through points `i0..=i1` (cyclic): `([x, y, nx, ny], sse, mse)`.
fn fit_line(l: &[Moments], i0: usize, i1: usize) -> ([f64; 4], f64, f64) {
    let sz = l.len();
    let sub = |a: Moments, b: Moments| Moments {
        mx: a.mx - b.mx,
        my: a.my - b.my,
        mxx: a.mxx - b.mxx,
        mxy: a.mxy - b.mxy,
        myy: a.myy - b.myy,
        w: a.w - b.w,
    };
    let (m, n) = if i0 < i1 {
        let m = if i0 > 0 { sub(l[i1], l[i0 - 1]) } else { l[i1] };
        (m, i1 - i0 + 1)
    } else {
        let a = if i0 > 0 { sub(l[sz - 1], l[i0 - 1]) } else { l[sz - 1] };
        let b = l[i1];
        let m = Moments {
            mx: a.mx + b.mx,
            my: a.my + b.my,
            mxx: a.mxx + b.mxx,
            mxy: a.mxy + b.mxy,
            myy: a.myy + b.myy,
            w: a.w + b.w,
        };
        (m, sz - i0 + i1 + 1)
    };
    let ex = m.mx / m.w;
    let ey = m.my / m.w;
    let cxx = m.mxx / m.w - ex * ex;
    let cxy = m.mxy / m.w - ex * ey;
    let cyy = m.myy / m.w - ey * ey;
    let root = ((cxx - cyy) * (cxx - cyy) + 4.0 * cxy * cxy).sqrt();
    let eig_small = 0.5 * (cxx + cyy - root);
    let eig = 0.5 * (cxx + cyy + root);
    let (nx1, ny1) = (cxx - eig, cxy);
    let (nx2, ny2) = (cxy, cyy - eig);
    let (m1, m2) = (nx1 * nx1 + ny1 * ny1, nx2 * nx2 + ny2 * ny2);
    let (nx, ny, mm) = if m1 > m2 { (nx1, ny1, m1) } else { (nx2, ny2, m2) };
    let len = mm.sqrt();
    let (nx, ny) = if len < 1e-12 { (0.0, 0.0) } else { (nx / len, ny / len) };
    ([ex, ey, nx, ny], n as f64 * eig_small, eig_small)
}

/// The four corner indices: of the (at most `max_nmaxima`) local maxima of the smoothed
/// line-fit error, the four whose lines fit best.
fn segment_maxima(l: &[Moments], o: &TagOptions) -> Option<[usize; 4]> {
    let sz = l.len();
    let ksz = (sz / 12).min(20);
    if ksz < 2 {
        return None;
    }
    let errs: Vec<f64> = (0..sz).map(|i| fit_line(l, (i + sz - ksz) % sz, (i + ksz) % sz).1).collect();
    // Gaussian low-pass, sigma 1, cut at 5 %: 7 taps.
    const F: [f64; 7] = [
        0.011108996538242306,
        0.1353352832366127,
        0.6065306597126334,
        1.0,
        0.6065306597126334,
        0.1353352832366127,
        0.011108996538242306,
    ];
    let smooth: Vec<f64> = (0..sz)
        .map(|i| F.iter().enumerate().map(|(k, f)| errs[(i + k + sz * 2 - 3) % sz] * (*f as f32 as f64)).sum())
        .collect();
    let mut maxima: Vec<(usize, f64)> = (0..sz)
        .filter(|&i| smooth[i] > smooth[(i + 1) % sz] && smooth[i] > smooth[(i + sz - 1) % sz])
        .map(|i| (i, smooth[i]))
        .collect();
    if maxima.len() < 4 {
        return None;
    }
    if maxima.len() > o.max_nmaxima {
        let mut e: Vec<f64> = maxima.iter().map(|m| m.1).collect();
        e.sort_by(|a, b| b.total_cmp(a));
        let cut = e[o.max_nmaxima];
        maxima.retain(|m| m.1 > cut);
    }
    let n = maxima.len();
    let mut best = f64::INFINITY;
    let mut best_idx = [0usize; 4];
    let max_dot = o.critical_angle_deg.to_radians().cos();
    for m0 in 0..n.saturating_sub(3) {
        let i0 = maxima[m0].0;
        for m1 in m0 + 1..n - 2 {
            let i1 = maxima[m1].0;
            let (p01, e01, mse01) = fit_line(l, i0, i1);
            if mse01 > o.max_line_fit_mse {
                continue;
            }
            for m2 in m1 + 1..n - 1 {
                let i2 = maxima[m2].0;
                let (p12, e12, mse12) = fit_line(l, i1, i2);
                if mse12 > o.max_line_fit_mse {
                    continue;
                }
                if (p01[2] * p12[2] + p01[3] * p12[3]).abs() > max_dot {
                    continue;
                }
                for &(i3, _) in &maxima[m2 + 1..n] {
                    let (_, e23, mse23) = fit_line(l, i2, i3);
                    if mse23 > o.max_line_fit_mse {
                        continue;
                    }
                    let (_, e30, mse30) = fit_line(l, i3, i0);
                    if mse30 > o.max_line_fit_mse {
                        continue;
                    }
                    let e = e01 + e12 + e23 + e30;
                    if e < best {
                        best = e;
                        best_idx = [i0, i1, i2, i3];
                    }
                }
            }
        }
    }
    (best.is_finite() && best / (sz as f64) < o.max_line_fit_mse).then_some(best_idx)
}
