//! People from consecutive laser scans: the returns are clustered, small clusters are
//! followed from scan to scan by nearest-neighbour association, and a track's velocity is
//! smoothed from its displacements. What the timed elastic band needs to treat people as
//! moving discs (teb_local_planner's dynamic obstacles, fed in ROS by a costmap converter).

use serde::Deserialize;

/// Settings of the [`Tracker`].
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerOptions {
    /// Returns closer than this are one cluster (m).
    pub link_m: f64,
    /// Clusters wider than this are walls, not people (m).
    pub max_extent_m: f64,
    /// A track follows a cluster whose centre moved at most this far per second (m/s).
    pub max_speed_mps: f64,
    /// Share of a new displacement in the smoothed velocity (0-1).
    pub smoothing: f64,
    /// A track is a moving obstacle from this speed (m/s) ...
    pub moving_mps: f64,
    /// ... after this many scans ...
    pub min_hits: u32,
    /// ... and this far over the last one to two [`WINDOW_S`] (m): noise makes
    /// the visible part of a wall jitter from scan to scan, a person walks on.
    pub min_travel_m: f64,
    /// A track not seen for this long is dropped (s).
    pub forget_s: f64,
    /// A cluster is a person only if it bulges this far from the chord between its ends
    /// (m): the visible arc of a 0.25 m body bulges about 6 cm, a piece of flat wall, a
    /// door frame's face, by the laser's noise.
    pub min_bulge_m: f64,
    /// Radius given to a person whatever of them the laser saw (m; the simulator's and a
    /// typical adult's 0.25).
    pub min_radius_m: f64,
}

impl Default for TrackerOptions {
    fn default() -> Self {
        TrackerOptions {
            link_m: 0.15,
            max_extent_m: 0.8,
            max_speed_mps: 2.5,
            smoothing: 0.4,
            moving_mps: 0.2,
            min_hits: 3,
            min_travel_m: 0.25,
            forget_s: 0.5,
            min_radius_m: 0.25,
            min_bulge_m: 0.03,
        }
    }
}

/// A followed cluster.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Track {
    /// Stable id.
    pub id: u64,
    /// Centre (frame of the points given, m).
    pub position: [f64; 2],
    /// Smoothed velocity (m/s).
    pub velocity: [f64; 2],
    /// Half the cluster's extent, at least `min_radius_m` (m).
    pub radius_m: f64,
    /// Scans it was seen in.
    pub hits: u32,
    /// When it was last seen (s).
    pub seen_s: f64,
    /// Where it was at `anchor_s`, between one and two [`WINDOW_S`] ago.
    pub anchor: [f64; 2],
    /// When (s).
    pub anchor_s: f64,
    /// The next anchor: where it was at `mid_s`, less than [`WINDOW_S`] ago.
    pub mid: [f64; 2],
    /// When (s).
    pub mid_s: f64,
}

/// The span over which a track's travel is measured (s).
pub const WINDOW_S: f64 = 1.0;

impl Track {
    /// Whether it is moving by the tracker's settings.
    pub fn moving(&self, o: &TrackerOptions) -> bool {
        self.hits >= o.min_hits
            && self.velocity[0].hypot(self.velocity[1]) >= o.moving_mps
            && self.seen_s - self.anchor_s >= WINDOW_S
            && (self.position[0] - self.anchor[0]).hypot(self.position[1] - self.anchor[1])
                >= o.min_travel_m.max(o.moving_mps * (self.seen_s - self.anchor_s))
    }
}

/// Follows clusters of laser returns across scans.
#[derive(Clone, Debug, Default)]
pub struct Tracker {
    o: TrackerOptions,
    tracks: Vec<Track>,
    next_id: u64,
}

impl Tracker {
    /// A tracker with these settings.
    pub fn new(o: TrackerOptions) -> Tracker {
        Tracker { o, tracks: Vec::new(), next_id: 0 }
    }

    /// The settings.
    pub fn options(&self) -> &TrackerOptions {
        &self.o
    }

    /// The tracks after the last update.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Forgets every track.
    pub fn clear(&mut self) {
        self.tracks.clear();
    }

    /// Takes one scan's returns (in a fixed frame: the map) at time `t_s`; returns, per
    /// point, the track it belongs to (`None` for walls and the rest).
    pub fn update(&mut self, points: &[[f64; 2]], t_s: f64) -> Vec<Option<u64>> {
        let clusters = clusters(points, self.o.link_m);
        let mut owner = vec![None; points.len()];
        let mut taken = vec![false; self.tracks.len()];
        for members in clusters {
            let (lo, hi) = members.iter().fold(([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]), |(lo, hi), &i| {
                let p = points[i];
                ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
            });
            let extent = (hi[0] - lo[0]).hypot(hi[1] - lo[1]);
            if extent > self.o.max_extent_m || bulge(points, &members) < self.o.min_bulge_m {
                continue;
            }
            let c = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
            let radius = (extent / 2.0).max(self.o.min_radius_m);
            // The nearest free track that could have moved here.
            let best = (0..self.tracks.len())
                .filter(|&k| !taken[k])
                .map(|k| {
                    let tr = &self.tracks[k];
                    let dt = (t_s - tr.seen_s).max(1e-3);
                    let pred = [tr.position[0] + tr.velocity[0] * dt, tr.position[1] + tr.velocity[1] * dt];
                    (k, (pred[0] - c[0]).hypot(pred[1] - c[1]), dt)
                })
                .filter(|&(_, d, dt)| d <= self.o.max_speed_mps * dt + self.o.link_m)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let id = match best {
                Some((k, _, dt)) => {
                    taken[k] = true;
                    let tr = &mut self.tracks[k];
                    let raw = [(c[0] - tr.position[0]) / dt, (c[1] - tr.position[1]) / dt];
                    let a = if tr.hits == 1 { 1.0 } else { self.o.smoothing };
                    tr.velocity = [
                        tr.velocity[0] + a * (raw[0] - tr.velocity[0]),
                        tr.velocity[1] + a * (raw[1] - tr.velocity[1]),
                    ];
                    tr.position = c;
                    tr.radius_m = radius;
                    tr.hits += 1;
                    tr.seen_s = t_s;
                    if t_s - tr.mid_s >= WINDOW_S {
                        (tr.anchor, tr.anchor_s) = (tr.mid, tr.mid_s);
                        (tr.mid, tr.mid_s) = (c, t_s);
                    }
                    tr.id
                }
                None => {
                    let id = self.next_id;
                    self.next_id += 1;
                    self.tracks.push(Track {
                        id,
                        position: c,
                        velocity: [0.0; 2],
                        radius_m: radius,
                        hits: 1,
                        seen_s: t_s,
                        anchor: c,
                        anchor_s: t_s,
                        mid: c,
                        mid_s: t_s,
                    });
                    taken.push(true);
                    id
                }
            };
            for i in members {
                owner[i] = Some(id);
            }
        }
        let forget = self.o.forget_s;
        self.tracks.retain(|tr| t_s - tr.seen_s <= forget);
        owner
    }
}

/// How far the cluster's points lie from the chord between its two farthest-apart ends
/// (m; 0 for fewer than three points).
fn bulge(points: &[[f64; 2]], members: &[usize]) -> f64 {
    if members.len() < 3 {
        return 0.0;
    }
    let d2 = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
    let far = |from: [f64; 2]| members.iter().map(|&i| points[i]).max_by(|x, y| d2(from, *x).total_cmp(&d2(from, *y)));
    let (Some(a), Some(b)) = (far(points[members[0]]), far(far(points[members[0]]).unwrap_or(points[members[0]])))
    else {
        return 0.0;
    };
    let l = d2(a, b).sqrt();
    if l < 1e-9 {
        return 0.0;
    }
    members
        .iter()
        .map(|&i| ((b[0] - a[0]) * (points[i][1] - a[1]) - (b[1] - a[1]) * (points[i][0] - a[0])).abs() / l)
        .fold(0.0, f64::max)
}

/// Single-linkage clusters of `points` within `link` (indices), in order of their first point.
fn clusters(points: &[[f64; 2]], link: f64) -> Vec<Vec<usize>> {
    // Hash into cells of `link` so that neighbours are in the 3 × 3 cells around.
    let key = |p: [f64; 2]| ((p[0] / link).floor() as i64, (p[1] / link).floor() as i64);
    let mut cells: std::collections::HashMap<(i64, i64), Vec<usize>> = std::collections::HashMap::new();
    for (i, p) in points.iter().enumerate() {
        if p[0].is_finite() && p[1].is_finite() {
            cells.entry(key(*p)).or_default().push(i);
        }
    }
    let mut seen = vec![false; points.len()];
    let mut out = Vec::new();
    for s in 0..points.len() {
        if seen[s] || !points[s][0].is_finite() || !points[s][1].is_finite() {
            continue;
        }
        seen[s] = true;
        let mut members = vec![s];
        let mut at = 0;
        while at < members.len() {
            let p = points[members[at]];
            let (cx, cy) = key(p);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for &j in cells.get(&(cx + dx, cy + dy)).map(Vec::as_slice).unwrap_or(&[]) {
                        if !seen[j] && (points[j][0] - p[0]).hypot(points[j][1] - p[1]) <= link {
                            seen[j] = true;
                            members.push(j);
                        }
                    }
                }
            }
            at += 1;
        }
        out.push(members);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The front arc of a person of radius 0.25 m at `c`, seen from the origin.
    fn person(c: [f64; 2]) -> Vec<[f64; 2]> {
        let facing = c[1].atan2(c[0]) + std::f64::consts::PI;
        (-6..=6)
            .map(|k| {
                let a = facing + k as f64 * 0.12;
                [c[0] + 0.25 * a.cos(), c[1] + 0.25 * a.sin()]
            })
            .collect()
    }

    #[test]
    fn a_walking_person_gets_their_velocity_and_a_wall_is_not_tracked() {
        let mut t = Tracker::new(TrackerOptions::default());
        let wall: Vec<[f64; 2]> = (0..100).map(|i| [i as f64 * 0.05, 1.5]).collect();
        let mut id = None;
        for k in 0..15 {
            let ts = k as f64 * 0.1;
            let mut pts = person([5.0 - 0.8 * ts, 0.2]);
            let n = pts.len();
            pts.extend(&wall);
            let owner = t.update(&pts, ts);
            assert!(owner[n..].iter().all(Option::is_none), "the wall is not a track");
            let o = owner[0].expect("the person is tracked");
            assert!(owner[..n].iter().all(|&x| x == Some(o)));
            assert!(id.is_none_or(|i| i == o), "one id throughout");
            id = Some(o);
        }
        let tr = t.tracks()[0];
        assert!((tr.velocity[0] + 0.8).abs() < 0.05 && tr.velocity[1].abs() < 0.05, "{tr:?}");
        assert!(tr.moving(t.options()));
        // Someone standing still is not moving; gone after `forget_s`.
        let mut t = Tracker::new(TrackerOptions::default());
        for k in 0..5 {
            t.update(&person([2.0, 0.0]), k as f64 * 0.1);
        }
        assert!(!t.tracks()[0].moving(t.options()));
        t.update(&[], 1.5);
        assert!(t.tracks().is_empty());
    }
}
