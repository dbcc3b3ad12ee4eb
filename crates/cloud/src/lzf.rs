//! LZF (liblzf) compression, as PCD `DATA binary_compressed` uses it.
//!
//! The stream is a sequence of chunks. A control byte `c < 32` starts a literal run of
//! `c + 1` bytes; otherwise `len = c >> 5` (7 means one more length byte follows) and
//! a back-reference copies `len + 2` bytes from `((c & 31) << 8 | next) + 1` bytes back.

/// Longest literal run one control byte can announce.
const MAX_LITERAL: usize = 32;
/// Longest back-reference: `(7 + 255) + 2` bytes.
const MAX_MATCH: usize = 264;
/// Farthest back-reference: 13 bits of offset.
const MAX_OFFSET: usize = 1 << 13;
/// Hash-table size (log2) for match finding.
const HASH_LOG: u32 = 14;

/// The most an LZF stream can expand: a 3-byte back-reference yields 264 bytes. Readers
/// use it to refuse a declared size that the compressed bytes cannot hold.
pub const MAX_EXPANSION: usize = 88;

/// Why a stream failed to decompress; `at` is the offset in the compressed input.
#[derive(Debug, PartialEq, Eq)]
pub struct LzfError {
    /// Offset in the compressed input.
    pub at: usize,
    /// What was wrong.
    pub message: &'static str,
}

/// Decompresses `input` into exactly `expected_len` bytes.
pub fn decompress(input: &[u8], expected_len: usize) -> Result<Vec<u8>, LzfError> {
    let mut out = Vec::with_capacity(expected_len);
    let mut ip = 0;
    while ip < input.len() {
        let ctrl = input[ip] as usize;
        ip += 1;
        if ctrl < 32 {
            let run = ctrl + 1;
            let lit =
                input.get(ip..ip + run).ok_or(LzfError { at: ip, message: "literal run past the end of the input" })?;
            if out.len() + run > expected_len {
                return Err(LzfError { at: ip, message: "output longer than declared" });
            }
            out.extend_from_slice(lit);
            ip += run;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                len +=
                    *input.get(ip).ok_or(LzfError { at: ip, message: "back-reference length past the end" })? as usize;
                ip += 1;
            }
            let low =
                *input.get(ip).ok_or(LzfError { at: ip, message: "back-reference offset past the end" })? as usize;
            ip += 1;
            let back = ((ctrl & 0x1f) << 8) + low + 1;
            let len = len + 2;
            if back > out.len() {
                return Err(LzfError { at: ip, message: "back-reference before the start" });
            }
            if out.len() + len > expected_len {
                return Err(LzfError { at: ip, message: "output longer than declared" });
            }
            let start = out.len() - back;
            // Overlapping copies repeat the last `back` bytes, so copy byte by byte.
            for k in 0..len {
                let b = out[start + k];
                out.push(b);
            }
        }
    }
    if out.len() != expected_len {
        return Err(LzfError { at: input.len(), message: "output shorter than declared" });
    }
    Ok(out)
}

fn hash(b: &[u8]) -> usize {
    let v = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
    (v.wrapping_mul(2_654_435_761) >> (32 - HASH_LOG)) as usize
}

fn flush_literals(out: &mut Vec<u8>, lit: &[u8]) {
    for chunk in lit.chunks(MAX_LITERAL) {
        out.push((chunk.len() - 1) as u8);
        out.extend_from_slice(chunk);
    }
}

/// Compresses `input` (greedy matching with a hash table of 3-byte prefixes).
pub fn compress(input: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(input.len() / 2 + 16);
    let mut table = vec![usize::MAX; 1 << HASH_LOG];
    let mut lit_start = 0;
    let mut ip = 0;
    while ip + 2 < input.len() {
        let h = hash(&input[ip..]);
        let cand = table[h];
        table[h] = ip;
        if cand != usize::MAX && ip - cand <= MAX_OFFSET && input[cand..cand + 3] == input[ip..ip + 3] {
            let max = MAX_MATCH.min(input.len() - ip);
            let mut len = 3;
            while len < max && input[cand + len] == input[ip + len] {
                len += 1;
            }
            flush_literals(&mut out, &input[lit_start..ip]);
            let off = ip - cand - 1;
            let l = len - 2;
            if l < 7 {
                out.push(((l << 5) | (off >> 8)) as u8);
            } else {
                out.push(((7 << 5) | (off >> 8)) as u8);
                out.push((l - 7) as u8);
            }
            out.push((off & 0xff) as u8);
            ip += len;
            lit_start = ip;
        } else {
            ip += 1;
        }
    }
    flush_literals(&mut out, &input[lit_start..]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn known_stream_decodes() {
        // "abcabcabcabc": literal "abc", then a back-reference of 9 bytes, 3 back.
        let stream = [2, b'a', b'b', b'c', (7 << 5), 0, 2];
        assert_eq!(decompress(&stream, 12).unwrap(), b"abcabcabcabc");
    }

    #[test]
    fn lies_are_errors() {
        let stream = [2, b'a', b'b', b'c', (7 << 5), 0, 2];
        assert!(decompress(&stream, 11).is_err());
        assert!(decompress(&stream, 13).is_err());
        assert!(decompress(&[5, b'a'], 6).is_err());
        assert!(decompress(&[0x20, 10], 3).is_err());
    }

    #[test]
    fn compresses_repetitive_data() {
        let data: Vec<u8> = (0..10_000u32).flat_map(|i| ((i % 50) as f32).to_le_bytes()).collect();
        let c = compress(&data);
        assert!(c.len() < data.len() / 4, "{} of {}", c.len(), data.len());
        assert_eq!(decompress(&c, data.len()).unwrap(), data);
    }

    proptest! {
        #[test]
        fn round_trip(data in proptest::collection::vec(0u8..8, 0..5000)) {
            let c = compress(&data);
            prop_assert_eq!(decompress(&c, data.len()).unwrap(), data);
        }

        #[test]
        fn garbage_never_panics(data in proptest::collection::vec(any::<u8>(), 0..300), n in 0usize..2000) {
            let _ = decompress(&data, n);
        }
    }
}
