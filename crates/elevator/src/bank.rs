//! The `Bank` trait: what a group of elevator cars must offer for the protocol to be
//! served over it. No transport types here: the simulator's cars implement it, and a
//! test can implement it with a few lines. The types are serde (the bank bridge,
//! [`crate::bridge`], carries them as JSON).

use serde::{Deserialize, Serialize};

/// What the doors of a car are doing (the protocol's `doors` states).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DoorState {
    /// Shut.
    Closed,
    /// Opening.
    Opening,
    /// Fully open.
    Opened,
    /// Closing.
    Closing,
}

/// How a car moves (the protocol's `moving_state`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Motion {
    /// Level at a floor, not moving.
    Standing,
    /// Speeding up.
    Starting,
    /// At rated speed.
    Moving,
    /// Braking for a stop.
    Decelerating,
}

/// One car's state at this moment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CarView {
    /// Height of the car floor (m).
    pub z_m: f64,
    /// Vertical speed (m/s, up positive).
    pub v_mps: f64,
    /// Motion phase.
    pub motion: Motion,
    /// The floor (index into [`Layout::floors`]) it stands level at, if any.
    pub floor: Option<usize>,
    /// The floor nearest to it.
    pub nearest: usize,
    /// The floor it will stop at next, if any.
    pub next_stop: Option<usize>,
    /// Every floor it will stop at.
    pub stops: Vec<usize>,
    /// Doors.
    pub door: DoorState,
    /// People aboard.
    pub load: u32,
    /// Travel direction: +1 up, -1 down, 0 idle.
    pub direction: i8,
}

/// One car of the bank's layout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LiftLayout {
    /// Name (RMF's `lift_name`).
    pub name: String,
    /// Floors it serves (indices into [`Layout::floors`]).
    pub floors: Vec<usize>,
    /// People it may carry.
    pub capacity: u32,
    /// Rated speed (m/s).
    pub nominal_speed_mps: f64,
}

/// A group of cars that share a dispatcher (KONE's `group`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroupLayout {
    /// Name.
    pub name: String,
    /// Its cars, as indices into [`Layout::lifts`].
    pub lifts: Vec<usize>,
}

/// The fixed description of a bank: floors, groups, cars.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Layout {
    /// Floor names bottom to top (the building's own level names).
    pub floors: Vec<String>,
    /// Every car.
    pub lifts: Vec<LiftLayout>,
    /// Groups of cars.
    pub groups: Vec<GroupLayout>,
}

/// A bank of elevator cars: the single source of truth the protocol server reads and
/// commands. Lifts are indices into [`Layout::lifts`], floors into [`Layout::floors`].
pub trait Bank {
    /// The fixed layout.
    fn layout(&self) -> Layout;
    /// Seconds since the bank started.
    fn now(&self) -> f64;
    /// A car's state.
    fn car(&self, lift: usize) -> CarView;
    /// Expected seconds until `lift` stands at `floor` with its doors open, given the
    /// stops it already has (used by destination dispatch).
    fn eta(&self, lift: usize, floor: usize) -> f64;
    /// Adds a stop at `floor` (a car reopens when it is already there).
    fn stop_at(&mut self, lift: usize, floor: usize);
    /// Removes a stop (a car that skips a floor).
    fn skip(&mut self, lift: usize, floor: usize);
    /// Holds the doors open (true) or lets them close (false).
    fn hold_doors(&mut self, lift: usize, hold: bool);
    /// Advances the bank by `dt` seconds.
    fn advance(&mut self, dt: f64);

    /// Takes the state of cars that run elsewhere (a [`crate::bridge::RemoteBank`], fed by
    /// the simulator that drives them). A bank whose cars are its own refuses.
    fn feed(&mut self, _state: crate::bridge::BankState) -> std::result::Result<(), String> {
        Err("this bank's cars are its own: serve a remote bank (storey elevator serve --remote-cars)".into())
    }

    /// The commands given since the last call, for cars that run elsewhere to carry out
    /// (a bank whose cars are its own has carried them out already: none).
    fn take_commands(&mut self) -> Vec<crate::bridge::Command> {
        Vec::new()
    }
}
