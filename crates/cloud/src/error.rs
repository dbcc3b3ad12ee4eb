//! The one error type of `storey-cloud`.

use std::path::PathBuf;

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What went wrong, and where.
///
/// File errors name the file (`file`: a path or a caller-given name for in-memory
/// bytes) and, for headers, the 1-based line; for data sections, the byte offset.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The file could not be opened, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A malformed or inconsistent line of text: a header line (PCD or PLY) or a
    /// data line of an ascii file.
    #[error("{file}: line {line}: {message}")]
    Header {
        /// The file or stream name.
        file: String,
        /// 1-based line number in the file.
        line: usize,
        /// What was found and what was expected.
        message: String,
    },
    /// The data section does not match the header (truncated, bad value, lying sizes).
    #[error("{file}: data at byte {offset}: {message}")]
    Data {
        /// The file or stream name.
        file: String,
        /// Byte offset from the start of the file where the problem was found.
        offset: u64,
        /// What was found and what was expected.
        message: String,
    },
    /// A valid file using a feature this crate does not read or write.
    #[error("{file}: unsupported: {what}")]
    Unsupported {
        /// The file or stream name.
        file: String,
        /// The feature.
        what: String,
    },
    /// The file format could be told neither from the content nor from the extension.
    #[error("{}: unknown point-cloud format (expected .pcd or .ply, or a PCD/PLY header)", path.display())]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
    /// A per-point field whose length does not match the cloud.
    #[error("field `{name}`: {got} values, expected {expected} ({points} points x count)")]
    FieldLength {
        /// Field name.
        name: String,
        /// Values expected.
        expected: usize,
        /// Values given.
        got: usize,
        /// Points in the cloud.
        points: usize,
    },
    /// A field of that name exists already (or is one of `x`, `y`, `z`).
    #[error("field `{0}` exists already")]
    DuplicateField(String),
    /// An organized shape whose width x height is not the number of points.
    #[error("organized shape {width} x {height} does not hold {points} points")]
    Shape {
        /// Columns.
        width: usize,
        /// Rows.
        height: usize,
        /// Points in the cloud.
        points: usize,
    },
    /// A parameter outside its valid range.
    #[error("invalid parameter `{name}` = {value}: {expected}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The value given.
        value: String,
        /// The valid range.
        expected: &'static str,
    },
    /// Fewer points than an operation needs (e.g. k neighbours for a covariance).
    #[error("{what} needs at least {needed} points, the cloud has {got}")]
    TooFewPoints {
        /// The operation.
        what: &'static str,
        /// Points needed.
        needed: usize,
        /// Points available.
        got: usize,
    },
    /// A point too far from the origin for the voxel key (21 bits per axis).
    #[error("point {index} at ({x}, {y}, {z}) is outside the voxel-key range (+-{limit} m at leaf {leaf} m)")]
    VoxelRange {
        /// Point index.
        index: usize,
        /// Coordinates.
        x: f32,
        /// Coordinates.
        y: f32,
        /// Coordinates.
        z: f32,
        /// Half-range of the key in metres.
        limit: f64,
        /// Leaf size in metres.
        leaf: f32,
    },
}

impl Error {
    pub(crate) fn header(source: &str, line: usize, message: impl Into<String>) -> Self {
        Error::Header { file: source.to_owned(), line, message: message.into() }
    }

    pub(crate) fn data(source: &str, offset: usize, message: impl Into<String>) -> Self {
        Error::Data { file: source.to_owned(), offset: offset as u64, message: message.into() }
    }

    pub(crate) fn unsupported(source: &str, what: impl Into<String>) -> Self {
        Error::Unsupported { file: source.to_owned(), what: what.into() }
    }

    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Error::Io { path: path.to_owned(), source }
    }
}
