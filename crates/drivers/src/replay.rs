//! A capture decoded whole: its frames, their clouds and the packet counts.

use crate::error::{Error, PacketError, Result};
use crate::frame::{Frame, FrameAssembler, XyzLut};
use crate::metadata::SensorInfo;
use crate::pcap::datagrams;
use crate::udp::IMU_PACKET_SIZE;
use std::collections::BTreeMap;

/// Packet counts of one stream.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Stats {
    /// Lidar packets decoded.
    pub packets: usize,
    /// Packets dropped, by reason.
    pub errors: BTreeMap<String, usize>,
    /// Frames finished with every column.
    pub complete_frames: usize,
    /// Frames finished with columns missing.
    pub partial_frames: usize,
}

impl Stats {
    /// Counts a finished frame and the packet that finished it.
    pub fn tally(&mut self, f: &Frame) {
        self.packets += 1;
        if f.complete { self.complete_frames += 1 } else { self.partial_frames += 1 }
    }

    /// Counts one dropped packet.
    pub fn count(&mut self, e: &PacketError) {
        let key = match e {
            PacketError::Size { .. } => "size",
            PacketError::WrongSensor { .. } => "wrong_sensor",
            PacketError::BadColumn(_) => "bad_column",
            PacketError::Fragmented => "fragmented",
        };
        *self.errors.entry(key.to_owned()).or_default() += 1;
    }
}

/// A decoded capture: every finished frame (complete or not) and its cloud.
#[derive(Clone, Debug)]
pub struct Replay {
    /// Frames in capture order.
    pub frames: Vec<Frame>,
    /// One cloud per frame.
    pub clouds: Vec<storey_cloud::PointCloud>,
    /// Packet and frame counts.
    pub stats: Stats,
}

/// Decodes the lidar packets of a capture (UDP datagrams of the lidar packet size; other
/// traffic, such as IMU packets, is skipped).
pub fn read_pcap(path: &std::path::Path, info: &SensorInfo) -> Result<Replay> {
    let bytes = std::fs::read(path).map_err(|e| Error::Io { path: path.to_owned(), source: e })?;
    let (grams, dropped) = datagrams(&bytes, &path.display().to_string())?;
    let mut stats = Stats::default();
    dropped.iter().for_each(|e| stats.count(e));
    let mut asm = FrameAssembler::new(info.clone());
    let lut = XyzLut::new(info);
    let mut frames = Vec::new();
    for g in grams.iter().filter(|g| g.payload.len() != IMU_PACKET_SIZE) {
        match asm.push(&g.payload) {
            Ok(done) => {
                stats.packets += 1;
                frames.extend(done);
            }
            Err(e) => stats.count(&e),
        }
    }
    frames.extend(asm.flush());
    for f in &frames {
        if f.complete { stats.complete_frames += 1 } else { stats.partial_frames += 1 }
    }
    let clouds = frames.iter().map(|f| lut.cloud(info, f)).collect();
    Ok(Replay { frames, clouds, stats })
}
