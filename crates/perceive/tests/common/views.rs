//! Seeded camera views of the simulator's buildings for the segmentation network: what it
//! is trained on (`examples/segmentation_dataset.rs`) and what its test measures it on
//! (`tests/segment_onnx.rs`, with another seed, so views the network never saw).
//!
//! A view is one of: a car's landing door from 0.8-5.5 m at up to ±60° off its axis
//! (shut, or open with the car standing there), inside a car facing its door or its
//! back wall (mirror walls), in front of a polished corridor panel far from any elevator,
//! or anywhere on a floor's graph. People stay where the building puts them in half the
//! views.

use storey_sim::{BuildingSpec, CameraImage, CameraModel, DoorPhase, FloorWallSpec, Sim};

/// splitmix64: the views' own generator, so a seed gives the same views everywhere.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }

    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[a, b)`.
    pub fn uniform(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in `0..n`.
    pub fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// The buildings the views come from: B (mirror cars), A, and B with polished panels on
/// corridor walls far from the elevators.
fn buildings() -> Vec<Sim> {
    let mut polished = BuildingSpec::builtin("B").unwrap();
    for floor in ["2", "3", "5"] {
        polished.walls.push(FloorWallSpec {
            floor: floor.into(),
            points: vec![[49.98, 7.6], [49.98, 10.4]],
            height_m: Some(2.4),
            polished: true,
        });
    }
    [BuildingSpec::builtin("B").unwrap(), BuildingSpec::builtin("A").unwrap(), polished]
        .into_iter()
        .map(Sim::new)
        .collect()
}

/// Puts car `car` at floor `k` with its doors `open` (0 shut, 1 open) and every other car
/// of the building away from `k`.
fn stand(sim: &mut Sim, car: usize, k: usize, open: f64) {
    let z = sim.world.spec.floors[k].elevation_m;
    let top = sim.world.spec.floors.len() - 1;
    for c in 0..sim.elevators.cars.len() {
        let s = &mut sim.elevators.cars[c];
        s.v = 0.0;
        if c == car {
            s.z = z;
            s.door = open;
            s.phase = if open > 0.0 { DoorPhase::Open } else { DoorPhase::Closed };
        } else {
            // Another floor: its landing doors here stay shut.
            let other = if k == top { 0 } else { top };
            s.z = sim.world.spec.floors[other].elevation_m;
            s.door = 0.0;
            s.phase = DoorPhase::Closed;
        }
    }
}

/// `n` views from `seed`, each an image with its true labels.
pub fn views(seed: u64, n: usize) -> Vec<CameraImage> {
    let mut sims = buildings();
    let people: Vec<_> = sims.iter().map(|s| s.people.clone()).collect();
    let mut rng = Rng::new(seed);
    let cameras = [CameraModel::front(), CameraModel::rear(), CameraModel::left(), CameraModel::right()];
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let b = rng.below(sims.len());
        let sim = &mut sims[b];
        if rng.below(2) == 0 {
            sim.people.clear();
        } else {
            sim.people = people[b].clone();
        }
        let kind = rng.uniform(0.0, 1.0);
        let car = rng.below(sim.world.cars.len());
        let floors = sim.world.cars[car].floors.clone();
        let k = floors[rng.below(floors.len())];
        let door = *sim.world.cars[car].door(k);
        let mut camera = &cameras[0];
        let pose = if kind < 0.62 {
            // Before a landing door, shut two times in three.
            let open = if rng.below(3) == 0 { rng.uniform(0.3, 1.0) } else { 0.0 };
            stand(sim, car, k, open);
            let (dist, a) = (rng.uniform(0.8, 5.5), rng.uniform(-60f64, 60.0).to_radians());
            let (s, c) = a.sin_cos();
            let dir = [c * door.out[0] - s * door.out[1], s * door.out[0] + c * door.out[1]];
            let yaw = (-dir[1]).atan2(-dir[0]) + rng.uniform(-25f64, 25.0).to_radians();
            [door.center[0] + dir[0] * dist, door.center[1] + dir[1] * dist, yaw]
        } else if kind < 0.74 {
            // Inside the car, facing its door (open or shut) or its back wall.
            let open = if rng.below(2) == 0 { 1.0 } else { 0.0 };
            stand(sim, car, k, open);
            let r = sim.world.cars[car].rect;
            let centre = [(r[0] + r[2]) / 2.0, (r[1] + r[3]) / 2.0];
            let yaw = (door.out[1]).atan2(door.out[0])
                + if rng.below(2) == 0 { 0.0 } else { std::f64::consts::PI }
                + rng.uniform(-15f64, 15.0).to_radians();
            [centre[0] + rng.uniform(-0.15, 0.15), centre[1] + rng.uniform(-0.15, 0.15), yaw]
        } else if kind < 0.86 && b == 2 {
            // Before a polished panel far from the elevators.
            stand(sim, car, k, 0.0);
            let (dist, a) = (rng.uniform(0.8, 4.0), rng.uniform(-40f64, 40.0).to_radians());
            let p = [49.98 - dist * a.cos(), 9.0 + dist * a.sin()];
            let yaw = (9.0 - p[1]).atan2(49.98 - p[0]) + rng.uniform(-20f64, 20.0).to_radians();
            let floor = ["2", "3", "5"][rng.below(3)];
            let k = sim.world.spec.floor_index(floor).unwrap();
            match shot(sim, k, [p[0], p[1], yaw], camera) {
                Some(img) => out.push(img),
                None => continue,
            }
            continue;
        } else {
            // Anywhere on the floor's graph, any camera.
            stand(sim, car, k, if rng.below(2) == 0 { 1.0 } else { 0.0 });
            let nodes: Vec<[f64; 2]> =
                sim.graph.nodes.iter().filter(|n| n.floor.0 as usize == k).map(|n| n.position).collect();
            if nodes.is_empty() {
                continue;
            }
            camera = &cameras[rng.below(4)];
            let p = nodes[rng.below(nodes.len())];
            [
                p[0] + rng.uniform(-0.3, 0.3),
                p[1] + rng.uniform(-0.3, 0.3),
                rng.uniform(-std::f64::consts::PI, std::f64::consts::PI),
            ]
        };
        if let Some(img) = shot(sim, k, pose, camera) {
            out.push(img);
        }
    }
    out
}

/// The image from `camera` at `pose` on floor `k`, or `None` where the robot cannot stand.
fn shot(sim: &mut Sim, k: usize, pose: [f64; 3], camera: &CameraModel) -> Option<CameraImage> {
    let name = sim.world.spec.floors[k].name.clone();
    sim.place_robot(&name, pose).ok()?;
    sim.camera_image(camera).ok()
}
