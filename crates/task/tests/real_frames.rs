//! A robot with no simulator at all, as a user integrating storey-task on real hardware
//! would try it first: the three real Ouster OS1-128 frames of `data/lidar-ouster` (a
//! platform moving ~2.5 m/s along +x) are the LiDAR sweeps, a map is made of the first,
//! the wheel odometry is written by hand, and `Robot::step`'s outputs are checked against
//! the reference motion (small_gicp on the same frames, the data's README: 0.2285 m, then
//! 0.2688 m).

use storey_cloud::PointCloud;
use storey_localize::{Event, FloorMap, LocalizerOptions, Twist, deskew};
use storey_map::{Edge, Floor, FloorId, Graph, Node, NodeKind};
use storey_task::{
    InEvent, LidarSweep, Reason, Robot, RobotConfig, RobotEvent, SensorFrame, StateKind, TaskState, WheelOdometry,
};

/// Sensor x at each frame's sweep start, from small_gicp's steps.
const REFERENCE_X: [f64; 3] = [0.0, 0.2285, 0.2285 + 0.2688];
const SWEEP_S: f64 = 0.1;

fn frames() -> Option<Vec<PointCloud>> {
    let dir = storey_testdata::dir("lidar-ouster")?;
    Some((1795..=1797).map(|i| storey_cloud::read(&dir.join(format!("os1-128_00{i}.pcd"))).expect("frame")).collect())
}

fn sweep(c: &PointCloud, stamp: f64) -> LidarSweep {
    LidarSweep { stamp, points: c.points().to_vec(), t: c.field_f32("t").expect("t").to_vec() }
}

/// A robot whose map is frame 1795 deskewed to its sweep start (2.49 m/s, README) and whose
/// graph is one 12 m edge along the platform's way, from `start` to room `goal`.
fn robot(f: &[PointCloud]) -> Robot {
    let twist = Twist { v: nalgebra::Vector3::new(2.49, 0.0, 0.0), w: nalgebra::Vector3::zeros() };
    let (first, _) = deskew(f[0].points(), f[0].field_f32("t").expect("t"), &twist, 0.0);
    let map = storey_cloud::voxel_downsample(&first, 0.1).expect("map");
    let node =
        |id, x, kind, name: &str| Node { id, floor: FloorId(0), position: [x, 0.0], kind, name: Some(name.into()) };
    let graph = Graph {
        floors: vec![Floor { name: "scene".into(), elevation_m: 0.0 }],
        nodes: vec![
            node(1, 0.0, NodeKind::EndPoint, "start"),
            node(2, 12.0, NodeKind::Destination { room: "goal".into() }, "goal"),
        ],
        edges: vec![Edge { from: 0, to: 1, bidirectional: true, speed_limit: None }],
        banks: Default::default(),
    };
    let mut config = RobotConfig {
        localizer: LocalizerOptions { window_radius_m: 60.0, max_range_m: 60.0, ..LocalizerOptions::default() },
        ..RobotConfig::default()
    };
    // The sensor is the map's origin: no mount offset, no height.
    config.lidar.z_m = 0.0;
    // Every sweep registered (driving, the robot would register one every 0.2 s and
    // dead-reckon over the others): the frames are 0.1 s apart and each is checked.
    config.task.drive_register_s = 0.0;
    let floors = vec![FloorMap { name: "scene".into(), points: map, t_b_m: nalgebra::Isometry3::identity() }];
    Robot::from_maps(graph, floors, config).expect("robot")
}

/// Wheel odometry at 50 Hz from `t0` up to `t1` of a base reading `v` m/s straight ahead.
fn wheels(t0: f64, t1: f64, v: f64) -> Vec<WheelOdometry> {
    (0..)
        .map(|i| t0 + i as f64 * 0.02)
        .take_while(|t| *t <= t1 + 1e-9)
        .map(|t| WheelOdometry { stamp: t, pose: [v * t, 0.0, 0.0], v, w: 0.0 })
        .collect()
}

/// Steps the robot through the three frames with wheels reading `wheel_v` (None: no wheel
/// odometry); returns the sensor x at each sweep start and checks the outputs on the way.
fn run(f: &[PointCloud], wheel_v: Option<f64>) -> Vec<f64> {
    let mut r = robot(f);
    assert_eq!(r.state(), &TaskState::Lost, "not localized before a pose is given");
    r.set_pose(FloorId(0), [0.0, 0.0, 0.0], 0.0).expect("pose");
    assert_eq!(r.state(), &TaskState::Idle);
    r.go_to("goal").expect("goal");
    assert!(r.go_to("no such room").is_err(), "an unknown goal is an error");
    let mut xs = Vec::new();
    for (k, c) in f.iter().enumerate() {
        let stamp = k as f64 * SWEEP_S;
        let now = stamp + SWEEP_S;
        let odometry = wheel_v.map(|v| wheels(if k == 0 { 0.0 } else { stamp + 0.02 }, now, v)).unwrap_or_default();
        let frame = SensorFrame { lidar: Some(sweep(c, stamp)), odometry, ..SensorFrame::default() };
        let out = r.step(&frame, now);
        let l = out.diagnostics.localization.as_ref().expect("a sweep was localized");
        assert!(l.accepted, "frame {k}: {:?}", l.events);
        assert_eq!(l.at_sweep.stamp, stamp);
        xs.push(l.at_sweep.pose[0]);
        // Steering uses the pose at `now`: the sweep's estimate moved on by the wheels'
        // motion over the 0.1 s since the sweep started.
        let p = out.diagnostics.pose.expect("a pose now");
        assert_eq!(p.stamp, now);
        let ahead = p.pose[0] - l.at_sweep.pose[0];
        let expect = match (wheel_v, k) {
            (Some(v), _) => v * SWEEP_S,
            // Without wheels: at the velocity between the last two estimates.
            (None, 0) => 0.0,
            (None, _) => xs[k] - xs[k - 1],
        };
        assert!((ahead - expect).abs() < 1e-4, "frame {k}: propagated {ahead:.4} m, expected {expect:.4}");
        // Driving along the edge (+x, straight ahead): forward (the band ramps up from
        // standing), hardly turning (the band corrects the estimate's few centimetres of
        // offset from the edge: at most 0.2 rad/s, a sixth of its turn rate).
        assert!(matches!(out.state, TaskState::Driving { ref goal, .. } if goal == "goal"), "{:?}", out.state);
        assert!(out.command.v_mps > 0.0 && out.command.w_rps.abs() < 0.2, "frame {k}: {:?}", out.command);
        if k == 0 {
            let set = RobotEvent::Transition { from: StateKind::Idle, to: StateKind::Driving, reason: Reason::GoalSet };
            assert!(out.diagnostics.events.contains(&set), "{:?}", out.diagnostics.events);
        }
        assert!(out.requests.is_empty());
    }
    xs
}

fn check(xs: &[f64], what: &str) {
    for (k, (x, r)) in xs.iter().zip(REFERENCE_X).enumerate() {
        eprintln!("{what}: frame {k} at x = {x:.4} m (small_gicp {r:.4})");
        assert!((x - r).abs() < 0.03, "{what}: frame {k} at {x:.4} m, small_gicp {r:.4} m");
    }
}

#[test]
fn a_robot_steps_through_real_frames_with_good_odometry() {
    let Some(f) = frames() else { return };
    check(&run(&f, Some(2.49)), "wheels 2.49 m/s");
}

/// The wheels read 20 % short and then nothing at all: the estimate still follows the
/// real motion, so the localizer registered the frames (it does not repeat the wheels).
#[test]
fn a_robot_steps_through_real_frames_with_biased_or_no_odometry() {
    let Some(f) = frames() else { return };
    let biased = run(&f, Some(2.0));
    check(&biased, "wheels 2.0 m/s");
    assert!((biased[2] - 0.4).abs() > 0.07, "the estimate repeats the biased wheels");
    // LiDAR alone: the first sweep, with no motion known to deskew it, registers about
    // mid-sweep (within half a sweep's travel, 0.125 m); from the second on the motion
    // model has the velocity and the steps are small_gicp's.
    let lidar_only = run(&f, None);
    eprintln!("no wheels: {lidar_only:?}");
    assert!(lidar_only[0].abs() < 0.125, "first sweep at {:.3} m", lidar_only[0]);
    let step = lidar_only[2] - lidar_only[1];
    assert!((step - 0.2688).abs() < 0.03, "LiDAR alone: step {step:.4} m, small_gicp 0.2688 m");
}

#[test]
fn bad_frames_are_reported_not_fatal() {
    let Some(f) = frames() else { return };
    let mut r = robot(&f);
    // Steps before any pose: stopped, lost, nothing localized.
    let out = r.step(&SensorFrame { lidar: Some(sweep(&f[0], 0.0)), ..SensorFrame::default() }, 0.1);
    assert_eq!((out.state.clone(), out.command.v_mps), (TaskState::Lost, 0.0));
    assert!(out.diagnostics.pose.is_none() && out.diagnostics.localization.is_none());
    r.set_pose(FloorId(0), [0.0, 0.0, 0.0], 0.0).expect("pose");
    let bad_scan = |out: &storey_task::Output| {
        out.diagnostics
            .localization
            .as_ref()
            .is_some_and(|l| !l.accepted && matches!(l.events.first(), Some(Event::BadScan(_))))
    };
    // An empty sweep, one far beyond the map, one of NaNs.
    let empty = LidarSweep { stamp: 0.1, points: Vec::new(), t: Vec::new() };
    let out = r.step(&SensorFrame { lidar: Some(empty), ..SensorFrame::default() }, 0.2);
    assert!(bad_scan(&out), "{:?}", out.diagnostics);
    let far = LidarSweep { stamp: 0.2, points: vec![[500.0, 0.0, 0.0]; 1000], t: vec![0.0; 1000] };
    assert!(bad_scan(&r.step(&SensorFrame { lidar: Some(far), ..SensorFrame::default() }, 0.3)));
    let nan = LidarSweep { stamp: 0.3, points: vec![[f32::NAN, 0.0, 1.0]; 1000], t: vec![0.0; 1000] };
    assert!(bad_scan(&r.step(&SensorFrame { lidar: Some(nan), ..SensorFrame::default() }, 0.4)));
    // Per-point times shorter than the points, odometry with a NaN, an answer to no
    // request: none of it is fatal. The pose stays within the sweep's travel (0.25 m) of
    // the map's origin: the sweep, undeskewed, is the map's own frame.
    let mut short = sweep(&f[0], 0.4);
    let stray = storey_elevator::Event::Reply { request_id: 7, status: 201, call_type: None, data: Default::default() };
    short.t.truncate(10);
    let frame = SensorFrame {
        lidar: Some(short),
        odometry: vec![WheelOdometry { stamp: f64::NAN, ..WheelOdometry::default() }],
        events: vec![InEvent::Elevator(stray.clone())],
        ..SensorFrame::default()
    };
    let out = r.step(&frame, 0.5);
    assert!(out.diagnostics.events.contains(&RobotEvent::Unexpected(InEvent::Elevator(stray))));
    let p = out.diagnostics.pose.expect("pose");
    assert!(p.pose[0].abs() < 0.25 && p.pose[1].abs() < 0.05, "the pose moved to {:?}", p.pose);
    assert_eq!(out.command.v_mps, 0.0, "idle: no command");
    // A floor the map does not have.
    assert!(r.set_pose(FloorId(3), [0.0; 3], 0.5).is_err());
    // A clock that is not finite: the frame is not used, the base stands.
    let out = r.step(&SensorFrame { lidar: Some(sweep(&f[1], 0.5)), ..SensorFrame::default() }, f64::NAN);
    assert_eq!(out.command.v_mps, 0.0);
    assert!(out.diagnostics.events.contains(&RobotEvent::NonFiniteTime) && out.diagnostics.localization.is_none());
}
