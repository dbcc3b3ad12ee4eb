//! The `storey` binary's library side: the pieces its commands share and its tests use.
//!
//! [`drive`] runs simulated drives: the simulator's robot, steered by a pure-pursuit
//! follower on the localizer's estimate, with every estimate measured against the
//! simulator's truth.

pub mod drive;
