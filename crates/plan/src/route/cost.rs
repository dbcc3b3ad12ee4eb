//! Eq. 6's elevator cost and the planner's settings.

use std::collections::BTreeMap;

/// Elevator timing (eq. 6's `cost`), per bank.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ElevatorModel {
    /// Expected wait for a car after the call (s).
    pub expected_wait_s: f64,
    /// Doors opening and closing, at both ends together (s).
    pub doors_s: f64,
    /// Boarding and leaving the car (s).
    pub boarding_s: f64,
    /// Rated car speed (m/s).
    pub speed_mps: f64,
    /// Car acceleration (m/s²).
    pub accel_mps2: f64,
    /// `w_elevator` of eq. 6.
    pub weight: f64,
}

impl Default for ElevatorModel {
    /// Measured on the simulator (issue 22, `elevator_ride.rs`'s twenty seeded rides in
    /// building B with its people): a ride took 49 s more than the car's travel on
    /// average. Per ride: 22 s calling and waiting for a car with room; 12 s boarding, the
    /// door test, backing out and settling (4.5 s in, 5.8 s out); 15 s the doors at both
    /// ends and the car's stops for other people on the way (the ride itself is the travel
    /// model). The mean is the people's traffic as much as the robot: with the robot's own
    /// phases unchanged, a change to its driving that moved when it reached the halls moved
    /// the mean to 66.6 s (the waits and the stops on the way; standard error 9 s over the
    /// twenty), as it had been 66 s before. The simulated people weigh rides by a model of
    /// their own (`storey-sim`), so this default does not change the world it was measured
    /// in.
    fn default() -> Self {
        ElevatorModel {
            expected_wait_s: 22.0,
            doors_s: 15.0,
            boarding_s: 12.0,
            speed_mps: 1.5,
            accel_mps2: 0.8,
            weight: 1.0,
        }
    }
}

impl ElevatorModel {
    /// Expected time (s) to ride `height_m` (trapezoidal speed profile) including the fixed parts.
    pub fn time_s(&self, height_m: f64) -> f64 {
        let (v, a, h) = (self.speed_mps, self.accel_mps2, height_m.abs());
        let ride = if h >= v * v / a { h / v + v / a } else { 2.0 * (h / a).sqrt() };
        self.weight * (self.expected_wait_s + self.doors_s + self.boarding_s + ride) // eq. (6): w_elevator · cost(n_i, n_j)
    }
}

/// Planner settings (deserialisable: a robot's TOML names only what it changes).
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerOptions {
    /// Driving speed where an edge has no limit (m/s).
    pub speed_mps: f64,
    /// Spacing of the dense nodes (m).
    pub spacing_m: f64,
    /// Elevator timing for banks not listed in `banks`.
    pub elevator: ElevatorModel,
    /// Per-bank timing.
    pub banks: BTreeMap<String, ElevatorModel>,
}

impl Default for PlannerOptions {
    fn default() -> Self {
        PlannerOptions {
            speed_mps: 1.0,
            spacing_m: storey_map::DEFAULT_SPACING_M,
            elevator: ElevatorModel::default(),
            banks: BTreeMap::new(),
        }
    }
}
