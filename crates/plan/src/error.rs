//! The one error type of `storey-plan`.

/// Why no route or order could be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// No node, room or name matches.
    #[error("no node, room number or name `{0}` in the map")]
    UnknownNode(String),
    /// The goal cannot be reached (closed edges, banks out of service, disconnected floors).
    #[error("no route from node {from} to node {to}")]
    NoRoute {
        /// Start node id.
        from: i64,
        /// Goal node id.
        to: i64,
    },
}

/// Shorthand for results of this crate.
pub type Result<T, E = PlanError> = std::result::Result<T, E>;
