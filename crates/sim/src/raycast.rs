//! Ray casting against one floor: the floor and ceiling planes, walls and boxes through a
//! 2D uniform grid (Amanatides-Woo traversal), and the moving parts (landing doors, people)
//! tested directly. Mirrors reflect (returns appear behind the mirror, as in Fig. 7).

use crate::world::{Aabb, BOX_BASE, CELL_M, FloorGeom, Grid, Segment};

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
    /// The robot's body (`[x, y, yaw]` on the floor), seen only in mirrors: a sensor on
    /// the body looks out of it, and a ray that bounces back meets it.
    pub body: Option<[f64; 3]>,
}

/// What kind of thing a ray met.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Surface {
    /// The floor plane.
    Floor,
    /// The ceiling plane.
    Ceiling,
    /// A static wall: building, room, shaft or car wall.
    Wall,
    /// A landing door leaf: the index of the moving wall in [`Scene::dynamic`].
    LandingDoor(usize),
    /// Furniture, stairs (boxes).
    Furniture,
    /// A person.
    Person,
    /// The robot's own body (the sensors on it see it in mirrors only).
    Body,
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
    /// Polished metal: a mirror to the cameras only ([`Segment::polished`]).
    pub polished: bool,
    /// What was hit.
    pub surface: Surface,
}

const EPS: f64 = 1e-7;

/// Visits the cells of `g` along `o + t·d` in the plane, nearest first (Amanatides & Woo
/// 1987), with the ray parameters where the ray enters and leaves each cell; `visit`
/// returns `false` to stop. `t` is in units of `d` (3D distance for a 3D unit ray).
fn walk(g: &Grid, o: [f64; 2], d: [f64; 2], mut visit: impl FnMut(&[u32], f64, f64) -> bool) {
    let [mut i, mut j] = g.cell(o);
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
        let t_exit = tx.min(ty);
        if !visit(g.items(i, j), t_entry, t_exit) || !t_exit.is_finite() {
            return;
        }
        t_entry = t_exit;
        if tx < ty {
            let ni = i as i64 + si;
            if ni < 0 || ni >= g.dims[0] as i64 {
                return;
            }
            i = ni as usize;
            tx += dtx;
        } else {
            let nj = j as i64 + sj;
            if nj < 0 || nj >= g.dims[1] as i64 {
                return;
            }
            j = nj as usize;
            ty += dty;
        }
    }
}

fn hit_segment(s: &Segment, surface: Surface, o: [f64; 3], d: [f64; 3], best: &mut Option<Hit>, tmax: f64) {
    // `t` in units of `d`: the 3D distance for a 3D unit ray.
    let Some(t) = seg_t(s, o, [d[0], d[1]]) else { return };
    let limit = best.map_or(tmax, |h| h.t);
    if t >= limit {
        return;
    }
    let z = o[2] + t * d[2];
    if z < s.z0 || z > s.z1 {
        return;
    }
    let e = [s.b[0] - s.a[0], s.b[1] - s.a[1]];
    let len = (e[0] * e[0] + e[1] * e[1]).sqrt();
    let mut n = [-e[1] / len, e[0] / len, 0.0];
    if n[0] * d[0] + n[1] * d[1] > 0.0 {
        n = [-n[0], -n[1], 0.0];
    }
    *best = Some(Hit { t, normal: n, mirror: z >= s.mirror_from, polished: s.polished, surface });
}

/// Where `o + t·d` enters the box (Kay-Kajiya slabs): `t` and the entry face's outward
/// normal, `None` when it misses or starts inside.
pub(crate) fn box_entry(b: &Aabb, o: [f64; 3], d: [f64; 3]) -> Option<(f64, [f64; 3])> {
    let mut t0 = f64::NEG_INFINITY;
    let mut t1 = f64::INFINITY;
    let mut axis = 0;
    for k in 0..3 {
        if d[k].abs() < 1e-15 {
            if o[k] < b.min[k] || o[k] > b.max[k] {
                return None;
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
    if t0 > t1 || t0 <= EPS {
        return None;
    }
    let mut n = [0.0; 3];
    n[axis] = -d[axis].signum();
    Some((t0, n))
}

fn hit_box(b: &Aabb, o: [f64; 3], d: [f64; 3], best: &mut Option<Hit>, tmax: f64) {
    let Some((t, normal)) = box_entry(b, o, d) else { return };
    if t < best.map_or(tmax, |h| h.t) {
        *best = Some(Hit { t, normal, mirror: false, polished: false, surface: Surface::Furniture });
    }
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
    *best = Some(Hit { t, normal: [nx, ny, 0.0], mirror: false, polished: false, surface: Surface::Person });
}

impl Scene<'_> {
    /// The first hit along `o + t·d` (`d` a unit vector) closer than `tmax`.
    pub fn cast(&self, o: [f64; 3], d: [f64; 3], tmax: f64) -> Option<Hit> {
        let f = self.floor;
        let mut best: Option<Hit> = None;
        if d[2] < -1e-12 {
            let t = (f.z0 - o[2]) / d[2];
            if t > EPS && t < tmax {
                best =
                    Some(Hit { t, normal: [0.0, 0.0, 1.0], mirror: false, polished: false, surface: Surface::Floor });
            }
        } else if d[2] > 1e-12 {
            let t = (f.z1 - o[2]) / d[2];
            if t > EPS && t < tmax {
                best = Some(Hit {
                    t,
                    normal: [0.0, 0.0, -1.0],
                    mirror: false,
                    polished: false,
                    surface: Surface::Ceiling,
                });
            }
        }
        for (i, s) in self.dynamic.iter().enumerate() {
            hit_segment(s, Surface::LandingDoor(i), o, d, &mut best, tmax);
        }
        for c in &self.people {
            hit_cylinder(c, o, d, &mut best, tmax);
        }
        walk(&f.grid, [o[0], o[1]], [d[0], d[1]], |items, t_entry, t_exit| {
            for &id in items {
                if id >= BOX_BASE {
                    hit_box(&f.boxes[(id - BOX_BASE) as usize], o, d, &mut best, tmax);
                } else {
                    hit_segment(&f.segments[id as usize], Surface::Wall, o, d, &mut best, tmax);
                }
            }
            let limit = best.map_or(tmax, |h| h.t);
            t_exit < limit && t_entry < limit
        });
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
            let hit = self.cast(o, d, range_max - travelled);
            if mirrored
                && let Some((t, _)) = self.body_hit(o, d)
                && hit.as_ref().is_none_or(|h| t < h.t)
                && travelled + t <= range_max
            {
                // The robot seen in the mirror: the return lies as far behind it.
                return Some((travelled + t, true));
            }
            let hit = hit?;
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

impl Scene<'_> {
    /// The robot's body ([`Scene::body`]): a box of [`crate::ROBOT_BODY_M`] centred on the
    /// base, standing on the floor, in the body's frame; the base's position, and the sine
    /// and cosine of its yaw.
    fn body_frame(&self) -> Option<(Aabb, [f64; 2], (f64, f64))> {
        let [x, y, yaw] = self.body?;
        let m = crate::ROBOT_BODY_M;
        let body = Aabb { min: [-m[0] / 2.0, -m[1] / 2.0, 0.0], max: [m[0] / 2.0, m[1] / 2.0, m[2]] };
        Some((body, [x, y], yaw.sin_cos()))
    }

    /// Where a ray meets the robot's body: distance and outward normal.
    pub(crate) fn body_hit(&self, o: [f64; 3], d: [f64; 3]) -> Option<(f64, [f64; 3])> {
        let (body, [x, y], (s, c)) = self.body_frame()?;
        // Into the body's frame.
        let lo = [c * (o[0] - x) + s * (o[1] - y), -s * (o[0] - x) + c * (o[1] - y), o[2] - self.floor.z0];
        let ld = [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]];
        let (t, n) = box_entry(&body, lo, ld)?;
        Some((t, [c * n[0] - s * n[1], s * n[0] + c * n[1], n[2]]))
    }

    /// Where the plane ray from `o` along `u` enters and leaves the body's footprint, and
    /// the normal of the face it enters by.
    pub(crate) fn body_footprint(&self, o: [f64; 3], u: [f64; 2]) -> Option<(f64, f64, [f64; 2])> {
        let (body, [x, y], (s, c)) = self.body_frame()?;
        let lo = [c * (o[0] - x) + s * (o[1] - y), -s * (o[0] - x) + c * (o[1] - y), 0.0];
        let lu = [c * u[0] + s * u[1], -s * u[0] + c * u[1]];
        let (t0, t1, n) = box_t(&body, lo, lu)?;
        Some((t0, t1, [c * n[0] - s * n[1], s * n[0] + c * n[1]]))
    }
}

/// What a vertical fan of rays (one LiDAR column: one azimuth, many elevations) meets in
/// the plane, in order of distance: the 2D traversal is shared by the fan's beams, each of
/// which then only checks heights. Beams that meet a mirror fall back to [`Scene::trace`].
#[derive(Clone, Debug, Default)]
pub struct Column {
    o: [f64; 3],
    u: [f64; 2],
    items: Vec<ColumnItem>,
}

#[derive(Clone, Copy, Debug)]
struct ColumnItem {
    /// Plane distance where the fan enters it (m).
    t_in: f64,
    /// ... and leaves it (boxes, cylinders).
    t_out: f64,
    z0: f64,
    z1: f64,
    mirror_from: f64,
    /// Boxes can be hit on their top or bottom face.
    solid: bool,
    /// A mirror to the cameras ([`Segment::polished`]).
    polished: bool,
    /// What it is.
    surface: Surface,
    /// Unit normal (in the plane) of the face the fan enters by, facing the fan.
    normal: [f64; 2],
}

fn seg_t(s: &Segment, o: [f64; 3], u: [f64; 2]) -> Option<f64> {
    ray_segment(s.a, s.b, o, u)
}

/// Where the plane ray `o + t·u` (`o`'s x and y) crosses the segment `a`-`b`: `t` in units
/// of `u` (a 3D distance for the plane part of a 3D unit ray), ahead of `o`.
pub(crate) fn ray_segment(a: [f64; 2], b: [f64; 2], o: [f64; 3], u: [f64; 2]) -> Option<f64> {
    let e = [b[0] - a[0], b[1] - a[1]];
    let den = u[0] * e[1] - u[1] * e[0];
    if den.abs() < 1e-12 {
        return None;
    }
    let ao = [a[0] - o[0], a[1] - o[1]];
    let t = (ao[0] * e[1] - ao[1] * e[0]) / den;
    let v = (ao[0] * u[1] - ao[1] * u[0]) / den;
    (t > EPS && (-1e-9..=1.0 + 1e-9).contains(&v)).then_some(t)
}

/// Where the plane ray enters and leaves the box's footprint, and the entry face's normal.
fn box_t(b: &Aabb, o: [f64; 3], u: [f64; 2]) -> Option<(f64, f64, [f64; 2])> {
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut normal = [0.0; 2];
    for k in 0..2 {
        if u[k].abs() < 1e-15 {
            if o[k] < b.min[k] || o[k] > b.max[k] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / u[k];
        let (mut a, mut c) = ((b.min[k] - o[k]) * inv, (b.max[k] - o[k]) * inv);
        if a > c {
            std::mem::swap(&mut a, &mut c);
        }
        if a > t0 {
            t0 = a;
            normal = [0.0; 2];
            normal[k] = -u[k].signum();
        }
        t1 = t1.min(c);
    }
    (t0 <= t1 && t1 > EPS).then_some((t0.max(0.0), t1, normal))
}

impl Scene<'_> {
    /// The plane traversal of the fan from `o` along the unit plane direction `u`, up to
    /// `reach` metres in the plane.
    pub fn column(&self, o: [f64; 3], u: [f64; 2], reach: f64) -> Column {
        self.column_from(o, u, 0.0, reach)
    }

    /// The same, for what lies beyond plane distance `start`: the fan reflected by a
    /// vertical mirror is the fan from the camera's mirror image `o`, beyond the mirror
    /// (at `start`); what lies between the image and the mirror is behind the mirror.
    pub fn column_from(&self, o: [f64; 3], u: [f64; 2], start: f64, reach: f64) -> Column {
        let f = self.floor;
        // Ahead of `start` (the mirror itself excluded).
        let ahead = if start > 0.0 { start + 1e-6 } else { EPS };
        let full = |s: &Segment| s.z0 <= f.z0 + 1e-9 && s.z1 >= f.z1 - 1e-9 && s.mirror_from.is_infinite();
        let mut items = Vec::new();
        let mut stop = reach;
        let add_seg = |s: &Segment, surface: Surface, items: &mut Vec<ColumnItem>, stop: &mut f64| {
            if let Some(t) = seg_t(s, o, u)
                && t < *stop
                && t > ahead
            {
                let e = [s.b[0] - s.a[0], s.b[1] - s.a[1]];
                let len = (e[0] * e[0] + e[1] * e[1]).sqrt();
                let mut normal = [-e[1] / len, e[0] / len];
                if normal[0] * u[0] + normal[1] * u[1] > 0.0 {
                    normal = [-normal[0], -normal[1]];
                }
                items.push(ColumnItem {
                    t_in: t,
                    t_out: t,
                    z0: s.z0,
                    z1: s.z1,
                    mirror_from: s.mirror_from,
                    solid: false,
                    polished: s.polished,
                    surface,
                    normal,
                });
                if full(s) {
                    *stop = t;
                }
            }
        };
        for (i, s) in self.dynamic.iter().enumerate() {
            add_seg(s, Surface::LandingDoor(i), &mut items, &mut stop);
        }
        for c in &self.people {
            let (px, py) = (o[0] - c.c[0], o[1] - c.c[1]);
            let b = px * u[0] + py * u[1];
            let cc = px * px + py * py - c.r * c.r;
            let disc = b * b - cc;
            if disc >= 0.0 && cc >= 0.0 {
                let (t0, t1) = (-b - disc.sqrt(), -b + disc.sqrt());
                if t0 > ahead {
                    let normal = [(o[0] + t0 * u[0] - c.c[0]) / c.r, (o[1] + t0 * u[1] - c.c[1]) / c.r];
                    items.push(ColumnItem {
                        t_in: t0,
                        t_out: t1,
                        z0: c.z0,
                        z1: c.z1,
                        mirror_from: f64::INFINITY,
                        solid: false,
                        polished: false,
                        surface: Surface::Person,
                        normal,
                    });
                }
            }
        }
        let mut seen: Vec<u32> = Vec::new();
        // The traversal starts at `start` (its `t`s from there).
        let p0 = [o[0] + u[0] * start, o[1] + u[1] * start];
        walk(&f.grid, p0, u, |cell, t_entry, t_exit| {
            for &id in cell {
                if seen.contains(&id) {
                    continue;
                }
                seen.push(id);
                if id >= BOX_BASE {
                    let b = &f.boxes[(id - BOX_BASE) as usize];
                    if let Some((t0, t1, normal)) = box_t(b, o, u)
                        && t0 < stop
                        && (start == 0.0 || t0 > ahead)
                    {
                        items.push(ColumnItem {
                            t_in: t0,
                            t_out: t1,
                            z0: b.min[2],
                            z1: b.max[2],
                            mirror_from: f64::INFINITY,
                            solid: true,
                            polished: false,
                            surface: Surface::Furniture,
                            normal,
                        });
                    }
                } else {
                    add_seg(&f.segments[id as usize], Surface::Wall, &mut items, &mut stop);
                }
            }
            t_exit + start < stop && t_entry + start < stop
        });
        items.retain(|it| it.t_in < stop + 1e-12);
        items.sort_by(|a, b| a.t_in.total_cmp(&b.t_in));
        Column { o, u, items }
    }

    /// The range along the beam of elevation `(cos e, sin e)` of `column` (as
    /// [`Scene::trace`] gives it, mirrors included), within `range_max`.
    pub fn column_beam(
        &self,
        column: &Column,
        ce: f64,
        se: f64,
        range_max: f64,
        bounces: usize,
    ) -> Option<(f64, bool)> {
        let hit = self.column_cast(column, ce, se, range_max)?;
        if hit.mirror {
            let d = [ce * column.u[0], ce * column.u[1], se];
            return self.trace(column.o, d, range_max, bounces);
        }
        Some((hit.t, false))
    }

    /// The first surface along the beam of elevation `(cos e, sin e)` of `column`, within
    /// `range_max` (as [`Scene::cast`] gives it: a mirror is a hit, not followed).
    pub fn column_cast(&self, column: &Column, ce: f64, se: f64, range_max: f64) -> Option<Hit> {
        let f = self.floor;
        let o = column.o;
        let tan = se / ce;
        let z_at = |s: f64| o[2] + s * tan;
        // Plane distance to the floor / ceiling, and the range cap.
        let cap = range_max * ce;
        let mut best = cap;
        let mut hit: Option<(Surface, [f64; 3], bool, bool)> = None;
        if se < -1e-12 {
            let s = (f.z0 - o[2]) / tan;
            if s < best {
                best = s;
                hit = Some((Surface::Floor, [0.0, 0.0, 1.0], false, false));
            }
        } else if se > 1e-12 {
            let s = (f.z1 - o[2]) / tan;
            if s < best {
                best = s;
                hit = Some((Surface::Ceiling, [0.0, 0.0, -1.0], false, false));
            }
        }
        for it in &column.items {
            if it.t_in >= best {
                break;
            }
            let z = z_at(it.t_in);
            if z >= it.z0 && z <= it.z1 {
                if it.t_in > EPS {
                    best = it.t_in;
                    hit = Some((it.surface, [it.normal[0], it.normal[1], 0.0], z >= it.mirror_from, it.polished));
                }
                continue;
            }
            if it.solid {
                // Through the top (going down) or the bottom (going up) face.
                let face = if tan < 0.0 && z > it.z1 {
                    Some((it.z1, 1.0))
                } else if tan > 0.0 && z < it.z0 {
                    Some((it.z0, -1.0))
                } else {
                    None
                };
                if let Some((zf, nz)) = face {
                    let s = (zf - o[2]) / tan;
                    if s >= it.t_in && s <= it.t_out && s < best && s > EPS {
                        best = s;
                        hit = Some((it.surface, [0.0, 0.0, nz], false, false));
                    }
                }
            }
        }
        let (surface, normal, mirror, polished) = hit?;
        Some(Hit { t: best / ce, normal, mirror, polished, surface })
    }

    /// The first surface of every ray of the fan `column`, the ray of row `i` rising
    /// `tans[i]` metres a metre in the plane (`tans` non-increasing: rows top to bottom)
    /// and reaching no farther than plane distance `caps[i]`: the same hits as
    /// [`Scene::column_cast`] gives ray by ray, but each of the fan's surfaces is painted
    /// once over the rows it covers (found by bisection, as the height a ray meets a
    /// surface at falls row by row) with a depth test, instead of every ray checking
    /// every surface.
    ///
    /// Row `i`'s hit is left as its plane distance `depth[i]` and a code `what[i]`; read
    /// it with [`Column::hit`].
    pub(crate) fn column_paint(
        &self,
        column: &Column,
        tans: &[f64],
        caps: &[f64],
        depth: &mut Vec<f64>,
        what: &mut Vec<u32>,
    ) {
        let f = self.floor;
        let oz = column.o[2];
        let m = tans.len().min(caps.len());
        depth.clear();
        depth.extend_from_slice(&caps[..m]);
        what.clear();
        what.resize(m, NONE);
        for i in 0..m {
            let tan = tans[i];
            let (s, w) = if tan < -1e-12 {
                ((f.z0 - oz) / tan, FLOOR)
            } else if tan > 1e-12 {
                ((f.z1 - oz) / tan, CEILING)
            } else {
                continue;
            };
            if s < depth[i] {
                depth[i] = s;
                what[i] = w;
            }
        }
        // The first row in `lo..hi` where `pred` turns true (false above, true below).
        let split = |lo: usize, hi: usize, pred: &dyn Fn(usize) -> bool| {
            let (mut a, mut b) = (lo, hi.max(lo));
            while a < b {
                let mid = a + (b - a) / 2;
                if pred(mid) {
                    b = mid;
                } else {
                    a = mid + 1;
                }
            }
            a
        };
        let neg = split(0, m, &|i| tans[i] < 0.0);
        let nonpos = split(0, m, &|i| tans[i] <= 0.0);
        for (idx, it) in column.items.iter().enumerate() {
            let z = |i: usize, t: f64| oz + t * tans[i];
            // Rows whose ray is at or below the top at the entry, and at or above the bottom.
            let a = split(0, m, &|i| z(i, it.t_in) <= it.z1);
            let b = split(a, m, &|i| z(i, it.t_in) < it.z0);
            if it.t_in > EPS {
                for i in a..b {
                    if it.t_in < depth[i] {
                        depth[i] = it.t_in;
                        what[i] = idx as u32 * 4;
                    }
                }
            }
            if !it.solid {
                continue;
            }
            // Down onto the top face (above it at the entry, below it at the exit) ...
            let c = split(0, a, &|i| z(i, it.t_out) <= it.z1);
            for i in c.max(neg)..a {
                let s = (it.z1 - oz) / tans[i];
                if s >= it.t_in && s <= it.t_out && s < depth[i] && s > EPS {
                    depth[i] = s;
                    what[i] = idx as u32 * 4 + 1;
                }
            }
            // ... or up onto the bottom face.
            let d = split(b, m, &|i| z(i, it.t_out) < it.z0);
            for i in b..d.min(nonpos) {
                let s = (it.z0 - oz) / tans[i];
                if s >= it.t_in && s <= it.t_out && s < depth[i] && s > EPS {
                    depth[i] = s;
                    what[i] = idx as u32 * 4 + 2;
                }
            }
        }
    }
}

/// [`Scene::column_paint`]'s codes for no hit, the floor and the ceiling; others are a
/// column item's index times 4 plus its face (0 upright, 1 top, 2 bottom).
const NONE: u32 = u32::MAX;
const FLOOR: u32 = u32::MAX - 1;
const CEILING: u32 = u32::MAX - 2;

impl Column {
    /// The hit [`Scene::column_paint`] left as `what` at plane distance `s` on the ray
    /// rising `tan` a metre.
    pub(crate) fn hit(&self, what: u32, s: f64, tan: f64) -> Option<FanHit> {
        let (surface, normal, mirror, polished, item) = match what {
            NONE => return None,
            FLOOR => (Surface::Floor, [0.0, 0.0, 1.0], false, false, None),
            CEILING => (Surface::Ceiling, [0.0, 0.0, -1.0], false, false, None),
            w => {
                let it = &self.items[(w / 4) as usize];
                match w % 4 {
                    0 => (
                        it.surface,
                        [it.normal[0], it.normal[1], 0.0],
                        self.o[2] + s * tan >= it.mirror_from,
                        it.polished,
                        Some(w / 4),
                    ),
                    1 => (it.surface, [0.0, 0.0, 1.0], false, false, None),
                    _ => (it.surface, [0.0, 0.0, -1.0], false, false, None),
                }
            }
        };
        Some(FanHit { s, surface, normal, mirror, polished, item })
    }
}

/// What one ray of a fan meets first ([`Scene::column_paint`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct FanHit {
    /// Plane distance from the fan's origin (m).
    pub(crate) s: f64,
    /// What it is.
    pub(crate) surface: Surface,
    /// Unit normal facing the ray.
    pub(crate) normal: [f64; 3],
    /// A mirror at the hit point.
    pub(crate) mirror: bool,
    /// Polished metal (a mirror to the cameras).
    pub(crate) polished: bool,
    /// The column item, for a vertical face (the same item: the same mirror plane).
    pub(crate) item: Option<u32>,
}

impl Column {
    /// The fan's origin.
    pub(crate) fn origin(&self) -> [f64; 3] {
        self.o
    }

    /// The plane normal (facing the fan) of vertical item `item`.
    pub(crate) fn item_normal(&self, item: u32) -> [f64; 2] {
        self.items[item as usize].normal
    }

    /// Adds a solid upright box the fan enters at plane distance `t_in` (through the face
    /// of plane normal `normal`) and leaves at `t_out`, between heights `z0` and `z1`.
    pub(crate) fn push_solid(&mut self, t_in: f64, t_out: f64, z: [f64; 2], normal: [f64; 2], surface: Surface) {
        self.items.push(ColumnItem {
            t_in,
            t_out,
            z0: z[0],
            z1: z[1],
            mirror_from: f64::INFINITY,
            solid: true,
            polished: false,
            surface,
            normal,
        });
    }
}

#[cfg(test)]
mod tests {
    use crate::{BuildingSpec, Sim};

    /// The rows of a fan from +50° to -50° elevation, top to bottom: `(tan, cos, sin)`.
    fn rows() -> Vec<(f64, f64, f64)> {
        (0..400)
            .map(|i| {
                let e = (50.0 - 100.0 * (i as f64 + 0.5) / 400.0f64).to_radians();
                let (se, ce) = e.sin_cos();
                (se / ce, ce, se)
            })
            .collect()
    }

    /// Building B with its people about and car A1's doors open at the lobby.
    fn busy_b() -> Sim {
        let mut sim = Sim::new(BuildingSpec::builtin("B").unwrap());
        sim.elevators.hall_call(0, 0);
        for _ in 0..40 {
            sim.step(0.25);
        }
        sim
    }

    /// A fan painted surface by surface meets, row by row, what the ray cast alone meets
    /// ([`Scene::column_cast`], and [`Scene::cast`]'s 3D traversal, which shares none of
    /// the fan's code): in the lobby (cars, mirror and polished doors, stairs, a low box
    /// whose top the camera sees, people), inside a mirror car, and at the height of a box's
    /// top. And the fan a vertical mirror reflects, cast from the camera's image beyond the
    /// mirror, meets what each reflected ray cast from its mirror point meets.
    #[test]
    fn a_painted_fan_meets_what_each_ray_cast_alone_meets() {
        let sim = busy_b();
        let scene = sim.scene(0);
        let z0 = scene.floor.z0;
        let rows = rows();
        let (tans, caps): (Vec<f64>, Vec<f64>) = rows.iter().map(|&(t, ce, _)| (t, 60.0 * ce)).unzip();
        let (mut depth, mut what) = (Vec::new(), Vec::new());
        let (mut checked, mut reflected, mut off3d) = (0, 0, 0);
        let origins =
            [[5.4, 8.6, 0.8], [13.0, 5.0, 0.8], [13.0, 3.0, 0.45], [45.0, 5.0, 0.8], [5.4, 5.9, 0.8], [20.0, 9.0, 1.7]];
        for [x, y, h] in origins {
            let o = [x, y, z0 + h];
            for a in 0..90 {
                let (s, c) = (a as f64 * 4.0 + 0.7).to_radians().sin_cos();
                let u = [c, s];
                let column = scene.column(o, u, 60.0);
                scene.column_paint(&column, &tans, &caps, &mut depth, &mut what);
                for (i, &(tan, ce, se)) in rows.iter().enumerate() {
                    let painted = column.hit(what[i], depth[i], tan);
                    let cast = scene.column_cast(&column, ce, se, 60.0);
                    checked += 1;
                    match (painted, cast) {
                        (None, None) => continue,
                        (Some(p), Some(c)) => {
                            assert_eq!(p.surface, c.surface, "from {o:?} along {u:?}, row {i}");
                            assert!((p.s / ce - c.t).abs() < 1e-9, "from {o:?}, row {i}: {} vs {}", p.s / ce, c.t);
                            assert_eq!((p.mirror, p.polished, p.normal), (c.mirror, c.polished, c.normal));
                        }
                        (p, c) => panic!("from {o:?} along {u:?}, row {i}: painted {p:?}, cast {c:?}"),
                    }
                    let p = painted.unwrap();
                    let d = [u[0] * ce, u[1] * ce, se];
                    // The 3D traversal: the same surface at the same distance, but for rays
                    // that graze an edge.
                    match scene.cast(o, d, 60.0) {
                        Some(h) if h.surface == p.surface && (h.t - p.s / ce).abs() < 1e-6 => {}
                        _ => off3d += 1,
                    }
                    let (Some(item), true) = (p.item, p.mirror || p.polished) else { continue };
                    // Reflected: the camera's image beyond the mirror.
                    let n = column.item_normal(item);
                    let un = u[0] * n[0] + u[1] * n[1];
                    let u2 = [u[0] - 2.0 * un * n[0], u[1] - 2.0 * un * n[1]];
                    let q = [o[0] + u[0] * p.s, o[1] + u[1] * p.s];
                    let image = [q[0] - u2[0] * p.s, q[1] - u2[1] * p.s, o[2]];
                    let mirrored = scene.column_from(image, u2, p.s, p.s + 60.0);
                    let (mut d2, mut w2) = (Vec::new(), Vec::new());
                    scene.column_paint(&mirrored, &[tan], &[p.s + 60.0 * ce], &mut d2, &mut w2);
                    let via_image = mirrored.hit(w2[0], d2[0], tan);
                    let from = [q[0], q[1], o[2] + p.s * tan];
                    let r = [u2[0] * ce, u2[1] * ce, se];
                    let alone =
                        scene.cast([from[0] + r[0] * 1e-6, from[1] + r[1] * 1e-6, from[2] + r[2] * 1e-6], r, 60.0);
                    reflected += 1;
                    match (via_image, alone) {
                        (Some(a), Some(b))
                            if a.surface == b.surface && ((a.s - p.s) / ce - b.t - 1e-6).abs() < 1e-6 => {}
                        _ => off3d += 1,
                    }
                }
            }
        }
        eprintln!("{checked} rays, {reflected} reflected, {off3d} off the 3D traversal");
        assert!(reflected > 5_000, "{reflected} rays met a mirror");
        assert!(off3d * 1000 < checked, "{off3d} of {checked} rays differ from the 3D traversal");
    }
}
