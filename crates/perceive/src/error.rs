//! The one error type of `storey-perceive`.

/// Why a perception stage could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A setting out of range.
    #[error("setting {name} = {value}: {expected}")]
    Setting {
        /// The field.
        name: &'static str,
        /// Its value.
        value: String,
        /// What it must be.
        expected: &'static str,
    },
    /// An image that cannot be decoded (not PNG or JPEG, truncated, or larger than
    /// [`crate::apriltag::MAX_IMAGE_SIDE`] pixels a side).
    #[error("{src}: {message}")]
    Image {
        /// The file (or what the bytes came from).
        src: String,
        /// What is wrong.
        message: String,
    },
    /// A network model that cannot be read or run (the file, and the node or field).
    #[error("{src}: {message}")]
    Model {
        /// The model file (or what the bytes came from).
        src: String,
        /// What is wrong, with the node or field.
        message: String,
    },
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
