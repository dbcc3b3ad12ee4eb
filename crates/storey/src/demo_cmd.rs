//! `storey demo`: the main job. Surveys the built-in building B (cached), stacks the
//! integrated navigation map, and runs a Table 2 day: the robot, docked on floor 8, takes
//! each trip's tour from the control center (in process, [`storey::desk`]), delivers to the
//! day's floors by elevator, returns and docks by the markers, localizing all the way.

use anyhow::{Context, Result, bail};
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;
use storey::cache::survey_cached;
use storey::desk::{Answer, Desk, DeskOptions};
use storey::harness::{Harness, HarnessOptions, quantile, stats};
use storey_map::{Bundle, png_bytes, render_floor_tracks};
use storey_sim::{BuildingSpec, LidarModel, Sim};

/// The paper's measured figures of one day.
pub struct PaperDay {
    /// Mean localization error (m).
    pub mean_err_m: f64,
    /// Elevator boardings.
    pub boardings: usize,
    /// Daily distance (m).
    pub distance_m: f64,
}

/// Table 2's figures per day (same order as [`TABLE2_DAYS`]).
pub const TABLE2_FIGURES: [(f64, usize, f64); 15] = [
    (0.1566, 5, 389.31),
    (0.1497, 9, 553.57),
    (0.1879, 5, 402.35),
    (0.1344, 4, 273.48),
    (0.3214, 7, 502.27),
    (0.1933, 6, 457.26),
    (0.1867, 5, 409.69),
    (0.3363, 4, 296.32),
    (0.1016, 6, 418.64),
    (0.1175, 6, 378.45),
    (0.0553, 3, 223.04),
    (0.0749, 4, 316.1),
    (0.1475, 7, 392.39),
    (0.0567, 7, 404.96),
    (0.0495, 2, 150.37),
];

/// The paper's figures of day `day` (1-15).
pub fn paper_day(day: usize) -> Option<PaperDay> {
    TABLE2_FIGURES.get(day.wrapping_sub(1)).map(|&(m, b, d)| PaperDay { mean_err_m: m, boardings: b, distance_m: d })
}

/// Parcels of each day of Table 2 (`parcels_delivered`): one per stop, and on the days
/// with more parcels than stops (days 4, 11 and 13) a second parcel for the first room of
/// the day's last trip.
pub const TABLE2_PARCELS: [usize; 15] = [3, 5, 3, 3, 5, 4, 3, 3, 4, 5, 3, 3, 5, 5, 1];

/// The delivery-floor sequences of the 15 field-test days of the seed paper's Table 2
/// (`data/field-test/table2.csv`): each trip leaves the 8th-floor dock and returns to it.
pub const TABLE2_DAYS: [(&str, &str); 15] = [
    ("2023-11-01", "8-7-4-8 8-7-8"),
    ("2023-11-02", "8-2-8 8-2-8 8-6-4-8 8-5-8"),
    ("2023-11-03", "8-6-3-8 8-5-8"),
    ("2023-11-06", "8-4-8 8-4-8"),
    ("2023-11-07", "8-7-6-5-8 8-6-4-8"),
    ("2023-11-09", "8-7-3-8 8-3-2-8"),
    ("2023-11-10", "8-4-3-8 8-4-8"),
    ("2023-11-13", "8-7-3-2-8"),
    ("2023-11-14", "8-6-5-4-8 8-2-8"),
    ("2023-11-15", "8-7-6-5-3-2-8"),
    ("2023-11-20", "8-7-4-8"),
    ("2023-11-21", "8-7-5-3-8"),
    ("2023-11-22", "8-2-8 8-7-6-8 8-7-8"),
    ("2023-11-23", "8-7-5-4-3-8 8-2-8"),
    ("2023-11-24", "8-2-8"),
];

/// `storey demo` arguments.
#[derive(Args)]
pub struct DemoArgs {
    /// Table 2 day to replay (1-15).
    #[arg(long, default_value_t = 1)]
    pub day: usize,
    /// Cache folder for the survey maps (default `$STOREY_CACHE`, else `~/.cache/storey`).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Where the per-floor trajectory PNGs go.
    #[arg(long, default_value = "storey-demo")]
    pub out: PathBuf,
    /// Survey again even if the cache is valid.
    #[arg(long)]
    pub fresh: bool,
    /// The robot's configuration (TOML, `storey_task::RobotConfig`: only what differs from
    /// the paper's robot; the sensor mounts come from the simulated sensors).
    #[arg(long, value_name = "FILE")]
    pub robot: Option<std::path::PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Run the 15 days of Table 2 (in parallel on the rayon pool's threads, `--threads`)
    /// and print the whole table beside the paper's, with totals; each day's pictures go
    /// into `--out`/day-NN.
    #[arg(long, conflicts_with_all = ["day", "record", "db", "serve"])]
    pub month: bool,
    /// The control center's database (default: a new file in a temporary folder).
    #[arg(long, value_name = "FILE")]
    pub db: Option<PathBuf>,
    /// Serve the control center (dashboard, recipient pages) on this address while the
    /// day runs (default: an ephemeral port on loopback).
    #[arg(long, value_name = "ADDR")]
    pub serve: Option<std::net::SocketAddr>,
    /// Share of recipients not at home (seeded per parcel: half say so on the recipient
    /// page, half do not answer and the absent timeout decides).
    #[arg(long, default_value_t = 0.0)]
    pub absent_share: f64,
    /// Seconds the robot waits at a door before the center declares the recipient absent.
    #[arg(long, default_value_t = 60.0)]
    pub absent_timeout: f64,
    /// Inject trouble each day: the first elevator call of each trip cancelled
    /// (`no_lifts_available`), the first recipient of the day silent, the control center
    /// restarted while the robot waits at the day's first door, a person standing in the
    /// station's entrance for 20 s on the day's last docking.
    #[arg(long)]
    pub faults: bool,
    #[command(flatten)]
    pub record: crate::args::RecordArgs,
}

fn cache_dir(a: &DemoArgs) -> Result<PathBuf> {
    if let Some(d) = &a.data {
        return Ok(d.clone());
    }
    if let Some(d) = std::env::var_os("STOREY_CACHE") {
        return Ok(PathBuf::from(d));
    }
    match std::env::var_os("HOME") {
        Some(h) => Ok(PathBuf::from(h).join(".cache").join("storey")),
        None => bail!("no --data folder given and neither STOREY_CACHE nor HOME is set"),
    }
}

/// The rooms of a day: one per stop, on its floor, spread over the floor.
pub fn day_rooms(day: usize) -> Result<Vec<Vec<String>>> {
    let mut trips = stop_rooms(day)?;
    let extra = TABLE2_PARCELS[day - 1].saturating_sub(trips.iter().map(Vec::len).sum());
    if let Some(last) = trips.last_mut()
        && let Some(first) = last.first().cloned()
    {
        last.extend(std::iter::repeat_n(first, extra));
    }
    Ok(trips)
}

/// One room per stop of each trip of a day, on its floor, spread over the floor.
fn stop_rooms(day: usize) -> Result<Vec<Vec<String>>> {
    let (_, seqs) = TABLE2_DAYS.get(day.wrapping_sub(1)).with_context(|| format!("--day must be 1-15, not {day}"))?;
    let mut n = day * 7;
    Ok(seqs
        .split_whitespace()
        .map(|trip| {
            let floors: Vec<&str> = trip.split('-').collect();
            floors[1..floors.len() - 1]
                .iter()
                .map(|f| {
                    n = n * 5 + 3;
                    format!("{f}{:02}", n % 14 + 1)
                })
                .collect()
        })
        .collect())
}

/// Runs `storey demo`.
pub fn run(a: DemoArgs) -> Result<()> {
    let start = Instant::now();
    day_rooms(a.day)?;
    if !(0.0..=1.0).contains(&a.absent_share) {
        bail!("--absent-share {}: must be a share in 0..1", a.absent_share);
    }
    if !(a.absent_timeout.is_finite() && a.absent_timeout > 0.0) {
        bail!("--absent-timeout {}: must be a positive number of seconds", a.absent_timeout);
    }
    if let Some(db) = a.db.as_ref().filter(|p| p.exists()) {
        bail!(
            "--db {}: the file exists; give a new one (the day's robot and parcels are entered into it)",
            db.display()
        );
    }
    let robot = crate::args::robot_config(a.robot.as_deref())?;
    let json_out = a.json;
    let say = |m: &str| {
        if !json_out {
            eprintln!("[{:6.1} s] {m}", start.elapsed().as_secs_f64());
        }
    };
    let map = survey_cached(&cache_dir(&a)?, a.fresh, &mut |m: &str| say(m))?;
    if a.month {
        return month(&a, &map, &robot, start);
    }
    let (json, text, driven) = run_day(&a, a.day, &a.out, &map, robot, &say, start)?;
    if a.json {
        outln!("{json}");
    } else {
        out!("{text}");
    }
    driven
}

/// The month's totals over the days' reports: counts (boardings, parcels, dockings,
/// collisions) as integers, the distance summed, the error weighted by each day's scans.
fn month_totals(days: &[serde_json::Value], seconds: f64) -> serde_json::Value {
    let count = |k: &str| days.iter().map(|d| d[k].as_u64().unwrap_or(0)).sum::<u64>();
    let parcel = |k: &str| days.iter().map(|d| d["parcels"][k].as_u64().unwrap_or(0)).sum::<u64>();
    let scans = count("scans");
    let weighted: f64 =
        days.iter().map(|d| d["mean_err_m"].as_f64().unwrap_or(0.0) * d["scans"].as_f64().unwrap_or(0.0)).sum();
    let (delivered, returned) = (parcel("delivered"), parcel("absent_returned"));
    json!({"boardings": count("boardings"),
        "distance_m": days.iter().map(|d| d["distance_m"].as_f64().unwrap_or(0.0)).sum::<f64>(),
        "parcels": delivered + returned, "parcels_delivered": delivered, "parcels_absent_returned": returned,
        "parcels_lost": parcel("lost"), "parcels_loaded": count("parcels_loaded"),
        "docking_successes": days.iter().filter(|d| d["docking"] == "success").count(),
        "collisions": count("collisions"), "mean_err_m": weighted / scans.max(1) as f64, "days": days.len(),
        "seconds": seconds})
}

/// `--month`: the 15 days, each on its own simulator, on as many threads as the rayon
/// pool has (`--threads`); the table beside the paper's and the totals. The days run on
/// plain threads, not as rayon jobs: a day waiting in a parallel stage with its simulator
/// locked would otherwise steal another day's job onto its own stack (measured: the month
/// stopped, 0 % CPU, within a minute).
fn month(a: &DemoArgs, map: &std::path::Path, robot: &storey_task::RobotConfig, start: Instant) -> Result<()> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let say = |m: &str| {
        if !a.json {
            eprintln!("[{:6.1} s] {m}", start.elapsed().as_secs_f64());
        }
    };
    let next = AtomicUsize::new(1);
    let results = std::sync::Mutex::new(Vec::new());
    let workers = rayon::current_num_threads().clamp(1, TABLE2_DAYS.len());
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| {
                loop {
                    let day = next.fetch_add(1, Ordering::Relaxed);
                    if day > TABLE2_DAYS.len() {
                        break;
                    }
                    let out = a.out.join(format!("day-{day:02}"));
                    let tell = |m: &str| say(&format!("day {day}: {m}"));
                    let r = match run_day(a, day, &out, map, robot.clone(), &tell, Instant::now()) {
                        Ok((json, _, driven)) => (json, driven),
                        Err(e) => (json!({"day": TABLE2_DAYS[day - 1].0, "error": format!("{e:#}")}), Err(e)),
                    };
                    results.lock().unwrap_or_else(|p| p.into_inner()).push((day, r));
                }
            });
        }
    });
    let mut results = results.into_inner().unwrap_or_else(|p| p.into_inner());
    results.sort_by_key(|r| r.0);
    let days: Vec<(serde_json::Value, Result<()>)> = results.into_iter().map(|r| r.1).collect();
    let reports: Vec<serde_json::Value> = days.iter().map(|(d, _)| d.clone()).collect();
    let totals = month_totals(&reports, start.elapsed().as_secs_f64());
    let count = |k: &str| totals[k].as_u64().unwrap_or(0);
    let (delivered, returned, lost) =
        (count("parcels_delivered"), count("parcels_absent_returned"), count("parcels_lost"));
    let (mean_err, successes) = (totals["mean_err_m"].as_f64().unwrap_or(f64::NAN), count("docking_successes"));
    if a.json {
        outln!("{}", json!({"days": reports, "totals": totals}));
    } else {
        outln!(
            "date        mean_err_m (paper)   boardings (paper)  floors                 distance_m (paper)  parcels (paper)  docking"
        );
        for (k, (d, _)) in days.iter().enumerate() {
            let (m, b, dist) = TABLE2_FIGURES[k];
            let handled =
                d["parcels"]["delivered"].as_u64().unwrap_or(0) + d["parcels"]["absent_returned"].as_u64().unwrap_or(0);
            outln!(
                "{}  {:10.4} ({m:.4})  {:9} ({b:5})  {:21}  {:10.1} ({dist:7.1})  {handled:7} ({:5})  {}",
                TABLE2_DAYS[k].0,
                d["mean_err_m"].as_f64().unwrap_or(f64::NAN),
                d["boardings"].as_u64().unwrap_or(0),
                TABLE2_DAYS[k].1,
                d["distance_m"].as_f64().unwrap_or(f64::NAN),
                TABLE2_PARCELS[k],
                d["docking"].as_str().or(d["error"].as_str()).unwrap_or("")
            );
        }
        let paper_b: usize = TABLE2_FIGURES.iter().map(|f| f.1).sum();
        let paper_d: f64 = TABLE2_FIGURES.iter().map(|f| f.2).sum();
        outln!(
            "totals: mean {mean_err:.4} m (paper 0.1513), {} boardings (paper {paper_b}), {:.1} m (paper {paper_d:.1}), {} parcels handled (paper 55): {delivered} delivered, {returned} returned (absent), {lost} lost; docking {successes}/{} (paper 15/15), {} collisions; {:.0} s",
            count("boardings"),
            totals["distance_m"].as_f64().unwrap_or(f64::NAN),
            delivered + returned,
            days.len(),
            count("collisions"),
            start.elapsed().as_secs_f64()
        );
    }
    match days.into_iter().find_map(|(_, r)| r.err()) {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// The id of parcel `i` of trip `k` (0-based) of `day`.
fn parcel_id(day: usize, k: usize, i: usize) -> String {
    format!("D{day:02}-T{}-P{}", k + 1, i + 1)
}

/// Steps until the robot is back in the station after tour `tours` with every message
/// acknowledged. With `restart`, the center is stopped for 15 s while the robot waits at
/// the trip's first door; with `block_gate`, a person stands in the station's entrance for
/// 20 s when the robot approaches it.
fn trip_until_docked(
    d: &mut Harness,
    tours: usize,
    restart: bool,
    block_gate: bool,
    faults: &mut Vec<String>,
    say: &dyn Fn(&str),
) -> Result<()> {
    use storey_task::{DockPhase, TaskState};
    let (mut restarted, mut person): (bool, Option<(usize, f64)>) = (!restart, None);
    let mut at_door: Option<f64> = None;
    let mut state = d.robot.state().kind();
    d.run_tours(tours, 3600.0, |d| {
        let now = d.sim().time;
        if d.robot.state().kind() != state {
            state = d.robot.state().kind();
            if let TaskState::Delivering { parcel, phase: storey_task::DeliveryPhase::AtDoor } = d.robot.state() {
                say(&format!("at the door with {parcel}"));
            }
        }
        if matches!(d.robot.state(), TaskState::Delivering { .. }) {
            at_door.get_or_insert(now);
        }
        if !restarted && at_door.is_some_and(|t| now - t > 1.0) {
            d.desk.as_mut().context("desk")?.restart(now, 15.0)?;
            faults.push(format!("the control center restarted at {now:.0} s (down 15 s)"));
            say("fault: the control center restarts");
            restarted = true;
        }
        let approaching = matches!(d.robot.state(), TaskState::Docking { phase: DockPhase::ApproachFar, .. });
        if block_gate && person.is_none() && approaching {
            let (floor, gate) = {
                let sim = d.sim();
                let k = sim.robot.as_ref().map_or(0, |r| r.floor);
                (k, sim.world.dock.as_ref().map(|k| k.gate))
            };
            if let Some(g) = gate {
                let i = d.sim_mut().add_person(floor, g);
                person = Some((i, now));
                faults.push(format!("a person in the station's entrance at {now:.0} s for 20 s"));
                say("fault: a person stands in the station's entrance");
            }
        }
        if let Some((i, since)) = person
            && now - since >= 20.0
        {
            // ... and steps aside into a corner of the bay.
            let corner = {
                let sim = d.sim();
                sim.world.dock.as_ref().map(|k| aside(k.rect, k.gate, [k.pose[0], k.pose[1]]))
            };
            if let Some(c) = corner {
                d.sim_mut().people[i].position = c;
            }
            person = Some((i, f64::INFINITY));
        }
        Ok(())
    })
}

/// The corner of the bay `rect` farthest from the gate and the docking point, 0.4 m in.
fn aside(rect: [f64; 4], gate: [f64; 2], dock: [f64; 2]) -> [f64; 2] {
    let corners = [
        [rect[0] + 0.4, rect[1] + 0.4],
        [rect[2] - 0.4, rect[1] + 0.4],
        [rect[0] + 0.4, rect[3] - 0.4],
        [rect[2] - 0.4, rect[3] - 0.4],
    ];
    let d = |c: &[f64; 2], p: [f64; 2]| (c[0] - p[0]).hypot(c[1] - p[1]);
    corners.into_iter().max_by(|a, b| d(a, gate).min(d(a, dock)).total_cmp(&d(b, gate).min(d(b, dock)))).unwrap_or(gate)
}

/// One day on its own simulator: its JSON object, its text report and how the driving
/// ended (the figures are measured either way).
fn run_day(
    a: &DemoArgs,
    day: usize,
    out: &std::path::Path,
    map: &std::path::Path,
    robot: storey_task::RobotConfig,
    say: &dyn Fn(&str),
    start: Instant,
) -> Result<(serde_json::Value, String, Result<()>)> {
    use std::fmt::Write as _;
    let trips = day_rooms(day)?;
    let map = map.to_path_buf();
    let sim = Sim::new(BuildingSpec::builtin("B").context("built-in building B")?);
    // The OS1's 512 × 10 Hz mode (as the ride and delivery tests): the sweep is voxelised
    // at 0.25 m for registration either way, and a day costs a fifth less than at 1024.
    let options = HarnessOptions { lidar: LidarModel::os1_64(512), robot, ..HarnessOptions::default() };
    let mut d = Harness::new(sim, &map, options)?;
    // Docked at the station, turned for loading (Table 1's state 5).
    let dock_yaw = d.sim().world.dock.as_ref().map_or(0.0, |k| k.pose[2]) + std::f64::consts::PI;
    d.start_at("dock", dock_yaw)?;
    d.robot.start_docked()?;
    if let Some(path) = a.record.record.as_ref().filter(|_| !a.month) {
        d.record_to(path, a.record.options(5))?;
    }
    say(&format!("day {} ({}): trips {:?}", day, TABLE2_DAYS[day - 1].0, trips));
    // The control center, in process with its real database and HTTP server.
    let plans = match a.serve {
        Some(_) => storey::desk::floor_plans(&Bundle::load(&map)?)?,
        None => Vec::new(),
    };
    let options = DeskOptions {
        db: a.db.clone(),
        listen: a.serve.unwrap_or(std::net::SocketAddr::from(([127, 0, 0, 1], 0))),
        absent_timeout_s: a.absent_timeout,
        seed: day as u64,
        absent_share: a.absent_share,
        ..DeskOptions::default()
    };
    let mut desk = Desk::start(d.robot.graph(), "dock", plans, options).context("the control center")?;
    if a.serve.is_some() {
        eprintln!(
            "control center at {} (database {}); dashboard: {}/dashboard?token={}",
            desk.url(),
            desk.db().display(),
            desk.url(),
            desk.operator_token
        );
    }
    let mut faults: Vec<String> = Vec::new();
    if a.faults
        && let Some(first) = trips.first().and_then(|t| t.first())
    {
        desk.force(&parcel_id(day, 0, 0), Answer::Silent);
        faults.push(format!("the recipient of {} in {first} does not answer", parcel_id(day, 0, 0)));
        say(&format!("fault: the recipient in {first} does not answer"));
    }
    d.attach_desk(desk);
    // Each trip: the parcels arrive at the station (the operator enters them), the
    // manipulator loads them, the robot reports its departure, leaves by the markers with
    // the tour the center planned, delivers, returns and docks by the markers.
    let mut docked = 0usize;
    let driven = (|| {
        for (k, trip) in trips.iter().enumerate() {
            let now = d.sim().time;
            for (i, room) in trip.iter().enumerate() {
                let id = parcel_id(day, k, i);
                d.desk
                    .as_mut()
                    .context("desk")?
                    .add_parcel(&id, room, now)
                    .with_context(|| format!("entering parcel {id} for {room} at the control center"))?;
            }
            d.queue_parcels(trip.len());
            if a.faults {
                d.with_service(|s| s.inject(storey_elevator::Fault::CancelNextCall))?;
                faults.push(format!("trip {}: the first elevator call cancelled", k + 1));
            }
            say(&format!("trip {}: {} parcels for {:?}", k + 1, trip.len(), trip));
            let last = k + 1 == trips.len();
            trip_until_docked(&mut d, k + 1, a.faults && k == 0, a.faults && last, &mut faults, say)?;
            docked += 1;
        }
        anyhow::Ok(())
    })();
    // `success`, or the docking's failure, or the state the day stopped in before it.
    let docking = match (&driven, d.robot.state()) {
        (Ok(()), _) => "success".to_owned(),
        (Err(_), storey_task::TaskState::Blocked { reason: storey_task::BlockReason::Dock(f), .. }) => {
            format!("{f:?}")
        }
        (Err(_), state) => format!("not reached ({:?})", state.kind()),
    };
    // A run that failed part way is still recorded up to where it failed.
    if let Some(w) = d.finish_recording()? {
        a.record.report(&w);
    }
    if let Err(e) = &driven {
        say(&format!("error: {e:#}"));
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let bundle = Bundle::load(&map)?;
    let mut floors = Vec::new();
    let names: Vec<String> = d.sim().world.floors.iter().map(|f| f.name.clone()).collect();
    for (k, name) in names.iter().enumerate() {
        let here: Vec<_> = d.samples.iter().filter(|s| s.floor == k).collect();
        if here.is_empty() {
            continue;
        }
        let s = stats(here.iter().copied());
        let truth: Vec<[f64; 2]> = here.iter().map(|s| [s.truth[0], s.truth[1]]).collect();
        let est: Vec<[f64; 2]> = here.iter().map(|s| [s.estimate[0], s.estimate[1]]).collect();
        let cloud = bundle.floor_cloud(name)?.unwrap_or_default();
        let img = render_floor_tracks(&bundle.graph, k, &cloud, &[(&truth, [20, 160, 60]), (&est, [210, 30, 30])]);
        let png = out.join(format!("floor_{name}.png"));
        storey_cloud::write_atomic(&png, &png_bytes(&img)?).with_context(|| format!("writing {}", png.display()))?;
        floors.push((name.clone(), d.distance_m[k], s, png));
    }
    let all = stats(d.samples.iter());
    let lost = d.samples.iter().any(|s| s.lost);
    // Registered sweeps only (in a car and in the station the pose is odometry's).
    let loc_ms: Vec<f64> = d.samples.iter().map(|s| s.times.total()).filter(|&t| t > 0.0).collect();
    let median = quantile(&loc_ms, 0.5);
    let stage_s = |f: fn(&storey_localize::StageTimes) -> f64| d.samples.iter().map(|s| f(&s.times)).sum::<f64>() / 1e3;
    let (step_median, step_p99) = (quantile(&d.step_ms, 0.5), quantile(&d.step_ms, 0.99));
    let collisions = d.sim().robot.as_ref().map_or(0, |r| r.collisions);
    let with_people = d.sim().robot.as_ref().map_or(0, |r| r.contacts.iter().filter(|c| c.person).count());
    let distance: f64 = d.distance_m.iter().sum();
    let loaded: usize = d.station.loads.iter().map(|l| l.1).sum();
    let tally = match &d.desk {
        Some(k) => k.tally()?,
        None => storey::desk::ParcelTally::default(),
    };
    let center_log: Vec<_> =
        d.desk.as_ref().map_or(Vec::new(), |k| k.log.iter().map(|(t, m)| json!({"time_s": t, "what": m})).collect());
    let contacts: Vec<_> = d.sim().robot.as_ref().map_or(Vec::new(), |r| {
        r.contacts
            .iter()
            .map(|c| {
                let floor = d.sim().world.spec.floors.get(c.floor).map_or(String::new(), |f| f.name.clone());
                json!({"time_s": c.time, "floor": floor, "position": c.position, "person": c.person})
            })
            .collect()
    });
    let fl: Vec<_> = floors
        .iter()
        .map(|(name, dist, s, _)| {
            json!({"name": name, "distance_m": dist, "scans": s.scans, "mean_err_m": s.mean_m,
                   "max_err_m": s.max_m, "rms_err_m": s.rms_m, "failures": s.failures, "recoveries": s.recoveries})
        })
        .collect();
    let sim_s = d.sim().time;
    let value = json!({"day": TABLE2_DAYS[day - 1].0, "floors": fl, "scans": all.scans, "scans_registered": loc_ms.len(), "mean_err_m": all.mean_m,
           "max_err_m": all.max_m, "yaw_mean_err_deg": all.yaw_mean_deg, "lost": lost, "distance_m": distance,
           "elevator_rides": d.rides, "boardings": d.rides, "docking": docking,
           "dockings": {"trips": trips.len(), "docked": docked, "loads": d.station.loads.len()},
           "parcels_loaded": loaded, "sim_time_s": sim_s,
           "parcels": {"delivered": tally.delivered, "absent_returned": tally.absent_returned, "lost": tally.lost},
           "faults": faults, "center_log": center_log,
           "paper": paper_day(day).map(|p| json!({"mean_err_m": p.mean_err_m, "boardings": p.boardings, "distance_m": p.distance_m, "parcels": TABLE2_PARCELS[day - 1]})),
           "collisions": collisions, "collisions_with_people": with_people, "contacts": contacts,
           "simulated_s": sim_s,
           "timing": {"localization_median_ms": median, "step_median_ms": step_median,
                      "robot_s": d.step_ms.iter().sum::<f64>() / 1e3, "cast_s": d.cast_s,
                      "localization_s": {"preprocess": stage_s(|t| t.preprocess), "odometry": stage_s(|t| t.odometry),
                                         "window": stage_s(|t| t.window), "registration": stage_s(|t| t.registration),
                                         "recovery": stage_s(|t| t.recovery)},
                      "camera_s": d.camera_s, "camera_images": d.images,
                      "step_p99_ms": step_p99, "seconds": start.elapsed().as_secs_f64()}});
    let pictures: Vec<String> =
        floors.iter().filter_map(|f| f.3.file_name().map(|n| n.to_string_lossy().into_owned())).collect();
    let report = day_report(day, &d, json_summary(&value), &pictures);
    let report_path = out.join("report.html");
    storey_cloud::write_atomic(&report_path, report.as_bytes())
        .with_context(|| format!("writing {}", report_path.display()))?;
    let mut t = String::new();
    let (date, _) = TABLE2_DAYS[day - 1];
    writeln!(t, "day {day} ({date}), {distance:.1} m driven, {collisions} collisions ({with_people} with people)")?;
    writeln!(t, "floor  distance_m  scans  mean_err_m  max_err_m  rms_err_m  failures  recoveries")?;
    for (name, dist, s, _) in &floors {
        writeln!(
            t,
            "{name:>5}  {dist:10.1}  {:5}  {:10.4}  {:9.4}  {:9.4}  {:8}  {:10}",
            s.scans, s.mean_m, s.max_m, s.rms_m, s.failures, s.recoveries
        )?;
    }
    writeln!(
        t,
        "overall: mean {:.4} m, max {:.4} m, yaw mean {:.3}°, lost {lost}, {} elevator boardings, {loaded} parcels loaded: {} delivered, {} returned (recipient absent), {} lost; docking {docking} ({docked} of {} trips docked by the markers)",
        all.mean_m,
        all.max_m,
        all.yaw_mean_deg,
        d.rides,
        tally.delivered,
        tally.absent_returned,
        tally.lost,
        trips.len()
    )?;
    for f in &faults {
        writeln!(t, "fault: {f}")?;
    }
    if let Some(p) = paper_day(day) {
        writeln!(
            t,
            "paper, Table 2 ({date}): mean {:.4} m, {} boardings, {:.1} m (measured in building B; ours is its simulation)",
            p.mean_err_m, p.boardings, p.distance_m
        )?;
    }
    writeln!(
        t,
        "Robot::step median {step_median:.1} ms, p99 {step_p99:.1} ms (localization median {median:.1} ms); trajectories (green truth, red estimate) and report.html in {}; {:.0} s",
        out.display(),
        start.elapsed().as_secs_f64()
    )?;
    Ok((value, t, driven))
}

/// The table rows of a day's JSON object beside the paper's.
fn json_summary(v: &serde_json::Value) -> Vec<crate::report::Row> {
    use crate::report::Row;
    let p = &v["paper"];
    let f = |x: &serde_json::Value, d: usize| x.as_f64().map_or(String::new(), |x| format!("{x:.d$}"));
    let parcels = &v["parcels"];
    vec![
        Row {
            what: "date".into(),
            ours: v["day"].as_str().unwrap_or("").into(),
            paper: v["day"].as_str().unwrap_or("").into(),
        },
        Row { what: "mean localization error (m)".into(), ours: f(&v["mean_err_m"], 4), paper: f(&p["mean_err_m"], 4) },
        Row { what: "elevator boardings".into(), ours: f(&v["boardings"], 0), paper: f(&p["boardings"], 0) },
        Row { what: "daily distance (m)".into(), ours: f(&v["distance_m"], 1), paper: f(&p["distance_m"], 2) },
        Row {
            what: "parcels delivered / returned (absent) / lost".into(),
            ours: format!("{} / {} / {}", parcels["delivered"], parcels["absent_returned"], parcels["lost"]),
            paper: String::new(),
        },
        Row { what: "docking".into(), ours: v["docking"].as_str().unwrap_or("").into(), paper: "success".into() },
        Row { what: "collisions".into(), ours: f(&v["collisions"], 0), paper: String::new() },
        Row { what: "simulated time (s)".into(), ours: f(&v["sim_time_s"], 0), paper: String::new() },
    ]
}

/// A day's `report.html`: the table, the error along the day, the speed, the time per task.
fn day_report(day: usize, d: &Harness, rows: Vec<crate::report::Row>, pictures: &[String]) -> String {
    use storey_task::{RobotEvent, StateKind};
    let error: Vec<(f64, f64)> = d.samples.iter().map(|s| (s.time, s.err_m)).collect();
    let speed: Vec<(f64, f64)> = d
        .samples
        .windows(2)
        .filter(|w| w[0].floor == w[1].floor && w[1].time > w[0].time)
        .map(|w| {
            let step = (w[1].truth[0] - w[0].truth[0]).hypot(w[1].truth[1] - w[0].truth[1]);
            (w[1].time, step / (w[1].time - w[0].time))
        })
        .collect();
    // Time in each task: from each transition to the next (the last until the day's end).
    let task = |k: StateKind| match k {
        StateKind::Driving | StateKind::Arrived => "driving",
        StateKind::Elevator(_) => "elevator",
        StateKind::Delivering(_) => "delivering",
        StateKind::Docking(_) => "docking",
        StateKind::Idle => "idle",
        StateKind::Blocked => "blocked",
        StateKind::Lost => "lost",
    };
    let changes: Vec<(f64, StateKind)> = d
        .transitions
        .iter()
        .filter_map(|(t, e)| match e {
            RobotEvent::Transition { to, .. } => Some((*t, *to)),
            _ => None,
        })
        .collect();
    let end = d.sim().time;
    let mut tasks: Vec<(String, f64)> = Vec::new();
    for (i, (t, k)) in changes.iter().enumerate() {
        let until = changes.get(i + 1).map_or(end, |n| n.0);
        let name = task(*k);
        match tasks.iter_mut().find(|x| x.0 == name) {
            Some(x) => x.1 += until - t,
            None => tasks.push((name.to_owned(), until - t)),
        }
    }
    let r = crate::report::Report {
        title: format!("storey demo: day {day} ({})", TABLE2_DAYS[day - 1].0),
        rows,
        error: &error,
        speed: &speed,
        tasks: &tasks,
        pictures,
    };
    crate::report::html(&r)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The month's counts are integers in its JSON (they were summed as floats: `80.0`
    /// boardings), summed from the days; the error is weighted by each day's scans.
    #[test]
    fn the_months_totals_count_in_integers_and_weigh_the_error_by_scans() {
        let day = |b: u64, d: u64, scans: u64, err: f64, docking: &str| {
            json!({"boardings": b, "distance_m": 10.5, "scans": scans, "mean_err_m": err, "collisions": 0,
                "parcels_loaded": d + 1, "docking": docking,
                "parcels": {"delivered": d, "absent_returned": 1, "lost": 0}})
        };
        let t = month_totals(&[day(5, 3, 100, 0.02, "success"), day(9, 2, 300, 0.04, "failed")], 1.0);
        assert_eq!(t["boardings"], json!(14));
        assert!(t["boardings"].is_u64() && t["parcels"].is_u64() && t["collisions"].is_u64());
        assert_eq!((t["parcels"].as_u64(), t["parcels_loaded"].as_u64()), (Some(7), Some(7)));
        assert_eq!(t["docking_successes"], json!(1));
        assert!((t["mean_err_m"].as_f64().unwrap() - 0.035).abs() < 1e-12);
        assert!((t["distance_m"].as_f64().unwrap() - 21.0).abs() < 1e-12);
    }

    #[test]
    fn every_day_of_table2_maps_to_rooms_of_building_b() {
        let world = storey_sim::World::new(BuildingSpec::builtin("B").expect("B"));
        let rooms: Vec<&str> = world.floors.iter().flat_map(|f| f.rooms.iter().map(|r| r.number.as_str())).collect();
        for day in 1..=15 {
            let trips = day_rooms(day).expect("day");
            let (_, seqs) = TABLE2_DAYS[day - 1];
            assert_eq!(trips.len(), seqs.split_whitespace().count());
            assert_eq!(trips.iter().map(Vec::len).sum::<usize>(), TABLE2_PARCELS[day - 1], "day {day}");
            for (trip, seq) in trips.iter().zip(seqs.split_whitespace()) {
                let floors: Vec<&str> = seq.split('-').collect();
                // One room per stop (a second parcel goes to a room already visited).
                let mut stops: Vec<&String> = Vec::new();
                for r in trip {
                    if !stops.contains(&r) {
                        stops.push(r);
                    }
                }
                assert_eq!(stops.len(), floors.len() - 2, "day {day}: {trip:?} for {seq}");
                for (room, floor) in stops.iter().zip(&floors[1..]) {
                    assert!(room.starts_with(floor), "day {day}: {room} not on floor {floor}");
                    assert!(rooms.contains(&room.as_str()), "day {day}: no room {room} in building B");
                }
            }
        }
        assert!(day_rooms(0).is_err() && day_rooms(16).is_err());
        // The month's 55 parcels (Table 2's `parcels_delivered`).
        assert_eq!(TABLE2_PARCELS.iter().sum::<usize>(), 55);
        assert_eq!(paper_day(1).map(|p| p.boardings), Some(5));
    }
}
