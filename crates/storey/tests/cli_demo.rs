//! `storey demo` end to end on Table 2's shortest day (Nov 24: 8-2-8, one parcel, two
//! boardings; from the dock and back into it by the markers): the figures it prints against bounds from the simulator's truth and the
//! paper, the per-floor pictures, and the same JSON on two threads and on one (apart from
//! the wall-clock figures under `timing`); then with `--faults`: no parcel lost.

mod common;
use common::storey;

fn demo(data: &std::path::Path, out: &std::path::Path, threads: &str, extra: &[&str]) -> serde_json::Value {
    let (d, o) = (data.to_str().expect("utf-8"), out.to_str().expect("utf-8"));
    let mut args = vec!["--threads", threads, "demo", "--day", "15", "--data", d, "--out", o, "--json"];
    args.extend_from_slice(extra);
    let r = storey(&args);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    serde_json::from_slice(&r.stdout).expect("one JSON object")
}

#[test]
fn the_shortest_day_of_table_2_is_measured_and_reproducible() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (data, out) = (dir.path().join("cache"), dir.path().join("png"));
    let mut two = demo(&data, &out, "2", &[]);
    assert_eq!(two["day"], "2023-11-24");
    // The robot rode as often as the paper's robot that day, and back to the dock.
    assert_eq!(two["elevator_rides"], two["paper"]["boardings"]);
    assert_eq!(two["elevator_rides"], 2);
    assert_eq!(two["lost"], false);
    // It left the station and came back into it by the markers, loaded once.
    assert_eq!(two["docking"], "success");
    assert_eq!(two["dockings"], serde_json::json!({"trips": 1, "docked": 1, "loads": 1}));
    assert_eq!(two["boardings"], two["elevator_rides"]);
    let (mean, max) = (two["mean_err_m"].as_f64().unwrap(), two["max_err_m"].as_f64().unwrap());
    assert!(mean <= 0.05 && max <= 0.25, "localization mean {mean} m, max {max} m against the truth");
    let floors: Vec<&str> = two["floors"].as_array().unwrap().iter().map(|f| f["name"].as_str().unwrap()).collect();
    assert_eq!(floors, ["2", "8"]);
    let per_floor: f64 = two["floors"].as_array().unwrap().iter().map(|f| f["distance_m"].as_f64().unwrap()).sum();
    let distance = two["distance_m"].as_f64().unwrap();
    assert!((per_floor - distance).abs() < 1e-6 && distance > 50.0, "{distance} m, floors sum to {per_floor}");
    assert_eq!(two["contacts"].as_array().unwrap().len() as u64, two["collisions"].as_u64().unwrap());
    assert_eq!(two["collisions"], 0, "the base touched something: {}", two["contacts"]);
    for f in floors {
        let png = std::fs::read(out.join(format!("floor_{f}.png"))).expect("a picture per floor");
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    }
    // The parcel went through the control center: delivered, the day's report written.
    assert_eq!(two["parcels"], serde_json::json!({"delivered": 1, "absent_returned": 0, "lost": 0}));
    assert_eq!(two["paper"]["parcels"], 1);
    let report = std::fs::read_to_string(out.join("report.html")).expect("report.html");
    assert!(report.contains("<table id=table2>") && report.matches("<polyline").count() == 2, "{report}");
    let step = two["timing"]["step_median_ms"].as_f64().unwrap();
    assert!(step > 0.0, "the step times are measured");
    // One thread, recorded: the same day to the bit, apart from the wall clock.
    let mcap = dir.path().join("day.mcap");
    let mut one = demo(&data, &out, "1", &["--record", mcap.to_str().expect("utf-8")]);
    two.as_object_mut().unwrap().remove("timing");
    one.as_object_mut().unwrap().remove("timing");
    assert_eq!(one, two, "one thread (recording) and two differ");
    let head = std::fs::read(&mcap).expect("the recording");
    assert!(head.starts_with(b"\x89MCAP0\r\n") && head.ends_with(b"\x89MCAP0\r\n"), "a complete MCAP file");
    faults_lose_no_parcel(&data, dir.path());
}

/// The same day with `--faults` (on the survey cache in `data`).
fn faults_lose_no_parcel(data: &std::path::Path, dir: &std::path::Path) {
    let (out, db) = (dir.join("faults"), dir.join("center.sqlite"));
    let day = demo(data, &out, "2", &["--faults", "--db", db.to_str().expect("utf-8")]);
    // The day's one recipient does not answer: the parcel comes back and is returned; the
    // elevator call cancelled, the center restarted, the station's entrance blocked.
    assert_eq!(day["parcels"], serde_json::json!({"delivered": 0, "absent_returned": 1, "lost": 0}), "{day}");
    assert_eq!(day["faults"].as_array().map(Vec::len), Some(4), "{}", day["faults"]);
    assert_eq!(day["docking"], "success");
    assert_eq!(day["boardings"], 2);
    assert_eq!(day["collisions"], 0);
    // The center's own record (the --db file): arrived, absent, returned, each once.
    let store = storey_center::store::SqliteStore::open(&db).expect("the database");
    let audit = storey_center::store::Store::audit(&store, 0).expect("audit");
    for to in ["en_route", "arrived", "absent", "returned"] {
        let n = audit.iter().filter(|e| e.entity == "parcel" && e.to == to).count();
        assert_eq!(n, 1, "{to}: {audit:?}");
    }
    assert!(audit.iter().any(|e| e.to == "absent" && e.cause == "absent timeout"), "{audit:?}");
    // Bad input names the flag: a share above 1, a database that exists (its robot and
    // parcels would collide with the day's).
    let r = storey(&["demo", "--day", "15", "--absent-share", "2"]);
    assert!(!r.status.success() && String::from_utf8_lossy(&r.stderr).contains("--absent-share"));
    let r = storey(&["demo", "--day", "15", "--db", db.to_str().expect("utf-8")]);
    assert!(!r.status.success() && String::from_utf8_lossy(&r.stderr).contains("the file exists"));
}

/// `--serve`: the control center's dashboard and API answer on the given address while the
/// day runs (the page, a floor plan, the day's parcel listed, the token required), and the
/// day ends as without it.
#[test]
fn the_dashboard_can_be_opened_while_the_day_runs() {
    use std::io::{BufRead, BufReader};
    let dir = tempfile::tempdir().expect("temp dir");
    let (data, out) = (dir.path().join("cache"), dir.path().join("out"));
    let args = ["--threads", "2", "demo", "--day", "15", "--serve", "127.0.0.1:0", "--json"];
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_storey"))
        .args(args)
        .args(["--data", data.to_str().expect("utf-8"), "--out", out.to_str().expect("utf-8")])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("storey demo starts");
    let stdout = child.stdout.take().expect("stdout");
    let json = std::thread::spawn(move || std::io::read_to_string(stdout).expect("stdout"));
    let mut lines = BufReader::new(child.stderr.take().expect("stderr")).lines();
    let mut child = common::Proc(child);
    // "control center at URL (database FILE); dashboard: URL/dashboard?token=T"
    let dashboard = lines
        .by_ref()
        .map_while(Result::ok)
        .find_map(|l| l.split("dashboard: ").nth(1).map(str::to_string))
        .expect("the dashboard's address on stderr");
    let (url, token) = dashboard.split_once("/dashboard?token=").expect("url and token");
    let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
    let mut page = agent.get(&dashboard).call().expect("the dashboard");
    assert_eq!(page.status().as_u16(), 200);
    let html = page.body_mut().read_to_string().expect("html");
    assert!(html.contains("<title>storey control center</title>"), "the dashboard page: {html}");
    // The floor plans the dashboard draws the robot on.
    let mut plan = agent.get(format!("{url}/plans/8?token={token}")).call().expect("a floor plan");
    assert_eq!(plan.status().as_u16(), 200);
    assert!(plan.body_mut().read_to_vec().expect("png").starts_with(b"\x89PNG"), "floor 8's plan, a PNG");
    // The day's parcel is entered before the robot leaves: wait for it in the API.
    let auth = format!("Bearer {token}");
    let mut listed = String::new();
    for _ in 0..600 {
        let mut r = agent.get(format!("{url}/api/parcels")).header("Authorization", &auth).call().expect("parcels");
        assert_eq!(r.status().as_u16(), 200);
        listed = r.body_mut().read_to_string().expect("json");
        if listed.contains("D15-T1-P1") {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    assert!(listed.contains("D15-T1-P1"), "the day's parcel is not listed: {listed}");
    let anonymous = agent.get(format!("{url}/api/parcels")).call().expect("parcels");
    assert_eq!(anonymous.status().as_u16(), 401, "the operator API without the token");
    // The rest of stderr drained, so the day never blocks on a full pipe.
    let drain = std::thread::spawn(move || lines.map_while(Result::ok).count());
    let status = child.0.wait().expect("the day ends");
    assert!(status.success(), "storey demo --serve failed");
    drain.join().expect("stderr");
    let day: serde_json::Value = serde_json::from_str(&json.join().expect("stdout")).expect("one JSON object");
    assert_eq!(day["parcels"], serde_json::json!({"delivered": 1, "absent_returned": 0, "lost": 0}), "{day}");
    assert_eq!(day["docking"], "success");
}
