//! Elevator cars: trapezoidal motion along the shaft (speed and acceleration from the
//! spec), doors that open, dwell and close, and a collective controller per bank (hall
//! calls go to the car that can answer first). The car state here is the single source
//! of truth an elevator API exposes.

use crate::world::{Bank, World};
use std::collections::BTreeSet;

/// What the doors are doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DoorPhase {
    /// Shut.
    Closed,
    /// Opening.
    Opening,
    /// Fully open (dwelling).
    Open,
    /// Closing.
    Closing,
}

/// One car's state.
#[derive(Clone, Debug, PartialEq)]
pub struct CarState {
    /// Height of the car floor (m, building frame).
    pub z: f64,
    /// Vertical speed (m/s, up positive).
    pub v: f64,
    /// Door opening `0` (closed) to `1` (open).
    pub door: f64,
    /// Door phase.
    pub phase: DoorPhase,
    /// Time left in the open dwell (s).
    pub dwell_left: f64,
    /// Floors (indices) it will stop at.
    pub stops: BTreeSet<usize>,
    /// Doors held open (by the elevator API: a robot asking, an injected fault).
    pub hold: bool,
    /// A person stands in the doorway (the door sensor keeps the doors open).
    pub blocked: bool,
    /// Last travel direction (+1 up, -1 down, 0 idle).
    pub direction: i8,
    /// Change of speed in the last step (m/s², along the travel direction; negative
    /// while braking).
    pub accel: f64,
}

/// All cars of a building.
#[derive(Clone, Debug)]
pub struct Elevators {
    /// Per car, in [`World::cars`] order.
    pub cars: Vec<CarState>,
    elevations: Vec<f64>,
    banks: Vec<Bank>,
    car_bank: Vec<usize>,
}

impl Elevators {
    /// Cars at their start floors, doors closed.
    pub fn new(world: &World) -> Elevators {
        let elevations: Vec<f64> = world.spec.floors.iter().map(|f| f.elevation_m).collect();
        let mut cars = Vec::new();
        for b in &world.spec.elevators {
            for c in &b.cars {
                let k = world.spec.floor_index(&c.start_floor).unwrap_or(0);
                cars.push(CarState {
                    z: elevations[k],
                    v: 0.0,
                    door: 0.0,
                    phase: DoorPhase::Closed,
                    dwell_left: 0.0,
                    stops: BTreeSet::new(),
                    hold: false,
                    blocked: false,
                    direction: 0,
                    accel: 0.0,
                });
            }
        }
        Elevators {
            cars,
            elevations,
            banks: world.banks.clone(),
            car_bank: world.cars.iter().map(|c| c.bank).collect(),
        }
    }

    /// The floor a car stands at (not moving, level within 1 mm).
    pub fn floor_of(&self, car: usize) -> Option<usize> {
        let c = &self.cars[car];
        if c.v.abs() > 1e-9 {
            return None;
        }
        self.elevations.iter().position(|z| (z - c.z).abs() < 1e-3)
    }

    /// The floor nearest the car.
    pub fn nearest_floor(&self, car: usize) -> usize {
        let z = self.cars[car].z;
        let mut best = 0;
        for (k, e) in self.elevations.iter().enumerate() {
            if (e - z).abs() < (self.elevations[best] - z).abs() {
                best = k;
            }
        }
        best
    }

    /// Opening of the landing doors of `car` on floor `k` (0 unless the car is there).
    pub fn door_on(&self, car: usize, k: usize) -> f64 {
        if self.floor_of(car) == Some(k) { self.cars[car].door } else { 0.0 }
    }

    /// A hall call on floor `k` for bank `bank`: returns the car assigned.
    pub fn hall_call(&mut self, bank: usize, k: usize) -> Option<usize> {
        let b = self.banks.get(bank)?;
        if !b.floors.contains(&k) {
            return None;
        }
        // A car already there with its doors not shut answers at once.
        if let Some(&c) =
            b.cars.iter().find(|&&c| self.floor_of(c) == Some(k) && self.cars[c].phase != DoorPhase::Closed)
        {
            self.reopen(c);
            return Some(c);
        }
        if let Some(&c) = b.cars.iter().find(|&&c| self.cars[c].stops.contains(&k)) {
            return Some(c);
        }
        let cost = |c: usize| {
            let s = &self.cars[c];
            (s.z - self.elevations[k]).abs() / b.speed_mps + 12.0 * s.stops.len() as f64
        };
        let best = b.cars.iter().copied().min_by(|&x, &y| cost(x).total_cmp(&cost(y)))?;
        self.car_call(best, k);
        Some(best)
    }

    /// A call from inside car `car` to floor `k`.
    pub fn car_call(&mut self, car: usize, k: usize) {
        let served = self.banks[self.car_bank[car]].floors.contains(&k);
        if !served {
            return;
        }
        if self.floor_of(car) == Some(k) {
            self.reopen(car);
        } else {
            self.cars[car].stops.insert(k);
        }
    }

    fn reopen(&mut self, car: usize) {
        let dwell = self.banks[self.car_bank[car]].door_dwell_s;
        let c = &mut self.cars[car];
        match c.phase {
            DoorPhase::Open => c.dwell_left = c.dwell_left.max(dwell),
            _ => c.phase = DoorPhase::Opening,
        }
    }

    /// The floor `car` heads for next: its stops ahead in its direction first (collective
    /// control), then the others.
    pub fn next_stop(&self, car: usize) -> Option<usize> {
        let c = &self.cars[car];
        if let Some(k) = self.floor_of(car)
            && c.stops.contains(&k)
        {
            return Some(k);
        }
        next_target(&self.elevations, c)
    }

    /// Expected seconds until `car` stands at floor `k` with its doors fully open, serving
    /// the stops it has on the way: the car's own motion played forward (holds released,
    /// nobody boarding), at most `horizon_s`.
    pub fn eta(&self, car: usize, k: usize, horizon_s: f64) -> f64 {
        const H: f64 = 0.05;
        if self.floor_of(car) == Some(k) && self.cars[car].phase == DoorPhase::Open {
            return 0.0;
        }
        let mut sim = Elevators {
            cars: vec![self.cars[car].clone()],
            elevations: self.elevations.clone(),
            banks: vec![self.banks[self.car_bank[car]].clone()],
            car_bank: vec![0],
        };
        let c = &mut sim.cars[0];
        c.hold = false;
        c.blocked = false;
        if !(c.phase != DoorPhase::Closed && self.floor_of(car) == Some(k)) {
            c.stops.insert(k);
        } else {
            c.phase = DoorPhase::Opening;
        }
        let mut t = 0.0;
        while t < horizon_s {
            sim.step(H);
            t += H;
            if sim.floor_of(0) == Some(k) && sim.cars[0].phase == DoorPhase::Open {
                return t;
            }
        }
        horizon_s
    }

    /// Advances every car by `dt` seconds.
    pub fn step(&mut self, dt: f64) {
        for i in 0..self.cars.len() {
            let b = &self.banks[self.car_bank[i]];
            let (vmax, a) = (b.speed_mps, b.accel_mps2);
            let (t_open, t_close, dwell) = (b.door_open_s, b.door_close_s, b.door_dwell_s);
            let here = self.floor_of(i);
            let c = &mut self.cars[i];
            match c.phase {
                DoorPhase::Opening => {
                    c.door = (c.door + dt / t_open).min(1.0);
                    if c.door >= 1.0 {
                        c.phase = DoorPhase::Open;
                        c.dwell_left = dwell;
                    }
                    continue;
                }
                DoorPhase::Open => {
                    c.dwell_left -= dt;
                    if c.dwell_left <= 0.0 && !c.hold && !c.blocked {
                        c.phase = DoorPhase::Closing;
                    }
                    continue;
                }
                DoorPhase::Closing => {
                    if c.hold || c.blocked {
                        c.phase = DoorPhase::Opening;
                        continue;
                    }
                    c.door = (c.door - dt / t_close).max(0.0);
                    if c.door <= 0.0 {
                        c.phase = DoorPhase::Closed;
                    }
                    continue;
                }
                DoorPhase::Closed => {}
            }
            if let Some(k) = here
                && c.stops.remove(&k)
            {
                c.phase = DoorPhase::Opening;
                continue;
            }
            // Level with a stop (within float dust): arrive.
            if let Some(&k) = c.stops.iter().find(|&&k| (self.elevations[k] - c.z).abs() < 1e-4) {
                c.z = self.elevations[k];
                c.v = 0.0;
                c.accel = 0.0;
                continue;
            }
            let Some(k) = next_target(&self.elevations, c) else {
                c.direction = 0;
                c.accel = 0.0;
                continue;
            };
            let d = self.elevations[k] - c.z;
            c.direction = if d > 0.0 { 1 } else { -1 };
            // Trapezoidal profile: brake when the stopping distance reaches what is left
            // after this step, else accelerate to the rated speed.
            let (s, dist) = (d.signum(), d.abs());
            let speed = (c.v * s).max(0.0);
            let brake = speed * speed / (2.0 * a) >= dist - speed * dt;
            let new_speed = if brake { (speed - a * dt).max(0.0) } else { (speed + a * dt).min(vmax) };
            let dz = 0.5 * (speed + new_speed) * dt;
            c.accel = (new_speed - speed) / dt;
            if dz >= dist - 1e-9 || (brake && new_speed <= 0.0) {
                c.z = self.elevations[k];
                c.v = 0.0;
                c.accel = 0.0;
            } else {
                c.z += s * dz;
                c.v = s * new_speed;
            }
        }
    }
}

/// The floor a car heads for: the nearest stop ahead in its direction, else the nearest
/// the other way (collective control).
fn next_target(elevations: &[f64], c: &CarState) -> Option<usize> {
    let cur = c.z;
    let ahead = |up: bool| {
        c.stops
            .iter()
            .copied()
            .filter(|&k| if up { elevations[k] > cur + 1e-6 } else { elevations[k] < cur - 1e-6 })
            .min_by(|&x, &y| (elevations[x] - cur).abs().total_cmp(&(elevations[y] - cur).abs()))
    };
    match c.direction {
        -1 => ahead(false).or_else(|| ahead(true)),
        _ => ahead(true).or_else(|| ahead(false)),
    }
}
