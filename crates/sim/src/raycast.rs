//! Ray casting against one floor: the floor and ceiling planes, walls and boxes through a
//! 2D uniform grid (Amanatides-Woo traversal), and the moving parts (landing doors, people)
//! tested directly. Mirrors reflect (returns appear behind the mirror, as in Fig. 7).

use crate::world::{Aabb, BOX_BASE, CELL_M, FloorGeom, Segment};

/// A standing cylinder (a person).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cylinder {
    /// Centre.
    pub c: [f64; 2],
    /// Radius (m).
    pub r: f64,
    /// Bottom (m).
    pub z0: f64,
    /// Top (m).
    pub z1: f64,
}

/// What a ray sees on one floor.
#[derive(Clone, Debug)]
pub struct Scene<'a> {
    /// The floor's static geometry.
    pub floor: &'a FloorGeom,
    /// Moving walls (landing door leaves).
    pub dynamic: Vec<Segment>,
    /// People.
    pub people: Vec<Cylinder>,
}

/// The first surface a ray meets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Distance along the ray (m).
    pub t: f64,
    /// Unit surface normal facing the ray.
    pub normal: [f64; 3],
    /// The surface is a mirror at the hit point.
    pub mirror: bool,
}

const EPS: f64 = 1e-7;

fn hit_segment(s: &Segment, o: [f64; 3], d: [f64; 3], best: &mut Option<Hit>, tmax: f64) {
    let e = [s.b[0] - s.a[0], s.b[1] - s.a[1]];
    let den = d[0] * e[1] - d[1] * e[0];
    if den.abs() < 1e-12 {
        return;
    }
    let ao = [s.a[0] - o[0], s.a[1] - o[1]];
    let t = (ao[0] * e[1] - ao[1] * e[0]) / den;
    let u = (ao[0] * d[1] - ao[1] * d[0]) / den;
    let limit = best.map_or(tmax, |h| h.t);
    if t <= EPS || t >= limit || !(-1e-9..=1.0 + 1e-9).contains(&u) {
        return;
    }
    let z = o[2] + t * d[2];
    if z < s.z0 || z > s.z1 {
        return;
    }
    let len = (e[0] * e[0] + e[1] * e[1]).sqrt();
    let mut n = [-e[1] / len, e[0] / len, 0.0];
    if n[0] * d[0] + n[1] * d[1] > 0.0 {
        n = [-n[0], -n[1], 0.0];
    }
    *best = Some(Hit { t, normal: n, mirror: z >= s.mirror_from });
}

fn hit_box(b: &Aabb, o: [f64; 3], d: [f64; 3], best: &mut Option<Hit>, tmax: f64) {
    let mut t0 = f64::NEG_INFINITY;
    let mut t1 = f64::INFINITY;
    let mut axis = 0;
    for k in 0..3 {
        if d[k].abs() < 1e-15 {
            if o[k] < b.min[k] || o[k] > b.max[k] {
                return;
            }
            continue;
        }
        let inv = 1.0 / d[k];
        let (mut a, mut c) = ((b.min[k] - o[k]) * inv, (b.max[k] - o[k]) * inv);
        if a > c {
            std::mem::swap(&mut a, &mut c);
        }
        if a > t0 {
            t0 = a;
            axis = k;
        }
        t1 = t1.min(c);
    }
    let limit = best.map_or(tmax, |h| h.t);
    if t0 > t1 || t0 <= EPS || t0 >= limit {
        return;
    }
    let mut n = [0.0; 3];
    n[axis] = -d[axis].signum();
    *best = Some(Hit { t: t0, normal: n, mirror: false });
}

fn hit_cylinder(c: &Cylinder, o: [f64; 3], d: [f64; 3], best: &mut Option<Hit>, tmax: f64) {
    let (px, py) = (o[0] - c.c[0], o[1] - c.c[1]);
    let a = d[0] * d[0] + d[1] * d[1];
    if a < 1e-15 {
        return;
    }
    let b = px * d[0] + py * d[1];
    let cc = px * px + py * py - c.r * c.r;
    let disc = b * b - a * cc;
    if disc < 0.0 || cc < 0.0 {
        return; // misses, or the ray starts inside
    }
    let t = (-b - disc.sqrt()) / a;
    let limit = best.map_or(tmax, |h| h.t);
    if t <= EPS || t >= limit {
        return;
    }
    let z = o[2] + t * d[2];
    if z < c.z0 || z > c.z1 {
        return;
    }
    let (nx, ny) = ((px + t * d[0]) / c.r, (py + t * d[1]) / c.r);
    *best = Some(Hit { t, normal: [nx, ny, 0.0], mirror: false });
}

impl Scene<'_> {
    /// The first hit along `o + t·d` (`d` a unit vector) closer than `tmax`.
    pub fn cast(&self, o: [f64; 3], d: [f64; 3], tmax: f64) -> Option<Hit> {
        let f = self.floor;
        let mut best: Option<Hit> = None;
        if d[2] < -1e-12 {
            let t = (f.z0 - o[2]) / d[2];
            if t > EPS && t < tmax {
                best = Some(Hit { t, normal: [0.0, 0.0, 1.0], mirror: false });
            }
        } else if d[2] > 1e-12 {
            let t = (f.z1 - o[2]) / d[2];
            if t > EPS && t < tmax {
                best = Some(Hit { t, normal: [0.0, 0.0, -1.0], mirror: false });
            }
        }
        for s in &self.dynamic {
            hit_segment(s, o, d, &mut best, tmax);
        }
        for c in &self.people {
            hit_cylinder(c, o, d, &mut best, tmax);
        }
        // Grid traversal in the plane.
        let g = &f.grid;
        let [mut i, mut j] = g.cell([o[0], o[1]]);
        let step = |v: f64| if v > 0.0 { 1i64 } else { -1 };
        let (si, sj) = (step(d[0]), step(d[1]));
        let next = |c: usize, s: i64, origin: f64| origin + (c as f64 + if s > 0 { 1.0 } else { 0.0 }) * CELL_M;
        let inf = f64::INFINITY;
        let mut tx = if d[0].abs() > 1e-15 { (next(i, si, g.origin[0]) - o[0]) / d[0] } else { inf };
        let mut ty = if d[1].abs() > 1e-15 { (next(j, sj, g.origin[1]) - o[1]) / d[1] } else { inf };
        let dtx = if d[0].abs() > 1e-15 { CELL_M / d[0].abs() } else { inf };
        let dty = if d[1].abs() > 1e-15 { CELL_M / d[1].abs() } else { inf };
        let mut t_entry = 0.0f64;
        loop {
            for &id in g.items(i, j) {
                if id >= BOX_BASE {
                    hit_box(&f.boxes[(id - BOX_BASE) as usize], o, d, &mut best, tmax);
                } else {
                    hit_segment(&f.segments[id as usize], o, d, &mut best, tmax);
                }
            }
            let limit = best.map_or(tmax, |h| h.t);
            let t_exit = tx.min(ty);
            if t_exit >= limit || t_entry >= limit || !t_exit.is_finite() {
                break;
            }
            t_entry = t_exit;
            if tx < ty {
                let ni = i as i64 + si;
                if ni < 0 || ni >= g.dims[0] as i64 {
                    break;
                }
                i = ni as usize;
                tx += dtx;
            } else {
                let nj = j as i64 + sj;
                if nj < 0 || nj >= g.dims[1] as i64 {
                    break;
                }
                j = nj as usize;
                ty += dty;
            }
        }
        best
    }

    /// Follows a ray through up to `bounces` mirror reflections: the apparent range (the
    /// whole path length, reported along the original direction) and whether a mirror
    /// was on the way. `None`: nothing within `range_max`.
    pub fn trace(&self, o: [f64; 3], d: [f64; 3], range_max: f64, bounces: usize) -> Option<(f64, bool)> {
        let (mut o, mut d) = (o, d);
        let mut travelled = 0.0;
        let mut mirrored = false;
        for _ in 0..=bounces {
            let hit = self.cast(o, d, range_max - travelled)?;
            if !hit.mirror {
                return Some((travelled + hit.t, mirrored));
            }
            mirrored = true;
            travelled += hit.t;
            o = [o[0] + d[0] * hit.t, o[1] + d[1] * hit.t, o[2] + d[2] * hit.t];
            let dn = d[0] * hit.normal[0] + d[1] * hit.normal[1] + d[2] * hit.normal[2];
            d = [d[0] - 2.0 * dn * hit.normal[0], d[1] - 2.0 * dn * hit.normal[1], d[2] - 2.0 * dn * hit.normal[2]];
        }
        None
    }
}
