//! Scalar values to and from bytes and text: the part PCD and PLY share.

use crate::cloud::{FieldData, ScalarType, map_values, with_values};
use std::io::Write;

/// Byte order of binary data.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Endian {
    Little,
    Big,
}

macro_rules! from_bytes {
    ($t:ty, $b:expr, $e:expr) => {{
        let arr: [u8; std::mem::size_of::<$t>()] =
            $b[..std::mem::size_of::<$t>()].try_into().expect("caller checked length");
        match $e {
            Endian::Little => <$t>::from_le_bytes(arr),
            Endian::Big => <$t>::from_be_bytes(arr),
        }
    }};
}

/// Reads one value of type `ty` from the start of `b` (at least `ty.size()` bytes) as `f64`.
pub(crate) fn read_f64(ty: ScalarType, b: &[u8], e: Endian) -> f64 {
    match ty {
        ScalarType::I8 => b[0] as i8 as f64,
        ScalarType::U8 => b[0] as f64,
        ScalarType::I16 => from_bytes!(i16, b, e) as f64,
        ScalarType::U16 => from_bytes!(u16, b, e) as f64,
        ScalarType::I32 => from_bytes!(i32, b, e) as f64,
        ScalarType::U32 => from_bytes!(u32, b, e) as f64,
        ScalarType::I64 => from_bytes!(i64, b, e) as f64,
        ScalarType::U64 => from_bytes!(u64, b, e) as f64,
        ScalarType::F32 => from_bytes!(f32, b, e) as f64,
        ScalarType::F64 => from_bytes!(f64, b, e),
    }
}

/// Parses a float, accepting `nan`, `-nan`, `inf` in any case (PCL writes `nan`).
fn parse_float<T: std::str::FromStr + From<f32>>(s: &str) -> Option<T> {
    s.parse().ok().or_else(|| {
        let bare = s.trim_start_matches(['-', '+']);
        bare.eq_ignore_ascii_case("nan").then(|| T::from(f32::NAN))
    })
}

impl FieldData {
    /// Appends one value read from the start of `b` (at least `scalar_type().size()` bytes).
    pub(crate) fn push_bytes(&mut self, b: &[u8], e: Endian) {
        match self {
            FieldData::I8(v) => v.push(b[0] as i8),
            FieldData::U8(v) => v.push(b[0]),
            FieldData::I16(v) => v.push(from_bytes!(i16, b, e)),
            FieldData::U16(v) => v.push(from_bytes!(u16, b, e)),
            FieldData::I32(v) => v.push(from_bytes!(i32, b, e)),
            FieldData::U32(v) => v.push(from_bytes!(u32, b, e)),
            FieldData::I64(v) => v.push(from_bytes!(i64, b, e)),
            FieldData::U64(v) => v.push(from_bytes!(u64, b, e)),
            FieldData::F32(v) => v.push(from_bytes!(f32, b, e)),
            FieldData::F64(v) => v.push(from_bytes!(f64, b, e)),
        }
    }

    /// Appends one value parsed from text; `None` when `s` is not a value of this type.
    pub(crate) fn push_str(&mut self, s: &str) -> Option<()> {
        match self {
            FieldData::I8(v) => v.push(s.parse().ok()?),
            FieldData::U8(v) => v.push(s.parse().ok()?),
            FieldData::I16(v) => v.push(s.parse().ok()?),
            FieldData::U16(v) => v.push(s.parse().ok()?),
            FieldData::I32(v) => v.push(s.parse().ok()?),
            FieldData::U32(v) => v.push(s.parse().ok()?),
            FieldData::I64(v) => v.push(s.parse().ok()?),
            FieldData::U64(v) => v.push(s.parse().ok()?),
            FieldData::F32(v) => v.push(parse_float(s)?),
            FieldData::F64(v) => v.push(parse_float(s)?),
        }
        Some(())
    }

    /// Writes value `i` in binary.
    pub(crate) fn write_bytes(&self, i: usize, out: &mut Vec<u8>, e: Endian) {
        with_values!(self, v => match e {
            Endian::Little => out.extend_from_slice(&v[i].to_le_bytes()),
            Endian::Big => out.extend_from_slice(&v[i].to_be_bytes()),
        })
    }

    /// Writes value `i` as text (floats in the shortest form that reads back exactly).
    pub(crate) fn write_text(&self, i: usize, out: &mut Vec<u8>) {
        // Writing into a Vec cannot fail.
        let _ = with_values!(self, v => write!(out, "{}", v[i]));
    }

    /// An empty vector of the same type with room for `capacity` values.
    pub(crate) fn empty_like(&self, capacity: usize) -> FieldData {
        map_values!(self, _v => Vec::with_capacity(capacity))
    }
}

/// Parses one coordinate written as a value of type `ty` (ints are exact, floats may be
/// `nan`).
pub(crate) fn parse_as_f64(ty: ScalarType, s: &str) -> Option<f64> {
    let mut tmp = FieldData::with_capacity(ty, 1);
    tmp.push_str(s)?;
    tmp.get_f64(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_round_trip_every_type() {
        for ty in [
            ScalarType::I8,
            ScalarType::U8,
            ScalarType::I16,
            ScalarType::U16,
            ScalarType::I32,
            ScalarType::U32,
            ScalarType::I64,
            ScalarType::U64,
            ScalarType::F32,
            ScalarType::F64,
        ] {
            for e in [Endian::Little, Endian::Big] {
                let mut d = FieldData::with_capacity(ty, 2);
                d.push_str("7").unwrap();
                d.push_str("100").unwrap();
                let mut buf = Vec::new();
                d.write_bytes(1, &mut buf, e);
                assert_eq!(buf.len(), ty.size());
                assert_eq!(read_f64(ty, &buf, e), 100.0);
                let mut back = d.empty_like(1);
                back.push_bytes(&buf, e);
                assert_eq!(back.get_f64(0), Some(100.0));
            }
        }
    }

    #[test]
    fn text_accepts_pcl_nans_and_rejects_garbage() {
        assert!(parse_as_f64(ScalarType::F32, "nan").unwrap().is_nan());
        assert!(parse_as_f64(ScalarType::F32, "-nan").unwrap().is_nan());
        assert!(parse_as_f64(ScalarType::F64, "NaN").unwrap().is_nan());
        assert_eq!(parse_as_f64(ScalarType::U8, "300"), None);
        assert_eq!(parse_as_f64(ScalarType::F32, "1.5x"), None);
        assert_eq!(parse_as_f64(ScalarType::I16, "-12"), Some(-12.0));
    }
}
