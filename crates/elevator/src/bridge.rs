//! The bank bridge: the API served by one process, the cars run by another.
//!
//! A real elevator gateway is a process of its own in front of cars it does not simulate.
//! `storey elevator serve --remote-cars` is that: its [`Service`](crate::Service) serves a
//! [`RemoteBank`], whose cars are a simulator's elsewhere. The simulator connects to the
//! server's `GET /sim/bank` WebSocket (HTTP Basic client credentials, as the token
//! endpoint) with a [`BankLink`] and drives the bank in lockstep with its own clock:
//!
//! 1. simulator → `{"type":"hello","layout":…}`; server → `{"type":"ready"}`, or an
//!    `{"type":"error","message":…}` frame and a close when the layouts differ (the
//!    server's building is not the simulator's) or another simulator drives the bank;
//! 2. after each of its steps, simulator → `{"type":"state","now":…,"cars":[…],"eta":[[…]]}`
//!    ([`BankState`]); the server takes it as the bank's state, advances its service to
//!    `now` (dispatch, door holds, the `lift_N/*` and `call_state` events to its clients)
//!    and answers `{"type":"commands","commands":[…]}`: the stops, skips and door holds
//!    ([`Command`]) the service gave since the last state, which the simulator carries out
//!    ([`apply`]) before its next step.
//!
//! Between two states the service sees the last one (a stop it gave shows in the car's
//! stops at once). Until a simulator connects the cars stand still, doors closed, at the
//! lowest floor each serves.
//!
//! ```
//! use storey_elevator::bridge::{BankState, RemoteBank};
//! use storey_elevator::{Bank, Layout, LiftLayout, GroupLayout};
//! let layout = Layout {
//!     floors: vec!["L1".into(), "L2".into()],
//!     lifts: vec![LiftLayout { name: "A".into(), floors: vec![0, 1], capacity: 8, nominal_speed_mps: 1.0 }],
//!     groups: vec![GroupLayout { name: "main".into(), lifts: vec![0] }],
//! };
//! let mut bank = RemoteBank::new(layout);
//! bank.stop_at(0, 1);
//! assert_eq!(bank.take_commands().len(), 1);
//! let mut next: BankState = bank.state().clone();
//! next.now = 0.1;
//! bank.feed(next).unwrap();
//! assert_eq!(bank.now(), 0.1);
//! ```

use crate::bank::{Bank, CarView, DoorState, Layout, Motion};
use serde::{Deserialize, Serialize};

/// What the service asks of cars that run elsewhere.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Command {
    /// [`Bank::stop_at`].
    StopAt {
        /// Lift (index into the layout).
        lift: usize,
        /// Floor (index into the layout).
        floor: usize,
    },
    /// [`Bank::skip`].
    Skip {
        /// Lift.
        lift: usize,
        /// Floor.
        floor: usize,
    },
    /// [`Bank::hold_doors`].
    HoldDoors {
        /// Lift.
        lift: usize,
        /// Hold (true) or let close (false).
        hold: bool,
    },
}

/// The cars at one moment, as their simulator sends them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BankState {
    /// The bank's clock (s): never goes back.
    pub now: f64,
    /// Every car, in layout order.
    pub cars: Vec<CarView>,
    /// `eta[lift][floor]`: [`Bank::eta`] (s) for each floor the lift serves; 0 for the others.
    pub eta: Vec<Vec<f64>>,
}

/// A frame of the bridge, either way.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Frame {
    /// Simulator → server, first: the layout of its cars.
    Hello {
        /// The layout.
        layout: Layout,
    },
    /// Server → simulator: the layouts agree; states may come.
    Ready,
    /// Simulator → server, after each step.
    State(BankState),
    /// Server → simulator, the answer to each state.
    Commands {
        /// In the order the service gave them.
        commands: Vec<Command>,
    },
    /// Server → simulator, before it closes: what was wrong.
    Error {
        /// Why.
        message: String,
    },
}

/// The state of `bank` now, for the bridge. `layout` is `bank.layout()`, taken once.
pub fn state_of<B: Bank + ?Sized>(bank: &B, layout: &Layout) -> BankState {
    let cars = (0..layout.lifts.len()).map(|l| bank.car(l)).collect();
    let eta = layout
        .lifts
        .iter()
        .enumerate()
        .map(|(l, lift)| {
            (0..layout.floors.len()).map(|k| if lift.floors.contains(&k) { bank.eta(l, k) } else { 0.0 }).collect()
        })
        .collect();
    BankState { now: bank.now(), cars, eta }
}

/// Carries out one command on `bank` (the simulator's side). A lift or floor outside the
/// layout is refused with what it was.
pub fn apply<B: Bank + ?Sized>(bank: &mut B, layout: &Layout, command: &Command) -> Result<(), String> {
    let lift_ok = |lift: usize| {
        if lift < layout.lifts.len() {
            Ok(())
        } else {
            Err(format!("command {command:?}: lift {lift} of {}", layout.lifts.len()))
        }
    };
    let floor_ok = |floor: usize| {
        if floor < layout.floors.len() {
            Ok(())
        } else {
            Err(format!("command {command:?}: floor {floor} of {}", layout.floors.len()))
        }
    };
    match *command {
        Command::StopAt { lift, floor } => {
            lift_ok(lift)?;
            floor_ok(floor)?;
            bank.stop_at(lift, floor);
        }
        Command::Skip { lift, floor } => {
            lift_ok(lift)?;
            floor_ok(floor)?;
            bank.skip(lift, floor);
        }
        Command::HoldDoors { lift, hold } => {
            lift_ok(lift)?;
            bank.hold_doors(lift, hold);
        }
    }
    Ok(())
}

/// Where two layouts first differ (`None`: they are the same), said for a person.
pub fn layout_difference(ours: &Layout, theirs: &Layout) -> Option<String> {
    if ours.floors != theirs.floors {
        return Some(format!("floors {:?} here, {:?} in the simulator", ours.floors, theirs.floors));
    }
    if ours.lifts.len() != theirs.lifts.len() {
        return Some(format!("{} lifts here, {} in the simulator", ours.lifts.len(), theirs.lifts.len()));
    }
    for (a, b) in ours.lifts.iter().zip(&theirs.lifts) {
        if a != b {
            return Some(format!("lift {:?} here is {a:?}, in the simulator {b:?}", a.name));
        }
    }
    if ours.groups != theirs.groups {
        return Some(format!("groups {:?} here, {:?} in the simulator", ours.groups, theirs.groups));
    }
    None
}

/// A bank whose cars run elsewhere: the state its simulator last sent, and the commands
/// the service gave since.
#[derive(Clone, Debug)]
pub struct RemoteBank {
    layout: Layout,
    state: BankState,
    commands: Vec<Command>,
}

impl RemoteBank {
    /// A bank of `layout`'s cars, standing with doors closed at the lowest floor each
    /// serves, at time 0, until the first state.
    pub fn new(layout: Layout) -> RemoteBank {
        let cars = layout
            .lifts
            .iter()
            .map(|l| {
                let k = l.floors.iter().copied().min().unwrap_or(0);
                CarView {
                    z_m: 0.0,
                    v_mps: 0.0,
                    motion: Motion::Standing,
                    floor: Some(k),
                    nearest: k,
                    next_stop: None,
                    stops: Vec::new(),
                    door: DoorState::Closed,
                    load: 0,
                    direction: 0,
                }
            })
            .collect();
        let eta = layout.lifts.iter().map(|_| vec![0.0; layout.floors.len()]).collect();
        RemoteBank { layout, state: BankState { now: 0.0, cars, eta }, commands: Vec::new() }
    }

    /// The state the service sees.
    pub fn state(&self) -> &BankState {
        &self.state
    }

    /// Checks a state against the layout: every number finite, the clock not going back,
    /// one car and one ETA row per lift, floors within the layout. The error names the field.
    pub fn check(&self, s: &BankState) -> Result<(), String> {
        let (lifts, floors) = (self.layout.lifts.len(), self.layout.floors.len());
        if !s.now.is_finite() || s.now < self.state.now {
            return Err(format!("state.now = {}: must be finite and not before {}", s.now, self.state.now));
        }
        if s.cars.len() != lifts {
            return Err(format!("state.cars: {} cars, the layout has {lifts}", s.cars.len()));
        }
        if s.eta.len() != lifts || s.eta.iter().any(|r| r.len() != floors) {
            return Err(format!("state.eta: must be {lifts} rows of {floors} floors"));
        }
        for (l, c) in s.cars.iter().enumerate() {
            if !(c.z_m.is_finite() && c.v_mps.is_finite()) {
                return Err(format!("state.cars[{l}]: z_m and v_mps must be finite"));
            }
            let bad_floor = c.floor.is_some_and(|k| k >= floors)
                || c.nearest >= floors
                || c.next_stop.is_some_and(|k| k >= floors)
                || c.stops.iter().any(|&k| k >= floors);
            if bad_floor {
                return Err(format!("state.cars[{l}]: a floor index outside the layout's {floors} floors"));
            }
            if c.direction.abs() > 1 {
                return Err(format!("state.cars[{l}].direction = {}: must be -1, 0 or 1", c.direction));
            }
        }
        for (l, row) in s.eta.iter().enumerate() {
            if let Some(k) = row.iter().position(|e| !(e.is_finite() && *e >= 0.0)) {
                return Err(format!("state.eta[{l}][{k}] = {}: must be finite and ≥ 0", row[k]));
            }
        }
        Ok(())
    }
}

impl Bank for RemoteBank {
    fn layout(&self) -> Layout {
        self.layout.clone()
    }

    fn now(&self) -> f64 {
        self.state.now
    }

    fn car(&self, lift: usize) -> CarView {
        self.state.cars[lift].clone()
    }

    fn eta(&self, lift: usize, floor: usize) -> f64 {
        self.state.eta[lift][floor]
    }

    fn stop_at(&mut self, lift: usize, floor: usize) {
        let c = &mut self.state.cars[lift];
        if !c.stops.contains(&floor) {
            c.stops.push(floor);
        }
        self.commands.push(Command::StopAt { lift, floor });
    }

    fn skip(&mut self, lift: usize, floor: usize) {
        let c = &mut self.state.cars[lift];
        c.stops.retain(|&k| k != floor);
        if c.next_stop == Some(floor) {
            c.next_stop = None;
        }
        self.commands.push(Command::Skip { lift, floor });
    }

    fn hold_doors(&mut self, lift: usize, hold: bool) {
        self.commands.push(Command::HoldDoors { lift, hold });
    }

    /// The clock is the simulator's: its states move it, not this.
    fn advance(&mut self, _dt: f64) {}

    fn feed(&mut self, state: BankState) -> Result<(), String> {
        self.check(&state)?;
        self.state = state;
        Ok(())
    }

    fn take_commands(&mut self) -> Vec<Command> {
        std::mem::take(&mut self.commands)
    }
}

#[cfg(feature = "client")]
pub use link::BankLink;

#[cfg(feature = "client")]
mod link {
    use super::{BankState, Command, Frame};
    use crate::bank::Layout;
    use crate::error::{Error, Result};
    use std::net::TcpStream;
    use std::time::Duration;
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    use tokio_tungstenite::tungstenite::stream::MaybeTlsStream;
    use tokio_tungstenite::tungstenite::{self, Message, WebSocket};

    /// The simulator's end of the bridge: a blocking socket, one state out and its
    /// commands back per step.
    pub struct BankLink {
        ws: WebSocket<MaybeTlsStream<TcpStream>>,
    }

    impl BankLink {
        /// Connects to `url` (the server's base, `http://ip:port`) with the server's client
        /// credentials, says `layout` and waits for the server to accept it. Each reply
        /// is awaited at most `timeout`.
        pub fn connect(
            url: &str,
            client_id: &str,
            client_secret: &str,
            layout: &Layout,
            timeout: Duration,
        ) -> Result<BankLink> {
            let base = url.trim_end_matches('/');
            let Some(rest) = base.strip_prefix("http://") else {
                return Err(Error::Config { field: "url".into(), message: format!("{url}: must start with http://") });
            };
            let mut req = format!("ws://{rest}/sim/bank")
                .into_client_request()
                .map_err(|e| Error::Config { field: "url".into(), message: format!("{url}: {e}") })?;
            let auth = crate::client::basic_auth(client_id, client_secret);
            let value = tungstenite::http::HeaderValue::from_str(&auth)
                .map_err(|e| Error::Config { field: "client_id".into(), message: e.to_string() })?;
            req.headers_mut().insert("Authorization", value);
            let (ws, _) = match tungstenite::connect(req) {
                Ok(x) => x,
                Err(tungstenite::Error::Http(resp)) => {
                    let status = resp.status().as_u16();
                    let body =
                        resp.body().as_ref().map(|b| String::from_utf8_lossy(b).into_owned()).unwrap_or_default();
                    return Err(Error::Http { what: "bank bridge handshake", status, message: body });
                }
                Err(tungstenite::Error::Io(source)) => {
                    return Err(Error::Io { context: format!("connecting to {base}/sim/bank"), source });
                }
                Err(e) => return Err(Error::Protocol(format!("bank bridge handshake: {e}"))),
            };
            if let MaybeTlsStream::Plain(s) = ws.get_ref() {
                s.set_read_timeout(Some(timeout))
                    .map_err(|source| Error::Io { context: "bank bridge read timeout".into(), source })?;
                // One small frame per step each way: no Nagle delay.
                let _ = s.set_nodelay(true);
            }
            let mut link = BankLink { ws };
            link.send(&Frame::Hello { layout: layout.clone() })?;
            match link.receive()? {
                Frame::Ready => Ok(link),
                other => Err(Error::Protocol(format!("bank bridge: expected ready, got {other:?}"))),
            }
        }

        /// Sends one state and returns the commands for the next step.
        pub fn exchange(&mut self, state: BankState) -> Result<Vec<Command>> {
            self.send(&Frame::State(state))?;
            match self.receive()? {
                Frame::Commands { commands } => Ok(commands),
                other => Err(Error::Protocol(format!("bank bridge: expected commands, got {other:?}"))),
            }
        }

        fn send(&mut self, f: &Frame) -> Result<()> {
            let text = serde_json::to_string(f).map_err(|e| Error::Protocol(e.to_string()))?;
            self.ws.send(Message::Text(text.into())).map_err(|e| Error::Protocol(format!("bank bridge send: {e}")))
        }

        /// The next frame; an `error` frame from the server is its message as the error.
        fn receive(&mut self) -> Result<Frame> {
            loop {
                let m = self.ws.read().map_err(|e| match e {
                    tungstenite::Error::Io(source) => {
                        Error::Io { context: "bank bridge: waiting for the server".into(), source }
                    }
                    e => Error::Protocol(format!("bank bridge: {e}")),
                })?;
                match m {
                    Message::Text(t) => {
                        let f: Frame = serde_json::from_str(&t)
                            .map_err(|e| Error::Protocol(format!("bank bridge frame {t:?}: {e}")))?;
                        if let Frame::Error { message } = f {
                            return Err(Error::Protocol(format!("the elevator server refused the bridge: {message}")));
                        }
                        return Ok(f);
                    }
                    Message::Close(c) => {
                        let why = c.map(|c| c.reason.to_string()).unwrap_or_default();
                        return Err(Error::Protocol(format!("the elevator server closed the bridge {why}")));
                    }
                    _ => continue,
                }
            }
        }

        /// Closes the bridge (the server's cars stand still from then on).
        pub fn close(mut self) {
            let _ = self.ws.close(None);
            let _ = self.ws.flush();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bank::{GroupLayout, LiftLayout};

    fn layout() -> Layout {
        Layout {
            floors: vec!["B1".into(), "L1".into(), "L2".into()],
            lifts: vec![
                LiftLayout { name: "A".into(), floors: vec![0, 1, 2], capacity: 8, nominal_speed_mps: 1.0 },
                LiftLayout { name: "B".into(), floors: vec![1, 2], capacity: 8, nominal_speed_mps: 1.0 },
            ],
            groups: vec![GroupLayout { name: "main".into(), lifts: vec![0, 1] }],
        }
    }

    #[test]
    fn a_remote_bank_queues_what_the_service_asks_and_shows_the_stop_at_once() {
        let mut b = RemoteBank::new(layout());
        assert_eq!(b.car(1).floor, Some(1), "a car starts at the lowest floor it serves");
        b.stop_at(0, 2);
        b.stop_at(0, 2);
        b.hold_doors(1, true);
        b.skip(0, 2);
        assert!(b.car(0).stops.is_empty());
        assert_eq!(
            b.take_commands(),
            vec![
                Command::StopAt { lift: 0, floor: 2 },
                Command::StopAt { lift: 0, floor: 2 },
                Command::HoldDoors { lift: 1, hold: true },
                Command::Skip { lift: 0, floor: 2 },
            ]
        );
        assert!(b.take_commands().is_empty());
    }

    #[test]
    fn a_bad_state_is_refused_with_its_field_and_the_last_good_one_kept() {
        let mut b = RemoteBank::new(layout());
        let good = {
            let mut s = b.state().clone();
            s.now = 2.0;
            s
        };
        b.feed(good.clone()).unwrap();
        let mut back = good.clone();
        back.now = 1.0;
        assert!(b.feed(back).unwrap_err().contains("state.now"));
        let mut short = good.clone();
        short.cars.pop();
        assert!(b.feed(short).unwrap_err().contains("state.cars"));
        let mut floor = good.clone();
        floor.cars[1].nearest = 3;
        assert!(b.feed(floor).unwrap_err().contains("state.cars[1]"));
        let mut eta = good.clone();
        eta.eta[0][2] = f64::NAN;
        assert!(b.feed(eta).unwrap_err().contains("state.eta[0][2]"));
        assert_eq!(b.state(), &good);
    }

    #[test]
    fn frames_read_back_as_written_and_commands_out_of_the_layout_are_refused() {
        let b = RemoteBank::new(layout());
        for f in [
            Frame::Hello { layout: layout() },
            Frame::Ready,
            Frame::State(b.state().clone()),
            Frame::Commands { commands: vec![Command::HoldDoors { lift: 0, hold: false }] },
            Frame::Error { message: "no".into() },
        ] {
            let text = serde_json::to_string(&f).unwrap();
            assert_eq!(serde_json::from_str::<Frame>(&text).unwrap(), f, "{text}");
        }
        let mut target = RemoteBank::new(layout());
        let err = apply(&mut target, &layout(), &Command::StopAt { lift: 2, floor: 0 }).unwrap_err();
        assert!(err.contains("lift 2 of 2"), "{err}");
        let err = apply(&mut target, &layout(), &Command::Skip { lift: 0, floor: 3 }).unwrap_err();
        assert!(err.contains("floor 3 of 3"), "{err}");
        let mut other = layout();
        other.lifts[1].capacity = 4;
        assert!(layout_difference(&layout(), &other).unwrap().contains("lift \"B\""));
        assert_eq!(layout_difference(&layout(), &layout()), None);
    }
}
