//! UDP payloads from capture files: classic pcap (either byte order, µs or ns stamps) and
//! pcapng (section header, interface description and enhanced packet blocks), over
//! Ethernet (with VLAN tags), Linux cooked (SLL) or raw IPv4 links.

use crate::error::{Error, PacketError, Result};

/// One UDP datagram from a capture.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Datagram<'a> {
    /// Capture time (ns since the epoch, as recorded).
    pub time_ns: u64,
    /// UDP destination port.
    pub dst_port: u16,
    /// UDP payload.
    pub payload: &'a [u8],
}

/// A frame's link-layer payload as an IPv4/UDP datagram, if it is one.
fn udp(link: u32, frame: &[u8]) -> Option<Result<(u16, &[u8]), PacketError>> {
    let mut ip = match link {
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
    if ip.first()? >> 4 != 4 {
        return None;
    }
    let ihl = ((ip[0] & 0x0F) as usize) * 4;
    let total = u16::from_be_bytes([*ip.get(2)?, *ip.get(3)?]) as usize;
    if *ip.get(9)? != 17 {
        return None;
    }
    let flags = u16::from_be_bytes([*ip.get(6)?, *ip.get(7)?]);
    if flags & 0x2000 != 0 || flags & 0x1FFF != 0 {
        return Some(Err(PacketError::Fragmented));
    }
    ip = ip.get(..total.min(ip.len()))?;
    let u = ip.get(ihl..)?;
    let dst = u16::from_be_bytes([*u.get(2)?, *u.get(3)?]);
    let len = u16::from_be_bytes([*u.get(4)?, *u.get(5)?]) as usize;
    Some(Ok((dst, u.get(8..len.max(8).min(u.len()))?)))
}

/// Every UDP datagram in a capture held in memory, with the frames that were not
/// (counted in the second value as dropped packet errors).
pub fn datagrams<'a>(bytes: &'a [u8], src: &str) -> Result<(Vec<Datagram<'a>>, Vec<PacketError>)> {
    let bad =
        |offset: usize, message: &str| Error::Capture { file: src.to_owned(), offset, message: message.to_owned() };
    let magic = bytes.get(..4).ok_or_else(|| bad(0, "shorter than a capture header"))?;
    let (mut out, mut errors) = (Vec::new(), Vec::new());
    let mut push = |link: u32, time_ns: u64, frame: &'a [u8]| match udp(link, frame) {
        Some(Ok((dst_port, payload))) => out.push(Datagram { time_ns, dst_port, payload }),
        Some(Err(e)) => errors.push(e),
        None => {}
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
            let mut links: Vec<u32> = Vec::new();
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
                    1 => {
                        let b = [block[8], block[9]];
                        links.push(if be { u16::from_be_bytes(b) } else { u16::from_le_bytes(b) } as u32);
                    }
                    6 if len >= 28 => {
                        let iface = rd32(block, 8, be).unwrap_or(0) as usize;
                        let hi = rd32(block, 12, be).unwrap_or(0) as u64;
                        let lo = rd32(block, 16, be).unwrap_or(0) as u64;
                        let cap = rd32(block, 20, be).unwrap_or(0) as usize;
                        let frame = block.get(28..28 + cap).ok_or_else(|| bad(at, "packet block data cut short"))?;
                        // Default interface resolution is microseconds.
                        push(links.get(iface).copied().unwrap_or(1), ((hi << 32) | lo) * 1000, frame);
                    }
                    _ => {}
                }
                at += len;
            }
        }
        _ => return Err(bad(0, "not a pcap or pcapng file")),
    }
    Ok((out, errors))
}
