//! Robust kernels: iteratively reweighted least squares on the squared Mahalanobis
//! residual `e² = rᵀ M r`.

/// How large residuals are down-weighted.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum RobustKernel {
    /// Plain least squares.
    #[default]
    None,
    /// Quadratic up to `delta`, linear beyond (Mahalanobis units).
    Huber {
        /// Threshold on `sqrt(e²)`.
        delta: f64,
    },
    /// Geman-McClure: residuals far beyond `c` stop pulling.
    GemanMcClure {
        /// Scale on `sqrt(e²)`.
        c: f64,
    },
}

impl RobustKernel {
    /// `(weight, cost)` for a squared residual `e2`.
    pub fn weigh(&self, e2: f64) -> (f64, f64) {
        self.weigher().weigh(e2)
    }

    /// The kernel as the per-point loops evaluate it.
    pub(crate) fn weigher(&self) -> Weigher {
        match *self {
            RobustKernel::None => Weigher { kind: Kind::None, p: 0.0 },
            RobustKernel::Huber { delta } => Weigher { kind: Kind::Huber, p: delta },
            RobustKernel::GemanMcClure { c } => Weigher { kind: Kind::GemanMcClure, p: c },
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    None,
    Huber,
    GemanMcClure,
}

/// A [`RobustKernel`] with its parameter in a plain field (zero for least squares).
///
/// Not an optimisation of the arithmetic but of what it reads: inlined into a per-point
/// loop, `RobustKernel::weigh`'s match had its parameter arithmetic (`c * c`,
/// `0.5 * delta`) hoisted above the branch, which is legal, and for `None` that read
/// the enum's uninitialised payload bytes. In one build every point then stalled on
/// that multiplication (a third of the align's samples under `perf record` fell on it;
/// most likely the bytes held a subnormal, which costs a floating-point assist): the
/// same VGICP align, with the same instruction count, took 3.0-3.8 ms there and
/// 1.6-1.9 ms in another build. Here the parameter is always a defined number.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Weigher {
    kind: Kind,
    p: f64,
}

impl Weigher {
    /// `(weight, cost)` for a squared residual `e2`.
    #[inline]
    pub fn weigh(&self, e2: f64) -> (f64, f64) {
        match self.kind {
            Kind::None => (1.0, 0.5 * e2),
            Kind::Huber => {
                let delta = self.p;
                let e = e2.sqrt();
                if e <= delta { (1.0, 0.5 * e2) } else { (delta / e, delta * (e - 0.5 * delta)) }
            }
            Kind::GemanMcClure => {
                let c2 = self.p * self.p;
                let d = c2 + e2;
                ((c2 / d) * (c2 / d), 0.5 * c2 * e2 / d)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The weight is ρ'(e²)·2 (the IRLS weight), checked by differences.
    #[test]
    fn weights_are_cost_derivatives() {
        for k in [RobustKernel::None, RobustKernel::Huber { delta: 1.0 }, RobustKernel::GemanMcClure { c: 0.7 }] {
            for e2 in [0.01, 0.5, 2.0, 10.0] {
                let h = 1e-6;
                let d = (k.weigh(e2 + h).1 - k.weigh(e2 - h).1) / (2.0 * h);
                assert!((2.0 * d - k.weigh(e2).0).abs() < 1e-5, "{k:?} at {e2}");
            }
        }
    }
}
