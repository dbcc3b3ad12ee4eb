//! Base nodes to the dense graph the robot follows (paper section IV.A.2, Fig. 4): every
//! edge is sampled at a fixed spacing; each interpolated node keeps its edge and the base
//! nodes it lies between.

use crate::graph::{FloorId, Graph};

/// One node of the dense graph.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseNode {
    /// Floor.
    pub floor: FloorId,
    /// Position in the floor's map frame (m).
    pub position: [f64; 2],
    /// The base node it is, if it is one (index into [`Graph::nodes`]).
    pub base: Option<usize>,
    /// For interpolated nodes: the edge (index into [`Graph::edges`]) and the fraction
    /// `0 < s < 1` along it from its `from` node.
    pub on_edge: Option<(usize, f64)>,
}

/// The dense graph: base nodes first (same indices as [`Graph::nodes`]), then the
/// interpolated ones; links are `(a, b, length_m, two_way)`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DenseGraph {
    /// Nodes.
    pub nodes: Vec<DenseNode>,
    /// Consecutive nodes along edges.
    pub links: Vec<(usize, usize, f64, bool)>,
    /// The base edge (index into [`Graph::edges`]) each link lies on.
    pub link_edge: Vec<usize>,
}

/// Default spacing of interpolated nodes (m).
pub const DEFAULT_SPACING_M: f64 = 0.5;

/// Samples every edge of `g` at most `spacing_m` apart.
pub fn interpolate(g: &Graph, spacing_m: f64) -> DenseGraph {
    let spacing = if spacing_m.is_finite() && spacing_m > 0.0 { spacing_m } else { DEFAULT_SPACING_M };
    let mut d = DenseGraph {
        nodes: g
            .nodes
            .iter()
            .enumerate()
            .map(|(i, n)| DenseNode { floor: n.floor, position: n.position, base: Some(i), on_edge: None })
            .collect(),
        links: Vec::new(),
        link_edge: Vec::new(),
    };
    for (ei, e) in g.edges.iter().enumerate() {
        let (a, b) = (g.nodes[e.from].position, g.nodes[e.to].position);
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let pieces = (len / spacing).ceil().max(1.0) as usize;
        let step = len / pieces as f64;
        let mut prev = e.from;
        for k in 1..pieces {
            let s = k as f64 / pieces as f64;
            d.nodes.push(DenseNode {
                floor: g.nodes[e.from].floor,
                position: [a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])],
                base: None,
                on_edge: Some((ei, s)),
            });
            let cur = d.nodes.len() - 1;
            d.links.push((prev, cur, step, e.bidirectional));
            d.link_edge.push(ei);
            prev = cur;
        }
        d.links.push((prev, e.to, step, e.bidirectional));
        d.link_edge.push(ei);
    }
    d
}
