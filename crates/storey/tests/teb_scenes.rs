//! The timed elastic band in the simulator's scenes of the seed paper's Fig. 15 (building
//! B's lobby, car A1 with its mirror walls held open at the first floor) and a corridor
//! with three people, each over seeded jitters of the start and the people. The bounds
//! are the issue's: inside/outside within 0.2 m of the goal, no contact with the car's
//! walls or anyone, every command within the base's limits.

use storey::scenes::{Outcome, Scene, SceneSetup, run};
use storey_sim::BuildingSpec;
use storey_task::RobotConfig;

/// Seeds per scene.
const SEEDS: u64 = 20;

fn sweep(scene: Scene, person_inside: bool) -> Vec<Outcome> {
    let spec = BuildingSpec::builtin("B").expect("B");
    (0..SEEDS)
        .map(|seed| {
            let setup = SceneSetup { seed, person_inside, ..SceneSetup::default() };
            run(&spec, scene, &setup).expect("scene")
        })
        .collect()
}

/// Every run reached its goal within 0.2 m, at most `contacts` runs of them touched
/// anything, and the commands the simulator received kept to the base's limits (speed,
/// turn rate, and their changes per 0.1 s step).
fn check_with(name: &str, runs: &[Outcome], contacts: usize) {
    let base = RobotConfig::default().base;
    let touched = runs.iter().filter(|o| o.collisions > 0).count();
    assert!(touched <= contacts, "{name}: {touched} of {} runs touched something", runs.len());
    for (seed, o) in runs.iter().enumerate() {
        eprintln!(
            "{name} seed {seed}: success {} in {:.1} s, goal {:.3} m, contacts {}, closest {:.3} m",
            o.success, o.time_s, o.goal_err_m, o.collisions, o.min_clearance_m
        );
        assert!(o.goal_err_m <= 0.2, "{name} seed {seed}: goal error {:.3} m after {:.1} s", o.goal_err_m, o.time_s);
        assert!(o.success || o.collisions > 0, "{name} seed {seed}: did not arrive in {:.1} s", o.time_s);
        let mut last = [0.0, 0.0];
        for c in &o.commands {
            assert!(
                c[0].abs() <= base.v_max_mps + 1e-9 && c[1].abs() <= base.w_max_rps + 1e-9,
                "{name} seed {seed}: {c:?}"
            );
            assert!((c[0] - last[0]).abs() <= base.a_max_mps2 * 0.1 + 1e-9, "{name} seed {seed}: {last:?} -> {c:?}");
            assert!(
                (c[1] - last[1]).abs() <= base.alpha_max_rps2 * 0.1 + 1e-9,
                "{name} seed {seed}: {last:?} -> {c:?}"
            );
            last = *c;
        }
    }
}

/// [`check_with`] and no contact at all.
fn check(name: &str, runs: &[Outcome]) {
    check_with(name, runs, 0);
}

#[test]
fn fig15_a_boarding_from_the_front() {
    check("board-front", &sweep(Scene::BoardFront, false));
    check("board-front, person inside", &sweep(Scene::BoardFront, true));
}

#[test]
fn fig15_b_c_boarding_from_45_degrees_left_and_right() {
    check("board-left", &sweep(Scene::BoardLeft, false));
    check("board-right", &sweep(Scene::BoardRight, false));
    check("board-left, person inside", &sweep(Scene::BoardLeft, true));
    check("board-right, person inside", &sweep(Scene::BoardRight, true));
}

#[test]
fn fig15_f_h_leaving_in_reverse_alone_and_with_a_person() {
    check("exit", &sweep(Scene::Exit, false));
    check("exit with a person", &sweep(Scene::ExitWithPerson, false));
}

/// Three people coming the other way down building B's 3rd-floor corridor (from outside
/// 305 to the floor's farthest room): no contact, and each run within 1.5 times the time
/// it takes with the corridor empty (the local-planner issue's bound). Measured when this
/// was written, with the band's time weight 6: free 25.2 s, slowest run 1.40, mean 1.26.
/// With teb's time weight 1 the slowest was 1.79 (mean 1.55): the band waited behind two
/// people side by side instead of passing them. With the homotopy classes told apart by
/// H-signature and the braking check: slowest 1.33, mean 1.20.
#[test]
fn a_corridor_with_three_people_costs_at_most_half_again_the_free_time() {
    let spec = BuildingSpec::builtin("B").expect("B");
    let free = run(&spec, Scene::Corridor, &SceneSetup { empty: true, ..SceneSetup::default() }).expect("free");
    assert!(free.success, "the empty corridor: {free:?}");
    let runs = sweep(Scene::Corridor, false);
    check("corridor", &runs);
    let ratios: Vec<f64> = runs.iter().map(|o| o.time_s / free.time_s).collect();
    let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
    eprintln!("free {:.1} s; with people {ratios:.2?} of it, mean {mean:.2}", free.time_s);
    for (seed, r) in ratios.iter().enumerate() {
        assert!(*r <= 1.5, "seed {seed}: {r:.2} of the free time (mean {mean:.2})");
    }
}
