//! The one error type of `storey-record`.

/// Why a recording could not be read or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The bag's storage is not one storey reads.
    #[error("{path}: {detail}")]
    Storage {
        /// The bag (directory or file).
        path: String,
        /// What is wrong: the storage id, the missing file.
        detail: String,
    },
    /// An MCAP file that does not parse (truncated, corrupt).
    #[error("{path}: MCAP: {detail}")]
    Mcap {
        /// The file.
        path: String,
        /// What the reader said, and where.
        detail: String,
    },
    /// A rosbag2 sqlite3 database that does not read.
    #[error("{path}: sqlite3: {detail}")]
    Sqlite {
        /// The file.
        path: String,
        /// What SQLite said.
        detail: String,
    },
    /// A topic that is not in the bag, or not of the type asked for.
    #[error("topic {topic}: {detail}")]
    Topic {
        /// The topic.
        topic: String,
        /// What is wrong.
        detail: String,
    },
    /// One message that does not decode.
    #[error("topic {topic}, message {index}: {detail}")]
    Message {
        /// The topic.
        topic: String,
        /// The message's index in the topic (0 = the first).
        index: usize,
        /// What is wrong, with the byte offset in the message where there is one.
        detail: String,
    },
}

impl Error {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Error {
        Error::Io { path: path.display().to_string(), source }
    }
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
