//! Real sensors into storey: Ouster LiDAR UDP packets, live or from pcap/pcapng
//! captures, decoded per the sensor metadata into `PointCloud`s with per-point time and
//! ring in the sensor frame (what `storey-localize` deskews with).
//!
//! Data flow: capture or socket → UDP payloads ([`datagrams`]) → [`FrameAssembler`]
//! (columns → [`Frame`]s, complete or partial) → [`XyzLut::cloud`]. Bad packets are
//! [`PacketError`]s, counted in [`Stats`]; the stream goes on.
//!
//! ```no_run
//! let info = storey_drivers::SensorInfo::from_file("sensor.json".as_ref()).unwrap();
//! let replay = storey_drivers::read_pcap("drive.pcap".as_ref(), &info).unwrap();
//! for cloud in &replay.clouds { println!("{} points", cloud.len()); }
//! ```

mod error;
mod frame;
mod metadata;
mod pcap;
mod profile;
mod replay;
mod udp;

pub use error::{Error, PacketError, Result};
pub use frame::{Frame, FrameAssembler, XyzLut};
pub use metadata::SensorInfo;
pub use pcap::{Datagram, datagrams};
pub use profile::{ColumnHeader, Profile};
pub use replay::{Replay, Stats, read_pcap};
pub use udp::{IMU_PACKET_SIZE, UdpSource, replay_pcap_to};
