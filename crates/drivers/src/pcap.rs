//! UDP payloads from capture files: classic pcap (either byte order, µs or ns stamps) and
//! pcapng (section header, interface description and enhanced packet blocks), over
//! Ethernet (with VLAN tags), Linux cooked (SLL) or raw IPv4 links; IP-fragmented datagrams
//! (a lidar packet over a 1500-byte MTU) are reassembled.

use crate::error::{Error, PacketError, Result};
use std::borrow::Cow;
use std::collections::HashMap;

/// One UDP datagram from a capture.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Datagram<'a> {
    /// Capture time (ns since the epoch, as recorded; of the last fragment when the
    /// datagram was IP-fragmented).
    pub time_ns: u64,
    /// UDP destination port.
    pub dst_port: u16,
    /// UDP payload (borrowed from the capture, owned when reassembled from fragments).
    pub payload: Cow<'a, [u8]>,
}

/// An IPv4 packet carrying UDP (protocol 17).
struct Ipv4<'a> {
    /// Source, destination and identification: what the fragments of one datagram share.
    key: (u32, u32, u16),
    /// Byte offset of this fragment in the datagram's payload.
    offset: usize,
    /// More fragments follow.
    more: bool,
    /// The packet's payload (a UDP datagram, or a piece of one).
    data: &'a [u8],
}

/// A frame's link-layer payload as an IPv4 packet carrying UDP, if it is one.
fn ipv4(link: u32, frame: &[u8]) -> Option<Ipv4<'_>> {
    let ip = match link {
        1 => {
            let mut at = 12;
            let mut ether = u16::from_be_bytes([*frame.get(at)?, *frame.get(at + 1)?]);
            while ether == 0x8100 || ether == 0x88A8 {
                at += 4;
                ether = u16::from_be_bytes([*frame.get(at)?, *frame.get(at + 1)?]);
            }
            if ether != 0x0800 {
                return None;
            }
            frame.get(at + 2..)?
        }
        113 => {
            if u16::from_be_bytes([*frame.get(14)?, *frame.get(15)?]) != 0x0800 {
                return None;
            }
            frame.get(16..)?
        }
        101 | 228 => frame,
        _ => return None,
    };
    if ip.first()? >> 4 != 4 || *ip.get(9)? != 17 {
        return None;
    }
    let ihl = ((ip[0] & 0x0F) as usize) * 4;
    let total = u16::from_be_bytes([*ip.get(2)?, *ip.get(3)?]) as usize;
    let word = |at: usize| -> Option<u32> { Some(u32::from_be_bytes(ip.get(at..at + 4)?.try_into().ok()?)) };
    let id = u16::from_be_bytes([*ip.get(4)?, *ip.get(5)?]);
    let flags = u16::from_be_bytes([*ip.get(6)?, *ip.get(7)?]);
    Some(Ipv4 {
        key: (word(12)?, word(16)?, id),
        offset: (flags & 0x1FFF) as usize * 8,
        more: flags & 0x2000 != 0,
        data: ip.get(ihl..total.min(ip.len()))?,
    })
}

/// A UDP datagram's destination port and payload range.
fn udp(d: &[u8]) -> Option<(u16, std::ops::Range<usize>)> {
    let dst = u16::from_be_bytes([*d.get(2)?, *d.get(3)?]);
    let len = u16::from_be_bytes([*d.get(4)?, *d.get(5)?]) as usize;
    (len >= 8 && d.len() >= 8).then(|| (dst, 8..len.min(d.len())))
}

/// Most fragmented datagrams waiting for their other pieces; beyond, the oldest is dropped.
const MAX_PENDING: usize = 64;

/// Fragments of one IP datagram seen so far.
#[derive(Default)]
struct Pending {
    /// (offset, bytes), in arrival order.
    pieces: Vec<(usize, Vec<u8>)>,
    /// Payload length, known once the last fragment arrived.
    total: Option<usize>,
    /// Arrival number of its first fragment (for dropping the oldest).
    since: usize,
    /// Pieces overlapped or disagreed: dropped when complete.
    bad: bool,
}

/// IPv4 reassembly (RFC 791) of the fragmented datagrams in a capture: pieces in any
/// order; overlapping pieces (RFC 5722), datagrams never completed, or pushed out by
/// [`MAX_PENDING`] newer ones count as [`PacketError::Fragmented`].
#[derive(Default)]
struct Reassembly {
    pending: HashMap<(u32, u32, u16), Pending>,
    arrivals: usize,
}

impl Reassembly {
    /// Adds a fragment; the whole datagram's payload when this one completes it.
    fn push(&mut self, f: &Ipv4, errors: &mut Vec<PacketError>) -> Option<Vec<u8>> {
        self.arrivals += 1;
        if !self.pending.contains_key(&f.key) && self.pending.len() >= MAX_PENDING {
            let oldest = self.pending.iter().min_by_key(|(_, p)| p.since).map(|(k, _)| *k);
            if let Some(k) = oldest {
                self.pending.remove(&k);
                errors.push(PacketError::Fragmented);
            }
        }
        let since = self.arrivals;
        let p = self.pending.entry(f.key).or_insert_with(|| Pending { since, ..Pending::default() });
        let (lo, hi) = (f.offset, f.offset + f.data.len());
        if p.pieces.iter().any(|(o, d)| lo < o + d.len() && *o < hi) {
            p.bad = true;
        }
        if !f.more {
            p.bad |= p.total.is_some_and(|t| t != hi);
            p.total = Some(hi);
        }
        p.pieces.push((f.offset, f.data.to_vec()));
        let total = p.total?;
        if p.pieces.iter().map(|(_, d)| d.len()).sum::<usize>() < total {
            return None;
        }
        let p = self.pending.remove(&f.key)?;
        if p.bad || p.pieces.iter().any(|(o, d)| o + d.len() > total) {
            errors.push(PacketError::Fragmented);
            return None;
        }
        let mut whole = vec![0u8; total];
        for (o, d) in &p.pieces {
            whole[*o..o + d.len()].copy_from_slice(d);
        }
        Some(whole)
    }
}

/// Every UDP datagram in a capture held in memory, with the frames that were not
/// (counted in the second value as dropped packet errors).
pub fn datagrams<'a>(bytes: &'a [u8], src: &str) -> Result<(Vec<Datagram<'a>>, Vec<PacketError>)> {
    let bad =
        |offset: usize, message: &str| Error::Capture { file: src.to_owned(), offset, message: message.to_owned() };
    let magic = bytes.get(..4).ok_or_else(|| bad(0, "shorter than a capture header"))?;
    let (mut out, mut errors) = (Vec::new(), Vec::new());
    let mut fragments = Reassembly::default();
    let mut push = |link: u32, time_ns: u64, frame: &'a [u8]| {
        let Some(ip) = ipv4(link, frame) else { return };
        if ip.offset == 0 && !ip.more {
            if let Some((dst_port, r)) = udp(ip.data) {
                out.push(Datagram { time_ns, dst_port, payload: Cow::Borrowed(&ip.data[r]) });
            }
        } else if let Some(mut whole) = fragments.push(&ip, &mut errors)
            && let Some((dst_port, r)) = udp(&whole)
        {
            // The payload in place: no second copy of the datagram.
            whole.truncate(r.end);
            whole.drain(..r.start);
            out.push(Datagram { time_ns, dst_port, payload: Cow::Owned(whole) });
        }
    };
    let rd32 = |b: &[u8], at: usize, be: bool| -> Option<u32> {
        let a: [u8; 4] = b.get(at..at + 4)?.try_into().ok()?;
        Some(if be { u32::from_be_bytes(a) } else { u32::from_le_bytes(a) })
    };
    match magic {
        [0xD4, 0xC3, 0xB2, 0xA1] | [0xA1, 0xB2, 0xC3, 0xD4] | [0x4D, 0x3C, 0xB2, 0xA1] | [0xA1, 0xB2, 0x3C, 0x4D] => {
            let be = magic[0] == 0xA1;
            let nanos = magic == [0x4D, 0x3C, 0xB2, 0xA1] || magic == [0xA1, 0xB2, 0x3C, 0x4D];
            let link = rd32(bytes, 20, be).ok_or_else(|| bad(20, "pcap header cut short"))? & 0xFFFF;
            let mut at = 24;
            while at < bytes.len() {
                let (Some(s), Some(frac), Some(incl)) =
                    (rd32(bytes, at, be), rd32(bytes, at + 4, be), rd32(bytes, at + 8, be))
                else {
                    return Err(bad(at, "record header cut short"));
                };
                let body = at + 16;
                let frame = bytes.get(body..body + incl as usize).ok_or_else(|| bad(at, "record data cut short"))?;
                let ns = s as u64 * 1_000_000_000 + if nanos { frac as u64 } else { frac as u64 * 1000 };
                push(link, ns, frame);
                at = body + incl as usize;
            }
        }
        [0x0A, 0x0D, 0x0D, 0x0A] => {
            let mut at = 0;
            let mut be = false;
            // Each interface's link type and timestamp resolution.
            let mut links: Vec<(u32, TsResolution)> = Vec::new();
            while at + 12 <= bytes.len() {
                let ty = rd32(bytes, at, be).unwrap_or(0);
                if ty == 0x0A0D_0D0A {
                    be = bytes.get(at + 8..at + 12) == Some(&[0x1A, 0x2B, 0x3C, 0x4D]);
                    links.clear();
                }
                let len = rd32(bytes, at + 4, be).ok_or_else(|| bad(at, "block header cut short"))? as usize;
                if len < 12 || at + len > bytes.len() {
                    return Err(bad(at, "block length outside the file"));
                }
                let block = &bytes[at..at + len];
                match ty {
                    1 if len >= 20 => {
                        let b = [block[8], block[9]];
                        let link = if be { u16::from_be_bytes(b) } else { u16::from_le_bytes(b) } as u32;
                        links.push((link, ts_resolution(&block[16..len - 4], be)));
                    }
                    6 if len >= 28 => {
                        let iface = rd32(block, 8, be).unwrap_or(0) as usize;
                        let hi = rd32(block, 12, be).unwrap_or(0) as u64;
                        let lo = rd32(block, 16, be).unwrap_or(0) as u64;
                        let cap = rd32(block, 20, be).unwrap_or(0) as usize;
                        let frame = block.get(28..28 + cap).ok_or_else(|| bad(at, "packet block data cut short"))?;
                        let (link, res) = links.get(iface).copied().unwrap_or((1, TsResolution::Decimal(6)));
                        push(link, res.to_ns((hi << 32) | lo), frame);
                    }
                    _ => {}
                }
                at += len;
            }
        }
        _ => return Err(bad(0, "not a pcap or pcapng file")),
    }
    // Datagrams still missing pieces at the end of the capture.
    errors.extend(fragments.pending.drain().map(|_| PacketError::Fragmented));
    Ok((out, errors))
}

/// A pcapng interface's timestamp unit (`if_tsresol`): 10^-n or 2^-n seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
enum TsResolution {
    Decimal(u8),
    Binary(u8),
}

impl TsResolution {
    /// `ts` units in nanoseconds (saturating at `u64::MAX`, rounding down).
    fn to_ns(self, ts: u64) -> u64 {
        let ns = match self {
            TsResolution::Decimal(n) if n <= 9 => (ts as u128).saturating_mul(10u128.pow(9 - n as u32)),
            TsResolution::Decimal(n) => 10u128.checked_pow(n as u32 - 9).map_or(0, |d| ts as u128 / d),
            TsResolution::Binary(n) => ((ts as u128) * 1_000_000_000).checked_shr(n as u32).unwrap_or(0),
        };
        u64::try_from(ns).unwrap_or(u64::MAX)
    }
}

/// The `if_tsresol` option (code 9) among an interface block's options (microseconds,
/// the format's default, when absent).
fn ts_resolution(mut options: &[u8], be: bool) -> TsResolution {
    let rd16 = |b: &[u8]| if be { u16::from_be_bytes([b[0], b[1]]) } else { u16::from_le_bytes([b[0], b[1]]) };
    while options.len() >= 4 {
        let (code, len) = (rd16(&options[0..2]), rd16(&options[2..4]) as usize);
        if code == 0 {
            break;
        }
        if code == 9 && len == 1 && options.len() > 4 {
            let v = options[4];
            return if v & 0x80 == 0 { TsResolution::Decimal(v) } else { TsResolution::Binary(v & 0x7F) };
        }
        let next = 4 + len.div_ceil(4) * 4;
        options = options.get(next..).unwrap_or(&[]);
    }
    TsResolution::Decimal(6)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pcapng of one raw-IPv4 interface with `if_tsresol` = `tsresol` (none if `None`)
    /// and one UDP datagram to port 7502 stamped `ts` units.
    fn pcapng(tsresol: Option<u8>, ts: u64) -> Vec<u8> {
        let block = |ty: u32, body: &[u8]| {
            let len = (12 + body.len().div_ceil(4) * 4) as u32;
            let mut b = ty.to_le_bytes().to_vec();
            b.extend_from_slice(&len.to_le_bytes());
            b.extend_from_slice(body);
            b.resize(len as usize - 4, 0);
            b.extend_from_slice(&len.to_le_bytes());
            b
        };
        let mut shb = 0x1A2B_3C4Du32.to_le_bytes().to_vec();
        shb.extend_from_slice(&[1, 0, 0, 0]);
        shb.extend_from_slice(&u64::MAX.to_le_bytes());
        let mut idb = vec![101, 0, 0, 0, 0xFF, 0xFF, 0, 0];
        if let Some(r) = tsresol {
            idb.extend_from_slice(&[9, 0, 1, 0, r, 0, 0, 0]);
        }
        idb.extend_from_slice(&[0, 0, 0, 0]);
        let udp = udp_bytes(12);
        let mut ip = vec![0x45, 0];
        ip.extend_from_slice(&((udp.len() + 20) as u16).to_be_bytes());
        ip.extend_from_slice(&[0, 1, 0, 0, 64, 17, 0, 0, 10, 0, 0, 1, 10, 0, 0, 2]);
        ip.extend_from_slice(&udp);
        let mut epb = 0u32.to_le_bytes().to_vec();
        epb.extend_from_slice(&((ts >> 32) as u32).to_le_bytes());
        epb.extend_from_slice(&(ts as u32).to_le_bytes());
        epb.extend_from_slice(&(ip.len() as u32).to_le_bytes());
        epb.extend_from_slice(&(ip.len() as u32).to_le_bytes());
        epb.extend_from_slice(&ip);
        [block(0x0A0D_0D0A, &shb), block(1, &idb), block(6, &epb)].concat()
    }

    /// Issue 17.3: pcapng timestamps were read as microseconds whatever `if_tsresol` said
    /// (an overflow in debug builds for a nanosecond capture of today).
    #[test]
    fn pcapng_timestamps_honour_if_tsresol() {
        let now_ns = 1_765_800_000_123_456_789u64;
        for (res, ts, want) in [
            (None, now_ns / 1000, now_ns / 1000 * 1000),
            (Some(6), now_ns / 1000, now_ns / 1000 * 1000),
            (Some(9), now_ns, now_ns),
            (Some(3), now_ns / 1_000_000, now_ns / 1_000_000 * 1_000_000),
            (Some(12), 5_000_123_456_789_000, 5_000_123_456_789),
            (Some(0x80 | 20), 3 << 20, 3_000_000_000),
            (Some(0x80 | 30), 1 << 29, 500_000_000),
        ] {
            let capture = pcapng(res, ts);
            let (g, e) = datagrams(&capture, "t.pcapng").unwrap();
            assert!(e.is_empty(), "{res:?}: {e:?}");
            assert_eq!(g.len(), 1, "{res:?}");
            assert_eq!(g[0].time_ns, want, "if_tsresol {res:?}");
            assert_eq!(g[0].dst_port, 7502);
        }
        // Absurd resolutions saturate or vanish instead of overflowing.
        assert_eq!(TsResolution::Decimal(0).to_ns(u64::MAX), u64::MAX);
        assert_eq!(TsResolution::Decimal(127).to_ns(u64::MAX), 0);
        assert_eq!(TsResolution::Binary(127).to_ns(u64::MAX), 0);
    }

    /// A raw-IPv4 pcap of fragments `(id, byte offset, more, data)`.
    fn capture(pieces: &[(u16, usize, bool, &[u8])]) -> Vec<u8> {
        let mut out = Vec::new();
        for v in [0xA1B2C3D4u32, 0x0004_0002, 0, 0, 65535, 101] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for &(id, offset, more, data) in pieces {
            let mut ip = vec![0x45, 0];
            ip.extend_from_slice(&((data.len() + 20) as u16).to_be_bytes());
            ip.extend_from_slice(&id.to_be_bytes());
            ip.extend_from_slice(&((if more { 0x2000u16 } else { 0 }) | (offset / 8) as u16).to_be_bytes());
            ip.extend_from_slice(&[64, 17, 0, 0, 10, 0, 0, 1, 10, 0, 0, 2]);
            ip.extend_from_slice(data);
            for v in [1u32, 0, ip.len() as u32, ip.len() as u32] {
                out.extend_from_slice(&v.to_le_bytes());
            }
            out.extend_from_slice(&ip);
        }
        out
    }

    /// UDP header to port 7502 with `n` payload bytes, then the payload 0, 1, 2, ...
    fn udp_bytes(n: usize) -> Vec<u8> {
        let mut d = vec![0x1D, 0x4E, 0x1D, 0x4E];
        d.extend_from_slice(&((n + 8) as u16).to_be_bytes());
        d.extend_from_slice(&[0, 0]);
        d.extend((0..n).map(|i| i as u8));
        d
    }

    #[test]
    fn fragments_reassemble_in_any_order_and_bad_ones_are_counted() {
        let d = udp_bytes(40);
        // In order, out of order.
        for order in [[0, 1, 2], [2, 0, 1]] {
            let parts = [(7, 0, true, &d[..16]), (7, 16, true, &d[16..32]), (7, 32, false, &d[32..])];
            let c = capture(&order.map(|i| parts[i]));
            let (g, e) = datagrams(&c, "t").unwrap();
            assert!(e.is_empty());
            assert_eq!(g.len(), 1);
            assert_eq!((g[0].dst_port, g[0].payload.as_ref()), (7502, &d[8..]));
        }
        // Overlapping pieces, a missing piece, two different ends: each one error, no datagram.
        for parts in [
            vec![(7, 0, true, &d[..24]), (7, 16, true, &d[16..32]), (7, 32, false, &d[32..])],
            vec![(7, 0, true, &d[..16]), (7, 32, false, &d[32..])],
            vec![(7, 0, true, &d[..16]), (7, 32, false, &d[32..40]), (7, 16, false, &d[16..32])],
        ] {
            let c = capture(&parts);
            let (g, e) = datagrams(&c, "t").unwrap();
            assert!(g.is_empty(), "{parts:?}");
            assert_eq!(e, [PacketError::Fragmented], "{parts:?}");
        }
        // Too many unfinished datagrams at once: the oldest are given up.
        let firsts: Vec<(u16, usize, bool, &[u8])> =
            (0..MAX_PENDING as u16 + 3).map(|id| (id, 0, true, &d[..16])).collect();
        let (_, e) = datagrams(&capture(&firsts), "t").unwrap();
        assert_eq!(e.len(), MAX_PENDING + 3);
    }
}
