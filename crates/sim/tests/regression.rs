//! One test per defect found in storey-sim (issue numbers of the project's tracker).

use storey_sim::{BUILDING_A, BuildingSpec};

fn err(text: &str) -> String {
    BuildingSpec::parse(text, "spec.toml").expect_err("must be rejected").to_string()
}

/// Issue 17.6: a wall at 1e6 m asked for a ~10^13-cell grid; a floor named above
/// 42,949,672 overflowed `floor × 100 + n`; a huge `people.per_floor` allocated that many
/// people. Each is rejected, naming the item.
#[test]
fn specs_that_ask_for_huge_worlds_are_rejected_with_the_item() {
    BuildingSpec::parse(BUILDING_A, "a.toml").expect("A itself is fine");
    let far =
        BUILDING_A.replacen("{ points = [[3.0, 4.5], [3.4, 4.5]] }", "{ points = [[3.0, 4.5], [1000000.0, 4.5]] }", 1);
    assert_ne!(far, BUILDING_A, "the test edits a wall of A");
    let e = err(&far);
    assert!(e.contains("spec.toml") && e.contains("walls[1]") && e.contains("at most 500"), "{e}");
    let nan = BUILDING_A.replacen("[3.4, 4.5]", "[nan, 4.5]", 1);
    assert!(err(&nan).contains("not finite"));
    let floor = BUILDING_A.replacen("name = \"3\"", "name = \"99999999\"", 1);
    let e = err(&floor);
    assert!(e.contains("floors[2] (99999999)") && e.contains("floor number 99999999"), "{e}");
    let crowd = BUILDING_A.replacen("per_floor = 2", "per_floor = 1000000000000", 1);
    let e = err(&crowd);
    assert!(e.contains("people.per_floor") && e.contains("at most 1000"), "{e}");
    let slow = BUILDING_A.replacen("pause_s = 10.0", "pause_s = 10.0\nspeed_mps = 0.0", 1);
    assert!(err(&slow).contains("people.speed_mps"));
    let rude = BUILDING_A.replacen("pause_s = 10.0", "pause_s = 10.0\npersonal_space_m = -0.1", 1);
    assert!(err(&rude).contains("people.personal_space_m"));
    // The walking model's options (issue 17: the people's constants as options).
    let walk = format!("{BUILDING_A}\n[people.walk]\ngive_up_s = 0.0\n");
    let e = err(&walk);
    assert!(e.contains("people.walk.give_up_s") && e.contains("must be positive"), "{e}");
    let walk = format!("{BUILDING_A}\n[people.walk]\nrepulsion_mps = -1.0\n");
    assert!(err(&walk).contains("people.walk.repulsion_mps"));
    let typo = format!("{BUILDING_A}\n[people.walk]\ngive_up = 3.0\n");
    assert!(err(&typo).contains("give_up"), "{}", err(&typo));
    let fine = format!("{BUILDING_A}\n[people.walk]\ngive_up_s = 4.0\n");
    let spec = BuildingSpec::parse(&fine, "spec.toml").expect("a walk option");
    assert_eq!((spec.people.walk.give_up_s, spec.people.walk.stuck_s), (4.0, 2.0));
}

/// Issue 17.7: `teleport_robot` to a floor index the building does not have was taken, and
/// the next sensor cast indexed past the floors (a panic). It is an error now.
#[test]
fn teleporting_to_an_unknown_floor_is_an_error() {
    let mut sim = storey_sim::Sim::new(BuildingSpec::builtin("A").expect("A"));
    assert!(sim.teleport_robot(0, [5.0, 6.0, 0.0]).is_err(), "no robot placed yet");
    sim.place_robot("1", [5.0, 6.0, 0.0]).expect("placed");
    let e = sim.teleport_robot(3, [5.0, 6.0, 0.0]).unwrap_err().to_string();
    assert!(e.contains("no floor index 3"), "{e}");
    assert!(sim.teleport_robot(1, [f64::NAN, 6.0, 0.0]).is_err());
    sim.teleport_robot(2, [5.0, 6.0, 0.0]).expect("floor 3 exists");
    assert_eq!(sim.robot.as_ref().map(|r| r.floor), Some(2));
    assert!(sim.laser_scan(&storey_sim::LaserModel::front()).is_ok());
}

/// Issue 48.6: a spec file had no size cap (80 MB peaked at 2.6 GB in the TOML parser
/// before the 200-floor limit was checked; 130 MB aborted). A file past `MAX_SPEC_BYTES`
/// is refused by its size while it is read, naming the file; so is an endless one.
#[test]
fn a_spec_file_past_the_size_cap_is_refused_before_it_is_parsed() {
    let dir = std::env::temp_dir().join(format!("storey-spec-cap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("huge.toml");
    let mut text = String::from(BUILDING_A);
    text.push_str(&format!("\n# {}\n", "x".repeat(storey_sim::MAX_SPEC_BYTES as usize)));
    std::fs::write(&path, &text).unwrap();
    let e = BuildingSpec::load(&path).expect_err("too large").to_string();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(e.contains("huge.toml") && e.contains("bytes"), "{e}");
    if std::path::Path::new("/dev/zero").exists() {
        let e = BuildingSpec::load(std::path::Path::new("/dev/zero")).expect_err("endless").to_string();
        assert!(e.contains("bytes") || e.contains("UTF-8"), "{e}");
    }
}

/// Found by `fuzz/fuzz_targets/spec.rs` (issue 48's ten-minute run): a car 2 m wide with a
/// 3 m door was accepted and panicked while the world was built (`f64::clamp` with its
/// bounds crossed). A door wider than its side is refused, naming the car, room or stairs.
#[test]
fn a_door_wider_than_its_side_is_refused_naming_the_item() {
    let two = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/buildings/two-banks.toml")).unwrap();
    let car = two.replacen("door = \"north\", door_width_m = 1.0", "door = \"north\", door_width_m = 3.0", 1);
    assert_ne!(car, two, "the test widens a car's door");
    let e = err(&car);
    assert!(e.contains("car") && e.contains("does not fit"), "{e}");
    let room = BUILDING_A.replacen("door_at_m = 1.5", "door_at_m = 1.5, door_width_m = 9.0", 1);
    assert_ne!(room, BUILDING_A);
    let e = err(&room);
    assert!(e.contains("room n=1") && e.contains("does not fit"), "{e}");
    storey_sim::World::new(BuildingSpec::parse(&two, "two.toml").unwrap());
}
