//! The integrated navigation map (paper section IV.A): the building's floors and the
//! topological [`Graph`] of base nodes (end-points, intersections with branch counts,
//! elevator nodes, destinations, the dock), imported from real maps ([`import_rmf`]),
//! checked ([`validate`]) and interpolated into the dense graph routes follow
//! ([`interpolate`]). Floor stacking (eq. 1), OSM/JOSM editing and the on-disk bundle
//! build on this.
//!
//! ```
//! use storey_map::{Edge, Floor, FloorId, Graph, Node, NodeKind, interpolate};
//! let node = |id, x: f64, kind| Node { id, floor: FloorId(0), position: [x, 0.0], kind, name: None };
//! let g = Graph {
//!     floors: vec![Floor { name: "1".into(), elevation_m: 0.0 }],
//!     nodes: vec![node(1, 0.0, NodeKind::EndPoint), node(2, 2.0, NodeKind::EndPoint)],
//!     edges: vec![Edge { from: 0, to: 1, bidirectional: true, speed_limit: None }],
//!     banks: Default::default(),
//! };
//! assert_eq!(interpolate(&g, 0.5).nodes.len(), 5);
//! ```

mod bundle;
mod error;
mod floor_stack;
mod graph;
mod interpolate;
mod nav2;
mod osm;
mod osm_graph;
mod render;
mod rmf;
mod validate;

pub use bundle::{Bundle, FloorEntry, MANIFEST, Manifest, ProjectionEntry};
pub use error::{Error, Result};
pub use floor_stack::{FloorInput, FloorStack, Region, StackOptions, merge, stack_floors};
pub use graph::{Edge, Floor, FloorId, Graph, Node, NodeKind};
pub use interpolate::{DEFAULT_SPACING_M, DenseGraph, DenseNode, interpolate};
pub use nav2::import_nav2;
pub use osm::{Member, OsmDoc, OsmNode, OsmRelation, OsmWay, Pairs, read_osm, tag, write_osm};
pub use osm_graph::{DEFAULT_LEVEL_HEIGHT_M, Projection, graph_from_osm, osm_from_graph};
pub use render::{
    PX_PER_M, PlanView, kind_colour, png_bytes, render_floor, render_floor_svg, render_floor_tracks, render_floor_view,
    render_side,
};
pub use rmf::{RmfOptions, import_rmf, import_rmf_file, import_rmf_file_with, import_rmf_with};
pub use validate::{Report, validate};
