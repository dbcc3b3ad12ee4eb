//! The `site-monitoring` side of the service: each lift's `position`, `doors`, `status`,
//! `stopping` and `next_stop_eta` frames, sent when what they say changes.

use super::{Call, Phase, Service};
use crate::bank::{Bank, CarView, DoorState, Motion};
use crate::protocol;
use crate::site::Site;
use serde_json::{Value, json};

impl<B: Bank> Service<B> {
    /// Monitoring frames of one lift: all of them when `last` is `None`, else those that
    /// changed since `last`.
    pub(super) fn lift_frames(&self, lift: usize, car: &CarView, last: Option<&CarView>) -> Vec<(String, Value)> {
        let (_, id, deck) = self.site.lifts[lift];
        let time = self.time();
        let mut out = Vec::new();
        let dir = match car.direction {
            1 => "UP",
            -1 => "DOWN",
            _ => "NONE",
        };
        let motion = match car.motion {
            Motion::Standing => "STANDING",
            Motion::Starting => "STARTING",
            Motion::Moving => "MOVING",
            Motion::Decelerating => "DECELERATING",
        };
        let adv = car.next_stop.unwrap_or(car.nearest);
        if last.is_none_or(|l| l.motion != car.motion || l.nearest != car.nearest || l.direction != car.direction) {
            out.push((
                format!("lift_{id}/position"),
                json!({
                    "time": time, "dir": dir, "coll": dir, "moving_state": motion, "area": deck,
                    "cur": Site::group_floor_id(car.nearest), "adv": Site::group_floor_id(adv),
                    "door": car.floor.is_some(), "z_m": car.z_m,
                }),
            ));
        }
        if last.is_none_or(|x| x.door != car.door) {
            let state = match car.door {
                DoorState::Closed => "CLOSED",
                DoorState::Opening => "OPENING",
                DoorState::Opened => "OPENED",
                DoorState::Closing => "CLOSING",
            };
            out.push((
                format!("lift_{id}/doors"),
                json!({ "time": time, "area": deck, "landing": self.site.area(car.nearest), "lift_side": 1, "state": state }),
            ));
        }
        if last.is_none() {
            out.push((format!("lift_{id}/status"), self.status_data(lift)));
        }
        if last.is_none_or(|x| x.next_stop != car.next_stop) || last.is_none_or(|x| x.load != car.load) {
            let next = car.next_stop.map(|k| self.site.area(k));
            let eta =
                car.next_stop.map(|k| protocol::iso8601(self.epoch_unix_s + self.bank.now() + self.bank.eta(lift, k)));
            let load = 100.0 * car.load as f64 / self.layout.lifts[lift].capacity.max(1) as f64;
            out.push((
                format!("lift_{id}/next_stop_eta"),
                json!({ "time": time, "eta": eta, "decks": { "area": deck, "next_stop": next,
                    "current_position": self.site.area(car.nearest), "load_percentage": load.round() } }),
            ));
        }
        if let (Some(last), Some(k)) = (last, car.next_stop)
            && car.motion == Motion::Decelerating
            && last.motion != Motion::Decelerating
        {
            let mine = |f: &dyn Fn(&Call) -> bool| -> Vec<u64> {
                self.calls.iter().filter(|(_, c)| c.lift == Some(lift) && f(c)).map(|(&i, _)| i).collect()
            };
            let inbound = mine(&|c| c.from == k && c.phase == Phase::Fixed);
            let outbound = mine(&|c| c.to == k && matches!(c.phase, Phase::Riding | Phase::Arriving));
            out.push((
                format!("lift_{id}/stopping"),
                json!({ "time": time, "decks": { "area": deck, "doors": [{ "landing": self.site.area(k), "lift_side": 1,
                    "inbound": inbound, "outbound": outbound }] } }),
            ));
        }
        out
    }

    pub(super) fn publish_status(&mut self, lift: usize) {
        let d = self.status_data(lift);
        let (group, id, _) = self.site.lifts[lift];
        self.publish(group, &format!("lift_{id}/status"), d);
    }

    pub(super) fn status_data(&self, lift: usize) -> Value {
        let deck = self.site.lifts[lift].2;
        let oos = self.lifts[lift].out_of_service;
        json!({
            "time": self.time(),
            "fault_active": oos,
            "lift_mode": if oos { -1 } else { 0 },
            "nominal_speed": self.layout.lifts[lift].nominal_speed_mps,
            "decks": [{ "area": deck, "alarm": false }],
        })
    }

    pub(super) fn monitor(&mut self) {
        let now = self.bank.now();
        for lift in 0..self.lifts.len() {
            let car = self.bank.car(lift);
            let last = self.lifts[lift].last.clone();
            let frames = match &last {
                None => Vec::new(),
                Some(l) => self.lift_frames(lift, &car, Some(l)),
            };
            let (group, id, deck) = self.site.lifts[lift];
            for (t, d) in frames {
                self.publish(group, &t, d);
            }
            // Doors held open by someone in the doorway past the dwell: nudging.
            let l = &self.lifts[lift];
            if now < l.person_until && !l.nudging && l.open_since.is_some_and(|t| now - t > 1.0) {
                self.lifts[lift].nudging = true;
                let d = json!({ "time": self.time(), "area": deck, "landing": self.site.area(car.nearest),
                    "lift_side": 1, "state": "NUDGING" });
                self.publish(group, &format!("lift_{id}/doors"), d);
            }
            self.lifts[lift].last = Some(car);
        }
    }
}
