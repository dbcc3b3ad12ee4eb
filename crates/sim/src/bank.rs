//! The simulator's cars as an elevator [`Bank`]: what `storey-elevator`'s service and
//! server serve (the cars stay the single source of truth; the API reads and commands
//! them).

use crate::elevator::DoorPhase;
use crate::sim::Sim;
use storey_elevator::{Bank, CarView, DoorState, GroupLayout, Layout, LiftLayout, Motion};

/// Longest ETA the dispatcher plays forward (s).
const ETA_HORIZON_S: f64 = 900.0;

impl Bank for Sim {
    fn layout(&self) -> Layout {
        let w = &self.world;
        Layout {
            floors: w.spec.floors.iter().map(|f| f.name.clone()).collect(),
            lifts: w
                .cars
                .iter()
                .map(|c| {
                    let b = &w.banks[c.bank];
                    LiftLayout {
                        name: c.name.clone(),
                        floors: b.floors.clone(),
                        capacity: b.capacity,
                        nominal_speed_mps: b.speed_mps,
                    }
                })
                .collect(),
            groups: w.banks.iter().map(|b| GroupLayout { name: b.name.clone(), lifts: b.cars.clone() }).collect(),
        }
    }

    fn now(&self) -> f64 {
        self.time
    }

    fn car(&self, lift: usize) -> CarView {
        let e = &self.elevators;
        let c = &e.cars[lift];
        let vmax = self.world.banks[self.world.cars[lift].bank].speed_mps;
        let motion = if c.v.abs() < 1e-9 {
            Motion::Standing
        } else if c.accel < -1e-9 {
            Motion::Decelerating
        } else if c.v.abs() < vmax - 1e-6 {
            Motion::Starting
        } else {
            Motion::Moving
        };
        let door = match c.phase {
            DoorPhase::Closed => DoorState::Closed,
            DoorPhase::Opening => DoorState::Opening,
            DoorPhase::Open => DoorState::Opened,
            DoorPhase::Closing => DoorState::Closing,
        };
        let load = self.load(lift);
        CarView {
            z_m: c.z,
            v_mps: c.v,
            motion,
            floor: e.floor_of(lift),
            nearest: e.nearest_floor(lift),
            next_stop: e.next_stop(lift),
            stops: c.stops.iter().copied().collect(),
            door,
            load: load as u32,
            direction: c.direction,
        }
    }

    fn eta(&self, lift: usize, floor: usize) -> f64 {
        self.elevators.eta(lift, floor, ETA_HORIZON_S)
    }

    fn stop_at(&mut self, lift: usize, floor: usize) {
        self.elevators.car_call(lift, floor);
    }

    fn skip(&mut self, lift: usize, floor: usize) {
        self.elevators.cars[lift].stops.remove(&floor);
    }

    fn hold_doors(&mut self, lift: usize, hold: bool) {
        self.elevators.cars[lift].hold = hold;
    }

    fn advance(&mut self, dt: f64) {
        self.step(dt);
    }
}

/// A simulator shared between threads as an elevator [`Bank`]: the same cars served by an
/// elevator server on its own thread (behind a socket) while a harness steps the
/// simulator and casts its sensors.
#[derive(Clone, Debug)]
pub struct SharedSim(pub std::sync::Arc<std::sync::Mutex<Sim>>);

impl SharedSim {
    /// Shares `sim`.
    pub fn new(sim: Sim) -> SharedSim {
        SharedSim(std::sync::Arc::new(std::sync::Mutex::new(sim)))
    }

    /// The simulator, locked (a panic elsewhere while it was held leaves the state as it was).
    pub fn lock(&self) -> std::sync::MutexGuard<'_, Sim> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl Bank for SharedSim {
    fn layout(&self) -> Layout {
        self.lock().layout()
    }

    fn now(&self) -> f64 {
        self.lock().now()
    }

    fn car(&self, lift: usize) -> CarView {
        self.lock().car(lift)
    }

    fn eta(&self, lift: usize, floor: usize) -> f64 {
        Bank::eta(&*self.lock(), lift, floor)
    }

    fn stop_at(&mut self, lift: usize, floor: usize) {
        self.lock().stop_at(lift, floor);
    }

    fn skip(&mut self, lift: usize, floor: usize) {
        self.lock().skip(lift, floor);
    }

    fn hold_doors(&mut self, lift: usize, hold: bool) {
        self.lock().hold_doors(lift, hold);
    }

    fn advance(&mut self, dt: f64) {
        self.lock().advance(dt);
    }
}
