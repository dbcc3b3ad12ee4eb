//! The order of deliveries: visit every stop once from the start and return, minimising
//! expected time including elevator rides. Exact (Held-Karp dynamic programming) up to
//! [`EXACT_MAX_STOPS`] stops; beyond, nearest neighbour improved by 2-opt. The paper sorts
//! stops by descending floor (section IV.D.3); the result is never worse than that sort.

use crate::error::{PlanError, Result};
use crate::route::Planner;

/// Most stops solved exactly.
pub const EXACT_MAX_STOPS: usize = 12;

/// A delivery tour.
#[derive(Clone, Debug, PartialEq)]
pub struct Tour {
    /// Stops (graph node indices) in visiting order, start and return excluded.
    pub order: Vec<usize>,
    /// Expected time of the tour (s).
    pub time_s: f64,
    /// Expected time of the descending-floor sort (s), for comparison.
    pub descending_floor_time_s: f64,
}

fn tour_time(t: &[Vec<f64>], order: &[usize]) -> f64 {
    // Row/column 0 is the start; stop i is row i + 1.
    let mut prev = 0;
    let mut sum = 0.0;
    for &s in order {
        sum += t[prev][s + 1];
        prev = s + 1;
    }
    sum + t[prev][0]
}

fn held_karp(t: &[Vec<f64>], n: usize) -> Vec<usize> {
    let full = 1usize << n;
    let mut dp = vec![f64::INFINITY; full * n];
    let mut parent = vec![usize::MAX; full * n];
    for j in 0..n {
        dp[(1 << j) * n + j] = t[0][j + 1];
    }
    for set in 1..full {
        for j in 0..n {
            let cur = dp[set * n + j];
            if set & (1 << j) == 0 || !cur.is_finite() {
                continue;
            }
            for k in 0..n {
                if set & (1 << k) != 0 {
                    continue;
                }
                let next = set | (1 << k);
                let c = cur + t[j + 1][k + 1];
                if c < dp[next * n + k] {
                    dp[next * n + k] = c;
                    parent[next * n + k] = j;
                }
            }
        }
    }
    let last = (0..n)
        .min_by(|&a, &b| (dp[(full - 1) * n + a] + t[a + 1][0]).total_cmp(&(dp[(full - 1) * n + b] + t[b + 1][0])))
        .unwrap_or(0);
    let (mut order, mut set, mut j) = (Vec::with_capacity(n), full - 1, last);
    while j != usize::MAX {
        order.push(j);
        let p = parent[set * n + j];
        set &= !(1 << j);
        j = p;
    }
    order.reverse();
    order
}

fn heuristic(t: &[Vec<f64>], n: usize) -> Vec<usize> {
    let mut left: Vec<usize> = (0..n).collect();
    let mut order = Vec::with_capacity(n);
    let mut prev = 0;
    while !left.is_empty() {
        let (i, _) =
            left.iter().enumerate().min_by(|a, b| t[prev][*a.1 + 1].total_cmp(&t[prev][*b.1 + 1])).expect("non-empty");
        let s = left.swap_remove(i);
        order.push(s);
        prev = s + 1;
    }
    let mut improved = true;
    while improved {
        improved = false;
        for i in 0..n {
            for j in i + 1..n {
                let mut cand = order.clone();
                cand[i..=j].reverse();
                if tour_time(t, &cand) + 1e-9 < tour_time(t, &order) {
                    order = cand;
                    improved = true;
                }
            }
        }
    }
    order
}

impl Planner {
    /// Plans the order of visiting `stops` (graph node indices) from `start` and back.
    /// No stops is the empty tour; a node index the graph does not have is an error.
    pub fn order(&self, start: usize, stops: &[usize]) -> Result<Tour> {
        let nodes = self.graph().nodes.len();
        if let Some(&bad) = std::iter::once(&start).chain(stops).find(|&&i| i >= nodes) {
            return Err(PlanError::UnknownNode(format!("index {bad} (the graph has {nodes} nodes)")));
        }
        if stops.is_empty() {
            return Ok(Tour { order: Vec::new(), time_s: 0.0, descending_floor_time_s: 0.0 });
        }
        let pts: Vec<usize> = std::iter::once(start).chain(stops.iter().copied()).collect();
        let mut t = Vec::with_capacity(pts.len());
        for &p in &pts {
            let from = self.times_from(p);
            t.push(pts.iter().map(|&q| from[q]).collect::<Vec<f64>>());
        }
        for (i, row) in t.iter().enumerate() {
            if let Some(j) = row.iter().position(|v| !v.is_finite()) {
                let id = |k: usize| self.graph().nodes[pts[k]].id;
                return Err(PlanError::NoRoute { from: id(i), to: id(j) });
            }
        }
        let n = stops.len();
        let floor = |s: usize| self.graph().floors[self.graph().nodes[stops[s]].floor.0 as usize].elevation_m;
        let mut descending: Vec<usize> = (0..n).collect();
        descending.sort_by(|&a, &b| floor(b).total_cmp(&floor(a)));
        let desc_time = tour_time(&t, &descending);
        let mut best = if n <= EXACT_MAX_STOPS { held_karp(&t, n) } else { heuristic(&t, n) };
        if tour_time(&t, &best) > desc_time {
            best = descending;
        }
        Ok(Tour {
            time_s: tour_time(&t, &best),
            order: best.iter().map(|&s| stops[s]).collect(),
            descending_floor_time_s: desc_time,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn permutations(n: usize) -> Vec<Vec<usize>> {
        if n == 0 {
            return vec![vec![]];
        }
        let mut out = Vec::new();
        for p in permutations(n - 1) {
            for i in 0..=p.len() {
                let mut q = p.clone();
                q.insert(i, n - 1);
                out.push(q);
            }
        }
        out
    }

    /// Held-Karp against every permutation on random asymmetric times.
    #[test]
    fn held_karp_is_optimal() {
        let mut s = 3u64;
        for n in 1..=6 {
            let t: Vec<Vec<f64>> = (0..=n)
                .map(|_| {
                    (0..=n)
                        .map(|_| {
                            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                            (s >> 40) as f64 / 1000.0
                        })
                        .collect()
                })
                .collect();
            let best = permutations(n).iter().map(|p| tour_time(&t, p)).fold(f64::INFINITY, f64::min);
            let hk = held_karp(&t, n);
            assert!((tour_time(&t, &hk) - best).abs() < 1e-9, "n = {n}");
            assert!(tour_time(&t, &heuristic(&t, n)) >= best - 1e-9);
        }
    }

    /// Euclidean times between `n + 1` random points of a 60 m × 20 m floor, at 1 m/s.
    fn plane(n: usize, seed: &mut u64) -> Vec<Vec<f64>> {
        let mut next = || {
            *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (*seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let pts: Vec<[f64; 2]> = (0..=n).map(|_| [60.0 * next(), 20.0 * next()]).collect();
        pts.iter().map(|a| pts.iter().map(|b| (a[0] - b[0]).hypot(a[1] - b[1])).collect()).collect()
    }

    /// The heuristic used above 12 stops, alone (no fallback to the floor sort), against the
    /// optimum at 9-12 stops on 40 random floors each. Measured when written: mean 0.83 %
    /// above the optimum, worst 10.46 %; bound at 15 % worst and 2 % mean.
    #[test]
    fn nearest_neighbour_with_2_opt_is_near_held_karp() {
        let mut seed = 17u64;
        let (mut worst, mut sum, mut count) = (0.0f64, 0.0, 0);
        for n in 9..=12 {
            for _ in 0..40 {
                let t = plane(n, &mut seed);
                let best = tour_time(&t, &held_karp(&t, n));
                let h = tour_time(&t, &heuristic(&t, n));
                assert!(h >= best - 1e-9, "the heuristic beat the optimum");
                let gap = h / best - 1.0;
                worst = worst.max(gap);
                sum += gap;
                count += 1;
            }
        }
        let mean = sum / count as f64;
        eprintln!("2-opt above Held-Karp: mean {:.2} %, worst {:.2} %", 100.0 * mean, 100.0 * worst);
        assert!(worst <= 0.15 && mean <= 0.02, "mean {:.3}, worst {:.3}", mean, worst);
    }
}
