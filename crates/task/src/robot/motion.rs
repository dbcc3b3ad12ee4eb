//! Straight moves for the task phases that drive without a route: into and out of an
//! elevator car, into and out of the docking station.

use crate::config::BaseConfig;
use crate::output::Velocity;
use crate::pose::{Pose2, wrap};

/// A straight move's outcome.
pub(super) enum Move {
    Arrived,
    Blocked,
    Go(Velocity),
}

/// How a straight move drives.
pub(super) struct Drive {
    /// Speed (m/s).
    pub speed_mps: f64,
    /// Turn rate limit (rad/s).
    pub turn_rps: f64,
    /// Clearance kept ahead of the footprint (m).
    pub clearance_m: f64,
}

/// A straight move of `base` from `pose` to `to` (in reverse when `reverse`), turning on
/// the spot first; stops when a return of `ahead` (the laser on the side it moves to,
/// base frame) lies in the swept box up to `to` plus the clearance.
pub(super) fn straight(
    base: &BaseConfig,
    drive: &Drive,
    pose: Pose2,
    to: [f64; 2],
    reverse: bool,
    ahead: &[[f64; 2]],
    tolerance_m: f64,
) -> Move {
    let (dx, dy) = (to[0] - pose[0], to[1] - pose[1]);
    let dist = dx.hypot(dy);
    if dist < tolerance_m {
        return Move::Arrived;
    }
    let heading = dy.atan2(dx) + if reverse { std::f64::consts::PI } else { 0.0 };
    let e = wrap(heading - pose[2]);
    // Far out: turn to the goal on the spot, then steer on the way; the last 0.25 m
    // straight on (the goal passed when it falls behind).
    let near = dist < 0.25;
    if near && e.cos() < 0.3 {
        return Move::Arrived;
    }
    let w = if near { 0.0 } else { (2.0 * e).clamp(-drive.turn_rps, drive.turn_rps) };
    if !near && e.abs() > 0.2 {
        return Move::Go(Velocity { v_mps: 0.0, w_rps: w });
    }
    let (sign, reach) = if reverse { (-1.0, base.rear_m()) } else { (1.0, base.front_m()) };
    let half = base.half_width_m() + drive.clearance_m;
    // The box the base sweeps along the segment to the goal (it steers onto it), in
    // the base frame: along the goal's direction, and across it.
    let (s, c) = pose[2].sin_cos();
    let u = [(c * dx + s * dy) / dist, (-s * dx + c * dy) / dist];
    let blocked = ahead.iter().any(|p| {
        let along = p[0] * u[0] + p[1] * u[1];
        let across = (p[0] * u[1] - p[1] * u[0]).abs();
        along > 0.0 && along < reach + dist.min(1.0) + drive.clearance_m && across < half
    });
    if blocked {
        return Move::Blocked;
    }
    Move::Go(Velocity { v_mps: sign * drive.speed_mps.min(dist + 0.05) * e.cos().max(0.0), w_rps: w })
}

/// A turn on the spot to `yaw`: `None` once within `tolerance_rad`.
pub(super) fn turn_to(pose: Pose2, yaw: f64, turn_rps: f64, tolerance_rad: f64) -> Option<Velocity> {
    let e = wrap(yaw - pose[2]);
    (e.abs() > tolerance_rad).then(|| Velocity { v_mps: 0.0, w_rps: (2.0 * e).clamp(-turn_rps, turn_rps) })
}

/// Settling after driving blind (out of an elevator car, out of the docking station):
/// `settle_scans` accepted registrations in a row within [`SETTLE_TRIES`] times as many
/// sweeps, else one re-initialisation and as many sweeps again.
#[derive(Clone, Copy, Debug)]
pub(super) struct Settle {
    left: usize,
    run: usize,
    reinitialised: bool,
}

/// Settling gives the localizer this many times `elevator.settle_scans` sweeps.
const SETTLE_TRIES: usize = 4;

/// What settling says now.
pub(super) enum Settled {
    /// Registered: drive on.
    Yes,
    /// Not yet.
    Wait,
    /// Out of sweeps the first time: re-initialise (the counter starts again).
    Reinitialise,
    /// Out of sweeps after the re-initialisation too.
    Failed,
}

impl Settle {
    pub(super) fn new(settle_scans: usize) -> Settle {
        Settle { left: SETTLE_TRIES * settle_scans, run: 0, reinitialised: false }
    }

    /// Counts one sweep.
    pub(super) fn sweep(&mut self, accepted: bool) {
        self.left = self.left.saturating_sub(1);
        self.run = if accepted { self.run + 1 } else { 0 };
    }

    /// The verdict; [`Settled::Reinitialise`] restarts the count.
    pub(super) fn verdict(&mut self, settle_scans: usize) -> Settled {
        if self.run >= settle_scans {
            Settled::Yes
        } else if self.left > 0 {
            Settled::Wait
        } else if !self.reinitialised {
            *self = Settle { reinitialised: true, ..Settle::new(settle_scans) };
            Settled::Reinitialise
        } else {
            Settled::Failed
        }
    }
}
