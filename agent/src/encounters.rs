//! The paper's other fitness for its genetic algorithm: the controllers' inputs drawn by
//! Monte Carlo simulation of Ornstein-Uhlenbeck processes instead of swarm runs. Here one
//! robot crosses to its goal while a neighbour comes across its path with a velocity that is
//! an Ornstein-Uhlenbeck process (mean-reverting to a heading across the path, perturbed by
//! Gaussian noise), one encounter after another; the robot decides as in a run (the
//! [`Decider`], its policy), the neighbour does not avoid. What is counted is what a run
//! counts: collisions, ticks of overlap, and the time to arrive. Pure and deterministic for a
//! seed; no world, no sensing noise, no reciprocity (the neighbour takes no share: a robot
//! that assumes it does is punished for it, which is where this fitness and the runs differ).

use glam::Vec2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use world::physics::Body;
use world::scenario::RobotSpec;

use crate::decide::{Decider, Rules};
use crate::orca::{Neighbor, ObstacleSet};
use crate::policy::{Motion, Policy, reachable_velocity};

/// How the encounters are drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Encounters {
    /// How many.
    pub count: usize,
    /// The neighbour velocity's pull back to its mean (1/s).
    pub reversion: f32,
    /// The noise of the neighbour's velocity, as a share of the robot's speed limit per √s.
    pub noise: f32,
}

impl Default for Encounters {
    fn default() -> Self {
        Self {
            count: 50,
            reversion: 1.0,
            noise: 0.3,
        }
    }
}

/// What the encounters came to.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Outcome {
    /// Encounters run.
    pub encounters: usize,
    /// Times the two discs began to overlap.
    pub collisions: u64,
    /// Ticks they overlapped.
    pub overlap_ticks: u64,
    /// Per encounter, the share of its ticks the robot took to arrive (1 if it did not),
    /// summed.
    pub time: f64,
    /// Encounters in which the robot did not arrive.
    pub unarrived: u64,
}

/// Runs `encounters` for a robot like `spec` (its parameters; start and goal are the
/// encounter's) deciding under `rules` with `policy`, from `seed`.
pub fn run(policy: &Policy, spec: &RobotSpec, rules: &Rules, encounters: &Encounters, seed: u64) -> Outcome {
    let mut outcome = Outcome::default();
    let mut decider = Decider::default();
    let obstacles = ObstacleSet::default();
    let params = spec.params;
    let dt = rules.dt;
    let speed = params.max_speed.max(1e-3);
    // Far enough that the neighbour is out of range at the start.
    let half = 2.0 * params.neighbor_dist.max(params.radius * 4.0);
    let ticks = (3.0 * 2.0 * half / (params.pref_speed.max(1e-3) * dt)).ceil().max(1.0) as u64;
    for encounter in 0..encounters.count {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(encounter as u64);
        let robot = RobotSpec {
            start: Vec2::new(-half, 0.0),
            goal: Vec2::new(half, 0.0),
            params,
        };
        // The neighbour: from one side of the path, heading for a point on it.
        let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let mut position = Vec2::new(rng.random_range(-half..half), side * rng.random_range(0.5 * half..half));
        let aim = Vec2::new(rng.random_range(-0.5 * half..0.5 * half), 0.0);
        let mean = (aim - position).normalize_or_zero() * speed * rng.random_range(0.3..1.0);
        let mut velocity = mean;
        let mut acceleration = Vec2::ZERO;
        let mut body = Body {
            position: robot.start,
            velocity: Vec2::ZERO,
        };
        let mut previous_velocity = Vec2::ZERO;
        let mut overlapping = false;
        let mut arrived = None;
        for tick in 0..ticks {
            if robot.has_arrived(body) {
                arrived = Some(tick);
                break;
            }
            let within = position.distance(body.position) <= params.neighbor_dist;
            let neighbors = [Neighbor::reciprocal(position, velocity, params.radius)];
            let motions = [Motion {
                acceleration,
                max_speed: speed,
                max_accel: params.max_accel,
                ..Motion::default()
            }];
            let count = usize::from(within && params.max_neighbors > 0);
            let own = Motion {
                acceleration: (body.velocity - previous_velocity) / dt,
                max_speed: speed,
                max_accel: params.max_accel,
                ..Motion::default()
            };
            let choice = decider.decide(
                &robot,
                rules,
                &obstacles,
                body,
                crate::navigate::Heading::goal(robot.goal),
                &own,
                &neighbors[..count],
                &motions[..count],
                std::iter::empty(),
                policy,
            );
            previous_velocity = body.velocity;
            let chosen = if choice.decision.velocity.is_finite() {
                choice.decision.velocity
            } else {
                body.velocity
            };
            body.velocity = reachable_velocity(body.velocity, chosen, speed, params.max_accel, dt);
            body.position += body.velocity * dt;
            // The neighbour's velocity, one Euler-Maruyama step of the process.
            let noise = Vec2::new(standard_normal(&mut rng), standard_normal(&mut rng));
            let next = velocity
                + encounters.reversion * (mean - velocity) * dt
                + noise * (encounters.noise * speed * dt.sqrt());
            let next = next.clamp_length_max(speed);
            acceleration = (next - velocity) / dt;
            velocity = next;
            position += velocity * dt;
            let overlap = position.distance(body.position) < 2.0 * params.radius;
            outcome.collisions += u64::from(overlap && !overlapping);
            outcome.overlap_ticks += u64::from(overlap);
            overlapping = overlap;
        }
        outcome.encounters += 1;
        match arrived {
            Some(tick) => outcome.time += tick as f64 / ticks as f64,
            None => {
                outcome.time += 1.0;
                outcome.unarrived += 1;
            }
        }
    }
    outcome
}

/// A draw of the standard normal distribution (Box-Muller).
fn standard_normal(rng: &mut impl Rng) -> f32 {
    let u: f32 = rng.random_range(f32::EPSILON..1.0);
    let v: f32 = rng.random_range(0.0..1.0);
    (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * v).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use world::scenario::{Avoidance, OrcaVariant, RobotParams};

    fn setup() -> (RobotSpec, Rules) {
        let params = RobotParams {
            max_speed: 2.0,
            pref_speed: 2.0,
            ..RobotParams::DEFAULT
        };
        let spec = RobotSpec {
            start: Vec2::ZERO,
            goal: Vec2::ZERO,
            params,
        };
        let rules = Rules {
            variant: OrcaVariant::default(),
            dt: 0.1,
            avoidance: Avoidance::default(),
            delay: 0.0,
        };
        (spec, rules)
    }

    #[test]
    fn encounters_repeat_for_a_seed_and_differ_for_another() {
        let (spec, rules) = setup();
        let encounters = Encounters {
            count: 20,
            ..Encounters::default()
        };
        let once = run(&Policy::Orca, &spec, &rules, &encounters, 1);
        assert_eq!(once, run(&Policy::Orca, &spec, &rules, &encounters, 1));
        assert_eq!(once.encounters, 20);
        let other = run(&Policy::Orca, &spec, &rules, &encounters, 2);
        assert_ne!(once, other);
        assert!(once.unarrived < 20, "the robot gets past: {once:?}");
    }

    #[test]
    fn a_robot_that_avoids_overlaps_less_than_one_that_does_not() {
        // ORCA against a robot that takes no neighbour into account.
        let (spec, rules) = setup();
        let encounters = Encounters {
            count: 40,
            ..Encounters::default()
        };
        let avoiding = run(&Policy::Orca, &spec, &rules, &encounters, 3);
        let mut blind = spec;
        blind.params.max_neighbors = 0;
        let blind_outcome = run(&Policy::Orca, &blind, &rules, &encounters, 3);
        // It still touches (it takes half the avoidance, the neighbour none), but briefly.
        assert!(
            2 * avoiding.overlap_ticks < blind_outcome.overlap_ticks,
            "{avoiding:?} against {blind_outcome:?}"
        );
    }
}
