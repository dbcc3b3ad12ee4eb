//! Survey maps: what independent SLAM runs (one per floor, as with LeGO-LOAM in the paper)
//! and a person placing base nodes in JOSM would produce. Each floor's cloud is in its own
//! frame `M_k` (a random yaw and offset in the plane; z = 0 at the floor), accumulated
//! from noisy scans along a drive over every corridor, into every doorway's front and the
//! stairwell landing, with a small random-walk drift like a SLAM run's. The graph's nodes
//! are placed in each `M_k` with a person's few-centimetre error.

use crate::error::{Error, Result};
use crate::graph::DOOR_STANDOFF_M;
use crate::rng::Rng;
use crate::sensors::{LidarModel, cast_lidar};
use crate::sim::Sim;
use crate::spec::BuildingSpec;
use crate::world::doorway;
use nalgebra::{Isometry3, Point3};
use std::path::{Path, PathBuf};
use storey_cloud::pose::planar;
use storey_map::{
    FloorEntry, Graph, MANIFEST, Manifest, NodeKind, Projection, ProjectionEntry, osm_from_graph, write_osm,
};

/// Survey settings.
#[derive(Clone, Debug, PartialEq)]
pub struct SurveyOptions {
    /// The LiDAR used.
    pub lidar: LidarModel,
    /// Distance between scans along the path (m).
    pub step_m: f64,
    /// Voxel of the written maps (m).
    pub voxel_m: f32,
    /// Largest offset of a floor's frame from the building frame (m).
    pub max_offset_m: f64,
    /// SLAM drift: random-walk standard deviation per metre driven (m, and rad).
    pub drift_per_m: [f64; 2],
    /// Node placement error, 1σ (m).
    pub node_sigma_m: f64,
    /// Seed of the frames, drift and node errors.
    pub seed: u64,
}

impl Default for SurveyOptions {
    fn default() -> Self {
        SurveyOptions {
            lidar: LidarModel::os1_64(512),
            step_m: 0.75,
            voxel_m: 0.1,
            max_offset_m: 15.0,
            drift_per_m: [0.001, 0.0001],
            node_sigma_m: 0.02,
            seed: 1,
        }
    }
}

/// What a survey wrote.
#[derive(Clone, Debug)]
pub struct SurveyReport {
    /// The folder.
    pub dir: PathBuf,
    /// Per floor: name, true `T_B←M_k`, scans, map points, path length (m).
    pub floors: Vec<(String, Isometry3<f64>, usize, usize, f64)>,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |e| Error::Io { path: path.to_owned(), message: e.to_string() }
}

/// The poses `[x, y, yaw]` of a drive over floor `k`'s graph (every edge, depth first,
/// out and back; elevator cars skipped) plus the stairwell landings, every `step` metres.
pub fn survey_path(sim: &Sim, k: usize, step: f64) -> Vec<[f64; 3]> {
    let g = &sim.graph;
    let on: Vec<usize> = (0..g.nodes.len())
        .filter(|&i| g.nodes[i].floor.0 as usize == k && !matches!(g.nodes[i].kind, NodeKind::Elevator { .. }))
        .collect();
    let Some(&start) = on.first() else { return Vec::new() };
    let inc = g.incidence();
    let mut visited = vec![false; g.nodes.len()];
    let mut stops: Vec<[f64; 2]> = Vec::new();
    fn dfs(g: &Graph, inc: &[Vec<usize>], n: usize, visited: &mut [bool], out: &mut Vec<[f64; 2]>) {
        visited[n] = true;
        out.push(g.nodes[n].position);
        for &e in &inc[n] {
            let m = if g.edges[e].from == n { g.edges[e].to } else { g.edges[e].from };
            if !visited[m] && !matches!(g.nodes[m].kind, NodeKind::Elevator { .. }) {
                dfs(g, inc, m, visited, out);
                out.push(g.nodes[n].position);
            }
        }
    }
    dfs(g, &inc, start, &mut visited, &mut stops);
    // Stairwell landings: a detour from the nearest stop.
    let layout = sim.world.spec.layout(k);
    for s in &layout.stairs {
        let (door, _, out) = doorway(&s.rect, s.door, s.door_width_m, None);
        let front = [door[0] + out[0] * DOOR_STANDOFF_M * 2.0, door[1] + out[1] * DOOR_STANDOFF_M * 2.0];
        let landing = [door[0] - out[0] * 0.8, door[1] - out[1] * 0.8];
        let near =
            (0..stops.len()).min_by(|&a, &b| dist(stops[a], front).total_cmp(&dist(stops[b], front))).unwrap_or(0);
        stops.splice(near + 1..near + 1, [front, landing, front, stops[near]]);
    }
    let mut poses = Vec::new();
    for w in stops.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = dist(a, b);
        if len < 1e-6 {
            continue;
        }
        let yaw = (b[1] - a[1]).atan2(b[0] - a[0]);
        let n = (len / step).ceil() as usize;
        for i in 0..n {
            let f = i as f64 / n as f64;
            poses.push([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), yaw]);
        }
    }
    if let Some(l) = stops.last() {
        poses.push([l[0], l[1], poses.last().map_or(0.0, |p| p[2])]);
    }
    poses
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Surveys every floor of `spec` into `dir`: `floor_<name>.pcd`, `graph.osm`,
/// `storey-map.toml` (a bundle `storey map build` stacks) and `truth.json`.
pub fn survey(
    spec: BuildingSpec,
    dir: &Path,
    o: &SurveyOptions,
    progress: &mut dyn FnMut(&str),
) -> Result<SurveyReport> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let mut sim = Sim::new(spec);
    sim.people.clear();
    let mut rng = Rng::new(o.seed ^ sim.world.spec.seed);
    let mut report = SurveyReport { dir: dir.to_owned(), floors: Vec::new() };
    let mut entries = Vec::new();
    let mut truth = Vec::new();
    let mut graph = sim.graph.clone();
    for k in 0..sim.world.floors.len() {
        let f = &sim.world.floors[k];
        let name = f.name.clone();
        let yaw = rng.range(-std::f64::consts::PI, std::f64::consts::PI);
        let t_b_m =
            planar(rng.range(-o.max_offset_m, o.max_offset_m), rng.range(-o.max_offset_m, o.max_offset_m), f.z0, yaw);
        let t_m_b = t_b_m.inverse();
        let poses = survey_path(&sim, k, o.step_m);
        let scene = sim.scene(k);
        let mut cloud: Vec<[f32; 3]> = Vec::new();
        let mut drift = [0.0f64; 3];
        let mut last: Option<[f64; 3]> = None;
        let mut length = 0.0;
        for (i, p) in poses.iter().enumerate() {
            if let Some(l) = last {
                let d = dist([l[0], l[1]], [p[0], p[1]]);
                length += d;
                drift[0] += o.drift_per_m[0] * d.sqrt() * rng.normal();
                drift[1] += o.drift_per_m[0] * d.sqrt() * rng.normal();
                drift[2] += o.drift_per_m[1] * d.sqrt() * rng.normal();
            }
            last = Some(*p);
            let pose = *p;
            let key = crate::rng::mix(o.seed ^ ((k as u64) << 40) ^ i as u64);
            let scan = cast_lidar(&o.lidar, &scene, &move |_| pose, f.z0, key);
            // Where SLAM believes the sensor was, in M_k.
            let sensor_b = planar(p[0] + drift[0], p[1] + drift[1], f.z0 + o.lidar.mount_z, p[2] + drift[2]);
            let t = t_m_b * sensor_b;
            cloud.extend(scan.points.iter().map(|q| {
                let m = t * Point3::new(q[0] as f64, q[1] as f64, q[2] as f64);
                [m.x as f32, m.y as f32, m.z as f32]
            }));
            if cloud.len() > 4_000_000 {
                cloud = storey_cloud::voxel_downsample(&cloud, o.voxel_m)
                    .map_err(|e| Error::Request(format!("floor {name}: {e}")))?;
            }
        }
        let map = storey_cloud::voxel_downsample(&cloud, o.voxel_m)
            .map_err(|e| Error::Request(format!("floor {name}: {e}")))?;
        let file = format!("floor_{name}.pcd");
        let path = dir.join(&file);
        storey_cloud::write(&path, &storey_cloud::PointCloud::from_points(map.clone()), storey_cloud::Encoding::Binary)
            .map_err(|e| Error::Io { path: path.clone(), message: e.to_string() })?;
        // The shared stairwells as boxes in M_k.
        let shared: Vec<[f64; 6]> = f
            .stairs
            .iter()
            .map(|r| {
                let mut b =
                    [f64::INFINITY, f64::INFINITY, -0.5, f64::NEG_INFINITY, f64::NEG_INFINITY, f.z1 - f.z0 + 0.5];
                for c in [[r[0], r[1]], [r[2], r[1]], [r[2], r[3]], [r[0], r[3]]] {
                    let m = t_m_b * Point3::new(c[0], c[1], f.z0);
                    b[0] = b[0].min(m.x - 0.3);
                    b[1] = b[1].min(m.y - 0.3);
                    b[3] = b[3].max(m.x + 0.3);
                    b[4] = b[4].max(m.y + 0.3);
                }
                b
            })
            .collect();
        let rows = storey_cloud::pose::to_rows(&t_b_m);
        truth.push(serde_json::json!({"name": name, "T_B_M": rows}));
        entries.push(FloorEntry {
            name: name.clone(),
            elevation_m: f.z0,
            cloud: Some(file),
            t_b_m: [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]],
            shared,
            stack_warning: None,
        });
        for n in graph.nodes.iter_mut().filter(|n| n.floor.0 as usize == k) {
            let m = t_m_b * Point3::new(n.position[0], n.position[1], f.z0);
            n.position = [m.x + o.node_sigma_m * rng.normal(), m.y + o.node_sigma_m * rng.normal()];
        }
        progress(&format!("floor {name}: {} scans, {:.0} m, {} map points", poses.len(), length, map.len()));
        report.floors.push((name, t_b_m, poses.len(), map.len(), length));
    }
    let projection = Projection { lat0: 37.5, lon0: 127.0 };
    let osm = write_osm(&osm_from_graph(&graph, &projection));
    write(dir, "graph.osm", osm.as_bytes())?;
    let manifest = Manifest {
        format: 1,
        graph: "graph.osm".into(),
        projection: ProjectionEntry { method: "equirectangular".into(), lat0: projection.lat0, lon0: projection.lon0 },
        floors: entries,
    };
    let text = toml::to_string_pretty(&manifest).map_err(|e| Error::Request(e.to_string()))?;
    write(dir, MANIFEST, text.as_bytes())?;
    let truth = serde_json::to_string_pretty(&serde_json::json!({"building": sim.world.spec.name, "floors": truth}))
        .map_err(|e| Error::Request(e.to_string()))?;
    write(dir, "truth.json", truth.as_bytes())?;
    Ok(report)
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> Result<()> {
    let path = dir.join(name);
    storey_cloud::write_atomic(&path, bytes).map_err(|e| Error::Io { path: path.clone(), message: e.to_string() })
}
