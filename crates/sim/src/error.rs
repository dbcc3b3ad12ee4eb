//! The one error type of `storey-sim`.

use std::path::PathBuf;

/// Why a building could not be loaded or a simulation step could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be read or written.
    #[error("{}: {message}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The building spec is not valid TOML or misses a field.
    #[error("{file}: {message}")]
    Parse {
        /// The file (or `built-in B`).
        file: String,
        /// The parser's message, with its line and column.
        message: String,
    },
    /// An item of the spec is wrong.
    #[error("{file}: {item}: {message}")]
    Spec {
        /// The file.
        file: String,
        /// The item, e.g. `elevators[0] (bank A)`.
        item: String,
        /// What is wrong.
        message: String,
    },
    /// A request the simulator cannot carry out (unknown floor, car, ...).
    #[error("{0}")]
    Request(String),
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
