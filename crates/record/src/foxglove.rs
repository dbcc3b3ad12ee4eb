//! Runs written as MCAP files that Foxglove opens with its own panels: messages of its
//! well-known schemas (`foxglove.PointCloud`, `foxglove.LaserScan`, `foxglove.FrameTransform`,
//! `foxglove.SceneUpdate`, `foxglove.Log`), JSON-encoded with JSON Schemas (`jsonschema`
//! schema encoding; byte fields base64, as Foxglove's JSON schemas declare them), stamped
//! with simulation or sensor time, in zstd-compressed chunks with message and chunk indexes
//! (a viewer seeks at once; a file cut off mid-run reads up to its last complete chunk).
//!
//! JSON rather than protobuf keeps the writer free of a protobuf toolchain and the files
//! readable by any MCAP reader; the cost is size, which zstd mostly takes back.

use crate::error::{Error, Result};
use base64::Engine;
use nalgebra::Isometry3;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// How a recording is written.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordOptions {
    /// Keep every n-th point of a LiDAR sweep (1 = all).
    pub sweep_decimation: usize,
    /// Record every n-th sweep (1 = all; a sweep is most of a recording's bytes).
    pub sweep_every: usize,
    /// zstd level (1 fast … 19 small).
    pub zstd_level: u32,
    /// Chunk size before compression (bytes).
    pub chunk_bytes: u64,
}

impl Default for RecordOptions {
    fn default() -> Self {
        RecordOptions { sweep_decimation: 8, sweep_every: 5, zstd_level: 3, chunk_bytes: 1 << 20 }
    }
}

/// Severity of a [`Recorder::log`] line (Foxglove's `LogLevel`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Debug.
    Debug = 1,
    /// Info.
    Info = 2,
    /// Warning.
    Warning = 3,
    /// Error.
    Error = 4,
}

/// An RGBA colour, each channel 0..1.
pub type Color = [f64; 4];

/// Polylines of one scene entity, for [`Recorder::lines`].
#[derive(Debug, Clone, Copy)]
pub struct Lines<'a> {
    /// The frame they are in.
    pub frame_id: &'a str,
    /// The entity's id.
    pub id: &'a str,
    /// Each polyline's points (m).
    pub polylines: &'a [Vec<[f64; 3]>],
    /// Their colour.
    pub color: Color,
    /// Line width (m).
    pub thickness_m: f64,
}

/// What a finished recording holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
    /// The file's size (bytes).
    pub bytes: u64,
    /// Time from the first message to the last (s).
    pub span_s: f64,
    /// Wall time spent encoding point clouds and serializing, compressing and writing
    /// every message (s): the recording's cost to the run.
    pub busy_s: f64,
}

/// A recording being written.
pub struct Recorder {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<std::fs::File>>,
    options: RecordOptions,
    schemas: BTreeMap<&'static str, u16>,
    channels: BTreeMap<String, (u16, &'static str)>,
    counts: BTreeMap<String, u64>,
    sequence: u32,
    first_ns: Option<u64>,
    last_ns: u64,
    busy: std::time::Duration,
}

fn stamp(t: f64) -> Value {
    let ns = ns(t);
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn ns(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

fn pose_json(p: &Isometry3<f64>) -> Value {
    let (v, q) = (p.translation.vector, p.rotation.quaternion());
    json!({"position": {"x": v.x, "y": v.y, "z": v.z}, "orientation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w}})
}

fn color_json(c: Color) -> Value {
    json!({"r": c[0], "g": c[1], "b": c[2], "a": c[3]})
}

impl Recorder {
    /// Creates (or truncates) `path`.
    pub fn create(path: &Path, options: RecordOptions) -> Result<Recorder> {
        let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(options.zstd_level)
            .chunk_size(Some(options.chunk_bytes))
            .profile("")
            .library(concat!("storey-record ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|e| Error::Mcap { path: path.display().to_string(), detail: e.to_string() })?;
        Ok(Recorder {
            path: path.to_path_buf(),
            writer,
            options,
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            counts: BTreeMap::new(),
            sequence: 0,
            first_ns: None,
            last_ns: 0,
            busy: std::time::Duration::ZERO,
        })
    }

    /// The options it writes with.
    pub fn options(&self) -> &RecordOptions {
        &self.options
    }

    fn fail(&self, e: mcap::McapError) -> Error {
        Error::Mcap { path: self.path.display().to_string(), detail: e.to_string() }
    }

    /// Writes one JSON message of schema `schema` on `topic` at time `t` (s).
    pub fn write(&mut self, topic: &str, schema: &'static str, t: f64, message: &Value) -> Result<()> {
        let start = std::time::Instant::now();
        let written = self.write_timed(topic, schema, t, message);
        self.busy += start.elapsed();
        written
    }

    fn write_timed(&mut self, topic: &str, schema: &'static str, t: f64, message: &Value) -> Result<()> {
        let channel = match self.channels.get(topic) {
            Some(&(id, s)) if s == schema => id,
            Some(&(_, s)) => {
                return Err(Error::Topic { topic: topic.into(), detail: format!("is {s}, not {schema}") });
            }
            None => {
                let schema_id = match self.schemas.get(schema) {
                    Some(&id) => id,
                    None => {
                        let body = schema_of(schema).to_string();
                        let id =
                            self.writer.add_schema(schema, "jsonschema", body.as_bytes()).map_err(|e| self.fail(e))?;
                        self.schemas.insert(schema, id);
                        id
                    }
                };
                let id =
                    self.writer.add_channel(schema_id, topic, "json", &BTreeMap::new()).map_err(|e| self.fail(e))?;
                self.channels.insert(topic.to_string(), (id, schema));
                id
            }
        };
        let time = ns(t);
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: time,
            publish_time: time,
        };
        let data =
            serde_json::to_vec(message).map_err(|e| Error::Topic { topic: topic.into(), detail: e.to_string() })?;
        self.writer.write_to_known_channel(&header, &data).map_err(|e| self.fail(e))?;
        *self.counts.entry(topic.to_string()).or_default() += 1;
        self.first_ns.get_or_insert(time);
        self.last_ns = self.last_ns.max(time);
        Ok(())
    }

    /// A point cloud in `frame_id` (x y z float32, every `sweep_decimation`-th point).
    pub fn point_cloud(&mut self, topic: &str, t: f64, frame_id: &str, points: &[[f32; 3]]) -> Result<()> {
        let step = self.options.sweep_decimation.max(1);
        self.cloud(topic, t, frame_id, points.iter().step_by(step))
    }

    /// A point cloud with every point (a map).
    pub fn map_cloud(&mut self, topic: &str, t: f64, frame_id: &str, points: &[[f32; 3]]) -> Result<()> {
        self.cloud(topic, t, frame_id, points.iter())
    }

    fn cloud<'p>(
        &mut self,
        topic: &str,
        t: f64,
        frame_id: &str,
        points: impl Iterator<Item = &'p [f32; 3]>,
    ) -> Result<()> {
        // The points' encoding is most of a recording's cost: counted with the writing.
        let start = std::time::Instant::now();
        let mut data = Vec::new();
        for p in points {
            for v in p {
                data.extend_from_slice(&v.to_le_bytes());
            }
        }
        let m = json!({
            "timestamp": stamp(t), "frame_id": frame_id, "pose": pose_json(&Isometry3::identity()),
            "point_stride": 12,
            "fields": [{"name": "x", "offset": 0, "type": 7}, {"name": "y", "offset": 4, "type": 7},
                       {"name": "z", "offset": 8, "type": 7}],
            "data": base64::engine::general_purpose::STANDARD.encode(&data),
        });
        self.busy += start.elapsed();
        self.write(topic, "foxglove.PointCloud", t, &m)
    }

    /// A planar scan in `frame_id`: `ranges[i]` at angle `start + i·(end − start)/(n − 1)`.
    pub fn laser_scan(&mut self, topic: &str, t: f64, frame_id: &str, angles: [f64; 2], ranges: &[f32]) -> Result<()> {
        // To the millimetre: the JSON is a third of the size, and no laser measures finer.
        let clean: Vec<Value> = ranges
            .iter()
            .map(|&r| if r.is_finite() { json!((r as f64 * 1e3).round() / 1e3) } else { Value::Null })
            .collect();
        let m = json!({
            "timestamp": stamp(t), "frame_id": frame_id, "pose": pose_json(&Isometry3::identity()),
            "start_angle": angles[0], "end_angle": angles[1], "ranges": clean, "intensities": [],
        });
        self.write(topic, "foxglove.LaserScan", t, &m)
    }

    /// `child`'s pose in `parent` (REP-105 frames: `map`, `odom`, `base_link`, sensors).
    pub fn transform(&mut self, topic: &str, t: f64, parent: &str, child: &str, pose: &Isometry3<f64>) -> Result<()> {
        let (v, q) = (pose.translation.vector, pose.rotation.quaternion());
        let m = json!({
            "timestamp": stamp(t), "parent_frame_id": parent, "child_frame_id": child,
            "translation": {"x": v.x, "y": v.y, "z": v.z}, "rotation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w},
        });
        self.write(topic, "foxglove.FrameTransform", t, &m)
    }

    /// Polylines as one scene entity (the graph's edges, a route): an entity of the same
    /// id written later replaces it.
    pub fn lines(&mut self, topic: &str, t: f64, l: &Lines) -> Result<()> {
        let Lines { frame_id, id, polylines, color, thickness_m } = *l;
        let lines: Vec<Value> = polylines
            .iter()
            .filter(|l| l.len() >= 2)
            .map(|l| {
                let pts: Vec<Value> = l.iter().map(|p| json!({"x": p[0], "y": p[1], "z": p[2]})).collect();
                json!({"type": 0, "pose": pose_json(&Isometry3::identity()), "thickness": thickness_m,
                       "scale_invariant": false, "points": pts, "color": color_json(color), "colors": [], "indices": []})
            })
            .collect();
        let entity = json!({
            "timestamp": stamp(t), "frame_id": frame_id, "id": id, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": true, "metadata": [], "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
            "lines": lines, "triangles": [], "texts": [], "models": [],
        });
        self.write(topic, "foxglove.SceneUpdate", t, &json!({"deletions": [], "entities": [entity]}))
    }

    /// A log line (`name`: who says it).
    pub fn log(&mut self, t: f64, level: Level, name: &str, message: &str) -> Result<()> {
        let m = json!({"timestamp": stamp(t), "level": level as u8, "message": message, "name": name, "file": "", "line": 0});
        self.write("/log", "foxglove.Log", t, &m)
    }

    /// A plain JSON value for plots (schema `storey.Values`: numbers by name).
    pub fn values(&mut self, topic: &str, t: f64, values: &[(&str, f64)]) -> Result<()> {
        let mut m = serde_json::Map::new();
        m.insert("timestamp".into(), stamp(t));
        for (k, v) in values {
            m.insert((*k).into(), if v.is_finite() { json!(v) } else { Value::Null });
        }
        self.write(topic, "storey.Values", t, &Value::Object(m))
    }

    /// Messages per topic so far.
    pub fn counts(&self) -> &BTreeMap<String, u64> {
        &self.counts
    }

    /// Writes the summary (indexes, statistics) and closes the file.
    pub fn finish(mut self) -> Result<Written> {
        let start = std::time::Instant::now();
        self.writer.finish().map_err(|e| self.fail(e))?;
        self.busy += start.elapsed();
        drop(self.writer);
        let bytes = std::fs::metadata(&self.path).map_err(|e| Error::io(&self.path, e))?.len();
        let span_s = self.first_ns.map_or(0.0, |f| (self.last_ns - f) as f64 * 1e-9);
        Ok(Written { messages: self.counts, bytes, span_s, busy_s: self.busy.as_secs_f64() })
    }
}

/// The JSON Schema of a schema name this module writes (Foxglove's, trimmed to the fields
/// written; byte fields as base64).
fn schema_of(name: &str) -> Value {
    let time = json!({"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}});
    let vec3 = json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}});
    let quat = json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"},
                      "z": {"type": "number"}, "w": {"type": "number"}}});
    let pose = json!({"type": "object", "properties": {"position": vec3, "orientation": quat}});
    let color = json!({"type": "object", "properties": {"r": {"type": "number"}, "g": {"type": "number"},
                       "b": {"type": "number"}, "a": {"type": "number"}}});
    let numbers = json!({"type": "array", "items": {"type": "number"}});
    let props = match name {
        "foxglove.PointCloud" => json!({
            "timestamp": time, "frame_id": {"type": "string"}, "pose": pose, "point_stride": {"type": "integer"},
            "fields": {"type": "array", "items": {"type": "object", "properties": {
                "name": {"type": "string"}, "offset": {"type": "integer"}, "type": {"type": "integer"}}}},
            "data": {"type": "string", "contentEncoding": "base64"},
        }),
        "foxglove.LaserScan" => json!({
            "timestamp": time, "frame_id": {"type": "string"}, "pose": pose, "start_angle": {"type": "number"},
            "end_angle": {"type": "number"}, "ranges": numbers, "intensities": numbers,
        }),
        "foxglove.FrameTransform" => json!({
            "timestamp": time, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
            "translation": vec3, "rotation": quat,
        }),
        "foxglove.SceneUpdate" => {
            let line = json!({"type": "object", "properties": {
                "type": {"type": "integer"}, "pose": pose, "thickness": {"type": "number"},
                "scale_invariant": {"type": "boolean"}, "points": {"type": "array", "items": vec3},
                "color": color, "colors": {"type": "array", "items": color},
                "indices": {"type": "array", "items": {"type": "integer"}}}});
            json!({
                "deletions": {"type": "array"},
                "entities": {"type": "array", "items": {"type": "object", "properties": {
                    "timestamp": time, "frame_id": {"type": "string"}, "id": {"type": "string"},
                    "lifetime": time, "frame_locked": {"type": "boolean"}, "lines": {"type": "array", "items": line}}}},
            })
        }
        "foxglove.Log" => json!({
            "timestamp": time, "level": {"type": "integer"}, "message": {"type": "string"},
            "name": {"type": "string"}, "file": {"type": "string"}, "line": {"type": "integer"},
        }),
        _ => json!({"timestamp": time}),
    };
    json!({"title": name, "type": "object", "properties": props})
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recording_reads_back_with_its_schemas_counts_and_points() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("run.mcap");
        let mut r =
            Recorder::create(&path, RecordOptions { sweep_decimation: 2, ..Default::default() }).expect("create");
        let pts: Vec<[f32; 3]> = (0..10).map(|i| [i as f32, 0.5, -1.0]).collect();
        r.point_cloud("/lidar", 1.0, "lidar", &pts).expect("cloud");
        r.transform("/tf", 1.0, "map", "base_link", &Isometry3::translation(1.0, 2.0, 0.0)).expect("tf");
        r.log(1.5, Level::Info, "task", "Driving").expect("log");
        assert!(r.laser_scan("/lidar", 1.0, "laser", [0.0, 1.0], &[1.0]).is_err(), "one schema per topic");
        let w = r.finish().expect("finish");
        assert_eq!(w.messages.get("/lidar"), Some(&1));
        assert_eq!(w.span_s, 0.5);
        let bytes = std::fs::read(&path).expect("read");
        let mut clouds = 0;
        for m in mcap::MessageStream::new(&bytes).expect("stream") {
            let m = m.expect("message");
            let schema = m.channel.schema.as_ref().expect("schema");
            if m.channel.topic == "/lidar" {
                assert_eq!(schema.name, "foxglove.PointCloud");
                let v: Value = serde_json::from_slice(&m.data).expect("json");
                let data =
                    base64::engine::general_purpose::STANDARD.decode(v["data"].as_str().expect("data")).expect("b64");
                assert_eq!(data.len(), 5 * 12, "every second point");
                assert_eq!(f32::from_le_bytes(data[12..16].try_into().expect("4")), 2.0);
                clouds += 1;
            }
        }
        assert_eq!(clouds, 1);
    }
}
