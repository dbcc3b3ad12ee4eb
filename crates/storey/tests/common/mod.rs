//! What the CLI tests share: running the built binary, and a child process that ends
//! with the test.

use std::process::{Child, Command, Output};

/// Runs `storey` with `args` and returns its output.
#[allow(dead_code)]
pub fn storey(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_storey")).args(args).output().expect("run storey")
}

/// A child process killed and reaped when the test lets go of it (a failed assertion too).
#[allow(dead_code)]
pub struct Proc(pub Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `storey elevator serve` as a child process and its stdout, kept open while it runs.
#[allow(dead_code)]
pub struct Served(pub Proc, pub std::io::BufReader<std::process::ChildStdout>);

/// Starts `storey elevator serve --listen 127.0.0.1:0 --client-secret s3 EXTRA…`; returns it,
/// its URL and its start-up text up to the `ride:` line.
#[allow(dead_code)]
pub fn serve(extra: &[&str]) -> (Served, String, String) {
    use std::io::BufRead;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_storey"))
        .args(["elevator", "serve", "--listen", "127.0.0.1:0", "--client-secret", "s3"])
        .args(extra)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("storey elevator serve starts");
    let mut text = String::new();
    // The pipe stays open (in `Served`) while the server runs.
    let mut out = std::io::BufReader::new(child.stdout.take().expect("piped stdout"));
    while !text.contains("\nride: ") {
        if out.read_line(&mut text).expect("the server's stdout") == 0 {
            break;
        }
    }
    let url = text.split_whitespace().find(|w| w.starts_with("http://")).expect("the URL is printed").to_string();
    (Served(Proc(child), out), url, text)
}

/// The building with two elevator banks (`crates/sim/buildings/two-banks.toml`).
#[allow(dead_code)]
pub const TWO_BANKS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../sim/buildings/two-banks.toml");

/// Building `name` (built-in `A` or `B`, or [`TWO_BANKS`]) surveyed and stacked once per
/// test binary: the map bundle's folder (with the survey's `truth.json`). It lives under cargo's
/// `CARGO_TARGET_TMPDIR` as `surveyed-NAME-PID` (a static is never dropped, so the folder
/// outlives the process); each new one removes those of processes that have ended, so
/// test runs do not pile surveys up.
#[allow(dead_code)]
pub fn surveyed(name: &str) -> &'static std::path::Path {
    use std::path::PathBuf;
    use std::sync::OnceLock;
    static A: OnceLock<PathBuf> = OnceLock::new();
    static B: OnceLock<PathBuf> = OnceLock::new();
    static TWO: OnceLock<PathBuf> = OnceLock::new();
    let (cell, key) = match name {
        "A" => (&A, "A"),
        TWO_BANKS => (&TWO, "two-banks"),
        "B" => (&B, "B"),
        other => panic!("no survey cell for building {other}: A, B or TWO_BANKS"),
    };
    cell.get_or_init(|| {
        let root = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"));
        // Which processes live is read from /proc (Linux); elsewhere nothing is removed.
        let procfs = std::path::Path::new("/proc/self").exists();
        for entry in std::fs::read_dir(root).into_iter().flatten().flatten().filter(|_| procfs) {
            let file = entry.file_name();
            let pid = file.to_str().and_then(|f| f.strip_prefix("surveyed-")).and_then(|f| f.rsplit_once('-'));
            if let Some((_, pid)) = pid
                && pid.parse::<u32>().is_ok()
                && !std::path::Path::new("/proc").join(pid).exists()
            {
                let _ = std::fs::remove_dir_all(entry.path());
            }
        }
        let dir = root.join(format!("surveyed-{key}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("survey folder");
        let spec = storey_sim::BuildingSpec::resolve(name).expect("building");
        storey_sim::survey(spec, &dir, &storey_sim::SurveyOptions::default(), &mut |_| {}).expect("survey");
        let mut bundle = storey_map::Bundle::load(&dir).expect("bundle");
        let stacks = bundle.build(&storey_map::StackOptions::default(), 0.2).expect("stack");
        assert!(stacks.iter().all(|s| s.warning.is_none()), "{stacks:?}");
        dir
    })
}

/// A map bundle of the real Ouster recording's first frame (in `data`, the shared
/// lidar-ouster folder), made under `tmp`: the example floor graph (floor "2"), its cloud
/// the first frame decoded by `storey cloud from-pcap` and deskewed to its sweep start at
/// the platform's 2.49 m/s (the data README), as a survey's SLAM would store it.
#[allow(dead_code)]
pub fn first_frame_map(data: &std::path::Path, tmp: &std::path::Path) -> std::path::PathBuf {
    let pcap = data.join("OS-1-128_v2.3.0_1024x10_lb_n3.pcap");
    let meta = data.join("OS-1-128_v2.3.0_1024x10.json");
    let frames = tmp.join("frames");
    let out = storey(&[
        "cloud",
        "from-pcap",
        pcap.to_str().expect("utf-8"),
        "--metadata",
        meta.to_str().expect("utf-8"),
        "--out",
        frames.to_str().expect("utf-8"),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let map = tmp.join("map");
    let osm = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/example-floor.osm");
    assert!(storey(&["map", "import-osm", osm, map.to_str().expect("utf-8")]).status.success());
    let first = storey_cloud::read(&frames.join("frame_001795.pcd")).expect("frame");
    let t = first.field_f32("t").expect("t field");
    let twist = storey_localize::Twist { v: nalgebra::Vector3::new(2.49, 0.0, 0.0), w: nalgebra::Vector3::zeros() };
    let (deskewed, ok) = storey_localize::deskew(first.points(), t, &twist, 0.0);
    assert!(ok);
    let cloud = storey_cloud::PointCloud::from_points(storey_cloud::voxel_downsample(&deskewed, 0.1).expect("voxel"));
    storey_cloud::write(&map.join("scene.pcd"), &cloud, storey_cloud::Encoding::Binary).expect("write");
    let manifest = map.join("storey-map.toml");
    let text = std::fs::read_to_string(&manifest)
        .expect("manifest")
        .replace("elevation_m = 7.0", "elevation_m = 7.0\ncloud = \"scene.pcd\"");
    std::fs::write(&manifest, text).expect("manifest");
    map
}
