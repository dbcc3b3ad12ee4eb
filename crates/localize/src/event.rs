//! What one update of the localizer reports: the estimate, its confidence and events,
//! typed (a rejection says which test failed, with its numbers).

use nalgebra::Isometry3;

/// How far to trust an estimate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Confidence {
    /// Registered, with a high overlap.
    High,
    /// Registration rejected or weak (a mirror-walled car, a crowd): the pose is the
    /// prediction or barely supported.
    Low,
}

/// Something the task planner should hear about.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// The registration was rejected; the pose is the prediction.
    Rejected(Rejection),
    /// `lost_after` rejections in a row.
    Lost,
    /// Re-initialisation found the robot again.
    Recovered,
    /// The scan could not be used at all.
    BadScan(BadScan),
    /// The scan was used without deskewing: its per-point times do not match its points.
    NotDeskewed {
        /// Per-point times given.
        times: usize,
        /// Points given.
        points: usize,
    },
}

/// Why a scan-to-map registration was not believed.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum Rejection {
    /// The optimizer stopped at its iteration limit.
    NotConverged {
        /// Iterations run.
        iterations: usize,
    },
    /// Too few scan points near the map.
    LowOverlap {
        /// The overlap (share of scan points within the resolution of the map).
        overlap: f64,
        /// The least accepted (`min_weak_overlap`).
        min: f64,
    },
    /// A weak match (below `min_overlap`) that moves the pose more than a weak match may.
    WeakCorrection {
        /// The overlap.
        overlap: f64,
        /// `min_overlap`.
        min: f64,
        /// The correction from the prediction (m) ...
        jump_m: f64,
        /// ... and (rad).
        jump_rad: f64,
    },
    /// A weak match whose overlap fell by more than `max_overlap_drop` in one scan.
    OverlapFell {
        /// The last accepted overlap.
        from: f64,
        /// This one.
        to: f64,
    },
    /// The overlapping points lie too far from the map.
    Rmse {
        /// Their RMS distance (m).
        rmse_m: f64,
        /// The most accepted (`max_rmse_m`).
        max_m: f64,
    },
    /// The registration moved the pose too far from the prediction.
    Jump {
        /// The correction (m) ...
        jump_m: f64,
        /// ... and (rad).
        jump_rad: f64,
    },
    /// The registration itself failed (a degenerate system, no correspondences).
    Failed,
    /// No window of the map around the prediction (the robot is off the floor's map).
    NoWindow(crate::Error),
}

impl std::fmt::Display for Rejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Rejection::NotConverged { iterations } => write!(f, "did not converge in {iterations} iterations"),
            Rejection::LowOverlap { overlap, min } => write!(f, "overlap {overlap:.2} < {min:.2}"),
            Rejection::WeakCorrection { overlap, min, jump_m, jump_rad } => write!(
                f,
                "overlap {overlap:.2} < {min:.2} with a {jump_m:.2} m / {:.1}° correction",
                jump_rad.to_degrees()
            ),
            Rejection::OverlapFell { from, to } => write!(f, "overlap fell from {from:.2} to {to:.2} in one scan"),
            Rejection::Rmse { rmse_m, max_m } => write!(f, "inlier RMSE {rmse_m:.3} m > {max_m:.3}"),
            Rejection::Jump { jump_m, jump_rad } => {
                write!(f, "jumps {jump_m:.2} m / {:.1}° from the prediction", jump_rad.to_degrees())
            }
            Rejection::Failed => write!(f, "registration failed"),
            Rejection::NoWindow(e) => write!(f, "no map window: {e}"),
        }
    }
}

/// Why a scan could not be used.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum BadScan {
    /// Too few finite points within the range limits.
    TooFewPoints {
        /// Points kept after the range filter and the voxel grid.
        in_range: usize,
        /// Points given.
        total: usize,
    },
    /// The voxel grid refused the points (coordinates beyond its key range).
    Voxel(String),
}

impl std::fmt::Display for BadScan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BadScan::TooFewPoints { in_range, total } => write!(f, "{in_range} points in range (of {total})"),
            BadScan::Voxel(e) => write!(f, "voxel grid: {e}"),
        }
    }
}

/// Time spent per stage (ms).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Range filter, deskew and voxel grids.
    pub preprocess: f64,
    /// NDT odometry (and its next target).
    pub odometry: f64,
    /// Sliding-window rebuild (0 when cached).
    pub window: f64,
    /// Scan-to-map registration (with the source covariances).
    pub registration: f64,
    /// Re-initialisation search.
    pub recovery: f64,
}

impl StageTimes {
    /// All stages.
    pub fn total(&self) -> f64 {
        self.preprocess + self.odometry + self.window + self.registration + self.recovery
    }
}

/// The result of one update.
#[derive(Clone, Debug)]
pub struct Estimate {
    /// Stamp of the scan.
    pub stamp: f64,
    /// Floor index.
    pub floor: usize,
    /// Sensor pose in the floor's frame, `T_M_k←S`.
    pub pose: Isometry3<f64>,
    /// The scan-to-map registration was accepted.
    pub accepted: bool,
    /// Confidence.
    pub confidence: Confidence,
    /// Fitness of the scan-to-map registration (m²; infinite when none ran).
    pub fitness: f64,
    /// Its overlap.
    pub overlap: f64,
    /// Its inlier RMSE (m).
    pub rmse_m: f64,
    /// The localizer is lost.
    pub lost: bool,
    /// Events of this update.
    pub events: Vec<Event>,
    /// Stage times.
    pub times: StageTimes,
}
