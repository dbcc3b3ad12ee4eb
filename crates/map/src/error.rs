//! The one error type of `storey-map`.

use std::path::PathBuf;

/// Why a map could not be read or built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be read or written.
    #[error("{}: {reason}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        reason: std::io::Error,
    },
    /// The file is not valid YAML / XML / JSON.
    #[error("{file}: {message}")]
    Parse {
        /// The file.
        file: String,
        /// The parser's message (with its line and column).
        message: String,
    },
    /// An element of the map is wrong (a lane to a missing vertex, a bad level, ...).
    #[error("{file}: {element}: {message}")]
    Element {
        /// The file.
        file: String,
        /// The element, e.g. `level L1 lane 12`.
        element: String,
        /// What is wrong.
        message: String,
    },
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
