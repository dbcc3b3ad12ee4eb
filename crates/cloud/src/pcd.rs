//! PCD (PCL's Point Cloud Data format, v0.7): `DATA ascii`, `binary`, `binary_compressed`.
//!
//! All PCL field types (`I`/`U` of 1, 2, 4, 8 bytes, `F` of 4, 8), `COUNT > 1`,
//! organized clouds (`HEIGHT > 1`), `VIEWPOINT`, padding fields named `_` (skipped).
//! `x y z` may be of any numeric type; they are read into `f32` and written as `F 4`.
//! Data after the declared points (the zero padding some writers leave after the LZF
//! block) is ignored.

use crate::cloud::{Field, FieldData, Point, PointCloud, ScalarType, Viewpoint};
use crate::codec::{Endian, parse_as_f64, read_f64};
use crate::error::{Error, Result};
use crate::lzf;

/// How the data section is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum PcdEncoding {
    /// One line of text per point.
    Ascii,
    /// Packed little-endian records, point-major.
    #[default]
    Binary,
    /// LZF-compressed, field-major.
    BinaryCompressed,
}

/// One `FIELDS` entry as declared.
struct DeclaredField {
    name: String,
    ty: ScalarType,
    count: usize,
    /// Byte offset within a binary record.
    offset: usize,
}

/// The parsed header.
struct Header {
    fields: Vec<DeclaredField>,
    width: usize,
    height: usize,
    points: usize,
    viewpoint: Viewpoint,
    encoding: PcdEncoding,
    /// 1-based line of `DATA` (data lines of ascii files follow it).
    data_line: usize,
    /// Byte offset of the data section.
    data_offset: usize,
}

impl Header {
    fn record_size(&self) -> usize {
        self.fields.iter().map(|f| f.ty.size() * f.count).sum()
    }
}

fn pcl_type(kind: &str, size: usize) -> Option<ScalarType> {
    Some(match (kind, size) {
        ("I", 1) => ScalarType::I8,
        ("I", 2) => ScalarType::I16,
        ("I", 4) => ScalarType::I32,
        ("I", 8) => ScalarType::I64,
        ("U", 1) => ScalarType::U8,
        ("U", 2) => ScalarType::U16,
        ("U", 4) => ScalarType::U32,
        ("U", 8) => ScalarType::U64,
        ("F", 4) => ScalarType::F32,
        ("F", 8) => ScalarType::F64,
        _ => return None,
    })
}

fn pcl_letter(ty: ScalarType) -> char {
    match ty {
        ScalarType::I8 | ScalarType::I16 | ScalarType::I32 | ScalarType::I64 => 'I',
        ScalarType::U8 | ScalarType::U16 | ScalarType::U32 | ScalarType::U64 => 'U',
        ScalarType::F32 | ScalarType::F64 => 'F',
    }
}

fn parse_usize(src: &str, line: usize, key: &str, tok: &str) -> Result<usize> {
    tok.parse().map_err(|_| Error::header(src, line, format!("{key}: `{tok}` is not a non-negative integer")))
}

fn parse_header(bytes: &[u8], src: &str) -> Result<Header> {
    let mut names: Option<Vec<String>> = None;
    let mut sizes: Option<Vec<usize>> = None;
    let mut types: Option<Vec<String>> = None;
    let mut counts: Option<Vec<usize>> = None;
    let (mut width, mut height, mut points) = (None, None, None);
    let mut points_line = 0;
    let mut viewpoint = Viewpoint::default();
    let mut pos = 0;
    let mut line_no = 0;
    while pos < bytes.len() {
        line_no += 1;
        let end = bytes[pos..].iter().position(|&b| b == b'\n').map_or(bytes.len(), |i| pos + i);
        let raw = &bytes[pos..end];
        pos = (end + 1).min(bytes.len());
        let line = std::str::from_utf8(raw).map_err(|_| Error::header(src, line_no, "header line is not text"))?.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut toks = line.split_ascii_whitespace();
        let key = toks.next().unwrap_or_default().to_ascii_uppercase();
        let rest: Vec<&str> = toks.collect();
        let n = line_no;
        match key.as_str() {
            "VERSION" => {}
            "FIELDS" => names = Some(rest.iter().map(|s| s.to_string()).collect()),
            "SIZE" => sizes = Some(rest.iter().map(|t| parse_usize(src, n, "SIZE", t)).collect::<Result<_>>()?),
            "TYPE" => types = Some(rest.iter().map(|s| s.to_ascii_uppercase()).collect()),
            "COUNT" => counts = Some(rest.iter().map(|t| parse_usize(src, n, "COUNT", t)).collect::<Result<_>>()?),
            "WIDTH" | "HEIGHT" | "POINTS" => {
                let [tok] = rest[..] else {
                    return Err(Error::header(src, n, format!("{key} takes one value")));
                };
                let v = Some(parse_usize(src, n, &key, tok)?);
                match key.as_str() {
                    "WIDTH" => width = v,
                    "HEIGHT" => height = v,
                    _ => (points, points_line) = (v, n),
                }
            }
            "VIEWPOINT" => {
                let vals: Vec<f64> = rest
                    .iter()
                    .map(|t| t.parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| Error::header(src, n, "VIEWPOINT values must be numbers"))?;
                let [tx, ty, tz, qw, qx, qy, qz] = vals[..] else {
                    return Err(Error::header(src, n, "VIEWPOINT takes 7 values: tx ty tz qw qx qy qz"));
                };
                viewpoint = Viewpoint { translation: [tx, ty, tz], rotation_wxyz: [qw, qx, qy, qz] };
            }
            "DATA" => {
                let encoding = match rest.first().map(|s| s.to_ascii_lowercase()).as_deref() {
                    Some("ascii") => PcdEncoding::Ascii,
                    Some("binary") => PcdEncoding::Binary,
                    Some("binary_compressed") => PcdEncoding::BinaryCompressed,
                    other => {
                        return Err(Error::header(
                            src,
                            n,
                            format!(
                                "unknown DATA kind `{}` (expected ascii, binary or binary_compressed)",
                                other.unwrap_or("")
                            ),
                        ));
                    }
                };
                return finish_header(
                    src,
                    n,
                    (names, sizes, types, counts),
                    (width, height, points, points_line),
                    viewpoint,
                    encoding,
                    pos,
                );
            }
            _ => return Err(Error::header(src, n, format!("unknown header key `{key}`"))),
        }
    }
    Err(Error::header(src, line_no.max(1), "no DATA line: not a PCD file, or the header is cut short"))
}

type Columns = (Option<Vec<String>>, Option<Vec<usize>>, Option<Vec<String>>, Option<Vec<usize>>);

fn finish_header(
    src: &str,
    line: usize,
    (names, sizes, types, counts): Columns,
    (width, height, points, points_line): (Option<usize>, Option<usize>, Option<usize>, usize),
    viewpoint: Viewpoint,
    encoding: PcdEncoding,
    data_offset: usize,
) -> Result<Header> {
    let missing = |k: &str| Error::header(src, line, format!("header has no {k} line before DATA"));
    let names = names.ok_or_else(|| missing("FIELDS"))?;
    let sizes = sizes.ok_or_else(|| missing("SIZE"))?;
    let types = types.ok_or_else(|| missing("TYPE"))?;
    let counts = counts.unwrap_or_else(|| vec![1; names.len()]);
    if sizes.len() != names.len() || types.len() != names.len() || counts.len() != names.len() {
        return Err(Error::header(
            src,
            line,
            format!(
                "FIELDS has {} entries but SIZE {}, TYPE {}, COUNT {}",
                names.len(),
                sizes.len(),
                types.len(),
                counts.len()
            ),
        ));
    }
    let width = width.ok_or_else(|| missing("WIDTH"))?;
    let height = height.unwrap_or(1);
    let wh = width.checked_mul(height).ok_or_else(|| Error::header(src, line, "WIDTH x HEIGHT overflows"))?;
    let points = points.unwrap_or(wh);
    if points != wh {
        return Err(Error::header(
            src,
            points_line,
            format!("POINTS {points} does not match WIDTH {width} x HEIGHT {height}"),
        ));
    }
    let mut fields = Vec::with_capacity(names.len());
    let mut offset = 0usize;
    for (i, name) in names.iter().enumerate() {
        let ty = pcl_type(&types[i], sizes[i]).ok_or_else(|| {
            Error::header(src, line, format!("field `{name}`: TYPE {} SIZE {} is not a PCL type", types[i], sizes[i]))
        })?;
        if counts[i] == 0 {
            return Err(Error::header(src, line, format!("field `{name}` has COUNT 0")));
        }
        if name != "_" && fields.iter().any(|f: &DeclaredField| &f.name == name) {
            return Err(Error::header(src, line, format!("field `{name}` is declared twice")));
        }
        fields.push(DeclaredField { name: name.clone(), ty, count: counts[i], offset });
        offset = counts[i]
            .checked_mul(ty.size())
            .and_then(|s| s.checked_add(offset))
            .ok_or_else(|| Error::header(src, line, "record size overflows"))?;
    }
    for axis in ["x", "y", "z"] {
        match fields.iter().find(|f| f.name == axis) {
            None => return Err(Error::unsupported(src, format!("no `{axis}` field (FIELDS must include x y z)"))),
            Some(f) if f.count != 1 => {
                return Err(Error::header(src, line, format!("field `{axis}` must have COUNT 1")));
            }
            Some(_) => {}
        }
    }
    Ok(Header { fields, width, height, points, viewpoint, encoding, data_line: line, data_offset })
}

/// Where each declared field goes while decoding.
enum Sink {
    Axis(usize),
    Field(usize),
    Skip,
}

struct Decoder {
    points: Vec<Point>,
    fields: Vec<Field>,
    sinks: Vec<Sink>,
}

impl Decoder {
    /// A decoder reserving room for `capacity` points and, per field, at most `max_values`
    /// values (what the file's bytes can hold: a header's COUNT is not trusted).
    fn new(h: &Header, capacity: usize, max_values: usize) -> Self {
        let mut fields = Vec::new();
        let sinks = h
            .fields
            .iter()
            .map(|f| match f.name.as_str() {
                "x" => Sink::Axis(0),
                "y" => Sink::Axis(1),
                "z" => Sink::Axis(2),
                "_" => Sink::Skip,
                name => {
                    fields.push(Field {
                        name: name.to_owned(),
                        count: f.count,
                        data: FieldData::with_capacity(f.ty, capacity.saturating_mul(f.count).min(max_values)),
                    });
                    Sink::Field(fields.len() - 1)
                }
            })
            .collect();
        Decoder { points: Vec::with_capacity(capacity), fields, sinks }
    }

    fn finish(self, h: &Header) -> Result<PointCloud> {
        PointCloud::from_parts(self.points, self.fields, (h.width, h.height), h.viewpoint)
    }
}

/// Reads a PCD file held in memory; `src` names it in errors.
pub fn read_pcd(bytes: &[u8], src: &str) -> Result<PointCloud> {
    let h = parse_header(bytes, src)?;
    let data = &bytes[h.data_offset..];
    match h.encoding {
        PcdEncoding::Ascii => read_ascii(&h, data, src),
        PcdEncoding::Binary => {
            let rs = h.record_size();
            let need = h.points.checked_mul(rs);
            if need.is_none_or(|n| n > data.len()) {
                return Err(Error::data(
                    src,
                    h.data_offset + data.len(),
                    format!(
                        "truncated: {} points of {rs} bytes need {} bytes after the header, the file has {}",
                        h.points,
                        need.map_or("too many".into(), |n| n.to_string()),
                        data.len()
                    ),
                ));
            }
            let mut dec = Decoder::new(&h, h.points, data.len());
            for rec in data.chunks_exact(rs.max(1)).take(h.points) {
                decode_record(&h, &mut dec, |f, c| &rec[f.offset + c * f.ty.size()..]);
            }
            dec.finish(&h)
        }
        PcdEncoding::BinaryCompressed => read_compressed(&h, data, src),
    }
}

/// Decodes one point, reading value `c` of field `f` from `at(f, c)`.
fn decode_record<'a>(h: &Header, dec: &mut Decoder, at: impl Fn(&DeclaredField, usize) -> &'a [u8]) {
    let mut p = [0f32; 3];
    for (f, sink) in h.fields.iter().zip(&dec.sinks) {
        match *sink {
            Sink::Axis(a) => p[a] = read_f64(f.ty, at(f, 0), Endian::Little) as f32,
            Sink::Field(i) => {
                for c in 0..f.count {
                    dec.fields[i].data.push_bytes(at(f, c), Endian::Little);
                }
            }
            Sink::Skip => {}
        }
    }
    dec.points.push(p);
}

fn read_compressed(h: &Header, data: &[u8], src: &str) -> Result<PointCloud> {
    let off = h.data_offset;
    if data.len() < 8 {
        return Err(Error::data(src, off, "truncated: binary_compressed needs an 8-byte size header"));
    }
    let comp = u32::from_le_bytes([data[0], data[1], data[2], data[3]]) as usize;
    let raw = u32::from_le_bytes([data[4], data[5], data[6], data[7]]) as usize;
    let expected = h.points.checked_mul(h.record_size());
    if expected != Some(raw) {
        return Err(Error::data(
            src,
            off + 4,
            format!("uncompressed size {raw} does not match {} points of {} bytes", h.points, h.record_size()),
        ));
    }
    let block = data.get(8..8 + comp).ok_or_else(|| {
        Error::data(src, off, format!("LZF block declares {comp} bytes, only {} follow", data.len() - 8))
    })?;
    if raw > comp.saturating_mul(lzf::MAX_EXPANSION) {
        return Err(Error::data(
            src,
            off + 4,
            format!("uncompressed size {raw} is more than {comp} LZF bytes can hold"),
        ));
    }
    let soa =
        lzf::decompress(block, raw).map_err(|e| Error::data(src, off + 8 + e.at, format!("LZF: {}", e.message)))?;
    let n = h.points;
    let mut dec = Decoder::new(h, n, soa.len());
    for p in 0..n {
        decode_record(h, &mut dec, |f, c| &soa[n * f.offset + (p * f.count + c) * f.ty.size()..]);
    }
    dec.finish(h)
}

fn read_ascii(h: &Header, data: &[u8], src: &str) -> Result<PointCloud> {
    let text = std::str::from_utf8(data)
        .map_err(|e| Error::data(src, h.data_offset + e.valid_up_to(), "ascii data is not text"))?;
    // Each value takes at least two bytes ("0 "): never reserve more than the file holds.
    let mut dec = Decoder::new(h, h.points.min(data.len() / 2), data.len() / 2);
    let per_point: usize = h.fields.iter().map(|f| f.count).sum();
    let mut line_no = h.data_line;
    let mut lines = text.lines();
    while dec.points.len() < h.points {
        line_no += 1;
        let Some(line) = lines.next() else {
            return Err(Error::data(
                src,
                h.data_offset + data.len(),
                format!("truncated: POINTS {} but the data has {} lines", h.points, dec.points.len()),
            ));
        };
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let toks: Vec<&str> = line.split_ascii_whitespace().collect();
        if toks.len() != per_point {
            return Err(Error::header(
                src,
                line_no,
                format!("data line has {} values, expected {per_point}", toks.len()),
            ));
        }
        let mut p = [0f32; 3];
        let mut t = toks.iter();
        for (f, sink) in h.fields.iter().zip(&dec.sinks) {
            for _ in 0..f.count {
                let tok = t.next().copied().unwrap_or_default();
                let bad = || Error::header(src, line_no, format!("field `{}`: `{tok}` is not a {:?}", f.name, f.ty));
                match *sink {
                    Sink::Axis(a) => p[a] = parse_as_f64(f.ty, tok).ok_or_else(bad)? as f32,
                    Sink::Field(i) => dec.fields[i].data.push_str(tok).ok_or_else(bad)?,
                    Sink::Skip => {}
                }
            }
        }
        dec.points.push(p);
    }
    dec.finish(h)
}

/// Encodes `cloud` as a PCD file; `dst` names it in errors.
///
/// Fails only for `binary_compressed` data over 4 GiB (the format's sizes are 32-bit).
pub fn write_pcd(cloud: &PointCloud, encoding: PcdEncoding, dst: &str) -> Result<Vec<u8>> {
    let n = cloud.len();
    let (width, height) = cloud.shape().unwrap_or((n, 1));
    let vp = cloud.viewpoint();
    let mut names = vec!["x".to_owned(), "y".into(), "z".into()];
    let mut sizes = vec!["4".to_owned(); 3];
    let mut types = vec!["F".to_owned(); 3];
    let mut counts = vec!["1".to_owned(); 3];
    for f in cloud.fields() {
        let ty = f.data.scalar_type();
        names.push(f.name.clone());
        sizes.push(ty.size().to_string());
        types.push(pcl_letter(ty).to_string());
        counts.push(f.count.to_string());
    }
    let kind = match encoding {
        PcdEncoding::Ascii => "ascii",
        PcdEncoding::Binary => "binary",
        PcdEncoding::BinaryCompressed => "binary_compressed",
    };
    let [tx, ty, tz] = vp.translation;
    let [qw, qx, qy, qz] = vp.rotation_wxyz;
    let mut out = format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {}\nSIZE {}\nTYPE {}\nCOUNT {}\n\
         WIDTH {width}\nHEIGHT {height}\nVIEWPOINT {tx} {ty} {tz} {qw} {qx} {qy} {qz}\nPOINTS {n}\nDATA {kind}\n",
        names.join(" "),
        sizes.join(" "),
        types.join(" "),
        counts.join(" "),
    )
    .into_bytes();
    match encoding {
        PcdEncoding::Ascii => {
            for (i, p) in cloud.points().iter().enumerate() {
                let coords = format!("{} {} {}", p[0], p[1], p[2]);
                out.extend_from_slice(coords.as_bytes());
                for f in cloud.fields() {
                    for c in 0..f.count {
                        out.push(b' ');
                        f.data.write_text(i * f.count + c, &mut out);
                    }
                }
                out.push(b'\n');
            }
        }
        PcdEncoding::Binary => {
            for (i, p) in cloud.points().iter().enumerate() {
                p.iter().for_each(|c| out.extend_from_slice(&c.to_le_bytes()));
                for f in cloud.fields() {
                    for c in 0..f.count {
                        f.data.write_bytes(i * f.count + c, &mut out, Endian::Little);
                    }
                }
            }
        }
        PcdEncoding::BinaryCompressed => {
            let mut soa = Vec::new();
            for a in 0..3 {
                cloud.points().iter().for_each(|p| soa.extend_from_slice(&p[a].to_le_bytes()));
            }
            for f in cloud.fields() {
                (0..f.data.len()).for_each(|i| f.data.write_bytes(i, &mut soa, Endian::Little));
            }
            let packed = lzf::compress(&soa);
            let (Ok(comp), Ok(raw)) = (u32::try_from(packed.len()), u32::try_from(soa.len())) else {
                return Err(Error::unsupported(dst, "binary_compressed data over 4 GiB"));
            };
            out.extend_from_slice(&comp.to_le_bytes());
            out.extend_from_slice(&raw.to_le_bytes());
            out.extend_from_slice(&packed);
        }
    }
    Ok(out)
}
