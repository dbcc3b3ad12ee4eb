//! Scan-to-map registration in the window and the acceptance tests (overlap, RMSE, the
//! jump from the prediction, the overlap's fall).

use super::*;

impl Localizer {
    pub(super) fn align(
        &self,
        source: &GaussianCloud,
        guess: &Isometry3<f64>,
        iterations: usize,
    ) -> Option<Registration> {
        let w = self.window.as_ref()?;
        let optimizer = OptimizerOptions { max_iterations: iterations, ..OptimizerOptions::default() };
        match (&w.vgicp, &w.gicp) {
            (Some(map), _) => {
                align_vgicp(map, source, guess, &VgicpOptions { optimizer, ..VgicpOptions::default() }).ok()
            }
            (_, Some(cloud)) => align_gicp(
                cloud,
                source,
                guess,
                &GicpOptions { max_correspondence_m: self.o.resolution_m * 2.0, optimizer, ..GicpOptions::default() },
            )
            .ok(),
            _ => None,
        }
    }

    pub(super) fn acceptable(
        &self,
        r: &Registration,
        prediction: &Isometry3<f64>,
    ) -> std::result::Result<(), Rejection> {
        let jump = prediction.inverse() * r.transform;
        let (dt, dr) = (jump.translation.vector.norm(), jump.rotation.angle());
        if !r.converged {
            return Err(Rejection::NotConverged { iterations: r.iterations });
        }
        if r.overlap < self.o.min_weak_overlap {
            return Err(Rejection::LowOverlap { overlap: r.overlap, min: self.o.min_weak_overlap });
        }
        // A partial match (a crowd, doors changed) is believed only where it confirms the
        // prediction; a jump on weak evidence is how a kidnapping or aliasing looks.
        if let Some(last) = self.last_overlap
            && r.overlap < self.o.min_overlap
            && r.overlap < last - self.o.max_overlap_drop
        {
            return Err(Rejection::OverlapFell { from: last, to: r.overlap });
        }
        if r.overlap < self.o.min_overlap && (dt > self.o.weak_jump_m || dr > self.o.weak_jump_rad) {
            return Err(Rejection::WeakCorrection {
                overlap: r.overlap,
                min: self.o.min_overlap,
                jump_m: dt,
                jump_rad: dr,
            });
        }
        if r.inlier_rmse_m > self.o.max_rmse_m {
            return Err(Rejection::Rmse { rmse_m: r.inlier_rmse_m, max_m: self.o.max_rmse_m });
        }
        if dt > self.o.max_jump_m || dr > self.o.max_jump_rad {
            return Err(Rejection::Jump { jump_m: dt, jump_rad: dr });
        }
        Ok(())
    }
}
