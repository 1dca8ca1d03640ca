//! The avoidance methods ORCA is compared with, each deciding from the same inputs as ORCA
//! (the robot, its neighbours as known, the static obstacles near it): the velocity obstacle
//! (VO, Fiorini and Shiller 1998), the reciprocal velocity obstacle (RVO, van den Berg, Lin
//! and Manocha 2008), the hybrid reciprocal velocity obstacle (HRVO, Snape, van den Berg, Guy
//! and Manocha 2011), and the dynamic window (DWA, Fox, Burgard and Thrun 1997). Pure.
//!
//! The three velocity obstacles differ only in each neighbour's cone apex: its velocity (VO),
//! the mean of both velocities (RVO: each robot takes half), or, for HRVO, the apex that keeps
//! RVO's leg on the side the robot is already passing on and VO's on the other, so that
//! changing sides costs the whole avoidance (what stops RVO's reciprocal dances). A mover, which
//! does not avoid, has its VO in all three (whatever the scenario's `mover_share`). As in the RVO
//! library, a fixed set of candidate velocities is tried: the one nearest the preferred
//! velocity that collides with nothing within the time horizons, or, if every one does, the
//! one of least `AGGRESSION / time to collision + |preferred - candidate|`.
//!
//! DWA here is its holonomic form (our robots are discs that can move in any direction): the
//! window is the velocities the acceleration limit reaches within a step, each rolled out at
//! constant velocity over the time horizon against the neighbours' known velocities; the
//! admissible ones (no contact, and slow enough to brake before the first one) are scored on
//! heading (nearness to the preferred velocity), clearance and speed.

use glam::Vec2;

use crate::orca::{Neighbor, ObstacleSet, Robot};

/// A baseline avoidance method.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Baseline {
    /// The velocity obstacle: every robot avoids every other alone.
    Vo,
    /// The reciprocal velocity obstacle: each robot of a pair takes half.
    Rvo,
    /// The hybrid reciprocal velocity obstacle.
    Hrvo,
    /// The dynamic window approach (holonomic).
    Dwa,
}

/// Rings and spokes of the velocity-obstacle candidates (besides the preferred velocity, the
/// current one and rest).
const RINGS: usize = 8;
const SPOKES: usize = 32;

/// The weight of a short time to collision against a velocity far from the preferred one
/// (the RVO library's "aggressiveness"), in seconds of the robot's speed limit.
const AGGRESSION: f32 = 1.0;

/// DWA's grid over its window (per side), the rollout's steps, and its weights.
const WINDOW_SIDE: usize = 13;
const ROLLOUT_STEPS: usize = 10;
const DWA_HEADING: f32 = 1.0;
const DWA_CLEARANCE: f32 = 0.4;
const DWA_SPEED: f32 = 0.2;

/// What a baseline chose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaselineChoice {
    /// The velocity.
    pub velocity: Vec2,
    /// Whether no candidate was free of collision within the horizons (VO family), or none
    /// admissible (DWA): the choice is then the least bad.
    pub no_free_candidate: bool,
}

impl BaselineChoice {
    /// The best free candidate, or else the least bad one (rest if there is none at all).
    fn of(free: Option<Vec2>, least_bad: Option<Vec2>) -> Self {
        BaselineChoice {
            velocity: free.or(least_bad).unwrap_or(Vec2::ZERO),
            no_free_candidate: free.is_none(),
        }
    }
}

/// The time at which a point leaving the origin at `velocity` first comes within `radius` of
/// `centre`; if it already is, 0 while it closes in and infinite while it draws away (so that
/// a robot already overlapping prefers the way out); infinite if never.
fn time_to_disc(centre: Vec2, velocity: Vec2, radius: f32) -> f32 {
    let c = centre.length_squared() - radius * radius;
    let a = velocity.length_squared();
    let b = velocity.dot(centre);
    if c <= 0.0 {
        return if b > 0.0 { 0.0 } else { f32::INFINITY };
    }
    if a <= 0.0 || b <= 0.0 {
        return f32::INFINITY;
    }
    let discriminant = b * b - a * c;
    if discriminant < 0.0 {
        return f32::INFINITY;
    }
    (b - discriminant.sqrt()) / a
}

/// The time at which a disc of `radius` at `position` moving at `velocity` first touches the
/// segment from `a` to `b`; if it already does, 0 while it closes in and infinite while it
/// draws away; infinite if never.
fn time_to_segment(position: Vec2, velocity: Vec2, radius: f32, a: Vec2, b: Vec2) -> f32 {
    let ends = time_to_disc(a - position, velocity, radius).min(time_to_disc(b - position, velocity, radius));
    let along = b - a;
    let length = along.length();
    if length <= 0.0 {
        return ends;
    }
    let unit = along / length;
    let normal = unit.perp();
    let offset = (position - a).dot(normal);
    let approach = velocity.dot(normal);
    if offset.abs() <= radius {
        let projection = (position - a).dot(unit);
        if (0.0..=length).contains(&projection) {
            return if offset * approach < 0.0 { 0.0 } else { f32::INFINITY };
        }
        return ends;
    }
    // Toward the segment's line: when the disc's edge reaches it, if within the segment.
    if offset * approach >= 0.0 {
        return ends;
    }
    let time = (offset.abs() - radius) / approach.abs();
    let projection = (position + velocity * time - a).dot(unit);
    if (0.0..=length).contains(&projection) {
        time.min(ends)
    } else {
        ends
    }
}

/// The cone apex of `other` for `kind` (VO, RVO, HRVO), seen from `robot`; a mover, which
/// does not avoid, is avoided whole (its VO) whatever the kind.
fn apex(kind: Baseline, robot: &Robot, other: &Neighbor, is_mover: bool) -> Vec2 {
    let vo = other.velocity;
    if kind == Baseline::Vo || is_mover {
        return vo;
    }
    let rvo = 0.5 * (robot.velocity + other.velocity);
    if kind == Baseline::Rvo {
        return rvo;
    }
    let relative = other.position - robot.position;
    let distance = relative.length();
    let combined = robot.radius + other.radius;
    if distance <= combined || distance <= 0.0 {
        return rvo;
    }
    let centre = relative / distance;
    let half_angle = (combined / distance).asin();
    let left = Vec2::from_angle(half_angle).rotate(centre);
    let right = Vec2::from_angle(-half_angle).rotate(centre);
    // On the side the robot already passes: RVO's leg there, VO's leg on the other side.
    let (own_leg, other_leg) = if centre.perp_dot(robot.velocity - rvo) > 0.0 {
        (left, right)
    } else {
        (right, left)
    };
    // rvo + s own_leg = vo + u other_leg.
    let denominator = own_leg.perp_dot(other_leg);
    if denominator.abs() < 1e-6 {
        return rvo;
    }
    let s = (vo - rvo).perp_dot(other_leg) / denominator;
    rvo + own_leg * s
}

/// Scratch for [`choose`], kept so that deciding allocates nothing.
#[derive(Clone, Debug, Default)]
pub struct BaselineScratch {
    apexes: Vec<Vec2>,
    candidates: Vec<Vec2>,
}

/// The segment of obstacle edge `edge` (the index of its first vertex).
fn edge_of(obstacles: &ObstacleSet, edge: usize) -> (Vec2, Vec2) {
    let vertices = obstacles.vertices();
    (vertices[edge].point, vertices[vertices[edge].next].point)
}

/// The velocity `kind` chooses for `robot` among `neighbors` (the first `robots` of them
/// robots, the rest movers) and the obstacle `edges` near it (indices of `obstacles`'
/// vertices), with its acceleration reaching `max_accel * dt`.
#[allow(clippy::too_many_arguments)]
pub fn choose(
    kind: Baseline,
    robot: &Robot,
    obstacles: &ObstacleSet,
    edges: &[usize],
    neighbors: &[Neighbor],
    robots: usize,
    max_accel: f32,
    dt: f32,
    scratch: &mut BaselineScratch,
) -> BaselineChoice {
    if kind == Baseline::Dwa {
        return dynamic_window(robot, obstacles, edges, neighbors, max_accel, dt, scratch);
    }
    scratch.apexes.clear();
    scratch.apexes.extend(
        neighbors
            .iter()
            .enumerate()
            .map(|(index, other)| apex(kind, robot, other, index >= robots)),
    );
    // RVO's cone is that of twice the velocity change (each robot takes half): contact comes
    // at the time of 2 (v - apex), as the RVO library computes it.
    let scale = |index: usize| {
        if kind == Baseline::Rvo && index < robots {
            2.0
        } else {
            1.0
        }
    };
    let limit = robot.max_speed * (1.0 - 1e-5);
    let preferred = robot.preferred_velocity.clamp_length_max(limit);
    scratch.candidates.clear();
    scratch
        .candidates
        .extend([preferred, robot.velocity.clamp_length_max(limit), Vec2::ZERO]);
    for ring in 1..=RINGS {
        // Just inside the limit: a rounding past it is a command the world cuts.
        let speed = robot.max_speed * (1.0 - 1e-5) * ring as f32 / RINGS as f32;
        for spoke in 0..SPOKES {
            let angle = (spoke as f32 + 0.5 * (ring % 2) as f32) * std::f32::consts::TAU / SPOKES as f32;
            scratch.candidates.push(Vec2::from_angle(angle) * speed);
        }
    }
    let mut best_free: Option<(f32, Vec2)> = None;
    let mut least_bad: Option<(f32, Vec2)> = None;
    for &candidate in &scratch.candidates {
        let mut robots_time = f32::INFINITY;
        for (index, (other, &apex)) in neighbors.iter().zip(&scratch.apexes).enumerate() {
            let relative = other.position - robot.position;
            let closing = scale(index) * (candidate - apex);
            robots_time = robots_time.min(time_to_disc(relative, closing, robot.radius + other.radius));
        }
        let mut walls_time = f32::INFINITY;
        for &edge in edges {
            let (a, b) = edge_of(obstacles, edge);
            walls_time = walls_time.min(time_to_segment(robot.position, candidate, robot.radius, a, b));
        }
        let away = preferred.distance(candidate);
        if robots_time > robot.time_horizon && walls_time > robot.time_horizon_obst {
            if best_free.is_none_or(|(distance, _)| away < distance) {
                best_free = Some((away, candidate));
            }
            continue;
        }
        let time = robots_time.min(walls_time).max(1e-3);
        let penalty = AGGRESSION * robot.max_speed / time + away;
        if least_bad.is_none_or(|(worst, _)| penalty < worst) {
            least_bad = Some((penalty, candidate));
        }
    }
    BaselineChoice::of(
        best_free.map(|(_, velocity)| velocity),
        least_bad.map(|(_, velocity)| velocity),
    )
}

/// DWA over the velocities reachable within a step.
fn dynamic_window(
    robot: &Robot,
    obstacles: &ObstacleSet,
    edges: &[usize],
    neighbors: &[Neighbor],
    max_accel: f32,
    dt: f32,
    scratch: &mut BaselineScratch,
) -> BaselineChoice {
    let reach = if max_accel.is_finite() {
        max_accel * dt
    } else {
        2.0 * robot.max_speed
    };
    scratch.candidates.clear();
    for i in 0..WINDOW_SIDE {
        for j in 0..WINDOW_SIDE {
            let offset = Vec2::new(i as f32, j as f32) / (WINDOW_SIDE - 1) as f32 * 2.0 - 1.0;
            let candidate = robot.velocity + offset * reach;
            if offset.length() <= 1.0 + 1e-6 && candidate.length() <= robot.max_speed * (1.0 - 1e-5) {
                scratch.candidates.push(candidate);
            }
        }
    }
    let limit = robot.max_speed * (1.0 - 1e-5);
    scratch.candidates.push(robot.velocity.clamp_length_max(limit));
    let toward = robot.preferred_velocity.clamp_length_max(limit);
    scratch
        .candidates
        .push((robot.velocity + (toward - robot.velocity).clamp_length_max(reach)).clamp_length_max(limit));
    let enough = 4.0 * robot.radius;
    let mut best: Option<(f32, Vec2)> = None;
    // With nothing admissible: the latest first contact, then the slowest.
    let mut safest: Option<((f32, f32), Vec2)> = None;
    for &candidate in &scratch.candidates {
        // The first contact with a robot and with a wall, continuously, at constant velocity.
        let mut robots_contact = f32::INFINITY;
        for other in neighbors {
            robots_contact = robots_contact.min(time_to_disc(
                other.position - robot.position,
                candidate - other.velocity,
                robot.radius + other.radius,
            ));
        }
        let mut walls_contact = f32::INFINITY;
        for &edge in edges {
            let (a, b) = edge_of(obstacles, edge);
            walls_contact = walls_contact.min(time_to_segment(robot.position, candidate, robot.radius, a, b));
        }
        let speed = candidate.length();
        let contact = robots_contact.min(walls_contact);
        let key = (contact.min(1e6), -speed);
        if safest.is_none_or(|(most, _)| key > most) {
            safest = Some((key, candidate));
        }
        // Admissible: no contact within the horizons, and able to stop before a wall.
        let stopping = if max_accel.is_finite() {
            speed * speed / (2.0 * max_accel)
        } else {
            0.0
        };
        if robots_contact <= robot.time_horizon
            || walls_contact <= robot.time_horizon_obst
            || (walls_contact.is_finite() && stopping >= walls_contact * speed)
        {
            continue;
        }
        // The clearance along the rollout (sampled: the contacts above are exact).
        let mut gap = f32::INFINITY;
        for step in 1..=ROLLOUT_STEPS {
            let time = robot.time_horizon * step as f32 / ROLLOUT_STEPS as f32;
            let at = robot.position + candidate * time;
            for other in neighbors {
                let there = other.position + other.velocity * time;
                gap = gap.min(at.distance(there) - robot.radius - other.radius);
            }
            for &edge in edges {
                let (a, b) = edge_of(obstacles, edge);
                gap = gap.min(world::geometry::segment_distance_squared(a, b, at).sqrt() - robot.radius);
            }
        }
        let heading = 1.0 - toward.distance(candidate) / (2.0 * robot.max_speed);
        let clearance = gap.clamp(0.0, enough) / enough;
        let score = DWA_HEADING * heading + DWA_CLEARANCE * clearance + DWA_SPEED * speed / robot.max_speed;
        if best.is_none_or(|(top, _)| score > top) {
            best = Some((score, candidate));
        }
    }
    BaselineChoice::of(best.map(|(_, velocity)| velocity), safest.map(|(_, velocity)| velocity))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::orca::Variant;

    fn robot(position: Vec2, velocity: Vec2, preferred: Vec2) -> Robot {
        Robot {
            position,
            velocity,
            preferred_velocity: preferred,
            radius: 0.5,
            max_speed: 2.0,
            time_horizon: 3.0,
            time_horizon_obst: 1.5,
            variant: Variant::default(),
            velocity_reach: None,
        }
    }

    #[test]
    fn times_to_contact_are_exact() {
        // Overlapping: contact now while closing in, never while drawing away (a robot pressed
        // to a wall once found every velocity colliding at once, the way out among them).
        assert_eq!(time_to_disc(Vec2::new(0.5, 0.0), Vec2::new(1.0, 0.0), 1.0), 0.0);
        assert_eq!(
            time_to_disc(Vec2::new(0.5, 0.0), Vec2::new(-1.0, 0.0), 1.0),
            f32::INFINITY
        );
        let wall = (Vec2::new(-1.0, 0.3), Vec2::new(1.0, 0.3));
        assert_eq!(
            time_to_segment(Vec2::ZERO, Vec2::new(0.0, 1.0), 0.5, wall.0, wall.1),
            0.0
        );
        assert_eq!(
            time_to_segment(Vec2::ZERO, Vec2::new(0.0, -1.0), 0.5, wall.0, wall.1),
            f32::INFINITY
        );
        // A point 10 m from a disc of 1 m, closing at 3 m/s: 3 s.
        assert!((time_to_disc(Vec2::new(10.0, 0.0), Vec2::new(3.0, 0.0), 1.0) - 3.0).abs() < 1e-5);
        assert_eq!(
            time_to_disc(Vec2::new(10.0, 0.0), Vec2::new(-3.0, 0.0), 1.0),
            f32::INFINITY
        );
        assert_eq!(time_to_disc(Vec2::new(0.5, 0.0), Vec2::ZERO, 1.0), f32::INFINITY);
        // A disc of 0.5 m, 3 m below a wall from (-1, 3) to (1, 3), rising at 1 m/s: 2.5 s.
        let wall = (Vec2::new(-1.0, 3.0), Vec2::new(1.0, 3.0));
        let t = time_to_segment(Vec2::ZERO, Vec2::new(0.0, 1.0), 0.5, wall.0, wall.1);
        assert!((t - 2.5).abs() < 1e-5, "{t}");
        // Aimed past the wall's end, it meets only the end's disc, or nothing.
        assert_eq!(
            time_to_segment(Vec2::new(5.0, 0.0), Vec2::new(0.0, 1.0), 0.5, wall.0, wall.1),
            f32::INFINITY
        );
    }

    #[test]
    fn every_method_gives_way_to_a_robot_head_on_and_goes_straight_in_the_open() {
        let me = robot(Vec2::ZERO, Vec2::new(2.0, 0.0), Vec2::new(2.0, 0.0));
        let oncoming = Neighbor {
            responsibility: 0.5,
            ..Neighbor::reciprocal(Vec2::new(4.0, 0.1), Vec2::new(-2.0, 0.0), 0.5)
        };
        let obstacles = ObstacleSet::default();
        for kind in [Baseline::Vo, Baseline::Rvo, Baseline::Hrvo, Baseline::Dwa] {
            let mut scratch = BaselineScratch::default();
            let free = choose(kind, &me, &obstacles, &[], &[], 0, 4.0, 0.1, &mut scratch);
            assert!(free.velocity.distance(Vec2::new(2.0, 0.0)) < 1e-4, "{kind:?}: {free:?}");
            let avoiding = choose(kind, &me, &obstacles, &[], &[oncoming], 1, 4.0, 0.1, &mut scratch);
            let miss = time_to_disc(Vec2::new(4.0, 0.1), avoiding.velocity - Vec2::new(-2.0, 0.0), 1.0);
            // VO alone clears the whole cone; the reciprocal ones at least turn; DWA, whose
            // window reaches 0.4 m/s in a step, turns or brakes.
            let braked = kind == Baseline::Dwa && avoiding.velocity.length() < 2.0 - 0.3;
            assert!(
                avoiding.velocity.y.abs() > 0.05 || miss > 3.0 || braked,
                "{kind:?}: {avoiding:?}"
            );
            if kind == Baseline::Vo {
                assert!(miss > me.time_horizon, "VO: contact in {miss} s: {avoiding:?}");
            }
        }
    }

    #[test]
    fn hrvo_keeps_the_reciprocal_leg_on_the_side_already_taken() {
        // Passing above (to the left of) the other robot: the apex moves toward VO's apex on
        // the right side only, so HRVO's apex lies between RVO's and VO's.
        let me = robot(Vec2::ZERO, Vec2::new(2.0, 0.5), Vec2::new(2.0, 0.0));
        let other = Neighbor::reciprocal(Vec2::new(4.0, 0.0), Vec2::new(-2.0, 0.0), 0.5);
        let hrvo = apex(Baseline::Hrvo, &me, &other, false);
        let rvo = apex(Baseline::Rvo, &me, &other, false);
        let vo = apex(Baseline::Vo, &me, &other, false);
        assert_ne!(hrvo, rvo);
        assert!(hrvo.distance(rvo) < rvo.distance(vo) * 2.0, "{hrvo} {rvo} {vo}");
        // Mirrored, mirrored apex.
        let mirrored = robot(Vec2::ZERO, Vec2::new(2.0, -0.5), Vec2::new(2.0, 0.0));
        let mirror = apex(Baseline::Hrvo, &mirrored, &other, false);
        // A mover is avoided whole by every kind.
        assert_eq!(apex(Baseline::Hrvo, &me, &other, true), other.velocity);
        assert!(
            (mirror.x - hrvo.x).abs() < 1e-5 && (mirror.y + hrvo.y).abs() < 1e-5,
            "{mirror} {hrvo}"
        );
    }
}
