//! The one error type of `storey-task`.

/// Why a robot could not be set up or given a task.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A robot configuration file could not be read.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A robot configuration that is not valid TOML or has unknown or mistyped fields.
    #[error("{path}: {message}")]
    Parse {
        /// The file (or `<string>`).
        path: String,
        /// toml's message, with the line and the field.
        message: String,
    },
    /// A configuration value out of range.
    #[error("robot config: {field} = {value}: {expected}")]
    Config {
        /// The field, as a TOML path (`base.v_max_mps`).
        field: String,
        /// Its value.
        value: String,
        /// What it must be.
        expected: &'static str,
    },
    /// The map cannot carry this robot (no floor clouds, floors the graph does not name).
    #[error("map: {0}")]
    Map(String),
    /// A call the robot's state does not allow yet (not localized, not at a station).
    #[error("not now: {0}")]
    NotReady(String),
    /// A floor the map does not have.
    #[error("no floor {0} in the map")]
    UnknownFloor(String),
    /// From the localizer.
    #[error(transparent)]
    Localize(#[from] storey_localize::Error),
    /// The segmentation network (`elevator.segmenter`) cannot be read or run; the message
    /// names the file and the node.
    #[error("elevator.segmenter: {0}")]
    Segmenter(storey_perceive::Error),
    /// From route planning (an unknown goal, a pose off the graph).
    #[error(transparent)]
    Plan(#[from] storey_plan::PlanError),
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
