//! Simulator speed (`cargo bench -p storey-sim`): one OS1-128 revolution at 1024 columns
//! (131,072 rays) on a furnished office floor of building B, on 1 and 2 threads (median
//! over poses along the corridor; target <= 20 ms on one core), and an hour of building
//! life (people walking and riding, cars moving) without the robot (target >= 200x real time),
//! and a 640 x 480 front-camera image on 1 and 2 threads, in the corridor and facing a
//! mirror landing door (the target: <= 15 ms on one core; the VM this was measured on
//! has busy spells that stretch every figure here by up to 2x, so compare runs taken together).
#![allow(missing_docs)]

use std::time::Instant;
use storey_sim::{BuildingSpec, CameraModel, LidarModel, Sim};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let spec = BuildingSpec::builtin("B").expect("built-in B");
    let mut sim = Sim::new(spec.clone());
    let model = LidarModel::os1_128(1024);
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        let mut times = Vec::new();
        let mut points = 0;
        for i in 0..30 {
            let x = 3.0 + (i as f64) * 1.5;
            sim.place_robot("3", [x, 9.0, 0.3 * i as f64]).expect("floor 3");
            sim.step(0.1);
            let t = Instant::now();
            let scan = pool.install(|| sim.lidar_scan(&model)).expect("scan");
            times.push(t.elapsed().as_secs_f64() * 1e3);
            points += scan.points.len();
        }
        println!(
            "lidar OS1-128x1024, {threads} thread(s): median {:.2} ms per scan ({} returns/scan)",
            median(times),
            points / 30
        );
    }
    let camera = CameraModel::front();
    for (what, floor, pose) in
        [("corridor", "3", [4.0, 9.0, 0.0]), ("mirror door", "1", [5.4, 8.6, -std::f64::consts::FRAC_PI_2])]
    {
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
            sim.place_robot(floor, pose).expect("pose");
            let times: Vec<f64> = (0..15)
                .map(|_| {
                    let t = Instant::now();
                    pool.install(|| sim.camera_image(&camera)).expect("image");
                    t.elapsed().as_secs_f64() * 1e3
                })
                .collect();
            println!("camera 640x480, {what}, {threads} thread(s): median {:.2} ms per image", median(times));
        }
    }
    let mut life = Sim::new(spec);
    let t = Instant::now();
    let hour = 3600.0;
    for _ in 0..(hour as usize) {
        life.step(1.0);
    }
    let wall = t.elapsed().as_secs_f64();
    println!(
        "an hour of building life ({} people, {} cars): {:.2} s wall, {:.0}x real time",
        life.people.len(),
        life.elevators.cars.len(),
        wall,
        hour / wall
    );
}
