//! Ouster sensor metadata (the JSON the sensor serves as `sensor_info`): beam intrinsics,
//! data format and transforms, in the legacy (pre-2.x) flat layout or the nested one.

use crate::error::{Error, Result};
use crate::profile::Profile;
use serde_json::Value;

/// What decoding needs from the metadata.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorInfo {
    /// Columns in a full frame (512, 1024 or 2048).
    pub columns_per_frame: usize,
    /// Columns in one lidar packet (16 on current firmware).
    pub columns_per_packet: usize,
    /// Channels (beams) per column.
    pub pixels_per_column: usize,
    /// First and last measurement id the sensor sends (inclusive).
    pub column_window: (usize, usize),
    /// Destaggering shift per row (pixels).
    pub pixel_shift_by_row: Vec<i64>,
    /// Beam elevation per row (degrees).
    pub beam_altitude_deg: Vec<f64>,
    /// Beam azimuth offset per row (degrees).
    pub beam_azimuth_deg: Vec<f64>,
    /// Distance from the lidar origin to the beam origin (mm).
    pub lidar_origin_to_beam_origin_mm: f64,
    /// Beam-to-lidar transform, row-major 4x4 (mm); its z is the beam origin height.
    pub beam_to_lidar: [f64; 16],
    /// Lidar-to-sensor transform, row-major 4x4 (mm).
    pub lidar_to_sensor: [f64; 16],
    /// The lidar UDP profile.
    pub profile: Profile,
    /// Sensor serial number and initialization id, checked against each packet.
    pub serial: u64,
    /// Initialization id (changes when the sensor reinitializes).
    pub init_id: u32,
}

fn get<'a>(v: &'a Value, path: &[&str]) -> Option<&'a Value> {
    path.iter().try_fold(v, |v, k| v.get(*k))
}

fn field<'a>(src: &str, v: &'a Value, paths: &[&[&str]]) -> Result<&'a Value> {
    paths.iter().find_map(|p| get(v, p)).ok_or_else(|| Error::Metadata {
        file: src.to_owned(),
        field: paths[0].join("."),
        message: "missing".into(),
    })
}

fn numbers(src: &str, v: &Value, name: &str) -> Result<Vec<f64>> {
    let bad =
        || Error::Metadata { file: src.to_owned(), field: name.into(), message: "expected an array of numbers".into() };
    v.as_array().ok_or_else(bad)?.iter().map(|x| x.as_f64().ok_or_else(bad)).collect()
}

fn matrix(src: &str, v: &Value, name: &str) -> Result<[f64; 16]> {
    let n = numbers(src, v, name)?;
    n.try_into().map_err(|_| Error::Metadata {
        file: src.to_owned(),
        field: name.into(),
        message: "expected 16 numbers".into(),
    })
}

fn count(src: &str, v: &Value, name: &str) -> Result<usize> {
    v.as_u64().map(|n| n as usize).filter(|&n| n > 0).ok_or_else(|| Error::Metadata {
        file: src.to_owned(),
        field: name.into(),
        message: format!("expected a positive integer, found {v}"),
    })
}

/// Most columns per frame accepted (real sensors: 512, 1024, 2048, 4096).
pub const MAX_COLUMNS_PER_FRAME: usize = 4096;
/// Most pixels per column (real sensors: 16 to 128).
pub const MAX_PIXELS_PER_COLUMN: usize = 256;
/// Most columns per packet (real sensors: 8 or 16).
pub const MAX_COLUMNS_PER_PACKET: usize = 64;

impl SensorInfo {
    /// Columns in the column window (which may wrap around column 0).
    pub fn window_columns(&self) -> usize {
        let (a, b) = self.column_window;
        if a <= b { b - a + 1 } else { self.columns_per_frame - a + b + 1 }
    }

    /// Parses the metadata JSON text; `src` names it in errors.
    pub fn parse(text: &str, src: &str) -> Result<Self> {
        let v: Value = serde_json::from_str(text).map_err(|e| Error::Metadata {
            file: src.to_owned(),
            field: format!("line {}", e.line()),
            message: e.to_string(),
        })?;
        let df = field(src, &v, &[&["lidar_data_format"], &["data_format"]])?;
        let beams = get(&v, &["beam_intrinsics"]).unwrap_or(&v);
        let columns_per_frame = count(src, field(src, df, &[&["columns_per_frame"]])?, "columns_per_frame")?;
        let columns_per_packet = count(src, field(src, df, &[&["columns_per_packet"]])?, "columns_per_packet")?;
        let pixels_per_column = count(src, field(src, df, &[&["pixels_per_column"]])?, "pixels_per_column")?;
        // Bounds of real sensors, with room: an absurd header allocated frames of
        // columns x pixels before the first packet was read.
        for (name, n, max) in [
            ("columns_per_frame", columns_per_frame, MAX_COLUMNS_PER_FRAME),
            ("pixels_per_column", pixels_per_column, MAX_PIXELS_PER_COLUMN),
            ("columns_per_packet", columns_per_packet, columns_per_frame.min(MAX_COLUMNS_PER_PACKET)),
        ] {
            if n > max {
                return Err(Error::Metadata {
                    file: src.to_owned(),
                    field: name.into(),
                    message: format!("{n} is more than a sensor has (at most {max})"),
                });
            }
        }
        let window = numbers(src, field(src, df, &[&["column_window"]])?, "column_window")?;
        // A window may wrap around column 0 (start > end): [1000, 100] of 1024 columns is
        // 1000..1023 then 0..100, as sensors mounted facing backwards are set up.
        let whole = |v: f64| v >= 0.0 && v.fract() == 0.0 && (v as usize) < columns_per_frame;
        let column_window = match window[..] {
            [a, b] if whole(a) && whole(b) => (a as usize, b as usize),
            _ => {
                return Err(Error::Metadata {
                    file: src.into(),
                    field: "column_window".into(),
                    message: format!("{window:?} is not a window of 0..{columns_per_frame}"),
                });
            }
        };
        let shift = numbers(src, field(src, df, &[&["pixel_shift_by_row"]])?, "pixel_shift_by_row")?;
        let alt = numbers(src, field(src, beams, &[&["beam_altitude_angles"]])?, "beam_altitude_angles")?;
        let az = numbers(src, field(src, beams, &[&["beam_azimuth_angles"]])?, "beam_azimuth_angles")?;
        for (name, len) in [
            ("pixel_shift_by_row", shift.len()),
            ("beam_altitude_angles", alt.len()),
            ("beam_azimuth_angles", az.len()),
        ] {
            if len != pixels_per_column {
                return Err(Error::Metadata {
                    file: src.into(),
                    field: name.into(),
                    message: format!("{len} entries for {pixels_per_column} pixels per column"),
                });
            }
        }
        let n_mm = field(src, beams, &[&["lidar_origin_to_beam_origin_mm"]])?.as_f64().unwrap_or(0.0);
        let beam_to_lidar = match get(beams, &["beam_to_lidar_transform"]) {
            Some(m) => matrix(src, m, "beam_to_lidar_transform")?,
            None => [1.0, 0.0, 0.0, n_mm, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        };
        let l2s =
            field(src, &v, &[&["lidar_intrinsics", "lidar_to_sensor_transform"], &["lidar_to_sensor_transform"]])?;
        let lidar_to_sensor = matrix(src, l2s, "lidar_to_sensor_transform")?;
        let profile_name = get(df, &["udp_profile_lidar"])
            .or_else(|| get(&v, &["config_params", "udp_profile_lidar"]))
            .and_then(Value::as_str)
            .unwrap_or("LEGACY");
        let profile = Profile::from_name(profile_name).ok_or_else(|| Error::Metadata {
            file: src.into(),
            field: "udp_profile_lidar".into(),
            message: format!("unsupported profile `{profile_name}`"),
        })?;
        let serial = get(&v, &["sensor_info", "prod_sn"])
            .or_else(|| get(&v, &["prod_sn"]))
            .and_then(|s| s.as_str().and_then(|s| s.parse().ok()).or_else(|| s.as_u64()))
            .unwrap_or(0);
        let init_id = get(&v, &["sensor_info", "initialization_id"])
            .or_else(|| get(&v, &["initialization_id"]))
            .and_then(Value::as_u64)
            .unwrap_or(0) as u32;
        Ok(SensorInfo {
            columns_per_frame,
            columns_per_packet,
            pixels_per_column,
            column_window,
            pixel_shift_by_row: shift.iter().map(|&s| s as i64).collect(),
            beam_altitude_deg: alt,
            beam_azimuth_deg: az,
            lidar_origin_to_beam_origin_mm: n_mm,
            beam_to_lidar,
            lidar_to_sensor,
            profile,
            serial,
            init_id,
        })
    }

    /// Reads and parses a metadata file.
    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        // A sensor's metadata JSON is tens of kB.
        let text =
            storey_cloud::read_text(path, 16 << 20).map_err(|e| Error::Io { path: path.to_owned(), source: e })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Bytes of one lidar packet in this format.
    pub fn packet_size(&self) -> usize {
        self.profile.packet_size(self.columns_per_packet, self.pixels_per_column)
    }
}
