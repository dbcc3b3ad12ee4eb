//! The one error type of `storey-localize`.

/// Why the localizer could not be set up or asked.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The map is unusable.
    #[error("map: {0}")]
    Map(String),
    /// A floor index or name the map does not have.
    #[error("no floor {0} in the map")]
    UnknownFloor(String),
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
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
