//! The site's identifiers: building and group ids, area ids of landings and decks, action
//! ids, terminals, socket lifetimes. KONE's ids are per site and opaque; ours come from
//! this configuration and clients look them up through `common-api` `config`/`actions`.

use crate::bank::Layout;
use serde::{Deserialize, Serialize};

/// The identifiers and limits a simulated site serves. Defaults follow KONE's public
/// examples: landing areas 1000, 2000, … (floor index + 1 times 1000, so the third floor
/// of the built-in building is area 3000), destination-call actions 2 and 3, terminals 1
/// and 2, and deck areas `1_000_000 × group + 1000 × lift + 10` (lift 1 of group 1 is
/// 1001010).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SiteOptions {
    /// The building id without the `building:` prefix.
    pub building: String,
    /// Landing area of floor index 0.
    pub area_base: u64,
    /// Landing area step between floors.
    pub area_step: u64,
    /// Action ids accepted as destination calls.
    pub destination_actions: Vec<u64>,
    /// Terminal ids that may give calls.
    pub terminals: Vec<u64>,
    /// A socket without any frame from its client for this long is closed (s). KONE: 60.
    pub idle_timeout_s: f64,
    /// Maximum socket lifetime (s). KONE: 2 h.
    pub max_socket_s: f64,
    /// Longest subscription (s). KONE: 300.
    pub max_subscription_s: f64,
    /// Token lifetime (s). KONE: 3600.
    pub token_lifetime_s: f64,
    /// Largest accepted frame (bytes).
    pub max_frame_bytes: usize,
    /// More frames than this in one second from one connection closes it.
    pub max_frames_per_s: u32,
    /// Calls one session may have in progress (from receipt to `served` or `cancelled`);
    /// one more is refused with 429.
    pub max_calls_per_session: usize,
    /// Subscriptions (group and topic pattern) one session may hold; a request that would
    /// pass it is refused with 429.
    pub max_subscriptions_per_session: usize,
    /// A call that no car has room for (full, or every car out of reach) waits in
    /// allocation this long, in arrival order, before it is cancelled
    /// `no_lifts_available` (s).
    pub queue_timeout_s: f64,
    /// Request ids one connection remembers for its duplicate check; past this the oldest
    /// is forgotten (a client reuses an id only after this many others).
    pub max_request_ids: usize,
    /// Longest accepted request id (bytes); a longer one is refused with 400.
    pub max_request_id_bytes: usize,
}

impl Default for SiteOptions {
    fn default() -> Self {
        SiteOptions {
            building: "storey".into(),
            area_base: 1000,
            area_step: 1000,
            destination_actions: vec![2, 3],
            terminals: vec![1, 2],
            idle_timeout_s: 60.0,
            max_socket_s: 7200.0,
            max_subscription_s: 300.0,
            token_lifetime_s: 3600.0,
            max_frame_bytes: 64 * 1024,
            max_frames_per_s: 200,
            max_calls_per_session: 8,
            max_subscriptions_per_session: 64,
            queue_timeout_s: 120.0,
            max_request_ids: 1024,
            max_request_id_bytes: 128,
        }
    }
}

/// The ids of one site, resolved against a bank's layout.
#[derive(Clone, Debug, PartialEq)]
pub struct Site {
    /// Options it was made from.
    pub options: SiteOptions,
    /// `building:<id>`.
    pub building_id: String,
    /// Floor names.
    pub floors: Vec<String>,
    /// Per lift: (group index, lift id within the group, its deck area).
    pub lifts: Vec<(usize, u64, u64)>,
    /// Per group: its lifts (indices) in lift-id order.
    pub groups: Vec<Vec<usize>>,
    /// Per lift: floors served.
    pub served: Vec<Vec<usize>>,
}

impl Site {
    /// Ids for `layout`.
    pub fn new(options: SiteOptions, layout: &Layout) -> Site {
        let mut lifts = vec![(0, 0, 0); layout.lifts.len()];
        let mut groups = Vec::new();
        for (g, group) in layout.groups.iter().enumerate() {
            for (n, &l) in group.lifts.iter().enumerate() {
                let id = n as u64 + 1;
                if let Some(slot) = lifts.get_mut(l) {
                    *slot = (g, id, 1_000_000 * (g as u64 + 1) + 1000 * id + 10);
                }
            }
            groups.push(group.lifts.clone());
        }
        Site {
            building_id: format!("building:{}", options.building),
            options,
            floors: layout.floors.clone(),
            lifts,
            groups,
            served: layout.lifts.iter().map(|l| l.floors.clone()).collect(),
        }
    }

    /// The group id string of group `g` (`"1"` for the first).
    pub fn group_id(g: usize) -> String {
        (g + 1).to_string()
    }

    /// The token scope that lets a client call cars of group `group` (its id string) in
    /// building `building` (the id without `building:`).
    pub fn call_scope(building: &str, group: &str) -> String {
        format!("callgiving/group:{building}:{group}")
    }

    /// The group index of a group id string.
    pub fn group_index(&self, id: &str) -> Option<usize> {
        id.parse::<usize>().ok().filter(|&g| g >= 1 && g <= self.groups.len()).map(|g| g - 1)
    }

    /// Landing area of floor `k`.
    pub fn area(&self, k: usize) -> u64 {
        self.options.area_base + self.options.area_step * k as u64
    }

    /// Floor of a landing area.
    pub fn floor_of_area(&self, area: u64) -> Option<usize> {
        let o = &self.options;
        if area < o.area_base || o.area_step == 0 || !(area - o.area_base).is_multiple_of(o.area_step) {
            return None;
        }
        let k = ((area - o.area_base) / o.area_step) as usize;
        (k < self.floors.len()).then_some(k)
    }

    /// Group floor id of floor `k` (1-based, as KONE's `group_floor_id`).
    pub fn group_floor_id(k: usize) -> u64 {
        k as u64 + 1
    }

    /// The lift (index) whose deck area is `area`.
    pub fn lift_of_deck(&self, area: u64) -> Option<usize> {
        self.lifts.iter().position(|l| l.2 == area)
    }
}
