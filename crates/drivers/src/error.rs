//! Errors of `storey-drivers`: fatal ones ([`Error`]) stop a stream; per-packet ones
//! ([`PacketError`]) are counted and the stream goes on.

use std::path::PathBuf;

/// A failure that stops reading.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The sensor metadata lacks a field or has a wrong one.
    #[error("{file}: metadata field `{field}`: {message}")]
    Metadata {
        /// The metadata file.
        file: String,
        /// The field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A capture file that is not pcap or pcapng, or is cut inside a header.
    #[error("{file}: capture at byte {offset}: {message}")]
    Capture {
        /// The capture file.
        file: String,
        /// Byte offset.
        offset: usize,
        /// What is wrong.
        message: String,
    },
}

/// Why one packet was dropped (counted in [`crate::Stats`]; the stream goes on).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum PacketError {
    /// Not the size the metadata's profile gives: truncated, or another profile.
    #[error("packet of {got} bytes, the metadata's profile needs {expected}")]
    Size {
        /// Bytes expected.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// The packet's init id or serial number is not the metadata's: another sensor, or
    /// the sensor was reinitialized.
    #[error("packet from init id {init_id} / serial {serial}, metadata says {want_init} / {want_serial}")]
    WrongSensor {
        /// Packet's init id.
        init_id: u32,
        /// Packet's serial.
        serial: u64,
        /// Metadata's init id.
        want_init: u32,
        /// Metadata's serial.
        want_serial: u64,
    },
    /// A column whose measurement id is outside the frame.
    #[error("measurement id {0} is outside the frame")]
    BadColumn(u16),
    /// An IP-fragmented datagram in a capture that could not be reassembled: pieces
    /// missing, overlapping, or waiting too long.
    #[error("IP fragments that do not reassemble into a datagram")]
    Fragmented,
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
