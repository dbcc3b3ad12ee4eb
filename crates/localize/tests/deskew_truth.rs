//! Deskewing against the simulator's truth: a noise-free OS1-128 sweep cast in building B
//! while the sensor drives a constant-twist arc (1.5 m/s, 1.0 rad/s, each point cast from
//! the pose at its firing time), deskewed to the sweep's start with the twist the robot
//! would give (the motion over the sweep divided by its time). Each deskewed point must be
//! where the true poses put it within 0.05 mm: the deskew is SE(3)'s exponential of the
//! twist at each column's time (measured 1.0 µm, f32 rounding; with the first-order
//! translation and 0.1 ms bins of before it was 2.8 mm, with the exponential alone 1.5 mm).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use storey_localize::{Twist, deskew};
use storey_sim::{BuildingSpec, LidarModel, Sim, cast_lidar};

#[test]
fn a_sweep_on_an_arc_is_deskewed_to_the_true_start_pose_within_0_05_mm() {
    let sim = Sim::new(BuildingSpec::builtin("B").unwrap());
    let mut model = LidarModel::os1_128(1024);
    model.range_sigma = 0.0;
    model.mirror_scatter = 0.0;
    let (v, w) = (1.5, 1.0);
    // A corridor of floor 1, heading along it.
    let (x0, y0, yaw0) = (20.0, 9.0, 0.0);
    let base = move |t: f64| {
        let yaw = yaw0 + w * t;
        [x0 + v / w * (yaw.sin() - f64::sin(yaw0)), y0 - v / w * (yaw.cos() - f64::cos(yaw0)), yaw]
    };
    let (mx, my) = (model.mount_x, model.mount_y);
    let pose_at = move |t: f64| {
        let [x, y, yaw] = base(t);
        let (s, c) = yaw.sin_cos();
        [x + c * mx - s * my, y + s * mx + c * my, yaw]
    };
    let z = sim.world.floors[0].z0 + model.mount_z;
    let iso = |p: [f64; 3]| {
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], z),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), p[2]),
        )
    };
    let scan = cast_lidar(&model, &sim.scene(0), &pose_at, sim.world.floors[0].z0, 7);
    assert!(scan.points.len() > 50_000, "{} points", scan.points.len());
    let sweep = model.sweep_s();
    let t0 = iso(pose_at(0.0));
    let twist = Twist::from_motion(&(t0.inverse() * iso(pose_at(sweep))), sweep);
    let (fixed, ok) = deskew(&scan.points, &scan.t, &twist, 0.0);
    assert!(ok);
    let (mut worst, mut raw_worst) = (0.0f64, 0.0f64);
    for ((p, q), &t) in scan.points.iter().zip(&fixed).zip(&scan.t) {
        let truth = t0.inverse() * iso(pose_at(t as f64)) * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let got = Point3::new(q[0] as f64, q[1] as f64, q[2] as f64);
        worst = worst.max((truth - got).norm());
        raw_worst = raw_worst.max((truth - Point3::new(p[0] as f64, p[1] as f64, p[2] as f64)).norm());
    }
    eprintln!("deskew: worst {:.2} µm (undeskewed {:.1} mm)", worst * 1e6, raw_worst * 1e3);
    assert!(raw_worst > 0.05, "the sweep should be distorted: {raw_worst}");
    assert!(worst < 5e-5, "worst deskew error {:.2} µm", worst * 1e6);
}
