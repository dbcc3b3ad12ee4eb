//! Sensor models. Every model documents its parameters and noise and is deterministic for
//! a seed: per-ray noise comes from a hash of (seed, scan, ray), so a scan cast on any
//! number of threads is the same.

use crate::raycast::Scene;
use crate::rng::{fast_normal, hash_normal, hash_uniform, mix};
use rayon::prelude::*;

/// A spinning multi-beam 3D LiDAR.
#[derive(Clone, Debug, PartialEq)]
pub struct LidarModel {
    /// Preset name.
    pub name: String,
    /// Beams (rows).
    pub channels: usize,
    /// Columns per revolution (512, 1024 or 2048 on an Ouster).
    pub columns: usize,
    /// Lowest and highest beam elevation (degrees), beams spaced evenly between.
    pub vfov_deg: [f64; 2],
    /// Shortest range reported (m).
    pub range_min: f64,
    /// Longest range (m).
    pub range_max: f64,
    /// Range noise, one standard deviation (m): near-Gaussian, bounded at ±3.5σ
    /// ([`crate::rng::fast_normal`]; one draw per ray is the sweep's costliest line with
    /// Box-Muller's logarithm and cosine).
    pub range_sigma: f64,
    /// Revolutions per second.
    pub rate_hz: f64,
    /// Chance that a ray that met a mirror returns a spurious point short of its true
    /// path (the scatter of Fig. 7).
    pub mirror_scatter: f64,
    /// Mirror reflections followed.
    pub bounces: usize,
    /// Height of the sensor above the floor (m).
    pub mount_z: f64,
    /// Sensor position on the base, ahead of the axle (m, base frame x forward); the
    /// sensor's axes are the base's. [`crate::Sim::lidar_scan`] casts from there.
    pub mount_x: f64,
    /// ... and to the left of it (m, base frame y).
    pub mount_y: f64,
}

impl LidarModel {
    /// Ouster OS1-128: 128 beams over 45° (±22.5°), 0.3-120 m, ±1.5 cm (1σ ≈ 1.5 cm), 10 Hz.
    pub fn os1_128(columns: usize) -> LidarModel {
        LidarModel {
            name: format!("OS1-128 {columns}"),
            channels: 128,
            columns,
            vfov_deg: [-22.5, 22.5],
            range_min: 0.3,
            range_max: 120.0,
            range_sigma: 0.015,
            rate_hz: 10.0,
            mirror_scatter: 0.15,
            bounces: 3,
            mount_z: 0.65,
            mount_x: 0.0,
            mount_y: 0.0,
        }
    }

    /// Ouster OS1-64: as the OS1-128 with 64 beams.
    pub fn os1_64(columns: usize) -> LidarModel {
        LidarModel { name: format!("OS1-64 {columns}"), channels: 64, ..LidarModel::os1_128(columns) }
    }

    /// Sweep time (s).
    pub fn sweep_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// `scan`'s returns moved by this sensor's mount into the base frame (m), as they are
    /// (no deskew: for a robot standing still).
    pub fn to_base(&self, scan: &LidarScan) -> Vec<[f64; 3]> {
        scan.points
            .iter()
            .map(|p| [p[0] as f64 + self.mount_x, p[1] as f64 + self.mount_y, p[2] as f64 + self.mount_z])
            .collect()
    }
}

/// One LiDAR revolution.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LidarScan {
    /// Returns in the sensor frame at each point's own firing time (x forward, z up),
    /// i.e. distorted by the motion during the sweep, as a real sensor gives them.
    pub points: Vec<[f32; 3]>,
    /// Time of each point from the start of the sweep (s).
    pub t: Vec<f32>,
    /// Beam of each point (0 = lowest).
    pub ring: Vec<u16>,
    /// Simulation time of the start of the sweep (s).
    pub stamp: f64,
}

/// Casts one revolution. `pose_at(dt)` gives the sensor's `[x, y, yaw]` (not the base's:
/// see [`LidarModel::mount_x`]) in the building
/// frame `dt` seconds after the sweep starts; `floor_z` is the floor's elevation; `key`
/// seeds the noise (use a different one per scan).
pub fn cast_lidar(
    model: &LidarModel,
    scene: &Scene,
    pose_at: &(dyn Fn(f64) -> [f64; 3] + Sync),
    floor_z: f64,
    key: u64,
) -> LidarScan {
    let (ch, cols) = (model.channels, model.columns);
    let elev: Vec<(f64, f64)> = (0..ch)
        .map(|r| {
            let f = if ch > 1 { r as f64 / (ch - 1) as f64 } else { 0.5 };
            let e = (model.vfov_deg[0] + f * (model.vfov_deg[1] - model.vfov_deg[0])).to_radians();
            (e.cos(), e.sin())
        })
        .collect();
    let sweep = model.sweep_s();
    type Column = (Vec<[f32; 3]>, Vec<f32>, Vec<u16>);
    let per_col: Vec<Column> = (0..cols)
        .into_par_iter()
        .with_min_len(16)
        .map(|c| {
            let dt = sweep * c as f64 / cols as f64;
            let [px, py, yaw] = pose_at(dt);
            let az = std::f64::consts::TAU * c as f64 / cols as f64;
            let (sa, ca) = az.sin_cos();
            let (sy, cy) = (yaw + az).sin_cos();
            let o = [px, py, floor_z + model.mount_z];
            let column = scene.column(o, [cy, sy], model.range_max);
            let mut pts = Vec::with_capacity(ch);
            let mut ts = Vec::with_capacity(ch);
            let mut rings = Vec::with_capacity(ch);
            for (r, &(ce, se)) in elev.iter().enumerate() {
                let Some((range, mirrored)) = scene.column_beam(&column, ce, se, model.range_max, model.bounces) else {
                    continue;
                };
                let k = mix(key ^ ((c as u64) << 20 | r as u64));
                let mut range = range + model.range_sigma * fast_normal(k);
                if mirrored && hash_uniform(k ^ 0xA5A5) < model.mirror_scatter {
                    range *= 0.2 + 0.8 * hash_uniform(k ^ 0x5A5A);
                }
                if range < model.range_min || range > model.range_max {
                    continue;
                }
                // Sensor frame at firing time: the beam at azimuth `az`, elevation e.
                pts.push([(range * ce * ca) as f32, (range * ce * sa) as f32, (range * se) as f32]);
                ts.push(dt as f32);
                rings.push(r as u16);
            }
            (pts, ts, rings)
        })
        .collect();
    let n: usize = per_col.iter().map(|c| c.0.len()).sum();
    let mut scan =
        LidarScan { points: Vec::with_capacity(n), t: Vec::with_capacity(n), ring: Vec::with_capacity(n), stamp: 0.0 };
    for (p, t, r) in per_col {
        scan.points.extend(p);
        scan.t.extend(t);
        scan.ring.extend(r);
    }
    scan
}

/// A planar laser scanner (RPLIDAR A2-like).
#[derive(Clone, Debug, PartialEq)]
pub struct LaserModel {
    /// Beams over 360°.
    pub beams: usize,
    /// Shortest range (m).
    pub range_min: f64,
    /// Longest range (m).
    pub range_max: f64,
    /// Range noise, 1σ (m).
    pub range_sigma: f64,
    /// Mount `[x forward, y left, z above the floor, yaw]` on the base (m, rad).
    pub mount: [f64; 4],
}

impl LaserModel {
    /// `scan`'s returns moved by this scanner's mount into the base frame (m).
    pub fn to_base(&self, scan: &LaserScan) -> Vec<[f64; 2]> {
        let (s, c) = self.mount[3].sin_cos();
        scan.points()
            .into_iter()
            .map(|p| [self.mount[0] + c * p[0] - s * p[1], self.mount[1] + s * p[0] + c * p[1]])
            .collect()
    }

    /// RPLIDAR A2 at the front, 0.2 m above the floor: 720 beams (0.5°), 0.15-12 m, 1σ 1 cm.
    pub fn front() -> LaserModel {
        LaserModel { beams: 720, range_min: 0.15, range_max: 12.0, range_sigma: 0.01, mount: [0.25, 0.0, 0.2, 0.0] }
    }

    /// The same at the rear, facing back.
    pub fn rear() -> LaserModel {
        LaserModel { mount: [-0.25, 0.0, 0.2, std::f64::consts::PI], ..LaserModel::front() }
    }
}

/// One planar scan, ROS `LaserScan` style: beam `i` at `angle_min + i·angle_increment` in
/// the scanner's frame; `INFINITY` where nothing was seen.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LaserScan {
    /// First beam's angle (rad).
    pub angle_min: f64,
    /// Angle between beams (rad).
    pub angle_increment: f64,
    /// Ranges (m).
    pub ranges: Vec<f32>,
}

impl LaserScan {
    /// The returns as points in the scanner frame.
    pub fn points(&self) -> Vec<[f64; 2]> {
        self.ranges
            .iter()
            .enumerate()
            .filter(|(_, r)| r.is_finite())
            .map(|(i, &r)| {
                let a = self.angle_min + i as f64 * self.angle_increment;
                [r as f64 * a.cos(), r as f64 * a.sin()]
            })
            .collect()
    }
}

/// Casts one planar scan from the base pose `[x, y, yaw]` on a floor at `floor_z`.
pub fn cast_laser(model: &LaserModel, scene: &Scene, base: [f64; 3], floor_z: f64, key: u64) -> LaserScan {
    let (c, s) = (base[2].cos(), base[2].sin());
    let o = [
        base[0] + c * model.mount[0] - s * model.mount[1],
        base[1] + s * model.mount[0] + c * model.mount[1],
        floor_z + model.mount[2],
    ];
    let inc = std::f64::consts::TAU / model.beams as f64;
    let ranges = (0..model.beams)
        .map(|i| {
            let a = base[2] + model.mount[3] - std::f64::consts::PI + i as f64 * inc;
            let d = [a.cos(), a.sin(), 0.0];
            match scene.trace(o, d, model.range_max, 2) {
                Some((r, _)) => {
                    let r = r + model.range_sigma * hash_normal(mix(key ^ i as u64));
                    if r < model.range_min || r > model.range_max { f32::INFINITY } else { r as f32 }
                }
                None => f32::INFINITY,
            }
        })
        .collect();
    LaserScan { angle_min: -std::f64::consts::PI, angle_increment: inc, ranges }
}

/// Wheel odometry: the base's measured velocities with a scale error on each and white
/// noise, integrated into a pose in the odometry frame (which drifts from the truth).
#[derive(Clone, Debug, PartialEq)]
pub struct OdometryModel {
    /// Linear velocity scale error (0.01 = the wheels read 1 % long).
    pub v_scale_error: f64,
    /// Angular velocity scale error.
    pub w_scale_error: f64,
    /// Linear velocity noise, 1σ (m/s).
    pub v_sigma: f64,
    /// Angular velocity noise, 1σ (rad/s).
    pub w_sigma: f64,
    /// Output rate (Hz).
    pub rate_hz: f64,
}

impl Default for OdometryModel {
    fn default() -> Self {
        OdometryModel { v_scale_error: 0.01, w_scale_error: -0.02, v_sigma: 0.01, w_sigma: 0.01, rate_hz: 50.0 }
    }
}

/// A planar IMU: the gyro about z and the accelerometer's two horizontal axes.
#[derive(Clone, Debug, PartialEq)]
pub struct ImuModel {
    /// Constant gyro bias (rad/s).
    pub gyro_bias: f64,
    /// Gyro white noise, 1σ (rad/s).
    pub gyro_sigma: f64,
    /// Constant accelerometer bias `[x, y]` (m/s²).
    pub accel_bias: [f64; 2],
    /// Accelerometer white noise, 1σ (m/s²).
    pub accel_sigma: f64,
    /// Output rate (Hz).
    pub rate_hz: f64,
}

impl Default for ImuModel {
    fn default() -> Self {
        ImuModel { gyro_bias: 0.002, gyro_sigma: 0.003, accel_bias: [0.02, -0.01], accel_sigma: 0.03, rate_hz: 100.0 }
    }
}

/// One odometry message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OdometrySample {
    /// Time (s).
    pub stamp: f64,
    /// Integrated pose `[x, y, yaw]` in the odometry frame.
    pub pose: [f64; 3],
    /// Measured linear velocity (m/s).
    pub v: f64,
    /// Measured angular velocity (rad/s).
    pub w: f64,
}

/// One IMU message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuSample {
    /// Time (s).
    pub stamp: f64,
    /// Yaw rate (rad/s).
    pub gyro_z: f64,
    /// Specific force in the body frame `[forward, left]` (m/s²).
    pub accel: [f64; 2],
}
