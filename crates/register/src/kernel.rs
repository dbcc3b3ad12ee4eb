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
        match *self {
            RobustKernel::None => (1.0, 0.5 * e2),
            RobustKernel::Huber { delta } => {
                let e = e2.sqrt();
                if e <= delta { (1.0, 0.5 * e2) } else { (delta / e, delta * (e - 0.5 * delta)) }
            }
            RobustKernel::GemanMcClure { c } => {
                let c2 = c * c;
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
