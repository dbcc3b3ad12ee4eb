//! `Robot::step` per LiDAR sweep on the demo's robot (`cargo bench -p storey --bench
//! robot_step`): building B with people, an OS1-64 at 1024 columns, the first trip of
//! Table 2's first day (dock on floor 8 → 7 → 4 → dock, three elevator rides), on two
//! threads. Prints the median and p99 of every step (floor changes included) and the
//! slowest first step on a new floor. The survey is cached under `$STOREY_CACHE` (else
//! `target/storey-bench-cache`).
#![allow(missing_docs)]

use std::path::PathBuf;
use storey::harness::{Harness, HarnessOptions, quantile};
use storey_sim::{BuildingSpec, Sim};

fn main() {
    let root = std::env::var_os("STOREY_CACHE")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/storey-bench-cache"));
    let map = storey::cache::survey_cached(&root, false, &mut |m| eprintln!("{m}")).expect("survey");
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().expect("pool");
    pool.install(|| {
        let sim = Sim::new(BuildingSpec::builtin("B").expect("B"));
        let mut h = Harness::new(sim, &map, HarnessOptions::default()).expect("harness");
        let dock_yaw = h.sim().world.dock.as_ref().map_or(0.0, |k| k.pose[2]);
        h.start_at("dock", dock_yaw).expect("start");
        let start = h.step_ms.len();
        let mut first_on_floor = Vec::new();
        for room in ["707", "404", "dock"] {
            let mut floor = h.robot.floor();
            h.robot.go_to(room).expect("goal");
            loop {
                h.cycle().expect("cycle");
                if h.robot.floor() != floor {
                    floor = h.robot.floor();
                    // The step that received the ride's event, and the next (first window).
                    first_on_floor.extend(h.step_ms.iter().rev().take(2).copied());
                }
                match h.robot.state() {
                    storey_task::TaskState::Arrived { .. } => break,
                    storey_task::TaskState::Blocked { reason, .. } => panic!("blocked: {reason:?}"),
                    _ => {}
                }
            }
        }
        let steps = &h.step_ms[start..];
        // Where the slow steps go: the localizer's stages of the sweeps over 40 ms.
        let slow: Vec<_> = h.samples.iter().filter(|s| s.step_ms > 40.0).collect();
        let sum = |f: fn(&storey_localize::StageTimes) -> f64| slow.iter().map(|s| f(&s.times)).sum::<f64>();
        println!(
            "{} steps over 40 ms: their localizer stages sum to preprocess {:.0}, odometry {:.0}, window {:.0}, registration {:.0}, recovery {:.0} ms; their steps {:.0} ms",
            slow.len(),
            sum(|t| t.preprocess),
            sum(|t| t.odometry),
            sum(|t| t.window),
            sum(|t| t.registration),
            sum(|t| t.recovery),
            slow.iter().map(|s| s.step_ms).sum::<f64>()
        );
        println!(
            "Robot::step, demo robot on 2 threads: {} sweeps, {} rides; median {:.1} ms, p99 {:.1} ms, max {:.1} ms; first steps on a new floor: worst {:.1} ms",
            steps.len(),
            h.rides,
            quantile(steps, 0.5),
            quantile(steps, 0.99),
            quantile(steps, 1.0),
            first_on_floor.iter().copied().fold(0.0, f64::max)
        );
    });
}
