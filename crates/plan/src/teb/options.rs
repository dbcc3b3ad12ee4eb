//! Settings of the timed elastic band, grouped as teb_local_planner's parameters are, with
//! its defaults where they fit a 0.6 m base at 1.2 m/s (each field says where it is from).

use serde::Deserialize;

use crate::error::{PlanError, Result};

/// Kinematics the band is shaped for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kinematics {
    /// A differential drive: turns on the spot (teb's `EdgeKinematicsDiffDrive`).
    #[default]
    DiffDrive,
    /// Car-like, with a minimum turning radius (teb's `EdgeKinematicsCarlike`; the
    /// paper's choice inside the elevator car, section IV.B.2).
    CarLike {
        /// Minimum turning radius (m).
        min_turning_radius_m: f64,
    },
}

/// Settings of [`crate::Teb`]. Velocities and accelerations are the base's limits.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TebOptions {
    /// Reference time between poses (s; teb `dt_ref` 0.3).
    pub dt_ref_s: f64,
    /// Hysteresis of the resize (s; teb `dt_hysteresis` 0.1).
    pub dt_hysteresis_s: f64,
    /// Fewest poses (teb `min_samples` 3).
    pub min_poses: usize,
    /// Most poses (teb `max_samples` 500; 100 keeps a cycle bounded).
    pub max_poses: usize,
    /// How far along the global route the local goal lies (m; teb
    /// `max_global_plan_lookahead_dist` 3).
    pub lookahead_m: f64,
    /// Forward speed limit (m/s; teb `max_vel_x`, the base's 1.2).
    pub v_max_mps: f64,
    /// Reverse speed limit (m/s; teb `max_vel_x_backwards` 0.2, 0.3 here).
    pub v_max_reverse_mps: f64,
    /// Turn-rate limit (rad/s; the base's 1.5).
    pub w_max_rps: f64,
    /// Linear acceleration limit (m/s²; the base's 0.8).
    pub a_max_mps2: f64,
    /// Angular acceleration limit (rad/s²; the base's 2).
    pub alpha_max_rps2: f64,
    /// Diff-drive or car-like.
    pub kinematics: Kinematics,
    /// Margin kept inside every limit by the penalties (teb `penalty_epsilon` 0.05).
    pub penalty_epsilon: f64,
    /// Least clearance between the footprint and a static obstacle (m; teb
    /// `min_obstacle_dist`, measured from the polygon footprint).
    pub min_obstacle_dist_m: f64,
    /// Clearance below which the band is pushed away gently (m; teb `inflation_dist`).
    pub inflation_dist_m: f64,
    /// Least clearance to a person (m; teb `dynamic_obstacle_dist`; 0.5 from the footprint:
    /// at 0.3 and 0.4 some corridor runs in 20 ended in a contact, at 0.5 none).
    pub min_dynamic_dist_m: f64,
    /// Clearance below which people push the band gently (m; teb `dynamic_obstacle_inflation_dist`).
    pub dynamic_inflation_dist_m: f64,
    /// Obstacles farther than this from a pose are not attached to it (m; teb
    /// `obstacle_association_cutoff_factor` × `min_obstacle_dist`).
    pub obstacle_cutoff_m: f64,
    /// Obstacles nearer than this are always attached (m; teb
    /// `obstacle_association_force_inclusion_factor` × `min_obstacle_dist`).
    pub obstacle_force_m: f64,
    /// Spacing of the via-points taken from the global route (m; teb
    /// `global_plan_viapoint_sep`, 0 = none).
    pub via_spacing_m: f64,
    /// Outer iterations, each re-associating obstacles (teb `no_outer_iterations` 4;
    /// the paper's `I_teb`).
    pub outer_iterations: usize,
    /// Outer iterations of the candidates in other homotopy classes than the one driving
    /// (teb gives every candidate `no_outer_iterations`; so does the default, 4). They
    /// are warm-started each cycle, so fewer still converge over a few cycles, and the
    /// tail of the cycle time is mostly theirs (they grow long waiting behind people): at
    /// 2, the corridor bench's p99 cycle fell from 13.0 to 6.3 ms and its median from 2.9
    /// to 1.5 ms, but the seeded corridor scenes (`teb_scenes.rs`) slowed, slowest run 1.50
    /// of the free time (mean 1.30; at 3, 1.52; at 4, 1.40 and 1.26): a speed knob for a
    /// slow computer, not the default. (Measured before one band per homotopy class, which
    /// took the bench's p99 to 6-7 ms at 4.)
    pub alternative_outer_iterations: usize,
    /// Most candidate bands, one per homotopy class (teb `max_number_classes` 4; 3 here,
    /// as many as the band had before the classes were told apart by H-signature, and
    /// the cycle's tail grows with each). The band seeded from the route is kept beside
    /// the one driving even when that makes one more; at 1 no way round a blocker is
    /// explored.
    pub max_classes: usize,
    /// Levenberg-Marquardt iterations per outer one (teb `no_inner_iterations` 5).
    pub inner_iterations: usize,
    /// Weights of the cost terms (teb's `weight_*`).
    pub weights: TebWeights,
    /// Algorithm 1, line 7: replan when the optimised band is longer than this times
    /// the global route's length to the same local goal, plus `replan_margin_m`.
    pub replan_factor: f64,
    /// See `replan_factor` (m).
    pub replan_margin_m: f64,
    /// Algorithm 1, line 9: poses of the band checked against the footprint before a
    /// command is given (teb `feasibility_check_no_poses` 5).
    pub feasibility_poses: usize,
    /// How long a command is held before the next cycle (s; 0.1 at the harness's 10 Hz).
    /// Before a command is given, the base is braked from it at its acceleration limits
    /// after this long, and the footprint along the way must touch no static point: the
    /// band's acceleration limits are soft, and a band that stops harder than the base
    /// can is no plan (seen driving into a corridor wall while dodging a person).
    pub control_period_s: f64,
    /// A new local goal farther than this from the band's goal starts a new band (m;
    /// teb `force_reinit_new_goal_dist` 1).
    pub reinit_goal_m: f64,
}

/// Weights of the band's cost terms (teb's defaults unless said).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TebWeights {
    /// Velocity limits (teb `weight_max_vel_x` 2).
    pub velocity: f64,
    /// Turn-rate limits (teb `weight_max_vel_theta` 1).
    pub angular_velocity: f64,
    /// Acceleration limits (teb `weight_acc_lim_x` 1).
    pub acceleration: f64,
    /// Angular acceleration limits (teb `weight_acc_lim_theta` 1).
    pub angular_acceleration: f64,
    /// Non-holonomic constraint (teb `weight_kinematics_nh` 1000).
    pub nonholonomic: f64,
    /// Driving forwards, or backwards when the band is asked to reverse (teb
    /// `weight_kinematics_forward_drive` 1).
    pub direction: f64,
    /// Minimum turning radius (teb `weight_kinematics_turning_radius` 1; 6 here, as the
    /// time weight: against that at 1, a car-like band cut a 2 m quarter turn tighter
    /// than its 1 m radius in 6 commands, `tests/teb.rs`).
    pub turning_radius: f64,
    /// Time optimality (teb `weight_optimaltime` 1; 6 here). In the corridor with three
    /// people (`teb_scenes.rs`, 20 seeds, the slowest run over the free-corridor time):
    /// at 1, 1.79 (mean 1.55); at 4, 1.76; at 5, 1.58; at 6, 1.40 (mean 1.25); at 8 and
    /// 12, 1.40 and 1.45 but with contacts. Every run touched nobody from 1 to 6.
    pub time: f64,
    /// Shortest path (teb `weight_shortest_path` 0).
    pub shortest_path: f64,
    /// Static obstacles (teb `weight_obstacle` 50).
    pub obstacle: f64,
    /// Their inflation (teb `weight_inflation` 0.1).
    pub inflation: f64,
    /// People (teb `weight_dynamic_obstacle` 50).
    pub dynamic: f64,
    /// Their inflation (teb `weight_dynamic_obstacle_inflation` 0.1).
    pub dynamic_inflation: f64,
    /// Via-points (teb `weight_viapoint` 1).
    pub via: f64,
}

impl Default for TebWeights {
    fn default() -> Self {
        TebWeights {
            velocity: 2.0,
            angular_velocity: 1.0,
            acceleration: 1.0,
            angular_acceleration: 1.0,
            nonholonomic: 1000.0,
            direction: 1.0,
            turning_radius: 6.0,
            time: 6.0,
            shortest_path: 0.0,
            obstacle: 50.0,
            inflation: 0.1,
            dynamic: 50.0,
            dynamic_inflation: 0.1,
            via: 1.0,
        }
    }
}

impl Default for TebOptions {
    fn default() -> Self {
        TebOptions {
            dt_ref_s: 0.3,
            dt_hysteresis_s: 0.1,
            min_poses: 3,
            max_poses: 100,
            lookahead_m: 3.0,
            v_max_mps: 1.2,
            v_max_reverse_mps: 0.3,
            w_max_rps: 1.5,
            a_max_mps2: 0.8,
            alpha_max_rps2: 2.0,
            kinematics: Kinematics::DiffDrive,
            penalty_epsilon: 0.05,
            min_obstacle_dist_m: 0.1,
            inflation_dist_m: 0.3,
            min_dynamic_dist_m: 0.5,
            dynamic_inflation_dist_m: 0.6,
            obstacle_cutoff_m: 1.0,
            obstacle_force_m: 0.2,
            via_spacing_m: 0.5,
            outer_iterations: 4,
            alternative_outer_iterations: 4,
            max_classes: 3,
            inner_iterations: 5,
            weights: TebWeights::default(),
            replan_factor: 1.5,
            replan_margin_m: 0.5,
            feasibility_poses: 5,
            control_period_s: 0.1,
            reinit_goal_m: 1.0,
        }
    }
}

impl TebOptions {
    /// Checks every field; the error names the first one out of range.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("dt_ref_s", self.dt_ref_s),
            ("lookahead_m", self.lookahead_m),
            ("v_max_mps", self.v_max_mps),
            ("w_max_rps", self.w_max_rps),
            ("a_max_mps2", self.a_max_mps2),
            ("alpha_max_rps2", self.alpha_max_rps2),
            ("obstacle_cutoff_m", self.obstacle_cutoff_m),
            ("replan_factor", self.replan_factor),
            ("reinit_goal_m", self.reinit_goal_m),
            ("control_period_s", self.control_period_s),
        ];
        let non_negative = [
            ("dt_hysteresis_s", self.dt_hysteresis_s),
            ("v_max_reverse_mps", self.v_max_reverse_mps),
            ("penalty_epsilon", self.penalty_epsilon),
            ("min_obstacle_dist_m", self.min_obstacle_dist_m),
            ("inflation_dist_m", self.inflation_dist_m),
            ("min_dynamic_dist_m", self.min_dynamic_dist_m),
            ("dynamic_inflation_dist_m", self.dynamic_inflation_dist_m),
            ("obstacle_force_m", self.obstacle_force_m),
            ("via_spacing_m", self.via_spacing_m),
            ("replan_margin_m", self.replan_margin_m),
        ];
        let w = &self.weights;
        let weights = [
            ("weights.velocity", w.velocity),
            ("weights.angular_velocity", w.angular_velocity),
            ("weights.acceleration", w.acceleration),
            ("weights.angular_acceleration", w.angular_acceleration),
            ("weights.nonholonomic", w.nonholonomic),
            ("weights.direction", w.direction),
            ("weights.turning_radius", w.turning_radius),
            ("weights.time", w.time),
            ("weights.shortest_path", w.shortest_path),
            ("weights.obstacle", w.obstacle),
            ("weights.inflation", w.inflation),
            ("weights.dynamic", w.dynamic),
            ("weights.dynamic_inflation", w.dynamic_inflation),
            ("weights.via", w.via),
        ];
        let bad = |name: &str, value: String, expected: &'static str| {
            Err(PlanError::Setting { name: format!("teb.{name}"), value, expected })
        };
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, v.to_string(), "a positive, finite number");
            }
        }
        for (name, v) in non_negative.into_iter().chain(weights) {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, v.to_string(), "a finite number ≥ 0");
            }
        }
        if self.dt_hysteresis_s >= self.dt_ref_s {
            return bad("dt_hysteresis_s", self.dt_hysteresis_s.to_string(), "less than dt_ref_s");
        }
        if self.min_poses < 3 || self.max_poses < self.min_poses {
            return bad(
                "min_poses",
                format!("{} (max_poses {})", self.min_poses, self.max_poses),
                "3 ≤ min_poses ≤ max_poses",
            );
        }
        if self.alternative_outer_iterations == 0 || self.alternative_outer_iterations > self.outer_iterations {
            return bad(
                "alternative_outer_iterations",
                self.alternative_outer_iterations.to_string(),
                "1 to outer_iterations",
            );
        }
        if self.max_classes == 0 {
            return bad("max_classes", self.max_classes.to_string(), "at least 1");
        }
        if self.outer_iterations == 0 || self.inner_iterations == 0 {
            return bad(
                "outer_iterations",
                format!("{}/{}", self.outer_iterations, self.inner_iterations),
                "at least 1 each",
            );
        }
        if let Kinematics::CarLike { min_turning_radius_m: r } = self.kinematics
            && !(r.is_finite() && r >= 0.0)
        {
            return bad("kinematics.min_turning_radius_m", r.to_string(), "a finite number ≥ 0");
        }
        Ok(())
    }
}
