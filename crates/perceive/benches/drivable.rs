//! The drivable region per scan pair (`cargo bench -p storey-perceive`): grid, eq. (11)
//! expansion, rays and the boarded test on one thread, from both lasers of a robot
//! standing in building B's elevator lobby facing car A1 with its doors open.
#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use storey_perceive::{DrivableOptions, drivable_region};
use storey_sim::{BuildingSpec, LaserModel, Sim};

fn lobby_scans() -> Vec<[f64; 2]> {
    let mut sim = Sim::new(BuildingSpec::builtin("B").expect("B"));
    sim.people.clear();
    sim.place_robot("1", [5.4, 8.2, -std::f64::consts::FRAC_PI_2]).expect("robot");
    let mut pts = Vec::new();
    for m in [LaserModel::front(), LaserModel::rear()] {
        let scan = sim.laser_scan(&m).expect("scan");
        pts.extend(m.to_base(&scan));
    }
    pts
}

fn bench(c: &mut Criterion) {
    let pts = lobby_scans();
    let o = DrivableOptions::default();
    c.bench_function("drivable_region (two 720-beam scans, 5 m x 5 m at 5 cm)", |b| {
        b.iter(|| {
            let r = drivable_region(std::hint::black_box(&pts), &o).expect("region");
            std::hint::black_box(r.boarded())
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
