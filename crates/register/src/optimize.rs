//! The optimizer all methods share: Gauss-Newton or Levenberg-Marquardt on SE(3) over a
//! sum of per-point terms, reduced in parallel (or serially: the reference).

use crate::se3::retract;
use crate::sym::{self, Sym3};
use nalgebra::{Isometry3, Matrix3, Matrix6, SymmetricEigen, Vector3, Vector6};
use rayon::prelude::*;

/// How each iteration steps (in a file: `method = "gauss_newton"` or
/// `method = { levenberg_marquardt = { initial_lambda = 1e-4 } }`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Full Gauss-Newton (or Newton, for NDT) steps: fastest when started close.
    GaussNewton,
    /// Damped steps `(H + λ·max(diag H)·I) δ = -b`, accepted only when the cost drops
    /// (λ ÷ 10), else retried with λ × 10: a bounded, monotone line search.
    LevenbergMarquardt {
        /// Initial relative damping.
        initial_lambda: f64,
    },
}

/// Iteration settings (defaults from small_gicp's `RegistrationSetting`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimizerOptions {
    /// Most outer iterations.
    pub max_iterations: usize,
    /// Converged when a step rotates less than this (rad; small_gicp: 0.1°).
    pub rotation_eps_rad: f64,
    /// ... and translates less than this (m; small_gicp: 1 mm).
    pub translation_eps_m: f64,
    /// Step rule.
    pub method: Method,
    /// Longest translation one step may take (m); longer steps are scaled down.
    pub max_step_m: f64,
    /// Below this ratio of smallest to largest eigenvalue (in the translation or the
    /// rotation block of H) the problem is reported degenerate. On the real scan pair the
    /// ratios are 0.15-0.5; a single plane under GICP's plane regularization gives 1e-3.
    pub degenerate_ratio: f64,
    /// Sum the per-point terms on rayon's pool (else serially, the reference order).
    pub parallel: bool,
    /// Move in x, y, z and yaw only: roll and pitch stay the start's (clouds of level
    /// floors, stacked on each other). The steps rotate about the z axis only.
    pub planar: bool,
}

impl Default for OptimizerOptions {
    fn default() -> Self {
        OptimizerOptions {
            max_iterations: 20,
            rotation_eps_rad: 0.1f64.to_radians(),
            translation_eps_m: 1e-3,
            method: Method::GaussNewton,
            max_step_m: 1.0,
            degenerate_ratio: 1e-2,
            parallel: true,
            planar: false,
        }
    }
}

/// The fields of an [`OptimizerOptions`] a file names, laid over a method's own defaults
/// (NDT's optimizer is not [`OptimizerOptions::default`]: a `[ndt.optimizer]` table that
/// names only `max_iterations` keeps NDT's Levenberg-Marquardt).
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct OptimizerPatch {
    max_iterations: Option<usize>,
    rotation_eps_rad: Option<f64>,
    translation_eps_m: Option<f64>,
    method: Option<Method>,
    max_step_m: Option<f64>,
    degenerate_ratio: Option<f64>,
    parallel: Option<bool>,
    planar: Option<bool>,
}

impl OptimizerPatch {
    /// `base` with the named fields replaced.
    pub(crate) fn over(self, base: OptimizerOptions) -> OptimizerOptions {
        OptimizerOptions {
            max_iterations: self.max_iterations.unwrap_or(base.max_iterations),
            rotation_eps_rad: self.rotation_eps_rad.unwrap_or(base.rotation_eps_rad),
            translation_eps_m: self.translation_eps_m.unwrap_or(base.translation_eps_m),
            method: self.method.unwrap_or(base.method),
            max_step_m: self.max_step_m.unwrap_or(base.max_step_m),
            degenerate_ratio: self.degenerate_ratio.unwrap_or(base.degenerate_ratio),
            parallel: self.parallel.unwrap_or(base.parallel),
            planar: self.planar.unwrap_or(base.planar),
        }
    }
}

/// The sum of per-point terms at one pose: cost ≈ `error + bᵀδ + ½ δᵀHδ`.
#[derive(Clone, Copy, Debug)]
pub struct Linearized {
    /// 6x6 (Gauss-)Newton Hessian, `[ω, v]` order.
    pub h: Matrix6<f64>,
    /// Gradient.
    pub b: Vector6<f64>,
    /// Cost.
    pub error: f64,
    /// Points that contributed.
    pub inliers: usize,
}

/// The running sum of per-point terms, with the Hessian kept as its 21 distinct entries:
/// the blocks of `Jᵀ M J` for `J = [-[x]×, I]` are `[x]×ᵀ M [x]×` (rotation, symmetric),
/// `[x]× M` (rotation × translation) and `M` (translation, symmetric). Summing those
/// directly instead of a full 6x6 per residual: VGICP's align on the real pair 19.2 ->
/// 16.4 M instructions (NDT's, which lifts once per point, is unchanged).
#[derive(Clone, Copy, Debug)]
pub struct Terms {
    /// Rotation block, upper triangle: (0,0), (0,1), (0,2), (1,1), (1,2), (2,2).
    rr: Sym3,
    /// Rotation × translation block, row-major (row: rotation axis).
    rt: [f64; 9],
    /// Translation block, upper triangle as `rr`.
    tt: Sym3,
    /// Gradient.
    b: [f64; 6],
    /// Cost.
    pub error: f64,
    /// Points that contributed.
    pub inliers: usize,
}

impl Terms {
    /// Nothing summed yet.
    pub fn zero() -> Self {
        Terms { rr: [0.0; 6], rt: [0.0; 9], tt: [0.0; 6], b: [0.0; 6], error: 0.0, inliers: 0 }
    }

    /// `H += w·Jᵀ M J` for `J = [-[x]×, I]` (`x` the transformed point, `M` symmetric,
    /// given by its upper triangle in the order of `rr`): one residual's (Gauss-)Newton
    /// Hessian in the target frame.
    #[inline]
    pub fn add_hessian(&mut self, x: &Vector3<f64>, m: &Sym3, w: f64) {
        let (px, py, pz) = (x.x, x.y, x.z);
        let [m00, m01, m02, m11, m12, m22] = m.map(|v| v * w);
        // A = [x]× M, rows of [x]× = (0,-z,y), (z,0,-x), (-y,x,0).
        let a = [
            -pz * m01 + py * m02,
            -pz * m11 + py * m12,
            -pz * m12 + py * m22,
            pz * m00 - px * m02,
            pz * m01 - px * m12,
            pz * m02 - px * m22,
            -py * m00 + px * m01,
            -py * m01 + px * m11,
            -py * m02 + px * m12,
        ];
        // [x]×ᵀ M [x]× = -A [x]×; columns of [x]× = (0,z,-y), (-z,0,x), (y,-x,0).
        let rr = [
            a[2] * py - a[1] * pz,
            a[0] * pz - a[2] * px,
            a[1] * px - a[0] * py,
            a[3] * pz - a[5] * px,
            a[4] * px - a[3] * py,
            a[7] * px - a[6] * py,
        ];
        for (s, v) in self.rr.iter_mut().zip(rr) {
            *s += v;
        }
        for (s, v) in self.rt.iter_mut().zip(a) {
            *s += v;
        }
        for (s, v) in self.tt.iter_mut().zip([m00, m01, m02, m11, m12, m22]) {
            *s += v;
        }
    }

    /// `b += w·Jᵀ y = w·[x × y, y]`: with `y = M r`, one residual's gradient direction.
    #[inline]
    pub fn add_gradient(&mut self, x: &Vector3<f64>, y: &Vector3<f64>, w: f64) {
        let c = x.cross(y);
        for (s, v) in self.b.iter_mut().zip([c.x, c.y, c.z, y.x, y.y, y.z]) {
            *s += w * v;
        }
    }

    /// Adds a symmetric term (upper triangle, as `rr`) to the rotation block only.
    #[inline]
    pub fn add_rotation_block(&mut self, r: &Sym3) {
        for (s, v) in self.rr.iter_mut().zip(r) {
            *s += v;
        }
    }

    fn add(mut self, o: Terms) -> Self {
        let sum = |a: &mut [f64], b: &[f64]| a.iter_mut().zip(b).for_each(|(a, b)| *a += b);
        sum(&mut self.rr, &o.rr);
        sum(&mut self.rt, &o.rt);
        sum(&mut self.tt, &o.tt);
        sum(&mut self.b, &o.b);
        self.error += o.error;
        self.inliers += o.inliers;
        self
    }

    /// The full 6x6 system.
    pub fn linearized(&self) -> Linearized {
        let rt = Matrix3::from_row_slice(&self.rt);
        let mut h = Matrix6::zeros();
        h.fixed_view_mut::<3, 3>(0, 0).copy_from(&sym::full(&self.rr));
        h.fixed_view_mut::<3, 3>(0, 3).copy_from(&rt);
        h.fixed_view_mut::<3, 3>(3, 0).copy_from(&rt.transpose());
        h.fixed_view_mut::<3, 3>(3, 3).copy_from(&sym::full(&self.tt));
        Linearized { h, b: Vector6::from_column_slice(&self.b), error: self.error, inliers: self.inliers }
    }
}

/// A pose as a rotation matrix and a translation, converted once per linearization.
#[derive(Clone, Copy, Debug)]
pub struct Pose {
    /// Rotation.
    pub rot: Matrix3<f64>,
    /// Translation.
    pub t: Vector3<f64>,
}

impl Pose {
    /// From an isometry.
    pub fn new(t: &Isometry3<f64>) -> Self {
        Pose { rot: t.rotation.to_rotation_matrix().into_inner(), t: t.translation.vector }
    }

    /// `R p + t`.
    #[inline]
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot * p + self.t
    }
}

/// What a method supplies: its per-point terms at a pose.
pub trait Objective: Sync {
    /// Number of source points.
    fn len(&self) -> usize;
    /// Adds point `i`'s terms at pose `t` to `acc`; `with_derivatives == false` asks for
    /// the cost only.
    fn accumulate(&self, i: usize, t: &Pose, with_derivatives: bool, acc: &mut Terms);
}

const CHUNK: usize = 256;
/// Eigenvalues of H below this share of the largest count as zero in a degenerate solve.
const SINGULAR_RATIO: f64 = 1e-10;

/// Sums every point's terms at `t`.
pub fn linearize(obj: &impl Objective, t: &Isometry3<f64>, derivatives: bool, parallel: bool) -> Linearized {
    let n = obj.len();
    let t = &Pose::new(t);
    let chunk = |c: usize| {
        let mut acc = Terms::zero();
        for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
            obj.accumulate(i, t, derivatives, &mut acc);
        }
        acc
    };
    let chunks = n.div_ceil(CHUNK);
    // The chunks are summed in order whatever the thread count: rayon's `reduce` pairs
    // them as the work was split (which depends on stealing), so its sums differed in the
    // last bits from run to run, and a simulated day with them.
    let sum = if parallel {
        let parts: Vec<Terms> = (0..chunks).into_par_iter().map(chunk).collect();
        parts.into_iter().fold(Terms::zero(), Terms::add)
    } else {
        (0..chunks).map(chunk).fold(Terms::zero(), Terms::add)
    };
    sum.linearized()
}

/// Where the optimization ended.
#[derive(Clone, Copy, Debug)]
pub struct Outcome {
    /// Final pose.
    pub transform: Isometry3<f64>,
    /// The last step was below both thresholds.
    pub converged: bool,
    /// Outer iterations run.
    pub iterations: usize,
    /// The terms at the last linearization.
    pub last: Linearized,
    /// H had a nearly unconstrained direction.
    pub degenerate: bool,
}

/// Is either 3x3 block of H (rotation, translation) nearly singular?
fn is_degenerate(h: &Matrix6<f64>, ratio: f64) -> bool {
    [0, 3].iter().any(|&k| {
        let e = SymmetricEigen::new(h.fixed_view::<3, 3>(k, k).into_owned()).eigenvalues;
        let (lo, hi) = (e.min(), e.max());
        !(hi > 0.0 && lo > ratio * hi && lo.is_finite())
    })
}

/// Solves `(H + damping·I) δ = -b`; `None` when not positive definite. A degenerate H
/// is solved in its well-constrained eigen-directions only.
fn solve(h: &Matrix6<f64>, b: &Vector6<f64>, damping: f64, degenerate: Option<f64>) -> Option<Vector6<f64>> {
    let a = h + Matrix6::identity() * damping;
    if let Some(ratio) = degenerate {
        let eig = SymmetricEigen::new(a);
        let top = eig.eigenvalues.max();
        if top.is_nan() || top <= 0.0 {
            return None;
        }
        let mut x = Vector6::zeros();
        for (k, &l) in eig.eigenvalues.iter().enumerate() {
            if l > ratio * top {
                let u = eig.eigenvectors.column(k);
                x -= u * (u.dot(b) / l);
            }
        }
        return Some(x);
    }
    a.cholesky().map(|c| c.solve(&-b))
}

/// Whether step `d` is below both convergence thresholds.
fn small(d: &Vector6<f64>, o: &OptimizerOptions) -> bool {
    d.fixed_rows::<3>(0).norm() < o.rotation_eps_rad && d.fixed_rows::<3>(3).norm() < o.translation_eps_m
}

fn clamp_step(mut d: Vector6<f64>, max_step: f64) -> Vector6<f64> {
    let v = d.fixed_rows::<3>(3).norm();
    if v > max_step {
        d *= max_step / v;
    }
    d
}

/// `lin` with roll and pitch (δ's first two rows) held: their gradient zero and their
/// rows and columns of H cut loose, with H's largest diagonal on their diagonal (so
/// that the held directions neither move nor read as degenerate).
fn hold_roll_pitch(mut lin: Linearized) -> Linearized {
    let top = lin.h.diagonal().max().max(1e-12);
    for k in 0..2 {
        lin.h.row_mut(k).fill(0.0);
        lin.h.column_mut(k).fill(0.0);
        lin.h[(k, k)] = top;
        lin.b[k] = 0.0;
    }
    lin
}

/// Minimizes `obj` from `init`.
pub fn optimize(obj: &impl Objective, init: &Isometry3<f64>, o: &OptimizerOptions) -> Outcome {
    let linearize = |obj, t: &Isometry3<f64>, derivatives, parallel| {
        let lin = linearize(obj, t, derivatives, parallel);
        if o.planar && derivatives { hold_roll_pitch(lin) } else { lin }
    };
    let mut t = *init;
    let mut lin = linearize(obj, &t, true, o.parallel);
    let mut lambda = match o.method {
        Method::GaussNewton => 0.0,
        Method::LevenbergMarquardt { initial_lambda } => initial_lambda,
    };
    let mut outcome = Outcome { transform: t, converged: false, iterations: 0, last: lin, degenerate: false };
    for it in 0..o.max_iterations {
        outcome.iterations = it + 1;
        if lin.inliers == 0 {
            break;
        }
        let degenerate = is_degenerate(&lin.h, o.degenerate_ratio);
        outcome.degenerate = degenerate;
        // Numerically singular directions (not merely weak ones) are not moved along.
        let deg = degenerate.then_some(SINGULAR_RATIO);
        let scale = lin.h.diagonal().max().max(1e-12);
        let step = match o.method {
            Method::GaussNewton => {
                let Some(d) =
                    solve(&lin.h, &lin.b, 1e-9 * scale, deg).or_else(|| solve(&lin.h, &lin.b, 1e-3 * scale, deg))
                else {
                    break;
                };
                let d = clamp_step(d, o.max_step_m);
                t = retract(&t, &d);
                Some((d, None))
            }
            Method::LevenbergMarquardt { .. } => {
                let mut accepted = None;
                for _ in 0..12 {
                    if let Some(d) = solve(&lin.h, &lin.b, lambda * scale, deg) {
                        let d = clamp_step(d, o.max_step_m);
                        let cand = retract(&t, &d);
                        if small(&d, o) {
                            // A step this small ends the run if it lowers the cost: its
                            // derivatives would go unused, so only the cost is evaluated.
                            let next = linearize(obj, &cand, false, o.parallel);
                            if next.inliers > 0 && next.error <= lin.error {
                                t = cand;
                                lin.error = next.error;
                                lin.inliers = next.inliers;
                                accepted = Some((d, None));
                                break;
                            }
                            lambda *= 10.0;
                            continue;
                        }
                        // Linearize at the candidate: if it is accepted, that is the next
                        // iteration's linearization, so an accepted step costs one pass.
                        let next = linearize(obj, &cand, true, o.parallel);
                        if next.inliers > 0 && next.error <= lin.error {
                            t = cand;
                            lambda = (lambda / 10.0).max(1e-12);
                            accepted = Some((d, Some(next)));
                            break;
                        }
                    }
                    lambda *= 10.0;
                }
                accepted
            }
        };
        let Some((d, next)) = step else {
            // No step lowers the cost: at a minimum within numerical precision.
            outcome.converged = true;
            break;
        };
        if small(&d, o) {
            // A tiny step: the last linearization stands for the final pose.
            if let Some(next) = next {
                lin = next;
            }
            outcome.converged = true;
            break;
        }
        let previous = (outcome.transform, lin);
        lin = next.unwrap_or_else(|| linearize(obj, &t, true, o.parallel));
        if lin.inliers == 0 {
            // The step left every correspondence behind: keep the last pose that had some.
            (t, lin) = previous;
            break;
        }
        outcome.transform = t;
    }
    outcome.transform = t;
    outcome.last = lin;
    outcome
}
