//! The tally of a run: fed the true states once per tick, it keeps the collisions, arrivals,
//! separations, path lengths, speeds and oscillations that the report prints.

use std::fmt;

use glam::Vec2;
use serde::{Deserialize, Serialize};
use world::physics::Body;
use world::scenario::{RobotSpec, Scenario};

use crate::collide::{BroadPhase, CONTACT_TOLERANCE, Detector, Other, TickContacts, Travel};

/// A robot that has left its goal region this many times after first reaching it is
/// oscillating. Once is ordinary: robots that arrive keep running ORCA and step aside for
/// robots passing through. Twice or more is the robot circling or bouncing at its goal, the
/// behaviour that left the paper's "-" cells, where the steps to arrive could not be measured.
pub const OSCILLATION_EXITS: u32 = 2;

/// A robot has left its goal region only once it is farther from the goal than its
/// `goal_tolerance` by this share of the tolerance ...
pub const EXIT_MARGIN_SHARE: f32 = 0.1;

/// ... plus this much (m): a robot hovering on the edge of the region, or with a zero
/// tolerance, does not leave it every tick.
pub const EXIT_MARGIN_MIN: f32 = 1.0e-3;

/// How the tally detects collisions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Overlaps shallower than this are contact, not collision (m).
    pub tolerance: f32,
    /// How candidate pairs are found.
    pub broad_phase: BroadPhase,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            tolerance: CONTACT_TOLERANCE,
            broad_phase: BroadPhase::Grid,
        }
    }
}

/// Why a tick could not be tallied. The tally is unchanged then.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ObserveError {
    /// Not as many robot states as the scenario has robots.
    RobotCount {
        /// The scenario's robots.
        expected: usize,
        /// The states given.
        got: usize,
    },
    /// Not as many lost flags as robots (an empty slice means none lost).
    LostCount {
        /// The scenario's robots.
        expected: usize,
        /// The flags given.
        got: usize,
    },
    /// Not as many mover states as the scenario has movers.
    MoverCount {
        /// The scenario's movers.
        expected: usize,
        /// The states given.
        got: usize,
    },
    /// The tick is not after the last one tallied.
    TickNotAfter {
        /// The last tick tallied.
        last: u64,
        /// The tick given.
        got: u64,
    },
}

impl fmt::Display for ObserveError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ObserveError::RobotCount { expected, got } => {
                write!(f, "{got} robot states for {expected} robots")
            }
            ObserveError::LostCount { expected, got } => {
                write!(f, "{got} lost flags for {expected} robots")
            }
            ObserveError::MoverCount { expected, got } => {
                write!(f, "{got} mover states for {expected} movers")
            }
            ObserveError::TickNotAfter { last, got } => {
                write!(f, "tick {got} does not follow tick {last}")
            }
        }
    }
}

impl std::error::Error for ObserveError {}

/// Collision events.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Collisions {
    /// Robot pairs that started to overlap.
    pub robot_robot: u64,
    /// Robots that started to overlap a static obstacle or a mover.
    pub robot_obstacle: u64,
    /// Both.
    pub total: u64,
}

/// Pairs overlapping at a tick, summed over the ticks: how long collisions lasted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct OverlapTicks {
    /// Robot pairs.
    pub robot_robot: u64,
    /// Robot-obstacle pairs, movers included.
    pub robot_obstacle: u64,
}

/// One collision.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CollisionEvent {
    /// The tick at whose end the pair was first seen overlapping (or passed through): the
    /// overlap began after the tick before.
    pub tick: u64,
    /// When the overlap began (s), within the tick.
    pub time_s: f32,
    /// The robot (for two robots, the lower index).
    pub robot: usize,
    /// What it collided with.
    pub with: Other,
}

/// The smallest separation of two robots seen.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Separation {
    /// Surface distance (m), negative when they overlapped.
    pub gap: f64,
    /// The two robots.
    pub robots: (usize, usize),
    /// When (s).
    pub time_s: f32,
}

/// Where a robot stands with its goal region (position only).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
enum GoalRegion {
    #[default]
    NotYetReached,
    Inside,
    Left,
}

/// A stretch of time a robot was stuck: slower than its scenario's `[planner] stuck_speed`
/// share of its preferred speed, away from its goal, for `stuck_after` seconds or more (the
/// rule robots unstick by, applied here to the true states).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Deadlock {
    /// The robot.
    pub robot: usize,
    /// The tick it became slow.
    pub from_tick: u64,
    /// The last tick it was still slow (so far, while it lasts).
    pub to_tick: u64,
}

/// A robot closer than this to a mover (surface to surface, m) is too close for comfort, if
/// the mover is a person: CrowdNav's discomfort distance is 0.2 m for a robot of 0.3 m; ours
/// are larger and faster, so half a metre.
pub const COMFORT_DISTANCE: f32 = 0.5;

/// What the shell needs to know after a tick.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Observed {
    /// Collision events that began in this tick.
    pub new_collisions: u64,
    /// Every live robot is within its goal tolerance and slower than its arrival speed (and
    /// at least one robot is live): the run may end.
    pub all_arrived: bool,
}

#[derive(Clone, Debug)]
struct Previous {
    tick: u64,
    robots: Vec<Body>,
    robot_valid: Vec<bool>,
    lost: Vec<bool>,
    movers: Vec<Body>,
    mover_valid: Vec<bool>,
}

/// The metrics of a run, tallied tick by tick from the true states.
///
/// Feed it with [`Tally::observe`] once per tick, from tick 0 (the initial state) on. A body
/// with a non-finite position or velocity is left out of that tick and counted in
/// [`Tally::invalid_states`]; when it is valid again it is taken as first seen there (no
/// path, acceleration or collision is made up for the ticks it was missing).
#[derive(Clone, Debug)]
pub struct Tally {
    scenario_name: String,
    dt: f32,
    tolerance: f32,
    goals: Vec<Vec2>,
    /// The robots, for the arrival rule they share with the world (`RobotSpec::has_arrived`).
    specs: Vec<RobotSpec>,
    goal_tolerance: Vec<f32>,
    mover_count: usize,
    detector: Detector,
    previous: Option<Previous>,
    first_tick: Option<u64>,

    collisions: Collisions,
    overlap_ticks: OverlapTicks,
    events: Vec<CollisionEvent>,
    min_separation: Option<Separation>,
    arrival_tick: Vec<Option<u64>>,
    arrived_now: Vec<bool>,
    region: Vec<GoalRegion>,
    goal_exits: Vec<u32>,
    path_length: Vec<f64>,
    ever_lost: Vec<bool>,
    all_arrived_tick: Option<u64>,
    max_speed: f32,
    max_accel: f32,
    invalid_states: u64,
    /// Each robot's stuck speed (m/s), and how long it must last (s).
    stuck_speed: Vec<f32>,
    stuck_after: f32,
    /// The tick each robot became slow away from its goal, and its deadlock under way.
    slow_since: Vec<Option<u64>>,
    open_deadlock: Vec<Option<usize>>,
    deadlocks: Vec<Deadlock>,
    /// The radius of the disc around each mover (m).
    mover_radius: Vec<f32>,
    /// Robot-seconds spent closer than [`COMFORT_DISTANCE`] to a mover.
    discomfort_s: f64,
    /// The smallest gap between a robot and a mover at a tick (m).
    closest_mover: Option<f32>,

    contacts: TickContacts,
    robot_travel: Vec<Option<Travel>>,
    mover_travel: Vec<Option<Travel>>,
}

fn valid(body: &Body) -> bool {
    body.position.is_finite() && body.velocity.is_finite()
}

impl Tally {
    /// Robot `id` at `tick` is slow away from its goal, or not.
    fn track_deadlock(&mut self, id: usize, tick: u64, slow: bool) {
        if !slow {
            self.slow_since[id] = None;
            self.open_deadlock[id] = None;
            return;
        }
        let since = *self.slow_since[id].get_or_insert(tick);
        match self.open_deadlock[id] {
            Some(index) => self.deadlocks[index].to_tick = tick,
            // Slow at every tick from `since` to this one: that many steps of time.
            None if (tick - since + 1) as f32 * self.dt >= self.stuck_after - 1e-4 => {
                self.open_deadlock[id] = Some(self.deadlocks.len());
                self.deadlocks.push(Deadlock {
                    robot: id,
                    from_tick: since,
                    to_tick: tick,
                });
            }
            None => {}
        }
    }

    /// Robot-seconds spent closer than [`COMFORT_DISTANCE`] to a mover, surface to surface.
    pub fn discomfort_s(&self) -> f64 {
        self.discomfort_s
    }

    /// The smallest gap between a robot and a mover seen at a tick (m); `None` without movers.
    pub fn closest_mover(&self) -> Option<f32> {
        self.closest_mover
    }

    /// The deadlocks seen, in the order they began to count.
    pub fn deadlocks(&self) -> &[Deadlock] {
        &self.deadlocks
    }

    /// A tally for the scenario with the default settings.
    pub fn new(scenario: &Scenario) -> Tally {
        Tally::with_settings(scenario, Settings::default())
    }

    /// A tally for the scenario.
    pub fn with_settings(scenario: &Scenario, settings: Settings) -> Tally {
        let robots = scenario.robots.len();
        Tally {
            scenario_name: scenario.name.clone(),
            dt: scenario.dt,
            tolerance: settings.tolerance.max(0.0),
            goals: scenario.robots.iter().map(|r| r.goal).collect(),
            specs: scenario.robots.clone(),
            goal_tolerance: scenario.robots.iter().map(|r| r.params.goal_tolerance).collect(),
            mover_count: scenario.movers.len(),
            detector: Detector::new(scenario, settings.tolerance, settings.broad_phase),
            previous: None,
            first_tick: None,
            collisions: Collisions::default(),
            overlap_ticks: OverlapTicks::default(),
            events: Vec::new(),
            min_separation: None,
            arrival_tick: vec![None; robots],
            arrived_now: vec![false; robots],
            region: vec![GoalRegion::NotYetReached; robots],
            goal_exits: vec![0; robots],
            path_length: vec![0.0; robots],
            ever_lost: vec![false; robots],
            all_arrived_tick: None,
            max_speed: 0.0,
            max_accel: 0.0,
            invalid_states: 0,
            stuck_speed: scenario
                .robots
                .iter()
                .map(|r| scenario.planner.stuck_speed * r.params.pref_speed)
                .collect(),
            stuck_after: scenario.planner.stuck_after,
            slow_since: vec![None; robots],
            open_deadlock: vec![None; robots],
            deadlocks: Vec::new(),
            mover_radius: scenario.movers.iter().map(|m| m.shape.bounding_radius()).collect(),
            discomfort_s: 0.0,
            closest_mover: None,
            contacts: TickContacts::default(),
            robot_travel: Vec::with_capacity(robots),
            mover_travel: Vec::new(),
        }
    }

    /// Tallies tick `tick`: the robots' true states, which robots are lost (stopped bodies
    /// that still collide; an empty slice means none), and the movers' true states. Ticks must
    /// increase; a skipped tick is taken as one linear motion over the ticks missed.
    pub fn observe(
        &mut self,
        tick: u64,
        robots: &[Body],
        lost: &[bool],
        movers: &[Body],
    ) -> Result<Observed, ObserveError> {
        let count = self.goals.len();
        if robots.len() != count {
            return Err(ObserveError::RobotCount {
                expected: count,
                got: robots.len(),
            });
        }
        if !lost.is_empty() && lost.len() != count {
            return Err(ObserveError::LostCount {
                expected: count,
                got: lost.len(),
            });
        }
        if movers.len() != self.mover_count {
            return Err(ObserveError::MoverCount {
                expected: self.mover_count,
                got: movers.len(),
            });
        }
        if let Some(last) = self.last_tick().filter(|&last| tick <= last) {
            return Err(ObserveError::TickNotAfter { last, got: tick });
        }
        let is_lost = |id: usize| lost.get(id).copied().unwrap_or(false);
        self.first_tick.get_or_insert(tick);

        let robot_valid: Vec<bool> = robots.iter().map(valid).collect();
        let mover_valid: Vec<bool> = movers.iter().map(valid).collect();
        self.invalid_states += robot_valid.iter().chain(&mover_valid).filter(|v| !**v).count() as u64;

        // Collisions.
        let travel = |now: &Body, now_valid: bool, before: Option<(&Body, bool)>| {
            now_valid.then(|| match before {
                Some((before, true)) => Travel {
                    from: before.position,
                    to: now.position,
                    fresh: false,
                },
                _ => Travel::first(now.position),
            })
        };
        self.robot_travel.clear();
        self.mover_travel.clear();
        for id in 0..count {
            let before = self.previous.as_ref().map(|p| (&p.robots[id], p.robot_valid[id]));
            self.robot_travel.push(travel(&robots[id], robot_valid[id], before));
        }
        for index in 0..movers.len() {
            let before = self.previous.as_ref().map(|p| (&p.movers[index], p.mover_valid[index]));
            self.mover_travel
                .push(travel(&movers[index], mover_valid[index], before));
        }
        let reach = match self.min_separation {
            Some(separation) => separation.gap.max(0.0),
            None => {
                let positions: Vec<Option<Vec2>> = robots
                    .iter()
                    .zip(&robot_valid)
                    .map(|(body, ok)| ok.then_some(body.position))
                    .collect();
                self.detector.closest_gap(&positions).map_or(0.0, |c| c.gap.max(0.0))
            }
        };
        self.detector
            .sweep(&self.robot_travel, &self.mover_travel, reach, &mut self.contacts);

        let last_tick = self.previous.as_ref().map_or(tick, |p| p.tick);
        let span = (tick - last_tick) as f64;
        // Rounded once to f32, as tick times are (see `tick_time`).
        let time_at = |share: f64| ((last_tick as f64 + share * span) * f64::from(self.dt)) as f32;
        for contact in &self.contacts.contacts {
            match contact.other {
                Other::Robot(_) => self.collisions.robot_robot += 1,
                Other::Obstacle(_) | Other::Mover(_) => self.collisions.robot_obstacle += 1,
            }
            self.events.push(CollisionEvent {
                tick,
                time_s: time_at(contact.at),
                robot: contact.robot,
                with: contact.other,
            });
        }
        let new_collisions = self.contacts.contacts.len() as u64;
        self.collisions.total = self.collisions.robot_robot + self.collisions.robot_obstacle;
        self.overlap_ticks.robot_robot += self.contacts.robot_robot_overlaps;
        self.overlap_ticks.robot_obstacle += self.contacts.robot_obstacle_overlaps;
        let closer = self
            .contacts
            .closest
            .filter(|c| self.min_separation.is_none_or(|m| c.gap < m.gap));
        if let Some(closest) = closer {
            self.min_separation = Some(Separation {
                gap: closest.gap,
                robots: closest.robots,
                time_s: time_at(closest.at),
            });
        }

        // Per robot.
        let step_time = span * f64::from(self.dt);
        let mut live = 0;
        let mut live_arrived = 0;
        for id in 0..count {
            self.ever_lost[id] |= is_lost(id);
            let body = &robots[id];
            if !robot_valid[id] {
                self.arrived_now[id] = false;
                if !is_lost(id) {
                    live += 1;
                }
                continue;
            }
            let speed = body.velocity.length();
            self.max_speed = self.max_speed.max(speed);
            if let Some(previous) = self.previous.as_ref().filter(|p| p.robot_valid[id]) {
                let before = &previous.robots[id];
                self.path_length[id] += f64::from(before.position.distance(body.position));
                // The world stops a robot it declares lost: that change is not the robot's.
                if !is_lost(id) && !previous.lost[id] && step_time > 0.0 {
                    let accel = f64::from(before.velocity.distance(body.velocity)) / step_time;
                    self.max_accel = self.max_accel.max(accel as f32);
                }
            }

            // The world's rule, so that the report and the run's end agree on when.
            let tolerance = self.goal_tolerance[id];
            let distance_sq = body.position.distance_squared(self.goals[id]);
            let arrived = self.specs[id].has_arrived(*body);
            self.arrived_now[id] = arrived;
            if arrived && self.arrival_tick[id].is_none() {
                self.arrival_tick[id] = Some(tick);
            }
            let exit_radius = tolerance * (1.0 + EXIT_MARGIN_SHARE) + EXIT_MARGIN_MIN;
            self.region[id] = match self.region[id] {
                _ if distance_sq <= tolerance * tolerance => GoalRegion::Inside,
                GoalRegion::Inside if distance_sq > exit_radius * exit_radius => {
                    self.goal_exits[id] += 1;
                    GoalRegion::Left
                }
                region => region,
            };
            if !is_lost(id) {
                live += 1;
                live_arrived += usize::from(arrived);
            }
            self.track_deadlock(
                id,
                tick,
                speed < self.stuck_speed[id] && distance_sq > tolerance * tolerance && !is_lost(id),
            );
            // CrowdNav's discomfort: time within a comfort distance of any mover (a person).
            let radius = self.specs[id].params.radius;
            let mut too_close = false;
            for ((mover, &mover_radius), &ok) in movers.iter().zip(&self.mover_radius).zip(&mover_valid) {
                if !ok {
                    continue;
                }
                let gap = body.position.distance(mover.position) - radius - mover_radius;
                self.closest_mover = Some(self.closest_mover.map_or(gap, |closest| closest.min(gap)));
                too_close |= gap < COMFORT_DISTANCE;
            }
            if too_close {
                self.discomfort_s += step_time;
            }
        }
        let all_arrived = live > 0 && live_arrived == live;
        if all_arrived && self.all_arrived_tick.is_none() {
            self.all_arrived_tick = Some(tick);
        }

        let previous = self.previous.get_or_insert_with(|| Previous {
            tick,
            robots: Vec::new(),
            robot_valid: Vec::new(),
            lost: Vec::new(),
            movers: Vec::new(),
            mover_valid: Vec::new(),
        });
        previous.tick = tick;
        previous.robots.clear();
        previous.robots.extend_from_slice(robots);
        previous.robot_valid = robot_valid;
        previous.lost.clear();
        previous.lost.extend((0..count).map(is_lost));
        previous.movers.clear();
        previous.movers.extend_from_slice(movers);
        previous.mover_valid = mover_valid;

        Ok(Observed {
            new_collisions,
            all_arrived,
        })
    }

    /// The scenario's name.
    pub fn scenario_name(&self) -> &str {
        &self.scenario_name
    }

    /// The contact tolerance in use (m).
    pub fn tolerance(&self) -> f32 {
        self.tolerance
    }

    /// The scenario's time step (s).
    pub fn dt(&self) -> f32 {
        self.dt
    }

    /// Robots in the scenario.
    pub fn robot_count(&self) -> usize {
        self.goals.len()
    }

    /// The last tick tallied, `None` before the first.
    pub fn last_tick(&self) -> Option<u64> {
        self.previous.as_ref().map(|p| p.tick)
    }

    /// Steps taken: the last tick tallied (tick 0 is the initial state).
    pub fn steps(&self) -> u64 {
        self.last_tick().unwrap_or(0)
    }

    /// Simulated time of the last tick (s).
    pub fn sim_time_s(&self) -> f32 {
        tick_time(self.steps(), self.dt)
    }

    /// Collision events so far.
    pub fn collisions(&self) -> Collisions {
        self.collisions
    }

    /// Pairs overlapping at a tick, summed over the ticks.
    pub fn overlap_ticks(&self) -> OverlapTicks {
        self.overlap_ticks
    }

    /// Every collision event, in order.
    pub fn events(&self) -> &[CollisionEvent] {
        &self.events
    }

    /// The smallest surface distance of two robots seen, continuous within ticks (exact for
    /// linear motion); `None` with fewer than two robots.
    pub fn min_separation(&self) -> Option<Separation> {
        self.min_separation
    }

    /// Each robot's first tick within its goal tolerance and slower than its arrival speed.
    pub fn arrival_ticks(&self) -> &[Option<u64>] {
        &self.arrival_tick
    }

    /// Robots that have arrived at some tick.
    pub fn arrived_count(&self) -> usize {
        self.arrival_tick.iter().filter(|t| t.is_some()).count()
    }

    /// Whether each robot had arrived at the last tick tallied.
    pub fn at_goal(&self) -> &[bool] {
        &self.arrived_now
    }

    /// Robots arrived at the last tick tallied.
    pub fn at_goal_count(&self) -> usize {
        self.arrived_now.iter().filter(|a| **a).count()
    }

    /// The first tick at which every live robot had arrived at once.
    pub fn all_arrived_tick(&self) -> Option<u64> {
        self.all_arrived_tick
    }

    /// How many times each robot left its goal region after reaching it.
    pub fn goal_exits(&self) -> &[u32] {
        &self.goal_exits
    }

    /// Whether robot `id` is oscillating at its goal (see [`OSCILLATION_EXITS`]).
    pub fn is_oscillating(&self, id: usize) -> bool {
        self.goal_exits.get(id).is_some_and(|&exits| exits >= OSCILLATION_EXITS)
    }

    /// Robots oscillating at their goals.
    pub fn oscillating_count(&self) -> usize {
        self.goal_exits.iter().filter(|&&e| e >= OSCILLATION_EXITS).count()
    }

    /// Distance each robot travelled (m), summed over the ticks.
    pub fn path_lengths(&self) -> &[f64] {
        &self.path_length
    }

    /// Whether each robot was ever flagged lost.
    pub fn ever_lost(&self) -> &[bool] {
        &self.ever_lost
    }

    /// Robots ever flagged lost.
    pub fn lost_count(&self) -> usize {
        self.ever_lost.iter().filter(|l| **l).count()
    }

    /// The highest robot speed seen at a tick (m/s).
    pub fn max_speed(&self) -> f32 {
        self.max_speed
    }

    /// The highest change of velocity between ticks over the time between them (m/s²);
    /// robots lost at either tick are left out (the world stops them at once).
    pub fn max_accel(&self) -> f32 {
        self.max_accel
    }

    /// Robot and mover states left out because their position or velocity was not finite.
    pub fn invalid_states(&self) -> u64 {
        self.invalid_states
    }
}

/// The time of tick `tick` (s): `tick * dt` rounded once to f32, so that tick 3 at dt = 0.1
/// is 0.3 and not 0.30000000447.
pub fn tick_time(tick: u64, dt: f32) -> f32 {
    (tick as f64 * f64::from(dt)) as f32
}
