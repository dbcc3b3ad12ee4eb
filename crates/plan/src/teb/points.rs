//! Obstacle points bucketed into square cells once per cycle, so that association and the
//! footprint checks look at the few points near a pose rather than all of them.
//!
//! The cells are a dense array over the points' bounding box (a counting sort: no hashing
//! in the queries, which run tens of thousands of times a cycle), each bucket in input
//! order, so a query's points come in the same order every time (cells row by row).

/// Cell size (m): about the footprint's radius, so a query touches 3 × 3 cells.
const CELL_M: f64 = 0.5;

/// Most cells of the array; a bounding box larger than this many 0.5 m cells (a stray
/// point kilometres away) gets coarser cells instead.
const MAX_CELLS: f64 = 262_144.0;

/// Points bucketed by cell, each bucket in input order (queries are deterministic).
#[derive(Debug, Default)]
pub(crate) struct PointGrid<'a> {
    points: &'a [[f64; 2]],
    cell_m: f64,
    /// Key of the array's first cell.
    lo: [i64; 2],
    /// Cells along x and y.
    dims: [usize; 2],
    /// Bucket `c` (= ix·ny + iy) is `index[start[c]..start[c + 1]]`.
    start: Vec<u32>,
    index: Vec<u32>,
}

impl<'a> PointGrid<'a> {
    pub(crate) fn new(points: &'a [[f64; 2]]) -> PointGrid<'a> {
        let finite = |p: &[f64; 2]| p[0].is_finite() && p[1].is_finite();
        let (mut min, mut max) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in points.iter().filter(|p| finite(p)) {
            for a in 0..2 {
                min[a] = min[a].min(p[a]);
                max[a] = max[a].max(p[a]);
            }
        }
        if min[0] > max[0] {
            return PointGrid { points, cell_m: CELL_M, ..PointGrid::default() };
        }
        let area = ((max[0] - min[0]) / CELL_M + 1.0) * ((max[1] - min[1]) / CELL_M + 1.0);
        let cell_m = if area > MAX_CELLS { CELL_M * (area / MAX_CELLS).sqrt() * 1.01 } else { CELL_M };
        let key = |v: f64| (v / cell_m).floor() as i64;
        let lo = [key(min[0]), key(min[1])];
        let dims = [(key(max[0]) - lo[0] + 1) as usize, (key(max[1]) - lo[1] + 1) as usize];
        let cell = |p: &[f64; 2]| (key(p[0]) - lo[0]) as usize * dims[1] + (key(p[1]) - lo[1]) as usize;
        let mut start = vec![0u32; dims[0] * dims[1] + 1];
        for p in points.iter().filter(|p| finite(p)) {
            start[cell(p) + 1] += 1;
        }
        for c in 1..start.len() {
            start[c] += start[c - 1];
        }
        let mut fill = start.clone();
        let mut index = vec![0u32; start[start.len() - 1] as usize];
        for (i, p) in points.iter().enumerate().filter(|(_, p)| finite(p)) {
            let c = cell(p);
            index[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        PointGrid { points, cell_m, lo, dims, start, index }
    }

    /// Every point in the cells that overlap the square of half-side `r` round `c`.
    pub(crate) fn near(&self, c: [f64; 2], r: f64) -> impl Iterator<Item = [f64; 2]> + '_ {
        self.near_indexed(c, r).map(|(_, p)| p)
    }

    /// The same, with each point's index in the input.
    pub(crate) fn near_indexed(&self, c: [f64; 2], r: f64) -> impl Iterator<Item = (usize, [f64; 2])> + '_ {
        // Cell ranges clamped to the array (cells outside it hold nothing); an empty
        // range when the square misses it or the query is not finite.
        let span = |a: usize| -> (usize, usize) {
            let (lo, hi) = ((c[a] - r) / self.cell_m, (c[a] + r) / self.cell_m);
            if !(lo.is_finite() && hi.is_finite()) || self.dims[a] == 0 {
                return (1, 0);
            }
            let first = (lo.floor() as i64 - self.lo[a]).max(0);
            let last = (hi.floor() as i64 - self.lo[a]).min(self.dims[a] as i64 - 1);
            if first > last { (1, 0) } else { (first as usize, last as usize) }
        };
        let ((x0, x1), (y0, y1)) = (span(0), span(1));
        let ny = self.dims[1];
        (x0..=x1)
            .flat_map(move |ix| {
                let (a, b) = (ix * ny + y0, ix * ny + y1 + 1);
                let (a, b) = if y0 <= y1 { (a, b) } else { (a, a) };
                self.start[a] as usize..self.start[b] as usize
            })
            .map(|k| {
                let i = self.index[k] as usize;
                (i, self.points[i])
            })
    }

    /// The points as given.
    pub(crate) fn points(&self) -> &'a [[f64; 2]] {
        self.points
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cells' answer is every point within the square (and more from the same cells),
    /// in input order within a cell; far, non-finite and empty inputs are safe.
    #[test]
    fn a_query_returns_every_point_of_its_square() {
        let mut pts: Vec<[f64; 2]> =
            (0..400).map(|i| [(i % 20) as f64 * 0.37 - 3.0, (i / 20) as f64 * 0.29 - 2.0]).collect();
        pts.push([f64::NAN, 1.0]);
        let g = PointGrid::new(&pts);
        for c in [[0.0, 0.0], [-3.0, -2.0], [4.0, 3.5], [10.0, 10.0]] {
            let r = 0.8;
            let got: Vec<usize> = g.near_indexed(c, r).map(|(i, _)| i).collect();
            for (i, p) in pts.iter().enumerate() {
                let inside = (p[0] - c[0]).abs() <= r && (p[1] - c[1]).abs() <= r;
                if inside {
                    assert!(got.contains(&i), "point {i} {p:?} within {r} of {c:?}");
                }
            }
            assert!(!got.contains(&400), "a non-finite point is in no cell");
        }
        assert_eq!(g.near([f64::NAN, 0.0], 1.0).count(), 0);
        assert_eq!(PointGrid::new(&[]).near([0.0, 0.0], 1.0).count(), 0);
        // A stray point far away: coarser cells, still every point found.
        let far = [[0.0, 0.0], [1e6, -1e6], [0.1, 0.1]];
        let g = PointGrid::new(&far);
        assert_eq!(g.near([0.0, 0.0], 0.5).count(), 2);
        assert_eq!(g.near([1e6, -1e6], 0.5).count(), 1);
    }
}
