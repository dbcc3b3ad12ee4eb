//! Ouster lidar UDP packet layouts ("profiles") and the decoding of one packet.
//!
//! Firmware 2.x profiles: a 32-byte packet header (`packet_type u16, frame_id u16,
//! init_id u24, serial u40, …`), per column a 12-byte header (`timestamp u64 ns,
//! measurement_id u16, status u16` with bit 0 = valid), the pixels, and a 32-byte footer.
//! The legacy profile has no packet header: each column carries `timestamp u64,
//! measurement_id u16, frame_id u16, encoder u32`, 12-byte pixels and a `status u32`
//! (0xFFFFFFFF = valid) after them.

use crate::error::PacketError;

/// A lidar UDP profile.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Profile {
    /// Firmware 1.x layout (20-bit range in mm, 12-byte pixels).
    Legacy,
    /// Single return, 19-bit range (mm), reflectivity, signal, near-IR; 12-byte pixels.
    Rng19Rfl8Sig16Nir16,
    /// Low bandwidth: 15-bit range in units of 8 mm, reflectivity, near-IR; 4-byte pixels.
    Rng15Rfl8Nir8,
    /// Dual return (first return decoded): 16-byte pixels.
    Rng19Rfl8Sig16Nir16Dual,
}

/// Byte sizes of a packet's parts.
struct Layout {
    header: usize,
    column_header: usize,
    pixel: usize,
    column_footer: usize,
    footer: usize,
}

/// One decoded column.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ColumnHeader {
    /// Measurement timestamp (ns, sensor clock).
    pub timestamp_ns: u64,
    /// Column index within the frame (0..columns_per_frame).
    pub measurement_id: u16,
    /// Frame the column belongs to.
    pub frame_id: u16,
    /// The sensor marked the column valid.
    pub valid: bool,
}

fn u16le(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn u32le(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn u64le(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("caller checked the packet size"))
}

impl Profile {
    /// The profile named as in the metadata (`udp_profile_lidar`).
    pub fn from_name(name: &str) -> Option<Profile> {
        Some(match name {
            "LEGACY" => Profile::Legacy,
            "RNG19_RFL8_SIG16_NIR16" => Profile::Rng19Rfl8Sig16Nir16,
            "RNG15_RFL8_NIR8" => Profile::Rng15Rfl8Nir8,
            "RNG19_RFL8_SIG16_NIR16_DUAL" => Profile::Rng19Rfl8Sig16Nir16Dual,
            _ => return None,
        })
    }

    fn layout(self) -> Layout {
        match self {
            Profile::Legacy => Layout { header: 0, column_header: 16, pixel: 12, column_footer: 4, footer: 0 },
            Profile::Rng19Rfl8Sig16Nir16 => {
                Layout { header: 32, column_header: 12, pixel: 12, column_footer: 0, footer: 32 }
            }
            Profile::Rng15Rfl8Nir8 => Layout { header: 32, column_header: 12, pixel: 4, column_footer: 0, footer: 32 },
            Profile::Rng19Rfl8Sig16Nir16Dual => {
                Layout { header: 32, column_header: 12, pixel: 16, column_footer: 0, footer: 32 }
            }
        }
    }

    /// Bytes of one packet of `columns` columns of `pixels` pixels.
    pub fn packet_size(self, columns: usize, pixels: usize) -> usize {
        let l = self.layout();
        l.header + columns * (l.column_header + pixels * l.pixel + l.column_footer) + l.footer
    }

    /// Range (mm) and reflectivity of the pixel bytes `b` (first return).
    #[inline]
    pub fn pixel(self, b: &[u8]) -> (u32, u16) {
        match self {
            Profile::Legacy => (u32le(b, 0) & 0x000F_FFFF, u16le(b, 4)),
            Profile::Rng19Rfl8Sig16Nir16 => (u32le(b, 0) & 0x0007_FFFF, b[4] as u16),
            Profile::Rng15Rfl8Nir8 => ((u16le(b, 0) & 0x7FFF) as u32 * 8, b[2] as u16),
            Profile::Rng19Rfl8Sig16Nir16Dual => (u32le(b, 0) & 0x0007_FFFF, b[3] as u16),
        }
    }

    /// Frame id, init id and serial from the packet header (`None` for legacy packets,
    /// whose frame id is per column).
    pub fn packet_ids(self, packet: &[u8]) -> Option<(u16, u32, u64)> {
        if self == Profile::Legacy {
            return None;
        }
        let init = u32le(packet, 4) & 0x00FF_FFFF;
        let serial = u64le(packet, 7) & 0x00FF_FFFF_FFFF;
        Some((u16le(packet, 2), init, serial))
    }

    /// Calls `f(column header, offset of the column's first pixel in the packet)` for each
    /// column; row `r`'s pixel starts `r * pixel_size()` bytes further.
    pub fn columns(
        self,
        packet: &[u8],
        columns: usize,
        pixels: usize,
        mut f: impl FnMut(ColumnHeader, usize),
    ) -> Result<(), PacketError> {
        let l = self.layout();
        let expected = self.packet_size(columns, pixels);
        if packet.len() != expected {
            return Err(PacketError::Size { expected, got: packet.len() });
        }
        // Legacy packets carry the frame id per column; the 16 columns of a packet are of
        // one frame and ouster-sdk takes the first column's (its writer fills only that).
        let frame_id = self.packet_ids(packet).map_or_else(|| u16le(packet, 10), |ids| ids.0);
        let legacy = self == Profile::Legacy;
        let stride = l.column_header + pixels * l.pixel + l.column_footer;
        for c in 0..columns {
            let at = l.header + c * stride;
            let col = &packet[at..at + stride];
            let header = ColumnHeader {
                timestamp_ns: u64le(col, 0),
                measurement_id: u16le(col, 8),
                frame_id,
                // Legacy sensors send all ones for a good column, ouster-sdk's packet
                // writer the scan's status (1); like ouster-sdk's reader, bit 0 decides.
                valid: if legacy { u32le(col, stride - 4) & 1 == 1 } else { u16le(col, 10) & 1 == 1 },
            };
            f(header, at + l.column_header);
        }
        Ok(())
    }

    /// Bytes per pixel.
    pub fn pixel_size(self) -> usize {
        self.layout().pixel
    }
}
