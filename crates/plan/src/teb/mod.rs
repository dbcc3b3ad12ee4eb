//! The timed-elastic-band local planner (seed paper section IV.B.2, Algorithm 1; Rösmann
//! et al. 2012, 2013, 2017; the reference is teb_local_planner). [`Band`] holds poses and
//! the time between them; its cost terms (velocity, acceleration, time, kinematics,
//! obstacles, people, via-points) are the edges of a hyper-graph minimised by a sparse
//! Levenberg-Marquardt solver; [`Teb::plan`] is one control cycle.

mod band;
mod edges;
mod footprint;
mod homotopy;
mod options;
mod planner;
mod points;
mod solve;

pub use band::{Band, Pose};
pub use footprint::{Clearance, Footprint};
pub use options::{Kinematics, TebOptions, TebWeights};
pub use planner::{DynamicObstacle, Teb, TebCommand, TebProblem, TebStop};
pub use solve::SolveReport;
