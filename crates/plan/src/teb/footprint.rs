//! The base's outline as the band sees it: signed distance from a footprint polygon at a
//! pose to a point, with its analytic gradient in the pose (teb_local_planner's
//! `PolygonRobotFootprint`, made signed so that an obstacle inside the outline still has a
//! gradient pointing out of it).

use crate::error::{PlanError, Result};

/// A convex or concave simple polygon in the base frame (m; x forward, y left).
#[derive(Clone, Debug, PartialEq)]
pub struct Footprint {
    vertices: Vec<[f64; 2]>,
    /// Each edge from vertex i to i + 1 (wrapping): its start, its vector and its squared
    /// length, computed once (the clearance runs tens of thousands of times a cycle).
    edges: Vec<([f64; 2], [f64; 2], f64)>,
    radius: f64,
    /// Distance from the origin to the outline when the origin is inside it: the disc of
    /// this radius lies inside the footprint.
    inradius: Option<f64>,
}

/// Signed distance of a point to a footprint at a pose (m; negative inside) and its
/// gradient in the pose's (x, y, θ).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Clearance {
    /// Signed distance (m).
    pub distance_m: f64,
    /// ∂distance/∂(x, y, θ) of the pose.
    pub gradient: [f64; 3],
}

impl Footprint {
    /// A footprint from at least three finite vertices (either winding).
    pub fn new(vertices: &[[f64; 2]]) -> Result<Footprint> {
        if vertices.len() < 3 || vertices.iter().flatten().any(|v| !v.is_finite()) {
            return Err(PlanError::Setting {
                name: "footprint".into(),
                value: format!("{vertices:?}"),
                expected: "at least 3 finite vertices",
            });
        }
        let radius = vertices.iter().map(|v| v[0].hypot(v[1])).fold(0.0, f64::max);
        let n = vertices.len();
        let edges = (0..n)
            .map(|i| {
                let (a, b) = (vertices[i], vertices[(i + 1) % n]);
                let e = [b[0] - a[0], b[1] - a[1]];
                (a, e, e[0] * e[0] + e[1] * e[1])
            })
            .collect();
        let mut f = Footprint { vertices: vertices.to_vec(), edges, radius, inradius: None };
        let d = -f.clearance_rotated([0.0; 3], (0.0, 1.0), [0.0, 0.0]).distance_m;
        f.inradius = (d > 0.0).then_some(d);
        Ok(f)
    }

    /// Distance from the base origin to the outline when the origin lies inside it (m):
    /// every point's clearance is then at most its distance from the pose less this.
    pub fn inradius_m(&self) -> Option<f64> {
        self.inradius
    }

    /// The vertices (base frame, m).
    pub fn vertices(&self) -> &[[f64; 2]] {
        &self.vertices
    }

    /// Largest distance of a vertex from the origin (m): the circle that holds the outline.
    pub fn radius_m(&self) -> f64 {
        self.radius
    }

    /// Largest |y| of a vertex (m): half the width across the direction of travel.
    pub fn half_width_m(&self) -> f64 {
        self.vertices.iter().map(|v| v[1].abs()).fold(0.0, f64::max)
    }

    /// Whether a point in the base frame lies inside the outline (even-odd rule).
    pub fn contains_local(&self, q: [f64; 2]) -> bool {
        let mut inside = false;
        let n = self.vertices.len();
        for i in 0..n {
            let (a, b) = (self.vertices[i], self.vertices[(i + 1) % n]);
            if (a[1] > q[1]) != (b[1] > q[1]) {
                let x = a[0] + (q[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
                if q[0] < x {
                    inside = !inside;
                }
            }
        }
        inside
    }

    /// Signed distance from the footprint at `pose` (map frame) to `point` (map frame),
    /// with its gradient in the pose. Where the nearest boundary point is a vertex or
    /// an edge, the gradient is exact (the nearest point's own motion cancels: envelope
    /// theorem); on the medial axis either side's gradient is returned.
    pub fn clearance(&self, pose: [f64; 3], point: [f64; 2]) -> Clearance {
        self.clearance_rotated(pose, pose[2].sin_cos(), point)
    }

    /// [`Footprint::clearance`] with the heading's `(sin, cos)` given (one per pose, not
    /// one per point).
    pub fn clearance_rotated(&self, pose: [f64; 3], (s, c): (f64, f64), point: [f64; 2]) -> Clearance {
        let (dx, dy) = (point[0] - pose[0], point[1] - pose[1]);
        // The point in the base frame: q = Rᵀ (o − t).
        let q = [c * dx + s * dy, -s * dx + c * dy];
        let (mut best, mut nearest) = (f64::INFINITY, q);
        for &(a, e, l2) in &self.edges {
            let t = if l2 > 0.0 { (((q[0] - a[0]) * e[0] + (q[1] - a[1]) * e[1]) / l2).clamp(0.0, 1.0) } else { 0.0 };
            let p = [a[0] + t * e[0], a[1] + t * e[1]];
            let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
            if d2 < best {
                (best, nearest) = (d2, p);
            }
        }
        let d = best.sqrt();
        // A point inside is nearer the outline than the outline's circumradius.
        let sign = if d <= self.radius && self.contains_local(q) { -1.0 } else { 1.0 };
        // Unit normal in the base frame, pointing from the outline to the point outside.
        let m = if d > 1e-12 { [sign * (q[0] - nearest[0]) / d, sign * (q[1] - nearest[1]) / d] } else { [0.0, 0.0] };
        // ∂q/∂t = −Rᵀ, ∂q/∂θ = (q_y, −q_x).
        let gx = -(c * m[0] - s * m[1]);
        let gy = -(s * m[0] + c * m[1]);
        let gt = m[0] * q[1] - m[1] * q[0];
        Clearance { distance_m: sign * d, gradient: [gx, gy, gt] }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Footprint {
        Footprint::new(&[[0.3, 0.3], [-0.3, 0.3], [-0.3, -0.3], [0.3, -0.3]]).unwrap()
    }

    #[test]
    fn distances_match_geometry_and_gradients_match_finite_differences() {
        let f = square();
        assert!((f.clearance([0.0; 3], [1.0, 0.0]).distance_m - 0.7).abs() < 1e-12);
        assert!((f.clearance([0.0; 3], [0.1, 0.0]).distance_m + 0.2).abs() < 1e-12);
        // A quarter turn moves the front to +y.
        let q = f.clearance([1.0, 1.0, std::f64::consts::FRAC_PI_2], [1.0, 2.0]);
        assert!((q.distance_m - 0.7).abs() < 1e-12, "{q:?}");
        for (pose, p) in
            [([0.2, -0.1, 0.4], [1.3, 0.9]), ([0.0, 0.0, -2.0], [0.05, 0.1]), ([1.0, 2.0, 3.0], [0.2, 2.5])]
        {
            let g = f.clearance(pose, p).gradient;
            for k in 0..3 {
                let h = 1e-6;
                let (mut a, mut b) = (pose, pose);
                a[k] += h;
                b[k] -= h;
                let num = (f.clearance(a, p).distance_m - f.clearance(b, p).distance_m) / (2.0 * h);
                assert!((num - g[k]).abs() < 1e-6, "pose {pose:?} point {p:?} d/d{k}: {num} vs {}", g[k]);
            }
        }
    }

    #[test]
    fn bad_polygons_are_refused() {
        assert!(Footprint::new(&[[0.0, 0.0], [1.0, 0.0]]).is_err());
        assert!(Footprint::new(&[[0.0, 0.0], [1.0, f64::NAN], [0.0, 1.0]]).is_err());
    }
}
