//! The one error type of `storey-plan`.

/// Why no route or order could be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// No node, room or name matches.
    #[error("no node, room number or name `{0}` in the map")]
    UnknownNode(String),
    /// A start pose too far from every node of its floor's graph.
    #[error("the start is {distance_m:.2} m from the graph, more than {max_m} m")]
    OffGraph {
        /// Distance to the nearest dense node (m).
        distance_m: f64,
        /// The allowed snap distance (m).
        max_m: f64,
    },
    /// No edge with this index in the graph.
    #[error("no edge {0} in the graph")]
    UnknownEdge(usize),
    /// The goal cannot be reached (closed edges, banks out of service, disconnected floors).
    #[error("no route from node {from} to node {to}")]
    NoRoute {
        /// Start node id.
        from: i64,
        /// Goal node id.
        to: i64,
    },
    /// The graph names what it does not have (an edge to a missing node, a node on a
    /// floor it lacks) or has an edge the planner cannot cost.
    #[error("graph: {0}")]
    InvalidGraph(String),
    /// A setting out of range.
    #[error("setting {name} = {value}: {expected}")]
    Setting {
        /// The field.
        name: String,
        /// Its value.
        value: String,
        /// What it must be.
        expected: &'static str,
    },
}

/// Shorthand for results of this crate.
pub type Result<T, E = PlanError> = std::result::Result<T, E>;
