//! Where a robot heads, step by step: its goal, or the next waypoint of the path it planned
//! ([`world::planning`]), and what it does once it finds itself stuck. Pure: handed the robot's
//! own state and the robots about it, it keeps its path and its timers.
//!
//! A robot is stuck while it is slower than `stuck_speed` of its preferred speed, away from
//! its goal, for `stuck_after` seconds (the observer counts deadlocks by the same rule from
//! the true states, one per stretch of being stuck; the robot acts again every `stuck_after`
//! while the stretch lasts). It then plans again from where it is, around the slow robots
//! about it if that way is at most [`DETOUR`] times as long as the way past them, and, with
//! `unstick = "right-hand"`, turns its preferred velocity to the right by [`RIGHT_HAND_TURN`]
//! for `stuck_after` seconds. Every robot turning the same
//! way is what parts a symmetric pair (two robots head-on, each the other's mirror image,
//! which ORCA alone keeps stopped face to face) and lets queues at a door fall into lanes.

use std::sync::Arc;

use glam::Vec2;
use world::physics::Body;
use world::scenario::{Planner, RobotSpec, Unstick};

use crate::orca::Neighbor;
use world::planning::{PlanningGrid, path_length};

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
/// cannot be built, which [`world::planning::check_routes`] rules out before a run).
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
    /// Time since the path was last planned (s).
    since_replan: f32,
}

impl Navigator {
    /// The navigator of robot `robot`: straight at its goal, or along the path it plans on
    /// `grid` (if it has none, which [`world::planning::check_routes`] rules out before a run,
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
            // The first waypoint is the start itself.
            next: usize::from(path.len() > 1),
            path,
            slow_for: 0.0,
            keep_right_for: 0.0,
            stuck: 0,
            replanned: 0,
            since_replan: 0.0,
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

    /// How often it took a way around the robots in its way when stuck.
    pub fn times_replanned(&self) -> u32 {
        self.replanned
    }

    /// What robot `spec` in state `body` heads for in the step of `dt` to come (the time since
    /// it last decided); `nearby` are the robots it knows of.
    pub fn heading(&mut self, spec: &RobotSpec, body: Body, dt: f32, nearby: &[Neighbor]) -> Heading {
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
        self.since_replan += dt;
        if let Some(grid) = self.grid.clone() {
            // A cell's leeway for the grid's rounding, never below half the radius.
            let keep = (params.radius - grid.resolution()).max(0.5 * params.radius);
            let sees = |point: Vec2| grid.sees(body.position, point, keep);
            while self.next + 1 < self.path.len()
                && (body.position.distance(self.path[self.next]) <= params.radius || sees(self.path[self.next + 1]))
            {
                self.next += 1;
            }
            // Pushed where it cannot see its waypoint (behind a corner): a path from here.
            if !sees(self.path[self.next]) && self.since_replan >= RESIGHT_EVERY {
                self.replan(spec, body, &[], slow_below);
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

    /// A new path from where the robot is: around the slow robots within its neighbour range
    /// if that way is at most [`DETOUR`] times as long as the way past them, else past them
    /// (better to wait and keep right than to go the long way round a queue that clears);
    /// the old path is kept if there is none.
    fn replan(&mut self, spec: &RobotSpec, body: Body, nearby: &[Neighbor], slow_below: f32) {
        let Some(grid) = &self.grid else {
            return;
        };
        // Whether or not a path comes of it: a robot that finds none waits as long to try again.
        self.since_replan = 0.0;
        let (radius, clearance) = (spec.params.radius, self.planner.clearance);
        let Ok(past) = grid.plan(self.robot, body.position, spec.goal, radius, clearance, &[]) else {
            return;
        };
        let reach = spec.params.neighbor_dist;
        let blockers: Vec<(Vec2, f32)> = nearby
            .iter()
            .filter(|other| other.position.distance(body.position) <= reach && other.velocity.length() < slow_below)
            .map(|other| (other.position, other.radius))
            .collect();
        let around = (!blockers.is_empty())
            .then(|| {
                grid.plan(self.robot, body.position, spec.goal, radius, clearance, &blockers)
                    .ok()
            })
            .flatten()
            .filter(|around| path_length(around) <= DETOUR * path_length(&past));
        self.replanned += u32::from(around.is_some());
        self.path = around.unwrap_or(past);
        // The first waypoint is where the robot is.
        self.next = 1;
    }
}

/// How much longer than the way past the robots in the way a way around them may be.
pub const DETOUR: f32 = 1.5;

/// A robot that lost sight of its next waypoint (pushed behind a corner) replans, at most
/// once in this long (s).
const RESIGHT_EVERY: f32 = 1.0;

#[cfg(test)]
mod tests {
    use super::*;
    use world::scenario::{Route, Scenario};

    fn at(position: Vec2, velocity: Vec2) -> Body {
        Body { position, velocity }
    }

    /// The built-in gate: robot 9 starts at (40, 5) and goes to (-40, 5) through the gate
    /// (|y| < 6 in the wall along x = 0).
    fn gate() -> (Scenario, Navigator) {
        let scenario = Scenario::load("gate").unwrap();
        let mut navigators = navigators(&scenario);
        (scenario, navigators.swap_remove(9))
    }

    #[test]
    fn a_robot_slow_away_from_its_goal_is_stuck_and_keeps_right_for_a_while() {
        let (mut scenario, _) = gate();
        scenario.planner.route = Route::Straight;
        let spec = scenario.robots[9];
        let mut navigator = navigators(&scenario).swap_remove(9);
        let dt = scenario.dt;
        let steps = (scenario.planner.stuck_after / dt).round() as usize;
        let still = at(spec.start, Vec2::ZERO);
        let turns: Vec<f32> = (0..3 * steps)
            .map(|_| navigator.heading(&spec, still, dt, &[]).turn)
            .collect();
        assert!(turns[..steps - 1].iter().all(|&t| t == 0.0), "{turns:?}");
        assert!(turns[steps - 1..].iter().all(|&t| t == -RIGHT_HAND_TURN), "{turns:?}");
        assert_eq!(
            navigator.times_stuck(),
            3,
            "stuck again every stuck_after while it stays"
        );
        // At speed, nobody is stuck.
        let mut moving = navigators(&scenario).swap_remove(9);
        let fast = at(spec.start, Vec2::new(-spec.params.pref_speed, 0.0));
        assert!((0..3 * steps).all(|_| moving.heading(&spec, fast, dt, &[]).turn == 0.0));
        assert_eq!(moving.times_stuck(), 0);
    }

    #[test]
    fn a_stuck_robot_replans_from_where_it_is_with_nobody_about() {
        // Pushed up the wall beside the gate, heading for a waypoint it cannot reach: it once
        // replanned only with slow robots about it, and slid along the wall for the whole run.
        let (scenario, mut navigator) = gate();
        let spec = scenario.robots[9];
        let pushed = at(Vec2::new(2.7, 8.0), Vec2::ZERO);
        let steps = (scenario.planner.stuck_after / scenario.dt).round() as usize;
        for _ in 0..steps {
            navigator.heading(&spec, pushed, scenario.dt, &[]);
        }
        assert_eq!(navigator.times_stuck(), 1);
        assert_eq!(navigator.path()[0], pushed.position, "{:?}", navigator.path());
        assert_eq!(navigator.path().last(), Some(&spec.goal));
    }

    #[test]
    fn a_robot_out_of_sight_of_its_waypoint_replans() {
        let (scenario, mut navigator) = gate();
        let spec = scenario.robots[9];
        let first = navigator.path().to_vec();
        assert_eq!(first[0], spec.start);
        // Moving (not stuck), but north of the gate by the wall: the waypoint before the gate
        // is hidden by nothing, the one beyond it is. After a second it plans from there.
        let pushed = at(Vec2::new(2.7, 20.0), Vec2::new(0.0, -5.0));
        let mut replanned = false;
        for _ in 0..20 {
            let heading = navigator.heading(&spec, pushed, scenario.dt, &[]);
            replanned |= navigator.path()[0] == pushed.position;
            assert_eq!(heading.turn, 0.0);
        }
        assert!(replanned, "still on {first:?}");
        assert_eq!(navigator.times_stuck(), 0);
    }
}
