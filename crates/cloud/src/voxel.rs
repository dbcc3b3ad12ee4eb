//! Voxel-grid downsampling: one point per occupied voxel, at the centroid of its points.
//!
//! Each point gets an integer voxel key `floor(p / leaf)`, packed into one `u64`, and is
//! summed (in `f64`) into its voxel's slot of a hash table. The points are cut into fixed
//! chunks of [`CHUNK`] that are summed in parallel, each into its own table; the tables are
//! then merged in chunk order. The output is in the order of each voxel's first point, and
//! each centroid sums its points in the same order whatever the number of threads, so the
//! result is the same, bit for bit, on any thread count. (A radix sort of the keys, as
//! before, cost 2.7x as much on one thread on the real 69k-point scan.)

use crate::cloud::Point;
use crate::error::{Error, Result};
use rayon::prelude::*;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// Half-range of a voxel coordinate: keys use 21 signed bits per axis.
pub const VOXEL_KEY_LIMIT: i64 = 1 << 20;
/// Points summed per task, fixed so that the sums do not depend on the thread count.
const CHUNK: usize = 16_384;

/// `floor(v)` as an integer, inlined (`f64::floor` is a libm call here: a tenth of the
/// downsampling time). Saturates like `as` for values beyond `i64`.
#[inline]
pub fn floor_i64(v: f64) -> i64 {
    let i = v as i64;
    if (i as f64) > v { i - 1 } else { i }
}

/// The voxel coordinates packed into one key (21 bits per axis), `None` beyond
/// ±[`VOXEL_KEY_LIMIT`].
#[inline]
pub fn voxel_key(c: [i64; 3]) -> Option<u64> {
    if c.iter().any(|&v| !(-VOXEL_KEY_LIMIT..VOXEL_KEY_LIMIT).contains(&v)) {
        return None;
    }
    Some(c.iter().fold(0u64, |k, &v| (k << 21) | (v + VOXEL_KEY_LIMIT) as u64))
}

/// A fast hash for packed voxel keys (SipHash is ~3x slower here): murmur3's 64-bit
/// finaliser, so that both the low bits (hashbrown's bucket) and the top bits (its tag)
/// depend on all three coordinates. A bare multiply left the low bits to z and a few bits
/// of y: on a flat scan, long probe runs.
#[derive(Default, Clone, Copy, Debug)]
pub struct VoxelKeyHasher(u64);

impl Hasher for VoxelKeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
    }
    #[inline]
    fn write_u64(&mut self, k: u64) {
        let mut h = (k ^ (k >> 33)).wrapping_mul(0xFF51_AFD7_ED55_8CCD);
        h = (h ^ (h >> 33)).wrapping_mul(0xC4CE_B9FE_1A85_EC53);
        self.0 = h ^ (h >> 33);
    }
}

/// A hash map from [`voxel_key`]s.
pub type VoxelKeyMap<V> = HashMap<u64, V, BuildHasherDefault<VoxelKeyHasher>>;

/// One chunk's voxels, in the order of their first point: keys and `(Σp, n)`.
struct Sums {
    slot: VoxelKeyMap<u32>,
    keys: Vec<u64>,
    sums: Vec<([f64; 3], u32)>,
}

impl Sums {
    /// Adds `n` points summing to `sum` to voxel `key` (made when new).
    #[inline]
    fn add(&mut self, key: u64, sum: [f64; 3], n: u32) {
        let next = self.sums.len() as u32;
        let id = *self.slot.entry(key).or_insert(next);
        if id == next {
            self.keys.push(key);
            self.sums.push(([0.0; 3], 0));
        }
        let e = &mut self.sums[id as usize];
        (0..3).for_each(|a| e.0[a] += sum[a]);
        e.1 += n;
    }
}

/// Sums `points` (starting at index `first` of the cloud) per voxel; `Err(index)` for the
/// first point whose voxel is out of range.
fn sum_chunk(
    points: &[Point],
    first: usize,
    inv: f64,
    keep: &(impl Fn(&Point) -> bool + Sync),
) -> std::result::Result<Sums, usize> {
    let mut s = Sums {
        slot: VoxelKeyMap::with_capacity_and_hasher(points.len() / 4, Default::default()),
        keys: Vec::new(),
        sums: Vec::new(),
    };
    for (i, p) in points.iter().enumerate() {
        if !(p.iter().all(|c| c.is_finite()) && keep(p)) {
            continue;
        }
        let k = voxel_key(p.map(|c| floor_i64(c as f64 * inv))).ok_or(first + i)?;
        s.add(k, p.map(|c| c as f64), 1);
    }
    Ok(s)
}

/// Downsamples `points` on a grid of `leaf` metres; non-finite points are skipped. The
/// centroids come in the order of each voxel's first point.
///
/// Errors on a leaf that is not positive and finite, and on points so far out that a
/// voxel coordinate would not fit in 21 bits (±1,048,576 leaves: ±262 km at 0.25 m).
pub fn voxel_downsample(points: &[Point], leaf: f32) -> Result<Vec<Point>> {
    Ok(voxel_centroids(points, leaf)?.0)
}

/// [`voxel_downsample`] with the number of points each centroid stands for (a weighted
/// thinning: NDT's coarse layers score it).
pub fn voxel_centroids(points: &[Point], leaf: f32) -> Result<(Vec<Point>, Vec<u32>)> {
    voxel_centroids_where(points, leaf, |_| true)
}

/// [`voxel_centroids`] of the points `keep` accepts (a filter fused into the pass: no
/// copy of the cloud).
pub fn voxel_centroids_where(
    points: &[Point],
    leaf: f32,
    keep: impl Fn(&Point) -> bool + Sync,
) -> Result<(Vec<Point>, Vec<u32>)> {
    if !(leaf.is_finite() && leaf > 0.0) {
        return Err(Error::InvalidParameter {
            name: "leaf",
            value: leaf.to_string(),
            expected: "a positive number of metres",
        });
    }
    let inv = 1.0 / leaf as f64;
    let chunks: Vec<_> = if points.len() > CHUNK {
        points.par_chunks(CHUNK).enumerate().map(|(c, p)| sum_chunk(p, c * CHUNK, inv, &keep)).collect()
    } else {
        vec![sum_chunk(points, 0, inv, &keep)]
    };
    let mut merged: Option<Sums> = None;
    for chunk in chunks {
        let chunk = chunk.map_err(|index| {
            let p = points[index];
            Error::VoxelRange { index, x: p[0], y: p[1], z: p[2], limit: VOXEL_KEY_LIMIT as f64 * leaf as f64, leaf }
        })?;
        let Some(m) = merged.as_mut() else {
            merged = Some(chunk);
            continue;
        };
        for (k, (sum, n)) in chunk.keys.into_iter().zip(chunk.sums) {
            m.add(k, sum, n);
        }
    }
    let sums = merged.map_or_else(Vec::new, |m| m.sums);
    Ok(sums.iter().map(|(s, n)| (s.map(|v| (v / *n as f64) as f32), *n)).unzip())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    /// The obvious implementation: a sorted map from voxel coordinates to sums.
    pub(crate) fn brute(points: &[Point], leaf: f32) -> Vec<Point> {
        let mut m: BTreeMap<[i64; 3], ([f64; 3], usize)> = BTreeMap::new();
        for p in points.iter().filter(|p| p.iter().all(|c| c.is_finite())) {
            let k = p.map(|c| (c as f64 / leaf as f64).floor() as i64);
            let e = m.entry(k).or_insert(([0.0; 3], 0));
            (0..3).for_each(|a| e.0[a] += p[a] as f64);
            e.1 += 1;
        }
        m.values().map(|(s, n)| s.map(|v| (v / *n as f64) as f32)).collect()
    }

    fn lcg_points(n: usize, scale: f32) -> Vec<Point> {
        let mut s = 12345u64;
        let mut r = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 33) as f32 / (1u64 << 31) as f32 - 0.5) * scale
        };
        (0..n).map(|_| [r(), r(), r()]).collect()
    }

    fn sorted(mut v: Vec<Point>) -> Vec<Point> {
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        v
    }

    #[test]
    fn matches_brute_force_small_and_large() {
        for n in [0, 1, 7, 1000, 40_000] {
            let pts = lcg_points(n, 20.0);
            let ours = voxel_downsample(&pts, 0.5).unwrap();
            let theirs = brute(&pts, 0.5);
            // In the order of each voxel's first point: the first centroid is the first point's.
            if let Some(p) = pts.first() {
                let v = p.map(|c| (c / 0.5).floor());
                let first = theirs.iter().find(|q| q.map(|c| (c / 0.5).floor()) == v);
                assert_eq!(ours.first(), first, "n = {n}");
            }
            assert_eq!(sorted(ours), sorted(theirs), "n = {n}");
            let (_, counts) = voxel_centroids(&pts, 0.5).unwrap();
            assert_eq!(counts.iter().map(|&c| c as usize).sum::<usize>(), n, "every point counted once");
        }
    }

    #[test]
    fn a_wide_extent_downsamples_like_brute_force() {
        let mut pts = lcg_points(2000, 10.0);
        pts.push([200_000.0, -200_000.0, 100_000.0]);
        pts.push([f32::NAN, 0.0, 0.0]);
        let ours = voxel_downsample(&pts, 1.0).unwrap();
        assert_eq!(sorted(ours), sorted(brute(&pts, 1.0)));
    }

    #[test]
    fn bad_leaf_and_far_points_are_errors() {
        assert!(voxel_downsample(&[[0.0; 3]], 0.0).is_err());
        assert!(voxel_downsample(&[[0.0; 3]], f32::NAN).is_err());
        assert!(matches!(voxel_downsample(&[[1e9, 0.0, 0.0]], 0.25), Err(Error::VoxelRange { index: 0, .. })));
        assert!(voxel_downsample(&[[f32::NAN; 3]], 0.25).unwrap().is_empty());
    }

    #[test]
    fn same_result_on_one_and_two_threads() {
        let pts = lcg_points(60_000, 30.0);
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let a = one.install(|| voxel_downsample(&pts, 0.25).unwrap());
        let b = two.install(|| voxel_downsample(&pts, 0.25).unwrap());
        assert_eq!(a, b);
    }
}
