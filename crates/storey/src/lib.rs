//! The `storey` binary's library side: the pieces its commands share and its tests use.
//!
//! [`harness`] couples a robot ([`storey_task::Robot`], which never sees the simulator)
//! to the building simulator from outside: it owns the clock, feeds the robot sensor
//! frames, applies its commands, serves its elevator requests and measures every
//! estimate against the simulator's truth.

pub mod cache;
pub mod desk;
pub mod harness;
pub mod record;
pub mod scenes;
