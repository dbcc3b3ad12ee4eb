//! A simulated run as an MCAP file for Foxglove (`--record` on `storey demo` and `storey
//! localize`): what the robot got and did, and the simulator's truth beside it, measured
//! from outside like everything else the harness reports.
//!
//! Topics (frames are REP-105's: one `map_<floor>` per floor, under a `building` root by
//! the survey's true stacking; `odom`; `base_link`; the sensors' frames):
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/tf` | `foxglove.FrameTransform` | `building → map_F` (once), `map_F → odom` (the estimate with the wheel odometry taken off), `odom → base_link`, `map_F → truth` (the simulator's pose), sensor mounts (once) |
//! | `/lidar/points` | `foxglove.PointCloud` | every `sweep_every`-th sweep in `lidar`, decimated |
//! | `/laser/front`, `/laser/rear` | `foxglove.LaserScan` | the 2D lasers |
//! | `/map` | `foxglove.PointCloud` | the current floor's map cloud, at each floor change |
//! | `/graph` | `foxglove.SceneUpdate` | each floor's topological graph (once) |
//! | `/route` | `foxglove.SceneUpdate` | the route's floor legs, when it changes |
//! | `/localization` | `storey.Values` | error against truth, yaw error, step time, speed |
//! | `/log` | `foxglove.Log` | task-state transitions with their reasons, obstacle stops |

use anyhow::{Context, Result};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use std::path::Path;
use storey_map::{FloorId, Graph};
use storey_record::foxglove::Color;
use storey_record::{Level, Lines, RecordOptions, Recorder, Written};
use storey_task::{Output, Robot, RobotEvent, SensorFrame};

/// A planar pose as a 3D isometry at height `z`.
fn iso(p: [f64; 3], z: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(p[0], p[1], z), UnitQuaternion::from_euler_angles(0.0, 0.0, p[2]))
}

/// What the harness measured for one step, for the recording.
pub struct Measured {
    /// Simulation time (s).
    pub time: f64,
    /// The floor the base is on and its true pose there.
    pub truth: (usize, [f64; 3]),
    /// The estimate's error against truth (m), and the yaw's (deg), when localized.
    pub err: Option<(f64, f64)>,
    /// Wall time of the step (ms).
    pub step_ms: f64,
}

/// The run being recorded.
pub struct RunRecorder {
    rec: Recorder,
    floor_names: Vec<String>,
    shown_floor: Option<usize>,
    /// The route last written.
    route: Option<Vec<storey_plan::Leg>>,
    started: bool,
    sweeps: usize,
}

fn frame(names: &[String], floor: usize) -> String {
    format!("map_{}", names.get(floor).map_or("?", String::as_str))
}

impl RunRecorder {
    /// Starts `path` for the floors of `robot`'s graph; each floor's map cloud comes from
    /// the robot's localizer (voxel 0.2 m) when the robot first localizes on it.
    pub fn create(path: &Path, robot: &Robot, options: RecordOptions) -> Result<RunRecorder> {
        let floor_names: Vec<String> = robot.graph().floors.iter().map(|f| f.name.clone()).collect();
        let rec = Recorder::create(path, options).with_context(|| format!("recording to {}", path.display()))?;
        Ok(RunRecorder { rec, floor_names, shown_floor: None, route: None, started: false, sweeps: 0 })
    }

    /// The static part, at the first step: the floors' frames and graphs, sensor mounts.
    fn start(&mut self, t: f64, robot: &Robot, t_b_m: &[Isometry3<f64>]) -> Result<()> {
        for (k, pose) in t_b_m.iter().enumerate() {
            self.rec.transform("/tf", t, "building", &frame(&self.floor_names, k), pose)?;
        }
        let c = robot.config();
        let l = &c.lidar;
        self.rec.transform("/tf", t, "base_link", "lidar", &iso([l.x_m, l.y_m, l.yaw_rad], l.z_m))?;
        for (name, m) in [("laser_front", &c.front_laser), ("laser_rear", &c.rear_laser)] {
            self.rec.transform("/tf", t, "base_link", name, &iso([m.x_m, m.y_m, m.yaw_rad], 0.2))?;
        }
        let g = robot.graph();
        for k in 0..self.floor_names.len() {
            self.floor_lines("/graph", t, k, &floor_edges(g, k), ([0.3, 0.5, 1.0, 0.8], 0.05))?;
        }
        Ok(())
    }

    /// One step of the harness: the frame the robot got, what it returned, the truth.
    pub fn step(
        &mut self,
        robot: &Robot,
        t_b_m: &[Isometry3<f64>],
        frame_in: &SensorFrame,
        out: &Output,
        m: &Measured,
    ) -> Result<()> {
        let t = m.time;
        if !self.started {
            self.start(t, robot, t_b_m)?;
            self.started = true;
        }
        let names = &self.floor_names;
        let (truth_floor, truth) = m.truth;
        self.rec.transform("/tf", t, &frame(names, truth_floor), "truth", &iso(truth, 0.0))?;
        if let Some(p) = &out.diagnostics.pose {
            let k = p.floor.0 as usize;
            // REP-105: map → odom → base_link, odom from the newest wheel odometry.
            let odom = frame_in.odometry.last().map_or(Isometry3::identity(), |o| iso(o.pose, 0.0));
            let est = iso(p.pose, 0.0);
            self.rec.transform("/tf", t, &frame(names, k), "odom", &(est * odom.inverse()))?;
            self.rec.transform("/tf", t, "odom", "base_link", &odom)?;
            if self.shown_floor != Some(k) {
                self.shown_floor = Some(k);
                let name = names.get(k).map(String::as_str);
                if let Some(f) = robot.localizer().floors().iter().find(|f| Some(f.name.as_str()) == name) {
                    let cloud = storey_cloud::voxel_downsample(&f.points, 0.2)?;
                    self.rec.map_cloud("/map", t, &frame(names, k), &cloud)?;
                }
            }
        }
        if let Some(s) = &frame_in.lidar {
            if self.sweeps.is_multiple_of(self.rec.options().sweep_every.max(1)) {
                self.rec.point_cloud("/lidar/points", s.stamp, "lidar", &s.points)?;
            }
            self.sweeps += 1;
        }
        for (topic, name, scan) in [
            ("/laser/front", "laser_front", &frame_in.front_laser),
            ("/laser/rear", "laser_rear", &frame_in.rear_laser),
        ] {
            if let Some(s) = scan {
                let end = s.angle_min + s.angle_increment * (s.ranges.len().max(1) - 1) as f64;
                self.rec.laser_scan(topic, s.stamp, name, [s.angle_min, end], &s.ranges)?;
            }
        }
        self.route(t, robot)?;
        let (err, yaw) = m.err.unwrap_or((f64::NAN, f64::NAN));
        let c = &out.command;
        self.rec.values(
            "/localization",
            t,
            &[("err_m", err), ("yaw_err_deg", yaw), ("step_ms", m.step_ms), ("v_mps", c.v_mps), ("w_rps", c.w_rps)],
        )?;
        for e in &out.diagnostics.events {
            let (level, text) = match e {
                RobotEvent::Transition { from, to, reason } => (Level::Info, format!("{from:?} → {to:?}: {reason:?}")),
                RobotEvent::ObstacleAhead => (Level::Debug, "obstacle ahead: stopped".into()),
                RobotEvent::InitialisationFailed => (Level::Warning, "initialisation found no pose".into()),
                other => (Level::Warning, format!("{other:?}")),
            };
            self.rec.log(t, level, "robot", &text)?;
        }
        Ok(())
    }

    /// The route's floor legs, written again when they change.
    fn route(&mut self, t: f64, robot: &Robot) -> Result<()> {
        let legs = robot.route().unwrap_or(&[]);
        if self.route.as_deref() == Some(legs) {
            return Ok(());
        }
        self.route = Some(legs.to_vec());
        for k in 0..self.floor_names.len() {
            let lines: Vec<Vec<[f64; 3]>> = legs
                .iter()
                .filter_map(|l| match l {
                    storey_plan::Leg::Floor { floor, path, .. } if floor.0 as usize == k => {
                        Some(path.iter().map(|p| [p[0], p[1], 0.05]).collect())
                    }
                    _ => None,
                })
                .collect();
            self.floor_lines("/route", t, k, &lines, ([1.0, 0.6, 0.0, 1.0], 0.12))?;
        }
        Ok(())
    }

    /// Floor `k`'s polylines on `topic` as the entity `<topic>_<floor>` in its map frame,
    /// in a colour and a width (m).
    fn floor_lines(
        &mut self,
        topic: &str,
        t: f64,
        k: usize,
        polylines: &[Vec<[f64; 3]>],
        look: (Color, f64),
    ) -> Result<()> {
        let (id, frame_id) =
            (format!("{}_{}", topic.trim_start_matches('/'), self.floor_names[k]), frame(&self.floor_names, k));
        let l = Lines { frame_id: &frame_id, id: &id, polylines, color: look.0, thickness_m: look.1 };
        Ok(self.rec.lines(topic, t, &l)?)
    }

    /// Closes the file.
    pub fn finish(self) -> Result<Written> {
        Ok(self.rec.finish()?)
    }
}

/// Floor `k`'s edges as two-point lines.
fn floor_edges(g: &Graph, k: usize) -> Vec<Vec<[f64; 3]>> {
    g.edges
        .iter()
        .filter(|e| g.nodes[e.from].floor == FloorId(k as u16))
        .map(|e| {
            let (a, b) = (g.nodes[e.from].position, g.nodes[e.to].position);
            vec![[a[0], a[1], 0.0], [b[0], b[1], 0.0]]
        })
        .collect()
}
