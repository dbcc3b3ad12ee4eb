//! Import of Open-RMF traffic-editor maps (`*.building.yaml`) into a [`Graph`].
//!
//! Levels become floors (ordered by `elevation`); the vertices that lanes use become base
//! nodes, in metres in the level's own frame (pixel coordinates times the level's
//! `measurements` scale, image y flipped, when `coordinate_system` is `reference_image`);
//! lanes become edges (`bidirectional`, `speed_limit`). Vertices with `lift_cabin: <lift>`
//! are elevator nodes of that lift; `is_charger` marks a dock; other named vertices are
//! destinations; unnamed ones are end-points, ordinary nodes or intersections by degree.

use crate::error::{Error, Result};
use crate::graph::{Edge, Floor, FloorId, Graph, Node, NodeKind};
use serde_json::Value;
use std::collections::BTreeMap;

fn param<'a>(params: Option<&'a Value>, key: &str) -> Option<&'a Value> {
    params?.get(key)?.as_array()?.get(1)
}

/// Import settings.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RmfOptions {
    /// Metres per pixel for levels drawn on a reference image that carry no measurement
    /// (`None`: such a level is an error; the traffic editor's measurement tool adds one).
    pub scale_m_per_px: Option<f64>,
}

/// Reads a building map; `src` names it in errors. A level in image coordinates with lanes
/// but no measurement is an error (its pixels would be read as metres): see
/// [`import_rmf_with`] to give the scale.
pub fn import_rmf(text: &str, src: &str) -> Result<Graph> {
    import_rmf_with(text, src, &RmfOptions::default())
}

/// [`import_rmf`] with settings.
pub fn import_rmf_with(text: &str, src: &str, o: &RmfOptions) -> Result<Graph> {
    if let Some(s) = o.scale_m_per_px
        && !(s.is_finite() && s > 0.0)
    {
        return Err(Error::Element {
            file: src.into(),
            element: "scale".into(),
            message: format!("{s} m/px is not a positive scale"),
        });
    }
    let doc: Value =
        serde_saphyr::from_str(text).map_err(|e| Error::Parse { file: src.into(), message: e.to_string() })?;
    let bad = |element: String, message: &str| Error::Element { file: src.into(), element, message: message.into() };
    let image = doc.get("coordinate_system").and_then(Value::as_str).is_none_or(|c| c == "reference_image");
    let levels =
        doc.get("levels").and_then(Value::as_object).ok_or_else(|| bad("levels".into(), "missing or not a map"))?;
    let mut order: Vec<(&String, f64)> = Vec::new();
    for (name, l) in levels {
        let e = match l.get("elevation") {
            None => 0.0,
            Some(v) => v.as_f64().ok_or_else(|| bad(format!("level {name}"), "elevation is not a number"))?,
        };
        order.push((name, e));
    }
    order.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(b.0)));
    let mut g = Graph {
        floors: order.iter().map(|(n, e)| Floor { name: (*n).clone(), elevation_m: *e }).collect(),
        ..Graph::default()
    };
    for (k, (name, _)) in order.iter().enumerate() {
        let level = &levels[*name];
        let el = |what: String| format!("level {name} {what}");
        let empty = Vec::new();
        let vertices = level.get("vertices").and_then(Value::as_array).unwrap_or(&empty);
        let lanes = level.get("lanes").and_then(Value::as_array).unwrap_or(&empty);
        let xy = |i: usize| -> Result<[f64; 2]> {
            let v = vertices
                .get(i)
                .and_then(Value::as_array)
                .ok_or_else(|| bad(el(format!("vertex {i}")), "does not exist"))?;
            match (v.first().and_then(Value::as_f64), v.get(1).and_then(Value::as_f64)) {
                (Some(x), Some(y)) => Ok([x, y]),
                _ => Err(bad(el(format!("vertex {i}")), "x and y must be numbers")),
            }
        };
        // Scale: metres per pixel from the measurements (their mean).
        let mut scales = Vec::new();
        for (m, meas) in level.get("measurements").and_then(Value::as_array).unwrap_or(&empty).iter().enumerate() {
            let idx = |j: usize| meas.get(j).and_then(Value::as_u64).map(|v| v as usize);
            let (Some(a), Some(b)) = (idx(0), idx(1)) else {
                return Err(bad(el(format!("measurement {m}")), "needs two vertex indices"));
            };
            let metres = param(meas.get(2), "distance")
                .and_then(Value::as_f64)
                .ok_or_else(|| bad(el(format!("measurement {m}")), "no distance"))?;
            let (pa, pb) = (xy(a)?, xy(b)?);
            let px = ((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2)).sqrt();
            if px > 0.0 && metres > 0.0 {
                scales.push(metres / px);
            }
        }
        let scale = match (image, scales.is_empty(), o.scale_m_per_px) {
            (false, _, _) => 1.0,
            (true, false, _) => scales.iter().sum::<f64>() / scales.len() as f64,
            (true, true, Some(s)) => s,
            // Known after the lanes are checked (a lane's own error comes first).
            (true, true, None) => f64::NAN,
        };
        let flip = if image { -1.0 } else { 1.0 };
        let mut index: BTreeMap<usize, usize> = BTreeMap::new();
        let mut degree: BTreeMap<usize, usize> = BTreeMap::new();
        let mut edges = Vec::new();
        for (l, lane) in lanes.iter().enumerate() {
            let idx = |j: usize| lane.get(j).and_then(Value::as_u64).map(|v| v as usize);
            let (Some(a), Some(b)) = (idx(0), idx(1)) else {
                return Err(bad(el(format!("lane {l}")), "needs two vertex indices"));
            };
            for v in [a, b] {
                if v >= vertices.len() {
                    return Err(bad(
                        el(format!("lane {l}")),
                        &format!("names vertex {v}, the level has {}", vertices.len()),
                    ));
                }
                *degree.entry(v).or_default() += 1;
            }
            let params = lane.get(2);
            let bidirectional = param(params, "bidirectional").and_then(Value::as_bool).unwrap_or(false);
            let speed = param(params, "speed_limit").and_then(Value::as_f64).filter(|&s| s > 0.0);
            edges.push((a, b, bidirectional, speed));
        }
        if scale.is_nan() && !edges.is_empty() {
            return Err(bad(
                el("measurements".into()),
                "none: the level's pixels cannot be scaled to metres (add a measurement, or give the scale: --scale M_PER_PX)",
            ));
        }
        for &v in degree.keys() {
            let p = xy(v)?;
            let vert = vertices[v].as_array().expect("checked by xy");
            let name = vert.get(3).and_then(Value::as_str).filter(|s| !s.is_empty()).map(str::to_owned);
            let params = vert.get(4);
            let kind = if let Some(bank) = param(params, "lift_cabin").and_then(Value::as_str) {
                NodeKind::Elevator { bank: bank.to_owned(), car: bank.to_owned() }
            } else if param(params, "is_charger").and_then(Value::as_bool) == Some(true) {
                NodeKind::Dock
            } else if let Some(n) = &name {
                NodeKind::Destination { room: n.clone() }
            } else {
                match degree[&v] {
                    1 => NodeKind::EndPoint,
                    2 => NodeKind::Ordinary,
                    d => NodeKind::Intersection { branches: d },
                }
            };
            index.insert(v, g.nodes.len());
            g.nodes.push(Node {
                id: (k as i64 + 1) * 1_000_000 + v as i64,
                floor: FloorId(k as u16),
                position: [p[0] * scale, flip * p[1] * scale],
                kind,
                name,
            });
        }
        for (a, b, bidirectional, speed_limit) in edges {
            g.edges.push(Edge { from: index[&a], to: index[&b], bidirectional, speed_limit });
        }
    }
    if let Some(lifts) = doc.get("lifts").and_then(Value::as_object) {
        for (name, lift) in lifts {
            let floor_of = |key: &str| lift.get(key).and_then(Value::as_str).and_then(|f| g.floor(f));
            let served: Vec<FloorId> = match (floor_of("lowest_floor"), floor_of("highest_floor")) {
                (Some(lo), Some(hi)) => (lo.0..=hi.0).map(FloorId).collect(),
                _ => lift
                    .get("level_doors")
                    .and_then(Value::as_object)
                    .map(|m| m.keys().filter_map(|f| g.floor(f)).collect())
                    .unwrap_or_default(),
            };
            g.banks.insert(name.clone(), served);
        }
    }
    Ok(g)
}

/// Reads a building map file.
pub fn import_rmf_file(path: &std::path::Path) -> Result<Graph> {
    import_rmf_file_with(path, &RmfOptions::default())
}

/// [`import_rmf_file`] with settings.
pub fn import_rmf_file_with(path: &std::path::Path, o: &RmfOptions) -> Result<Graph> {
    let text = storey_cloud::read_text(path, storey_cloud::MAX_TEXT_BYTES)
        .map_err(|e| Error::Io { path: path.to_owned(), reason: e })?;
    import_rmf_with(&text, &path.display().to_string(), o)
}
