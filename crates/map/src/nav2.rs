//! Import of Nav2 route-server graphs (GeoJSON) as a single-floor [`Graph`]: `Point`
//! features are nodes (their `id`), `LineString`/`MultiLineString` features with
//! `startid`/`endid` are directed edges; an edge and its reverse become one two-way edge.
//! Coordinates are map-frame metres (the files' EPSG:3857 name notwithstanding).

use crate::error::{Error, Result};
use crate::graph::{Edge, Floor, FloorId, Graph, Node, NodeKind};
use serde_json::Value;
use std::collections::BTreeMap;

/// Reads a route graph; `src` names it in errors.
pub fn import_nav2(text: &str, src: &str) -> Result<Graph> {
    let doc: Value =
        serde_json::from_str(text).map_err(|e| Error::Parse { file: src.into(), message: e.to_string() })?;
    let bad = |element: String, message: String| Error::Element { file: src.into(), element, message };
    let features =
        doc.get("features").and_then(Value::as_array).ok_or_else(|| bad("features".into(), "missing".into()))?;
    let mut g = Graph { floors: vec![Floor { name: "0".into(), elevation_m: 0.0 }], ..Graph::default() };
    let mut index: BTreeMap<i64, usize> = BTreeMap::new();
    let mut directed: Vec<(i64, i64, Option<f64>, usize)> = Vec::new();
    for (k, f) in features.iter().enumerate() {
        let props = f.get("properties").unwrap_or(&Value::Null);
        let geom = f.get("geometry").and_then(|g| g.get("type")).and_then(Value::as_str).unwrap_or("");
        let int = |key: &str| props.get(key).and_then(Value::as_i64);
        match geom {
            "Point" => {
                let id = int("id").ok_or_else(|| bad(format!("feature {k}"), "node without an integer id".into()))?;
                let c = f["geometry"].get("coordinates").and_then(Value::as_array);
                let xy = c.and_then(|c| Some([c.first()?.as_f64()?, c.get(1)?.as_f64()?]));
                let position = xy.ok_or_else(|| bad(format!("node {id}"), "coordinates are not [x, y]".into()))?;
                index.insert(id, g.nodes.len());
                g.nodes.push(Node { id, floor: FloorId(0), position, kind: NodeKind::Ordinary, name: None });
            }
            "LineString" | "MultiLineString" => {
                let (Some(a), Some(b)) = (int("startid"), int("endid")) else {
                    return Err(bad(format!("feature {k}"), "edge without startid/endid".into()));
                };
                let speed = props.get("metadata").and_then(|m| m.get("speed_limit")).and_then(Value::as_f64);
                directed.push((a, b, speed, k));
            }
            _ => {}
        }
    }
    let mut seen: BTreeMap<(i64, i64), usize> = BTreeMap::new();
    for (a, b, speed_limit, k) in directed {
        let (Some(&from), Some(&to)) = (index.get(&a), index.get(&b)) else {
            let missing = if index.contains_key(&a) { b } else { a };
            return Err(bad(
                format!("edge feature {k}"),
                format!("names node {missing}, which the file does not have"),
            ));
        };
        if let Some(&e) = seen.get(&(b, a)) {
            g.edges[e].bidirectional = true;
            continue;
        }
        if seen.contains_key(&(a, b)) {
            continue;
        }
        seen.insert((a, b), g.edges.len());
        g.edges.push(Edge { from, to, bidirectional: false, speed_limit });
    }
    let degree: Vec<usize> = g.incidence().iter().map(Vec::len).collect();
    for (n, d) in g.nodes.iter_mut().zip(degree) {
        n.kind = match d {
            0 | 1 => NodeKind::EndPoint,
            2 => NodeKind::Ordinary,
            d => NodeKind::Intersection { branches: d },
        };
    }
    Ok(g)
}
