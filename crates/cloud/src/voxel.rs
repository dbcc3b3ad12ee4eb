//! Voxel-grid downsampling: one point per occupied voxel, at the centroid of its points.
//!
//! Each point gets an integer voxel key `floor(p / leaf)`. Keys are packed with the point
//! index into one `u64` (only as many bits per axis as the cloud's extent needs) and
//! radix-sorted, so the points of a voxel become one run; runs are reduced to centroids
//! in `f64`, in parallel. The output is in key order and each centroid sums its points in
//! index order, so the result is the same, bit for bit, for any number of threads.

use crate::cloud::Point;
use crate::error::{Error, Result};
use rayon::prelude::*;

/// Half-range of a voxel coordinate: keys use 21 signed bits per axis in the worst case.
const KEY_LIMIT: i64 = 1 << 20;
/// Radix digit width for the sort.
const RADIX_BITS: u32 = 11;
/// Below this many points the work is done on one thread.
const PAR_MIN: usize = 16_384;

/// `floor(v)` as an integer, inlined (`f64::floor` is a libm call here: a tenth of the
/// downsampling time). Saturates like `as` for values beyond `i64`.
#[inline]
pub fn floor_i64(v: f64) -> i64 {
    let i = v as i64;
    if (i as f64) > v { i - 1 } else { i }
}

fn bits_for(range: u64) -> u32 {
    64 - range.leading_zeros()
}

/// Downsamples `points` on a grid of `leaf` metres; non-finite points are skipped.
///
/// Errors on a leaf that is not positive and finite, and on points so far out that a
/// voxel coordinate would not fit in 21 bits (±1,048,576 leaves: ±262 km at 0.25 m).
pub fn voxel_downsample(points: &[Point], leaf: f32) -> Result<Vec<Point>> {
    if !(leaf.is_finite() && leaf > 0.0) {
        return Err(Error::InvalidParameter {
            name: "leaf",
            value: leaf.to_string(),
            expected: "a positive number of metres",
        });
    }
    let inv = 1.0 / leaf as f64;
    let coord = |p: &Point| p.map(|c| floor_i64(c as f64 * inv));
    let finite = |p: &&Point| p.iter().all(|c| c.is_finite());
    // Extent of the voxel coordinates (checked against the key range).
    type Extent = ([i64; 3], [i64; 3]);
    let merge = |(lo, hi): Extent, (lo2, hi2): Extent| -> Extent {
        (std::array::from_fn(|a| lo[a].min(lo2[a])), std::array::from_fn(|a| hi[a].max(hi2[a])))
    };
    let empty = ([i64::MAX; 3], [i64::MIN; 3]);
    let (lo, hi) = if points.len() >= PAR_MIN {
        points.par_iter().filter(finite).map(&coord).map(|c| (c, c)).reduce(|| empty, merge)
    } else {
        points.iter().filter(finite).map(coord).map(|c| (c, c)).fold(empty, merge)
    };
    if lo[0] > hi[0] {
        return Ok(Vec::new());
    }
    if (0..3).any(|a| lo[a] < -KEY_LIMIT || hi[a] >= KEY_LIMIT) {
        let outside = |p: &Point| coord(p).iter().any(|&c| !(-KEY_LIMIT..KEY_LIMIT).contains(&c));
        let index = points.iter().position(|p| finite(&p) && outside(p)).unwrap_or(0);
        let p = points[index];
        return Err(Error::VoxelRange {
            index,
            x: p[0],
            y: p[1],
            z: p[2],
            limit: KEY_LIMIT as f64 * leaf as f64,
            leaf,
        });
    }
    let bits: [u32; 3] = std::array::from_fn(|a| bits_for((hi[a] - lo[a]) as u64));
    let idx_bits = bits_for(points.len() as u64);
    let key_bits = bits.iter().sum::<u32>();
    let pack = |c: [i64; 3]| -> u128 {
        let mut k = 0u128;
        for a in 0..3 {
            k = (k << bits[a]) | (c[a] - lo[a]) as u128;
        }
        k
    };
    let centroids = if key_bits + idx_bits <= 64 {
        // The common case: key and index in one u64, radix-sorted.
        let make = |(i, p): (usize, &Point)| finite(&p).then(|| ((pack(coord(p)) as u64) << idx_bits) | i as u64);
        let mut keys: Vec<u64> = if points.len() >= PAR_MIN {
            points.par_iter().enumerate().filter_map(make).collect()
        } else {
            points.iter().enumerate().filter_map(make).collect()
        };
        radix_sort(&mut keys, key_bits + idx_bits);
        let mask = (1u64 << idx_bits) - 1;
        reduce_runs(points, &keys, |k| k >> idx_bits, |k| (k & mask) as usize)
    } else {
        let mut keys: Vec<(u128, u32)> =
            points.par_iter().enumerate().filter(|(_, p)| finite(p)).map(|(i, p)| (pack(coord(p)), i as u32)).collect();
        keys.par_sort_unstable();
        reduce_runs(points, &keys, |k| k.0, |k| k.1 as usize)
    };
    Ok(centroids)
}

/// LSD radix sort of the low `bits` bits (the rest are zero).
fn radix_sort(keys: &mut Vec<u64>, bits: u32) {
    let mut buf = vec![0u64; keys.len()];
    let mut shift = 0;
    while shift < bits {
        let mut hist = [0usize; 1 << RADIX_BITS];
        let digit = |k: u64| ((k >> shift) & ((1 << RADIX_BITS) - 1)) as usize;
        keys.iter().for_each(|&k| hist[digit(k)] += 1);
        let mut sum = 0;
        for h in hist.iter_mut() {
            let c = *h;
            *h = sum;
            sum += c;
        }
        for &k in keys.iter() {
            let d = digit(k);
            buf[hist[d]] = k;
            hist[d] += 1;
        }
        std::mem::swap(keys, &mut buf);
        shift += RADIX_BITS;
    }
}

/// Centroids of the runs of equal `voxel(key)` in the sorted `keys`.
fn reduce_runs<K: Sync, V: PartialEq>(
    points: &[Point],
    keys: &[K],
    voxel: impl Fn(&K) -> V + Sync,
    index: impl Fn(&K) -> usize + Sync,
) -> Vec<Point> {
    let mut starts: Vec<usize> = Vec::with_capacity(keys.len() / 4 + 1);
    for i in 0..keys.len() {
        if i == 0 || voxel(&keys[i]) != voxel(&keys[i - 1]) {
            starts.push(i);
        }
    }
    starts.push(keys.len());
    let centroid = |w: &[usize]| {
        let mut s = [0f64; 3];
        for k in &keys[w[0]..w[1]] {
            let p = points[index(k)];
            (0..3).for_each(|a| s[a] += p[a] as f64);
        }
        let n = (w[1] - w[0]) as f64;
        s.map(|v| (v / n) as f32)
    };
    if keys.len() >= PAR_MIN {
        starts.par_windows(2).map(centroid).collect()
    } else {
        starts.windows(2).map(centroid).collect()
    }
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
            assert_eq!(sorted(ours), sorted(theirs), "n = {n}");
        }
    }

    #[test]
    fn wide_extent_uses_the_wide_key_path() {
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
