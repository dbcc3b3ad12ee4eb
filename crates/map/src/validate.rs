//! Checks a graph the way a person editing it in JOSM needs: every message names the
//! node ids involved.

use crate::graph::{FloorId, Graph, NodeKind};
use std::collections::BTreeMap;

/// Problems found, as sentences naming node ids.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Report {
    /// The graph cannot be used as it is.
    pub errors: Vec<String>,
    /// Suspicious but usable.
    pub warnings: Vec<String>,
}

/// Checks `g`: components, branch counts, end-points, elevator banks and cars, room numbers
/// and edges across floors.
pub fn validate(g: &Graph) -> Report {
    let mut r = Report::default();
    if g.nodes.is_empty() {
        r.errors.push(format!("the graph has no nodes ({} floors): nothing to route on", g.floors.len()));
    }
    let inc = g.incidence();
    let id = |i: usize| g.nodes[i].id;
    let comps = g.components();
    if comps.len() > 1 {
        for (k, c) in comps.iter().enumerate().skip(1) {
            let ids: Vec<String> = c.iter().take(8).map(|&i| id(i).to_string()).collect();
            let more = if c.len() > 8 { format!(" and {} more", c.len() - 8) } else { String::new() };
            r.warnings.push(format!(
                "component {} of {} ({} nodes: {}{more}) is not connected to the component of node {}",
                k + 1,
                comps.len(),
                c.len(),
                ids.join(", "),
                id(comps[0][0])
            ));
        }
    }
    for (i, n) in g.nodes.iter().enumerate() {
        let degree = inc[i].len();
        match &n.kind {
            NodeKind::Intersection { branches } if *branches != degree => {
                r.errors.push(format!("node {}: intersection with {branches} branches has {degree} edges", n.id))
            }
            NodeKind::EndPoint if degree > 1 => {
                r.errors.push(format!("node {}: end-point with {degree} edges (one expected)", n.id))
            }
            NodeKind::Ordinary if degree != 2 => {
                r.warnings.push(format!("node {}: ordinary node with {degree} edges (two expected)", n.id))
            }
            _ => {}
        }
        if degree == 0 {
            r.warnings.push(format!("node {}: no edges", n.id));
        }
    }
    for (bank, floors) in &g.banks {
        for f in floors {
            let has = g
                .nodes
                .iter()
                .any(|n| n.floor == *f && matches!(&n.kind, NodeKind::Elevator { bank: b, .. } if b == bank));
            if !has {
                let name = g.floors.get(f.0 as usize).map_or("?", |fl| fl.name.as_str());
                r.errors.push(format!("elevator bank {bank} claims floor {name} but has no elevator node there"));
            }
        }
    }
    for n in &g.nodes {
        if let NodeKind::Elevator { bank, .. } = &n.kind
            && !g.banks.contains_key(bank)
        {
            r.warnings.push(format!("node {}: elevator of bank {bank}, which no bank entry declares", n.id));
        }
    }
    // A car stops once per floor, belongs to one bank, and has a hall to wait at.
    let mut stops: BTreeMap<(&str, FloorId), Vec<i64>> = BTreeMap::new();
    let mut bank_of_car: BTreeMap<&str, &str> = BTreeMap::new();
    for (i, n) in g.nodes.iter().enumerate() {
        let NodeKind::Elevator { bank, car } = &n.kind else { continue };
        stops.entry((car.as_str(), n.floor)).or_default().push(n.id);
        match bank_of_car.insert(car.as_str(), bank.as_str()) {
            Some(other) if other != bank => {
                r.errors.push(format!("node {}: car {car} is of bank {bank} here and of bank {other} elsewhere", n.id))
            }
            _ => {}
        }
        if g.hall_of(i).is_none() && !inc[i].is_empty() {
            r.warnings.push(format!("node {}: car {car}'s stop has no hall (no neighbour on its floor)", n.id));
        }
    }
    for ((car, f), ids) in stops.iter().filter(|(_, v)| v.len() > 1) {
        let name = g.floors.get(f.0 as usize).map_or("?", |fl| fl.name.as_str());
        let ids: Vec<String> = ids.iter().map(|i| i.to_string()).collect();
        r.errors.push(format!(
            "car {car} has several stops on floor {name}: nodes {} (tag each car's stops with its storey:car)",
            ids.join(", ")
        ));
    }
    let mut rooms: BTreeMap<&str, Vec<i64>> = BTreeMap::new();
    for n in &g.nodes {
        if let NodeKind::Destination { room } = &n.kind {
            rooms.entry(room.as_str()).or_default().push(n.id);
        }
    }
    for (room, ids) in rooms.iter().filter(|(_, v)| v.len() > 1) {
        let ids: Vec<String> = ids.iter().map(|i| i.to_string()).collect();
        r.errors.push(format!("room {room} is the destination of several nodes: {}", ids.join(", ")));
    }
    for e in &g.edges {
        let (a, b) = (&g.nodes[e.from], &g.nodes[e.to]);
        if a.floor != b.floor {
            r.errors.push(format!("edge {} - {} crosses floors outside an elevator", a.id, b.id));
        }
    }
    r
}
