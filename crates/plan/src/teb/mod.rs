//! The timed-elastic-band local planner (seed paper section IV.B.2, Algorithm 1; Rösmann
//! et al. 2012, 2013, 2017; the reference is teb_local_planner). [`Band`] holds poses and
//! the time between them; its cost terms (velocity, acceleration, time, kinematics,
//! obstacles, people, via-points) are the edges of a hyper-graph minimised by a sparse
//! Levenberg-Marquardt solver; [`Teb::plan`] is one control cycle.

mod band;
mod edges;
mod footprint;
mod homotopy;
mod options;
mod planner;
mod points;
mod solve;

pub use band::{Band, Pose};
pub use footprint::{Clearance, Footprint};
pub use options::{Kinematics, TebOptions, TebWeights};
pub use planner::{DynamicObstacle, Teb, TebCommand, TebProblem, TebStop};
pub use solve::SolveReport;

/// Points every `step_m` (at most) along a polyline, its corners kept: a band's path from
/// a few points (a move into an elevator car, a test's corridor). Empty for no points;
/// a step that is not positive and finite is taken as 0.1 m.
pub fn densify(points: &[[f64; 2]], step_m: f64) -> Vec<[f64; 2]> {
    let step = if step_m.is_finite() && step_m > 0.0 { step_m } else { 0.1 };
    let Some(&first) = points.first() else { return Vec::new() };
    let mut out = vec![first];
    for w in points.windows(2) {
        let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
        // Bounded: a polyline across a building at 1 mm is 10^5 points, not 10^12.
        let n = (len / step).ceil().clamp(1.0, 1e6) as usize;
        out.extend((1..=n).map(|i| {
            let f = i as f64 / n as f64;
            [w[0][0] + f * (w[1][0] - w[0][0]), w[0][1] + f * (w[1][1] - w[0][1])]
        }));
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn densify_steps_along_each_segment_and_keeps_the_corners() {
        let d = super::densify(&[[0.0, 0.0], [1.0, 0.0], [1.0, 0.25]], 0.1);
        assert_eq!(d.len(), 1 + 10 + 3);
        assert_eq!(d[10], [1.0, 0.0]);
        assert_eq!(*d.last().expect("points"), [1.0, 0.25]);
        assert!(d.windows(2).all(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]) <= 0.1 + 1e-12));
        assert!(super::densify(&[], 0.1).is_empty());
        assert_eq!(super::densify(&[[2.0, 3.0]], f64::NAN), vec![[2.0, 3.0]]);
    }
}
