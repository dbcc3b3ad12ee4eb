//! storey-center: the control center of the seed paper (IV.D.3) and its robot link.
//!
//! [`link`] is the robot's side (messages, [`link::RobotLink`] without transport); it is
//! all that builds with `default-features = false`. With `server`: the [`domain`]
//! (parcel states and their one transition rule), a [`store::Store`] trait with the
//! embedded [`store::SqliteStore`] (WAL, migrations, one transaction per change, audit
//! log, robot sequence numbers), and the [`center::Center`] logic (tours ordered by a
//! [`center::TourPlanner`], recipient links, the absent timeout, the outbox).
//! Data flow: robot ⇄ link ⇄ Center ⇄ Store; operator and recipients ⇄ HTTP ⇄ Center.
//!
//! ```
//! use storey_center::link::{RobotLink, RobotMsg};
//! let mut l = RobotLink::new("r1", "secret");
//! assert!(l.send(RobotMsg::Departure).contains("\"seq\":1"));
//! ```

#[cfg(feature = "server")]
pub mod center;
#[cfg(feature = "server")]
pub mod domain;
pub mod link;
#[cfg(feature = "server")]
pub mod server;
#[cfg(feature = "server")]
pub mod store;

#[cfg(feature = "server")]
pub use center::{hash_token, random_token};
