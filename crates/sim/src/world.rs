//! The static geometry of a building, compiled from its spec: per floor, vertical wall
//! segments and boxes in a 2D uniform grid, the floor and ceiling planes, the elevator
//! shafts (mirror car walls above a kick plate, landing doors), rooms, the dock and the
//! shared stairwell areas.

use crate::spec::{BuildingSpec, Side};

/// Height of the non-reflective kick plate under a car's mirror walls (m). The 2D lasers,
/// mounted below it, see the car walls as plain walls (paper IV.C.2).
pub const KICK_PLATE_M: f64 = 0.3;
/// Grid cell of the ray-casting grid (m).
pub const CELL_M: f64 = 0.5;

/// A vertical wall quad between `a` and `b`, from `z0` to `z1` (building frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// One end.
    pub a: [f64; 2],
    /// The other end.
    pub b: [f64; 2],
    /// Bottom (m).
    pub z0: f64,
    /// Top (m).
    pub z1: f64,
    /// Above this height the wall is a mirror (`INFINITY`: not a mirror).
    pub mirror_from: f64,
    /// Polished metal: a mirror to the cameras, a plain surface to the lasers (the
    /// landing doors of a mirror bank).
    pub polished: bool,
}

/// An axis-aligned box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Minimum corner.
    pub min: [f64; 3],
    /// Maximum corner.
    pub max: [f64; 3],
}

/// A room of a floor.
#[derive(Clone, Debug, PartialEq)]
pub struct Room {
    /// Room number ("204").
    pub number: String,
    /// `[xmin, ymin, xmax, ymax]`.
    pub rect: [f64; 4],
    /// Centre of the doorway.
    pub door: [f64; 2],
    /// Unit normal of the doorway, pointing out of the room.
    pub out: [f64; 2],
}

/// A car's door on one floor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CarDoor {
    /// Side of the car.
    pub side: Side,
    /// Door centre.
    pub center: [f64; 2],
    /// Unit normal of the door, pointing out of the car.
    pub out: [f64; 2],
    /// Door ends.
    pub ends: [[f64; 2]; 2],
    /// Width (m).
    pub width: f64,
}

/// An elevator car's shaft.
#[derive(Clone, Debug, PartialEq)]
pub struct Car {
    /// Name.
    pub name: String,
    /// Index of its bank in [`World::banks`].
    pub bank: usize,
    /// Interior `[xmin, ymin, xmax, ymax]`.
    pub rect: [f64; 4],
    /// The door on each floor (indexed by floor; the car's default where it does not stop).
    pub doors: Vec<CarDoor>,
    /// Floors served (indices).
    pub floors: Vec<usize>,
}

impl Car {
    /// The door on floor `k`.
    pub fn door(&self, k: usize) -> &CarDoor {
        &self.doors[k.min(self.doors.len() - 1)]
    }
}

/// An elevator bank.
#[derive(Clone, Debug, PartialEq)]
pub struct Bank {
    /// Name.
    pub name: String,
    /// Its cars (indices into [`World::cars`]).
    pub cars: Vec<usize>,
    /// Floors served.
    pub floors: Vec<usize>,
    /// Rated speed (m/s).
    pub speed_mps: f64,
    /// Acceleration (m/s²).
    pub accel_mps2: f64,
    /// Door opening (s).
    pub door_open_s: f64,
    /// Door dwell (s).
    pub door_dwell_s: f64,
    /// Door closing (s).
    pub door_close_s: f64,
    /// People a car may carry.
    pub capacity: u32,
}

/// A uniform 2D grid of item indices.
#[derive(Clone, Debug, Default)]
pub struct Grid {
    /// Lower corner.
    pub origin: [f64; 2],
    /// Cells along x and y.
    pub dims: [usize; 2],
    /// Offsets into `items` per cell (CSR, `dims[0] * dims[1] + 1` entries).
    pub start: Vec<u32>,
    /// Item ids: segments as `i`, boxes as `SEG_LIMIT + i`.
    pub items: Vec<u32>,
}

/// Box ids in the grid start here.
pub const BOX_BASE: u32 = 1 << 30;

/// One floor's static geometry.
#[derive(Clone, Debug)]
pub struct FloorGeom {
    /// Name.
    pub name: String,
    /// Floor plane (m).
    pub z0: f64,
    /// Ceiling plane (m).
    pub z1: f64,
    /// Walls.
    pub segments: Vec<Segment>,
    /// Boxes.
    pub boxes: Vec<Aabb>,
    /// The grid over both.
    pub grid: Grid,
    /// Rooms.
    pub rooms: Vec<Room>,
    /// Corridor centre lines.
    pub corridors: Vec<Vec<[f64; 2]>>,
    /// Stairwell rects (the shared structure).
    pub stairs: Vec<[f64; 4]>,
    /// Extent `[xmin, ymin, xmax, ymax]`.
    pub bounds: [f64; 4],
}

/// The dock.
#[derive(Clone, Debug, PartialEq)]
pub struct Dock {
    /// Floor index.
    pub floor: usize,
    /// Bay.
    pub rect: [f64; 4],
    /// Gate centre.
    pub gate: [f64; 2],
    /// Unit normal of the gate, pointing out of the bay.
    pub out: [f64; 2],
    /// Docked pose `[x, y, yaw rad]`.
    pub pose: [f64; 3],
}

/// The compiled building.
#[derive(Clone, Debug)]
pub struct World {
    /// The spec it came from.
    pub spec: BuildingSpec,
    /// Floors.
    pub floors: Vec<FloorGeom>,
    /// Cars.
    pub cars: Vec<Car>,
    /// Banks.
    pub banks: Vec<Bank>,
    /// Dock.
    pub dock: Option<Dock>,
}

fn side_line(r: &[f64; 4], side: Side) -> ([f64; 2], [f64; 2], [f64; 2]) {
    // (start corner, end corner, outward normal); "lower corner" = smaller coordinate.
    match side {
        Side::North => ([r[0], r[3]], [r[2], r[3]], [0.0, 1.0]),
        Side::South => ([r[0], r[1]], [r[2], r[1]], [0.0, -1.0]),
        Side::East => ([r[2], r[1]], [r[2], r[3]], [1.0, 0.0]),
        Side::West => ([r[0], r[1]], [r[0], r[3]], [-1.0, 0.0]),
    }
}

/// The length of `side` of `r` (m).
pub fn side_length(r: &[f64; 4], side: Side) -> f64 {
    let (p, q, _) = side_line(r, side);
    ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt()
}

/// The doorway of `side` of `r`: (centre, ends, outward normal). A doorway wider than the
/// side is the whole side (the spec's validation refuses one, naming it); its centre
/// stays where the doorway fits.
pub fn doorway(r: &[f64; 4], side: Side, width: f64, at: Option<f64>) -> ([f64; 2], [[f64; 2]; 2], [f64; 2]) {
    let (p, q, n) = side_line(r, side);
    let len = side_length(r, side);
    let u = if len > 0.0 { [(q[0] - p[0]) / len, (q[1] - p[1]) / len] } else { [0.0, 0.0] };
    let width = if width.is_finite() { width.clamp(0.0, len.max(0.0)) } else { 0.0 };
    let c = at.filter(|a| a.is_finite()).unwrap_or(len / 2.0).clamp(width / 2.0, (len - width / 2.0).max(width / 2.0));
    let at = |s: f64| [p[0] + u[0] * s, p[1] + u[1] * s];
    (at(c), [at(c - width / 2.0), at(c + width / 2.0)], n)
}

/// The four walls of `r` less a doorway on `side`.
fn rect_walls(r: &[f64; 4], door: Option<(Side, f64, Option<f64>)>) -> Vec<[[f64; 2]; 2]> {
    let sides = [Side::North, Side::South, Side::East, Side::West];
    let mut out = Vec::new();
    for s in sides {
        let (p, q, _) = side_line(r, s);
        match door {
            Some((ds, w, at)) if ds == s => {
                let (_, [d0, d1], _) = doorway(r, s, w, at);
                out.push([p, d0]);
                out.push([d1, q]);
            }
            _ => out.push([p, q]),
        }
    }
    out.retain(|[a, b]| (a[0] - b[0]).abs() + (a[1] - b[1]).abs() > 1e-6);
    out
}

fn boxed(rect: [f64; 4], z0: f64, h: f64) -> Aabb {
    Aabb { min: [rect[0], rect[1], z0], max: [rect[2], rect[3], z0 + h] }
}

/// Two flights of steps with a landing in a stairwell (door on `side`), as boxes.
fn stair_boxes(r: &[f64; 4], side: Side, z0: f64, height: f64) -> (Vec<Aabb>, Vec<[[f64; 2]; 2]>) {
    const RISE: f64 = 0.18;
    const RUN: f64 = 0.28;
    // Work in a local frame where the door is at v = len (north); map back after.
    let (u0, u1, v0, v1) = match side {
        Side::North | Side::South => (r[0], r[2], r[1], r[3]),
        Side::East | Side::West => (r[1], r[3], r[0], r[2]),
    };
    let flip = matches!(side, Side::South | Side::West);
    let to_world = |u: [f64; 2], v: [f64; 2]| -> [f64; 4] {
        let (va, vb) = if flip { (v0 + v1 - v[1], v0 + v1 - v[0]) } else { (v[0], v[1]) };
        match side {
            Side::North | Side::South => [u[0], va, u[1], vb],
            Side::East | Side::West => [va, u[0], vb, u[1]],
        }
    };
    let um = 0.5 * (u0 + u1);
    let top = v1 - 1.6;
    let bottom = v0 + 1.0;
    let n = (((top - bottom) / RUN).floor().max(0.0)) as usize;
    let mut boxes = Vec::new();
    let mut h = 0.0;
    for i in 0..n {
        h = ((i + 1) as f64 * RISE).min(height);
        let v = [top - (i + 1) as f64 * RUN, top - i as f64 * RUN];
        boxes.push(boxed(to_world([u0 + 0.1, um - 0.05], v), z0, h));
    }
    boxes.push(boxed(to_world([u0 + 0.1, u1 - 0.1], [v0 + 0.05, bottom]), z0, h));
    for i in 0..n {
        let hh = (h + (i + 1) as f64 * RISE).min(height);
        let v = [bottom + i as f64 * RUN, bottom + (i + 1) as f64 * RUN];
        boxes.push(boxed(to_world([um + 0.05, u1 - 0.1], v), z0, hh));
    }
    let mid = to_world([um - 0.05, um + 0.05], [bottom, top]);
    let wall = match side {
        Side::North | Side::South => [[um, mid[1]], [um, mid[3]]],
        Side::East | Side::West => [[mid[0], um], [mid[2], um]],
    };
    (boxes, vec![wall])
}

impl World {
    /// Compiles a validated spec.
    pub fn new(spec: BuildingSpec) -> World {
        let mut banks = Vec::new();
        let mut cars = Vec::new();
        for (bi, b) in spec.elevators.iter().enumerate() {
            let floors: Vec<usize> = b.floors.iter().filter_map(|f| spec.floor_index(f)).collect();
            let mut ids = Vec::new();
            for c in &b.cars {
                let doors = spec
                    .floors
                    .iter()
                    .map(|f| {
                        let (side, width) = c
                            .doors
                            .iter()
                            .find(|d| d.floor == f.name)
                            .map_or((c.door, c.door_width_m), |d| (d.side, d.width_m));
                        let (center, ends, out) = doorway(&c.rect, side, width, None);
                        CarDoor { side, center, out, ends, width }
                    })
                    .collect();
                ids.push(cars.len());
                cars.push(Car { name: c.name.clone(), bank: bi, rect: c.rect, doors, floors: floors.clone() });
            }
            banks.push(Bank {
                name: b.name.clone(),
                cars: ids,
                floors,
                speed_mps: b.speed_mps,
                accel_mps2: b.accel_mps2,
                door_open_s: b.door_open_s,
                door_dwell_s: b.door_dwell_s,
                door_close_s: b.door_close_s,
                capacity: b.capacity,
            });
        }
        let dock = spec.dock.as_ref().and_then(|d| {
            let floor = spec.floor_index(&d.floor)?;
            let (gate, _, out) = doorway(&d.rect, d.gate, d.gate_width_m, d.gate_at_m);
            Some(Dock {
                floor,
                rect: d.rect,
                gate,
                out,
                pose: [d.dock_pose[0], d.dock_pose[1], d.dock_pose[2].to_radians()],
            })
        });
        let mut floors = Vec::new();
        for (k, f) in spec.floors.iter().enumerate() {
            let (z0, z1) = (f.elevation_m, f.elevation_m + f.height_m);
            let layout = spec.layout(k);
            let plain = |a: [f64; 2], b: [f64; 2], h: Option<f64>| Segment {
                a,
                b,
                z0,
                z1: h.map_or(z1, |h| z0 + h),
                mirror_from: f64::INFINITY,
                polished: false,
            };
            let mut segments = Vec::new();
            let mut boxes = Vec::new();
            for w in &layout.walls {
                segments.extend(w.points.windows(2).map(|p| plain(p[0], p[1], w.height_m)));
            }
            for w in spec.walls.iter().filter(|w| w.floor == f.name) {
                segments.extend(
                    w.points.windows(2).map(|p| Segment { polished: w.polished, ..plain(p[0], p[1], w.height_m) }),
                );
            }
            let mut rooms = Vec::new();
            for r in spec.rooms_on(k) {
                for [a, b] in rect_walls(&r.rect, Some((r.door, r.door_width_m, r.door_at_m))) {
                    segments.push(plain(a, b, None));
                }
                let (door, _, out) = doorway(&r.rect, r.door, r.door_width_m, r.door_at_m);
                if r.furnished {
                    boxes.extend(furniture(&r.rect, out, z0));
                }
                rooms.push(Room { number: spec.room_number(k, r.n), rect: r.rect, door, out });
            }
            for b in &layout.furniture {
                boxes.push(boxed(b.rect, z0, b.height_m));
            }
            for s in &layout.stairs {
                for [a, b] in rect_walls(&s.rect, Some((s.door, s.door_width_m, None))) {
                    segments.push(plain(a, b, None));
                }
                let (bx, walls) = stair_boxes(&s.rect, s.door, z0, f.height_m);
                boxes.extend(bx);
                segments.extend(walls.into_iter().map(|[a, b]| plain(a, b, None)));
            }
            for c in &cars {
                if !c.floors.contains(&k) {
                    continue;
                }
                let bank = &spec.elevators[c.bank];
                let d = c.door(k);
                for [a, b] in rect_walls(&c.rect, Some((d.side, d.width, None))) {
                    let mut s = plain(a, b, None);
                    // The door wall is the landing's; the other three are the car's.
                    let on_door_side = ((a[0] - b[0]) * d.out[0] + (a[1] - b[1]) * d.out[1]).abs() < 1e-9
                        && ((a[0] - d.center[0]) * d.out[0] + (a[1] - d.center[1]) * d.out[1]).abs() < 1e-9;
                    if bank.mirror && !on_door_side {
                        s.mirror_from = z0 + KICK_PLATE_M;
                    }
                    segments.push(s);
                }
            }
            if let Some(d) = spec.dock.as_ref().filter(|d| d.floor == f.name) {
                for [a, b] in rect_walls(&d.rect, Some((d.gate, d.gate_width_m, d.gate_at_m))) {
                    segments.push(plain(a, b, None));
                }
            }
            let bounds = extent(&segments, &boxes);
            let grid = build_grid(&segments, &boxes, bounds);
            floors.push(FloorGeom {
                name: f.name.clone(),
                z0,
                z1,
                segments,
                boxes,
                grid,
                rooms,
                corridors: layout.corridors.clone(),
                stairs: layout.stairs.iter().map(|s| s.rect).collect(),
                bounds,
            });
        }
        World { spec, floors, cars, banks, dock }
    }
}

/// The point of segment `a`-`b` nearest `p`: its parameter in `[0, 1]`, the point, and
/// the distance.
pub fn project_on_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> (f64, [f64; 2], f64) {
    let e = [b[0] - a[0], b[1] - a[1]];
    let l2 = e[0] * e[0] + e[1] * e[1];
    let t = if l2 > 0.0 { (((p[0] - a[0]) * e[0] + (p[1] - a[1]) * e[1]) / l2).clamp(0.0, 1.0) } else { 0.0 };
    let q = [a[0] + t * e[0], a[1] + t * e[1]];
    (t, q, ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt())
}

/// Distance from `p` to the segment `a`-`b`.
pub fn point_segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    project_on_segment(p, a, b).2
}

/// A desk against the wall opposite the door and a cabinet in a far corner.
fn furniture(r: &[f64; 4], out: [f64; 2], z0: f64) -> Vec<Aabb> {
    let (w, h) = (r[2] - r[0], r[3] - r[1]);
    let cx = r[0] + 0.35 * w;
    let cy = r[1] + 0.35 * h;
    if out[1].abs() > 0.5 {
        // Door on north/south: the far wall is the other y side.
        let far = if out[1] > 0.0 { r[1] + 0.05 } else { r[3] - 0.75 };
        vec![
            boxed([cx - 0.7, far, cx + 0.7, far + 0.7], z0, 0.75),
            boxed(
                [
                    r[2] - 0.6,
                    far.min(r[3] - 1.05).max(r[1] + 0.05),
                    r[2] - 0.05,
                    far.min(r[3] - 1.05).max(r[1] + 0.05) + 1.0,
                ],
                z0,
                1.8,
            ),
        ]
    } else {
        let far = if out[0] > 0.0 { r[0] + 0.05 } else { r[2] - 0.75 };
        vec![
            boxed([far, cy - 0.7, far + 0.7, cy + 0.7], z0, 0.75),
            boxed([far, r[3] - 0.6, far + 1.0, r[3] - 0.05], z0, 1.8),
        ]
    }
}

fn extent(segments: &[Segment], boxes: &[Aabb]) -> [f64; 4] {
    let mut b = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    let mut add = |p: [f64; 2]| {
        b[0] = b[0].min(p[0]);
        b[1] = b[1].min(p[1]);
        b[2] = b[2].max(p[0]);
        b[3] = b[3].max(p[1]);
    };
    for s in segments {
        add(s.a);
        add(s.b);
    }
    for x in boxes {
        add([x.min[0], x.min[1]]);
        add([x.max[0], x.max[1]]);
    }
    if !b[0].is_finite() {
        return [0.0, 0.0, 1.0, 1.0];
    }
    [b[0] - 1.0, b[1] - 1.0, b[2] + 1.0, b[3] + 1.0]
}

impl Grid {
    /// The cell of `p` (clamped).
    pub fn cell(&self, p: [f64; 2]) -> [usize; 2] {
        let f = |v: f64, o: f64, n: usize| (((v - o) / CELL_M).floor().max(0.0) as usize).min(n - 1);
        [f(p[0], self.origin[0], self.dims[0]), f(p[1], self.origin[1], self.dims[1])]
    }

    /// Items of cell `(i, j)`.
    pub fn items(&self, i: usize, j: usize) -> &[u32] {
        let c = j * self.dims[0] + i;
        &self.items[self.start[c] as usize..self.start[c + 1] as usize]
    }
}

fn build_grid(segments: &[Segment], boxes: &[Aabb], bounds: [f64; 4]) -> Grid {
    let dims = [
        (((bounds[2] - bounds[0]) / CELL_M).ceil() as usize).max(1),
        (((bounds[3] - bounds[1]) / CELL_M).ceil() as usize).max(1),
    ];
    let mut grid = Grid { origin: [bounds[0], bounds[1]], dims, start: Vec::new(), items: Vec::new() };
    let mut cells: Vec<Vec<u32>> = vec![Vec::new(); dims[0] * dims[1]];
    for (i, s) in segments.iter().enumerate() {
        // Every cell whose centre is within half a cell diagonal of the segment (conservative).
        let [i0, j0] = grid.cell([s.a[0].min(s.b[0]), s.a[1].min(s.b[1])]);
        let [i1, j1] = grid.cell([s.a[0].max(s.b[0]), s.a[1].max(s.b[1])]);
        for j in j0..=j1 {
            for ii in i0..=i1 {
                let c = [grid.origin[0] + (ii as f64 + 0.5) * CELL_M, grid.origin[1] + (j as f64 + 0.5) * CELL_M];
                if point_segment_distance(c, s.a, s.b) <= CELL_M * std::f64::consts::FRAC_1_SQRT_2 + 1e-9 {
                    cells[j * dims[0] + ii].push(i as u32);
                }
            }
        }
    }
    for (i, b) in boxes.iter().enumerate() {
        let [i0, j0] = grid.cell([b.min[0], b.min[1]]);
        let [i1, j1] = grid.cell([b.max[0], b.max[1]]);
        for j in j0..=j1 {
            for ii in i0..=i1 {
                cells[j * dims[0] + ii].push(BOX_BASE + i as u32);
            }
        }
    }
    grid.start.push(0);
    for c in cells {
        grid.items.extend(c);
        grid.start.push(grid.items.len() as u32);
    }
    grid
}
