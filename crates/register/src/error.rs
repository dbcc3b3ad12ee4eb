//! The one error type of `storey-register`.

/// Why a registration could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The source or target has no usable points.
    #[error("the {0} cloud has no finite points")]
    Empty(&'static str),
    /// Preparing a cloud failed (too few points for k neighbours, bad voxel size, ...).
    #[error("preparing the {what} cloud: {source}")]
    Cloud {
        /// `source` or `target`.
        what: &'static str,
        /// The cloud crate's error.
        source: storey_cloud::Error,
    },
    /// The NDT target has no voxel with enough points for a distribution.
    #[error("no NDT voxel holds {min_points} or more target points at resolution {resolution_m} m")]
    NoDistributions {
        /// Points required per voxel.
        min_points: usize,
        /// Voxel edge in metres.
        resolution_m: f64,
    },
    /// No source point found a target correspondence at the initial guess.
    #[error("no correspondences at the initial guess (max distance {max_distance_m} m): clouds do not overlap")]
    NoCorrespondences {
        /// The correspondence distance used.
        max_distance_m: f64,
    },
    /// A setting outside its valid range.
    #[error("invalid setting `{name}` = {value}: {expected}")]
    InvalidSetting {
        /// Setting name.
        name: &'static str,
        /// Value given.
        value: String,
        /// Valid range.
        expected: &'static str,
    },
    /// The initial guess is not a finite rigid transform.
    #[error("the initial guess is not finite")]
    NonFiniteGuess,
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
