//! `storey teb`: one local-planner scene (Fig. 15, or a corridor with people) in the
//! simulator, measured from outside, with a PNG of the bands over the lasers' returns.

use anyhow::{Context, Result};
use clap::Args;
use image::{Rgb, RgbImage};
use std::path::PathBuf;
use storey::harness::quantile;
use storey::scenes::{Outcome, Scene, SceneSetup, run};
use storey_sim::BuildingSpec;

/// `storey teb` arguments.
#[derive(Args, Debug)]
pub struct TebArgs {
    /// The building: B, A or a building spec file.
    #[arg(long, default_value = "B")]
    sim: String,
    /// board-front, board-left, board-right, exit, exit-with-person or corridor.
    #[arg(long)]
    scene: Scene,
    /// Seed of the start's and the people's jitter.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// A person standing in the car's back corner (boarding scenes).
    #[arg(long)]
    person_inside: bool,
    /// The robot's configuration (TOML); `controller = "pure-pursuit"` runs the old follower.
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Where the PNG goes.
    #[arg(long, default_value = "storey-teb")]
    out: PathBuf,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn run_cmd(a: &TebArgs) -> Result<()> {
    let spec = BuildingSpec::resolve(&a.sim)?;
    let robot = crate::args::robot_config(a.robot.as_deref())?;
    let setup = SceneSetup { seed: a.seed, person_inside: a.person_inside, robot, ..SceneSetup::default() };
    let o = run(&spec, a.scene, &setup)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let png = a.out.join("teb.png");
    draw(&o).save(&png).with_context(|| format!("writing {}", png.display()))?;
    let (median, p99) = (quantile(&o.cycle_ms, 0.5), quantile(&o.cycle_ms, 0.99));
    if a.json {
        let j = serde_json::json!({
            "success": o.success,
            "collisions": o.collisions,
            "min_clearance_m": o.min_clearance_m,
            "time_s": o.time_s,
            "goal_err_m": o.goal_err_m,
            "cycle_ms": {"median": median, "p99": p99},
        });
        outln!("{j}");
    } else {
        outln!(
            "{:?} seed {}: {} in {:.1} s, goal error {:.3} m, {} contacts, closest approach {:.3} m, cycle median {median:.2} ms, p99 {p99:.2} ms; bands in {}",
            a.scene,
            a.seed,
            if o.success { "success" } else { "FAILED" },
            o.time_s,
            o.goal_err_m,
            o.collisions,
            o.min_clearance_m,
            png.display()
        );
        for c in &o.contacts {
            outln!(
                "  contact at {:.1} s, ({:.2}, {:.2}), with {}",
                c.time,
                c.position[0],
                c.position[1],
                if c.person { "a person" } else { "a wall, box or door" }
            );
        }
    }
    Ok(())
}

/// 2 cm per pixel over the scene: returns grey, bands blue (the driving one dark), the
/// trajectory green, the goal red.
fn draw(o: &Outcome) -> RgbImage {
    const PX: f64 = 0.02;
    let pts =
        o.snapshots.iter().flat_map(|s| s.returns.iter().copied()).chain(o.trajectory.iter().map(|p| [p[0], p[1]]));
    let (mut lo, mut hi) = ([o.goal[0] - 1.0, o.goal[1] - 1.0], [o.goal[0] + 1.0, o.goal[1] + 1.0]);
    for p in pts {
        lo = [lo[0].min(p[0]), lo[1].min(p[1])];
        hi = [hi[0].max(p[0]), hi[1].max(p[1])];
    }
    // At most 20 m × 20 m round the goal.
    lo = [lo[0].max(o.goal[0] - 10.0), lo[1].max(o.goal[1] - 10.0)];
    hi = [hi[0].min(o.goal[0] + 10.0), hi[1].min(o.goal[1] + 10.0)];
    let (w, h) = (((hi[0] - lo[0]) / PX) as u32 + 1, ((hi[1] - lo[1]) / PX) as u32 + 1);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let mut dot = |p: [f64; 2], r: i64, c: [u8; 3]| {
        let (x, y) = (((p[0] - lo[0]) / PX) as i64, ((hi[1] - p[1]) / PX) as i64);
        for dx in -r..=r {
            for dy in -r..=r {
                let (u, v) = (x + dx, y + dy);
                if u >= 0 && v >= 0 && (u as u32) < w && (v as u32) < h {
                    img.put_pixel(u as u32, v as u32, Rgb(c));
                }
            }
        }
    };
    for s in &o.snapshots {
        for p in &s.returns {
            dot(*p, 0, [150, 150, 150]);
        }
    }
    for s in &o.snapshots {
        for (i, b) in s.bands.iter().enumerate().rev() {
            let c = if i == 0 { [20, 60, 220] } else { [150, 180, 250] };
            for q in &b.poses {
                dot([q[0], q[1]], 1, c);
                for k in 1..6 {
                    dot([q[0] + 0.02 * k as f64 * q[2].cos(), q[1] + 0.02 * k as f64 * q[2].sin()], 0, c);
                }
            }
        }
    }
    for p in &o.trajectory {
        dot([p[0], p[1]], 0, [20, 160, 40]);
    }
    dot(o.goal, 3, [220, 30, 30]);
    img
}
