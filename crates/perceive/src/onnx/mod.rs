//! ONNX inference for the segmentation network, in pure Rust and nothing else: the model
//! file's protobuf is read here (`proto.rs`) and its graph run operator by operator
//! (`ops.rs`), on `f32` tensors in NCHW layout.
//!
//! The operators read are the ones small convolutional segmentation networks are built
//! from: `Conv`, `BatchNormalization`, `Relu`, `LeakyRelu`, `Sigmoid`, `Clip`, `Add`, `Sub`,
//! `Mul`, `Div`, `MaxPool`, `AveragePool`, `Concat`, `Resize` / `Upsample` (nearest and
//! linear), `Identity`, `Dropout` and `Constant`, at opsets 7 to 21. A model with any
//! other operator, or an attribute of these that is not implemented, is refused when it is
//! loaded, with the node and what it asks named. This is a choice for the build, not a
//! limit of the design: `tract-onnx`, the crate that runs every operator, takes over ten
//! minutes to build on the two cores storey is built on, for a network that needs these.
//!
//! [`Model::run`] takes one input tensor and gives the graph's first output. The
//! segmentation contract on top of it is [`OnnxSegmenter`]'s.

mod ops;
mod proto;

pub use ops::Tensor;

use crate::apriltag::GrayImage;
use crate::elevator::{LABEL_ELEVATOR_DOOR, LABEL_ROBOT};
use crate::{Error, Result, Segmenter};
use proto::{Attribute, NodeProto};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The operators [`Model`] runs.
pub const OPERATORS: [&str; 18] = [
    "Conv",
    "BatchNormalization",
    "Relu",
    "LeakyRelu",
    "Sigmoid",
    "Clip",
    "Add",
    "Sub",
    "Mul",
    "Div",
    "MaxPool",
    "AveragePool",
    "Concat",
    "Resize",
    "Upsample",
    "Identity",
    "Dropout",
    "Constant",
];

/// A loaded ONNX model, checked: every node's operator is one of [`OPERATORS`], and
/// every input of every node is the graph's input, a constant or an earlier node's output.
#[derive(Clone, Debug)]
pub struct Model {
    src: String,
    nodes: Vec<NodeProto>,
    constants: BTreeMap<String, Tensor>,
    input: proto::ValueInfo,
    output: String,
    opset: i64,
    /// Per node, the values it reads for the last time (freed once it has run).
    last_reads: Vec<Vec<String>>,
    /// At most this many values held at once ([`MAX_LIVE_VALUES`] unless set lower).
    max_live: usize,
    /// The model's `metadata_props`.
    pub metadata: BTreeMap<String, String>,
}

/// The most `f32` values [`Model::run`] holds at once between operators (1 GiB): each
/// value is freed after the last node that reads it, and a node whose output would pass
/// this beside what is still held is an error. With each operator's own output and scratch
/// capped at 2^28 values too, a run's working memory stays within about 3 GiB whatever the
/// model asks (a 286-byte model of a resize to 1024 × 1024 and five Relu reached 3.1 GB when
/// every value was kept to the end).
pub const MAX_LIVE_VALUES: usize = 1 << 28;

/// The largest model file [`Model::load`] reads (1 GiB: a large segmentation network's
/// weights are a few hundred MB; storey's own is 200 kB).
pub const MAX_MODEL_BYTES: u64 = 1 << 30;

impl Model {
    /// Reads the model in `path`, a file of at most [`MAX_MODEL_BYTES`] (counted while
    /// reading).
    pub fn load(path: &Path) -> Result<Model> {
        use std::io::Read;
        let fail = |message: String| Error::Model { src: path.display().to_string(), message };
        let file = std::fs::File::open(path).map_err(|e| fail(e.to_string()))?;
        let mut bytes = Vec::new();
        file.take(MAX_MODEL_BYTES + 1).read_to_end(&mut bytes).map_err(|e| fail(e.to_string()))?;
        if bytes.len() as u64 > MAX_MODEL_BYTES {
            return Err(fail(format!("more than {MAX_MODEL_BYTES} bytes: too large a model")));
        }
        Model::from_bytes(&bytes, &path.display().to_string())
    }

    /// Reads a model from the bytes of an `.onnx` file; `src` names them in errors.
    pub fn from_bytes(bytes: &[u8], src: &str) -> Result<Model> {
        let fail = |message: String| Error::Model { src: src.to_string(), message };
        let m = proto::model(bytes).map_err(fail)?;
        let g = m.graph;
        let mut constants: BTreeMap<String, Tensor> =
            g.initializers.into_iter().map(|t| (t.name, Tensor { shape: t.dims, data: t.data })).collect();
        let inputs: Vec<_> = g.inputs.into_iter().filter(|i| !constants.contains_key(&i.name)).collect();
        let [input] = &inputs[..] else {
            return Err(fail(format!("{} graph inputs besides the initializers; one is run", inputs.len())));
        };
        let output = g.outputs.first().ok_or_else(|| fail("no graph output".into()))?.name.clone();
        if !(7..=21).contains(&m.opset) {
            return Err(fail(format!("opset {}: 7 to 21 are read", m.opset)));
        }
        let mut known: BTreeSet<String> = constants.keys().cloned().collect();
        known.insert(input.name.clone());
        let mut nodes = Vec::with_capacity(g.nodes.len());
        for (i, n) in g.nodes.into_iter().enumerate() {
            let at = |message: String| fail(format!("node {i} `{}` ({}): {message}", n.name, n.op_type));
            if !n.domain.is_empty() && n.domain != "ai.onnx" {
                return Err(at(format!("domain `{}`: only the default domain is run", n.domain)));
            }
            if !OPERATORS.contains(&n.op_type.as_str()) {
                return Err(at(format!("operator not run here (these are: {})", OPERATORS.join(", "))));
            }
            if let Some(missing) = n.inputs.iter().find(|s| !s.is_empty() && !known.contains(*s)) {
                return Err(at(format!("input `{missing}` is made by no earlier node (nodes out of order?)")));
            }
            if n.op_type == "Constant" {
                let Some(Attribute::Tensor(t)) = n.attributes.get("value") else {
                    return Err(at("a Constant without a tensor `value`".into()));
                };
                let out = n.outputs.first().ok_or_else(|| at("no output".into()))?;
                constants.insert(out.clone(), Tensor { shape: t.dims.clone(), data: t.data.clone() });
            }
            known.extend(n.outputs.iter().cloned());
            nodes.push(n);
        }
        if !known.contains(&output) {
            return Err(fail(format!("the graph output `{output}` is made by no node")));
        }
        let mut last: BTreeMap<&str, usize> = BTreeMap::new();
        for (i, n) in nodes.iter().enumerate() {
            for x in n.inputs.iter().filter(|x| !x.is_empty() && !constants.contains_key(*x)) {
                last.insert(x, i);
            }
        }
        let mut last_reads = vec![Vec::new(); nodes.len()];
        for (i, n) in nodes.iter().enumerate() {
            // What no node reads is freed as soon as it is made.
            let unread = n.outputs.iter().filter(|o| !last.contains_key(o.as_str()) && **o != output);
            last_reads[i].extend(unread.cloned());
        }
        for (name, i) in last {
            if name != output {
                last_reads[i].push(name.to_string());
            }
        }
        Ok(Model {
            src: src.to_string(),
            nodes,
            constants,
            input: input.clone(),
            output,
            opset: m.opset,
            last_reads,
            max_live: MAX_LIVE_VALUES,
            metadata: m.metadata,
        })
    }

    /// Holds at most `n` values at once while running (at most [`MAX_LIVE_VALUES`]): a
    /// smaller bound for a process with less memory to give.
    pub fn set_max_live_values(&mut self, n: usize) {
        self.max_live = n.min(MAX_LIVE_VALUES);
    }

    /// The input's shape as the model declares it (`None` for a symbolic dimension).
    pub fn input_shape(&self) -> &[Option<usize>] {
        &self.input.shape
    }

    /// Runs the graph on `input` and returns its first output.
    pub fn run(&self, input: Tensor) -> Result<Tensor> {
        let declared = &self.input.shape;
        let fits = declared.len() == input.shape.len()
            && declared.iter().zip(&input.shape).all(|(d, &s)| d.is_none_or(|d| d == s));
        if !declared.is_empty() && !fits {
            return Err(Error::Model {
                src: self.src.clone(),
                message: format!(
                    "input `{}` of shape {:?}, the model takes {declared:?}",
                    self.input.name, input.shape
                ),
            });
        }
        if input.shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d)) != Some(input.data.len()) {
            return Err(Error::Model {
                src: self.src.clone(),
                message: format!("input of shape {:?} with {} values", input.shape, input.data.len()),
            });
        }
        let mut live = input.data.len();
        let mut values: BTreeMap<&str, Tensor> = BTreeMap::new();
        values.insert(&self.input.name, input);
        let mut scratch = Vec::new();
        for (i, n) in self.nodes.iter().enumerate() {
            let fail = |message: String| Error::Model {
                src: self.src.clone(),
                message: format!("node {i} `{}` ({}): {message}", n.name, n.op_type),
            };
            if n.op_type != "Constant" {
                let out = self.node(n, &values, &mut scratch).map_err(fail)?;
                if live + out.data.len() > self.max_live {
                    let held = live + out.data.len();
                    return Err(fail(format!("{held} values held at once, more than {}", self.max_live)));
                }
                live += out.data.len();
                if let Some(name) = n.outputs.first()
                    && let Some(old) = values.insert(name, out)
                {
                    live -= old.data.len();
                }
            }
            for name in &self.last_reads[i] {
                if let Some(t) = values.remove(name.as_str()) {
                    live -= t.data.len();
                }
            }
        }
        values.remove(self.output.as_str()).or_else(|| self.constants.get(&self.output).cloned()).ok_or_else(|| {
            Error::Model { src: self.src.clone(), message: format!("the output `{}` was not made", self.output) }
        })
    }

    fn node(&self, n: &NodeProto, values: &BTreeMap<&str, Tensor>, scratch: &mut Vec<f32>) -> Result<Tensor, String> {
        let get = |i: usize| -> Option<&Tensor> {
            let name = n.inputs.get(i).filter(|s| !s.is_empty())?;
            values.get(name.as_str()).or_else(|| self.constants.get(name))
        };
        let need = |i: usize| get(i).ok_or_else(|| format!("input {i} missing"));
        let unary = |f: &dyn Fn(f32) -> f32| -> Result<Tensor, String> {
            let x = need(0)?;
            Ok(Tensor { shape: x.shape.clone(), data: x.data.iter().map(|&v| f(v)).collect() })
        };
        let float = |name: &str, default: f32| match n.attributes.get(name) {
            Some(Attribute::Float(v)) => *v,
            _ => default,
        };
        match n.op_type.as_str() {
            "Conv" => ops::conv(n, need(0)?, need(1)?, get(2), scratch),
            "BatchNormalization" => ops::batch_norm(n, need(0)?, [need(1)?, need(2)?, need(3)?, need(4)?]),
            "Relu" => unary(&|v| v.max(0.0)),
            "LeakyRelu" => {
                let a = float("alpha", 0.01);
                unary(&|v| if v < 0.0 { a * v } else { v })
            }
            "Sigmoid" => unary(&|v| 1.0 / (1.0 + (-v).exp())),
            "Clip" => {
                let (lo, hi) = if self.opset < 11 {
                    (float("min", f32::MIN), float("max", f32::MAX))
                } else {
                    let scalar = |i| get(i).and_then(|t: &Tensor| t.data.first().copied());
                    (scalar(1).unwrap_or(f32::MIN), scalar(2).unwrap_or(f32::MAX))
                };
                if lo.is_nan() || hi.is_nan() {
                    return Err("min or max is NaN".into());
                }
                unary(&|v| v.clamp(lo, hi.max(lo)))
            }
            "Add" => ops::broadcast(need(0)?, need(1)?, |a, b| a + b),
            "Sub" => ops::broadcast(need(0)?, need(1)?, |a, b| a - b),
            "Mul" => ops::broadcast(need(0)?, need(1)?, |a, b| a * b),
            "Div" => ops::broadcast(need(0)?, need(1)?, |a, b| a / b),
            "MaxPool" => ops::pool(n, need(0)?, true),
            "AveragePool" => ops::pool(n, need(0)?, false),
            "Concat" => {
                let xs: Vec<&Tensor> = (0..n.inputs.len()).map(need).collect::<Result<_, _>>()?;
                ops::concat(n, &xs)
            }
            "Resize" if self.opset >= 11 => ops::resize(n, need(0)?, get(2), get(3)),
            "Resize" => ops::resize(n, need(0)?, get(1), None),
            "Upsample" => match (get(1), n.attributes.get("scales")) {
                (Some(s), _) => ops::resize(n, need(0)?, Some(s), None),
                (None, Some(Attribute::Floats(f))) => {
                    let s = Tensor { shape: vec![f.len()], data: f.clone() };
                    ops::resize(n, need(0)?, Some(&s), None)
                }
                _ => Err("no scales".into()),
            },
            "Identity" | "Dropout" => need(0).cloned(),
            op => Err(format!("operator {op} not run here")),
        }
    }
}

/// A segmentation network in an ONNX file behind [`Segmenter`].
///
/// **The contract**, for a network of your own:
/// - One input `[1, 1, H, W]` (or `[1, 3, H, W]`, the gray level in each channel), `f32`.
///   H and W are read from the model (fixed dimensions). The camera image is resized to
///   W × H by averaging the pixels each input pixel covers (a box filter; nearest where
///   it enlarges), and each value is `(gray / 255 − mean) / std`, with `mean` and `std`
///   from the model's metadata `storey.mean` and `storey.std` (defaults 0 and 1).
/// - One output `[1, C, H', W']` of logits (any monotone score: the class is the argmax).
///   Where H' × W' is not the image's size, each image pixel takes the output pixel under
///   its centre.
/// - The classes' names, in channel order, in metadata `storey.labels`, comma-separated:
///   `elevator_door` and `robot` map to [`LABEL_ELEVATOR_DOOR`] and [`LABEL_ROBOT`], any
///   other name to 0 (background). Without it: background, elevator_door, robot.
///
/// Export from PyTorch with `torch.onnx.export(net, x, "seg.onnx", opset_version=17)` and
/// the metadata added with the `onnx` package (`onnx.helper.set_model_props`);
/// `scripts/train_segmenter.py` writes storey's own model, `models/elevator-seg.onnx`.
#[derive(Clone, Debug)]
pub struct OnnxSegmenter {
    model: Model,
    channels: usize,
    size: [usize; 2],
    mean: f32,
    std: f32,
    labels: Vec<u8>,
}

/// The largest network input [`OnnxSegmenter`] takes (H × W): 16 M pixels.
pub const MAX_INPUT_PIXELS: usize = 1 << 24;

/// storey's own segmentation network (`crates/perceive/models/elevator-seg.onnx`, 160 ×
/// 120 input), trained on the simulator's camera images by `scripts/train_segmenter.py`.
pub const ELEVATOR_SEG_MODEL: &[u8] = include_bytes!("../../models/elevator-seg.onnx");

impl OnnxSegmenter {
    /// storey's own network ([`ELEVATOR_SEG_MODEL`]).
    pub fn builtin() -> Result<OnnxSegmenter> {
        OnnxSegmenter::new(Model::from_bytes(ELEVATOR_SEG_MODEL, "models/elevator-seg.onnx")?)
    }

    /// The network in `path`.
    pub fn load(path: &Path) -> Result<OnnxSegmenter> {
        OnnxSegmenter::new(Model::load(path)?)
    }

    /// Wraps `model`, checking its input against the contract.
    pub fn new(model: Model) -> Result<OnnxSegmenter> {
        let fail = |message: String| Error::Model { src: model.src.clone(), message };
        let (channels, h, w) = match model.input_shape() {
            [Some(1) | None, Some(c @ (1 | 3)), Some(h), Some(w)]
                if *h > 0 && *w > 0 && h.saturating_mul(*w) <= MAX_INPUT_PIXELS =>
            {
                (*c, *h, *w)
            }
            s => {
                return Err(fail(format!(
                    "input shape {s:?}: [1, 1 or 3, H, W] with fixed H and W, at most {MAX_INPUT_PIXELS} pixels, expected"
                )));
            }
        };
        let number = |key: &str, default: f32| -> Result<f32> {
            match model.metadata.get(key) {
                None => Ok(default),
                Some(v) => v
                    .trim()
                    .parse::<f32>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| fail(format!("metadata {key} = `{v}`: not a number"))),
            }
        };
        let (mean, std) = (number("storey.mean", 0.0)?, number("storey.std", 1.0)?);
        if std <= 0.0 {
            return Err(fail(format!("metadata storey.std = {std}: must be > 0")));
        }
        let names = model.metadata.get("storey.labels").map_or("background,elevator_door,robot", |s| s.as_str());
        let labels = names
            .split(',')
            .map(|n| match n.trim() {
                "elevator_door" => LABEL_ELEVATOR_DOOR,
                "robot" => LABEL_ROBOT,
                _ => 0,
            })
            .collect();
        Ok(OnnxSegmenter { size: [w, h], channels, mean, std, labels, model })
    }

    /// The network's input size `[W, H]`.
    pub fn input_size(&self) -> [usize; 2] {
        self.size
    }

    /// The network's input tensor for `image`: resized and normalised by the contract.
    pub fn input(&self, image: &GrayImage) -> Tensor {
        let [w, h] = self.size;
        let small = resize_area(image, w, h);
        let plane: Vec<f32> = small.iter().map(|&g| (g / 255.0 - self.mean) / self.std).collect();
        let data = plane.repeat(self.channels);
        Tensor { shape: vec![1, self.channels, h, w], data }
    }

    /// The logits `[1, C, H', W']` of `image`.
    pub fn logits(&self, image: &GrayImage) -> Result<Tensor> {
        let out = self.model.run(self.input(image))?;
        match out.shape[..] {
            [1, c, _, _] if c == self.labels.len() => Ok(out),
            _ => Err(Error::Model {
                src: self.model.src.clone(),
                message: format!("output of shape {:?}: [1, {}, H, W] expected", out.shape, self.labels.len()),
            }),
        }
    }
}

impl Segmenter for OnnxSegmenter {
    fn segment(&mut self, image: &GrayImage) -> Result<Vec<u8>> {
        let out = self.logits(image)?;
        let [_, c, oh, ow] = out.shape[..] else {
            return Err(Error::Model { src: self.model.src.clone(), message: "output not 4-dimensional".into() });
        };
        let (w, h) = (image.width(), image.height());
        let plane = oh * ow;
        // The class of each output pixel.
        let class: Vec<u8> = (0..plane)
            .map(|i| {
                let mut best = 0;
                for k in 1..c {
                    if out.data[k * plane + i] > out.data[best * plane + i] {
                        best = k;
                    }
                }
                self.labels[best]
            })
            .collect();
        if (oh, ow) == (h, w) {
            return Ok(class);
        }
        let mut labels = vec![0u8; w * h];
        for y in 0..h {
            let oy = ((y as f64 + 0.5) * oh as f64 / h as f64) as usize;
            for x in 0..w {
                let ox = ((x as f64 + 0.5) * ow as f64 / w as f64) as usize;
                labels[y * w + x] = class[oy.min(oh - 1) * ow + ox.min(ow - 1)];
            }
        }
        Ok(labels)
    }
}

/// `image` resized to `dw × dh` gray levels: each output pixel is the mean of the source
/// pixels whose centres fall in its footprint (a box filter), or the nearest source pixel
/// where the output is finer than the source.
pub fn resize_area(image: &GrayImage, dw: usize, dh: usize) -> Vec<f32> {
    let (src, sw, sh) = (image.data(), image.width(), image.height());
    let span = |o: usize, d: usize, s: usize| {
        let a = (o * s) / d;
        let b = (((o + 1) * s) / d).max(a + 1).min(s);
        a.min(s.saturating_sub(1))..b
    };
    let mut out = vec![0f32; dw * dh];
    if sw == 0 || sh == 0 {
        return out;
    }
    for oy in 0..dh {
        let ys = span(oy, dh, sh);
        for ox in 0..dw {
            let xs = span(ox, dw, sw);
            let mut sum = 0u32;
            for y in ys.clone() {
                sum += src[y * sw + xs.start..y * sw + xs.end].iter().map(|&v| u32::from(v)).sum::<u32>();
            }
            out[oy * dw + ox] = sum as f32 / (ys.len() * xs.len()) as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A protobuf writer for hand-built models.
    #[derive(Default)]
    struct Msg(Vec<u8>);

    impl Msg {
        fn varint(&mut self, mut v: u64) {
            loop {
                let b = (v & 0x7F) as u8;
                v >>= 7;
                if v == 0 {
                    self.0.push(b);
                    return;
                }
                self.0.push(b | 0x80);
            }
        }
        fn int(mut self, field: u64, v: i64) -> Msg {
            self.varint(field << 3);
            self.varint(v as u64);
            self
        }
        fn bytes(mut self, field: u64, b: &[u8]) -> Msg {
            self.varint(field << 3 | 2);
            self.varint(b.len() as u64);
            self.0.extend_from_slice(b);
            self
        }
        fn str(self, field: u64, s: &str) -> Msg {
            self.bytes(field, s.as_bytes())
        }
        fn msg(self, field: u64, m: Msg) -> Msg {
            self.bytes(field, &m.0)
        }
    }

    fn tensor(name: &str, dims: &[i64], data: &[f32]) -> Msg {
        let mut m = Msg::default();
        for &d in dims {
            m = m.int(1, d);
        }
        let raw: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        m.int(2, 1).str(8, name).bytes(9, &raw)
    }

    fn ints_attr(name: &str, v: &[i64]) -> Msg {
        let mut m = Msg::default().str(1, name).int(20, 7);
        for &x in v {
            m = m.int(8, x);
        }
        m
    }

    fn str_attr(name: &str, v: &str) -> Msg {
        Msg::default().str(1, name).str(4, v).int(20, 3)
    }

    fn node(op: &str, inputs: &[&str], output: &str, attrs: Vec<Msg>) -> Msg {
        let mut m = Msg::default();
        for i in inputs {
            m = m.str(1, i);
        }
        m = m.str(2, output).str(3, output).str(4, op);
        for a in attrs {
            m = m.msg(5, a);
        }
        m
    }

    fn value(name: &str, dims: &[i64]) -> Msg {
        let mut shape = Msg::default();
        for &d in dims {
            shape = shape.msg(1, Msg::default().int(1, d));
        }
        let ty = Msg::default().msg(1, Msg::default().int(1, 1).msg(2, shape));
        Msg::default().str(1, name).msg(2, ty)
    }

    fn model(nodes: Vec<Msg>, inits: Vec<Msg>, input: &[i64], output: &str, opset: i64) -> Vec<u8> {
        let mut g = Msg::default();
        for n in nodes {
            g = g.msg(1, n);
        }
        for t in inits {
            g = g.msg(5, t);
        }
        g = g.msg(11, value("x", input)).msg(12, value(output, &[]));
        Msg::default().int(1, 8).msg(7, g).msg(8, Msg::default().str(1, "").int(2, opset)).0
    }

    fn run(bytes: &[u8], shape: &[usize], data: Vec<f32>) -> Tensor {
        Model::from_bytes(bytes, "test").unwrap().run(Tensor { shape: shape.to_vec(), data }).unwrap()
    }

    #[test]
    fn a_strided_padded_dilated_convolution_is_the_sum_it_defines() {
        // X: 1 × 2 × 5 × 6, W: 3 × 2 × 3 × 3, stride 2 × 1, dilation 1 × 2, pads 1, 2, 0, 1.
        let x: Vec<f32> = (0..60).map(|i| ((i * 37) % 11) as f32 - 5.0).collect();
        let w: Vec<f32> = (0..54).map(|i| ((i * 13) % 7) as f32 * 0.25 - 0.75).collect();
        let b = [0.5f32, -1.0, 2.0];
        let attrs =
            vec![ints_attr("strides", &[2, 1]), ints_attr("dilations", &[1, 2]), ints_attr("pads", &[1, 2, 0, 1])];
        let bytes = model(
            vec![node("Conv", &["x", "w", "b"], "y", attrs)],
            vec![tensor("w", &[3, 2, 3, 3], &w), tensor("b", &[3], &b)],
            &[1, 2, 5, 6],
            "y",
            13,
        );
        let y = run(&bytes, &[1, 2, 5, 6], x.clone());
        // oh = (5 + 1 − 3) / 2 + 1 = 2, ow = (6 + 3 − 5) / 1 + 1 = 5.
        assert_eq!(y.shape, [1, 3, 2, 5]);
        for m in 0..3 {
            for oy in 0..2 {
                for ox in 0..5 {
                    let mut want = b[m];
                    for c in 0..2 {
                        for ky in 0..3 {
                            for kx in 0..3 {
                                let (iy, ix) = (oy as i64 * 2 + ky - 1, ox as i64 + kx * 2 - 2);
                                if (0..5).contains(&iy) && (0..6).contains(&ix) {
                                    want += x[(c * 5 + iy as usize) * 6 + ix as usize]
                                        * w[((m * 2 + c) * 3 + ky as usize) * 3 + kx as usize];
                                }
                            }
                        }
                    }
                    let got = y.data[(m * 2 + oy) * 5 + ox];
                    assert!((got - want).abs() < 1e-4, "out[{m}, {oy}, {ox}] = {got}, want {want}");
                }
            }
        }
    }

    /// A resize × 8 then five Relu: each value is freed after its last reader, so the run
    /// holds two 32 × 32 maps at most (2048 values), not all six (6160); a bound below what
    /// it needs is an error naming the node, not an allocation.
    #[test]
    fn values_are_freed_after_their_last_reader_and_the_working_set_is_bounded() {
        let mut nodes = vec![node("Resize", &["x", "", "s"], "r0", vec![])];
        for i in 1..=5 {
            nodes.push(node("Relu", &[&format!("r{}", i - 1)], &format!("r{i}"), vec![]));
        }
        let bytes = model(nodes, vec![tensor("s", &[4], &[1.0, 1.0, 8.0, 8.0])], &[1, 1, 4, 4], "r5", 17);
        let mut m = Model::from_bytes(&bytes, "test").unwrap();
        let x = || Tensor { shape: vec![1, 1, 4, 4], data: (0..16).map(|v| v as f32 - 8.0).collect() };
        m.set_max_live_values(2048 + 16);
        let y = m.run(x()).unwrap();
        assert_eq!(y.shape, [1, 1, 32, 32]);
        assert!(y.data.iter().all(|&v| v >= 0.0));
        m.set_max_live_values(2047);
        let e = m.run(x()).unwrap_err().to_string();
        assert!(e.contains("node 1") && e.contains("held at once"), "{e}");
    }

    #[test]
    fn resize_pool_concat_and_broadcast_follow_the_specification() {
        // Resize ×2 linear half_pixel of [[0, 4], [8, 12]]: rows of (0, 1, 3, 4) and so on.
        let bytes = model(
            vec![node("Resize", &["x", "", "s"], "y", vec![str_attr("mode", "linear")])],
            vec![tensor("s", &[4], &[1.0, 1.0, 2.0, 2.0])],
            &[1, 1, 2, 2],
            "y",
            17,
        );
        let y = run(&bytes, &[1, 1, 2, 2], vec![0.0, 4.0, 8.0, 12.0]);
        assert_eq!(y.shape, [1, 1, 4, 4]);
        let want = [0.0, 1.0, 3.0, 4.0, 2.0, 3.0, 5.0, 6.0, 6.0, 7.0, 9.0, 10.0, 8.0, 9.0, 11.0, 12.0];
        assert_eq!(y.data, want);
        // Nearest (round_prefer_floor, asymmetric): each value twice.
        let bytes = model(
            vec![node("Resize", &["x", "", "s"], "y", vec![str_attr("coordinate_transformation_mode", "asymmetric")])],
            vec![tensor("s", &[4], &[1.0, 1.0, 1.0, 2.0])],
            &[1, 1, 1, 2],
            "y",
            17,
        );
        assert_eq!(run(&bytes, &[1, 1, 1, 2], vec![3.0, 7.0]).data, [3.0, 3.0, 7.0, 7.0]);
        // MaxPool 2 × 2 stride 2, then Concat with an AveragePool and a broadcast Add of a
        // per-channel bias.
        let pool = |op: &str, out: &str| {
            node(op, &["x"], out, vec![ints_attr("kernel_shape", &[2, 2]), ints_attr("strides", &[2, 2])])
        };
        let bytes = model(
            vec![
                pool("MaxPool", "m"),
                pool("AveragePool", "a"),
                node("Concat", &["m", "a"], "c", vec![Msg::default().str(1, "axis").int(3, 1).int(20, 2)]),
                node("Add", &["c", "bias"], "y", vec![]),
            ],
            vec![tensor("bias", &[2, 1, 1], &[100.0, 200.0])],
            &[1, 1, 2, 4],
            "y",
            17,
        );
        let y = run(&bytes, &[1, 1, 2, 4], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 9.0]);
        assert_eq!(y.shape, [1, 2, 1, 2]);
        assert_eq!(y.data, [106.0, 109.0, 203.5, 205.75]);
    }

    #[test]
    fn a_model_it_cannot_run_is_refused_with_the_node_named() {
        let unknown = model(vec![node("LSTM", &["x"], "y", vec![])], vec![], &[1, 1, 2, 2], "y", 17);
        let e = Model::from_bytes(&unknown, "net.onnx").unwrap_err().to_string();
        assert!(e.starts_with("net.onnx: node 0 `y` (LSTM): operator not run here"), "{e}");
        let order = model(vec![node("Relu", &["z"], "y", vec![])], vec![], &[1, 1, 2, 2], "y", 17);
        let e = Model::from_bytes(&order, "net.onnx").unwrap_err().to_string();
        assert!(e.contains("input `z` is made by no earlier node"), "{e}");
        let same = model(
            vec![node("Conv", &["x", "w"], "y", vec![str_attr("auto_pad", "SAME_UPPER")])],
            vec![tensor("w", &[1, 1, 1, 1], &[1.0])],
            &[1, 1, 2, 2],
            "y",
            17,
        );
        let e = Model::from_bytes(&same, "net.onnx")
            .unwrap()
            .run(Tensor { shape: vec![1, 1, 2, 2], data: vec![0.0; 4] })
            .unwrap_err()
            .to_string();
        assert!(e.contains("(Conv): auto_pad = SAME_UPPER"), "{e}");
        let e = Model::from_bytes(&same, "net.onnx")
            .unwrap()
            .run(Tensor { shape: vec![1, 1, 3, 2], data: vec![0.0; 6] })
            .unwrap_err()
            .to_string();
        assert!(e.contains("of shape [1, 1, 3, 2], the model takes"), "{e}");
        // A segmenter whose input would be 10¹⁰ pixels is refused before any image.
        let big = model(vec![node("Relu", &["x"], "y", vec![])], vec![], &[1, 1, 100_000, 100_000], "y", 17);
        let e = OnnxSegmenter::new(Model::from_bytes(&big, "big.onnx").unwrap()).unwrap_err().to_string();
        assert!(e.starts_with("big.onnx: input shape") && e.contains("at most 16777216 pixels"), "{e}");
        // A tensor claiming 10¹² elements is refused, not allocated.
        let huge = model(vec![], vec![tensor("w", &[1_000_000, 1_000_000], &[])], &[1, 1, 2, 2], "w", 17);
        let e = Model::from_bytes(&huge, "net.onnx").unwrap_err().to_string();
        assert!(e.contains("more than"), "{e}");
    }

    #[test]
    fn every_truncation_of_a_model_is_an_error_not_a_panic() {
        let w: Vec<f32> = (0..9).map(|i| i as f32).collect();
        let bytes = model(
            vec![
                node("Conv", &["x", "w"], "c", vec![ints_attr("pads", &[1, 1, 1, 1])]),
                node("Relu", &["c"], "y", vec![]),
            ],
            vec![tensor("w", &[1, 1, 3, 3], &w)],
            &[1, 1, 4, 4],
            "y",
            17,
        );
        assert!(Model::from_bytes(&bytes, "whole").is_ok());
        for n in 0..bytes.len() {
            let cut = &bytes[..n];
            if let Ok(m) = Model::from_bytes(cut, "cut") {
                // A cut between whole fields can still be a model; it runs or says why not.
                let _ = m.run(Tensor { shape: vec![1, 1, 4, 4], data: vec![1.0; 16] });
            }
        }
        // And each single-byte change.
        for i in 0..bytes.len() {
            let mut b = bytes.clone();
            b[i] ^= 0xA5;
            if let Ok(m) = Model::from_bytes(&b, "mutated") {
                let _ = m.run(Tensor { shape: vec![1, 1, 4, 4], data: vec![1.0; 16] });
            }
        }
    }
}
