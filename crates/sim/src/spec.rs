//! The building spec (TOML; documented in `docs/building-spec.md`) and its validation.
//!
//! Coordinates are metres in the building frame `B` (x east, y north, z up from the
//! lowest floor). Floors share *layouts* (look-alike floors are the same layout); rooms
//! are numbered `floor × 100 + n` from the layout's `n`.

use crate::error::{Error, Result};
use serde::Deserialize;
use std::collections::{BTreeMap, BTreeSet};

/// The built-in building B of the seed paper (8 floors, docking station on the 8th).
pub const BUILDING_B: &str = include_str!("../buildings/b.toml");
/// The built-in small building A (3 floors) for fast tests.
pub const BUILDING_A: &str = include_str!("../buildings/a.toml");

/// A side of an axis-aligned rectangle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// `y = ymax`.
    North,
    /// `y = ymin`.
    South,
    /// `x = xmax`.
    East,
    /// `x = xmin`.
    West,
}

/// A whole building.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BuildingSpec {
    /// Its name.
    pub name: String,
    /// Seed of everything random in the world (people, noise).
    #[serde(default)]
    pub seed: u64,
    /// Floors, lowest first.
    pub floors: Vec<FloorSpec>,
    /// Floor layouts.
    pub layouts: Vec<LayoutSpec>,
    /// Walls only one floor has.
    #[serde(default)]
    pub walls: Vec<FloorWallSpec>,
    /// Elevator banks.
    #[serde(default)]
    pub elevators: Vec<BankSpec>,
    /// The docking station.
    #[serde(default)]
    pub dock: Option<DockSpec>,
    /// People.
    #[serde(default)]
    pub people: PeopleSpec,
}

/// One floor.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FloorSpec {
    /// Name ("1", "B1", "RF").
    pub name: String,
    /// Elevation of its floor (m).
    pub elevation_m: f64,
    /// Floor-to-ceiling height (m).
    pub height_m: f64,
    /// The layout it uses.
    pub layout: String,
    /// Room numbers are `number × 100 + n`; default: the floor name read as a number.
    #[serde(default)]
    pub number: Option<u32>,
}

/// A floor plan.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayoutSpec {
    /// Name floors refer to.
    pub name: String,
    /// Outer walls (closed polylines).
    #[serde(default)]
    pub walls: Vec<WallSpec>,
    /// Rooms.
    #[serde(default)]
    pub rooms: Vec<RoomSpec>,
    /// Corridor centre lines (the robot's and people's ways; the graph is built on them).
    pub corridors: Vec<Vec<[f64; 2]>>,
    /// Boxes standing on the floor (pillars, desks, benches).
    #[serde(default)]
    pub furniture: Vec<BoxSpec>,
    /// Stairwells: the structure adjacent floors share.
    #[serde(default)]
    pub stairs: Vec<StairSpec>,
}

/// A wall polyline.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallSpec {
    /// Its corners.
    pub points: Vec<[f64; 2]>,
    /// Height (m); default the floor's height.
    #[serde(default)]
    pub height_m: Option<f64>,
}

/// A wall on one floor only.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FloorWallSpec {
    /// The floor.
    pub floor: String,
    /// Its corners.
    pub points: Vec<[f64; 2]>,
    /// Height (m); default the floor's height.
    #[serde(default)]
    pub height_m: Option<f64>,
    /// Polished metal (a wall mirror): the cameras see reflections in it, the lasers a
    /// plain wall.
    #[serde(default)]
    pub polished: bool,
}

/// A room: a rectangle of walls with a doorway.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoomSpec {
    /// Number within the floor (the room is `floor × 100 + n`).
    pub n: u32,
    /// `[xmin, ymin, xmax, ymax]`.
    pub rect: [f64; 4],
    /// The wall with the doorway.
    pub door: Side,
    /// Doorway width (m).
    #[serde(default = "default_door")]
    pub door_width_m: f64,
    /// Centre of the doorway from the side's lower corner (m); default the middle.
    #[serde(default)]
    pub door_at_m: Option<f64>,
    /// Furnish it with a desk and a cabinet.
    #[serde(default)]
    pub furnished: bool,
}

fn default_door() -> f64 {
    1.0
}

/// A box standing on the floor.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    /// `[xmin, ymin, xmax, ymax]`.
    pub rect: [f64; 4],
    /// Height (m).
    pub height_m: f64,
}

/// A stairwell: walls with a doorway and two flights of steps.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StairSpec {
    /// `[xmin, ymin, xmax, ymax]`.
    pub rect: [f64; 4],
    /// The wall with the doorway.
    pub door: Side,
    /// Doorway width (m).
    #[serde(default = "default_stair_door")]
    pub door_width_m: f64,
}

fn default_capacity() -> u32 {
    13
}

fn default_stair_door() -> f64 {
    1.6
}

/// An elevator bank.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BankSpec {
    /// Name.
    pub name: String,
    /// Floors it serves.
    pub floors: Vec<String>,
    /// Rated speed (m/s).
    pub speed_mps: f64,
    /// Acceleration (m/s²).
    pub accel_mps2: f64,
    /// Door opening time (s).
    pub door_open_s: f64,
    /// Time the doors stay open (s).
    pub door_dwell_s: f64,
    /// Door closing time (s).
    pub door_close_s: f64,
    /// Cars have mirror walls (above a kick plate).
    #[serde(default)]
    pub mirror: bool,
    /// People a car may carry (EN 81-20: a 1000 kg car is rated for 13).
    #[serde(default = "default_capacity")]
    pub capacity: u32,
    /// Its cars.
    pub cars: Vec<CarSpec>,
}

/// An elevator car (its shaft, in the building frame).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CarSpec {
    /// Name (unique in the building).
    pub name: String,
    /// Car interior `[xmin, ymin, xmax, ymax]`.
    pub rect: [f64; 4],
    /// The door's side.
    pub door: Side,
    /// Door width (m).
    pub door_width_m: f64,
    /// Where the car starts.
    pub start_floor: String,
    /// Floors where the door is on another side or of another width (a through car).
    #[serde(default)]
    pub doors: Vec<CarDoorSpec>,
}

/// A car's door on one floor, where it differs from the car's default.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CarDoorSpec {
    /// The floor.
    pub floor: String,
    /// The door's side there.
    pub side: Side,
    /// Its width there (m).
    pub width_m: f64,
}

/// An AprilTag marker on a wall.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerSpec {
    /// Tag id (tag36h11).
    pub id: u32,
    /// Edge length of the black square (m).
    pub size_m: f64,
    /// Centre `[x, y, z above the floor]`.
    pub position: [f64; 3],
    /// Direction the tag faces (degrees from +x).
    pub facing_deg: f64,
}

/// The docking station: a walled bay with a gate.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DockSpec {
    /// Its floor.
    pub floor: String,
    /// The bay `[xmin, ymin, xmax, ymax]`.
    pub rect: [f64; 4],
    /// The wall with the gate.
    pub gate: Side,
    /// Gate width (m).
    pub gate_width_m: f64,
    /// Centre of the gate from the side's lower corner (m); default the middle.
    #[serde(default)]
    pub gate_at_m: Option<f64>,
    /// Where the robot docks `[x, y, yaw degrees]`.
    pub dock_pose: [f64; 3],
    /// Marker outside the gate.
    pub marker_outside: MarkerSpec,
    /// Marker inside the bay.
    pub marker_inside: MarkerSpec,
    /// Light inside (lux; blackout curtains make it dark).
    #[serde(default = "default_lux")]
    pub lux_inside: f64,
    /// Layout rooms (by `n`) the bay takes the place of on its floor.
    #[serde(default)]
    pub replaces_rooms: Vec<u32>,
}

fn default_lux() -> f64 {
    5.0
}

/// People.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PeopleSpec {
    /// People walking on each floor.
    #[serde(default)]
    pub per_floor: usize,
    /// Walking speed (m/s).
    #[serde(default = "default_walk")]
    pub speed_mps: f64,
    /// Body radius (m).
    #[serde(default = "default_radius")]
    pub radius_m: f64,
    /// Height (m).
    #[serde(default = "default_height")]
    pub height_m: f64,
    /// Chance that a person's next trip goes to another floor by elevator.
    #[serde(default)]
    pub elevator_trip_chance: f64,
    /// Mean pause at a room before the next trip (s).
    #[serde(default = "default_pause")]
    pub pause_s: f64,
    /// The gap a walking person keeps to the robot's body (m): nobody walks up to touch
    /// it, and walks around it where it stands on their way. 0 gives people who do not
    /// mind the robot and walk on (a test of the robot's own caution).
    #[serde(default = "default_personal_space")]
    pub personal_space_m: f64,
    /// Windows of simulation time `[start_s, end_s]` in which people start trips (office
    /// hours, lunch); outside them they stay where they are. Empty: always.
    #[serde(default)]
    pub schedule: Vec<[f64; 2]>,
    /// How people walk: the social force and what a held person does (`[people.walk]`).
    #[serde(default)]
    pub walk: WalkSpec,
}

/// The walking model of the simulated people: a social force (Helbing & Molnar 1995, in
/// velocities: each term adds m/s to the walking velocity) and the rule for a person held
/// in place. The defaults are the simulator's tuned values.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WalkSpec {
    /// Repulsion from another person or the robot at contact (m/s), decaying as
    /// `exp((r_sum − d) / repulsion_range_m)` with the distance `d` between centres.
    pub repulsion_mps: f64,
    /// Its decay length (m).
    pub repulsion_range_m: f64,
    /// Beyond this distance between centres (m) there is no repulsion.
    pub repulsion_reach_m: f64,
    /// The sidestep to the right of someone ahead, at contact (m/s): people pass on one side.
    pub sidestep_mps: f64,
    /// Its decay length (m), over the gap between bodies.
    pub sidestep_range_m: f64,
    /// Beyond this distance ahead (m) nobody sidesteps.
    pub sidestep_reach_m: f64,
    /// Repulsion from the nearest wall at contact (m/s) ...
    pub wall_mps: f64,
    /// ... and its decay length (m); walls farther than 1 m do not push.
    pub wall_range_m: f64,
    /// The fastest a pushed person walks, as a share of `speed_mps`.
    pub max_speed_ratio: f64,
    /// A waypoint within this (m) is reached.
    pub waypoint_reached_m: f64,
    /// A person within this distance (m) of one spot ...
    pub stuck_radius_m: f64,
    /// ... for this long (s) steps aside ...
    pub stuck_s: f64,
    /// ... for this long (s).
    pub aside_s: f64,
    /// A person held within `stuck_radius_m` this long (s), stepping aside or not, gives
    /// up the walk (waits for a car where they stand, or pauses and goes elsewhere).
    pub give_up_s: f64,
}

impl Default for WalkSpec {
    fn default() -> Self {
        WalkSpec {
            repulsion_mps: 0.8,
            repulsion_range_m: 0.3,
            repulsion_reach_m: 2.0,
            sidestep_mps: 1.0,
            sidestep_range_m: 1.0,
            sidestep_reach_m: 3.0,
            wall_mps: 1.0,
            wall_range_m: 0.2,
            max_speed_ratio: 1.3,
            waypoint_reached_m: 0.25,
            stuck_radius_m: 0.3,
            stuck_s: 2.0,
            aside_s: 1.0,
            give_up_s: 10.0,
        }
    }
}

fn default_walk() -> f64 {
    1.1
}
fn default_radius() -> f64 {
    0.25
}
fn default_height() -> f64 {
    1.7
}
fn default_pause() -> f64 {
    20.0
}
fn default_personal_space() -> f64 {
    0.15
}

impl Default for PeopleSpec {
    fn default() -> Self {
        PeopleSpec {
            per_floor: 0,
            speed_mps: default_walk(),
            radius_m: default_radius(),
            height_m: default_height(),
            elevator_trip_chance: 0.0,
            pause_s: default_pause(),
            personal_space_m: default_personal_space(),
            schedule: Vec::new(),
            walk: WalkSpec::default(),
        }
    }
}

/// `[xmin, ymin, xmax, ymax]` is well formed.
fn rect_ok(r: &[f64; 4]) -> bool {
    r.iter().all(|v| v.is_finite()) && r[2] > r[0] && r[3] > r[1]
}

fn overlap(a: &[f64; 4], b: &[f64; 4]) -> bool {
    a[0] < b[2] - 1e-9 && b[0] < a[2] - 1e-9 && a[1] < b[3] - 1e-9 && b[1] < a[3] - 1e-9
}

impl BuildingSpec {
    /// One of the built-ins by name (`B` or `A`, any case).
    pub fn builtin(name: &str) -> Option<BuildingSpec> {
        let text = match name.to_ascii_uppercase().as_str() {
            "B" => BUILDING_B,
            "A" => BUILDING_A,
            _ => return None,
        };
        BuildingSpec::parse(text, &format!("built-in {}", name.to_ascii_uppercase())).ok()
    }

    /// Reads a spec file of at most [`MAX_SPEC_BYTES`] (checked while reading, before
    /// anything is parsed: an 80 MB spec once peaked at 2.6 GB in the TOML parser).
    pub fn load(path: &std::path::Path) -> Result<BuildingSpec> {
        let text = storey_cloud::read_text(path, MAX_SPEC_BYTES)
            .map_err(|e| Error::Io { path: path.to_owned(), message: e.to_string() })?;
        BuildingSpec::parse(&text, &path.display().to_string())
    }

    /// `B`, `A` or a file.
    pub fn resolve(what: &str) -> Result<BuildingSpec> {
        if let Some(b) = BuildingSpec::builtin(what) {
            return Ok(b);
        }
        let path = std::path::Path::new(what);
        if !path.is_file() {
            return Err(Error::Io {
                path: path.to_owned(),
                message: "neither a built-in building (B, A) nor a building spec file".into(),
            });
        }
        BuildingSpec::load(path)
    }

    /// Parses and validates `text`; `src` names it in errors.
    pub fn parse(text: &str, src: &str) -> Result<BuildingSpec> {
        let spec: BuildingSpec =
            toml::from_str(text).map_err(|e| Error::Parse { file: src.into(), message: e.to_string() })?;
        spec.validate(src)?;
        Ok(spec)
    }

    /// The room number of layout room `n` on floor `k`.
    pub fn room_number(&self, k: usize, n: u32) -> String {
        let f = &self.floors[k];
        let base = f.number.or_else(|| f.name.parse().ok()).unwrap_or(k as u32 + 1);
        (base as u64 * 100 + n as u64).to_string()
    }

    /// The layout of floor `k`.
    pub fn layout(&self, k: usize) -> &LayoutSpec {
        let name = &self.floors[k].layout;
        self.layouts.iter().find(|l| &l.name == name).unwrap_or(&self.layouts[0])
    }

    /// The rooms floor `k` has (layout rooms less those the dock replaces there).
    pub fn rooms_on(&self, k: usize) -> Vec<&RoomSpec> {
        let replaced: &[u32] = match &self.dock {
            Some(d) if d.floor == self.floors[k].name => &d.replaces_rooms,
            _ => &[],
        };
        self.layout(k).rooms.iter().filter(|r| !replaced.contains(&r.n)).collect()
    }

    /// Index of floor `name`.
    pub fn floor_index(&self, name: &str) -> Option<usize> {
        self.floors.iter().position(|f| f.name == name)
    }

    /// Every plan coordinate of the spec with the item it belongs to.
    fn coordinates(&self) -> Vec<(String, [f64; 2])> {
        let mut out = Vec::new();
        let rect = |r: &[f64; 4]| [[r[0], r[1]], [r[2], r[3]]];
        for l in &self.layouts {
            let at = |what: String| format!("layouts ({}) {what}", l.name);
            for (j, w) in l.walls.iter().enumerate() {
                out.extend(w.points.iter().map(|p| (at(format!("walls[{j}]")), *p)));
            }
            for (j, c) in l.corridors.iter().enumerate() {
                out.extend(c.iter().map(|p| (at(format!("corridors[{j}]")), *p)));
            }
            for r in &l.rooms {
                out.extend(rect(&r.rect).map(|p| (at(format!("room n={}", r.n)), p)));
            }
            for (j, b) in l.furniture.iter().enumerate() {
                out.extend(rect(&b.rect).map(|p| (at(format!("furniture[{j}]")), p)));
            }
            for (j, b) in l.stairs.iter().enumerate() {
                out.extend(rect(&b.rect).map(|p| (at(format!("stairs[{j}]")), p)));
            }
        }
        for (i, w) in self.walls.iter().enumerate() {
            out.extend(w.points.iter().map(|p| (format!("walls[{i}]"), *p)));
        }
        for b in &self.elevators {
            for c in &b.cars {
                out.extend(rect(&c.rect).map(|p| (format!("elevators (bank {}) car {}", b.name, c.name), p)));
            }
        }
        if let Some(d) = &self.dock {
            out.extend(rect(&d.rect).map(|p| ("dock".to_owned(), p)));
            out.push(("dock.dock_pose".into(), [d.dock_pose[0], d.dock_pose[1]]));
        }
        out
    }

    fn validate(&self, src: &str) -> Result<()> {
        let err = |item: String, message: String| Error::Spec { file: src.into(), item, message };
        if self.floors.is_empty() {
            return Err(err("floors".into(), "a building needs at least one floor".into()));
        }
        if self.floors.len() > MAX_FLOORS {
            return Err(err("floors".into(), format!("{} floors; at most {MAX_FLOORS}", self.floors.len())));
        }
        // The world is rasterised into CELL_M cells per floor: a plan must fit in a
        // MAX_PLAN_M square (a coordinate of 1e6 m asked for a 10^13-cell grid).
        let coords = self.coordinates();
        if let Some((item, p)) = coords.iter().find(|(_, p)| !(p[0].is_finite() && p[1].is_finite())) {
            return Err(err(item.clone(), format!("coordinate {p:?} is not finite")));
        }
        for axis in 0..2 {
            let lo = coords.iter().min_by(|a, b| a.1[axis].total_cmp(&b.1[axis]));
            let hi = coords.iter().max_by(|a, b| a.1[axis].total_cmp(&b.1[axis]));
            if let (Some(lo), Some(hi)) = (lo, hi)
                && hi.1[axis] - lo.1[axis] > MAX_PLAN_M
            {
                let far = if hi.1[axis].abs() >= lo.1[axis].abs() { hi } else { lo };
                return Err(err(
                    far.0.clone(),
                    format!(
                        "coordinate {:?} makes the plan {:.0} m across in {}; at most {MAX_PLAN_M} m",
                        far.1,
                        hi.1[axis] - lo.1[axis],
                        ["x", "y"][axis]
                    ),
                ));
            }
        }
        if self.people.per_floor > MAX_PEOPLE_PER_FLOOR {
            return Err(err(
                "people.per_floor".into(),
                format!("{} people per floor; at most {MAX_PEOPLE_PER_FLOOR}", self.people.per_floor),
            ));
        }
        let p = &self.people;
        let positive = [("speed_mps", p.speed_mps), ("radius_m", p.radius_m), ("height_m", p.height_m)];
        if let Some((name, v)) = positive.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            return Err(err(format!("people.{name}"), format!("{v} must be positive")));
        }
        let non_negative = [("pause_s", p.pause_s), ("personal_space_m", p.personal_space_m)];
        if let Some((name, v)) = non_negative.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
            return Err(err(format!("people.{name}"), format!("{v} must be 0 or more")));
        }
        let w = &p.walk;
        let walk_positive = [
            ("repulsion_range_m", w.repulsion_range_m),
            ("repulsion_reach_m", w.repulsion_reach_m),
            ("sidestep_range_m", w.sidestep_range_m),
            ("sidestep_reach_m", w.sidestep_reach_m),
            ("wall_range_m", w.wall_range_m),
            ("max_speed_ratio", w.max_speed_ratio),
            ("waypoint_reached_m", w.waypoint_reached_m),
            ("stuck_radius_m", w.stuck_radius_m),
            ("give_up_s", w.give_up_s),
        ];
        if let Some((name, v)) = walk_positive.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            return Err(err(format!("people.walk.{name}"), format!("{v} must be positive")));
        }
        let walk_non_negative = [
            ("repulsion_mps", w.repulsion_mps),
            ("sidestep_mps", w.sidestep_mps),
            ("wall_mps", w.wall_mps),
            ("stuck_s", w.stuck_s),
            ("aside_s", w.aside_s),
        ];
        if let Some((name, v)) = walk_non_negative.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
            return Err(err(format!("people.walk.{name}"), format!("{v} must be 0 or more")));
        }
        if !(0.0..=1.0).contains(&p.elevator_trip_chance) {
            return Err(err(
                "people.elevator_trip_chance".into(),
                format!("{} is not a chance (0-1)", p.elevator_trip_chance),
            ));
        }
        let mut names = BTreeSet::new();
        for (i, f) in self.floors.iter().enumerate() {
            let item = format!("floors[{i}] ({})", f.name);
            if !names.insert(f.name.as_str()) {
                return Err(err(item, "a floor of this name comes earlier".into()));
            }
            if !(f.height_m.is_finite() && f.height_m > 0.5 && f.elevation_m.is_finite()) {
                return Err(err(
                    item,
                    format!("height {} m / elevation {} m is not usable", f.height_m, f.elevation_m),
                ));
            }
            if i > 0 && f.elevation_m < self.floors[i - 1].elevation_m + self.floors[i - 1].height_m - 1e-9 {
                return Err(err(item, "overlaps the floor below (floors go lowest first)".into()));
            }
            if !self.layouts.iter().any(|l| l.name == f.layout) {
                return Err(err(item, format!("layout `{}` is not defined", f.layout)));
            }
            if let Some(n) = f.number.or_else(|| f.name.parse().ok())
                && n > MAX_FLOOR_NUMBER
            {
                return Err(err(
                    item,
                    format!("floor number {n}: room numbers (floor × 100 + n) need it at most {MAX_FLOOR_NUMBER}"),
                ));
            }
        }
        for (i, l) in self.layouts.iter().enumerate() {
            let item = |what: String| format!("layouts[{i}] ({}) {what}", l.name);
            if l.corridors.iter().all(|c| c.len() < 2) {
                return Err(err(item(String::new()), "needs a corridor centre line of two points or more".into()));
            }
            for (j, w) in l.walls.iter().enumerate() {
                if w.points.len() < 2 || w.points.iter().flatten().any(|v| !v.is_finite()) {
                    return Err(err(item(format!("walls[{j}]")), "needs two finite points or more".into()));
                }
            }
            let rects = l.rooms.iter().map(|r| (format!("room n={}", r.n), &r.rect));
            let rects = rects.chain(l.furniture.iter().enumerate().map(|(j, b)| (format!("furniture[{j}]"), &b.rect)));
            let rects = rects.chain(l.stairs.iter().enumerate().map(|(j, s)| (format!("stairs[{j}]"), &s.rect)));
            for (what, r) in rects {
                if !rect_ok(r) {
                    return Err(err(item(what), format!("rect {r:?} is not [xmin, ymin, xmax, ymax]")));
                }
            }
            let doors = l.rooms.iter().map(|r| (format!("room n={}", r.n), &r.rect, r.door, r.door_width_m));
            let doors = doors.chain(
                l.stairs.iter().enumerate().map(|(j, s)| (format!("stairs[{j}]"), &s.rect, s.door, s.door_width_m)),
            );
            for (what, r, side, w) in doors {
                door_fits(r, side, w).map_err(|m| err(item(what), m))?;
            }
            // Nothing may stand in a doorway (or just in front of or behind it).
            for r in &l.rooms {
                let (_, [a, b], out) = crate::world::doorway(&r.rect, r.door, r.door_width_m, r.door_at_m);
                let (x0, x1) = (a[0].min(b[0]) - out[0].abs() * 0.7, a[0].max(b[0]) + out[0].abs() * 0.7);
                let (y0, y1) = (a[1].min(b[1]) - out[1].abs() * 0.7, a[1].max(b[1]) + out[1].abs() * 0.7);
                let approach = [x0, y0, x1, y1];
                if let Some(j) = l.furniture.iter().position(|f| overlap(&f.rect, &approach)) {
                    return Err(err(item(format!("furniture[{j}]")), format!("blocks the doorway of room n={}", r.n)));
                }
            }
            let mut seen: BTreeMap<u32, &[f64; 4]> = BTreeMap::new();
            for r in &l.rooms {
                if let Some(prev) = seen.insert(r.n, &r.rect) {
                    let how = if overlap(prev, &r.rect) { "overlaps" } else { "repeats the number of" };
                    return Err(err(item(format!("room n={}", r.n)), format!("{how} another room n={}", r.n)));
                }
            }
        }
        for (i, w) in self.walls.iter().enumerate() {
            if self.floor_index(&w.floor).is_none() {
                return Err(err(format!("walls[{i}]"), format!("floor `{}` does not exist", w.floor)));
            }
            if w.points.len() < 2 {
                return Err(err(format!("walls[{i}]"), "needs two points or more".into()));
            }
        }
        let mut cars = BTreeSet::new();
        for (i, b) in self.elevators.iter().enumerate() {
            let item = format!("elevators[{i}] (bank {})", b.name);
            for f in &b.floors {
                if self.floor_index(f).is_none() {
                    return Err(err(item, format!("serves floor `{f}`, which does not exist")));
                }
            }
            if b.floors.len() < 2 {
                return Err(err(item, "must serve two floors or more".into()));
            }
            let positive = [b.speed_mps, b.accel_mps2, b.door_open_s, b.door_close_s];
            if positive.iter().any(|v| !(v.is_finite() && *v > 0.0)) || b.door_dwell_s.is_nan() || b.door_dwell_s < 0.0
            {
                return Err(err(item, "speed, acceleration and door times must be positive".into()));
            }
            if b.capacity == 0 || b.capacity > 100 {
                return Err(err(item, format!("capacity {} must be 1 to 100 people", b.capacity)));
            }
            if b.cars.is_empty() {
                return Err(err(item, "has no cars".into()));
            }
            for c in &b.cars {
                let citem = format!("{item} car {}", c.name);
                if !cars.insert(c.name.as_str()) {
                    return Err(err(citem, "another car has this name".into()));
                }
                if !rect_ok(&c.rect) || c.door_width_m.is_nan() || c.door_width_m <= 0.3 {
                    return Err(err(citem, "needs a rect [xmin, ymin, xmax, ymax] and a door wider than 0.3 m".into()));
                }
                door_fits(&c.rect, c.door, c.door_width_m).map_err(|m| err(citem.clone(), m))?;
                if !b.floors.contains(&c.start_floor) {
                    return Err(err(
                        citem,
                        format!("starts on floor `{}`, which the bank does not serve", c.start_floor),
                    ));
                }
                for d in &c.doors {
                    if !b.floors.contains(&d.floor) {
                        return Err(err(
                            citem,
                            format!("has a door on floor `{}`, which the bank does not serve", d.floor),
                        ));
                    }
                    if d.width_m.is_nan() || d.width_m <= 0.3 {
                        return Err(err(citem, format!("door on floor {} must be wider than 0.3 m", d.floor)));
                    }
                    door_fits(&c.rect, d.side, d.width_m)
                        .map_err(|m| err(citem.clone(), format!("door on floor {}: {m}", d.floor)))?;
                }
            }
        }
        for (i, w) in self.people.schedule.iter().enumerate() {
            if !(w[0].is_finite() && w[1].is_finite() && w[1] > w[0]) {
                return Err(err(
                    format!("people.schedule[{i}]"),
                    format!("{w:?} is not [start_s, end_s] with end > start"),
                ));
            }
        }
        if let Some(d) = &self.dock {
            if self.floor_index(&d.floor).is_none() {
                return Err(err("dock".into(), format!("floor `{}` does not exist", d.floor)));
            }
            if !rect_ok(&d.rect) {
                return Err(err("dock".into(), "rect is not [xmin, ymin, xmax, ymax]".into()));
            }
        }
        // Room numbers are unique in the building.
        let mut numbers: BTreeMap<String, String> = BTreeMap::new();
        for k in 0..self.floors.len() {
            for r in self.rooms_on(k) {
                let num = self.room_number(k, r.n);
                if let Some(other) = numbers.insert(num.clone(), self.floors[k].name.clone()) {
                    return Err(err(
                        format!("floors[{k}] ({}) room {num}", self.floors[k].name),
                        format!("room number {num} is also on floor {other}"),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Largest extent of a building's plan in x or in y (m).
pub const MAX_PLAN_M: f64 = 500.0;
/// Most floors in a building (each is a grid of up to (MAX_PLAN_M / CELL_M)² cells).
pub const MAX_FLOORS: usize = 200;
/// A doorway of `width` fits in `side` of `rect` (found by `fuzz/fuzz_targets/spec.rs`: a
/// car of 2 m with a 3 m door panicked while the world was built).
fn door_fits(rect: &[f64; 4], side: Side, width: f64) -> std::result::Result<(), String> {
    let len = crate::world::side_length(rect, side);
    if width.is_finite() && width > 0.0 && width <= len + 1e-9 {
        Ok(())
    } else {
        Err(format!("a door {width} m wide does not fit its {side:?} side of {len:.2} m"))
    }
}

/// The largest building spec file [`BuildingSpec::load`] reads (16 MiB; building B's spec
/// is under 20 kB, so 200 floors of it are 4 MB).
pub const MAX_SPEC_BYTES: u64 = 16 << 20;
/// Most people walking on one floor.
pub const MAX_PEOPLE_PER_FLOOR: usize = 1000;
/// Largest floor number: room numbers `floor × 100 + n` stay within a u32.
pub const MAX_FLOOR_NUMBER: u32 = u32::MAX / 100 - 1;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtins_parse() {
        let b = BuildingSpec::builtin("B").expect("built-in B");
        assert_eq!(b.floors.len(), 8);
        assert!(b.dock.as_ref().is_some_and(|d| d.floor == "8"));
        for k in 1..8 {
            assert!(b.rooms_on(k).len() >= 8, "floor {} has {} rooms", b.floors[k].name, b.rooms_on(k).len());
        }
        assert_eq!(b.room_number(1, 1), "201");
        let a = BuildingSpec::builtin("a").expect("built-in A");
        assert_eq!(a.floors.len(), 3);
    }
}
