//! Obstacle points hashed into square cells once per cycle, so that association and the
//! footprint checks look at the few points near a pose rather than all of them.

use std::collections::HashMap;

/// Cell size (m): about the footprint's radius, so a query touches 3 × 3 cells.
const CELL_M: f64 = 0.5;

/// Points bucketed by cell, each bucket in input order (queries are deterministic).
#[derive(Debug, Default)]
pub(crate) struct PointGrid<'a> {
    points: &'a [[f64; 2]],
    cells: HashMap<(i64, i64), Vec<u32>>,
}

fn key(p: [f64; 2]) -> (i64, i64) {
    ((p[0] / CELL_M).floor() as i64, (p[1] / CELL_M).floor() as i64)
}

impl<'a> PointGrid<'a> {
    pub(crate) fn new(points: &'a [[f64; 2]]) -> PointGrid<'a> {
        let mut cells: HashMap<(i64, i64), Vec<u32>> = HashMap::new();
        for (i, p) in points.iter().enumerate() {
            if p[0].is_finite() && p[1].is_finite() {
                cells.entry(key(*p)).or_default().push(i as u32);
            }
        }
        PointGrid { points, cells }
    }

    /// Every point in the cells that overlap the square of half-side `r` round `c`.
    pub(crate) fn near(&self, c: [f64; 2], r: f64) -> impl Iterator<Item = [f64; 2]> + '_ {
        self.near_indexed(c, r).map(|(_, p)| p)
    }

    /// The same, with each point's index in the input.
    pub(crate) fn near_indexed(&self, c: [f64; 2], r: f64) -> impl Iterator<Item = (usize, [f64; 2])> + '_ {
        let (lo, hi) = (key([c[0] - r, c[1] - r]), key([c[0] + r, c[1] + r]));
        (lo.0..=hi.0)
            .flat_map(move |i| (lo.1..=hi.1).map(move |j| (i, j)))
            .filter_map(|k| self.cells.get(&k))
            .flatten()
            .map(|&i| (i as usize, self.points[i as usize]))
    }

    /// The points as given.
    pub(crate) fn points(&self) -> &'a [[f64; 2]] {
        self.points
    }
}
