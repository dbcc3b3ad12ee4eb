//! `storey localize`: the localizer on a simulated drive, errors against the truth.

use anyhow::{Result, bail};
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use storey::harness::{Harness, HarnessOptions, quantile, stats};
use storey_sim::{BuildingSpec, Sim};

/// `storey localize` arguments.
#[derive(Args)]
pub struct LocalizeArgs {
    /// A surveyed and stacked map bundle (`storey sim survey` + `storey map build`), with its `truth.json`.
    #[arg(long)]
    pub map: PathBuf,
    /// The simulated building the map was surveyed in: `B`, `A` or a spec file.
    #[arg(long, default_value = "B")]
    pub sim: String,
    /// Start node (room number, node name).
    #[arg(long)]
    pub from: String,
    /// Goal nodes, comma-separated, visited in order (any floors).
    #[arg(long, value_delimiter = ',')]
    pub to: Vec<String>,
    /// LiDAR `os1-64` or `os1-128`.
    #[arg(long, default_value = "os1-64")]
    pub lidar: String,
    /// LiDAR columns.
    #[arg(long, default_value_t = 1024)]
    pub columns: usize,
    /// People walking (the building's default count); `--no-people` for an empty building.
    #[arg(long)]
    pub no_people: bool,
    /// The robot's configuration (TOML, `storey_task::RobotConfig`: only what differs from
    /// the paper's robot; the sensor mounts come from the simulated sensors).
    #[arg(long, value_name = "FILE")]
    pub robot: Option<std::path::PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub record: crate::args::RecordArgs,
}

/// Runs `storey localize`.
pub fn run(a: LocalizeArgs) -> Result<()> {
    if a.to.is_empty() {
        bail!("--to needs at least one goal");
    }
    let mut sim = Sim::new(BuildingSpec::resolve(&a.sim)?);
    if a.no_people {
        sim.people.clear();
    }
    let options = HarnessOptions {
        lidar: crate::sim_cmd::lidar(&a.lidar, a.columns)?,
        robot: crate::args::robot_config(a.robot.as_deref())?,
        ..HarnessOptions::default()
    };
    let mut d = Harness::new(sim, &a.map, options)?;
    d.start_at(&a.from, 0.0)?;
    if let Some(path) = &a.record.record {
        d.record_to(path, a.record.options(5))?;
    }
    let driven = a.to.iter().try_for_each(|goal| d.go_to(goal));
    // A run that failed part way is still recorded up to where it failed.
    if let Some(w) = d.finish_recording()? {
        a.record.report(&w);
    }
    driven?;
    let all = stats(d.samples.iter());
    let ms: Vec<f64> = d.samples.iter().map(|s| s.times.total()).collect();
    let pct = |q: f64| quantile(&ms, q);
    if a.json {
        outln!(
            "{}",
            json!({"scans": all.scans, "mean_err_m": all.mean_m, "max_err_m": all.max_m, "rms_err_m": all.rms_m,
                   "yaw_mean_err_deg": all.yaw_mean_deg, "failures": all.failures, "recoveries": all.recoveries,
                   "lost_scans": all.lost_scans, "median_ms": pct(0.5), "p99_ms": pct(0.99)})
        );
    } else {
        outln!(
            "{} scans: error mean {:.3} m, max {:.3} m, RMS {:.3} m, yaw mean {:.2}°; {} rejected, {} recoveries; localization median {:.1} ms, p99 {:.1} ms",
            all.scans,
            all.mean_m,
            all.max_m,
            all.rms_m,
            all.yaw_mean_deg,
            all.failures,
            all.recoveries,
            pct(0.5),
            pct(0.99)
        );
    }
    Ok(())
}
