//! The simulated people: trips between rooms and floors (by the building's cars), and
//! walking by a social force (Helbing & Molnar 1995) with the rule for a person held in
//! place (`people.walk` of the building spec).

use super::*;

impl Sim {
    fn plan_trip(&mut self, i: usize) {
        // Outside the schedule's windows nobody sets off: wait for the next window.
        let sched = &self.world.spec.people.schedule;
        if !sched.is_empty() && !sched.iter().any(|w| self.time >= w[0] && self.time < w[1]) {
            let next = sched.iter().map(|w| w[0]).filter(|&s| s > self.time).fold(f64::INFINITY, f64::min);
            self.people[i].activity = Activity::Pausing { until: next };
            return;
        }
        let p = &self.people[i];
        let k = p.floor;
        let other = self.world.spec.people.elevator_trip_chance > 0.0
            && !self.world.banks.is_empty()
            && self.rng.uniform() < self.world.spec.people.elevator_trip_chance;
        let target_floor = if other { self.rng.index(self.world.floors.len()) } else { k };
        let dests = destinations(&self.graph, target_floor);
        if dests.is_empty() {
            self.people[i].activity = Activity::Pausing { until: self.time + 10.0 };
            return;
        }
        let goal = dests[self.rng.index(dests.len())];
        self.route_person(i, goal);
    }

    /// The room of floor `k` holding `p`: (door front, a spot inside).
    fn room_at(&self, k: usize, p: [f64; 2]) -> Option<([f64; 2], [f64; 2])> {
        self.world.floors[k].rooms.iter().find(|r| inside(&r.rect, p)).map(room_spots)
    }

    pub(super) fn route_person(&mut self, i: usize, goal: usize) {
        let p = &self.people[i];
        // Out of a room through its door first.
        let exit = self.room_at(p.floor, p.position).map(|(front, _)| front);
        let from = exit.unwrap_or(p.position);
        let Ok(route) = self.planner.route_from_pose(FloorId(p.floor as u16), from, 5.0, goal) else {
            self.people[i].activity = Activity::Pausing { until: self.time + 5.0 };
            return;
        };
        let mut waypoints: VecDeque<[f64; 2]> = exit.into_iter().collect();
        let mut ride = None;
        if let Some(Leg::Floor { path, .. }) = route.legs.first() {
            waypoints.extend(path.iter().copied());
        }
        // Into the room at the end (people stay in rooms, not in the corridor).
        let g = &self.graph.nodes[goal];
        if route.legs.len() == 1
            && let NodeKind::Destination { room } = &g.kind
            && let Some(r) = self.world.floors[g.floor.0 as usize].rooms.iter().find(|r| &r.number == room)
        {
            waypoints.push_back(room_spots(r).1);
        }
        if let Some(Leg::Elevator { bank, to, .. }) = route.legs.iter().find(|l| matches!(l, Leg::Elevator { .. })) {
            // The graph's banks are the world's (both from the spec); were one missing, the
            // person would wait for another bank's cars: they stay instead.
            let Some(bi) = self.world.banks.iter().position(|b| &b.name == bank) else {
                self.people[i].activity = Activity::Pausing { until: self.time + 5.0 };
                return;
            };
            ride = Some((bi, to.0 as usize));
            // Stop at the hall, not inside the shaft.
            while waypoints.back().is_some_and(|w| self.world.cars.iter().any(|c| inside(&c.rect, *w))) {
                waypoints.pop_back();
            }
            // Wait beside the door, not in front of it (people leave the way free).
            if let (Some(last), Some(c)) = (waypoints.back().copied(), self.world.banks[bi].cars.first()) {
                let out = self.world.cars[*c].door(self.people[i].floor).out;
                let side = if self.rng.uniform() < 0.5 { 1.0 } else { -1.0 };
                waypoints.push_back([last[0] - out[1] * 1.3 * side, last[1] + out[0] * 1.3 * side]);
            }
        }
        let p = &mut self.people[i];
        p.waypoints = waypoints;
        p.goal = Some(goal);
        p.next_ride = ride;
        p.activity = Activity::Walking;
    }

    pub(super) fn step_people(&mut self, h: f64) {
        let sp = self.world.spec.people.clone();
        for i in 0..self.people.len() {
            match self.people[i].activity.clone() {
                Activity::Pausing { until } => {
                    if self.time >= until {
                        self.plan_trip(i);
                    }
                }
                Activity::Waiting { bank, to } => {
                    let k = self.people[i].floor;
                    let cap = self.world.banks[bank].capacity as usize;
                    let car = self.world.banks[bank]
                        .cars
                        .iter()
                        .copied()
                        .find(|&c| self.elevators.door_on(c, k) > 0.8 && self.load(c) < cap);
                    match car {
                        Some(c) => {
                            let spot = self.standing_spot(c, k);
                            let p = &mut self.people[i];
                            p.position = spot;
                            p.activity = Activity::Riding { car: c, to };
                            self.elevators.car_call(c, to);
                        }
                        None => {
                            if self.elevators.cars.iter().all(|c| c.stops.is_empty()) || self.rng.uniform() < h / 10.0 {
                                self.elevators.hall_call(bank, k);
                            }
                        }
                    }
                }
                Activity::Riding { car, to } => {
                    self.people[i].floor = self.elevators.nearest_floor(car);
                    if self.elevators.door_on(car, to) > 0.8 {
                        let hall = self.stepping_out_spot(car, to, i);
                        let p = &mut self.people[i];
                        p.floor = to;
                        p.position = hall;
                        p.next_ride = None;
                        match p.goal {
                            Some(g) => self.route_person(i, g),
                            None => self.people[i].activity = Activity::Pausing { until: self.time },
                        }
                    } else {
                        self.elevators.car_call(car, to);
                    }
                }
                Activity::Walking => self.walk(i, h, &sp),
            }
        }
    }

    fn walk(&mut self, i: usize, h: f64, sp: &crate::spec::PeopleSpec) {
        let walk = &sp.walk;
        let p = &self.people[i];
        let Some(&w) = p.waypoints.front() else {
            let p = &mut self.people[i];
            p.velocity = [0.0, 0.0];
            p.activity = match p.next_ride {
                Some((bank, to)) => Activity::Waiting { bank, to },
                None => Activity::Pausing { until: self.time + sp.pause_s * (0.5 + self.rng.uniform()) },
            };
            if let Activity::Waiting { bank, .. } = p.activity {
                let k = p.floor;
                self.elevators.hall_call(bank, k);
            }
            return;
        };
        let d = [w[0] - p.position[0], w[1] - p.position[1]];
        let dist = (d[0] * d[0] + d[1] * d[1]).sqrt();
        // A waypoint the robot stands on (a hall node it waits at) is passed by, not
        // reached: people walk around the robot, not up to it (people who keep no personal
        // space from it, `personal_space_m = 0`, do not mind it: they walk on).
        let taken = sp.personal_space_m > 0.0
            && self.robot.as_ref().is_some_and(|r| {
                r.floor == p.floor
                    && (r.pose[0] - w[0]).hypot(r.pose[1] - w[1]) < r.limits.radius + sp.radius_m + sp.personal_space_m
                    && dist < r.limits.radius + sp.radius_m + 2.0 * sp.personal_space_m + 0.3
                    && p.waypoints.len() > 1
            });
        if dist < walk.waypoint_reached_m || taken {
            self.people[i].waypoints.pop_front();
            return;
        }
        // Social force (Helbing & Molnar 1995): drive to the waypoint, repulsion from
        // others, and a sidestep to the right of anyone ahead (people pass on one side).
        let dir = [d[0] / dist, d[1] / dist];
        let right = [dir[1], -dir[0]];
        let mut f = [dir[0] * sp.speed_mps, dir[1] * sp.speed_mps];
        let mut push = |q: [f64; 2], r_sum: f64| {
            let e = [p.position[0] - q[0], p.position[1] - q[1]];
            let n = (e[0] * e[0] + e[1] * e[1]).sqrt().max(1e-6);
            if n < walk.repulsion_reach_m {
                let s = walk.repulsion_mps * ((r_sum - n) / walk.repulsion_range_m).exp();
                f[0] += s * e[0] / n;
                f[1] += s * e[1] / n;
            }
            let ahead = -(e[0] * dir[0] + e[1] * dir[1]);
            if ahead > 0.0 && n < walk.sidestep_reach_m {
                let s = walk.sidestep_mps * (-(n - r_sum).max(0.0) / walk.sidestep_range_m).exp();
                f[0] += s * right[0];
                f[1] += s * right[1];
            }
        };
        for (j, q) in self.people.iter().enumerate() {
            if j != i && q.floor == p.floor {
                push(q.position, 2.0 * sp.radius_m);
            }
        }
        if let Some(r) = self.robot.as_ref().filter(|r| r.floor == p.floor) {
            push([r.pose[0], r.pose[1]], sp.radius_m + r.limits.radius);
        }
        // Walls push too (people keep off them).
        let wall = self.nearest_obstacle(p.floor, p.position, 1.0);
        if let Some((d, away)) = wall {
            let s = walk.wall_mps * ((sp.radius_m - d) / walk.wall_range_m).exp();
            f[0] += s * away[0];
            f[1] += s * away[1];
        }
        let speed = (f[0] * f[0] + f[1] * f[1]).sqrt();
        let cap = walk.max_speed_ratio * sp.speed_mps;
        if speed > cap {
            f = [f[0] / speed * cap, f[1] / speed * cap];
        }
        let k = p.floor;
        let here = p.position;
        let clearance = |q: [f64; 2]| self.nearest_obstacle(k, q, 1.0).map_or(f64::INFINITY, |o| o.0);
        let c_here = clearance(here);
        let in_car_here = self.world.cars.iter().any(|c| inside(&c.rect, here));
        // A step is allowed when it keeps clear of walls and the robot's body, or at least
        // does not go deeper into them (so nobody stays pinned).
        let free = |q: [f64; 2]| {
            let robot_ok = self.robot.as_ref().is_none_or(|r| {
                let dq = ((r.pose[0] - q[0]).powi(2) + (r.pose[1] - q[1]).powi(2)).sqrt();
                let dh = ((r.pose[0] - here[0]).powi(2) + (r.pose[1] - here[1]).powi(2)).sqrt();
                r.floor != k || dq >= r.limits.radius + sp.radius_m + sp.personal_space_m || dq > dh
            });
            let c = clearance(q);
            // Walking, nobody steps into a car (boarding is its own step): a person pushed
            // through an open door would be left in the shaft when the car goes.
            let car_ok = !self.world.cars.iter().any(|c| inside(&c.rect, q)) || in_car_here;
            robot_ok && car_ok && (c >= sp.radius_m * 0.6 || c > c_here)
        };
        let next = [p.position[0] + f[0] * h, p.position[1] + f[1] * h];
        let step = sp.speed_mps * h;
        let side = [here[0] + right[0] * step, here[1] + right[1] * step];
        let left = [here[0] - right[0] * step, here[1] - right[1] * step];
        let mut candidates = [
            (next, f),
            (side, [right[0] * sp.speed_mps, right[1] * sp.speed_mps]),
            (left, [-right[0] * sp.speed_mps, -right[1] * sp.speed_mps]),
        ];
        // Held in place by the forces (face to face with the robot, which waits for them):
        // a person steps aside, to the right first, as people do.
        let aside = p.stuck_s < 0.0 || p.stuck_s > walk.stuck_s;
        if aside {
            candidates.rotate_left(1);
        }
        let moved = candidates.into_iter().find(|(q, _)| free(*q));
        let (moved, v) = match moved {
            Some((q, v)) => (Some(q), v),
            None => (None, [0.0, 0.0]),
        };
        let p = &mut self.people[i];
        if let Some(q) = moved {
            p.position = q;
        }
        p.velocity = v;
        let away = (p.position[0] - p.stuck_at[0]).hypot(p.position[1] - p.stuck_at[1]);
        p.stuck_s = match (aside, p.stuck_s) {
            // Stepping aside for `aside_s` (counted up from -aside_s to 0).
            (true, t) if t > 0.0 => -walk.aside_s,
            (true, t) => (t + h).min(0.0),
            (false, t) if away < walk.stuck_radius_m => t + h,
            (false, _) => 0.0,
        };
        if p.stuck_s == 0.0 {
            p.stuck_at = p.position;
        }
        // Pinned for good (between the robot, a wall and another person, each waiting for
        // the other): the person gives up the walk, as people change their minds: they
        // wait for their car where they stand, or pause and then go somewhere else.
        if (p.position[0] - p.held_at[0]).hypot(p.position[1] - p.held_at[1]) < walk.stuck_radius_m {
            p.held_s += h;
        } else {
            p.held_s = 0.0;
            p.held_at = p.position;
        }
        if p.held_s > walk.give_up_s {
            p.waypoints.clear();
            p.held_s = 0.0;
            p.held_at = p.position;
        }
    }
}

/// A room's door front (in the corridor) and a spot 1.5 m inside it.
fn room_spots(r: &crate::world::Room) -> ([f64; 2], [f64; 2]) {
    let d = DOOR_STANDOFF_M;
    ([r.door[0] + r.out[0] * d, r.door[1] + r.out[1] * d], [r.door[0] - r.out[0] * 1.5, r.door[1] - r.out[1] * 1.5])
}

pub(super) fn destinations(g: &Graph, k: usize) -> Vec<usize> {
    g.nodes
        .iter()
        .enumerate()
        .filter(|(_, n)| n.floor.0 as usize == k && matches!(n.kind, NodeKind::Destination { .. }))
        .map(|(i, _)| i)
        .collect()
}
