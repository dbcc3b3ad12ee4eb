//! The robot's cameras in building B: the docking markers where the pinhole model puts
//! them (and found by storey-perceive's detector, in the dark station too), the robot's
//! reflection labelled only in a mirror door, and images the same on any thread count.

use storey_perceive::apriltag::{GrayImage, TagDetector, TagOptions, tag_pose};
use storey_sim::{BuildingSpec, CameraImage, CameraModel, Label, MaskErrors, Sim};

fn sim_b() -> Sim {
    let mut sim = Sim::new(BuildingSpec::builtin("B").unwrap());
    sim.people.clear();
    sim
}

fn shot(sim: &mut Sim, floor: &str, pose: [f64; 3], model: &CameraModel) -> CameraImage {
    sim.place_robot(floor, [pose[0], pose[1], pose[2].to_radians()]).unwrap();
    sim.camera_image(model).unwrap()
}

/// The corners of a marker (centre `c`, facing `facing_deg`, black square `size`) in the
/// detector's order: tag coordinates (-1, 1), (1, 1), (1, -1), (-1, -1), y down the tag.
fn marker_corners(c: [f64; 3], facing_deg: f64, size: f64) -> [[f64; 3]; 4] {
    let (s, co) = facing_deg.to_radians().sin_cos();
    let right = [-s, co];
    [[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]].map(|[u, v]: [f64; 2]| {
        [c[0] + right[0] * u * size / 2.0, c[1] + right[1] * u * size / 2.0, c[2] - v * size / 2.0]
    })
}

#[test]
fn docking_markers_project_where_the_pinhole_model_says() {
    let mut sim = sim_b();
    let spec = sim.world.spec.dock.clone().unwrap();
    let floor_z = sim.world.floors[sim.world.spec.floor_index(&spec.floor).unwrap()].z0;
    let model = CameraModel::front();
    let k = model.intrinsics();
    let mut det = TagDetector::new(TagOptions::default()).unwrap();
    // The outside marker from the corridor, straight on and from 20° aside; the inside
    // marker from the dock pose's approach, in the dark.
    let m_out = &spec.marker_outside;
    let m_in = &spec.marker_inside;
    let cases = [
        (m_out, [m_out.position[0], m_out.position[1] - 1.0 - 0.36, 90.0]),
        (m_out, [m_out.position[0], m_out.position[1] - 2.0 - 0.36, 90.0]),
        (m_out, [m_out.position[0] - 0.5, m_out.position[1] - 1.6, 90.0 - 20.0]),
        (m_in, [m_in.position[0], m_in.position[1] - 1.5 - 0.36, 90.0]),
    ];
    for (m, pose) in cases {
        let img = shot(&mut sim, &spec.floor, pose, &model);
        let tags = det.detect(&GrayImage::new(img.width, img.height, &img.pixels).unwrap());
        let t = tags.iter().find(|t| t.id == m.id).unwrap_or_else(|| panic!("marker {} not found from {pose:?}", m.id));
        let base = [pose[0], pose[1], pose[2].to_radians()];
        let c = [m.position[0], m.position[1], floor_z + m.position[2]];
        let truth = marker_corners(c, m.facing_deg, m.size_m).map(|p| model.project(base, floor_z, p).unwrap());
        let err =
            (0..4).map(|i| (t.corners[i][0] - truth[i][0]).hypot(t.corners[i][1] - truth[i][1])).fold(0.0, f64::max);
        let pose_est = tag_pose(t, &k, m.size_m).unwrap();
        let (o, _) = model.frame(base, floor_z);
        let dist = ((c[0] - o[0]).powi(2) + (c[1] - o[1]).powi(2) + (c[2] - o[2]).powi(2)).sqrt();
        eprintln!(
            "marker {} from {pose:?}: corners within {err:.3} px, distance {:.3} m (truth {dist:.3}), image mean {:.1}",
            m.id,
            pose_est.distance_m(),
            img.mean()
        );
        assert!(err < 1.0, "marker {} corners {err} px from the projection", m.id);
        assert!(
            (pose_est.distance_m() - dist).abs() < 0.02 * dist.max(1.0),
            "distance {} vs {dist}",
            pose_est.distance_m()
        );
    }
}

/// Through the robot's own front camera (one ray a pixel), each marker's distance, bearing
/// and yaw, as docking reads them, from 1 to 4 m (the outside one from the corridor, the
/// inside one in the dark bay): within 2 cm and 1°. The markers are 0.3 m (the paper's
/// "large marker" outside, IV.D.4); at 4 m that is 24 px, 3 px a cell, on the 640 px, 90°
/// camera (a 0.16 m tag there, 1.6 px a cell, is not found).
#[test]
fn marker_distance_and_bearing_from_1_to_4_m() {
    let mut sim = sim_b();
    let spec = sim.world.spec.dock.clone().unwrap();
    let floor_z = sim.world.floors[sim.world.spec.floor_index(&spec.floor).unwrap()].z0;
    let model = CameraModel::front();
    let k = model.intrinsics();
    let mut det = TagDetector::new(TagOptions::default()).unwrap();
    let (mut worst_d, mut worst_b, mut worst_yaw) = (0f64, 0f64, 0f64);
    // (marker, metres in front of it, metres aside): the corridor before the outside marker
    // is 3.6 m wide, so 4 m from it is along the corridor, 41° off its face.
    let outside = [(1.0, 0.0), (1.5, -0.4), (2.0, 0.0), (2.0, 0.5), (3.0, 0.0), (3.0, -0.6), (3.0, 2.65), (3.0, -2.65)];
    let inside = [(1.0, 0.0), (2.0, 0.0), (2.0, 0.5), (3.0, 0.0), (3.0, -0.6), (4.0, 0.0), (4.0, 0.6), (4.0, -0.6)];
    let cases = outside.map(|c| (&spec.marker_outside, c)).into_iter().chain(inside.map(|c| (&spec.marker_inside, c)));
    let mut farthest = [0f64; 2];
    for (m, (dist, side)) in cases {
        {
            // Facing the marker square on from `dist` in front of its face, `side` along it.
            let (s, c) = m.facing_deg.to_radians().sin_cos();
            let back = dist + 0.36;
            let pose = [m.position[0] + c * back - s * side, m.position[1] + s * back + c * side, m.facing_deg + 180.0];
            let img = shot(&mut sim, &spec.floor, pose, &model);
            let tags = det.detect(&GrayImage::new(img.width, img.height, &img.pixels).unwrap());
            let Some(t) = tags.iter().find(|t| t.id == m.id) else {
                panic!("marker {} not found {dist} m in front, {side:+} m aside", m.id);
            };
            let p = tag_pose(t, &k, m.size_m).unwrap();
            let base = [pose[0], pose[1], pose[2].to_radians()];
            let (o, _) = model.frame(base, floor_z);
            let c = [m.position[0], m.position[1], floor_z + m.position[2]];
            let truth = ((c[0] - o[0]).powi(2) + (c[1] - o[1]).powi(2) + (c[2] - o[2]).powi(2)).sqrt();
            // Positive to the camera's right.
            let (sy, cy) = base[2].sin_cos();
            let (dx, dy) = (c[0] - o[0], c[1] - o[1]);
            let bearing = (dx * sy - dy * cy).atan2(dx * cy + dy * sy).to_degrees();
            let (ed, eb) = ((p.distance_m() - truth).abs(), (p.bearing_deg() - bearing).abs());
            eprintln!(
                "marker {} at {dist} m, {side:+} m aside: distance {:.3} m (truth {truth:.3}), bearing {:.2}° (truth {bearing:.2}°), yaw {:.2}°, mean gray {:.0}",
                m.id,
                p.distance_m(),
                p.bearing_deg(),
                p.yaw_deg(),
                img.mean()
            );
            worst_d = worst_d.max(ed);
            worst_b = worst_b.max(eb);
            // Square on: the marker's face is turned 0° from the camera.
            worst_yaw = worst_yaw.max(p.yaw_deg().abs());
            farthest[m.id as usize] = farthest[m.id as usize].max(truth);
        }
    }
    eprintln!("worst: distance {worst_d:.3} m, bearing {worst_b:.2}°, yaw {worst_yaw:.2}°; farthest {farthest:.2?} m");
    assert!(worst_yaw < 1.0, "yaw off by {worst_yaw:.2}°");
    assert!(farthest.iter().all(|&f| f > 3.9), "both markers seen from 4 m: {farthest:?}");
    assert!(worst_d < 0.02, "distance off by {worst_d:.3} m");
    assert!(worst_b < 1.0, "bearing off by {worst_b:.2}°");
}

#[test]
fn the_dark_station_lowers_brightness() {
    let mut sim = sim_b();
    let dock = sim.world.spec.dock.clone().unwrap();
    let model = CameraModel::front();
    // The same view distance to the north wall: in the corridor, and in the bay.
    let outside = shot(&mut sim, &dock.floor, [45.6, 9.0, 90.0], &model);
    let inside = shot(&mut sim, &dock.floor, [44.0, 15.5, 90.0], &model);
    eprintln!("mean gray: corridor {:.1}, station {:.1}", outside.mean(), inside.mean());
    assert!(inside.mean() < 0.5 * outside.mean(), "{} vs {}", inside.mean(), outside.mean());
    // Dark but not black: the auto-exposure's gain lifts it above the noise.
    assert!(inside.mean() > 5.0);
}

#[test]
fn the_robot_sees_itself_only_in_a_mirror_door() {
    let mut sim = sim_b();
    let model = CameraModel::front();
    // Building B's lobby, facing car A1's closed landing door (a mirror bank) from 1.2 m.
    let door = shot(&mut sim, "1", [5.4, 8.6, -90.0], &model);
    eprintln!("door: {} door px, {} robot px", door.count(Label::ElevatorDoor), door.count(Label::Robot));
    assert!(door.count(Label::Robot) > 2000);
    assert!(door.count(Label::ElevatorDoor) > 20_000);
    // The robot's reflection is in the middle of the image, where its body is.
    let (w, h) = (door.width, door.height);
    assert_eq!(door.labels[(h / 2) * w + w / 2], Label::Robot as u8);
    // Turned away, the corridor: no door, no reflection.
    let away = shot(&mut sim, "1", [5.4, 8.6, 90.0], &model);
    assert_eq!(away.count(Label::Robot), 0);
    // A network's errors: some edge pixels lost, a few false blobs, the same each time.
    let e = MaskErrors::default();
    let a = e.apply(&door.labels, w, h, 7);
    assert_eq!(a, e.apply(&door.labels, w, h, 7));
    let changed = a.iter().zip(&door.labels).filter(|(x, y)| x != y).count();
    assert!(changed > 0 && changed < door.labels.len() / 20, "{changed} pixels changed");
}

#[test]
fn images_are_the_same_on_one_and_two_threads() {
    let render = |threads: usize| {
        rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| {
            let mut sim = sim_b();
            let a = shot(&mut sim, "1", [5.4, 8.6, -90.0], &CameraModel::front());
            let b = shot(&mut sim, "1", [5.4, 8.6, -90.0], &CameraModel::left());
            (a, b)
        })
    };
    let (one, two) = (render(1), render(2));
    assert_eq!(one, two);
    // Two exposures differ in their noise only.
    assert_ne!(one.0.pixels, shot(&mut sim_b(), "1", [5.4, 8.6, -89.0], &CameraModel::front()).pixels);
}

#[test]
fn a_bad_camera_is_an_error() {
    let mut sim = sim_b();
    assert!(sim.camera_image(&CameraModel::front()).is_err(), "no robot placed");
    sim.place_robot("1", [5.4, 8.6, 0.0]).unwrap();
    for bad in [
        CameraModel { width: 0, ..CameraModel::front() },
        CameraModel { fx: f64::NAN, ..CameraModel::front() },
        CameraModel { max_gain: 0.5, ..CameraModel::front() },
    ] {
        assert!(sim.camera_image(&bad).is_err());
    }
}
