//! The drivable region (seed paper IV.C.2, Fig. 8, eq. 11): a square obstacle grid
//! around the robot from its 2D laser returns, every obstacle cell expanded by the cost of
//! eq. (11) within a radius ε, and the cells that rays from the robot's centre reach before
//! the expanded area. The boarding task reads it twice: `r_max < γ` is "aboard and door
//! closed", and the region's point nearest the elevator is the boarding goal.

use crate::error::{Error, Result};
use serde::Deserialize;

/// Grid, expansion and boarding settings (the paper's values where it gives them).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DrivableOptions {
    /// Side of the square grid centred on the robot (m). Paper: 5 m × 5 m.
    pub size_m: f64,
    /// Cell side (m). Paper: 0.05 m.
    pub cell_m: f64,
    /// Expansion radius ε of eq. (11) (m). The paper gives no value; the default is the
    /// half width of its 0.6 m base, so the region holds the places the robot's centre can
    /// take without touching what the lasers see.
    pub epsilon_m: f64,
    /// The weight `w` of eq. (11).
    pub weight: f64,
    /// `γ` of the boarded test (m): aboard with the door closed when `r_max` is below it.
    /// The paper gives no value; the default lies between a closed car's `r_max` (about
    /// 1.1 m in a 2 m × 2.2 m car with ε = 0.3 m) and what an open door lets out (beyond
    /// 2 m: the rays reach the hall).
    pub boarded_gamma_m: f64,
}

impl Default for DrivableOptions {
    fn default() -> Self {
        DrivableOptions { size_m: 5.0, cell_m: 0.05, epsilon_m: 0.3, weight: 1.0, boarded_gamma_m: 1.5 }
    }
}

/// Most cells per side a grid may have (a 100 m grid of 5 cm cells).
const MAX_SIDE_CELLS: usize = 2000;

impl DrivableOptions {
    /// Checks the values.
    pub fn validate(&self) -> Result<usize> {
        let bad = |name, value: f64, expected| Err(Error::Setting { name, value: value.to_string(), expected });
        if !(self.cell_m.is_finite() && self.cell_m > 0.0) {
            return bad("cell_m", self.cell_m, "a positive cell side (m)");
        }
        if !(self.size_m.is_finite() && self.size_m >= self.cell_m) {
            return bad("size_m", self.size_m, "a grid side of at least one cell (m)");
        }
        let n = (self.size_m / self.cell_m).round() as usize;
        if n > MAX_SIDE_CELLS {
            return bad("size_m", self.size_m, "at most 2000 cells per side");
        }
        if !(self.epsilon_m.is_finite() && self.epsilon_m >= 0.0 && self.epsilon_m <= self.size_m) {
            return bad("epsilon_m", self.epsilon_m, "a radius from 0 to the grid's side (m)");
        }
        if !(self.weight.is_finite() && self.weight > 0.0) {
            return bad("weight", self.weight, "a positive weight");
        }
        if !(self.boarded_gamma_m.is_finite() && self.boarded_gamma_m > 0.0) {
            return bad("boarded_gamma_m", self.boarded_gamma_m, "a positive distance (m)");
        }
        Ok(n)
    }
}

/// The obstacle grid with its eq. (11) cost, robot-centred (base frame: x forward, y left).
#[derive(Clone, Debug, PartialEq)]
pub struct CostGrid {
    /// Cells per side.
    pub side: usize,
    /// Cell side (m).
    pub cell_m: f64,
    /// Cost of each cell, row by row from the lowest y (`iy * side + ix`).
    pub cost: Vec<f32>,
    /// Cells that hold a laser return.
    pub obstacle: Vec<bool>,
}

impl CostGrid {
    /// The cell holding base-frame point `p`, if inside the grid.
    pub fn cell_of(&self, p: [f64; 2]) -> Option<usize> {
        let half = self.side as f64 * self.cell_m / 2.0;
        let (fx, fy) = ((p[0] + half) / self.cell_m, (p[1] + half) / self.cell_m);
        let inside = fx >= 0.0 && fy >= 0.0 && fx < self.side as f64 && fy < self.side as f64;
        inside.then(|| fy as usize * self.side + fx as usize)
    }

    /// The centre of cell `i` (base frame, m).
    pub fn center(&self, i: usize) -> [f64; 2] {
        let half = self.side as f64 * self.cell_m / 2.0;
        let (ix, iy) = (i % self.side, i / self.side);
        [(ix as f64 + 0.5) * self.cell_m - half, (iy as f64 + 0.5) * self.cell_m - half]
    }

    /// Whether cell `i` is a return or within the expanded area around one.
    pub fn blocked(&self, i: usize) -> bool {
        self.obstacle[i] || self.cost[i] > 0.0
    }
}

/// The drivable region and what it was made from.
#[derive(Clone, Debug, PartialEq)]
pub struct DrivableRegion {
    /// The cost grid.
    pub grid: CostGrid,
    /// The region's cells (same indexing as the grid).
    pub cells: Vec<bool>,
    /// Its boundary: each ray's last free cell centre, counter-clockwise (base frame, m).
    pub boundary: Vec<[f64; 2]>,
    /// The largest distance from the robot's centre to the boundary (m).
    pub r_max_m: f64,
    gamma_m: f64,
}

impl DrivableRegion {
    /// Whether base-frame point `p` lies in the region.
    pub fn contains(&self, p: [f64; 2]) -> bool {
        self.grid.cell_of(p).is_some_and(|i| self.cells[i])
    }

    /// The paper's boarded test: `r_max < γ`, the robot is aboard and the door closed.
    pub fn boarded(&self) -> bool {
        self.r_max_m < self.gamma_m
    }

    /// The region's cell centre nearest to `p` (the boarding goal for `p` = `P_elev` or
    /// `P_reflected_robot`); `None` for an empty region.
    pub fn nearest(&self, p: [f64; 2]) -> Option<[f64; 2]> {
        let d = |q: [f64; 2]| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
        (0..self.cells.len())
            .filter(|&i| self.cells[i])
            .map(|i| self.grid.center(i))
            .min_by(|a, b| d(*a).total_cmp(&d(*b)))
    }

    /// Cells in the region.
    pub fn area_cells(&self) -> usize {
        self.cells.iter().filter(|c| **c).count()
    }
}

/// The drivable region around the robot from laser returns `points` (base frame, m; both
/// scanners' returns together, each moved by its mount).
pub fn drivable_region(points: &[[f64; 2]], o: &DrivableOptions) -> Result<DrivableRegion> {
    let side = o.validate()?;
    let grid = cost_grid(points, side, o);
    // Rays to every border cell, counter-clockwise from the lower left corner.
    let mut border = Vec::with_capacity(4 * side);
    border.extend((0..side).map(|ix| (ix, 0)));
    border.extend((1..side).map(|iy| (side - 1, iy)));
    border.extend((0..side.saturating_sub(1)).rev().map(|ix| (ix, side - 1)));
    border.extend((1..side.saturating_sub(1)).rev().map(|iy| (0, iy)));
    let mut cells = vec![false; side * side];
    let mut boundary: Vec<[f64; 2]> = Vec::with_capacity(border.len());
    let mut r_max_m = 0.0f64;
    let center = grid.cell_of([0.0, 0.0]).unwrap_or(side / 2 * side + side / 2);
    let (cx, cy) = ((center % side) as i64, (center / side) as i64);
    if !grid.blocked(center) {
        for &(tx, ty) in &border {
            let mut last = center;
            for i in line(cx, cy, tx as i64, ty as i64, side) {
                if grid.blocked(i) {
                    break;
                }
                cells[i] = true;
                last = i;
            }
            let c = grid.center(last);
            r_max_m = r_max_m.max(c[0].hypot(c[1]));
            if boundary.last() != Some(&c) {
                boundary.push(c);
            }
        }
    }
    Ok(DrivableRegion { grid, cells, boundary, r_max_m, gamma_m: o.boarded_gamma_m })
}

/// The obstacle cells of `points` and the eq. (11) cost around them.
fn cost_grid(points: &[[f64; 2]], side: usize, o: &DrivableOptions) -> CostGrid {
    let mut grid =
        CostGrid { side, cell_m: o.cell_m, cost: vec![0.0; side * side], obstacle: vec![false; side * side] };
    let mut occupied = Vec::new();
    for p in points.iter().filter(|p| p[0].is_finite() && p[1].is_finite()) {
        if let Some(i) = grid.cell_of(*p)
            && !grid.obstacle[i]
        {
            grid.obstacle[i] = true;
            occupied.push(i);
        }
    }
    // The expansion's stencil once: offsets within ε (a disc, Fig. 8's "radius ε") and
    // their eq. (11) term w·√((ε − |Δx|)² + (ε − |Δy|)²). The paper writes the terms per
    // axis, so a cell ε away along an axis still costs w·ε while one ε away on a diagonal
    // lies outside the disc: the disc decides the area, eq. (11) the cost inside it.
    let eps = o.epsilon_m;
    let r = (eps / o.cell_m + 1e-9).floor() as i64;
    let mut stencil = Vec::new();
    for dy in -r..=r {
        for dx in -r..=r {
            let (ex, ey) = (dx as f64 * o.cell_m, dy as f64 * o.cell_m);
            if ex * ex + ey * ey <= eps * eps + 1e-12 {
                let term = o.weight * ((eps - ex.abs()).powi(2) + (eps - ey.abs()).powi(2)).sqrt(); // eq. (11)
                stencil.push((dx, dy, term as f32));
            }
        }
    }
    let n = side as i64;
    for &k in &occupied {
        let (kx, ky) = ((k % side) as i64, (k / side) as i64);
        for &(dx, dy, term) in &stencil {
            let (x, y) = (kx + dx, ky + dy);
            if x >= 0 && y >= 0 && x < n && y < n {
                grid.cost[(y * n + x) as usize] += term;
            }
        }
    }
    grid
}

/// The cells of the segment from `(x0, y0)` to `(x1, y1)` (Bresenham), as grid indices.
fn line(x0: i64, y0: i64, x1: i64, y1: i64, side: usize) -> impl Iterator<Item = usize> {
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = ((x1 - x0).signum(), (y1 - y0).signum());
    let (mut x, mut y, mut err) = (x0, y0, dx + dy);
    let mut done = false;
    std::iter::from_fn(move || {
        if done {
            return None;
        }
        let here = (y * side as i64 + x) as usize;
        if x == x1 && y == y1 {
            done = true;
        } else {
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
        Some(here)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The returns of a closed box `[x0, y0, x1, y1]` (m), one every 2 cm.
    fn walls(r: [f64; 4]) -> Vec<[f64; 2]> {
        let mut p = Vec::new();
        let steps = |a: f64, b: f64| ((b - a) / 0.02).round() as usize;
        for i in 0..=steps(r[0], r[2]) {
            let x = r[0] + i as f64 * 0.02;
            p.extend([[x, r[1]], [x, r[3]]]);
        }
        for i in 0..=steps(r[1], r[3]) {
            let y = r[1] + i as f64 * 0.02;
            p.extend([[r[0], y], [r[2], y]]);
        }
        p
    }

    #[test]
    fn eq_11_sums_the_terms_of_every_obstacle_cell_within_epsilon() {
        let o = DrivableOptions::default();
        // One return at a cell centre: the cell costs w·√2·ε, a neighbour 2 cells along x
        // w·√((ε − 0.1)² + ε²), a cell ε along x w·ε, one beyond ε nothing.
        let g = cost_grid(&[[0.525, 0.525]], 100, &o);
        let at = |p: [f64; 2]| g.cost[g.cell_of(p).unwrap()] as f64;
        let eps = o.epsilon_m;
        assert!((at([0.525, 0.525]) - 2f64.sqrt() * eps).abs() < 1e-6);
        assert!((at([0.625, 0.525]) - ((eps - 0.1f64).powi(2) + eps * eps).sqrt()).abs() < 1e-6);
        assert!((at([0.825, 0.525]) - eps).abs() < 1e-6);
        assert_eq!(at([0.875, 0.525]), 0.0);
        // Outside the disc on the diagonal (0.25, 0.25) is 0.354 m away.
        assert_eq!(at([0.775, 0.775]), 0.0);
        // Two returns: their terms add.
        let g2 = cost_grid(&[[0.525, 0.525], [0.625, 0.525]], 100, &o);
        let c = g2.cost[g2.cell_of([0.575 + 0.0, 0.525]).unwrap()] as f64;
        let one = ((eps - 0.05f64).powi(2) + eps * eps).sqrt();
        assert!((c - 2.0 * one).abs() < 1e-5, "{c}");
    }

    #[test]
    fn in_a_closed_box_the_region_stops_epsilon_short_of_the_walls() {
        let o = DrivableOptions::default();
        // A 2 m × 2.2 m car around the robot, doors shut.
        let r = drivable_region(&walls([-1.0, -1.1, 1.0, 1.1]), &o).unwrap();
        assert!(r.contains([0.6, 0.0]) && r.contains([0.0, 0.75]));
        assert!(!r.contains([0.75, 0.0]) && !r.contains([0.0, 0.85]), "inside ε of the walls");
        assert!(!r.contains([1.5, 0.0]), "beyond the wall");
        // The farthest reach: the free box's corner, (0.7, 0.8) less half a cell.
        assert!((r.r_max_m - 0.7f64.hypot(0.8)).abs() < 0.08, "r_max {:.3}", r.r_max_m);
        assert!(r.boarded());
        // The boundary goes round the robot.
        assert!(r.boundary.len() > 20);
    }

    #[test]
    fn an_opening_lets_rays_out_and_a_person_shadows_what_is_behind() {
        let o = DrivableOptions::default();
        // The box with a 1 m door in its +x wall.
        let mut pts: Vec<[f64; 2]> =
            walls([-1.0, -1.1, 1.0, 1.1]).into_iter().filter(|p| !(p[0] > 0.99 && p[1].abs() < 0.5)).collect();
        let open = drivable_region(&pts, &o).unwrap();
        assert!(open.contains([1.6, 0.0]), "out through the door");
        assert!(!open.contains([1.5, 0.9]), "the wall beside the door");
        assert!(!open.boarded() && open.r_max_m > 2.0, "r_max {:.2}", open.r_max_m);
        // A person (a 0.25 m circle) in the doorway outside: nothing behind them.
        pts.extend((0..32).map(|i| {
            let a = i as f64 * std::f64::consts::TAU / 32.0;
            [1.8 + 0.25 * a.cos(), 0.25 * a.sin()]
        }));
        let shadow = drivable_region(&pts, &o).unwrap();
        assert!(!shadow.contains([2.4, 0.0]), "behind the person");
        assert!(shadow.contains([1.1, 0.0]) && !shadow.contains([1.4, 0.0]));
        // The goal nearest a point in the car's doorway is in the region.
        let g = open.nearest([1.0, 0.0]).expect("goal");
        assert!(open.contains(g) && (g[0] - 1.0).abs() < 0.05 && g[1].abs() < 0.05, "{g:?}");
    }

    #[test]
    fn no_returns_is_all_drivable_and_bad_settings_are_errors() {
        let r = drivable_region(&[], &DrivableOptions::default()).unwrap();
        assert_eq!(r.area_cells(), 100 * 100);
        assert!(r.r_max_m > 3.4);
        // A return under the robot: no region at all.
        assert_eq!(drivable_region(&[[0.01, 0.01]], &DrivableOptions::default()).unwrap().area_cells(), 0);
        let bad = |o: DrivableOptions| drivable_region(&[], &o).unwrap_err().to_string();
        assert!(bad(DrivableOptions { cell_m: 0.0, ..Default::default() }).contains("cell_m"));
        assert!(bad(DrivableOptions { size_m: 1e6, ..Default::default() }).contains("size_m"));
        assert!(bad(DrivableOptions { epsilon_m: f64::NAN, ..Default::default() }).contains("epsilon_m"));
        assert!(bad(DrivableOptions { weight: -1.0, ..Default::default() }).contains("weight"));
        // Non-finite returns are skipped.
        assert_eq!(drivable_region(&[[f64::NAN, 0.0]], &DrivableOptions::default()).unwrap().area_cells(), 10_000);
    }
}
