//! The one error type of `storey-elevator`.

/// Why a server could not start or a client could not talk to a bank.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A socket or listener failed.
    #[error("{context}: {source}")]
    Io {
        /// What was being done.
        context: String,
        /// The cause.
        source: std::io::Error,
    },
    /// An HTTP exchange (token, handshake) was refused.
    #[error("{what}: HTTP {status}: {message}")]
    Http {
        /// Which exchange.
        what: &'static str,
        /// Status code.
        status: u16,
        /// What the server said.
        message: String,
    },
    /// The server broke the protocol (a frame that could not be read).
    #[error("protocol: {0}")]
    Protocol(String),
    /// A setting or argument out of range.
    #[error("{field}: {message}")]
    Config {
        /// The field or flag.
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// The link is closed (the client stopped).
    #[error("the elevator link is closed")]
    Closed,
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
