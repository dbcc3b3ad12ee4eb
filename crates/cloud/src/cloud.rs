//! The point cloud: positions plus named per-point fields.

use crate::error::{Error, Result};

/// A 3D position in metres, in the cloud's own frame.
pub type Point = [f32; 3];

/// The scalar type of a field, as PCD (`TYPE`/`SIZE`) and PLY name them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ScalarType {
    /// PCD `I 1`, PLY `char`.
    I8,
    /// PCD `U 1`, PLY `uchar`.
    U8,
    /// PCD `I 2`, PLY `short`.
    I16,
    /// PCD `U 2`, PLY `ushort`.
    U16,
    /// PCD `I 4`, PLY `int`.
    I32,
    /// PCD `U 4`, PLY `uint`.
    U32,
    /// PCD `I 8` (no PLY type).
    I64,
    /// PCD `U 8` (no PLY type).
    U64,
    /// PCD `F 4`, PLY `float`.
    F32,
    /// PCD `F 8`, PLY `double`.
    F64,
}

impl ScalarType {
    /// Size of one value in bytes.
    pub fn size(self) -> usize {
        match self {
            ScalarType::I8 | ScalarType::U8 => 1,
            ScalarType::I16 | ScalarType::U16 => 2,
            ScalarType::I32 | ScalarType::U32 | ScalarType::F32 => 4,
            ScalarType::I64 | ScalarType::U64 | ScalarType::F64 => 8,
        }
    }
}

/// Typed per-point values of one field, `count` values per point, point-major.
#[derive(Clone, Debug, PartialEq)]
#[allow(missing_docs)]
pub enum FieldData {
    I8(Vec<i8>),
    U8(Vec<u8>),
    I16(Vec<i16>),
    U16(Vec<u16>),
    I32(Vec<i32>),
    U32(Vec<u32>),
    I64(Vec<i64>),
    U64(Vec<u64>),
    F32(Vec<f32>),
    F64(Vec<f64>),
}

/// Runs `$body` with `$v` bound to the inner `Vec` of any [`FieldData`] variant.
macro_rules! with_values {
    ($data:expr, $v:ident => $body:expr) => {
        match $data {
            FieldData::I8($v) => $body,
            FieldData::U8($v) => $body,
            FieldData::I16($v) => $body,
            FieldData::U16($v) => $body,
            FieldData::I32($v) => $body,
            FieldData::U32($v) => $body,
            FieldData::I64($v) => $body,
            FieldData::U64($v) => $body,
            FieldData::F32($v) => $body,
            FieldData::F64($v) => $body,
        }
    };
}
pub(crate) use with_values;

/// Like [`with_values`] but also rebuilds the same variant from `$body`'s `Vec`.
macro_rules! map_values {
    ($data:expr, $v:ident => $body:expr) => {
        match $data {
            FieldData::I8($v) => FieldData::I8($body),
            FieldData::U8($v) => FieldData::U8($body),
            FieldData::I16($v) => FieldData::I16($body),
            FieldData::U16($v) => FieldData::U16($body),
            FieldData::I32($v) => FieldData::I32($body),
            FieldData::U32($v) => FieldData::U32($body),
            FieldData::I64($v) => FieldData::I64($body),
            FieldData::U64($v) => FieldData::U64($body),
            FieldData::F32($v) => FieldData::F32($body),
            FieldData::F64($v) => FieldData::F64($body),
        }
    };
}
pub(crate) use map_values;

impl FieldData {
    /// An empty vector of type `ty` with room for `capacity` values.
    pub fn with_capacity(ty: ScalarType, capacity: usize) -> Self {
        match ty {
            ScalarType::I8 => FieldData::I8(Vec::with_capacity(capacity)),
            ScalarType::U8 => FieldData::U8(Vec::with_capacity(capacity)),
            ScalarType::I16 => FieldData::I16(Vec::with_capacity(capacity)),
            ScalarType::U16 => FieldData::U16(Vec::with_capacity(capacity)),
            ScalarType::I32 => FieldData::I32(Vec::with_capacity(capacity)),
            ScalarType::U32 => FieldData::U32(Vec::with_capacity(capacity)),
            ScalarType::I64 => FieldData::I64(Vec::with_capacity(capacity)),
            ScalarType::U64 => FieldData::U64(Vec::with_capacity(capacity)),
            ScalarType::F32 => FieldData::F32(Vec::with_capacity(capacity)),
            ScalarType::F64 => FieldData::F64(Vec::with_capacity(capacity)),
        }
    }

    /// The scalar type.
    pub fn scalar_type(&self) -> ScalarType {
        match self {
            FieldData::I8(_) => ScalarType::I8,
            FieldData::U8(_) => ScalarType::U8,
            FieldData::I16(_) => ScalarType::I16,
            FieldData::U16(_) => ScalarType::U16,
            FieldData::I32(_) => ScalarType::I32,
            FieldData::U32(_) => ScalarType::U32,
            FieldData::I64(_) => ScalarType::I64,
            FieldData::U64(_) => ScalarType::U64,
            FieldData::F32(_) => ScalarType::F32,
            FieldData::F64(_) => ScalarType::F64,
        }
    }

    /// Number of values (points x count).
    pub fn len(&self) -> usize {
        with_values!(self, v => v.len())
    }

    /// True when there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Value `i` converted to `f64` (exact for every type but 64-bit integers beyond 2^53).
    #[allow(clippy::unnecessary_cast)] // `as f64` is the identity for the F64 variant only
    pub fn get_f64(&self, i: usize) -> Option<f64> {
        with_values!(self, v => v.get(i).map(|&x| x as f64))
    }

    /// The values of points `indices` (each point's `count` values, in that order).
    pub(crate) fn select(&self, indices: &[usize], count: usize) -> FieldData {
        map_values!(self, v => indices
            .iter()
            .flat_map(|&i| v[i * count..(i + 1) * count].iter().copied())
            .collect())
    }
}

/// One named per-point field (`intensity`, `ring`, `t`, `rgb`, `normal_x`, ...).
#[derive(Clone, Debug, PartialEq)]
pub struct Field {
    /// Name as in the file (`FIELDS` in PCD, `property` in PLY).
    pub name: String,
    /// Values per point (PCD `COUNT`; 1 for scalars).
    pub count: usize,
    /// The values, point-major: point i holds `data[i * count .. (i + 1) * count]`.
    pub data: FieldData,
}

/// The sensor pose a PCD file declares (`VIEWPOINT tx ty tz qw qx qy qz`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Viewpoint {
    /// Translation in metres.
    pub translation: [f64; 3],
    /// Rotation as a unit quaternion `[w, x, y, z]`.
    pub rotation_wxyz: [f64; 4],
}

impl Default for Viewpoint {
    fn default() -> Self {
        Viewpoint { translation: [0.0; 3], rotation_wxyz: [1.0, 0.0, 0.0, 0.0] }
    }
}

/// A point cloud: positions, optional named fields, optional organized shape.
///
/// Positions are an array of structures, `Vec<[f32; 3]>`: registration, KD-tree
/// queries and rigid transforms all read a point's three coordinates together, so
/// keeping them in one 12-byte record costs one cache line per point where a
/// structure of arrays would touch three. `f32` halves the memory traffic of `f64`;
/// accumulations over many points (centroids, covariances, Hessians) are done in `f64`
/// by the algorithms that need the accuracy.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    points: Vec<Point>,
    fields: Vec<Field>,
    shape: Option<(usize, usize)>,
    viewpoint: Viewpoint,
}

/// Names a field may not take: they are the positions.
const POSITION_NAMES: [&str; 3] = ["x", "y", "z"];

impl PointCloud {
    /// An unorganized cloud of `points` with no fields.
    pub fn from_points(points: Vec<Point>) -> Self {
        PointCloud { points, ..Default::default() }
    }

    /// Adds a field; its length must be `len() * count`.
    pub fn add_field(&mut self, name: &str, count: usize, data: FieldData) -> Result<()> {
        let expected = self.points.len() * count;
        if count == 0 || data.len() != expected {
            return Err(Error::FieldLength {
                name: name.to_owned(),
                expected,
                got: data.len(),
                points: self.points.len(),
            });
        }
        if POSITION_NAMES.contains(&name) || self.field(name).is_some() {
            return Err(Error::DuplicateField(name.to_owned()));
        }
        self.fields.push(Field { name: name.to_owned(), count, data });
        Ok(())
    }

    /// Builder form of [`PointCloud::add_field`] for scalar fields.
    pub fn with_field(mut self, name: &str, data: FieldData) -> Result<Self> {
        self.add_field(name, 1, data)?;
        Ok(self)
    }

    /// Declares the cloud organized as `width` x `height` (row-major).
    pub fn set_shape(&mut self, width: usize, height: usize) -> Result<()> {
        if width.checked_mul(height) != Some(self.points.len()) {
            return Err(Error::Shape { width, height, points: self.points.len() });
        }
        self.shape = (height > 1).then_some((width, height));
        Ok(())
    }

    /// Sets the sensor viewpoint.
    pub fn set_viewpoint(&mut self, viewpoint: Viewpoint) {
        self.viewpoint = viewpoint;
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The positions.
    pub fn points(&self) -> &[Point] {
        &self.points
    }

    /// The positions, mutable (e.g. to transform in place); the count cannot change.
    pub fn points_mut(&mut self) -> &mut [Point] {
        &mut self.points
    }

    /// Takes the positions, dropping the fields.
    pub fn into_points(self) -> Vec<Point> {
        self.points
    }

    /// The fields other than `x y z`, in file order.
    pub fn fields(&self) -> &[Field] {
        &self.fields
    }

    /// The field called `name`.
    pub fn field(&self, name: &str) -> Option<&Field> {
        self.fields.iter().find(|f| f.name == name)
    }

    /// A scalar `f32` field (`intensity`, `t`, ...) as a slice, if present with that type.
    pub fn field_f32(&self, name: &str) -> Option<&[f32]> {
        match self.field(name) {
            Some(Field { count: 1, data: FieldData::F32(v), .. }) => Some(v),
            _ => None,
        }
    }

    /// `(width, height)` when organized (height > 1), `None` for unorganized clouds.
    pub fn shape(&self) -> Option<(usize, usize)> {
        self.shape
    }

    /// The sensor viewpoint (identity unless the file declared one).
    pub fn viewpoint(&self) -> Viewpoint {
        self.viewpoint
    }

    /// A new unorganized cloud of the points `indices` (in that order), with all fields.
    ///
    /// # Panics
    /// When an index is out of range (indices come from this crate's filters, never
    /// from input files).
    pub fn select(&self, indices: &[usize]) -> PointCloud {
        PointCloud {
            points: indices.iter().map(|&i| self.points[i]).collect(),
            fields: self
                .fields
                .iter()
                .map(|f| Field { name: f.name.clone(), count: f.count, data: f.data.select(indices, f.count) })
                .collect(),
            shape: None,
            viewpoint: self.viewpoint,
        }
    }

    /// Splits into parts for readers that assemble a cloud; checked by [`PointCloud::from_parts`].
    pub(crate) fn from_parts(
        points: Vec<Point>,
        fields: Vec<Field>,
        shape: (usize, usize),
        viewpoint: Viewpoint,
    ) -> Result<Self> {
        let mut cloud = PointCloud::from_points(points);
        for f in fields {
            cloud.add_field(&f.name, f.count, f.data)?;
        }
        cloud.set_shape(shape.0, shape.1)?;
        cloud.viewpoint = viewpoint;
        Ok(cloud)
    }

    /// Number of invalid points: non-finite, or exactly at the origin (how many drivers,
    /// including the scans in `shared/data/lidar`, store "no return").
    pub fn count_invalid(&self) -> usize {
        self.points.iter().filter(|p| !is_valid(p)).count()
    }

    /// Axis-aligned bounds `(min, max)` of the valid points, `None` when there are none.
    pub fn bounds(&self) -> Option<(Point, Point)> {
        let mut it = self.points.iter().filter(|p| is_valid(p));
        let first = *it.next()?;
        Some(it.fold((first, first), |(mut lo, mut hi), p| {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
            (lo, hi)
        }))
    }
}

/// A point is valid when all coordinates are finite and it is not exactly `(0, 0, 0)`.
pub fn is_valid(p: &Point) -> bool {
    p.iter().all(|c| c.is_finite()) && *p != [0.0; 3]
}
