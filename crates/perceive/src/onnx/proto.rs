//! The part of ONNX's protobuf schema (`onnx.proto3`) that inference needs, read from
//! the wire format by hand: `ModelProto` → `GraphProto` (nodes, initializers, inputs,
//! outputs) → `NodeProto` / `AttributeProto` / `TensorProto`. Unknown fields are skipped,
//! as protobuf readers do; every length is checked against the bytes left, so a truncated
//! or hostile file is an error, never an allocation it cannot hold.

use std::collections::BTreeMap;

/// A decoding failure: what was being read and why.
pub type Fail = String;

/// One field's value on the wire.
enum Wire<'a> {
    Varint(u64),
    Fixed64(u64),
    Bytes(&'a [u8]),
    Fixed32(u32),
}

/// A cursor over one message's bytes.
struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn new(buf: &'a [u8]) -> Reader<'a> {
        Reader { buf, pos: 0 }
    }

    fn varint(&mut self) -> Result<u64, Fail> {
        let mut v = 0u64;
        for shift in (0..70).step_by(7) {
            let b = *self.buf.get(self.pos).ok_or("truncated varint")?;
            self.pos += 1;
            if shift == 63 && b > 1 {
                return Err("varint longer than 64 bits".into());
            }
            v |= u64::from(b & 0x7F) << shift;
            if b & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err("varint longer than 10 bytes".into())
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], Fail> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.buf.len()).ok_or_else(|| {
            format!("a field of {n} bytes at byte {} runs past the end ({} bytes)", self.pos, self.buf.len())
        })?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    /// The next field (number and value), or `None` at the end.
    fn field(&mut self) -> Result<Option<(u64, Wire<'a>)>, Fail> {
        if self.pos >= self.buf.len() {
            return Ok(None);
        }
        let key = self.varint()?;
        let (number, wire) = (key >> 3, key & 7);
        let value = match wire {
            0 => Wire::Varint(self.varint()?),
            1 => Wire::Fixed64(u64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes"))),
            2 => {
                let n = usize::try_from(self.varint()?).map_err(|_| "length beyond the address space")?;
                Wire::Bytes(self.take(n)?)
            }
            5 => Wire::Fixed32(u32::from_le_bytes(self.take(4)?.try_into().expect("4 bytes"))),
            w => return Err(format!("wire type {w} (groups are not used by ONNX)")),
        };
        Ok(Some((number, value)))
    }
}

/// The messages at `path` under `buf`: the message fields numbered `path[0]` of `buf`,
/// then the fields numbered `path[1]` of each of those, and so on.
fn nested<'a>(buf: &'a [u8], path: &[u64]) -> Result<Vec<&'a [u8]>, Fail> {
    let mut level = vec![buf];
    for &number in path {
        let mut next = Vec::new();
        for m in level {
            let mut r = Reader::new(m);
            while let Some((n, w)) = r.field()? {
                if let (true, Wire::Bytes(b)) = (n == number, w) {
                    next.push(b);
                }
            }
        }
        level = next;
    }
    Ok(level)
}

/// Fields 1 and 2 of a two-field message (a key and its value), the last of each.
fn fields(buf: &[u8]) -> Result<[Option<Wire<'_>>; 2], Fail> {
    let mut out = [None, None];
    let mut r = Reader::new(buf);
    while let Some((n, w)) = r.field()? {
        if let 1 | 2 = n {
            out[n as usize - 1] = Some(w);
        }
    }
    Ok(out)
}

fn string(w: Wire<'_>, what: &str) -> Result<String, Fail> {
    match w {
        Wire::Bytes(b) => String::from_utf8(b.to_vec()).map_err(|_| format!("{what}: not UTF-8")),
        _ => Err(format!("{what}: not a string")),
    }
}

fn int(w: Wire<'_>, what: &str) -> Result<i64, Fail> {
    match w {
        Wire::Varint(v) => Ok(v as i64),
        _ => Err(format!("{what}: not an integer")),
    }
}

/// Repeated int64s, packed or one per field.
fn ints(w: Wire<'_>, out: &mut Vec<i64>, what: &str) -> Result<(), Fail> {
    match w {
        Wire::Varint(v) => out.push(v as i64),
        Wire::Bytes(b) => {
            let mut r = Reader::new(b);
            while r.pos < b.len() {
                out.push(r.varint()? as i64);
            }
        }
        _ => return Err(format!("{what}: not integers")),
    }
    Ok(())
}

/// Repeated floats, packed or one per field.
fn floats(w: Wire<'_>, out: &mut Vec<f32>, what: &str) -> Result<(), Fail> {
    match w {
        Wire::Fixed32(v) => out.push(f32::from_bits(v)),
        Wire::Bytes(b) if b.len() % 4 == 0 => {
            out.extend(b.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))))
        }
        _ => return Err(format!("{what}: not floats")),
    }
    Ok(())
}

/// Repeated doubles, packed or one per field.
fn doubles(w: Wire<'_>, out: &mut Vec<f32>, what: &str) -> Result<(), Fail> {
    match w {
        Wire::Fixed64(v) => out.push(f64::from_bits(v) as f32),
        Wire::Bytes(b) if b.len() % 8 == 0 => {
            out.extend(b.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")) as f32))
        }
        _ => return Err(format!("{what}: not doubles")),
    }
    Ok(())
}

/// A constant tensor (an initializer or a `Constant` node's value), as `f32`s. Integer
/// tensors (shapes, sizes, axes) are kept as `f32` too: ONNX models carry them in the
/// few thousands at most, where `f32` is exact.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TensorProto {
    pub name: String,
    pub dims: Vec<usize>,
    pub data: Vec<f32>,
}

/// The largest constant tensor read (elements): 64 M floats, 256 MB.
const MAX_ELEMENTS: usize = 1 << 26;

fn tensor(buf: &[u8]) -> Result<TensorProto, Fail> {
    let mut r = Reader::new(buf);
    let (mut dims, mut data_type, mut raw, mut name) = (Vec::new(), 1i64, None, String::new());
    let (mut data, mut int_data) = (Vec::new(), Vec::new());
    while let Some((n, w)) = r.field()? {
        match n {
            1 => ints(w, &mut dims, "TensorProto.dims")?,
            2 => data_type = int(w, "TensorProto.data_type")?,
            4 => floats(w, &mut data, "TensorProto.float_data")?,
            5 | 7 => ints(w, &mut int_data, "TensorProto.int_data")?,
            8 => name = string(w, "TensorProto.name")?,
            9 => match w {
                Wire::Bytes(b) => raw = Some(b),
                _ => return Err("TensorProto.raw_data: not bytes".into()),
            },
            10 => doubles(w, &mut data, "TensorProto.double_data")?,
            13 | 14 => return Err(format!("tensor `{name}`: external data is not read; save the model whole")),
            _ => {}
        }
    }
    let mut shape = Vec::with_capacity(dims.len());
    let mut count = 1usize;
    for &d in &dims {
        let d = usize::try_from(d).map_err(|_| format!("tensor `{name}`: dimension {d}"))?;
        count = count
            .checked_mul(d)
            .filter(|&c| c <= MAX_ELEMENTS)
            .ok_or_else(|| format!("tensor `{name}`: {dims:?} is more than {MAX_ELEMENTS} elements"))?;
        shape.push(d);
    }
    let data = if let Some(raw) = raw {
        // FLOAT 1, INT32 6, INT64 7, DOUBLE 11 (TensorProto.DataType).
        let (size, read): (usize, fn(&[u8]) -> f32) = match data_type {
            1 => (4, |c| f32::from_le_bytes(c.try_into().expect("4"))),
            6 => (4, |c| i32::from_le_bytes(c.try_into().expect("4")) as f32),
            7 => (8, |c| i64::from_le_bytes(c.try_into().expect("8")) as f32),
            11 => (8, |c| f64::from_le_bytes(c.try_into().expect("8")) as f32),
            t => return Err(format!("tensor `{name}`: data type {t} (read: float, double, int32, int64)")),
        };
        if raw.len() != count * size {
            return Err(format!("tensor `{name}`: {} raw bytes for {count} elements of {size}", raw.len()));
        }
        raw.chunks_exact(size).map(read).collect()
    } else if !int_data.is_empty() {
        int_data.into_iter().map(|v| v as f32).collect()
    } else {
        data
    };
    if data.len() != count {
        return Err(format!("tensor `{name}`: {} values for shape {shape:?}", data.len()));
    }
    Ok(TensorProto { name, dims: shape, data })
}

/// An attribute's value.
#[derive(Clone, Debug, PartialEq)]
pub enum Attribute {
    Float(f32),
    Int(i64),
    String(String),
    Tensor(TensorProto),
    Floats(Vec<f32>),
    Ints(Vec<i64>),
}

fn attribute(buf: &[u8]) -> Result<(String, Attribute), Fail> {
    let mut r = Reader::new(buf);
    let (mut name, mut kind) = (String::new(), 0i64);
    let (mut f, mut i, mut s, mut t) = (None, None, None, None);
    let (mut fs, mut is) = (Vec::new(), Vec::new());
    while let Some((n, w)) = r.field()? {
        match n {
            1 => name = string(w, "AttributeProto.name")?,
            2 => match w {
                Wire::Fixed32(v) => f = Some(f32::from_bits(v)),
                _ => return Err(format!("attribute `{name}`: f is not a float")),
            },
            3 => i = Some(int(w, "AttributeProto.i")?),
            4 => s = Some(string(w, "AttributeProto.s")?),
            5 => match w {
                Wire::Bytes(b) => t = Some(tensor(b)?),
                _ => return Err(format!("attribute `{name}`: t is not a tensor")),
            },
            7 => floats(w, &mut fs, "AttributeProto.floats")?,
            8 => ints(w, &mut is, "AttributeProto.ints")?,
            20 => kind = int(w, "AttributeProto.type")?,
            _ => {}
        }
    }
    // AttributeType: FLOAT 1, INT 2, STRING 3, TENSOR 4, FLOATS 6, INTS 7.
    let value = match (kind, f, i, s, t) {
        (1, Some(f), ..) => Attribute::Float(f),
        (2, _, Some(i), ..) => Attribute::Int(i),
        (3, _, _, Some(s), _) => Attribute::String(s),
        (4, _, _, _, Some(t)) => Attribute::Tensor(t),
        (6, ..) => Attribute::Floats(fs),
        (7, ..) => Attribute::Ints(is),
        // Files from before the type field: the value that is there.
        (0, Some(f), ..) => Attribute::Float(f),
        (0, _, Some(i), ..) => Attribute::Int(i),
        (0, _, _, Some(s), _) => Attribute::String(s),
        (0, _, _, _, Some(t)) => Attribute::Tensor(t),
        (0, ..) if !fs.is_empty() => Attribute::Floats(fs),
        (0, ..) => Attribute::Ints(is),
        (k, ..) => return Err(format!("attribute `{name}`: type {k} without its value (or not read)")),
    };
    Ok((name, value))
}

/// One node of the graph.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NodeProto {
    pub name: String,
    pub op_type: String,
    pub domain: String,
    /// Input value names; an empty name is an omitted optional input.
    pub inputs: Vec<String>,
    pub outputs: Vec<String>,
    pub attributes: BTreeMap<String, Attribute>,
}

fn node(buf: &[u8]) -> Result<NodeProto, Fail> {
    let mut r = Reader::new(buf);
    let mut out = NodeProto::default();
    while let Some((n, w)) = r.field()? {
        match n {
            1 => out.inputs.push(string(w, "NodeProto.input")?),
            2 => out.outputs.push(string(w, "NodeProto.output")?),
            3 => out.name = string(w, "NodeProto.name")?,
            4 => out.op_type = string(w, "NodeProto.op_type")?,
            5 => match w {
                Wire::Bytes(b) => {
                    let (k, v) = attribute(b).map_err(|e| format!("node `{}`: {e}", out.name))?;
                    out.attributes.insert(k, v);
                }
                _ => return Err("NodeProto.attribute: not a message".into()),
            },
            7 => out.domain = string(w, "NodeProto.domain")?,
            _ => {}
        }
    }
    Ok(out)
}

/// A graph input or output: its name and shape (`None` for a symbolic dimension).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ValueInfo {
    pub name: String,
    pub shape: Vec<Option<usize>>,
}

fn value_info(buf: &[u8]) -> Result<ValueInfo, Fail> {
    let mut out = ValueInfo::default();
    let mut r = Reader::new(buf);
    while let Some((n, w)) = r.field()? {
        match (n, w) {
            (1, w) => out.name = string(w, "ValueInfoProto.name")?,
            // TypeProto.tensor_type (1) → Tensor.shape (2) → TensorShapeProto.dim (1) →
            // Dimension.dim_value (1) | dim_param (2).
            (2, Wire::Bytes(ty)) => {
                for dim in nested(ty, &[1, 2, 1])? {
                    let [value, _] = fields(dim)?;
                    out.shape.push(match value {
                        Some(Wire::Varint(x)) => usize::try_from(x).ok(),
                        _ => None,
                    });
                }
            }
            _ => {}
        }
    }
    Ok(out)
}

/// The graph.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GraphProto {
    pub nodes: Vec<NodeProto>,
    pub initializers: Vec<TensorProto>,
    pub inputs: Vec<ValueInfo>,
    pub outputs: Vec<ValueInfo>,
}

fn graph(buf: &[u8]) -> Result<GraphProto, Fail> {
    let mut r = Reader::new(buf);
    let mut out = GraphProto::default();
    while let Some((n, w)) = r.field()? {
        let Wire::Bytes(b) = w else { continue };
        match n {
            1 => out.nodes.push(node(b).map_err(|e| format!("node {}: {e}", out.nodes.len()))?),
            5 => out.initializers.push(tensor(b).map_err(|e| format!("initializer: {e}"))?),
            11 => out.inputs.push(value_info(b).map_err(|e| format!("graph input: {e}"))?),
            12 => out.outputs.push(value_info(b).map_err(|e| format!("graph output: {e}"))?),
            _ => {}
        }
    }
    Ok(out)
}

/// A whole model file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ModelProto {
    pub graph: GraphProto,
    /// The default domain's opset (the largest `opset_import` version for `""` / `ai.onnx`).
    pub opset: i64,
    /// `metadata_props`: the key-value strings a model carries.
    pub metadata: BTreeMap<String, String>,
}

/// Reads a model from the bytes of an `.onnx` file.
pub fn model(buf: &[u8]) -> Result<ModelProto, Fail> {
    let mut r = Reader::new(buf);
    let mut out = ModelProto::default();
    let mut has_graph = false;
    while let Some((n, w)) = r.field()? {
        match (n, w) {
            (7, Wire::Bytes(b)) => {
                out.graph = graph(b)?;
                has_graph = true;
            }
            (8, Wire::Bytes(b)) => {
                // OperatorSetIdProto: domain (1), version (2).
                let [domain, version] = fields(b)?;
                let domain = domain.map(|w| string(w, "opset_import.domain")).transpose()?.unwrap_or_default();
                let version = version.map(|w| int(w, "opset_import.version")).transpose()?.unwrap_or(0);
                if domain.is_empty() || domain == "ai.onnx" {
                    out.opset = out.opset.max(version);
                }
            }
            (14, Wire::Bytes(b)) => {
                // StringStringEntryProto: key (1), value (2).
                let [k, v] = fields(b)?;
                let k = k.map(|w| string(w, "metadata_props.key")).transpose()?.unwrap_or_default();
                let v = v.map(|w| string(w, "metadata_props.value")).transpose()?.unwrap_or_default();
                out.metadata.insert(k, v);
            }
            _ => {}
        }
    }
    if !has_graph {
        return Err("no graph (not an ONNX model?)".into());
    }
    Ok(out)
}
