//! The ONNX operators a small segmentation network is built from, on `f32` tensors in
//! NCHW layout. Each follows the operator's definition in the ONNX specification
//! (<https://onnx.ai/onnx/operators/>); attributes it does not implement are refused by
//! name rather than ignored.

use super::proto::{Attribute, NodeProto};
use nalgebra::{DMatrixView, DMatrixViewMut};

/// A dense `f32` tensor, row-major.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tensor {
    /// Dimensions, outermost first.
    pub shape: Vec<usize>,
    /// `shape.iter().product()` values.
    pub data: Vec<f32>,
}

/// The largest tensor an operator makes (elements): 256 M floats, 1 GB.
const MAX_ELEMENTS: usize = 1 << 28;

impl Tensor {
    fn zeros(shape: Vec<usize>) -> Result<Tensor, String> {
        let n = shape
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .filter(|&n| n <= MAX_ELEMENTS)
            .ok_or_else(|| format!("a tensor of shape {shape:?} is more than {MAX_ELEMENTS} elements"))?;
        Ok(Tensor { shape, data: vec![0.0; n] })
    }

    fn nchw(&self, what: &str) -> Result<[usize; 4], String> {
        match self.shape[..] {
            [n, c, h, w] if !self.shape.contains(&0) => Ok([n, c, h, w]),
            [_, _, _, _] => Err(format!("{what}: an empty tensor of shape {:?}", self.shape)),
            _ => Err(format!("{what}: shape {:?}, expected 4 dimensions (N, C, H, W)", self.shape)),
        }
    }
}

/// Attribute access with the operator's defaults.
struct Attrs<'a>(&'a NodeProto);

impl Attrs<'_> {
    fn int(&self, name: &str, default: i64) -> Result<i64, String> {
        match self.0.attributes.get(name) {
            None => Ok(default),
            Some(Attribute::Int(v)) => Ok(*v),
            Some(a) => Err(format!("attribute {name}: {a:?}, expected an integer")),
        }
    }

    fn float(&self, name: &str, default: f32) -> Result<f32, String> {
        match self.0.attributes.get(name) {
            None => Ok(default),
            Some(Attribute::Float(v)) => Ok(*v),
            Some(a) => Err(format!("attribute {name}: {a:?}, expected a float")),
        }
    }

    fn ints(&self, name: &str) -> Result<Option<Vec<i64>>, String> {
        match self.0.attributes.get(name) {
            None => Ok(None),
            Some(Attribute::Ints(v)) => Ok(Some(v.clone())),
            Some(a) => Err(format!("attribute {name}: {a:?}, expected integers")),
        }
    }

    fn string(&self, name: &str, default: &str) -> Result<String, String> {
        match self.0.attributes.get(name) {
            None => Ok(default.to_string()),
            Some(Attribute::String(v)) => Ok(v.clone()),
            Some(a) => Err(format!("attribute {name}: {a:?}, expected a string")),
        }
    }

    /// A 2D spatial attribute (`kernel_shape`, `strides`, `dilations`), each ≥ `min`.
    fn pair(&self, name: &str, default: [usize; 2], min: i64) -> Result<[usize; 2], String> {
        match self.ints(name)? {
            None => Ok(default),
            Some(v) if v.len() == 2 && v.iter().all(|&x| x >= min && x <= 1 << 16) => {
                Ok([v[0] as usize, v[1] as usize])
            }
            Some(v) => Err(format!("attribute {name} = {v:?}: two values ≥ {min} expected (2D only)")),
        }
    }

    /// `pads` as [top, left, bottom, right].
    fn pads(&self) -> Result<[usize; 4], String> {
        let auto = self.string("auto_pad", "NOTSET")?;
        if auto != "NOTSET" && auto != "VALID" {
            return Err(format!("auto_pad = {auto}: only NOTSET (explicit pads) and VALID are read"));
        }
        match self.ints("pads")? {
            None => Ok([0; 4]),
            Some(v) if v.len() == 4 && v.iter().all(|&x| (0..=1 << 16).contains(&x)) => {
                Ok([v[0] as usize, v[1] as usize, v[2] as usize, v[3] as usize])
            }
            Some(v) => Err(format!("attribute pads = {v:?}: four values ≥ 0 expected (2D only)")),
        }
    }
}

/// The output side of a sliding window.
fn out_side(input: usize, pad: usize, kernel: usize, dilation: usize, stride: usize) -> Result<usize, String> {
    let reach = dilation * (kernel - 1) + 1;
    let padded = input + pad;
    if padded < reach {
        return Err(format!("a window of {reach} px does not fit {padded} px"));
    }
    Ok((padded - reach) / stride + 1)
}

/// `Conv`: 2D convolution with groups, strides, dilations and explicit pads, by im2col
/// and one matrix product per group (nalgebra's, which runs matrixmultiply's kernels).
/// `col` is the im2col buffer, kept between calls (every value it is given is written).
pub fn conv(
    node: &NodeProto,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    col: &mut Vec<f32>,
) -> Result<Tensor, String> {
    let a = Attrs(node);
    let [n, c, h, wd] = x.nchw("X")?;
    let [m, cg, kh, kw] = w.nchw("W")?;
    let group = a.int("group", 1)?;
    let g = usize::try_from(group)
        .ok()
        .filter(|&g| g >= 1 && c % g == 0 && m % g == 0)
        .ok_or_else(|| format!("group = {group} does not divide {c} input and {m} output channels"))?;
    if cg * g != c {
        return Err(format!("W has {cg} channels a group, X {c} in {g} groups"));
    }
    if a.pair("kernel_shape", [kh, kw], 1)? != [kh, kw] {
        return Err("kernel_shape disagrees with W".into());
    }
    let [sy, sx] = a.pair("strides", [1, 1], 1)?;
    let [dy, dx] = a.pair("dilations", [1, 1], 1)?;
    let [pt, pl, pb, pr] = a.pads()?;
    let oh = out_side(h, pt + pb, kh, dy, sy)?;
    let ow = out_side(wd, pl + pr, kw, dx, sx)?;
    if let Some(b) = b.filter(|b| b.data.len() != m) {
        return Err(format!("B has {} values for {m} output channels", b.data.len()));
    }
    let mut out = Tensor::zeros(vec![n, m, oh, ow])?;
    let (k, p, mg) = (cg * kh * kw, oh * ow, m / g);
    col.resize(k.checked_mul(p).filter(|&s| s <= MAX_ELEMENTS).ok_or("im2col too large")?, 0.0);
    let col = &mut col[..k * p];
    for ni in 0..n {
        for gi in 0..g {
            // col[(ci, ky, kx), (oy, ox)] = x[ni, gi·cg + ci, oy·sy + ky·dy − pt, ox·sx + kx·dx − pl].
            for ci in 0..cg {
                let plane = &x.data[((ni * c) + gi * cg + ci) * h * wd..][..h * wd];
                for ky in 0..kh {
                    for kx in 0..kw {
                        let row = &mut col[((ci * kh + ky) * kw + kx) * p..][..p];
                        for oy in 0..oh {
                            let iy = (oy * sy + ky * dy) as isize - pt as isize;
                            let dst = &mut row[oy * ow..][..ow];
                            if iy < 0 || iy >= h as isize {
                                dst.fill(0.0);
                                continue;
                            }
                            let src = &plane[iy as usize * wd..][..wd];
                            // The output columns whose input column lies inside the row:
                            // ix = ox·sx + kx·dx − pl in [0, wd).
                            let shift = (kx * dx) as isize - pl as isize;
                            let lo = if shift >= 0 { 0 } else { (-shift as usize).div_ceil(sx) }.min(ow);
                            let hi = if (wd as isize - shift) <= 0 {
                                0
                            } else {
                                ((wd as isize - shift) as usize).div_ceil(sx).min(ow)
                            }
                            .max(lo);
                            dst[..lo].fill(0.0);
                            dst[hi..].fill(0.0);
                            let first = (lo * sx) as isize + shift;
                            if hi > lo {
                                let first = first as usize;
                                if sx == 1 {
                                    dst[lo..hi].copy_from_slice(&src[first..first + (hi - lo)]);
                                } else {
                                    for (d, &v) in dst[lo..hi].iter_mut().zip(src[first..].iter().step_by(sx)) {
                                        *d = v;
                                    }
                                }
                            }
                        }
                    }
                }
            }
            // out[mg, p] = W[mg, k] · col[k, p], row-major; as column-major: outᵀ = colᵀ · Wᵀ.
            let wg = &w.data[gi * mg * k..][..mg * k];
            let o = &mut out.data[(ni * m + gi * mg) * p..][..mg * p];
            if let Some(b) = b {
                for (mi, chunk) in o.chunks_exact_mut(p).enumerate() {
                    chunk.fill(b.data[gi * mg + mi]);
                }
            }
            let colt = DMatrixView::from_slice(col, p, k);
            let wt = DMatrixView::from_slice(wg, k, mg);
            let mut ot = DMatrixViewMut::from_slice(o, p, mg);
            ot.gemm(1.0, &colt, &wt, if b.is_some() { 1.0 } else { 0.0 });
        }
    }
    Ok(out)
}

/// `MaxPool` / `AveragePool` (2D, explicit pads, `ceil_mode` 0).
pub fn pool(node: &NodeProto, x: &Tensor, max: bool) -> Result<Tensor, String> {
    let a = Attrs(node);
    let [n, c, h, w] = x.nchw("X")?;
    let [kh, kw] = a.pair("kernel_shape", [0, 0], 1)?;
    if kh == 0 {
        return Err("kernel_shape missing".into());
    }
    if a.int("ceil_mode", 0)? != 0 {
        return Err("ceil_mode = 1 is not read".into());
    }
    let [sy, sx] = a.pair("strides", [1, 1], 1)?;
    let [dy, dx] = a.pair("dilations", [1, 1], 1)?;
    let [pt, pl, pb, pr] = a.pads()?;
    let include_pad = a.int("count_include_pad", 0)? != 0;
    let (oh, ow) = (out_side(h, pt + pb, kh, dy, sy)?, out_side(w, pl + pr, kw, dx, sx)?);
    let mut out = Tensor::zeros(vec![n, c, oh, ow])?;
    for (plane, o) in x.data.chunks_exact(h * w).zip(out.data.chunks_exact_mut(oh * ow)) {
        for oy in 0..oh {
            for ox in 0..ow {
                let (mut acc, mut count) = (if max { f32::NEG_INFINITY } else { 0.0 }, 0usize);
                for ky in 0..kh {
                    let iy = (oy * sy + ky * dy) as isize - pt as isize;
                    for kx in 0..kw {
                        let ix = (ox * sx + kx * dx) as isize - pl as isize;
                        if iy < 0 || iy >= h as isize || ix < 0 || ix >= w as isize {
                            continue;
                        }
                        let v = plane[iy as usize * w + ix as usize];
                        acc = if max { acc.max(v) } else { acc + v };
                        count += 1;
                    }
                }
                o[oy * ow + ox] = if max { acc } else { acc / if include_pad { kh * kw } else { count.max(1) } as f32 };
            }
        }
    }
    Ok(out)
}

/// `BatchNormalization` in inference mode.
pub fn batch_norm(node: &NodeProto, x: &Tensor, p: [&Tensor; 4]) -> Result<Tensor, String> {
    let eps = Attrs(node).float("epsilon", 1e-5)?;
    let c = *x.shape.get(1).ok_or("X has no channel dimension")?;
    if p.iter().any(|t| t.data.len() != c) {
        return Err(format!("scale, B, mean and var need {c} values each"));
    }
    let inner: usize = x.shape[2..].iter().product();
    let mut out = x.clone();
    for (i, v) in out.data.chunks_exact_mut(inner.max(1)).enumerate() {
        let ch = i % c;
        let s = p[0].data[ch] / (p[3].data[ch] + eps).sqrt();
        let t = p[1].data[ch] - p[2].data[ch] * s;
        v.iter_mut().for_each(|v| *v = *v * s + t);
    }
    Ok(out)
}

/// An elementwise binary operator with numpy broadcasting.
pub fn broadcast(a: &Tensor, b: &Tensor, f: impl Fn(f32, f32) -> f32) -> Result<Tensor, String> {
    if a.shape == b.shape {
        let data = a.data.iter().zip(&b.data).map(|(&x, &y)| f(x, y)).collect();
        return Ok(Tensor { shape: a.shape.clone(), data });
    }
    let rank = a.shape.len().max(b.shape.len());
    let pad = |s: &[usize]| [vec![1; rank - s.len()], s.to_vec()].concat();
    let (sa, sb) = (pad(&a.shape), pad(&b.shape));
    let mut shape = Vec::with_capacity(rank);
    for (&x, &y) in sa.iter().zip(&sb) {
        shape.push(match (x, y) {
            (x, y) if x == y => x,
            (1, y) => y,
            (x, 1) => x,
            _ => return Err(format!("shapes {:?} and {:?} do not broadcast", a.shape, b.shape)),
        });
    }
    let strides = |s: &[usize]| {
        let mut st = vec![0usize; rank];
        let mut acc = 1;
        for i in (0..rank).rev() {
            st[i] = if s[i] == 1 { 0 } else { acc };
            acc *= s[i];
        }
        st
    };
    let (ta, tb) = (strides(&sa), strides(&sb));
    let mut out = Tensor::zeros(shape.clone())?;
    let mut idx = vec![0usize; rank];
    for o in out.data.iter_mut() {
        let (ia, ib) = idx.iter().enumerate().fold((0, 0), |(ia, ib), (d, &i)| (ia + i * ta[d], ib + i * tb[d]));
        *o = f(a.data[ia], b.data[ib]);
        for d in (0..rank).rev() {
            idx[d] += 1;
            if idx[d] < shape[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    Ok(out)
}

/// `Concat` along `axis`.
pub fn concat(node: &NodeProto, xs: &[&Tensor]) -> Result<Tensor, String> {
    let first = xs.first().ok_or("no inputs")?;
    let rank = first.shape.len() as i64;
    let axis = Attrs(node).int("axis", 1)?;
    let ax = if axis < 0 { axis + rank } else { axis };
    if !(0..rank).contains(&ax) {
        return Err(format!("axis {axis} for rank {rank}"));
    }
    let ax = ax as usize;
    let mut shape = first.shape.clone();
    shape[ax] = 0;
    for x in xs {
        let same = x.shape.len() == first.shape.len()
            && x.shape.iter().zip(&first.shape).enumerate().all(|(d, (p, q))| d == ax || p == q);
        if !same {
            return Err(format!("shapes {:?} and {:?} differ off axis {ax}", first.shape, x.shape));
        }
        shape[ax] += x.shape[ax];
    }
    let outer: usize = shape[..ax].iter().product();
    let mut out = Tensor::zeros(shape)?;
    let mut at = 0;
    for o in 0..outer {
        for x in xs {
            let run: usize = x.shape[ax..].iter().product();
            out.data[at..at + run].copy_from_slice(&x.data[o * run..][..run]);
            at += run;
        }
    }
    Ok(out)
}

/// `Resize` (opset 11+) and `Upsample`: nearest or (bi)linear over H and W of an NCHW
/// tensor, by `scales` or `sizes`.
pub fn resize(node: &NodeProto, x: &Tensor, scales: Option<&Tensor>, sizes: Option<&Tensor>) -> Result<Tensor, String> {
    let a = Attrs(node);
    let [n, c, h, w] = x.nchw("X")?;
    let sizes = sizes.filter(|s| !s.data.is_empty());
    let scales = scales.filter(|s| !s.data.is_empty());
    // The output side and the scale the coordinates use (out / in for sizes).
    let (oh, ow, fy, fx) = match (sizes, scales) {
        (Some(s), _) if s.data.len() == 4 => {
            if s.data[..2] != [n as f32, c as f32] {
                return Err(format!("sizes {:?}: only H and W are resized", s.data));
            }
            let (oh, ow) = (s.data[2].floor(), s.data[3].floor());
            (oh, ow, oh / h as f32, ow / w as f32)
        }
        (None, Some(s)) if s.data.len() == 4 => {
            if s.data[..2] != [1.0, 1.0] {
                return Err(format!("scales {:?}: only H and W are resized", s.data));
            }
            ((s.data[2] * h as f32).floor(), (s.data[3] * w as f32).floor(), s.data[2], s.data[3])
        }
        _ => return Err("needs scales or sizes of 4 values".into()),
    };
    if !(1.0..=65536.0).contains(&oh) || !(1.0..=65536.0).contains(&ow) {
        return Err(format!("output {oh} × {ow}"));
    }
    let (oh, ow) = (oh as usize, ow as usize);
    let mode = a.string("mode", "nearest")?;
    let ctm = a.string(
        "coordinate_transformation_mode",
        if node.op_type == "Upsample" { "asymmetric" } else { "half_pixel" },
    )?;
    let nearest = a.string("nearest_mode", "round_prefer_floor")?;
    let coord = |o: usize, out: usize, inp: usize, f: f32| -> Result<f32, String> {
        let o = o as f32;
        Ok(match ctm.as_str() {
            "half_pixel" => (o + 0.5) / f - 0.5,
            "pytorch_half_pixel" => {
                if out > 1 {
                    (o + 0.5) / f - 0.5
                } else {
                    0.0
                }
            }
            "align_corners" => {
                if out > 1 {
                    o * (inp as f32 - 1.0) / (out as f32 - 1.0)
                } else {
                    0.0
                }
            }
            "asymmetric" => o / f,
            m => return Err(format!("coordinate_transformation_mode = {m} is not read")),
        })
    };
    // Per output coordinate: (low index, high index, weight of high).
    let taps = |out: usize, inp: usize, f: f32| -> Result<Vec<(usize, usize, f32)>, String> {
        (0..out)
            .map(|o| {
                let s = coord(o, out, inp, f)?;
                let last = inp as f32 - 1.0;
                Ok(match mode.as_str() {
                    "linear" => {
                        let s = s.clamp(0.0, last);
                        let lo = s.floor();
                        (lo as usize, (lo as usize + 1).min(inp - 1), s - lo)
                    }
                    "nearest" => {
                        let i = match nearest.as_str() {
                            "round_prefer_floor" => (s - 0.5).ceil(),
                            "round_prefer_ceil" => (s + 0.5).floor(),
                            "floor" => s.floor(),
                            "ceil" => s.ceil(),
                            m => return Err(format!("nearest_mode = {m} is not read")),
                        };
                        let i = i.clamp(0.0, last) as usize;
                        (i, i, 0.0)
                    }
                    m => return Err(format!("mode = {m}: nearest and linear are read")),
                })
            })
            .collect()
    };
    let (ty, tx) = (taps(oh, h, fy)?, taps(ow, w, fx)?);
    let mut out = Tensor::zeros(vec![n, c, oh, ow])?;
    // Separably: each input row along W first, then the output rows blended from those
    // (contiguous rows, which the compiler vectorises).
    let rows = h.checked_mul(ow).filter(|&s| s <= MAX_ELEMENTS).ok_or("the resized rows are too large")?;
    let mut rows = vec![0f32; rows];
    for (plane, o) in x.data.chunks_exact(h * w).zip(out.data.chunks_exact_mut(oh * ow)) {
        for (r, src) in rows.chunks_exact_mut(ow).zip(plane.chunks_exact(w)) {
            for (d, &(x0, x1, wx)) in r.iter_mut().zip(&tx) {
                *d = src[x0] + (src[x1] - src[x0]) * wx;
            }
        }
        for (dst, &(y0, y1, wy)) in o.chunks_exact_mut(ow).zip(&ty) {
            let (r0, r1) = (&rows[y0 * ow..][..ow], &rows[y1 * ow..][..ow]);
            for ((d, &a), &b) in dst.iter_mut().zip(r0).zip(r1) {
                *d = a + (b - a) * wy;
            }
        }
    }
    Ok(out)
}
