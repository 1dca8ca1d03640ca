//! Where a robot heads, step by step: its goal, or the next waypoint of the path it planned
//! ([`crate::planner`]), and what it does once it finds itself stuck. Pure: handed the robot's
//! own state and the robots about it, it keeps its path and its timers.
//!
//! A robot is stuck while it is slower than `stuck_speed` of its preferred speed, away from
//! its goal, for `stuck_after` seconds (the observer counts deadlocks by the same rule from
//! the true states). It then replans with the slow robots about it as obstacles (another way
//! round, if the map has one) and, with `unstick = "right-hand"`, turns its preferred velocity
//! to the right by [`RIGHT_HAND_TURN`] for `stuck_after` seconds. Every robot turning the same
//! way is what parts a symmetric pair (two robots head-on, each the other's mirror image,
//! which ORCA alone keeps stopped face to face) and lets queues at a door fall into lanes.

use std::sync::Arc;

use glam::Vec2;
use world::physics::Body;
use world::scenario::{Planner, RobotSpec, Unstick};

use crate::planner::PlanningGrid;

/// How far a stuck robot turns its preferred velocity with the right-hand rule (rad).
pub const RIGHT_HAND_TURN: f32 = std::f32::consts::FRAC_PI_4;

/// What a robot heads for this step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Heading {
    /// The point it heads for.
    pub point: Vec2,
    /// Whether that is its goal (it brakes for the goal, not for a waypoint).
    pub is_goal: bool,
    /// How far to turn the preferred velocity (rad, counter-clockwise positive).
    pub turn: f32,
}

/// The planning grid robots of `scenario` share, if they plan (`None` also when the grid
/// cannot be built, which [`crate::planner::check_routes`] rules out before a run).
pub fn shared_grid(scenario: &world::scenario::Scenario) -> Option<Arc<PlanningGrid>> {
    (scenario.planner.route == world::scenario::Route::Planned)
        .then(|| PlanningGrid::of(scenario).ok().map(Arc::new))
        .flatten()
}

/// A navigator for every robot of `scenario`, on one shared grid.
pub fn navigators(scenario: &world::scenario::Scenario) -> Vec<Navigator> {
    let grid = shared_grid(scenario);
    scenario
        .robots
        .iter()
        .enumerate()
        .map(|(robot, spec)| Navigator::new(robot, spec, &scenario.planner, grid.clone()))
        .collect()
}

impl Heading {
    /// Straight at `goal`, no turn: the paper's robots.
    pub fn goal(goal: Vec2) -> Self {
        Self {
            point: goal,
            is_goal: true,
            turn: 0.0,
        }
    }
}

/// A robot's way to its goal, and its stuck timers.
#[derive(Clone, Debug)]
pub struct Navigator {
    robot: usize,
    planner: Planner,
    grid: Option<Arc<PlanningGrid>>,
    /// Waypoints, the goal last.
    path: Vec<Vec2>,
    /// The waypoint headed for.
    next: usize,
    /// How long the robot has been slow away from its goal (s).
    slow_for: f32,
    /// How much longer it keeps right (s).
    keep_right_for: f32,
    /// How often it found itself stuck, and how often it found another path then.
    stuck: u32,
    replanned: u32,
}

impl Navigator {
    /// The navigator of robot `robot`: straight at its goal, or along the path it plans on
    /// `grid` (if it has none, which [`crate::planner::check_routes`] rules out before a run,
    /// straight at its goal).
    pub fn new(robot: usize, spec: &RobotSpec, planner: &Planner, grid: Option<Arc<PlanningGrid>>) -> Self {
        let path = grid
            .as_ref()
            .and_then(|grid| {
                grid.plan(robot, spec.start, spec.goal, spec.params.radius, planner.clearance, &[])
                    .ok()
            })
            .unwrap_or_else(|| vec![spec.goal]);
        Self {
            robot,
            planner: *planner,
            grid,
            path,
            next: 0,
            slow_for: 0.0,
            keep_right_for: 0.0,
            stuck: 0,
            replanned: 0,
        }
    }

    /// The waypoints, the goal last.
    pub fn path(&self) -> &[Vec2] {
        &self.path
    }

    /// How often the robot found itself stuck.
    pub fn times_stuck(&self) -> u32 {
        self.stuck
    }

    /// How often it found another path when stuck.
    pub fn times_replanned(&self) -> u32 {
        self.replanned
    }

    /// What robot `spec` in state `body` heads for in the step of `dt` to come; `nearby` are
    /// the robots it knows of (position, velocity, radius).
    pub fn heading(&mut self, spec: &RobotSpec, body: Body, dt: f32, nearby: &[(Vec2, Vec2, f32)]) -> Heading {
        let params = &spec.params;
        let slow_below = self.planner.stuck_speed * params.pref_speed;
        let away = body.position.distance(spec.goal) > params.goal_tolerance;
        if away && body.velocity.length() < slow_below {
            self.slow_for += dt;
        } else {
            self.slow_for = 0.0;
        }
        if self.slow_for >= self.planner.stuck_after - 1e-4 {
            self.slow_for = 0.0;
            self.stuck += 1;
            self.replan(spec, body, nearby, slow_below);
            if self.planner.unstick == Unstick::RightHand {
                self.keep_right_for = self.planner.stuck_after;
            }
        }
        if let Some(grid) = &self.grid {
            while self.next + 1 < self.path.len()
                && (body.position.distance(self.path[self.next]) <= params.radius
                    || grid.sees(body.position, self.path[self.next + 1], params.radius))
            {
                self.next += 1;
            }
        }
        let turn = if self.keep_right_for > 0.0 {
            self.keep_right_for -= dt;
            -RIGHT_HAND_TURN
        } else {
            0.0
        };
        Heading {
            point: self.path[self.next],
            is_goal: self.next + 1 == self.path.len(),
            turn,
        }
    }

    /// A new path from where the robot is, around the slow robots within its neighbour
    /// range; kept only if there is one.
    fn replan(&mut self, spec: &RobotSpec, body: Body, nearby: &[(Vec2, Vec2, f32)], slow_below: f32) {
        let Some(grid) = &self.grid else {
            return;
        };
        let reach = spec.params.neighbor_dist;
        let blockers: Vec<(Vec2, f32)> = nearby
            .iter()
            .filter(|(position, velocity, _)| {
                position.distance(body.position) <= reach && velocity.length() < slow_below
            })
            .map(|&(position, _, radius)| (position, radius))
            .collect();
        if blockers.is_empty() {
            return;
        }
        if let Ok(path) = grid.plan(
            self.robot,
            body.position,
            spec.goal,
            spec.params.radius,
            self.planner.clearance,
            &blockers,
        ) {
            self.path = path;
            self.next = 0;
            self.replanned += 1;
        }
    }
}
