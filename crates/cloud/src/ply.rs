//! PLY (Stanford polygon format): `ascii`, `binary_little_endian`, `binary_big_endian`.
//!
//! The `vertex` element is the cloud: `x y z` of any numeric type (read into `f32`) and
//! every other scalar property as a field. Other elements (faces, edges, ...) before the
//! vertices are skipped, list properties included; elements after them are ignored.
//! PLY has no `COUNT`: a field with `count > 1` is written as `name_0`, `name_1`, ....

use crate::cloud::{Field, FieldData, PointCloud, ScalarType, Viewpoint};
use crate::codec::{Endian, parse_as_f64, read_f64};
use crate::error::{Error, Result};

/// How the body of a PLY file is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum PlyEncoding {
    /// Whitespace-separated text, one element per line.
    Ascii,
    /// Packed little-endian records.
    #[default]
    BinaryLittleEndian,
    /// Packed big-endian records.
    BinaryBigEndian,
}

#[derive(Debug)]
enum Property {
    Scalar { name: String, ty: ScalarType },
    List { count_ty: ScalarType, item_ty: ScalarType },
}

#[derive(Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
    line: usize,
}

fn ply_type(name: &str) -> Option<ScalarType> {
    Some(match name {
        "char" | "int8" => ScalarType::I8,
        "uchar" | "uint8" => ScalarType::U8,
        "short" | "int16" => ScalarType::I16,
        "ushort" | "uint16" => ScalarType::U16,
        "int" | "int32" => ScalarType::I32,
        "uint" | "uint32" => ScalarType::U32,
        "float" | "float32" => ScalarType::F32,
        "double" | "float64" => ScalarType::F64,
        _ => return None,
    })
}

fn ply_name(ty: ScalarType) -> Option<&'static str> {
    Some(match ty {
        ScalarType::I8 => "char",
        ScalarType::U8 => "uchar",
        ScalarType::I16 => "short",
        ScalarType::U16 => "ushort",
        ScalarType::I32 => "int",
        ScalarType::U32 => "uint",
        ScalarType::F32 => "float",
        ScalarType::F64 => "double",
        ScalarType::I64 | ScalarType::U64 => return None,
    })
}

/// Parses the header; returns the encoding, the elements and the body's offset.
fn parse_header(bytes: &[u8], src: &str) -> Result<(PlyEncoding, Vec<Element>, usize)> {
    let mut pos = 0;
    let mut line_no = 0;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        if pos >= bytes.len() {
            return Err(Error::header(src, line_no.max(1), "no end_header line: the header is cut short"));
        }
        line_no += 1;
        let end = bytes[pos..].iter().position(|&b| b == b'\n').map_or(bytes.len(), |i| pos + i);
        let line = std::str::from_utf8(&bytes[pos..end])
            .map_err(|_| Error::header(src, line_no, "header line is not text"))?
            .trim();
        pos = (end + 1).min(bytes.len());
        let toks: Vec<&str> = line.split_ascii_whitespace().collect();
        let bad = |m: String| Error::header(src, line_no, m);
        match toks.as_slice() {
            ["ply"] if line_no == 1 => {}
            _ if line_no == 1 => return Err(bad("first line must be `ply`".into())),
            [] | ["comment", ..] | ["obj_info", ..] => {}
            ["format", kind, _version] => {
                encoding = Some(match *kind {
                    "ascii" => PlyEncoding::Ascii,
                    "binary_little_endian" => PlyEncoding::BinaryLittleEndian,
                    "binary_big_endian" => PlyEncoding::BinaryBigEndian,
                    other => return Err(bad(format!("unknown format `{other}`"))),
                })
            }
            ["element", name, count] => {
                let count = count
                    .parse()
                    .map_err(|_| bad(format!("element `{name}`: count `{count}` is not a non-negative integer")))?;
                elements.push(Element { name: name.to_string(), count, props: Vec::new(), line: line_no });
            }
            ["property", "list", cty, ity, name] => {
                let el = elements.last_mut().ok_or_else(|| bad("property before any element".into()))?;
                let count_ty = ply_type(cty).ok_or_else(|| bad(format!("list `{name}`: unknown type `{cty}`")))?;
                let item_ty = ply_type(ity).ok_or_else(|| bad(format!("list `{name}`: unknown type `{ity}`")))?;
                el.props.push(Property::List { count_ty, item_ty });
            }
            ["property", ty, name] => {
                let el = elements.last_mut().ok_or_else(|| bad("property before any element".into()))?;
                let ty = ply_type(ty).ok_or_else(|| bad(format!("property `{name}`: unknown type `{ty}`")))?;
                el.props.push(Property::Scalar { name: name.to_string(), ty });
            }
            ["end_header"] => break,
            _ => return Err(bad(format!("unexpected header line `{line}`"))),
        }
    }
    let encoding = encoding.ok_or_else(|| Error::header(src, line_no, "no `format` line"))?;
    Ok((encoding, elements, pos))
}

/// A cursor over the body that reads values in either encoding, checking bounds.
struct Body<'a> {
    bytes: &'a [u8],
    base: usize,
    pos: usize,
    endian: Option<Endian>,
    /// ascii: (line number, tokens of the current line, index of the next token).
    line: usize,
    tokens: Vec<&'a str>,
    next_tok: usize,
    lines: std::str::Lines<'a>,
    src: &'a str,
}

impl<'a> Body<'a> {
    fn truncated(&self, what: &str) -> Error {
        Error::data(self.src, self.base + self.pos, format!("truncated: {what}"))
    }

    /// The next ascii token.
    fn token(&mut self, what: &str) -> Result<&'a str> {
        while self.next_tok >= self.tokens.len() {
            let Some(l) = self.lines.next() else {
                return Err(Error::data(self.src, self.base + self.bytes.len(), format!("truncated: {what}")));
            };
            self.line += 1;
            self.tokens = l.split_ascii_whitespace().collect();
            self.next_tok = 0;
        }
        self.next_tok += 1;
        Ok(self.tokens[self.next_tok - 1])
    }

    fn raw(&mut self, size: usize, what: &str) -> Result<&'a [u8]> {
        let b = self.bytes.get(self.pos..self.pos + size).ok_or_else(|| self.truncated(what))?;
        self.pos += size;
        Ok(b)
    }

    fn value(&mut self, ty: ScalarType, what: &str) -> Result<f64> {
        match self.endian {
            Some(e) => Ok(read_f64(ty, self.raw(ty.size(), what)?, e)),
            None => {
                let tok = self.token(what)?;
                parse_as_f64(ty, tok)
                    .ok_or_else(|| Error::header(self.src, self.line, format!("{what}: `{tok}` is not a {ty:?}")))
            }
        }
    }

    fn push(&mut self, data: &mut FieldData, what: &str) -> Result<()> {
        match self.endian {
            Some(e) => {
                let b = self.raw(data.scalar_type().size(), what)?;
                data.push_bytes(b, e);
                Ok(())
            }
            None => {
                let tok = self.token(what)?;
                data.push_str(tok).ok_or_else(|| {
                    Error::header(self.src, self.line, format!("{what}: `{tok}` is not a {:?}", data.scalar_type()))
                })
            }
        }
    }

    fn skip_element(&mut self, el: &Element) -> Result<()> {
        if el.props.is_empty() {
            return Ok(());
        }
        for _ in 0..el.count {
            for p in &el.props {
                match *p {
                    Property::Scalar { ty, .. } => {
                        self.value(ty, &el.name)?;
                    }
                    Property::List { count_ty, item_ty } => {
                        let n = self.value(count_ty, &el.name)?;
                        if !(0.0..=u32::MAX as f64).contains(&n) {
                            return Err(Error::data(
                                self.src,
                                self.base + self.pos,
                                format!("element `{}`: list length {n}", el.name),
                            ));
                        }
                        for _ in 0..n as usize {
                            self.value(item_ty, &el.name)?;
                        }
                    }
                }
            }
        }
        Ok(())
    }
}

/// Reads a PLY file held in memory; `src` names it in errors.
pub fn read_ply(bytes: &[u8], src: &str) -> Result<PointCloud> {
    let (encoding, elements, body) = parse_header(bytes, src)?;
    let data = &bytes[body..];
    let text = if encoding == PlyEncoding::Ascii {
        std::str::from_utf8(data).map_err(|e| Error::data(src, body + e.valid_up_to(), "ascii body is not text"))?
    } else {
        ""
    };
    let header_lines = bytes[..body].iter().filter(|&&b| b == b'\n').count();
    let mut cur = Body {
        bytes: data,
        base: body,
        pos: 0,
        endian: match encoding {
            PlyEncoding::Ascii => None,
            PlyEncoding::BinaryLittleEndian => Some(Endian::Little),
            PlyEncoding::BinaryBigEndian => Some(Endian::Big),
        },
        line: header_lines,
        tokens: Vec::new(),
        next_tok: 0,
        lines: text.lines(),
        src,
    };
    let Some(vi) = elements.iter().position(|e| e.name == "vertex") else {
        return Err(Error::unsupported(src, "no `vertex` element"));
    };
    for el in &elements[..vi] {
        cur.skip_element(el)?;
    }
    let el = &elements[vi];
    let mut axes = [None; 3];
    let mut fields = Vec::new();
    enum Slot {
        Axis(usize, ScalarType),
        Field(usize),
    }
    let mut slots = Vec::new();
    for p in &el.props {
        let Property::Scalar { name, ty } = p else {
            return Err(Error::unsupported(src, "list property in the vertex element"));
        };
        let axis = ["x", "y", "z"].iter().position(|a| a == name);
        match axis {
            Some(a) if axes[a].is_none() => {
                axes[a] = Some(());
                slots.push(Slot::Axis(a, *ty));
            }
            _ if name == "x" || name == "y" || name == "z" || fields.iter().any(|f: &Field| &f.name == name) => {
                return Err(Error::header(src, el.line, format!("vertex property `{name}` declared twice")));
            }
            _ => {
                slots.push(Slot::Field(fields.len()));
                fields.push(Field { name: name.clone(), count: 1, data: FieldData::with_capacity(*ty, 0) });
            }
        }
    }
    if axes.iter().any(Option::is_none) {
        return Err(Error::unsupported(src, "vertex element lacks one of x, y, z"));
    }
    let record: usize = el.props.iter().map(|p| if let Property::Scalar { ty, .. } = p { ty.size() } else { 0 }).sum();
    let remaining = data.len() - cur.pos;
    let capacity = if cur.endian.is_some() {
        if el.count.checked_mul(record).is_none_or(|need| need > remaining) {
            return Err(Error::data(
                src,
                body + cur.pos,
                format!("truncated: {} vertices of {record} bytes declared, {remaining} bytes remain", el.count),
            ));
        }
        el.count
    } else {
        el.count.min(remaining / 2)
    };
    for f in &mut fields {
        f.data = f.data.empty_like(capacity);
    }
    let mut points = Vec::with_capacity(capacity);
    for _ in 0..el.count {
        let mut pt = [0f32; 3];
        for s in &slots {
            match *s {
                Slot::Axis(a, ty) => pt[a] = cur.value(ty, "vertex")? as f32,
                Slot::Field(i) => cur.push(&mut fields[i].data, "vertex")?,
            }
        }
        points.push(pt);
    }
    let n = points.len();
    PointCloud::from_parts(points, fields, (n, 1), Viewpoint::default())
}

/// Encodes `cloud` as a PLY file; `dst` names it in errors.
///
/// Fails for 64-bit integer fields, which PLY cannot hold.
pub fn write_ply(cloud: &PointCloud, encoding: PlyEncoding, dst: &str) -> Result<Vec<u8>> {
    let kind = match encoding {
        PlyEncoding::Ascii => "ascii",
        PlyEncoding::BinaryLittleEndian => "binary_little_endian",
        PlyEncoding::BinaryBigEndian => "binary_big_endian",
    };
    let mut header = format!(
        "ply\nformat {kind} 1.0\ncomment written by storey\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n",
        cloud.len()
    );
    for f in cloud.fields() {
        let ty = ply_name(f.data.scalar_type())
            .ok_or_else(|| Error::unsupported(dst, format!("field `{}`: PLY has no 64-bit integer type", f.name)))?;
        if f.count == 1 {
            header += &format!("property {ty} {}\n", f.name);
        } else {
            (0..f.count).for_each(|c| header += &format!("property {ty} {}_{c}\n", f.name));
        }
    }
    header += "end_header\n";
    let mut out = header.into_bytes();
    let endian = match encoding {
        PlyEncoding::Ascii => None,
        PlyEncoding::BinaryLittleEndian => Some(Endian::Little),
        PlyEncoding::BinaryBigEndian => Some(Endian::Big),
    };
    for (i, p) in cloud.points().iter().enumerate() {
        match endian {
            None => out.extend_from_slice(format!("{} {} {}", p[0], p[1], p[2]).as_bytes()),
            Some(Endian::Little) => p.iter().for_each(|c| out.extend_from_slice(&c.to_le_bytes())),
            Some(Endian::Big) => p.iter().for_each(|c| out.extend_from_slice(&c.to_be_bytes())),
        }
        for f in cloud.fields() {
            for c in 0..f.count {
                match endian {
                    None => {
                        out.push(b' ');
                        f.data.write_text(i * f.count + c, &mut out);
                    }
                    Some(e) => f.data.write_bytes(i * f.count + c, &mut out, e),
                }
            }
        }
        if endian.is_none() {
            out.push(b'\n');
        }
    }
    Ok(out)
}
