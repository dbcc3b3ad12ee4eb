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
    /// TSPLIB's `GEO` distance (its documentation's formula: degrees.minutes coordinates, the
    /// idealised sphere of radius 6378.388 km, whole kilometres rounded up).
    fn geo(pts: &[[f64; 2]]) -> Vec<Vec<f64>> {
        let rad = |x: f64| {
            let deg = x.trunc();
            std::f64::consts::PI * (deg + 5.0 * (x - deg) / 3.0) / 180.0
        };
        let ll: Vec<[f64; 2]> = pts.iter().map(|p| [rad(p[0]), rad(p[1])]).collect();
        ll.iter()
            .map(|a| {
                ll.iter()
                    .map(|b| {
                        let (q1, q2, q3) = ((a[1] - b[1]).cos(), (a[0] - b[0]).cos(), (a[0] + b[0]).cos());
                        let d = 6378.388 * (0.5 * ((1.0 + q1) * q2 - (1.0 - q1) * q3)).clamp(-1.0, 1.0).acos();
                        if a == b { 0.0 } else { (d + 1.0).trunc() }
                    })
                    .collect()
            })
            .collect()
    }

    /// TSPLIB's `ATT` (pseudo-Euclidean) distance.
    fn att(pts: &[[f64; 2]]) -> Vec<Vec<f64>> {
        pts.iter()
            .map(|a| {
                pts.iter()
                    .map(|b| {
                        let r = (((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)) / 10.0).sqrt();
                        let t = r.round();
                        if t < r { t + 1.0 } else { t }
                    })
                    .collect()
            })
            .collect()
    }

    /// Three public TSPLIB instances with their proven optima (TSPLIB95's list of optimal
    /// tour lengths): burma14 3323, ulysses16 6859 (GEO), att48 10628 (ATT). City 1 is the
    /// start, the others the stops. Held-Karp must find the optimum exactly; the heuristic
    /// alone (nearest neighbour + 2-opt, what runs above 12 stops) is bounded by what it
    /// measured when written: burma14 +1.4 %, ulysses16 +0.7 %, att48 +3.1 % (bound 5 %).
    #[test]
    fn public_tsplib_instances_against_their_optima() {
        #[rustfmt::skip]
        let burma14 = [
            [16.47, 96.10], [16.47, 94.44], [20.09, 92.54], [22.39, 93.37], [25.23, 97.24], [22.00, 96.05],
            [20.47, 97.02], [17.20, 96.29], [16.30, 97.38], [14.05, 98.12], [16.53, 97.38], [21.52, 95.59],
            [19.41, 97.13], [20.09, 94.55],
        ];
        #[rustfmt::skip]
        let ulysses16 = [
            [38.24, 20.42], [39.57, 26.15], [40.56, 25.32], [36.26, 23.12], [33.48, 10.54], [37.56, 12.19],
            [38.42, 13.11], [37.52, 20.44], [41.23, 9.10], [41.17, 13.05], [36.08, -5.21], [38.47, 15.13],
            [38.15, 15.35], [37.51, 15.17], [35.49, 14.32], [39.36, 19.56],
        ];
        #[rustfmt::skip]
        let att48 = [
            [6734., 1453.], [2233., 10.], [5530., 1424.], [401., 841.], [3082., 1644.], [7608., 4458.],
            [7573., 3716.], [7265., 1268.], [6898., 1885.], [1112., 2049.], [5468., 2606.], [5989., 2873.],
            [4706., 2674.], [4612., 2035.], [6347., 2683.], [6107., 669.], [7611., 5184.], [7462., 3590.],
            [7732., 4723.], [5900., 3561.], [4483., 3369.], [6101., 1110.], [5199., 2182.], [1633., 2809.],
            [4307., 2322.], [675., 1006.], [7555., 4819.], [7541., 3981.], [3177., 756.], [7352., 4506.],
            [7545., 2801.], [3245., 3305.], [6426., 3173.], [4608., 1198.], [23., 2216.], [7248., 3779.],
            [7762., 4595.], [7392., 2244.], [3484., 2829.], [6271., 2135.], [4985., 140.], [1916., 1569.],
            [7280., 4899.], [7509., 3239.], [10., 2676.], [6807., 2993.], [5185., 3258.], [3023., 1942.],
        ];
        // att48's optimal tour (TSPLIB's att48.opt.tour, from city 1): checks the distance.
        #[rustfmt::skip]
        let att48_tour = [
            8, 38, 31, 44, 18, 7, 28, 6, 37, 19, 27, 17, 43, 30, 36, 46, 33, 20, 47, 21, 32, 39, 48, 5, 42, 24,
            10, 45, 35, 4, 26, 2, 29, 34, 41, 16, 22, 3, 23, 14, 25, 13, 11, 12, 15, 40, 9,
        ];
        let t = att(&att48);
        let stops: Vec<usize> = att48_tour.iter().map(|c| c - 2).collect();
        assert_eq!(tour_time(&t, &stops), 10628.0, "att48's optimal tour under the ATT distance");
        for (name, t, optimum, exact) in [
            ("burma14", geo(&burma14), 3323.0, true),
            ("ulysses16", geo(&ulysses16), 6859.0, true),
            ("att48", t, 10628.0, false),
        ] {
            let n = t.len() - 1;
            if exact {
                assert_eq!(tour_time(&t, &held_karp(&t, n)), optimum, "{name}: Held-Karp");
            }
            let h = tour_time(&t, &heuristic(&t, n));
            eprintln!(
                "{name}: the heuristic {h} against the optimum {optimum} (+{:.1} %)",
                100.0 * (h / optimum - 1.0)
            );
            assert!(h >= optimum && h <= 1.05 * optimum, "{name}: the heuristic's {h} against {optimum}");
        }
    }
}
