//! Hashed voxel grids, shared by VGICP's Gaussian voxels and NDT's normal distributions.

use nalgebra::Vector3;
use storey_cloud::{VoxelKeyMap, floor_i64, voxel_key};

/// Which voxels a transformed source point is compared with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VoxelNeighbors {
    /// The voxel that holds the point (fast_gicp / ndt_omp `DIRECT1`).
    One,
    /// That voxel and its six face neighbours (`DIRECT7`), each a correspondence.
    #[default]
    Seven,
    /// The 3x3x3 block around it (`DIRECT27`; close to PCL's radius search of one cell):
    /// the widest basin of convergence, at about four times the cost of seven.
    TwentySeven,
}

impl VoxelNeighbors {
    pub(crate) fn offsets(self) -> &'static [[i64; 3]] {
        const SEVEN: [[i64; 3]; 7] = [[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]];
        const ALL: [[i64; 3]; 27] = {
            let mut a = [[0i64; 3]; 27];
            let mut k = 0;
            while k < 27 {
                a[k] = [(k % 3) as i64 - 1, ((k / 3) % 3) as i64 - 1, (k / 9) as i64 - 1];
                k += 1;
            }
            a
        };
        match self {
            VoxelNeighbors::One => &SEVEN[..1],
            VoxelNeighbors::Seven => &SEVEN,
            VoxelNeighbors::TwentySeven => &ALL,
        }
    }
}

/// A map from voxel coordinates to dense indices.
#[derive(Clone, Debug)]
pub(crate) struct VoxelIndex {
    pub resolution: f64,
    inv: f64,
    map: VoxelKeyMap<u32>,
}

impl VoxelIndex {
    pub fn new(resolution: f64) -> Self {
        VoxelIndex { resolution, inv: 1.0 / resolution, map: VoxelKeyMap::default() }
    }

    pub fn coord(&self, p: &Vector3<f64>) -> [i64; 3] {
        [floor_i64(p.x * self.inv), floor_i64(p.y * self.inv), floor_i64(p.z * self.inv)]
    }

    /// The index of voxel `c`, inserting `next` when it is new; `None` out of range.
    pub fn entry(&mut self, c: [i64; 3], next: u32) -> Option<u32> {
        Some(*self.map.entry(voxel_key(c)?).or_insert(next))
    }

    pub fn get(&self, c: [i64; 3]) -> Option<u32> {
        self.map.get(&voxel_key(c)?).copied()
    }
}

/// `(Σp, Σppᵀ)`-style accumulation per voxel: indices of each point's voxel, in point
/// order, and the number of voxels (points out of range get `None`).
pub(crate) fn assign<'a>(
    index: &mut VoxelIndex,
    points: impl Iterator<Item = &'a Vector3<f64>>,
) -> (Vec<Option<u32>>, usize) {
    let mut count = 0u32;
    let ids = points
        .map(|p| {
            let id = index.entry(index.coord(p), count)?;
            if id == count {
                count += 1;
            }
            Some(id)
        })
        .collect();
    (ids, count as usize)
}

/// Items grouped by voxel, each voxel's items one contiguous run (in the order given):
/// the voxel of a query is one hash lookup away from all of them.
#[derive(Clone, Debug)]
pub(crate) struct Buckets {
    slots: VoxelIndex,
    ranges: Vec<(u32, u32)>,
    /// The items, voxel by voxel.
    pub items: Vec<u32>,
}

impl Buckets {
    /// Buckets the `(voxel, item)` pairs (about `capacity` of them, in about
    /// `voxels` voxels).
    pub fn new(resolution: f64, pairs: impl Iterator<Item = ([i64; 3], u32)>, capacity: usize, voxels: usize) -> Self {
        let mut slots = VoxelIndex::new(resolution);
        slots.map.reserve(voxels);
        // (slot, item) for every pair, then bucketed by slot (counting sort): within a
        // slot the items keep their order.
        let mut tagged: Vec<(u32, u32)> = Vec::with_capacity(capacity);
        let mut n_slots = 0u32;
        for (c, item) in pairs {
            if let Some(slot) = slots.entry(c, n_slots) {
                n_slots += (slot == n_slots) as u32;
                tagged.push((slot, item));
            }
        }
        let mut ranges = vec![(0u32, 0u32); n_slots as usize];
        for &(slot, _) in &tagged {
            ranges[slot as usize].1 += 1;
        }
        let mut start = 0;
        for r in &mut ranges {
            let n = r.1;
            *r = (start, start);
            start += n;
        }
        let mut items = vec![0u32; tagged.len()];
        for &(slot, item) in &tagged {
            let r = &mut ranges[slot as usize];
            items[r.1 as usize] = item;
            r.1 += 1;
        }
        Buckets { slots, ranges, items }
    }

    /// The voxel coordinates of `p`.
    pub fn coord(&self, p: &Vector3<f64>) -> [i64; 3] {
        self.slots.coord(p)
    }

    /// The run of `items` in voxel `c` (empty when it has none).
    pub fn range(&self, c: [i64; 3]) -> std::ops::Range<usize> {
        match self.slots.get(c) {
            Some(s) => {
                let (a, b) = self.ranges[s as usize];
                a as usize..b as usize
            }
            None => 0..0,
        }
    }
}

/// For every voxel near an occupied one, the occupied voxels within `offsets` of it: one
/// hash lookup per query instead of one per offset (most neighbours are empty).
#[derive(Clone, Debug)]
pub(crate) struct Neighborhoods(Buckets);

impl Neighborhoods {
    /// `coords[i]` is the voxel of cell `i`.
    pub fn new(resolution: f64, coords: &[[i64; 3]], offsets: &[[i64; 3]]) -> Self {
        // The query voxel q sees cell when cell = q + o, i.e. q = cell - o.
        let pairs = coords
            .iter()
            .enumerate()
            .flat_map(|(cell, c)| offsets.iter().map(move |o| ([c[0] - o[0], c[1] - o[1], c[2] - o[2]], cell as u32)));
        Neighborhoods(Buckets::new(resolution, pairs, coords.len() * offsets.len(), coords.len() * 2))
    }

    /// The cells near the voxel holding `p`.
    pub fn near(&self, p: &Vector3<f64>) -> &[u32] {
        &self.0.items[self.0.range(self.0.coord(p))]
    }
}
