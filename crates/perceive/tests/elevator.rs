//! The elevator's position from the simulated front camera's labels fused with the OS1-128
//! (eq. 9-10) in building B's lobby, against the true door centre; the mirror rule on a
//! polished corridor wall far from the elevators; mask fusion beside box fusion.

mod common;

use common::to_building;
use storey_perceive::Segmenter;
use storey_perceive::apriltag::GrayImage;
use storey_perceive::elevator::{FusionOptions, LABEL_ELEVATOR_DOOR, MapContext, Roi, detect_elevator, locate};
use storey_sim::{BuildingSpec, CameraModel, FloorWallSpec, LidarModel, MaskErrors, Sim, SimSegmenter};

fn elevator_nodes(sim: &Sim, floor: usize) -> Vec<[f64; 2]> {
    sim.graph.elevator_positions(storey_map::FloorId(floor as u16))
}

#[test]
fn p_elev_from_1_to_5_m_within_45_degrees() {
    let cam = CameraModel::front().fov_camera();
    let (door, views) = common::door_views(&[1.0, 2.0, 3.0, 4.0, 5.0], &[-45.0, 0.0, 45.0]);
    let mut segmenter = SimSegmenter::new(MaskErrors::default(), 3);
    let (mut worst_mask, mut worst_box) = (0f64, 0f64);
    for v in &views {
        let (img, pts, base, (dist, angle_deg)) = (&v.image, &v.points, v.map.base_in_map, (v.dist, v.angle_deg));
        segmenter.saw(img);
        let mask = segmenter.segment(&GrayImage::new(img.width, img.height, &img.pixels).unwrap()).unwrap();
        let det = detect_elevator(pts, &mask, &cam, &FusionOptions::default(), &v.map).unwrap();
        let e = det.p_elev.as_ref().unwrap_or_else(|| panic!("no door from {dist} m at {angle_deg}°"));
        let got = to_building(base, e.centre);
        let err = (got[0] - door.center[0]).hypot(got[1] - door.center[1]);
        let near = v.map.target.map(|t| {
            let (s, c) = base[2].sin_cos();
            let d = [t[0] - base[0], t[1] - base[1]];
            [c * d[0] + s * d[1], -s * d[0] + c * d[1]]
        });
        let boxed = locate(
            pts,
            &mask,
            &cam,
            LABEL_ELEVATOR_DOOR,
            &FusionOptions { roi: Roi::BoundingBox, ..FusionOptions::default() },
            near,
        )
        .unwrap()
        .map(|l| {
            let g = to_building(base, l.centre);
            (g[0] - door.center[0]).hypot(g[1] - door.center[1])
        })
        .unwrap_or(f64::INFINITY);
        eprintln!(
            "{dist} m at {angle_deg:+}°: P_elev {err:.3} m off ({} of {} ROI returns), box fusion {boxed:.3} m; reflected robot {}; accepted {}",
            e.points,
            e.roi_points,
            det.p_reflected_robot.as_ref().map_or("none".into(), |r| format!("{} returns", r.points)),
            det.accepted
        );
        assert!(err < 0.15, "P_elev {err} m from the door centre at {dist} m, {angle_deg}°");
        assert!(det.accepted, "an elevator door near the elevator node is accepted");
        worst_mask = worst_mask.max(err);
        worst_box = worst_box.max(boxed);
    }
    let n = views.len();
    eprintln!("over {n} views: mask fusion worst {worst_mask:.3} m, box fusion worst {worst_box:.3} m");
    assert!(n >= 12, "{n} views");
    // The segmenter only answers for the image it was shown.
    let other = vec![0u8; 640 * 480];
    assert!(segmenter.segment(&GrayImage::new(640, 480, &other).unwrap()).is_err());
    // The paper's argument for masks (IV.C.1), measured: a bounding box takes in wall and
    // floor returns beside the door and drags the centre off.
    assert!(worst_box > 2.0 * worst_mask, "box fusion {worst_box} m vs mask fusion {worst_mask} m");
}

#[test]
fn a_polished_wall_far_from_the_elevators_is_no_elevator() {
    let mut spec = BuildingSpec::builtin("B").unwrap();
    // A polished panel on floor 3's east wall, 45 m from the elevators.
    spec.walls.push(FloorWallSpec {
        floor: "3".into(),
        points: vec![[49.98, 7.6], [49.98, 10.4]],
        height_m: Some(2.4),
        polished: true,
    });
    let mut sim = Sim::new(spec);
    sim.people.clear();
    let (camera, lidar) = (CameraModel::front(), LidarModel::os1_128(1024));
    let cam = camera.fov_camera();
    let k = sim.world.spec.floor_index("3").unwrap();
    let nodes = elevator_nodes(&sim, k);
    assert!(!nodes.is_empty());
    let base = [47.5, 9.0, 0.0];
    sim.place_robot("3", base).unwrap();
    let img = sim.camera_image(&camera).unwrap();
    assert!(img.count(storey_sim::Label::Robot) > 1000, "the robot sees itself in the panel");
    let pts = lidar.to_base(&sim.lidar_scan(&lidar).unwrap());
    let map = MapContext { base_in_map: base, elevator_nodes: nodes, mirror_radius_m: 2.0, target: None };
    let det = detect_elevator(&pts, &img.labels, &cam, &FusionOptions::default(), &map).unwrap();
    let r = det.p_reflected_robot.as_ref().expect("the reflection is located on the panel");
    let at = to_building(base, r.centre);
    eprintln!("reflected robot at {at:?}, accepted {}", det.accepted);
    assert!((at[0] - 49.98).abs() < 0.15 && (at[1] - 9.0).abs() < 0.3, "{at:?}");
    assert!(!det.accepted, "a mirror far from any elevator node is rejected");
    // The same reflection counts next to an elevator node.
    let map = MapContext { elevator_nodes: vec![[at[0] - 0.5, at[1]]], ..map };
    let det = detect_elevator(&pts, &img.labels, &cam, &FusionOptions::default(), &map).unwrap();
    assert!(det.accepted);
}
