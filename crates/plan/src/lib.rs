//! Route planning for storey (paper section IV.B.1, eq. 5-8): optimal routes across floors
//! through elevator banks (a hierarchical search equal to Dijkstra over the dense graph of
//! every floor: see [`Planner`]), elevator rides costed as expected time (eq. 6), closed
//! edges and banks out of service; and the order of many deliveries (Held-Karp, never worse than the paper's descending-floor sort).
//! Data flow: `storey_map::Graph` → [`Planner::new`] → [`Planner::route`] → [`Route`] of
//! [`Leg`]s, or [`Planner::order`] → [`Tour`].
//!
//! ```
//! use storey_map::{Edge, Floor, FloorId, Graph, Node, NodeKind};
//! use storey_plan::{Planner, PlannerOptions};
//! let node = |id, x: f64| Node { id, floor: FloorId(0), position: [x, 0.0], kind: NodeKind::EndPoint, name: None };
//! let g = Graph { floors: vec![Floor { name: "1".into(), elevation_m: 0.0 }], nodes: vec![node(1, 0.0), node(2, 3.0)],
//!     edges: vec![Edge { from: 0, to: 1, bidirectional: true, speed_limit: None }], banks: Default::default() };
//! let r = Planner::new(g, &PlannerOptions::default()).unwrap().route(0, 1).unwrap();
//! assert!((r.length_m - 3.0).abs() < 1e-9);
//! ```

mod error;
mod order;
mod route;
pub mod teb;

pub use error::{PlanError, Result};
pub use order::{EXACT_MAX_STOPS, Tour};
pub use route::{ElevatorModel, Leg, Planner, PlannerOptions, Route};
pub use teb::{Teb, TebOptions};
