//! Shared by the perceive tests and examples.

#[allow(dead_code)]
pub mod views;

use storey_perceive::elevator::MapContext;
use storey_sim::{BuildingSpec, CameraImage, CameraModel, CarDoor, LidarModel, Sim};

/// `p` in the robot's base frame at `base` → the building frame.
#[allow(dead_code)]
pub fn to_building(base: [f64; 3], p: [f64; 3]) -> [f64; 2] {
    let (s, c) = base[2].sin_cos();
    [base[0] + c * p[0] - s * p[1], base[1] + s * p[0] + c * p[1]]
}

/// One look at car A1's shut door in building B's empty lobby (floor 1).
#[allow(dead_code)]
pub struct DoorView {
    pub dist: f64,
    pub angle_deg: f64,
    pub image: CameraImage,
    /// The OS1-128's sweep in the base frame.
    pub points: Vec<[f64; 3]>,
    /// The map around it (the simulator's true graph, as a surveyed bundle holds it): it
    /// knows which car the robot waits for, of the bank's two doors in view car A1's.
    pub map: MapContext,
}

/// The front camera's views of car A1's door from `dist` m along its outward normal turned
/// by each of `angles_deg`, facing the door, with the door.
#[allow(dead_code)]
pub fn door_views(dists: &[f64], angles_deg: &[f64]) -> (CarDoor, Vec<DoorView>) {
    let mut sim = Sim::new(BuildingSpec::builtin("B").unwrap());
    sim.people.clear();
    let (camera, lidar) = (CameraModel::front(), LidarModel::os1_128(1024));
    let door = *sim.world.cars[0].door(0);
    let nodes = sim.graph.elevator_positions(storey_map::FloorId(0));
    // Car A1's node: the elevator node nearest its door.
    let target = *nodes
        .iter()
        .min_by(|a, b| {
            let d = |n: &[f64; 2]| (n[0] - door.center[0]).hypot(n[1] - door.center[1]);
            d(a).total_cmp(&d(b))
        })
        .unwrap();
    let mut out = Vec::new();
    for &dist in dists {
        for &angle_deg in angles_deg {
            let (s, c) = angle_deg.to_radians().sin_cos();
            let dir = [c * door.out[0] - s * door.out[1], s * door.out[0] + c * door.out[1]];
            let p = [door.center[0] + dir[0] * dist, door.center[1] + dir[1] * dist];
            let base = [p[0], p[1], (-dir[1]).atan2(-dir[0])];
            if sim.place_robot("1", base).is_err() {
                continue;
            }
            let image = sim.camera_image(&camera).unwrap();
            let points = lidar.to_base(&sim.lidar_scan(&lidar).unwrap());
            let map = MapContext {
                base_in_map: base,
                elevator_nodes: nodes.clone(),
                mirror_radius_m: 2.0,
                target: Some(target),
            };
            out.push(DoorView { dist, angle_deg, image, points, map });
        }
    }
    (door, out)
}
