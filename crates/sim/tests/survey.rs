//! `survey` writes floors in their own frames; stacking them (storey-map) recovers every
//! floor's true transform (relative to the first floor, which defines the map's building
//! frame) within 5 cm / 0.5°, and the graph checks clean.

use nalgebra::Isometry3;
use storey_map::{Bundle, StackOptions, validate};
use storey_sim::{BuildingSpec, SurveyOptions, survey};

fn check(building: &str) {
    check_spec(BuildingSpec::builtin(building).expect("built-in"), building, &SurveyOptions::default(), 0.05);
}

/// Surveys `spec`, stacks it, and holds every floor within `max_m` and 0.5° of the truth.
fn check_spec(spec: BuildingSpec, building: &str, options: &SurveyOptions, max_m: f64) {
    let dir = tempfile::tempdir().expect("temp dir");
    let report = survey(spec, dir.path(), options, &mut |_| {}).expect("survey");
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("truth.json")).expect("truth")).expect("json");
    let floors = truth["floors"].as_array().expect("floors");
    assert_eq!(floors.len(), report.floors.len());
    let mut bundle = Bundle::load(dir.path()).expect("bundle loads");
    let report_check = validate(&bundle.graph);
    assert!(report_check.errors.is_empty(), "map check: {:?}", report_check.errors);
    let stacks = bundle.build(&StackOptions::default(), 0.2).expect("build");
    let true_t: Vec<Isometry3<f64>> = floors
        .iter()
        .map(|f| {
            let m: [[f64; 4]; 4] = serde_json::from_value(f["T_B_M"].clone()).expect("4x4");
            storey_cloud::pose::from_rows(&m)
        })
        .collect();
    // Map frame B' is floor 1's frame lifted; B' <- B from the first floor.
    let gauge = stacks[0].t_b_m * true_t[0].inverse();
    for (s, t) in stacks.iter().zip(&true_t) {
        assert!(s.warning.is_none(), "{building} floor {}: {:?}", s.name, s.warning);
        let d = (gauge * t).inverse() * s.t_b_m;
        let (dt, dr) = (d.translation.vector.norm(), d.rotation.angle().to_degrees());
        eprintln!("{building} floor {}: {dt:.4} m {dr:.3}° score {:.4}", s.name, s.score);
        assert!(dt < max_m && dr < 0.5, "{building} floor {}: off by {dt:.3} m / {dr:.3}°", s.name);
    }
}

#[test]
fn survey_of_building_a_stacks_back_to_the_truth() {
    check("A");
}

#[test]
fn survey_of_building_b_stacks_back_to_the_truth() {
    check("B");
}

/// Issue 17: stacking was tested on the built-in buildings only. Building C (a test spec:
/// a basement, floors named B1/G/M, a 4 m x 4 m stairwell in a corner as the only shared
/// structure, car doors facing east), surveyed with three seeds (other random floor frames
/// and drifts each time), stacks within the built-ins' 5 cm / 0.5°. With NDT alone in 6
/// DoF it did not: G 2-9 cm and M 4-16 cm off (0.1-0.24°) with confident scores, the
/// small stairwell pinning the tilt and the yaw only to a few tenths of a degree, which is
/// centimetres at the frame origins 25 m away. Registering level (x, y, z, yaw) and
/// refining NDT's pose by GICP at a 0.1 m leaf gave at most 3.8 cm / 0.11° when written.
#[test]
fn survey_of_a_third_building_with_a_basement_stacks_back_to_the_truth_on_several_seeds() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/c.toml");
    let text = std::fs::read_to_string(path).expect("c.toml");
    for seed in [1, 2, 3] {
        let spec = BuildingSpec::parse(&text, path).expect("spec");
        check_spec(spec, &format!("C (seed {seed})"), &SurveyOptions { seed, ..SurveyOptions::default() }, 0.05);
    }
}
