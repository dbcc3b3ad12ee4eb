//! The topological graph in OpenStreetMap terms (documented in `docs/osm-tagging.md`):
//! Simple Indoor Tagging where it fits (`level`, `highway=elevator`, `ref`, `name`,
//! `door`, `indoor`) and a small `storey:*` namespace for the rest (`storey:kind`,
//! `storey:branches`, `storey:bank`). Routable ways (`highway=corridor|footway|path|
//! service|local-way`, or `storey:edge=yes`) give the edges, one per consecutive node pair,
//! on the way's level. A node used on several levels (an elevator's topology node, as in
//! ROPOD's maps) becomes one graph node per level.

use crate::error::{Error, Result};
use crate::graph::{Edge, Floor, FloorId, Graph, Node, NodeKind};
use crate::osm::{OsmDoc, OsmNode, OsmWay, Pairs, tag};
use std::collections::BTreeMap;

/// WGS-84 equatorial radius (m) of the local projection.
const EARTH_RADIUS_M: f64 = 6_378_137.0;
/// Height of one level step when the map gives no elevations (m); the bundle manifest
/// overrides it.
pub const DEFAULT_LEVEL_HEIGHT_M: f64 = 3.5;
const ROUTABLE: [&str; 5] = ["corridor", "footway", "path", "service", "local-way"];

/// A local metric projection: equirectangular about an origin, accurate to millimetres
/// over a building. Stored in the bundle manifest so a JOSM edit lands where it was drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projection {
    /// Origin latitude (degrees).
    pub lat0: f64,
    /// Origin longitude (degrees).
    pub lon0: f64,
}

impl Projection {
    /// `(x east, y north)` in metres.
    pub fn to_xy(&self, lat: f64, lon: f64) -> [f64; 2] {
        let k = EARTH_RADIUS_M * std::f64::consts::PI / 180.0;
        [k * self.lat0.to_radians().cos() * (lon - self.lon0), k * (lat - self.lat0)]
    }

    /// Back to `(lat, lon)`.
    pub fn to_latlon(&self, p: [f64; 2]) -> (f64, f64) {
        let k = EARTH_RADIUS_M * std::f64::consts::PI / 180.0;
        (self.lat0 + p[1] / k, self.lon0 + p[0] / (k * self.lat0.to_radians().cos()))
    }
}

fn level_value(src: &str, what: &str, v: &str) -> Result<f64> {
    v.trim().parse().map_err(|_| Error::Element {
        file: src.into(),
        element: what.into(),
        message: format!("level `{v}` is not a number"),
    })
}

fn way_level<'a>(w: &'a OsmWay, nodes: &'a BTreeMap<i64, &OsmNode>) -> Option<&'a str> {
    tag(&w.tags, "level").or_else(|| w.nodes.first().and_then(|id| nodes.get(id)).and_then(|n| tag(&n.tags, "level")))
}

/// Builds the graph of an OSM document; `src` names it in errors. `projection` is the
/// bundle's (so positions land where they were drawn); without one the origin is the
/// centre of `<bounds>`, else of the graph's nodes.
pub fn graph_from_osm(doc: &OsmDoc, src: &str, projection: Option<Projection>) -> Result<(Graph, Projection)> {
    let nodes: BTreeMap<i64, &OsmNode> = doc.nodes.iter().map(|n| (n.id, n)).collect();
    let routable: Vec<&OsmWay> = doc
        .ways
        .iter()
        .filter(|w| tag(&w.attrs, "action") != Some("delete"))
        .filter(|w| {
            tag(&w.tags, "storey:edge") == Some("yes") || tag(&w.tags, "highway").is_some_and(|h| ROUTABLE.contains(&h))
        })
        .collect();
    // Floors: the levels routable ways use, numeric order.
    let mut levels: Vec<(f64, String)> = Vec::new();
    for w in &routable {
        let what = format!("way {}", w.id);
        let Some(l) = way_level(w, &nodes) else {
            return Err(Error::Element {
                file: src.into(),
                element: what,
                message: "routable way without a level".into(),
            });
        };
        let v = level_value(src, &what, l)?;
        if !levels.iter().any(|(_, n)| n == l) {
            levels.push((v, l.to_owned()));
        }
    }
    levels.sort_by(|a, b| a.0.total_cmp(&b.0));
    // A floor's name: the `level:ref` its ways carry (the building's own name, "L2"), else
    // the level number.
    let floors: Vec<Floor> = levels
        .iter()
        .map(|(v, n)| {
            let named = routable
                .iter()
                .find(|w| way_level(w, &nodes) == Some(n.as_str()))
                .and_then(|w| tag(&w.tags, "level:ref"));
            Floor { name: named.unwrap_or(n).to_owned(), elevation_m: v * DEFAULT_LEVEL_HEIGHT_M }
        })
        .collect();
    let proj = match projection.map(|p| (p.lat0, p.lon0)).or_else(|| {
        doc.bounds.as_ref().and_then(|b| {
            let f = |k: &str| tag(b, k).and_then(|v| v.parse::<f64>().ok());
            Some(((f("minlat")? + f("maxlat")?) / 2.0, (f("minlon")? + f("maxlon")?) / 2.0))
        })
    }) {
        Some((lat0, lon0)) => Projection { lat0, lon0 },
        None => {
            let used: Vec<&OsmNode> =
                routable.iter().flat_map(|w| w.nodes.iter()).filter_map(|id| nodes.get(id).copied()).collect();
            let n = used.len().max(1) as f64;
            Projection {
                lat0: used.iter().map(|o| o.lat).sum::<f64>() / n,
                lon0: used.iter().map(|o| o.lon).sum::<f64>() / n,
            }
        }
    };
    // Elevator banks: the `type=elevator` relation's `ref` naming its topology node, else
    // `storey:bank`, else the node id.
    let mut bank_of_node: BTreeMap<i64, String> = BTreeMap::new();
    for r in &doc.relations {
        if tag(&r.tags, "type") == Some("elevator") {
            let name = tag(&r.tags, "ref")
                .or_else(|| tag(&r.tags, "name"))
                .map_or_else(|| format!("relation {}", r.id), str::to_owned);
            for m in r.members.iter().filter(|m| m.kind == "node") {
                bank_of_node.insert(m.reference, name.clone());
            }
        }
    }
    let mut g = Graph { floors, ..Graph::default() };
    let mut index: BTreeMap<(i64, usize), usize> = BTreeMap::new();
    let mut pending = Vec::new();
    for w in &routable {
        let level = way_level(w, &nodes).expect("checked above");
        let f = levels.iter().position(|(_, n)| n == level).expect("collected above");
        let oneway = matches!(tag(&w.tags, "oneway"), Some("yes") | Some("1") | Some("true"));
        let mut prev: Option<usize> = None;
        for id in &w.nodes {
            let Some(o) = nodes.get(id) else {
                return Err(Error::Element {
                    file: src.into(),
                    element: format!("way {}", w.id),
                    message: format!("names node {id}, which the file does not have"),
                });
            };
            let at = *index.entry((*id, f)).or_insert_with(|| {
                g.nodes.push(Node {
                    id: *id,
                    floor: FloorId(f as u16),
                    position: proj.to_xy(o.lat, o.lon),
                    kind: NodeKind::Ordinary,
                    name: tag(&o.tags, "name").map(str::to_owned),
                });
                pending.push((g.nodes.len() - 1, *o));
                g.nodes.len() - 1
            });
            if let Some(p) = prev
                && p != at
            {
                g.edges.push(Edge { from: p, to: at, bidirectional: !oneway, speed_limit: None });
            }
            prev = Some(at);
        }
    }
    let degree: Vec<usize> = g.incidence().iter().map(Vec::len).collect();
    for (i, o) in pending {
        g.nodes[i].kind = kind_of(src, o, degree[i], &bank_of_node)?;
        if let NodeKind::Elevator { bank, .. } = &g.nodes[i].kind {
            let claimed = tag(&o.tags, "levels").unwrap_or("");
            let entry = g.banks.entry(bank.clone()).or_default();
            for l in claimed.split(';').map(str::trim).filter(|l| !l.is_empty()) {
                if let Some(k) = levels.iter().position(|(_, n)| n == l)
                    && !entry.contains(&FloorId(k as u16))
                {
                    entry.push(FloorId(k as u16));
                }
            }
            let own = g.nodes[i].floor;
            if !entry.contains(&own) {
                entry.push(own);
            }
            entry.sort();
        }
    }
    Ok((g, proj))
}

fn kind_of(src: &str, o: &OsmNode, degree: usize, banks: &BTreeMap<i64, String>) -> Result<NodeKind> {
    let bank = || {
        tag(&o.tags, "storey:bank")
            .map(str::to_owned)
            .or_else(|| banks.get(&o.id).cloned())
            .unwrap_or_else(|| format!("elevator {}", o.id))
    };
    let elevator = || {
        let bank = bank();
        let car = tag(&o.tags, "storey:car").map_or_else(|| bank.clone(), str::to_owned);
        NodeKind::Elevator { bank, car }
    };
    let room = || tag(&o.tags, "ref").map(str::to_owned);
    let bad = |m: String| Error::Element { file: src.into(), element: format!("node {}", o.id), message: m };
    Ok(match tag(&o.tags, "storey:kind") {
        Some("endpoint") => NodeKind::EndPoint,
        Some("ordinary") => NodeKind::Ordinary,
        Some("intersection") => {
            let b = tag(&o.tags, "storey:branches")
                .map_or(Ok(degree), |v| v.parse().map_err(|_| bad(format!("storey:branches `{v}` is not a count"))))?;
            NodeKind::Intersection { branches: b }
        }
        Some("elevator") => elevator(),
        Some("destination") => {
            NodeKind::Destination { room: room().ok_or_else(|| bad("destination without ref (room number)".into()))? }
        }
        Some("dock") => NodeKind::Dock,
        Some(other) => return Err(bad(format!("unknown storey:kind `{other}`"))),
        None if tag(&o.tags, "highway") == Some("elevator") => elevator(),
        None if tag(&o.tags, "amenity") == Some("charging_station") => NodeKind::Dock,
        None if room().is_some() => NodeKind::Destination { room: room().unwrap_or_default() },
        None => match degree {
            0 | 1 => NodeKind::EndPoint,
            2 => NodeKind::Ordinary,
            d => NodeKind::Intersection { branches: d },
        },
    })
}

/// `level` (the floor's index: Simple Indoor Tagging wants a number) and `level:ref`
/// (the building's own name for it).
fn level_tags(g: &Graph, f: FloorId) -> Pairs {
    let name = g.floors.get(f.0 as usize).map_or(String::new(), |fl| fl.name.clone());
    vec![("level".into(), f.0.to_string()), ("level:ref".into(), name)]
}

/// The graph as an OSM document (one two-node way per edge), for editing in JOSM; new
/// objects get negative ids as JOSM expects.
pub fn osm_from_graph(g: &Graph, proj: &Projection) -> OsmDoc {
    let mut doc = OsmDoc {
        root: vec![("version".into(), "0.6".into()), ("generator".into(), "storey".into())],
        ..OsmDoc::default()
    };
    let mut next = -1i64;
    let mut id_of = Vec::with_capacity(g.nodes.len());
    for n in &g.nodes {
        let id = if n.id < 0 || doc.nodes.iter().any(|o| o.id == n.id) {
            next -= 1;
            next
        } else {
            n.id
        };
        id_of.push(id);
        let (lat, lon) = proj.to_latlon(n.position);
        let mut tags: Pairs = level_tags(g, n.floor);
        let (kind, extra): (&str, Pairs) = match &n.kind {
            NodeKind::EndPoint => ("endpoint", vec![]),
            NodeKind::Ordinary => ("ordinary", vec![]),
            NodeKind::Intersection { branches } => {
                ("intersection", vec![("storey:branches".into(), branches.to_string())])
            }
            NodeKind::Elevator { bank, car } => (
                "elevator",
                vec![
                    ("highway".into(), "elevator".into()),
                    ("storey:bank".into(), bank.clone()),
                    ("storey:car".into(), car.clone()),
                ],
            ),
            NodeKind::Destination { room } => ("destination", vec![("ref".into(), room.clone())]),
            NodeKind::Dock => ("dock", vec![]),
        };
        tags.push(("storey:kind".into(), kind.into()));
        tags.extend(extra);
        if let Some(name) = &n.name {
            tags.push(("name".into(), name.clone()));
        }
        doc.nodes.push(OsmNode { id, lat, lon, attrs: vec![], tags });
    }
    for e in &g.edges {
        next -= 1;
        let mut tags: Pairs = vec![("highway".into(), "corridor".into()), ("storey:edge".into(), "yes".into())];
        tags.extend(level_tags(g, g.nodes[e.from].floor));
        if !e.bidirectional {
            tags.push(("oneway".into(), "yes".into()));
        }
        doc.ways.push(OsmWay { id: next, nodes: vec![id_of[e.from], id_of[e.to]], attrs: vec![], tags });
    }
    doc
}
