//! Frames from packets: columns are gathered per frame id; a frame is finished when a
//! packet of another frame arrives (or the stream ends). Complete frames have every
//! column of the window; partial ones (dropped packets) are reported as such.
//! A finished frame becomes a `PointCloud` in the sensor frame through the XYZ table.

use crate::error::PacketError;
use crate::metadata::SensorInfo;
use crate::profile::Profile;
use storey_cloud::{FieldData, PointCloud};

/// One assembled frame: the staggered range image and per-column times.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Frame id from the packets.
    pub frame_id: u16,
    /// Range (mm) per pixel, row-major `[row][measurement column]`; 0 = no return.
    pub range_mm: Vec<u32>,
    /// Reflectivity per pixel.
    pub reflectivity: Vec<u16>,
    /// Timestamp per measurement column (ns; 0 when the column never arrived).
    pub timestamps_ns: Vec<u64>,
    /// Whether each column arrived and was marked valid.
    pub valid: Vec<bool>,
    /// Every column of the column window arrived.
    pub complete: bool,
}

impl Frame {
    /// Timestamp of the first valid column (ns): the frame's time.
    pub fn timestamp_ns(&self) -> Option<u64> {
        self.valid.iter().zip(&self.timestamps_ns).find(|(v, _)| **v).map(|(_, t)| *t)
    }
}

/// Gathers columns into frames.
#[derive(Debug)]
pub struct FrameAssembler {
    info: SensorInfo,
    current: Option<Frame>,
    columns_seen: usize,
    check_ids: bool,
}

impl FrameAssembler {
    /// An assembler for packets described by `info`. Packets whose init id or serial
    /// differ from the metadata's are rejected unless the metadata has neither.
    pub fn new(info: SensorInfo) -> Self {
        let check_ids = info.serial != 0 || info.init_id != 0;
        FrameAssembler { info, current: None, columns_seen: 0, check_ids }
    }

    /// The metadata in use.
    pub fn info(&self) -> &SensorInfo {
        &self.info
    }

    fn empty(&self, frame_id: u16) -> Frame {
        let (w, h) = (self.info.columns_per_frame, self.info.pixels_per_column);
        Frame {
            frame_id,
            range_mm: vec![0; w * h],
            reflectivity: vec![0; w * h],
            timestamps_ns: vec![0; w],
            valid: vec![false; w],
            complete: false,
        }
    }

    /// Adds one packet; returns the previous frame when this packet starts a new one.
    pub fn push(&mut self, packet: &[u8]) -> Result<Option<Frame>, PacketError> {
        let info = &self.info;
        let profile = info.profile;
        let expected = info.packet_size();
        if packet.len() != expected {
            return Err(PacketError::Size { expected, got: packet.len() });
        }
        if let (true, Some((_, init_id, serial))) = (self.check_ids, profile.packet_ids(packet))
            && (init_id != info.init_id || serial != info.serial)
        {
            return Err(PacketError::WrongSensor {
                init_id,
                serial,
                want_init: info.init_id,
                want_serial: info.serial,
            });
        }
        let (w, h, ps) = (info.columns_per_frame, info.pixels_per_column, profile.pixel_size());
        let mut done = None;
        let mut bad = None;
        let mut cols = Vec::with_capacity(info.columns_per_packet);
        profile.columns(packet, info.columns_per_packet, h, |c, at| cols.push((c, at)))?;
        // Columns of the current frame whose pixels are still to be copied: (measurement
        // column, offset in the packet, valid).
        let mut batch = Vec::with_capacity(cols.len());
        for (c, at) in cols {
            let m = c.measurement_id as usize;
            if m >= w {
                bad = Some(PacketError::BadColumn(c.measurement_id));
                continue;
            }
            // A packet's columns share one frame id (`Profile::columns`): a new frame
            // starts at the first column, before any pixel of this packet is batched.
            if self.current.as_ref().is_none_or(|f| f.frame_id != c.frame_id) {
                let fresh = self.empty(c.frame_id);
                if let Some(prev) = self.current.replace(fresh) {
                    done = Some(self.finish(prev));
                }
                self.columns_seen = 0;
            }
            let frame = self.current.as_mut().expect("set above");
            if !frame.valid[m] {
                self.columns_seen += c.valid as usize;
            }
            frame.timestamps_ns[m] = c.timestamp_ns;
            frame.valid[m] = c.valid;
            batch.push((m, at, c.valid));
        }
        if let Some(f) = self.current.as_mut() {
            fill_pixels(f, packet, &batch, profile, w, h, ps);
        }
        // A frame with every column of the window is finished now, not when the next
        // frame's first packet arrives (lower latency live, no wait at the end of a stream).
        if done.is_none() && self.columns_seen == info.window_columns() {
            done = self.current.take().map(|f| self.finish(f));
            self.columns_seen = 0;
        }
        match bad {
            Some(e) if done.is_none() => Err(e),
            _ => Ok(done),
        }
    }

    fn finish(&self, mut f: Frame) -> Frame {
        f.complete = self.columns_seen == self.info.window_columns();
        f
    }

    /// Ends the stream: the frame in progress, if any.
    pub fn flush(&mut self) -> Option<Frame> {
        let f = self.current.take()?;
        Some(self.finish(f))
    }
}

/// Copies the pixels of `batch`'s columns from `packet` into the frame, row by row (the
/// image is row-major: a packet's columns are adjacent in each row), with the profile's
/// pixel decoding resolved outside the loop.
fn fill_pixels(
    f: &mut Frame,
    packet: &[u8],
    batch: &[(usize, usize, bool)],
    p: Profile,
    w: usize,
    h: usize,
    ps: usize,
) {
    fn fill(
        f: &mut Frame,
        packet: &[u8],
        batch: &[(usize, usize, bool)],
        (w, h, ps): (usize, usize, usize),
        pixel: impl Fn(&[u8]) -> (u32, u16),
    ) {
        for r in 0..h {
            let (range, refl) = (&mut f.range_mm[r * w..(r + 1) * w], &mut f.reflectivity[r * w..(r + 1) * w]);
            for &(m, at, valid) in batch {
                let px = at + r * ps;
                (range[m], refl[m]) = match packet.get(px..px + ps) {
                    Some(b) if valid => pixel(b),
                    _ => (0, 0),
                };
            }
        }
    }
    let dims = (w, h, ps);
    match p {
        Profile::Legacy => fill(f, packet, batch, dims, |b| Profile::Legacy.pixel(b)),
        Profile::Rng19Rfl8Sig16Nir16 => fill(f, packet, batch, dims, |b| Profile::Rng19Rfl8Sig16Nir16.pixel(b)),
        Profile::Rng15Rfl8Nir8 => fill(f, packet, batch, dims, |b| Profile::Rng15Rfl8Nir8.pixel(b)),
        Profile::Rng19Rfl8Sig16Nir16Dual => fill(f, packet, batch, dims, |b| Profile::Rng19Rfl8Sig16Nir16Dual.pixel(b)),
    }
}

/// Per-pixel unit directions and offsets in the sensor frame: `p = range · dir + offset`
/// (ouster-sdk's `XYZLut` without user extrinsics).
#[derive(Clone, Debug)]
pub struct XyzLut {
    /// Per pixel: unit direction (x, y, z) and offset (m), in f64 as ouster-sdk computes
    /// them, so that points come out bit for bit as its tools write them.
    dir_offset: Vec<[f64; 6]>,
    width: usize,
}

impl XyzLut {
    /// The table for `info`, indexed `[row][measurement column]`.
    pub fn new(info: &SensorInfo) -> Self {
        let (w, h) = (info.columns_per_frame, info.pixels_per_column);
        let n = info.lidar_origin_to_beam_origin_mm / 1000.0;
        let bz = info.beam_to_lidar[11] / 1000.0;
        let m = &info.lidar_to_sensor;
        let rot = |v: [f64; 3]| -> [f64; 3] {
            std::array::from_fn(|i| m[i * 4] * v[0] + m[i * 4 + 1] * v[1] + m[i * 4 + 2] * v[2])
        };
        let t = [m[3] / 1000.0, m[7] / 1000.0, m[11] / 1000.0];
        let mut dir_offset = Vec::with_capacity(w * h);
        for r in 0..h {
            let alt = info.beam_altitude_deg[r].to_radians();
            let az = -info.beam_azimuth_deg[r].to_radians();
            for c in 0..w {
                let enc = 2.0 * std::f64::consts::PI * (1.0 - c as f64 / w as f64);
                let u = [(enc + az).cos() * alt.cos(), (enc + az).sin() * alt.cos(), alt.sin()];
                // (r - n)·u + n·[cos enc, sin enc, 0] = r·u + n·([cos enc, sin enc, 0] - u).
                let o = [n * (enc.cos() - u[0]), n * (enc.sin() - u[1]), -n * u[2] + bz];
                let (d, o) = (rot(u), rot(o));
                dir_offset.push([d[0], d[1], d[2], o[0] + t[0], o[1] + t[1], o[2] + t[2]]);
            }
        }
        XyzLut { dir_offset, width: w }
    }

    /// The frame's points: destaggered image, row-major (all of row 0 first), pixels with
    /// no return or in invalid columns dropped; fields `intensity` (reflectivity, f32),
    /// `t` (s since the first valid column, f32) and `ring` (row, u16). This is the
    /// layout ouster-sdk's tools write.
    pub fn cloud(&self, info: &SensorInfo, f: &Frame) -> PointCloud {
        let (w, h) = (self.width, info.pixels_per_column);
        let t0 = f.timestamp_ns().unwrap_or(0);
        let n = f.range_mm.iter().filter(|&&r| r != 0).count();
        // Stream compaction without branches: every pixel is written at `i`, which only
        // moves on for a kept one (hence one spare slot).
        let (mut pts, mut inten, mut t, mut ring) =
            (vec![[0f32; 3]; n + 1], vec![0f32; n + 1], vec![0f32; n + 1], vec![0u16; n + 1]);
        // Seconds since the first valid column, per measurement column.
        let col_t: Vec<f32> = f.timestamps_ns.iter().map(|&ts| (ts.saturating_sub(t0)) as f64 as f32 * 1e-9).collect();
        let mut i = 0;
        for r in 0..h {
            let shift = info.pixel_shift_by_row[r].rem_euclid(w as i64) as usize;
            let row = r * w..(r + 1) * w;
            let (range, refl, lut) = (&f.range_mm[row.clone()], &f.reflectivity[row.clone()], &self.dir_offset[row]);
            // Destaggered column vd shows measurement column (vd - shift) mod w: the
            // columns w - shift .. w, then 0 .. w - shift.
            for span in [w - shift..w, 0..w - shift] {
                let pixels = range[span.clone()].iter().zip(&lut[span.clone()]).zip(&refl[span.clone()]);
                for (((&range, l), &refl), (&valid, &tc)) in pixels.zip(f.valid[span.clone()].iter().zip(&col_t[span]))
                {
                    let rm = range as f64 / 1000.0;
                    pts[i] = [(rm * l[0] + l[3]) as f32, (rm * l[1] + l[4]) as f32, (rm * l[2] + l[5]) as f32];
                    inten[i] = refl as f32;
                    t[i] = tc;
                    ring[i] = r as u16;
                    i += usize::from(range != 0 && valid);
                }
            }
        }
        pts.truncate(i);
        inten.truncate(i);
        t.truncate(i);
        ring.truncate(i);
        let mut cloud = PointCloud::from_points(pts);
        for (name, data) in
            [("intensity", FieldData::F32(inten)), ("t", FieldData::F32(t)), ("ring", FieldData::U16(ring))]
        {
            cloud.add_field(name, 1, data).expect("one value per point, distinct names");
        }
        cloud
    }
}
