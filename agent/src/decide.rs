//! One robot's decision, from what it perceives: the step that the in-process runner and the
//! agent process share, so that both decide exactly alike. Pure: no IO, no clock.

use glam::Vec2;
use world::physics::Body;
use world::scenario::{OrcaVariant, RobotSpec};

use crate::goal::preferred_velocity;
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
}

/// Scratch for [`Decider::decide`], kept so that deciding allocates nothing.
#[derive(Clone, Debug, Default)]
pub struct Decider {
    obstacle_neighbors: Vec<(f32, usize)>,
    edges: Vec<usize>,
    neighbors: Vec<Neighbor>,
    workspace: Workspace,
}

/// What [`Decider::decide`] chose, and from what.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Choice {
    /// The robot as ORCA saw it (its preferred velocity included).
    pub robot: Robot,
    /// ORCA's decision.
    pub decision: Decision,
}

impl Decider {
    /// Chooses a velocity for the robot `spec` in state `body`.
    ///
    /// `robot_neighbors` are the robots it considers, nearest first, with the reciprocal
    /// share; `motions` their estimated motion (same order). `movers` are the moving
    /// obstacles it senses: they do not avoid, so the robot takes all of the avoidance on
    /// itself. The policy then shapes the robot neighbours (ORCA-FL).
    #[allow(clippy::too_many_arguments)]
    pub fn decide(
        &mut self,
        spec: &RobotSpec,
        variant: OrcaVariant,
        dt: f32,
        obstacles: &ObstacleSet,
        body: Body,
        robot_neighbors: &[Neighbor],
        motions: &[Motion],
        movers: impl IntoIterator<Item = PerceivedMover>,
        policy: &Policy,
    ) -> Choice {
        let params = &spec.params;
        let robot = Robot {
            position: body.position,
            velocity: body.velocity,
            preferred_velocity: preferred_velocity(
                body.position,
                spec.goal,
                params.pref_speed,
                params.max_accel,
                params.approach,
                dt,
            ),
            radius: params.radius,
            max_speed: params.max_speed,
            time_horizon: params.time_horizon,
            time_horizon_obst: params.time_horizon_obst,
            variant,
        };
        select_obstacle_neighbors(obstacles, body.position, params.obstacle_range(), &mut self.obstacle_neighbors);
        self.edges.clear();
        self.edges.extend(self.obstacle_neighbors.iter().map(|&(_, edge)| edge));

        self.neighbors.clear();
        self.neighbors.extend_from_slice(robot_neighbors);
        for mover in movers {
            self.neighbors.push(Neighbor {
                responsibility: 1.0,
                ..Neighbor::reciprocal(mover.position, mover.velocity, mover.radius)
            });
        }
        if let Policy::OrcaFl(orca_fl) = policy {
            orca_fl.shape(&robot, params.max_accel, dt, &mut self.neighbors, robot_neighbors.len(), motions);
        }
        let decision =
            orca::compute_new_velocity(&robot, obstacles, &self.edges, &self.neighbors, dt, &mut self.workspace);
        Choice { robot, decision }
    }
}
