//! ROS 2 messages from their CDR bytes (XCDR1, as rosbag2 stores them): `sensor_msgs/msg/
//! PointCloud2`, `sensor_msgs/msg/Imu` and `nav_msgs/msg/Odometry`.
//!
//! A small hand-written reader rather than serde over `cdr-encoding`: the messages are three
//! fixed layouts, the point data is one byte sequence read in place (serde would visit it
//! byte by byte), and every error can name the field and the byte offset where it went wrong.
//!
//! CDR in short: a 4-byte encapsulation header (`00 01` little endian, `00 00` big endian),
//! then each primitive aligned to its own size counted from the end of that header, strings
//! as a `u32` length (with the NUL) and the bytes, sequences as a `u32` count and the items.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use storey_cloud::{FieldData, Point, PointCloud};

/// A decode failure: what was being read, where, and why.
type Fail = String;

struct Cursor<'a> {
    buf: &'a [u8],
    /// Offset in `buf` (which starts after the encapsulation header).
    pos: usize,
    little: bool,
}

impl<'a> Cursor<'a> {
    /// Reads the encapsulation header of a serialized message.
    fn new(message: &'a [u8]) -> Result<Cursor<'a>, Fail> {
        let Some(head) = message.get(..4) else {
            return Err(format!("{} bytes: shorter than the 4-byte CDR encapsulation header", message.len()));
        };
        let little = match (head[0], head[1]) {
            (0, 1) | (0, 3) => true,
            (0, 0) | (0, 2) => false,
            (a, b) => return Err(format!("encapsulation {a:#04x} {b:#04x} is not CDR (want 00 01 or 00 00)")),
        };
        Ok(Cursor { buf: &message[4..], pos: 0, little })
    }

    fn take(&mut self, n: usize, align: usize, what: &str) -> Result<&'a [u8], Fail> {
        let start = self.pos.next_multiple_of(align);
        let end = start.checked_add(n).filter(|&e| e <= self.buf.len()).ok_or_else(|| {
            format!("{what}: needs {n} bytes at offset {}, the message has {}", start + 4, self.buf.len() + 4)
        })?;
        self.pos = end;
        Ok(&self.buf[start..end])
    }

    fn u8(&mut self, what: &str) -> Result<u8, Fail> {
        Ok(self.take(1, 1, what)?[0])
    }

    fn u32(&mut self, what: &str) -> Result<u32, Fail> {
        let b: [u8; 4] = self.take(4, 4, what)?.try_into().map_err(|_| what.to_string())?;
        Ok(if self.little { u32::from_le_bytes(b) } else { u32::from_be_bytes(b) })
    }

    fn i32(&mut self, what: &str) -> Result<i32, Fail> {
        Ok(self.u32(what)? as i32)
    }

    fn f64(&mut self, what: &str) -> Result<f64, Fail> {
        let b: [u8; 8] = self.take(8, 8, what)?.try_into().map_err(|_| what.to_string())?;
        Ok(if self.little { f64::from_le_bytes(b) } else { f64::from_be_bytes(b) })
    }

    fn f64s<const N: usize>(&mut self, what: &str) -> Result<[f64; N], Fail> {
        let mut v = [0.0; N];
        for x in &mut v {
            *x = self.f64(what)?;
        }
        Ok(v)
    }

    fn string(&mut self, what: &str) -> Result<String, Fail> {
        let n = self.u32(what)? as usize;
        let at = self.pos + 4;
        let b = self.take(n, 1, what)?;
        let b = b.strip_suffix(&[0]).unwrap_or(b);
        String::from_utf8(b.to_vec()).map_err(|_| format!("{what}: not UTF-8 at offset {at}"))
    }

    /// `std_msgs/Header`: the stamp (s) and the frame id.
    fn header(&mut self) -> Result<(f64, String), Fail> {
        let sec = self.i32("header.stamp.sec")?;
        let nsec = self.u32("header.stamp.nanosec")?;
        let frame = self.string("header.frame_id")?;
        Ok((sec as f64 + nsec as f64 * 1e-9, frame))
    }

    fn pose(&mut self, what: &str) -> Result<Isometry3<f64>, Fail> {
        let [x, y, z] = self.f64s::<3>(what)?;
        let [qx, qy, qz, qw] = self.f64s::<4>(what)?;
        let q = Quaternion::new(qw, qx, qy, qz);
        if !(q.norm() > 1e-9 && [x, y, z].iter().all(|v| v.is_finite())) {
            return Err(format!("{what}: not a pose (position {x} {y} {z}, quaternion {qx} {qy} {qz} {qw})"));
        }
        Ok(Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_quaternion(q)))
    }
}

/// `sensor_msgs/msg/PointField` datatypes.
fn datatype_size(datatype: u8) -> Option<usize> {
    match datatype {
        1 | 2 => Some(1),
        3 | 4 => Some(2),
        5..=7 => Some(4),
        8 => Some(8),
        _ => None,
    }
}

/// One field of a point cloud's layout.
#[derive(Debug, Clone, PartialEq)]
pub struct PointField {
    /// Its name (`x`, `intensity`, `t`).
    pub name: String,
    /// Byte offset in a point.
    pub offset: u32,
    /// `sensor_msgs/msg/PointField` datatype (1 INT8 … 7 FLOAT32, 8 FLOAT64).
    pub datatype: u8,
    /// Elements.
    pub count: u32,
}

impl PointField {
    /// The field's first element of the point starting at `base`, as `f64`.
    fn read(&self, data: &[u8], base: usize, little: bool) -> f64 {
        let at = base + self.offset as usize;
        macro_rules! num {
            ($t:ty, $n:expr) => {{
                let b: [u8; $n] = data[at..at + $n].try_into().unwrap_or([0; $n]);
                (if little { <$t>::from_le_bytes(b) } else { <$t>::from_be_bytes(b) }) as f64
            }};
        }
        match self.datatype {
            1 => data[at] as i8 as f64,
            2 => data[at] as f64,
            3 => num!(i16, 2),
            4 => num!(u16, 2),
            5 => num!(i32, 4),
            6 => num!(u32, 4),
            7 => num!(f32, 4),
            _ => num!(f64, 8),
        }
    }
}

/// The per-point time fields that drivers write, in the order they are looked for: Ouster's
/// `t` (uint32 ns since the header stamp), Velodyne's `time` (float32 s since the stamp),
/// Hesai's `timestamp` (float64 s, absolute), Livox's `offset_time` (uint32 ns).
pub const TIME_FIELDS: [&str; 4] = ["t", "time", "timestamp", "offset_time"];

/// A decoded `sensor_msgs/msg/PointCloud2`.
#[derive(Debug, Clone)]
pub struct PointCloud2 {
    /// Header stamp (s).
    pub stamp: f64,
    /// Header frame id.
    pub frame_id: String,
    /// The layout as the message gave it.
    pub fields: Vec<PointField>,
    /// The points (`x y z`), with `intensity` (f32) when the message has one and `t` (f32,
    /// seconds since `stamp`) when it has one of [`TIME_FIELDS`]: integer time fields are
    /// nanoseconds, float ones seconds; a time field whose first value lies nearer the stamp
    /// than zero is absolute and has the stamp taken off.
    pub cloud: PointCloud,
}

/// Decodes a serialized `sensor_msgs/msg/PointCloud2`.
pub fn point_cloud2(message: &[u8]) -> Result<PointCloud2, Fail> {
    let mut c = Cursor::new(message)?;
    let (stamp, frame_id) = c.header()?;
    let height = c.u32("height")? as usize;
    let width = c.u32("width")? as usize;
    let n_fields = c.u32("fields")? as usize;
    if n_fields > 1024 {
        return Err(format!("fields: {n_fields} fields"));
    }
    let mut fields = Vec::with_capacity(n_fields);
    for i in 0..n_fields {
        let what = format!("fields[{i}]");
        let name = c.string(&what)?;
        let offset = c.u32(&what)?;
        let datatype = c.u8(&what)?;
        let count = c.u32(&what)?;
        fields.push(PointField { name, offset, datatype, count });
    }
    let big = c.u8("is_bigendian")? != 0;
    let point_step = c.u32("point_step")? as usize;
    let row_step = c.u32("row_step")? as usize;
    let n_data = c.u32("data")? as usize;
    let data_at = c.pos + 4;
    let data = c.take(n_data, 1, "data")?;
    let n = width.checked_mul(height).ok_or_else(|| format!("width {width} × height {height} overflows"))?;
    let names: Vec<&str> = fields.iter().map(|f| f.name.as_str()).collect();
    for f in &fields {
        let size = datatype_size(f.datatype)
            .ok_or_else(|| format!("field {}: datatype {} is not a PointField type (1..8)", f.name, f.datatype))?;
        if f.offset as usize + size > point_step {
            return Err(format!(
                "field {} (offset {}, {size} bytes) overruns point_step {point_step}",
                f.name, f.offset
            ));
        }
    }
    if n > 0 && (row_step < width.saturating_mul(point_step) || height.saturating_mul(row_step) > data.len()) {
        return Err(format!(
            "data: {} bytes at offset {data_at} do not hold {height} rows of {width} points \
             (point_step {point_step}, row_step {row_step})",
            data.len()
        ));
    }
    let field = |name: &str| fields.iter().find(|f| f.name == name);
    let axis = |name: &str| field(name).ok_or_else(|| format!("no {name} field (fields: {})", names.join(" ")));
    let (fx, fy, fz) = (axis("x")?, axis("y")?, axis("z")?);
    let little = !big;
    let mut points: Vec<Point> = Vec::with_capacity(n);
    let at = |i: usize| (i / width.max(1)) * row_step + (i % width.max(1)) * point_step;
    for i in 0..n {
        let b = at(i);
        points.push([
            fx.read(data, b, little) as f32,
            fy.read(data, b, little) as f32,
            fz.read(data, b, little) as f32,
        ]);
    }
    let mut cloud = PointCloud::from_points(points);
    let mut add = |name: &str, values: Vec<f32>| {
        cloud.add_field(name, 1, FieldData::F32(values)).map_err(|e| format!("field {name}: {e}"))
    };
    if let Some(f) = field("intensity") {
        add("intensity", (0..n).map(|i| f.read(data, at(i), little) as f32).collect())?;
    }
    if let Some(f) = TIME_FIELDS.iter().find_map(|name| field(name)) {
        let scale = if f.datatype == 7 || f.datatype == 8 { 1.0 } else { 1e-9 };
        let first = if n > 0 { f.read(data, 0, little) * scale } else { 0.0 };
        let offset = if (first - stamp).abs() < first.abs() { stamp } else { 0.0 };
        add("t", (0..n).map(|i| (f.read(data, at(i), little) * scale - offset) as f32).collect())?;
    }
    if height > 1 {
        cloud.set_shape(width, height).map_err(|e| format!("shape: {e}"))?;
    }
    Ok(PointCloud2 { stamp, frame_id, fields, cloud })
}

/// A decoded `sensor_msgs/msg/Imu`.
#[derive(Debug, Clone, PartialEq)]
pub struct Imu {
    /// Header stamp (s).
    pub stamp: f64,
    /// Header frame id.
    pub frame_id: String,
    /// Angular velocity (rad/s) in `frame_id`.
    pub angular_velocity: Vector3<f64>,
    /// Linear acceleration (m/s²) in `frame_id`.
    pub linear_acceleration: Vector3<f64>,
}

/// Decodes a serialized `sensor_msgs/msg/Imu`.
pub fn imu(message: &[u8]) -> Result<Imu, Fail> {
    let mut c = Cursor::new(message)?;
    let (stamp, frame_id) = c.header()?;
    c.f64s::<4>("orientation")?;
    c.f64s::<9>("orientation_covariance")?;
    let w = c.f64s::<3>("angular_velocity")?;
    c.f64s::<9>("angular_velocity_covariance")?;
    let a = c.f64s::<3>("linear_acceleration")?;
    c.f64s::<9>("linear_acceleration_covariance")?;
    Ok(Imu { stamp, frame_id, angular_velocity: w.into(), linear_acceleration: a.into() })
}

/// A decoded `nav_msgs/msg/Odometry`.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    /// Header stamp (s).
    pub stamp: f64,
    /// The pose's frame (`odom`).
    pub frame_id: String,
    /// The moving frame (`base_link`).
    pub child_frame_id: String,
    /// The child frame's pose in `frame_id`.
    pub pose: Isometry3<f64>,
    /// Linear velocity (m/s) in `child_frame_id`.
    pub linear: Vector3<f64>,
    /// Angular velocity (rad/s) in `child_frame_id`.
    pub angular: Vector3<f64>,
}

/// Decodes a serialized `nav_msgs/msg/Odometry`.
pub fn odometry(message: &[u8]) -> Result<Odometry, Fail> {
    let mut c = Cursor::new(message)?;
    let (stamp, frame_id) = c.header()?;
    let child_frame_id = c.string("child_frame_id")?;
    let pose = c.pose("pose.pose")?;
    c.f64s::<36>("pose.covariance")?;
    let linear = c.f64s::<3>("twist.twist.linear")?;
    let angular = c.f64s::<3>("twist.twist.angular")?;
    c.f64s::<36>("twist.covariance")?;
    Ok(Odometry { stamp, frame_id, child_frame_id, pose, linear: linear.into(), angular: angular.into() })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A little-endian CDR writer for the tests' own messages.
    #[derive(Default)]
    struct W(Vec<u8>);
    impl W {
        fn align(&mut self, n: usize) {
            while !self.0.len().is_multiple_of(n) {
                self.0.push(0);
            }
        }
        fn u32(&mut self, v: u32) {
            self.align(4);
            self.0.extend_from_slice(&v.to_le_bytes());
        }
        fn f64(&mut self, v: f64) {
            self.align(8);
            self.0.extend_from_slice(&v.to_le_bytes());
        }
        fn string(&mut self, s: &str) {
            self.u32(s.len() as u32 + 1);
            self.0.extend_from_slice(s.as_bytes());
            self.0.push(0);
        }
        fn message(self) -> Vec<u8> {
            let mut m = vec![0, 1, 0, 0];
            m.extend(self.0);
            m
        }
    }

    /// Two points of (x f64, y f64, z f64, t u32 ns) after a stamp of 10.5 s.
    fn cloud(fields: &[(&str, u32, u8)], step: u32, points: &[[f64; 4]]) -> Vec<u8> {
        let mut w = W::default();
        w.u32(10);
        w.u32(500_000_000);
        w.string("os_lidar");
        w.u32(1);
        w.u32(points.len() as u32);
        w.u32(fields.len() as u32);
        for &(name, offset, datatype) in fields {
            w.string(name);
            w.u32(offset);
            w.0.push(datatype);
            w.u32(1);
        }
        w.0.push(0);
        w.u32(step);
        w.u32(step * points.len() as u32);
        w.u32(step * points.len() as u32);
        for p in points {
            let mut point = vec![0u8; step as usize];
            for &(name, offset, datatype) in fields {
                let v = match name {
                    "x" => p[0],
                    "y" => p[1],
                    "z" => p[2],
                    _ => p[3],
                };
                let bytes = match datatype {
                    8 => v.to_le_bytes().to_vec(),
                    7 => (v as f32).to_le_bytes().to_vec(),
                    _ => (v as u32).to_le_bytes().to_vec(),
                };
                point[offset as usize..offset as usize + bytes.len()].copy_from_slice(&bytes);
            }
            w.0.extend(point);
        }
        w.0.push(1);
        w.message()
    }

    #[test]
    fn float64_points_and_a_nanosecond_time_field_decode() {
        let fields = [("x", 0, 8), ("y", 8, 8), ("z", 16, 8), ("t", 24, 6)];
        let m = cloud(&fields, 28, &[[1.5, -2.0, 0.25, 1e6], [3.0, 4.0, -1.0, 5e7]]);
        let c = point_cloud2(&m).expect("decodes");
        assert_eq!(c.stamp, 10.5);
        assert_eq!(c.frame_id, "os_lidar");
        assert_eq!(c.cloud.points()[1], [3.0, 4.0, -1.0]);
        assert_eq!(c.cloud.field_f32("t"), Some(&[0.001f32, 0.05][..]));
    }

    #[test]
    fn an_absolute_time_field_loses_the_stamp() {
        let fields = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("timestamp", 16, 8)];
        let m = cloud(&fields, 24, &[[1.0, 2.0, 3.0, 10.52]]);
        let t = point_cloud2(&m).expect("decodes").cloud.field_f32("t").expect("t")[0];
        assert!((t - 0.02).abs() < 1e-6, "{t}");
    }

    #[test]
    fn a_cloud_without_x_and_a_short_one_are_errors_that_say_where() {
        let fields = [("y", 4, 7), ("z", 8, 7)];
        let m = cloud(&fields, 12, &[[1.0, 2.0, 3.0, 0.0]]);
        let e = point_cloud2(&m).expect_err("no x");
        assert!(e.contains("no x field") && e.contains("y z"), "{e}");
        let fields = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)];
        let m = cloud(&fields, 12, &[[1.0, 2.0, 3.0, 0.0]]);
        let e = point_cloud2(&m[..m.len() - 8]).expect_err("short");
        assert!(e.contains("data") && e.contains("offset"), "{e}");
        assert!(point_cloud2(&[0, 1]).is_err());
        assert!(point_cloud2(&[7, 7, 0, 0, 1, 2, 3, 4]).expect_err("not cdr").contains("encapsulation"));
    }

    #[test]
    fn odometry_decodes_its_pose_and_twist() {
        let mut w = W::default();
        w.u32(3);
        w.u32(0);
        w.string("odom");
        w.string("base_link");
        for v in [1.0, 2.0, 0.0, 0.0, 0.0, std::f64::consts::FRAC_1_SQRT_2, std::f64::consts::FRAC_1_SQRT_2] {
            w.f64(v);
        }
        for _ in 0..36 {
            w.f64(0.0);
        }
        for v in [0.5, 0.0, 0.0, 0.0, 0.0, 0.1] {
            w.f64(v);
        }
        for _ in 0..36 {
            w.f64(0.0);
        }
        let o = odometry(&w.message()).expect("decodes");
        assert_eq!((o.stamp, o.child_frame_id.as_str()), (3.0, "base_link"));
        assert!((o.pose.rotation.euler_angles().2 - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!((o.linear.x, o.angular.z), (0.5, 0.1));
    }
}
