//! From a quad to a tag: the homography of the quad, the black and white level models
//! sampled just inside and outside the border, the 36 data bits sampled at their cell
//! centres (bilinear, sharpened by a Laplacian), and the nearest tag36h11 code under the
//! four rotations.

use super::tag36h11::CODES;

/// Cells across the border-to-border width of a tag36h11 tag (1 black + 6 data + 1 black).
pub(crate) const WIDTH_AT_BORDER: usize = 8;
/// Data bits along a side.
const BITS: usize = 6;
/// The value grid: the data bits plus the black border plus one white cell each side.
const TOTAL: usize = 10;

/// A 3×3 homography, row-major, mapping tag coordinates ([-1, 1]², y down the tag's
/// bitmap) to image pixels.
pub(crate) type Homography = [[f64; 3]; 3];

/// Applies `h` to (x, y).
pub(crate) fn project(h: &Homography, x: f64, y: f64) -> [f64; 2] {
    let xx = h[0][0] * x + h[0][1] * y + h[0][2];
    let yy = h[1][0] * x + h[1][1] * y + h[1][2];
    let zz = h[2][0] * x + h[2][1] * y + h[2][2];
    [xx / zz, yy / zz]
}

/// The homography taking the tag corners (-1,-1), (1,-1), (1,1), (-1,1) to `p`, or `None`
/// when the corners are degenerate.
pub(crate) fn homography(p: &[[f64; 2]; 4]) -> Option<Homography> {
    const T: [[f64; 2]; 4] = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]];
    let mut a = [[0f64; 9]; 8];
    for i in 0..4 {
        let ([x, y], [u, v]) = (T[i], p[i]);
        a[2 * i] = [x, y, 1.0, 0.0, 0.0, 0.0, -x * u, -y * u, u];
        a[2 * i + 1] = [0.0, 0.0, 0.0, x, y, 1.0, -x * v, -y * v, v];
    }
    let x = solve_augmented(a, 1e-10)?;
    Some([[x[0], x[1], x[2]], [x[3], x[4], x[5]], [x[6], x[7], 1.0]])
}

/// Solves the N×N system whose right-hand side is the last column of the `N × M` array
/// (`M = N + 1`) by Gaussian elimination with partial pivoting; `None` when a pivot is
/// below `tiny` (singular).
pub(crate) fn solve_augmented<const N: usize, const M: usize>(mut a: [[f64; M]; N], tiny: f64) -> Option<[f64; N]> {
    debug_assert_eq!(M, N + 1);
    for col in 0..N {
        let piv = (col..N).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].is_nan() || a[piv][col].abs() < tiny {
            return None;
        }
        a.swap(col, piv);
        let pivot = a[col];
        for (row, r) in a.iter_mut().enumerate() {
            let f = r[col] / pivot[col];
            if row != col && f != 0.0 {
                for (v, p) in r.iter_mut().zip(pivot).skip(col) {
                    *v -= f * p;
                }
            }
        }
    }
    Some(std::array::from_fn(|i| a[i][N] / a[i][i]))
}

/// A least-squares gray level `c0·x + c1·y + c2` over the tag's coordinates.
#[derive(Default)]
struct GrayModel {
    a: [[f64; 3]; 3],
    b: [f64; 3],
    c: [f64; 3],
}

impl GrayModel {
    fn add(&mut self, x: f64, y: f64, v: f64) {
        let r = [x, y, 1.0];
        for i in 0..3 {
            for j in 0..3 {
                self.a[i][j] += r[i] * r[j];
            }
            self.b[i] += r[i] * v;
        }
    }

    fn solve(&mut self) {
        let m: [[f64; 4]; 3] = std::array::from_fn(|i| [self.a[i][0], self.a[i][1], self.a[i][2], self.b[i]]);
        self.c = match solve_augmented(m, 1e-9) {
            Some(c) => c,
            // Too few samples for a slope: the mean.
            None => [0.0, 0.0, if self.a[2][2] > 0.0 { self.b[2] / self.a[2][2] } else { 0.0 }],
        };
    }

    fn at(&self, x: f64, y: f64) -> f64 {
        self.c[0] * x + self.c[1] * y + self.c[2]
    }
}

/// A decoded quad.
pub(crate) struct Decoded {
    pub(crate) id: u32,
    pub(crate) hamming: u32,
    /// Quarter turns that take the observed code to the family's.
    pub(crate) rotation: u32,
    pub(crate) decision_margin: f64,
}

/// The pixel at (x, y), bilinear between pixel centres; `None` outside the image.
pub(crate) fn bilinear(im: &[u8], w: usize, h: usize, px: f64, py: f64) -> Option<f64> {
    let (fx, fy) = (px - 0.5, py - 0.5);
    let (x1, y1) = (fx.floor(), fy.floor());
    let (x2, y2) = (fx.ceil(), fy.ceil());
    // Written so that NaN is outside too.
    if !(x1 >= 0.0 && y1 >= 0.0 && x2 < w as f64 && y2 < h as f64) {
        return None;
    }
    let (tx, ty) = (fx - x1, fy - y1);
    let (x1, y1, x2, y2) = (x1 as usize, y1 as usize, x2 as usize, y2 as usize);
    let g = |x: usize, y: usize| im[y * w + x] as f64;
    Some(
        g(x1, y1) * (1.0 - tx) * (1.0 - ty)
            + g(x2, y1) * tx * (1.0 - ty)
            + g(x1, y2) * (1.0 - tx) * ty
            + g(x2, y2) * tx * ty,
    )
}

/// Tag coordinate of a border-cell coordinate (0 = outer edge, 8 = the other outer edge).
fn tag_coord(cell: f64) -> f64 {
    2.0 * (cell / WIDTH_AT_BORDER as f64 - 0.5)
}

/// Decodes the quad with homography `hm` in `im`, or `None` if it is no tag36h11 tag
/// within `max_hamming` bit errors.
pub(crate) fn decode(
    im: &[u8],
    w: usize,
    h: usize,
    hm: &Homography,
    sharpening: f64,
    max_hamming: u32,
) -> Option<Decoded> {
    // (x0, y0, dx, dy, white): lines of samples just outside (white) and just inside
    // (black) each side of the border.
    let wb = WIDTH_AT_BORDER as f64;
    let patterns: [(f64, f64, f64, f64, bool); 8] = [
        (-0.5, 0.5, 0.0, 1.0, true),
        (0.5, 0.5, 0.0, 1.0, false),
        (wb + 0.5, 0.5, 0.0, 1.0, true),
        (wb - 0.5, 0.5, 0.0, 1.0, false),
        (0.5, -0.5, 1.0, 0.0, true),
        (0.5, 0.5, 1.0, 0.0, false),
        (0.5, wb + 0.5, 1.0, 0.0, true),
        (0.5, wb - 0.5, 1.0, 0.0, false),
    ];
    let mut white = GrayModel::default();
    let mut black = GrayModel::default();
    for (x0, y0, dx, dy, is_white) in patterns {
        for i in 0..WIDTH_AT_BORDER {
            let tx = tag_coord(x0 + i as f64 * dx);
            let ty = tag_coord(y0 + i as f64 * dy);
            let [px, py] = project(hm, tx, ty);
            if !(px >= 0.0 && py >= 0.0 && px < w as f64 && py < h as f64) {
                continue;
            }
            let v = im[py as usize * w + px as usize] as f64;
            if is_white { white.add(tx, ty, v) } else { black.add(tx, ty, v) }
        }
    }
    white.solve();
    black.solve();
    if white.at(0.0, 0.0) - black.at(0.0, 0.0) < 0.0 {
        return None;
    }
    let mut values = [0f64; TOTAL * TOTAL];
    for by in 0..BITS {
        for bx in 0..BITS {
            // Data cells are 1..=6 in border-cell coordinates.
            let (cx, cy) = (bx as f64 + 1.5, by as f64 + 1.5);
            let (tx, ty) = (tag_coord(cx), tag_coord(cy));
            let [px, py] = project(hm, tx, ty);
            let Some(v) = bilinear(im, w, h, px, py) else {
                continue;
            };
            let t = (black.at(tx, ty) + white.at(tx, ty)) / 2.0;
            values[(by + 2) * TOTAL + bx + 2] = v - t;
        }
    }
    sharpen(&mut values, sharpening);
    let mut code = 0u64;
    let (mut white_score, mut white_n, mut black_score, mut black_n) = (0f64, 1f64, 0f64, 1f64);
    for by in 0..BITS {
        for bx in 0..BITS {
            let v = values[(by + 2) * TOTAL + bx + 2];
            code <<= 1;
            if v > 0.0 {
                white_score += v;
                white_n += 1.0;
                code |= 1;
            } else {
                black_score -= v;
                black_n += 1.0;
            }
        }
    }
    let margin = (white_score / white_n).min(black_score / black_n);
    let (id, hamming, rotation) = nearest_code(code)?;
    (hamming <= max_hamming).then_some(Decoded { id, hamming, rotation, decision_margin: margin })
}

/// Adds `k` times the Laplacian of the value grid to it (out-of-grid neighbours are 0).
fn sharpen(v: &mut [f64; TOTAL * TOTAL], k: f64) {
    let src = *v;
    let at = |x: isize, y: isize| {
        if x < 0 || y < 0 || x >= TOTAL as isize || y >= TOTAL as isize {
            0.0
        } else {
            src[y as usize * TOTAL + x as usize]
        }
    };
    for y in 0..TOTAL as isize {
        for x in 0..TOTAL as isize {
            let lap = 4.0 * at(x, y) - at(x - 1, y) - at(x + 1, y) - at(x, y - 1) - at(x, y + 1);
            v[y as usize * TOTAL + x as usize] += k * lap;
        }
    }
}

/// The code turned by a quarter: `rot90(c)[r][col] = c[col][5 - r]` on the 6×6 grid
/// (row-major, most significant bit first). It is the turn that matches the corner
/// rotation of [`super::detect`].
pub(crate) fn rotate90(c: u64) -> u64 {
    let bit = |r: usize, col: usize| (c >> (35 - (r * BITS + col))) & 1;
    let mut out = 0u64;
    for r in 0..BITS {
        for col in 0..BITS {
            out = (out << 1) | bit(col, BITS - 1 - r);
        }
    }
    out
}

/// The family code nearest to `code` under the four quarter turns: (id, bit errors, turns).
pub(crate) fn nearest_code(code: u64) -> Option<(u32, u32, u32)> {
    let mut best: Option<(u32, u32, u32)> = None;
    let mut c = code;
    for rot in 0..4 {
        for (id, &k) in CODES.iter().enumerate() {
            let d = (k ^ c).count_ones();
            if best.is_none_or(|b| d < b.1) {
                best = Some((id as u32, d, rot));
            }
        }
        c = rotate90(c);
    }
    best
}
