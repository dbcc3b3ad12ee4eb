//! Docking at the rooftop station by its two AprilTag markers (seed paper IV.D.4,
//! Table 1, Algorithm 2) as phases of [`TaskState::Docking`].
//!
//! The route ends at the node in front of the station's gate; from there the robot
//! does not trust its map localization (the station is dark and not in the map as it is
//! at the moment): sweeps are not registered, the pose moves on by odometry, and every
//! goal comes from a marker. The station's frame (origin at the docking point, x along
//! the axis into the station) has its direction from the map (the dock node and the node
//! before it) and its position from the markers: the outside marker's sightings first,
//! the inside marker's as soon as it is seen (each sighting weighted by 1/d², d its
//! distance: a tag's pose is best near). The phases:
//!
//! - **Searching** (Algorithm 2, line 2): on the axis where the outside marker should be
//!   `dock.view_bearing_deg` off the front camera's axis, facing the gate, looking for
//!   `dock.look_s`; unseen, back off `dock.back_off_m` more and look again, up to
//!   `dock.max_searches` times.
//! - **1, ApproachFar**: the front camera sees the outside marker within α: to the
//!   entrance point (`dock.entrance_m` in front of the gate), turn to face the gate (the
//!   paper's α_f), then in along the axis until the front camera sees the inside marker.
//! - **2, ApproachNear**: steer to the docking point the inside marker gives (α_s) until
//!   it is within β of the base centre.
//! - **3, Stopping**: stand `dock.stop_s` (the paper's 3 s).
//! - **4, Turning**: turn 180° on the spot; the rear camera looks for the inside marker.
//! - **5, Loading**: the rear camera has seen the inside marker for γ: the cover is open
//!   and the station is asked to load ([`StationRequest::Load`]); docked.
//! - **6, Departing**: loaded ([`crate::StationEvent::Loaded`]) or given a goal: out
//!   through the gate until the rear camera has seen the outside marker for γ.
//! - **7, ToDriving**: registration resumes from the odometry pose; `elevator.settle_scans`
//!   accepted sweeps in a row and the robot drives (or is idle); without them it
//!   re-initialises once around where it stands, then fails.
//!
//! Recovery: the marker an approach steers by unseen for `dock.look_s` → stop, back out to
//! the entrance point looking for it, then search again (**BackingOff**); something in the
//! swept box (a person in the entrance) → stand and wait, a typed failure after
//! `dock.blocked_timeout_s`.

use super::Robot;
use super::motion::{Drive, Move, Settle, Settled, straight, turn_to};
use crate::config::{CameraMount, DockOptions, MarkerConfig};
use crate::frame::{CameraId, SensorFrame};
use crate::output::{MarkerSighting, Request, RobotEvent, StationRequest, Velocity};
use crate::pose::{Pose2, between, compose, wrap};
use crate::state::{BlockReason, DockFailure, DockPhase, Reason, TaskState};
use crate::{Error, Result};
use std::f64::consts::PI;
use storey_map::{FloorId, NodeKind};
use storey_perceive::apriltag::{GrayImage, TagDetection, TagDetector, TagOptions, tag_pose};

/// A sighting with a larger corner reprojection error is not used (px).
const MAX_RMS_PX: f64 = 1.5;
/// A turn is done within this much of its heading (rad).
const TURN_TOLERANCE_RAD: f64 = 0.02;
/// A tag whose image spans this many pixels or more is found in every image (the
/// simulator's 640 × 480 frames: 0.16 m tags within 3.2 m, 0.3 m ones at 4 m and more);
/// farther, in some, and a marker unseen there is not lost.
const RELIABLE_PX: f64 = 16.0;
/// A camera whose last image showed every station marker in it with sides of at least
/// this many pixels finds quads in its next image on every second pixel (px): in the
/// simulator's station, every second pixel finds 0.16 m tags down to 15 px (2.2 m).
const NEAR_SIDE_PX: f64 = 20.0;
/// In the 180° turn the rear camera is asked for images once the turn left is below this
/// (rad): the inside marker is straight behind at the end, and the camera sees 45° to
/// each side.
const TURN_VIEW_RAD: f64 = std::f64::consts::FRAC_PI_3;
/// Leaving, the rear camera is asked for images once it is this close to the outside
/// marker's wall, along the axis (m).
const WALL_VIEW_M: f64 = 0.5;
/// The final alignment by the inside marker behind ends within this (rad).
const ALIGN_TOLERANCE_RAD: f64 = 0.006;
/// Positions on the way (not the docking point) are reached within this (m).
const WAYPOINT_TOLERANCE_M: f64 = 0.05;
/// The inside marker should be in view once the base is this far in through the gate
/// (m); unseen for `dock.look_s` from there, it is lost.
const INSIDE_EXPECTED_M: f64 = 1.5;

/// Sightings farther than this share over the nearest one are not averaged: a small tag's
/// range is biased short by a few percent at 3-4 m (3 % at 3.9 m in the simulator's
/// images), within 1 % at 1.5 m.
const NEAR_SHARE: f64 = 1.25;
/// Sightings kept per marker (the nearest).
const KEPT: usize = 64;

/// The marker detectors. Most of a docking's images are taken in its last metres, where
/// the markers are large: a camera whose last image showed the station's markers with
/// sides of [`NEAR_SIDE_PX`] or more searches its next one for quads on every second
/// pixel (`quad_decimate` 2, a quarter of the pixels; the corners are refined and the
/// bits decoded on the full image, so the pose is as precise); one that saw a small
/// marker or none searches the full image, where a 16 px tag is still found.
pub(super) struct MarkerEyes {
    full: TagDetector,
    near: TagDetector,
    /// Per camera (front, rear): the last image's markers were all large.
    near_for: [bool; 2],
}

impl MarkerEyes {
    pub(super) fn new() -> Result<MarkerEyes> {
        let err = |e| Error::Map(format!("the marker detector: {e}"));
        let full = TagDetector::new(TagOptions::default()).map_err(err)?;
        let near = TagDetector::new(TagOptions { quad_decimate: 2, ..TagOptions::default() }).map_err(err)?;
        Ok(MarkerEyes { full, near, near_for: [false; 2] })
    }

    /// The tags in `camera`'s image whose ids are among `ids`, searched for in rows
    /// `first_row..` (see [`marker_rows`]).
    fn detect(&mut self, camera: CameraId, gray: &GrayImage, ids: [u32; 2], first_row: usize) -> Vec<TagDetection> {
        let slot = match camera {
            CameraId::Front => 0,
            CameraId::Rear => 1,
        };
        let detector = if self.near_for[slot] { &mut self.near } else { &mut self.full };
        let found: Vec<TagDetection> =
            detector.detect_below(gray, first_row).into_iter().filter(|d| ids.contains(&d.id)).collect();
        let side =
            |d: &TagDetection| (0..4).map(|i| dist(d.corners[i], d.corners[(i + 1) % 4])).fold(f64::INFINITY, f64::min);
        self.near_for[slot] = !found.is_empty() && found.iter().all(|d| side(d) >= NEAR_SIDE_PX);
        found
    }
}

/// Rows above a marker's projection searched all the same (px): the quad's white border
/// and a camera a little off level.
const ROW_MARGIN_PX: f64 = 8.0;

/// The first image row of `mount` where the station's markers can appear: a level camera
/// sees a point below its height below the horizon row `cy`, at any distance. So with
/// both markers' heights known and their tops (the white border included: a tag36h11 is
/// 10/8 of its black square) below the camera, the rows from `cy` less a margin; else 0.
pub(super) fn marker_rows(mount: &CameraMount, dock: &DockOptions) -> usize {
    let top = |m: &MarkerConfig| m.z_m.map(|z| z + 0.5 * 1.25 * m.size_m);
    match (top(&dock.outside_marker), top(&dock.inside_marker)) {
        (Some(a), Some(b)) if a.max(b) < mount.z_m => (mount.cy - ROW_MARGIN_PX).floor().max(0.0) as usize,
        _ => 0,
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// What one step's images showed of the markers (reset at every step).
#[derive(Clone, Copy, Debug, Default)]
struct Seen {
    /// The front camera's nearest sightings of the outside and inside markers (m).
    front_outside_m: Option<f64>,
    front_inside_m: Option<f64>,
    /// The rear camera's sighting of the inside marker (base frame).
    rear_inside_xy: Option<[f64; 2]>,
}

/// One marker's sightings: its position in the robot's frame each gives, and its
/// distance.
#[derive(Clone, Debug, Default)]
struct Fix {
    sightings: Vec<([f64; 2], f64)>,
    /// When it was last seen (s).
    last: Option<f64>,
}

impl Fix {
    fn add(&mut self, at: [f64; 2], distance_m: f64, stamp: f64) {
        self.sightings.push((at, distance_m));
        if self.sightings.len() > KEPT {
            self.sightings.sort_by(|a, b| a.1.total_cmp(&b.1));
            self.sightings.truncate(KEPT);
        }
        self.last = Some(self.last.map_or(stamp, |l: f64| l.max(stamp)));
    }

    /// The mean position of the sightings within [`NEAR_SHARE`] of the nearest.
    fn mean(&self) -> Option<[f64; 2]> {
        let nearest = self.sightings.iter().map(|s| s.1).fold(f64::INFINITY, f64::min);
        let near = self.sightings.iter().filter(|s| s.1 <= nearest * NEAR_SHARE);
        let (sum, n) = near.fold(([0.0, 0.0], 0usize), |(a, n), s| ([a[0] + s.0[0], a[1] + s.0[1]], n + 1));
        (n > 0).then(|| [sum[0] / n as f64, sum[1] / n as f64])
    }
}

/// A docking in progress.
pub(super) struct Docking {
    /// The dock node (graph index).
    pub(super) node: usize,
    phase: DockPhase,
    since: f64,
    /// The station's axis in the robot's frame (rad; from the map until the rear camera
    /// aligns the base with the inside marker).
    yaw: f64,
    /// The axis in the map frame.
    map_yaw: f64,
    /// The docking point from the map.
    prior: [f64; 2],
    outside: Fix,
    inside: Fix,
    /// Since when the rear camera has seen the inside / outside marker in every image.
    rear_inside_since: Option<f64>,
    rear_outside_since: Option<f64>,
    /// This step's sightings.
    seen: Seen,
    searches: usize,
    /// Searching: standing at the viewing point since; the approach: at the entrance.
    looking_since: Option<f64>,
    at_entrance: bool,
    /// Since when the base has been `INSIDE_EXPECTED_M` in through the gate.
    inside_since: Option<f64>,
    /// The turn ended at.
    turned_at: Option<f64>,
    blocked_since: Option<f64>,
    load_asked: bool,
    loaded: bool,
    /// The goal to drive to after the departure.
    goal: Option<String>,
    next_image: f64,
    /// Settling in out of the station.
    settle: Settle,
}

impl Robot {
    /// Whether a docking keeps the map registration off (every phase but the last).
    pub(super) fn docking_blind(&self) -> bool {
        self.docking.as_ref().is_some_and(|d| d.phase != DockPhase::ToDriving)
    }

    /// The dock node's neighbour on its floor: the node the station is entered from, where
    /// a route to the dock ends.
    pub(super) fn station_front(&self, dock: usize) -> Option<[f64; 2]> {
        self.graph
            .edges
            .iter()
            .find_map(|e| match (e.from == dock, e.to == dock) {
                (true, false) => Some(e.to),
                (false, true) => Some(e.from),
                _ => None,
            })
            .map(|n| self.graph.nodes[n].position)
    }

    /// Whether graph node `n` is a docking station.
    pub(super) fn is_dock(&self, n: usize) -> bool {
        self.graph.nodes.get(n).is_some_and(|n| n.kind == NodeKind::Dock)
    }

    /// Starts docking at dock node `dock` in `phase` (the route ended in front of it, or
    /// the robot stands docked).
    fn begin_docking(&mut self, dock: usize, phase: DockPhase, reason: Reason, now: f64) -> bool {
        let Some(front) = self.station_front(dock) else {
            self.dock_fail(DockFailure::NoStation, now);
            return false;
        };
        let prior = self.graph.nodes[dock].position;
        let yaw = (prior[1] - front[1]).atan2(prior[0] - front[0]);
        let settle = Settle::new(self.config.elevator.settle_scans);
        self.docking = Some(Docking {
            node: dock,
            phase,
            since: now,
            yaw,
            map_yaw: yaw,
            prior,
            outside: Fix::default(),
            inside: Fix::default(),
            rear_inside_since: None,
            rear_outside_since: None,
            seen: Seen::default(),
            searches: 0,
            looking_since: None,
            at_entrance: false,
            inside_since: None,
            turned_at: None,
            blocked_since: None,
            load_asked: false,
            loaded: false,
            goal: None,
            next_image: now,
            settle,
        });
        self.transition(TaskState::Docking { phase, goal: None }, reason);
        true
    }

    /// The route to dock node `dock` ended in front of the station.
    pub(super) fn station_reached(&mut self, dock: usize, now: f64) {
        self.active = None;
        self.begin_docking(dock, DockPhase::Searching, Reason::StationReached, now);
    }

    /// Declares the robot docked at the station it stands in (turned for loading, as at
    /// power-up there): the robot asks to be loaded and leaves by the markers when loaded
    /// or given a goal. An error when it is not localized or no dock node of the map is
    /// within 1 m.
    pub fn start_docked(&mut self) -> Result<()> {
        let a = self.anchor.ok_or_else(|| Error::NotReady("start_docked before the robot is localized".into()))?;
        let near = |n: &storey_map::Node| {
            n.floor == a.floor && (n.position[0] - a.base[0]).hypot(n.position[1] - a.base[1]) < 1.0
        };
        let dock = (0..self.graph.nodes.len())
            .find(|&i| self.is_dock(i) && near(&self.graph.nodes[i]))
            .ok_or_else(|| Error::NotReady(format!("no dock node within 1 m of {:?}", a.base)))?;
        let now = self.last_step.unwrap_or(a.stamp);
        if self.begin_docking(dock, DockPhase::Loading, Reason::InsideMarkerBehind, now) {
            Ok(())
        } else {
            Err(Error::Map(format!("dock node {dock} has no neighbour to give the station's axis")))
        }
    }

    /// A goal given while docking: docked, the robot leaves; still approaching, the
    /// docking is dropped (unless the goal is the station itself).
    pub(super) fn docking_goal(&mut self, goal: &str, goal_node: usize, now: f64) -> bool {
        let Some(phase) = self.docking.as_ref().map(|d| d.phase) else { return false };
        match phase {
            DockPhase::Searching | DockPhase::ApproachFar | DockPhase::ApproachNear | DockPhase::BackingOff => {
                if self.is_dock(goal_node) {
                    // Already on the way in.
                    self.active = None;
                    return true;
                }
                self.drop_docking(now);
                false
            }
            DockPhase::Stopping | DockPhase::Turning | DockPhase::Loading => {
                if let Some(d) = self.docking.as_mut() {
                    d.goal = Some(goal.to_owned());
                }
                self.dock_phase(DockPhase::Departing, Reason::Loaded, now);
                false
            }
            DockPhase::Departing | DockPhase::ToDriving => {
                if let Some(d) = self.docking.as_mut() {
                    d.goal = Some(goal.to_owned());
                }
                false
            }
        }
    }

    /// A message from the station.
    pub(super) fn on_station(&mut self, e: &crate::StationEvent, now: f64) {
        let crate::StationEvent::Loaded { parcels } = e;
        let Some(d) = self.docking.as_mut() else {
            self.events.push(RobotEvent::Unexpected(crate::InEvent::Station(e.clone())));
            return;
        };
        tracing::info!(parcels, "loaded");
        if self.center.is_some() {
            // Out only with a tour: the center gives it in answer to the departure.
            self.report_departure();
            return;
        }
        d.loaded = true;
        if d.phase == DockPhase::Loading {
            self.dock_phase(DockPhase::Departing, Reason::Loaded, now);
        }
    }

    /// Called by a sweep while settling out of the station.
    pub(super) fn dock_settle_sweep(&mut self, accepted: bool) {
        if let Some(d) = self.docking.as_mut().filter(|d| d.phase == DockPhase::ToDriving) {
            d.settle.sweep(accepted);
        }
    }

    fn dock_phase(&mut self, phase: DockPhase, reason: Reason, now: f64) {
        let Some(d) = self.docking.as_mut() else { return };
        d.phase = phase;
        d.since = now;
        d.blocked_since = None;
        d.looking_since = None;
        let goal = d.goal.clone();
        self.transition(TaskState::Docking { phase, goal }, reason);
    }

    /// Ends the docking where the robot stands: registration resumes from the odometry
    /// pose if it was off.
    pub(super) fn drop_docking(&mut self, now: f64) {
        let pose = if self.docking_blind() { self.pose_at(now) } else { None };
        self.docking = None;
        if let Some(p) = pose {
            self.resume_registration(p.pose, now);
        }
    }

    fn dock_fail(&mut self, failure: DockFailure, now: f64) {
        self.drop_docking(now);
        let reason = BlockReason::Dock(failure);
        self.transition(TaskState::Blocked { goal: "dock".into(), reason }, Reason::DockFailed);
    }

    /// Reads this frame's camera images: the station's markers in them, into the fixes.
    fn see_markers(&mut self, frame: &SensorFrame) {
        if self.docking.is_none() {
            return;
        }
        let o = self.config.dock.clone();
        // (camera, is the outside marker, the marker in the robot's frame, in the base frame, stamp).
        let mut seen = Vec::new();
        let mut rear = Vec::new();
        for (camera, image) in &frame.cameras {
            let mount = match camera {
                CameraId::Front => self.config.front_camera.clone(),
                CameraId::Rear => self.config.rear_camera.clone(),
            };
            let gray = match GrayImage::new(image.width, image.height, &image.pixels) {
                Ok(g) => g,
                Err(e) => {
                    tracing::warn!(%e, ?camera, "camera image not used");
                    continue;
                }
            };
            let Some(at) = self.pose_at(image.stamp).map(|p| p.pose) else { continue };
            let (mut saw_outside, mut saw_inside) = (false, false);
            let first_row = marker_rows(&mount, &o);
            for det in self.eyes.detect(*camera, &gray, [o.outside_marker.id, o.inside_marker.id], first_row) {
                let outside = det.id == o.outside_marker.id;
                let marker = if outside { &o.outside_marker } else { &o.inside_marker };
                let Ok(p) = tag_pose(&det, &mount.intrinsics(), marker.size_m) else { continue };
                if !(p.rms_px < MAX_RMS_PX && p.translation[2] > 0.0) {
                    continue;
                }
                let base_xy = mount.to_base(p.translation);
                let distance_m = base_xy[0].hypot(base_xy[1]);
                self.markers.push(MarkerSighting {
                    camera: *camera,
                    id: det.id,
                    base_xy,
                    distance_m,
                    stamp: image.stamp,
                });
                // The marker in the robot's frame.
                let m = compose(at, [base_xy[0], base_xy[1], 0.0]);
                seen.push((*camera, outside, [m[0], m[1]], base_xy, image.stamp));
                saw_outside |= outside;
                saw_inside |= !outside;
            }
            if *camera == CameraId::Rear {
                rear.push((image.stamp, saw_inside, saw_outside));
            }
        }
        let Some(d) = self.docking.as_mut() else { return };
        d.seen = Seen::default();
        for (camera, outside, at, base_xy, stamp) in seen {
            let distance_m = base_xy[0].hypot(base_xy[1]);
            if camera == CameraId::Rear && !outside {
                d.seen.rear_inside_xy = Some(base_xy);
            }
            if outside {
                d.outside.add(at, distance_m, stamp);
            } else {
                d.inside.add(at, distance_m, stamp);
            }
            if camera == CameraId::Front {
                let slot = if outside { &mut d.seen.front_outside_m } else { &mut d.seen.front_inside_m };
                *slot = Some(slot.map_or(distance_m, |v: f64| v.min(distance_m)));
            }
        }
        for (stamp, inside, outside) in rear {
            d.rear_inside_since = if inside { d.rear_inside_since.or(Some(stamp)) } else { None };
            d.rear_outside_since = if outside { d.rear_outside_since.or(Some(stamp)) } else { None };
        }
    }

    /// One docking step: the command, the cameras wanted next, requests to the station.
    pub(super) fn dock_step(
        &mut self,
        pose: Pose2,
        frame: &SensorFrame,
        lasers: (&[[f64; 2]], &[[f64; 2]]),
        now: f64,
        requests: &mut Vec<Request>,
    ) -> Velocity {
        self.see_markers(frame);
        let o = self.config.dock.clone();
        let Some(d) = self.docking.as_mut() else { return Velocity::default() };
        // The station frame in the robot's: its origin from the nearest marker seen.
        let (s, c) = d.yaw.sin_cos();
        let from = |m: [f64; 2], xy: [f64; 2]| [m[0] - (c * xy[0] - s * xy[1]), m[1] - (s * xy[0] + c * xy[1])];
        let origin = match (d.inside.mean(), d.outside.mean()) {
            (Some(m), _) => from(m, o.inside_marker.xy),
            (None, Some(m)) => from(m, o.outside_marker.xy),
            (None, None) => d.prior,
        };
        let to_frame = |p: [f64; 2]| [origin[0] + c * p[0] - s * p[1], origin[1] + s * p[0] + c * p[1]];
        let along = c * (pose[0] - origin[0]) + s * (pose[1] - origin[1]);
        // A camera is asked for only where a marker can be in its view: in the turn, once
        // the rear camera's axis is within 60° of the way in (its field is 90°); leaving,
        // once the rear camera is within 0.5 m of the outside marker's wall (the marker
        // faces out: from inside the station its back is to the camera).
        let rear_along = along + self.config.rear_camera.x_m * wrap(pose[2] - d.yaw).cos();
        let camera = match d.phase {
            DockPhase::Searching | DockPhase::ApproachFar | DockPhase::ApproachNear | DockPhase::BackingOff => {
                Some(CameraId::Front)
            }
            DockPhase::Turning => (wrap(d.yaw + PI - pose[2]).abs() < TURN_VIEW_RAD).then_some(CameraId::Rear),
            DockPhase::Departing => (rear_along < o.outside_marker.xy[0] + WALL_VIEW_M).then_some(CameraId::Rear),
            DockPhase::Stopping | DockPhase::Loading | DockPhase::ToDriving => None,
        };
        if let Some(c) = camera
            && now + 1e-9 >= d.next_image
        {
            self.cameras_wanted.push(c);
            d.next_image = now + o.camera_period_s;
        }
        let yaw = d.yaw;
        let (front, rear) = lasers;
        let drive =
            Drive { speed_mps: o.approach_mps, turn_rps: o.turn_rps, clearance_m: self.config.elevator.clearance_m };
        let b = self.config.base.clone();
        let go = |to: [f64; 2], reverse: bool, tolerance: f64| {
            straight(&b, &drive, pose, to, reverse, if reverse { rear } else { front }, tolerance)
        };
        let phase = d.phase;
        match phase {
            DockPhase::Searching => {
                if d.seen.front_outside_m.is_some_and(|m| m < o.alpha_m) {
                    self.dock_phase(DockPhase::ApproachFar, Reason::OutsideMarkerSeen, now);
                    return Velocity::default();
                }
                let m = o.outside_marker.xy;
                let tan = o.view_bearing_deg.to_radians().tan().max(1e-3);
                let view =
                    m[0] - m[1].abs().max(0.5) / tan - self.config.front_camera.x_m - d.searches as f64 * o.back_off_m;
                let v = to_frame([view, 0.0]);
                let behind = (v[0] - pose[0]) * pose[2].cos() + (v[1] - pose[1]) * pose[2].sin() < 0.0;
                if d.looking_since.is_none() {
                    match go(v, behind, WAYPOINT_TOLERANCE_M) {
                        Move::Go(v) => return self.dock_moving(v),
                        // No room to back off farther (a wall, a person): look from here.
                        Move::Blocked | Move::Arrived => {}
                    }
                    if let Some(turn) = turn_to(pose, yaw, o.turn_rps, TURN_TOLERANCE_RAD) {
                        return turn;
                    }
                    if let Some(d) = self.docking.as_mut() {
                        d.looking_since = Some(now);
                    }
                    return Velocity::default();
                }
                if d.looking_since.is_some_and(|t| now - t > o.look_s) {
                    d.searches += 1;
                    d.looking_since = None;
                    if d.searches >= o.max_searches {
                        let searches = d.searches;
                        self.dock_fail(DockFailure::MarkerNotFound { searches }, now);
                    }
                }
                Velocity::default()
            }
            DockPhase::ApproachFar => {
                if d.seen.front_inside_m.is_some() {
                    self.dock_phase(DockPhase::ApproachNear, Reason::InsideMarkerSeen, now);
                    return Velocity::default();
                }
                if !d.at_entrance {
                    let e = to_frame([o.gate_xy[0] - o.entrance_m, o.gate_xy[1]]);
                    match go(e, false, WAYPOINT_TOLERANCE_M) {
                        Move::Go(v) => return self.dock_moving(v),
                        Move::Blocked => return self.dock_blocked(now),
                        Move::Arrived => {}
                    }
                    if let Some(turn) = turn_to(pose, yaw, o.turn_rps, TURN_TOLERANCE_RAD) {
                        return turn;
                    }
                    d.at_entrance = true;
                }
                if along > o.gate_xy[0] + INSIDE_EXPECTED_M {
                    let since = *d.inside_since.get_or_insert(now);
                    if now - since > o.look_s {
                        self.dock_phase(DockPhase::BackingOff, Reason::MarkerLost, now);
                        return Velocity::default();
                    }
                }
                // At the docking point by the outside marker alone, the inside one never
                // seen: it is lost.
                let m = go(to_frame([0.0, 0.0]), false, o.tolerance_m);
                self.dock_go(m, now, (DockPhase::BackingOff, Reason::MarkerLost))
            }
            DockPhase::ApproachNear => {
                if d.seen.front_inside_m.is_some_and(|m| m <= o.beta_m) {
                    self.dock_phase(DockPhase::Stopping, Reason::DockPointReached, now);
                    return Velocity::default();
                }
                let reliable = o.inside_marker.size_m * self.config.front_camera.fx / RELIABLE_PX;
                let near = o.inside_marker.xy[0] - along < reliable;
                if near && d.inside.last.is_none_or(|t| now - t > o.look_s) {
                    self.dock_phase(DockPhase::BackingOff, Reason::MarkerLost, now);
                    return Velocity::default();
                }
                let m = go(to_frame([0.0, 0.0]), false, o.tolerance_m);
                self.dock_go(m, now, (DockPhase::Stopping, Reason::DockPointReached))
            }
            DockPhase::Stopping => {
                if now - d.since >= o.stop_s {
                    self.dock_phase(DockPhase::Turning, Reason::Stood, now);
                }
                Velocity::default()
            }
            DockPhase::Turning => {
                if d.turned_at.is_none() {
                    if let Some(turn) = turn_to(pose, wrap(yaw + PI), o.turn_rps, TURN_TOLERANCE_RAD) {
                        d.rear_inside_since = None;
                        return turn;
                    }
                    d.turned_at = Some(now);
                }
                let turned = d.turned_at.unwrap_or(now);
                // Odometry turns the base 180° to within a degree or two: the inside marker,
                // straight behind at the docking point, aligns it (α_s, seen from behind).
                if let Some(m) = d.seen.rear_inside_xy {
                    let off = wrap(m[1].atan2(m[0]) - PI);
                    if off.abs() > ALIGN_TOLERANCE_RAD {
                        d.rear_inside_since = None;
                        return Velocity { v_mps: 0.0, w_rps: (1.5 * off).clamp(-o.turn_rps, o.turn_rps) };
                    }
                    // Aligned: the axis is the line from the marker through the base, and
                    // the odometry's turn error leaves the station's frame.
                    d.yaw = wrap(pose[2] + off - PI);
                }
                if d.rear_inside_since.is_some_and(|t| now - t >= o.gamma_s) {
                    let loaded = d.loaded;
                    self.realign(origin);
                    if loaded {
                        self.dock_phase(DockPhase::Departing, Reason::Loaded, now);
                    } else {
                        self.dock_phase(DockPhase::Loading, Reason::InsideMarkerBehind, now);
                        self.ask_loading(requests);
                    }
                } else if now - turned > o.look_s + 2.0 * o.gamma_s + 1.0 {
                    let searches = d.searches;
                    self.dock_fail(DockFailure::MarkerNotFound { searches }, now);
                }
                Velocity::default()
            }
            DockPhase::Loading => {
                self.ask_loading(requests);
                let Some(d) = self.docking.as_ref() else { return Velocity::default() };
                if d.loaded || d.goal.is_some() {
                    self.dock_phase(DockPhase::Departing, Reason::Loaded, now);
                }
                Velocity::default()
            }
            DockPhase::Departing => {
                if d.rear_outside_since.is_some_and(|t| now - t >= o.gamma_s) {
                    self.dock_phase(DockPhase::ToDriving, Reason::OutsideMarkerBehind, now);
                    self.resume_registration(pose, now);
                    return Velocity::default();
                }
                let x = to_frame([o.gate_xy[0] - o.exit_m, o.gate_xy[1]]);
                match go(x, false, WAYPOINT_TOLERANCE_M) {
                    Move::Go(v) => self.dock_moving(v),
                    Move::Blocked => self.dock_blocked(now),
                    Move::Arrived => {
                        let since = *d.looking_since.get_or_insert(now);
                        if now - since > o.look_s + o.gamma_s {
                            let searches = d.searches;
                            self.dock_fail(DockFailure::MarkerNotFound { searches }, now);
                        }
                        Velocity::default()
                    }
                }
            }
            DockPhase::ToDriving => {
                self.dock_settle(pose, now);
                Velocity::default()
            }
            DockPhase::BackingOff => {
                if d.seen.front_inside_m.is_some() && along > o.gate_xy[0] {
                    d.inside_since = None;
                    self.dock_phase(DockPhase::ApproachNear, Reason::InsideMarkerSeen, now);
                    return Velocity::default();
                }
                let e = to_frame([o.gate_xy[0] - o.entrance_m, o.gate_xy[1]]);
                match go(e, true, WAYPOINT_TOLERANCE_M) {
                    Move::Go(v) => self.dock_moving(v),
                    Move::Blocked => self.dock_blocked(now),
                    Move::Arrived => {
                        d.searches += 1;
                        d.at_entrance = false;
                        d.inside_since = None;
                        d.inside = Fix::default();
                        if d.searches >= o.max_searches {
                            let searches = d.searches;
                            self.dock_fail(DockFailure::MarkerNotFound { searches }, now);
                        } else {
                            self.dock_phase(DockPhase::Searching, Reason::SearchAgain, now);
                        }
                        Velocity::default()
                    }
                }
            }
        }
    }

    /// Docked and aligned: the odometry pose is moved so that the station frame the
    /// markers gave (`origin`, the aligned axis) is where the map has it; the departure
    /// then steers by the map's station frame, and registration resumes from a pose
    /// without the approach's and the turn's odometry error (a 180° turn on odometry is
    /// off by a degree or two).
    fn realign(&mut self, origin: [f64; 2]) {
        let (Some(d), Some(a)) = (self.docking.as_mut(), self.anchor.as_mut()) else { return };
        let seen = [origin[0], origin[1], d.yaw];
        let map = [d.prior[0], d.prior[1], d.map_yaw];
        a.base = compose(map, between(seen, a.base));
        d.yaw = d.map_yaw;
        d.inside = Fix::default();
        d.outside = Fix::default();
    }

    /// Asks the station to load, once per docking.
    fn ask_loading(&mut self, requests: &mut Vec<Request>) {
        if let Some(d) = self.docking.as_mut().filter(|d| !d.load_asked) {
            d.load_asked = true;
            requests.push(Request::Station(StationRequest::Load));
        }
    }

    /// A move's command: on, standing for what is in the way, or on arrival into `then`.
    fn dock_go(&mut self, m: Move, now: f64, then: (DockPhase, Reason)) -> Velocity {
        match m {
            Move::Go(v) => self.dock_moving(v),
            Move::Blocked => self.dock_blocked(now),
            Move::Arrived => {
                self.dock_phase(then.0, then.1, now);
                Velocity::default()
            }
        }
    }

    fn dock_moving(&mut self, v: Velocity) -> Velocity {
        if let Some(d) = self.docking.as_mut() {
            d.blocked_since = None;
        }
        v
    }

    /// Something in the way: stand, and fail once it has stood there too long.
    fn dock_blocked(&mut self, now: f64) -> Velocity {
        self.events.push(RobotEvent::ObstacleAhead);
        let timeout = self.config.dock.blocked_timeout_s;
        let Some(d) = self.docking.as_mut() else { return Velocity::default() };
        let since = *d.blocked_since.get_or_insert(now);
        if now - since > timeout {
            self.dock_fail(DockFailure::Blocked { waited_s: now - since }, now);
        }
        Velocity::default()
    }

    /// Out of the station: on once the localizer registers, else re-initialise once
    /// where the base stands ([`Settle`]).
    fn dock_settle(&mut self, pose: Pose2, now: f64) {
        let n = self.config.elevator.settle_scans;
        let Some(d) = self.docking.as_mut() else { return };
        let verdict = d.settle.verdict(n);
        let goal = d.goal.clone();
        let floor: Option<FloorId> = self.anchor.map(|a| a.floor);
        match verdict {
            Settled::Wait => {}
            Settled::Yes => {
                self.docking = None;
                match goal {
                    Some(goal) => self.resume_route(goal, Reason::Undocked),
                    None => self.transition(TaskState::Idle, Reason::Undocked),
                }
            }
            Settled::Reinitialise
                if floor.is_some_and(|f| self.set_initial_guess(f, [pose[0], pose[1]], None).is_ok()) =>
            {
                self.before_lost = Some(self.state.clone());
                self.transition(TaskState::Lost, Reason::NotConfident);
            }
            Settled::Reinitialise | Settled::Failed => self.dock_fail(DockFailure::NotLocalized, now),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::marker_rows;
    use crate::config::{CameraMount, DockOptions};

    #[test]
    fn markers_below_a_level_camera_are_searched_for_below_its_horizon() {
        let (cam, mut dock) = (CameraMount::front(), DockOptions::default());
        // Building B's markers (tops at 0.70 and 0.60 m) below the camera at 0.8 m: from
        // the horizon row 240, less the margin.
        assert_eq!(marker_rows(&cam, &dock), 232);
        // Their projections are below it at any distance: 0.1 m below the camera at 20 m
        // is 1.6 px below the horizon.
        let v_top_far = cam.cy + cam.fy * (cam.z_m - 0.7) / 20.0;
        assert!(v_top_far > marker_rows(&cam, &dock) as f64);
        // A marker at or above the camera, or of unknown height: the whole image.
        dock.inside_marker.z_m = Some(0.75);
        assert_eq!(marker_rows(&cam, &dock), 0);
        dock.inside_marker.z_m = None;
        assert_eq!(marker_rows(&cam, &dock), 0);
    }
}
