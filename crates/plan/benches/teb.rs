//! Time of one warm-started control cycle of the timed elastic band (`cargo bench -p
//! storey-plan --bench teb`), in closed loop with a unicycle base at 10 Hz, on two
//! scenes: driving into a 1.6 m × 1.8 m car through its 1.0 m door past 5 boxes in the
//! lobby, and an 8 m corridor with 3 people walking. Prints the median and p99 per cycle
//! (one core; the planner is single-threaded).
#![allow(missing_docs)]

use std::time::Instant;
use storey_plan::teb::{DynamicObstacle, Footprint, Teb, TebOptions, TebProblem};

fn wall(a: [f64; 2], b: [f64; 2]) -> Vec<[f64; 2]> {
    let n = ((b[0] - a[0]).hypot(b[1] - a[1]) / 0.05).ceil().max(1.0) as usize;
    (0..=n).map(|i| [a[0] + (b[0] - a[0]) * i as f64 / n as f64, a[1] + (b[1] - a[1]) * i as f64 / n as f64]).collect()
}

fn boxed(c: [f64; 2], h: f64) -> Vec<[f64; 2]> {
    let (x0, x1, y0, y1) = (c[0] - h, c[0] + h, c[1] - h, c[1] + h);
    [([x0, y0], [x1, y0]), ([x1, y0], [x1, y1]), ([x1, y1], [x0, y1]), ([x0, y1], [x0, y0])]
        .into_iter()
        .flat_map(|(a, b)| wall(a, b))
        .collect()
}

fn run(name: &str, start: [f64; 3], path: &[[f64; 2]], walls: &[[f64; 2]], people: &[DynamicObstacle]) {
    let fp = Footprint::new(&[[0.3, 0.3], [-0.3, 0.3], [-0.3, -0.3], [0.3, -0.3]]).unwrap();
    let mut times = Vec::new();
    for _ in 0..5 {
        let mut teb = Teb::new(TebOptions::default(), fp.clone()).unwrap();
        let (mut x, mut vel, mut t) = (start, [0.0, 0.0], 0.0);
        let goal = *path.last().unwrap();
        while t < 30.0 && (x[0] - goal[0]).hypot(x[1] - goal[1]) > 0.1 {
            let now: Vec<DynamicObstacle> = people
                .iter()
                .map(|p| DynamicObstacle {
                    position: [p.position[0] + p.velocity[0] * t, p.position[1] + p.velocity[1] * t],
                    ..*p
                })
                .collect();
            let p = TebProblem {
                start: x,
                velocity: vel,
                path,
                goal_heading: None,
                reverse: false,
                obstacles: walls,
                people: &now,
            };
            let t0 = Instant::now();
            let cmd = teb.plan(&p).map(|c| [c.v_mps, c.w_rps]).unwrap_or([0.0, 0.0]);
            times.push(t0.elapsed().as_secs_f64() * 1e3);
            let dt = 0.1;
            vel = [vel[0] + (cmd[0] - vel[0]).clamp(-0.08, 0.08), vel[1] + (cmd[1] - vel[1]).clamp(-0.2, 0.2)];
            x = [x[0] + vel[0] * dt * x[2].cos(), x[1] + vel[0] * dt * x[2].sin(), x[2] + vel[1] * dt];
            t += dt;
        }
    }
    times.sort_by(f64::total_cmp);
    let q = |f: f64| times[((times.len() - 1) as f64 * f).round() as usize];
    println!(
        "teb {name}: {} cycles, median {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        times.len(),
        q(0.5),
        q(0.99),
        q(1.0)
    );
}

fn main() {
    // The car: open on its -x side at x = 4, 1.0 m door in a wall with the lobby.
    let mut car = wall([4.0, -1.5], [4.0, -0.5]);
    car.extend(wall([4.0, 0.5], [4.0, 1.5]));
    car.extend(wall([4.0, -0.9], [5.8, -0.9]));
    car.extend(wall([4.0, 0.9], [5.8, 0.9]));
    car.extend(wall([5.8, -0.9], [5.8, 0.9]));
    for c in [[1.5, 1.2], [2.0, -1.3], [2.8, 1.0], [1.0, -0.9], [3.0, -1.2]] {
        car.extend(boxed(c, 0.15));
    }
    let board: Vec<[f64; 2]> = (0..=49).map(|i| [i as f64 * 0.1, 0.0]).collect();
    run("boarding, 5 obstacles", [0.0, 0.0, 0.0], &board, &car, &[]);
    let mut corridor = wall([-1.0, 1.2], [9.0, 1.2]);
    corridor.extend(wall([-1.0, -1.2], [9.0, -1.2]));
    let people = [
        DynamicObstacle { position: [6.0, 0.3], velocity: [-0.8, 0.0], radius_m: 0.25 },
        DynamicObstacle { position: [8.0, -0.4], velocity: [-1.0, 0.0], radius_m: 0.25 },
        DynamicObstacle { position: [3.0, 0.6], velocity: [0.4, 0.0], radius_m: 0.25 },
    ];
    let straight: Vec<[f64; 2]> = (0..=80).map(|i| [i as f64 * 0.1, 0.0]).collect();
    run("corridor, 3 people", [0.0, 0.0, 0.0], &straight, &corridor, &people);
}
