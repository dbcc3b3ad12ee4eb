//! Base steps turned into legs: dense paths on floors and rides between them.

use super::search::Step;
use super::{Leg, Planner, Route};

impl Planner {
    /// Position of interpolated dense node `d` in `edge_dense[e]`.
    pub(super) fn index_on_edge(&self, e: usize, d: usize) -> usize {
        self.edge_dense[e].iter().position(|&x| x as usize == d).unwrap_or(0)
    }

    /// The dense nodes between base node `end` of dense node `d`'s edge and `d`, from
    /// `end` to `d` (excluding `end`, including `d`), or with `leaving` from `d` to `end`
    /// (excluding `d`, including `end`); with the share of the edge covered and the edge.
    /// Empty for a base node.
    fn partial(&self, d: usize, end: usize, leaving: bool) -> (Vec<usize>, f64, usize) {
        let Some((e, s)) = self.dense.nodes[d].on_edge else { return (Vec::new(), 0.0, usize::MAX) };
        let along = &self.edge_dense[e];
        let i = self.index_on_edge(e, d);
        let (mut nodes, frac): (Vec<usize>, f64) = if end == self.graph.edges[e].from {
            (along[..=i].iter().map(|&x| x as usize).collect(), s)
        } else {
            (along[i..].iter().rev().map(|&x| x as usize).collect(), 1.0 - s)
        };
        if leaving {
            nodes.pop();
            nodes.reverse();
            nodes.push(end);
        }
        (nodes, frac, e)
    }

    /// Turns base steps into legs with dense paths; the start (dense node `from`) first
    /// drives to base node `first`, and the last step ends at base node `goal.0`, from
    /// where the goal (dense node `goal.1`) is reached along its edge.
    pub(super) fn legs(&self, from: usize, first: usize, steps: &[Step], goal: (usize, usize), total: f64) -> Route {
        let mut b = LegBuilder { planner: self, legs: Vec::new(), cur: None, at: from, length_m: 0.0 };
        let (nodes, frac, e) = self.partial(from, first, true);
        if !nodes.is_empty() {
            b.drive(nodes.into_iter(), frac * self.edge_length[e], frac * self.edge_time[e]);
        }
        for &step in steps {
            match step {
                Step::Drive { from, to, edge } => {
                    let along = &self.edge_dense[edge];
                    let nodes: Vec<usize> = if self.graph.edges[edge].from == from {
                        along.iter().map(|&x| x as usize).collect()
                    } else {
                        along.iter().rev().map(|&x| x as usize).collect()
                    };
                    b.drive(nodes.into_iter().chain([to]), self.edge_length[edge], self.edge_time[edge]);
                }
                Step::Ride { from, to } => {
                    b.legs.extend(b.cur.take());
                    let q = self.portal_of[from] as usize;
                    let bank = self.portal_bank[q] as usize;
                    let (fa, fb) = (self.graph.nodes[from].floor, self.graph.nodes[to].floor);
                    let h = self.graph.floors[fb.0 as usize].elevation_m - self.graph.floors[fa.0 as usize].elevation_m;
                    b.legs.push(Leg::Elevator {
                        bank: self.banks[bank].clone(),
                        from: fa,
                        to: fb,
                        entry: from,
                        exit: to,
                        time_s: self.models[bank].time_s(h),
                    });
                    b.at = to;
                }
            }
        }
        let (nodes, frac, e) = self.partial(goal.1, goal.0, false);
        if !nodes.is_empty() {
            b.drive(nodes.into_iter(), frac * self.edge_length[e], frac * self.edge_time[e]);
        }
        b.legs.extend(b.cur.take());
        Route { legs: b.legs, length_m: b.length_m, time_s: total }
    }
}

/// Collects floor legs from dense nodes driven through.
pub(super) struct LegBuilder<'a> {
    pub(super) planner: &'a Planner,
    pub(super) legs: Vec<Leg>,
    /// The floor leg being extended (always a `Leg::Floor`).
    pub(super) cur: Option<Leg>,
    /// The dense node the robot is at.
    pub(super) at: usize,
    pub(super) length_m: f64,
}

impl LegBuilder<'_> {
    pub(super) fn drive(&mut self, nodes: impl Iterator<Item = usize>, length_m: f64, time_s: f64) {
        let dense = &self.planner.dense.nodes;
        let at = &dense[self.at];
        let leg = self.cur.get_or_insert_with(|| Leg::Floor {
            floor: at.floor,
            path: vec![at.position],
            base_nodes: at.base.into_iter().collect(),
            length_m: 0.0,
            time_s: 0.0,
        });
        if let Leg::Floor { path, base_nodes, length_m: l, time_s: t, .. } = leg {
            for i in nodes {
                path.push(dense[i].position);
                base_nodes.extend(dense[i].base);
                self.at = i;
            }
            *l += length_m;
            *t += time_s;
        }
        self.length_m += length_m;
    }
}
