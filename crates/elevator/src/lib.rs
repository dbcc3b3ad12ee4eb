//! storey-elevator: the elevator API a delivery robot rides (seed paper IV.D.2, Fig. 9).
//!
//! The wire format is the KONE Elevator Call API 2.0 subset of `docs/elevator-api.md`
//! ([`protocol`]). A [`Service`] serves it over any [`Bank`] (cars, floors, doors, stops):
//! sessions, destination dispatch, door holds, `call_state` and `lift_N/*` events, faults.
//! The [`server`] (feature `server`) puts a `Service` behind the token endpoint and the
//! `/stream-v2` WebSocket; the [`client`] (feature `client`) is the robot's side: token,
//! socket, reconnect and resume, behind a handle that is polled and never blocks.
//! Data flow: robot ⇄ client ⇄ WebSocket ⇄ server ⇄ Service ⇄ Bank (the simulator's cars,
//! in process, or in another process over the [`bridge`]).
//!
//! ```
//! use storey_elevator::protocol::{parse, Request};
//! let f = r#"{"type":"common-api","buildingId":"building:storey","groupId":"1","callType":"config"}"#;
//! assert!(matches!(parse(f).unwrap().request, Request::Common { .. }));
//! ```

#[cfg(any(feature = "server", feature = "client"))]
pub mod b64;
mod bank;
pub mod bridge;
#[cfg(feature = "client")]
pub mod client;
mod error;
mod fault;
pub mod message;
pub mod protocol;
#[cfg(feature = "client")]
pub mod ride;
#[cfg(feature = "server")]
pub mod server;
mod service;
mod site;

pub use bank::{Bank, CarView, DoorState, GroupLayout, Layout, LiftLayout, Motion};
pub use error::{Error, Result};
pub use fault::{Fault, parse_fault};
pub use message::{CUT_SHORT_S, Directory, Event, LiftEvent, Request, SUBSCRIPTION_S};
pub use service::{Out, Service};
pub use site::{Site, SiteOptions};
