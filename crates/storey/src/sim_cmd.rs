//! `storey sim …`: the building simulator (an adapter over storey-sim).

use anyhow::{Context, Result};
use clap::Subcommand;
use serde_json::json;
use std::path::PathBuf;
use storey_sim::{BuildingSpec, LidarModel, SurveyOptions, survey};

/// `storey sim` subcommands.
#[derive(Subcommand)]
pub enum SimCommand {
    /// Surveys every floor: per-floor maps in their own frames, the graph as OSM, a map
    /// bundle (`storey map build DIR` stacks it) and `truth.json` with the true transforms.
    Survey {
        /// `B` (built-in, 8 floors), `A` (built-in, 3 floors) or a building spec TOML file.
        #[arg(long, default_value = "B")]
        building: String,
        /// Output folder (created).
        #[arg(long)]
        out: PathBuf,
        /// LiDAR: `os1-64` or `os1-128`.
        #[arg(long, default_value = "os1-64")]
        lidar: String,
        /// LiDAR columns (512, 1024 or 2048).
        #[arg(long, default_value_t = 512)]
        columns: usize,
        /// Seed of the floors' frames, SLAM drift and node placement.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Describes a building spec: floors, rooms, cars, the dock.
    Info {
        /// `B`, `A` or a building spec TOML file.
        #[arg(long, default_value = "B")]
        building: String,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

/// A LiDAR preset by name.
pub fn lidar(name: &str, columns: usize) -> Result<LidarModel> {
    if ![512, 1024, 2048].contains(&columns) {
        anyhow::bail!("--columns must be 512, 1024 or 2048 (an Ouster's modes), not {columns}");
    }
    match name.to_ascii_lowercase().as_str() {
        "os1-64" => Ok(LidarModel::os1_64(columns)),
        "os1-128" => Ok(LidarModel::os1_128(columns)),
        other => anyhow::bail!("unknown LiDAR `{other}` (os1-64, os1-128)"),
    }
}

/// Runs `storey sim`.
pub fn run(c: SimCommand) -> Result<()> {
    match c {
        SimCommand::Survey { building, out, lidar: l, columns, seed, json } => {
            let spec = BuildingSpec::resolve(&building)?;
            let o = SurveyOptions { lidar: lidar(&l, columns)?, seed, ..SurveyOptions::default() };
            let t = std::time::Instant::now();
            let report = survey(spec, &out, &o, &mut |m| {
                if !json {
                    eprintln!("{m}");
                }
            })
            .with_context(|| format!("surveying into {}", out.display()))?;
            if json {
                let floors: Vec<_> = report
                    .floors
                    .iter()
                    .map(|(name, _, scans, points, length)| {
                        json!({"name": name, "scans": scans, "map_points": points, "path_m": length})
                    })
                    .collect();
                outln!("{}", json!({"dir": out, "floors": floors, "seconds": t.elapsed().as_secs_f64()}));
            } else {
                outln!(
                    "surveyed {} floors into {} in {:.1} s; next: storey map build {}",
                    report.floors.len(),
                    out.display(),
                    t.elapsed().as_secs_f64(),
                    out.display()
                );
            }
            Ok(())
        }
        SimCommand::Info { building, json } => {
            let spec = BuildingSpec::resolve(&building)?;
            let world = storey_sim::World::new(spec);
            let floors: Vec<_> = world
                .floors
                .iter()
                .map(|f| {
                    let rooms: Vec<&str> = f.rooms.iter().map(|r| r.number.as_str()).collect();
                    json!({"name": f.name, "elevation_m": f.z0, "height_m": f.z1 - f.z0, "rooms": rooms,
                           "walls": f.segments.len(), "boxes": f.boxes.len()})
                })
                .collect();
            let cars: Vec<_> =
                world.cars.iter().map(|c| json!({"name": c.name, "bank": world.banks[c.bank].name})).collect();
            let dock = world.dock.as_ref().map(|d| json!({"floor": world.floors[d.floor].name, "pose": d.pose}));
            if json {
                outln!("{}", json!({"name": world.spec.name, "floors": floors, "cars": cars, "dock": dock}));
            } else {
                outln!("building {}: {} floors, {} cars", world.spec.name, world.floors.len(), world.cars.len());
                for f in &world.floors {
                    let rooms: Vec<&str> = f.rooms.iter().map(|r| r.number.as_str()).collect();
                    outln!("  floor {:<4} z {:6.2} m  {} rooms {}", f.name, f.z0, rooms.len(), rooms.join(" "));
                }
                if let Some(d) = &world.dock {
                    outln!("  dock on floor {} at ({:.2}, {:.2})", world.floors[d.floor].name, d.pose[0], d.pose[1]);
                }
            }
            Ok(())
        }
    }
}
