//! `storey`: the one binary of the storey stack (see the README for the commands).
//!
//! Exit codes: 0 success, 1 bad input or a failed run, 2 bad usage (from clap).

/// `println!` for a command's output. A closed pipe (`storey ... | head`) ends the
/// output quietly with exit 0, as ripgrep does; any other failure to write exits 1.
/// (`println!` panics on both.)
macro_rules! outln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        $crate::stdout_done(writeln!(std::io::stdout().lock(), $($t)*))
    }};
}

/// `print!` with `outln!`'s handling of a closed pipe.
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        $crate::stdout_done(write!(std::io::stdout().lock(), $($t)*))
    }};
}

mod args;
mod center_cmd;
mod cloud_cmd;
mod demo_cmd;
mod elevator_cmd;
mod localize_cmd;
mod map_cmd;
mod perceive_cmd;
mod register_cmd;
mod replay_cmd;
mod report;
mod route_cmd;
mod sim_cmd;
mod tags_cmd;
mod teb_cmd;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// storey: a Rust stack for wheeled delivery robots in multi-floor buildings.
#[derive(Parser)]
#[command(name = "storey", version, about, propagate_version = true)]
struct Cli {
    /// Worker threads for parallel stages (default: all cores).
    #[arg(long, global = true, value_name = "N")]
    threads: Option<usize>,
    /// Log more (repeat for debug output); logs go to stderr.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job: a simulated delivery day on the built-in 8-floor building.
    Demo(demo_cmd::DemoArgs),
    /// The control center: parcels, recipients, robots, tours, a dashboard (`demo-robot`: a scripted robot).
    Center(center_cmd::CenterArgs),
    /// Point-cloud files: inspect, convert, downsample.
    #[command(subcommand)]
    Cloud(cloud_cmd::CloudCommand),
    /// The integrated navigation map: import real maps, check a bundle.
    #[command(subcommand)]
    Map(map_cmd::MapCommand),
    /// Localizes a simulated drive on a surveyed map and measures the error against truth.
    Localize(localize_cmd::LocalizeArgs),
    /// Registers SOURCE onto TARGET (GICP, VGICP or NDT) and times each stage.
    Register(register_cmd::RegisterArgs),
    /// Plans a route across floors, or (`route order`) the order of deliveries.
    Route(route_cmd::RouteArgs),
    /// The building simulator: survey maps, building specs.
    #[command(subcommand)]
    Sim(sim_cmd::SimCommand),
    /// Replays an Ouster capture: decoding, NDT LiDAR odometry (or, with --map, localization), per-frame timing and pose.
    Replay(replay_cmd::ReplayArgs),
    /// The elevator API: serve a simulated bank (KONE Elevator Call API 2.0 subset), or ride it.
    #[command(subcommand)]
    Elevator(elevator_cmd::ElevatorCommand),
    /// Perception at one simulated pose: drivable region, elevator (cameras + LiDAR, mirror rule), docking markers; PNGs.
    Perceive(perceive_cmd::PerceiveArgs),
    /// AprilTag markers (tag36h11) in a PNG or JPEG photo: ids, corners, and poses with --size and --intrinsics.
    Tags(tags_cmd::TagsArgs),
    /// One local-planner scene (boarding or leaving an elevator car, a corridor with people): outcome, clearance, cycle times, a PNG of the bands.
    Teb(teb_cmd::TebArgs),
}

/// Ends the process when stdout cannot be written: quietly with 0 on a closed pipe
/// (the reader has what it wanted), else with the error and 1.
fn stdout_done(r: std::io::Result<()>) {
    if let Err(e) = r {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        eprintln!("error: writing to stdout: {e}");
        std::process::exit(1);
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let level = match cli.verbose {
        0 => "warn",
        1 => "info",
        _ => "debug",
    };
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level)),
        )
        .init();
    if let Some(n) = cli.threads {
        if n == 0 {
            eprintln!("error: --threads must be at least 1");
            return ExitCode::from(2);
        }
        if let Err(e) = rayon::ThreadPoolBuilder::new().num_threads(n).build_global() {
            eprintln!("error: --threads {n}: {e}");
            return ExitCode::from(1);
        }
    }
    let result = match cli.command {
        Command::Center(a) => center_cmd::run(a),
        Command::Cloud(c) => cloud_cmd::run(c),
        Command::Demo(a) => demo_cmd::run(a),
        Command::Elevator(c) => elevator_cmd::run(c),
        Command::Map(c) => map_cmd::run(c),
        Command::Perceive(a) => perceive_cmd::run(a),
        Command::Register(a) => register_cmd::run(a),
        Command::Localize(a) => localize_cmd::run(a),
        Command::Replay(a) => replay_cmd::run(a),
        Command::Route(a) => route_cmd::run(a),
        Command::Sim(c) => sim_cmd::run(c),
        Command::Tags(a) => tags_cmd::run(a),
        Command::Teb(a) => teb_cmd::run_cmd(&a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // The context chain, without a cause the message before already spells out
            // (the library errors put their source in their own text).
            let mut msg = e.to_string();
            for cause in e.chain().skip(1).map(|c| c.to_string()) {
                if !msg.contains(&cause) {
                    msg = format!("{msg}: {cause}");
                }
            }
            eprintln!("error: {msg}");
            ExitCode::from(1)
        }
    }
}
