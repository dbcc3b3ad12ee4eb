//! Sparse Levenberg-Marquardt over the band (Rösmann et al. 2013: the hyper-graph's
//! Hessian is sparse). In band order it is *banded*, every term touching at most three
//! consecutive poses, so the normal equations are solved by a band Cholesky in
//! O(n·b²) with no symbolic analysis and no allocation beyond the band itself: the
//! structure a general sparse Cholesky (g2o's CSparse, faer) would discover each time.

use storey_cloud::pose::wrap;

use super::band::{Band, DT_MIN_S};
use super::edges::{BANDWIDTH, Cost, Grad, Objective, Sink, dt_var, pose_var, var_count};

/// Normal equations H δ = −b in lower band storage.
pub(crate) struct System {
    n: usize,
    /// `h[i * (B + 1) + (i − j)]` = H[i][j] for `i − B ≤ j ≤ i`.
    h: Vec<f64>,
    b: Vec<f64>,
    cost: f64,
}

const W: usize = BANDWIDTH + 1;

impl System {
    fn new(n: usize) -> System {
        System { n, h: vec![0.0; n * W], b: vec![0.0; n], cost: 0.0 }
    }
}

impl Sink for System {
    fn add_scaled(&mut self, weight: f64, r: f64, g: &Grad, scale: f64) {
        self.cost += weight * r * r;
        if r == 0.0 {
            return;
        }
        let e = g.entries();
        let ws = weight * scale * scale;
        for &(ia, ga) in e {
            self.b[ia] += weight * scale * ga * r;
            for &(ib, gb) in e {
                debug_assert!(ia.abs_diff(ib) <= BANDWIDTH, "a term outside the band: {ia}, {ib}");
                if ia >= ib && ia - ib <= BANDWIDTH {
                    self.h[ia * W + (ia - ib)] += ws * ga * gb;
                }
            }
        }
    }
}

/// Solves (H + λ·(I + diag H)) δ = −b by band Cholesky; `None` when it is not
/// positive definite (the caller raises λ).
fn solve(s: &System, lambda: f64) -> Option<Vec<f64>> {
    let n = s.n;
    let mut l = s.h.clone();
    for i in 0..n {
        l[i * W] += lambda * (1.0 + s.h[i * W]);
    }
    // Row i holds H[i][i−d] at offset d: the entries of a row left of the diagonal,
    // nearest first. The dot products run over slices (no bounds checks in the loops)
    // in the same order as the textbook loops.
    for j in 0..n {
        let lo = j.saturating_sub(BANDWIDTH);
        let mut d = l[j * W];
        for x in l[j * W + 1..j * W + 1 + (j - lo)].iter().rev() {
            d -= x * x;
        }
        if d.is_nan() || d <= 1e-12 {
            return None;
        }
        let d = d.sqrt();
        l[j * W] = d;
        for i in j + 1..(j + W).min(n) {
            let lo = i.saturating_sub(BANDWIDTH);
            let (head, tail) = l.split_at_mut(i * W);
            let row_j = &head[j * W + 1..j * W + 1 + (j - lo)];
            let row_i = &mut tail[..W];
            let off = i - j;
            let mut v = row_i[off];
            for (a, b) in row_i[off + 1..off + 1 + (j - lo)].iter().zip(row_j).rev() {
                v -= a * b;
            }
            row_i[off] = v / d;
        }
    }
    // L y = −b, then Lᵀ δ = y.
    let mut y: Vec<f64> = s.b.iter().map(|v| -v).collect();
    for i in 0..n {
        let lo = i.saturating_sub(BANDWIDTH);
        let row = &l[i * W..i * W + 1 + (i - lo)];
        let mut v = y[i];
        for (a, yk) in row[1..].iter().rev().zip(&y[lo..i]) {
            v -= a * yk;
        }
        y[i] = v / row[0];
    }
    for i in (0..n).rev() {
        let mut v = y[i];
        for k in i + 1..(i + W).min(n) {
            v -= l[k * W + (k - i)] * y[k];
        }
        y[i] = v / l[i * W];
    }
    Some(y)
}

fn apply(band: &Band, delta: &[f64]) -> Band {
    let mut out = band.clone();
    let n = band.len();
    for k in 0..n {
        if let Some(v) = pose_var(k, n) {
            let p = &mut out.poses[k];
            p[0] += delta[v];
            p[1] += delta[v + 1];
            p[2] = wrap(p[2] + delta[v + 2]);
        }
    }
    for i in 0..n - 1 {
        out.dts[i] = (out.dts[i] + delta[dt_var(i)]).max(DT_MIN_S);
    }
    out
}

/// What one optimisation did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveReport {
    /// Cost before and after.
    pub cost: [f64; 2],
    /// Steps taken (accepted).
    pub steps: usize,
}

/// `iterations` Levenberg-Marquardt steps on `band` (Nielsen's damping update: λ falls
/// by a third on success, doubles on failure, at most 10 tries per step).
pub(crate) fn optimize(band: &mut Band, obj: &Objective, iterations: usize, lambda: &mut f64) -> SolveReport {
    let mut report = SolveReport::default();
    if band.len() < 3 {
        return report;
    }
    let nv = var_count(band.len());
    let mut first = None;
    let mut cost = f64::NAN;
    for _ in 0..iterations {
        let mut sys = System::new(nv);
        obj.evaluate(band, &mut sys);
        cost = sys.cost;
        first.get_or_insert(cost);
        if !cost.is_finite() || cost < 1e-12 {
            break;
        }
        let mut improved = false;
        for _ in 0..10 {
            if let Some(delta) = solve(&sys, *lambda).filter(|d| d.iter().all(|v| v.is_finite())) {
                let next = apply(band, &delta);
                let mut c = Cost(0.0);
                obj.evaluate(&next, &mut c);
                if c.0 < cost {
                    *band = next;
                    cost = c.0;
                    *lambda = (*lambda / 3.0).max(1e-9);
                    improved = true;
                    report.steps += 1;
                    break;
                }
            }
            *lambda = (*lambda * 2.0).min(1e9);
        }
        if !improved {
            break;
        }
    }
    report.cost = [first.unwrap_or(cost), cost];
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[allow(clippy::needless_range_loop)] // index arithmetic mirrors the band layout
    fn band_cholesky_matches_a_dense_solve() {
        // A random symmetric positive-definite band matrix.
        let n = 23;
        let mut s = System::new(n);
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 33) as f64 / (1u64 << 31) as f64) - 0.5
        };
        let mut dense = vec![vec![0.0; n]; n];
        for i in 0..n {
            for j in i.saturating_sub(BANDWIDTH)..=i {
                let v = if i == j { 20.0 + rnd() } else { rnd() };
                s.h[i * W + (i - j)] = v;
                dense[i][j] = v;
                dense[j][i] = v;
            }
            s.b[i] = rnd();
        }
        let x = solve(&s, 0.0).expect("positive definite");
        for (i, row) in dense.iter().enumerate() {
            let hx: f64 = row.iter().zip(&x).map(|(a, b)| a * b).sum();
            assert!((hx + s.b[i]).abs() < 1e-10, "row {i}: {hx} vs {}", -s.b[i]);
        }
        let mut s2 = System::new(2);
        s2.h[0] = -1.0;
        assert!(solve(&s2, 0.0).is_none());
    }

    /// Every analytic gradient of the objective against central differences of its cost,
    /// on a bent band with obstacles, people and via-points, limits violated on purpose.
    #[test]
    fn the_objective_gradient_matches_finite_differences() {
        use crate::teb::edges::Associations;
        use crate::teb::footprint::Footprint;
        use crate::teb::options::{Kinematics, TebOptions};
        let poses: Vec<[f64; 3]> = (0..7)
            .map(|i| {
                let t = i as f64;
                [0.4 * t, 0.1 * t * t - 0.2 * t, 0.3 * t - 0.5]
            })
            .collect();
        let band = Band { poses, dts: vec![0.3, 0.25, 0.5, 0.2, 0.35, 0.3] };
        let fp = Footprint::new(&[[0.3, 0.3], [-0.3, 0.3], [-0.3, -0.3], [0.3, -0.3]]).unwrap();
        let assoc = Associations {
            statics: vec![(1, [0.5, 0.5]), (2, [1.0, -0.6]), (3, [1.3, 0.2]), (4, [1.9, 1.0])],
            dynamics: vec![(2, [0.9, 0.6], 0.25), (5, [2.3, 0.9], 0.25)],
            vias: vec![(3, [1.1, 0.1]), (5, [2.0, 0.5])],
        };
        for (kin, reverse, goal) in [
            (Kinematics::DiffDrive, false, Some([0.0, 0.0])),
            (Kinematics::CarLike { min_turning_radius_m: 1.0 }, true, None),
        ] {
            let mut o = TebOptions { kinematics: kin, v_max_mps: 0.5, w_max_rps: 0.4, ..TebOptions::default() };
            o.weights.shortest_path = 0.5;
            o.inflation_dist_m = 0.8;
            let obj = Objective {
                o: &o,
                footprint: &fp,
                start_velocity: [0.3, 0.1],
                goal_velocity: goal,
                reverse,
                assoc: &assoc,
            };
            let nv = var_count(band.len());
            let mut sys = System::new(nv);
            obj.evaluate(&band, &mut sys);
            assert!(sys.cost > 1.0, "the band violates its limits: {}", sys.cost);
            let cost = |b: &Band| {
                let mut c = Cost(0.0);
                obj.evaluate(b, &mut c);
                c.0
            };
            for v in 0..nv {
                let h = 1e-6;
                let mut d = vec![0.0; nv];
                d[v] = h;
                let plus = cost(&apply(&band, &d));
                d[v] = -h;
                let minus = cost(&apply(&band, &d));
                let num = (plus - minus) / (2.0 * h);
                let ana = 2.0 * sys.b[v];
                assert!(
                    (num - ana).abs() <= 1e-4 * (1.0 + num.abs()),
                    "{kin:?} variable {v}: numeric {num}, analytic {ana}"
                );
            }
        }
    }
}
