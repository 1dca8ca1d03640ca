//! One robot's decision, from what it perceives: the step that the in-process runner and the
//! agent process share, so that both decide exactly alike. Pure: no IO, no clock.

use glam::Vec2;
use world::physics::Body;
use world::scenario::{Avoidance, OrcaVariant, RobotSpec, Scenario};

use crate::goal::preferred_velocity;
use crate::navigate::Heading;
use crate::orca::{self, Decision, Neighbor, ObstacleSet, Robot, Workspace, select_obstacle_neighbors};
use crate::policy::{Motion, Policy};

/// A moving obstacle as the robot perceives it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PerceivedMover {
    /// Its centre (m).
    pub position: Vec2,
    /// Its velocity (m/s).
    pub velocity: Vec2,
    /// The radius ORCA avoids (m): the disc around its shape.
    pub radius: f32,
    /// Standard deviation of the sensed position (m); 0 when sensing is ideal.
    pub position_sigma: f32,
}

/// The parts of a scenario every decision of the run uses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rules {
    /// Which ORCA rules decide.
    pub variant: OrcaVariant,
    /// The time step (s).
    pub dt: f32,
    /// What ORCA takes into account beyond RVO2.
    pub avoidance: Avoidance,
    /// How old a neighbour's broadcast is when it is used (s): the medium's delay.
    pub delay: f32,
}

impl Rules {
    /// The rules of `scenario`.
    pub fn of(scenario: &Scenario) -> Self {
        Self {
            variant: scenario.orca,
            dt: scenario.dt,
            avoidance: scenario.avoidance,
            delay: scenario.medium.delay_ticks as f32 * scenario.dt,
        }
    }
}

/// Scratch for [`Decider::decide`], kept so that deciding allocates nothing.
#[derive(Clone, Debug, Default)]
pub struct Decider {
    obstacle_neighbors: Vec<(f32, usize)>,
    edges: Vec<usize>,
    neighbors: Vec<Neighbor>,
    mover_sigmas: Vec<f32>,
    workspace: Workspace,
    baseline: crate::baselines::BaselineScratch,
}

/// What [`Decider::decide`] chose, and from what.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Choice {
    /// The robot as ORCA saw it (its preferred velocity included; its radius without margin).
    pub robot: Robot,
    /// ORCA's decision.
    pub decision: Decision,
}

/// How many of `positions` lie strictly within `reach` of `at`: the density the reciprocal
/// controllers take, counted alike by the robot processes and the in-process runner.
pub fn count_within(at: Vec2, reach: f32, positions: impl IntoIterator<Item = Vec2>) -> usize {
    let reach_sq = reach * reach;
    positions
        .into_iter()
        .filter(|position| (*position - at).length_squared() < reach_sq)
        .count()
}

/// How far a robot heard `delay` seconds ago may be from where it is extrapolated at its
/// broadcast velocity: it may have accelerated all along (at most twice its speed limit).
fn delay_margin(motion: &Motion, delay: f32) -> f32 {
    if delay <= 0.0 {
        return 0.0;
    }
    (0.5 * motion.max_accel * delay * delay).min(2.0 * motion.max_speed * delay)
}

impl Decider {
    /// The neighbours of the last decision as ORCA took them (robots first, nearest first,
    /// then movers): their shares and predicted velocities, their discs grown by the margins.
    pub fn shaped_neighbors(&self) -> &[Neighbor] {
        &self.neighbors
    }

    /// Chooses a velocity for the robot `spec` in state `body`, heading for `heading` (its
    /// goal, or a waypoint of its path: [`crate::navigate`]).
    ///
    /// `robot_neighbors` are the robots it considers, nearest first, with the reciprocal
    /// share; `motions` what it knows of each (same order), `own` of itself. `movers` are the
    /// moving obstacles it senses: they do not avoid, so the robot takes all of the avoidance
    /// on itself (`mover_share` of it, a scenario may say). The policy then shapes the neighbours (ORCA-FL), and the robust parts the
    /// rules turn on apply: the reachable velocities, the uncertainty margins.
    #[allow(clippy::too_many_arguments)]
    pub fn decide(
        &mut self,
        spec: &RobotSpec,
        rules: &Rules,
        obstacles: &ObstacleSet,
        body: Body,
        heading: Heading,
        own: &Motion,
        robot_neighbors: &[Neighbor],
        motions: &[Motion],
        movers: impl IntoIterator<Item = PerceivedMover>,
        policy: &Policy,
    ) -> Choice {
        let params = &spec.params;
        let dt = rules.dt;
        let avoidance = &rules.avoidance;
        let robot = Robot {
            position: body.position,
            velocity: body.velocity,
            preferred_velocity: Vec2::from_angle(heading.turn).rotate(preferred_velocity(
                body.position,
                heading.point,
                params.pref_speed,
                params.max_accel,
                // Full speed through waypoints; the approach to the goal as the scenario says.
                if heading.is_goal {
                    params.approach
                } else {
                    world::scenario::GoalApproach::Rvo2
                },
                dt,
            )),
            radius: params.radius,
            max_speed: params.max_speed,
            time_horizon: params.time_horizon,
            time_horizon_obst: params.time_horizon_obst,
            variant: rules.variant,
            velocity_reach: (avoidance.acceleration && params.max_accel.is_finite()).then_some(params.max_accel * dt),
        };

        self.neighbors.clear();
        self.neighbors.extend_from_slice(robot_neighbors);
        self.mover_sigmas.clear();
        for mover in movers {
            self.neighbors.push(Neighbor {
                responsibility: rules.avoidance.mover_share,
                ..Neighbor::reciprocal(mover.position, mover.velocity, mover.radius)
            });
            self.mover_sigmas.push(mover.position_sigma);
        }
        let robots = robot_neighbors.len();
        if let Policy::OrcaFl(orca_fl) = policy {
            orca_fl.shape(&robot, own, dt, dt + rules.delay, &mut self.neighbors, robots, motions);
        }

        // Margins after the controllers: their distance input is the gap as broadcast, the
        // same for both robots of a pair.
        let mut deciding = robot;
        if avoidance.clearance > 0.0 || avoidance.clearance_steps > 0.0 {
            // Room for what the 3-D fallback gives up: `clearance` plus `clearance_steps` steps
            // of travel. A pair keeps that at the faster robot's speed, from the velocities as
            // broadcast, so that both robots compute the same; robots at rest at their goals
            // need no room for a fast step. Half at the robot's own speed is its own share (it
            // keeps that from obstacles and movers too), the rest of the pair's goes on the
            // neighbour.
            let room = |speed: f32| avoidance.clearance + avoidance.clearance_steps * dt * speed;
            let own_speed = robot.velocity.length();
            let own_half = 0.5 * room(own_speed);
            deciding.radius += own_half;
            for neighbor in &mut self.neighbors {
                neighbor.radius += room(own_speed.max(neighbor.velocity.length())) - own_half;
            }
        }
        if avoidance.uncertainty {
            let sigmas = avoidance.margin_sigmas;
            deciding.radius += sigmas * own.position_sigma;
            for (neighbor, motion) in self.neighbors[..robots].iter_mut().zip(motions) {
                neighbor.position += neighbor.velocity * rules.delay;
                neighbor.radius += sigmas * motion.position_sigma + delay_margin(motion, rules.delay);
            }
            for (mover, sigma) in self.neighbors[robots..].iter_mut().zip(&self.mover_sigmas) {
                mover.radius += sigmas * sigma;
            }
        }

        select_obstacle_neighbors(
            obstacles,
            body.position,
            params.obstacle_range(),
            &mut self.obstacle_neighbors,
        );
        self.edges.clear();
        self.edges.extend(self.obstacle_neighbors.iter().map(|&(_, edge)| edge));
        let decision = match policy {
            Policy::Baseline(kind) => {
                let choice = crate::baselines::choose(
                    *kind,
                    &deciding,
                    obstacles,
                    &self.edges,
                    &self.neighbors,
                    robots,
                    params.max_accel,
                    dt,
                    &mut self.baseline,
                );
                Decision {
                    velocity: choice.velocity,
                    used_fallback: choice.no_free_candidate,
                    degenerate_lines: 0,
                }
            }
            Policy::Orca | Policy::OrcaFl(_) => orca::compute_new_velocity(
                &deciding,
                obstacles,
                &self.edges,
                &self.neighbors,
                dt,
                &mut self.workspace,
            ),
        };
        Choice { robot, decision }
    }
}
