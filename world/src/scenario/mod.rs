//! Scenarios: who starts where, wants to go where, with which limits, among which obstacles.
//! Read from TOML (the format is in docs/scenarios.md); every error names the file, the line
//! and the key. The built-in scenarios live in `world/scenarios/`.

mod builtin;
mod reader;

use std::fmt;
use std::ops::Range;
use std::path::Path;

use glam::Vec2;
use serde::{Deserialize, Serialize};
use toml::de::DeTable;

pub use builtin::{BUILTIN, BUILTIN_MAPS, builtin, builtin_names};
use reader::{Bound, Complaint, Table};

use crate::geometry;
use crate::lidar::{Lidar, OdometryNoise};
use crate::map::{self, MapError};

/// Which rules decide the corner cases where RVO2 2.0.3 lets robots touch.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OrcaVariant {
    /// RVO2's rules exactly, for comparison with RVO2 (except that no input gives NaN).
    Rvo2,
    /// RVO2's rules with two corrections (the default):
    /// - robots that touch within rounding (overlap under 1e-4 of the combined radius) are
    ///   not yet colliding: RVO2's recovery branch would let them cut through each other
    ///   during the step, by centimetres when dt is large;
    /// - a convex corner seen obliquely keeps its foreign leg as a line: RVO2 leaves it to the
    ///   neighbouring edge, which sees the same corner and leaves it back, so a robot grazing
    ///   the corner drives into it.
    #[default]
    Corrected,
}

/// How a robot heads for its goal when it gets near.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GoalApproach {
    /// Slow down in time for the acceleration limit to stop the robot at its goal (the
    /// default); with an infinite `max_accel` this is [`GoalApproach::Rvo2`].
    #[default]
    Brake,
    /// RVO2's: full speed until one step from the goal. With a finite `max_accel` the robot
    /// overshoots and swings back, by more the faster it goes.
    Rvo2,
}

/// Per-robot parameters: RVO2's, plus the physical limits and the arrival test.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotParams {
    /// Radius of the robot's disc (m).
    pub radius: f32,
    /// Speed limit (m/s).
    pub max_speed: f32,
    /// Speed it wants to go toward its goal (m/s); defaults to `max_speed`.
    pub pref_speed: f32,
    /// Acceleration limit (m/s²); infinity changes velocity instantly, as RVO2 does.
    pub max_accel: f32,
    /// Robots closer than this are neighbours (m).
    pub neighbor_dist: f32,
    /// At most this many neighbours, the nearest.
    pub max_neighbors: usize,
    /// Collision-avoidance horizon for robots (s).
    pub time_horizon: f32,
    /// Collision-avoidance horizon for static obstacles (s).
    pub time_horizon_obst: f32,
    /// Within this distance of its goal a robot has arrived (m).
    pub goal_tolerance: f32,
    /// ... and slower than this (m/s).
    pub arrival_speed: f32,
    /// How it slows down for its goal.
    pub approach: GoalApproach,
}

impl RobotParams {
    /// The defaults when a scenario gives none: RVO2's example agent, instant acceleration.
    pub const DEFAULT: RobotParams = RobotParams {
        radius: 1.5,
        max_speed: 2.0,
        pref_speed: 2.0,
        max_accel: f32::INFINITY,
        neighbor_dist: 15.0,
        max_neighbors: 10,
        time_horizon: 10.0,
        time_horizon_obst: 10.0,
        goal_tolerance: 1.5,
        arrival_speed: 0.1,
        approach: GoalApproach::Brake,
    };

    /// How far the robot travels braking at its limit from `speed` to rest (m); 0 with an
    /// infinite acceleration limit.
    pub fn braking_distance(&self, speed: f32) -> f32 {
        if self.max_accel.is_finite() {
            speed * speed / (2.0 * self.max_accel)
        } else {
            0.0
        }
    }

    /// The distance within which obstacle edges are considered (RVO2's rule).
    pub fn obstacle_range(&self) -> f32 {
        self.time_horizon_obst * self.max_speed + self.radius
    }
}

/// One robot of the scenario.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotSpec {
    /// Where it starts (m).
    pub start: Vec2,
    /// Where it wants to go (m).
    pub goal: Vec2,
    /// Its parameters.
    pub params: RobotParams,
}

impl RobotSpec {
    /// Whether a robot in `body` has arrived: within its goal tolerance, and no faster than its
    /// arrival speed. The one rule the world, the runner and the observer all use.
    pub fn has_arrived(&self, body: crate::physics::Body) -> bool {
        body.position.distance_squared(self.goal) <= self.params.goal_tolerance.powi(2)
            && body.velocity.length() <= self.params.arrival_speed
    }
}

/// A static obstacle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Obstacle {
    /// A counter-clockwise polygon, or a wall of two vertices.
    Polygon(Vec<Vec2>),
    /// A disc; ORCA sees it as the regular polygon of `sides` that circumscribes it.
    Disc {
        /// Centre (m).
        center: Vec2,
        /// Radius (m).
        radius: f32,
        /// Sides of the polygon ORCA avoids.
        sides: u32,
    },
}

impl Obstacle {
    /// The polygon ORCA avoids: the polygon itself, or the one circumscribing the disc.
    pub fn polygon(&self) -> Vec<Vec2> {
        match self {
            Obstacle::Polygon(vertices) => vertices.clone(),
            Obstacle::Disc { center, radius, sides } => geometry::circumscribed_polygon(*center, *radius, *sides),
        }
    }

    /// Distance from `point` to the obstacle's surface, negative inside.
    pub fn signed_distance(&self, point: Vec2) -> f32 {
        match self {
            Obstacle::Polygon(vertices) => geometry::polygon_signed_distance(vertices, point),
            Obstacle::Disc { center, radius, .. } => point.distance(*center) - radius,
        }
    }
}

/// The shape of a moving obstacle, relative to its centre.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum MoverShape {
    /// A disc of this radius.
    Disc(f32),
    /// A counter-clockwise polygon around the centre.
    Polygon(Vec<Vec2>),
}

impl MoverShape {
    /// The radius of the smallest disc around the centre that holds the shape: what ORCA avoids.
    pub fn bounding_radius(&self) -> f32 {
        match self {
            MoverShape::Disc(radius) => *radius,
            MoverShape::Polygon(vertices) => vertices.iter().map(|v| v.length()).fold(0.0, f32::max),
        }
    }
}

/// How a mover follows its waypoints.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Motion {
    /// After the last waypoint, on to the first again.
    Loop,
    /// After the last waypoint, back the way it came.
    BackAndForth,
    /// A walking person: from its first waypoint, between random free places, each by a
    /// shortest path around the static obstacles (random waypoints, drawn from `walk_seed`
    /// when the scenario is read). Resolved, the waypoints are that route, long enough for
    /// the whole run (or of at most 1000 legs, or as far as it found places to go), walked
    /// back at its end as `BackAndForth`.
    Walk,
}

/// A moving obstacle: it does not avoid anyone.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Mover {
    /// Its shape around its centre.
    pub shape: MoverShape,
    /// The centre's path; it starts at the first.
    pub waypoints: Vec<Vec2>,
    /// Speed along the path (m/s).
    pub speed: f32,
    /// What happens at the end of the path.
    pub motion: Motion,
}

/// What the robots' sensors get wrong.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sensing {
    /// Standard deviation of a robot's own position estimate (m).
    pub position_sigma: f32,
    /// Standard deviation of a robot's own velocity estimate (m/s).
    pub velocity_sigma: f32,
    /// How far a robot senses moving obstacles (m).
    pub range: f32,
    /// Probability that a reading is missing in a tick.
    pub dropout: f32,
    /// The LIDAR each robot carries when it localises itself (`--sensing lidar`).
    pub lidar: Lidar,
    /// Its odometry's error then.
    pub odometry: OdometryNoise,
}

impl Default for Sensing {
    fn default() -> Self {
        Self {
            position_sigma: 0.05,
            velocity_sigma: 0.05,
            range: 15.0,
            dropout: 0.0,
            lidar: Lidar::default(),
            odometry: OdometryNoise::default(),
        }
    }
}

/// The simulated radio between robots.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Medium {
    /// Broadcasts reach this far (m); infinity = everywhere.
    pub range: f32,
    /// Probability that a broadcast is not received.
    pub loss: f32,
    /// Ticks a broadcast takes to arrive.
    pub delay_ticks: u32,
}

impl Default for Medium {
    fn default() -> Self {
        Self {
            range: f32::INFINITY,
            loss: 0.0,
            delay_ticks: 0,
        }
    }
}

/// Which robots a robot considers as neighbours.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Horizon {
    /// RVO2's: the `max_neighbors` nearest within `neighbor_dist`.
    #[default]
    Fixed,
    /// Every robot that could reach it within the time horizon plus both robots' braking
    /// (see [`Scenario::neighbor_limits`]), as far as the medium carries.
    Physical,
}

/// What ORCA takes into account beyond RVO2 and the paper: the robot's acceleration limit,
/// what it does not know, and which neighbours physics says can matter. All off by default,
/// and never allowed with `orca = "rvo2"`, so that RVO2 agreement stays exact.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Avoidance {
    /// The chosen velocity must be reachable within one step (|v - v_now| <= max_accel dt).
    pub acceleration: bool,
    /// Each disc grows by what the robot does not know of positions: its estimator's standard
    /// deviation times `margin_sigmas`, and what a neighbour can do during the medium's delay.
    /// Zero with ideal sensing and no delay.
    pub uncertainty: bool,
    /// Standard deviations the uncertainty margin covers.
    pub margin_sigmas: f32,
    /// A distance kept between the discs of two robots, and between a robot and an
    /// obstacle, beyond the uncertainty margin (m): room for what the 3-D fallback gives up
    /// when the half-planes have no common point (dense symmetric crossings).
    pub clearance: f32,
    /// More clearance, in steps of travel: each robot of a pair adds half of
    /// `clearance_steps * dt * |v|` at its own speed. The 3-D fallback gives up more the
    /// faster robots go; one step's travel is what a robot covers before it can correct.
    pub clearance_steps: f32,
    /// Which neighbours are considered.
    pub horizon: Horizon,
    /// The robot's share of the avoidance of a moving obstacle: 1 (the default), since a
    /// mover does not avoid; 0.5 treats it as a reciprocal agent, which is a hypothesis about
    /// the paper's ORCA, kept to test it.
    pub mover_share: f32,
}

impl Default for Avoidance {
    fn default() -> Self {
        Self {
            acceleration: false,
            uncertainty: false,
            margin_sigmas: Self::DEFAULT_MARGIN_SIGMAS,
            clearance: 0.0,
            clearance_steps: 0.0,
            horizon: Horizon::Fixed,
            mover_share: 1.0,
        }
    }
}

impl Avoidance {
    /// The margin's standard deviations when none is given: 3, so that a pair's margin
    /// covers both robots' position errors but in about 1 in 400 ticks.
    pub const DEFAULT_MARGIN_SIGMAS: f32 = 3.0;

    /// The clearance of the robust presets (m).
    pub const ROBUST_CLEARANCE: f32 = 0.3;

    /// The speed-scaled clearance of the robust presets (steps of travel).
    pub const ROBUST_CLEARANCE_STEPS: f32 = 1.0;

    /// Every robust part on (the `orca-robust` preset).
    pub fn robust() -> Self {
        Self {
            acceleration: true,
            uncertainty: true,
            margin_sigmas: Self::DEFAULT_MARGIN_SIGMAS,
            clearance: Self::ROBUST_CLEARANCE,
            clearance_steps: Self::ROBUST_CLEARANCE_STEPS,
            horizon: Horizon::Physical,
            mover_share: 1.0,
        }
    }

    /// Whether any part is on.
    pub fn any(&self) -> bool {
        self.acceleration
            || self.uncertainty
            || self.clearance > 0.0
            || self.clearance_steps > 0.0
            || self.horizon == Horizon::Physical
            || self.mover_share != 1.0
    }
}

/// Where a scenario's walls came from when it names a map (`map = "maze.yaml"`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapInfo {
    /// The map's YAML, as the scenario names it.
    pub file: String,
    /// Its cell size (m): the planner's grid follows it.
    pub resolution: f32,
    /// Its lower-left corner (m).
    pub lower: Vec2,
    /// Its upper-right corner (m).
    pub upper: Vec2,
    /// The obstacles from `first_obstacle` on are its walls.
    pub first_obstacle: usize,
}

/// How a robot picks the point it heads for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Route {
    /// Straight at the goal, as the paper's robots (the default without a map).
    #[default]
    Straight,
    /// Along a shortest path around the static obstacles, planned by the robot itself on a
    /// grid of them (the default with a map): see `world::planning`.
    Planned,
}

/// What a robot does once it finds itself stuck.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Unstick {
    /// Nothing (the paper's robots).
    #[default]
    Nothing,
    /// Keep right: turn the preferred velocity to the right for a while, every stuck robot
    /// the same way, so that symmetric pairs and queues part as traffic does.
    RightHand,
}

/// The planner and the deadlock rules (`[planner]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Planner {
    /// Straight at the goal or along a planned path.
    pub route: Route,
    /// The grid's cell (m); `None`: the map's, else half the smallest robot radius.
    pub resolution: Option<f32>,
    /// Room kept from walls beyond a robot's radius where the path has it (m).
    pub clearance: f32,
    /// A robot is stuck while slower than this fraction of its preferred speed, away from its
    /// goal ...
    pub stuck_speed: f32,
    /// ... for this long (s): the observer counts a deadlock, and the robot replans (with
    /// the robots about it as obstacles) and unsticks.
    pub stuck_after: f32,
    /// What a stuck robot does.
    pub unstick: Unstick,
}

impl Default for Planner {
    fn default() -> Self {
        Self {
            route: Route::Straight,
            resolution: None,
            clearance: 0.5,
            stuck_speed: 0.1,
            stuck_after: 2.0,
            unstick: Unstick::Nothing,
        }
    }
}

/// How ORCA-FL sets a robot's share of the avoidance (FLC1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Shares {
    /// The paper's: FLC1 on the robot's own view of its neighbour. The two shares of a pair
    /// need not add up to one.
    #[default]
    Paper,
    /// s_AB = 1/2 + (f(A, B) - f(B, A)) / 2 from the pair's broadcast states, so that each
    /// robot takes the complement of the other's share without asking it.
    Reciprocal,
    /// FLC1 off: ORCA's reciprocal half.
    Half,
}

/// How ORCA-FL predicts a neighbour's velocity (FLC2).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Prediction {
    /// The paper's: FLC2's factor times the neighbour's velocity (up to 2x, past any limit).
    #[default]
    Paper,
    /// The velocity moved toward FLC2's by at most what the neighbour's acceleration limit
    /// allows within one step plus the medium's delay, within its speed limit; the deciding
    /// robot predicts itself alike, so that both robots of a pair use the same two velocities.
    Reachable,
    /// FLC2 off: the velocity as known.
    Off,
}

/// How physical values outside a controller's universe are fed to it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scaling {
    /// As they come: past the edge of a universe no rule fires and the controller falls back
    /// to ORCA's values (the paper's reading, kept for comparison).
    #[default]
    Paper,
    /// Clamped into each input's universe, so that a saturated input fires its edge terms.
    Clamped,
}

/// What the speed and acceleration inputs are relative to.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Inputs {
    /// The robot's own limits: the controllers answer alike at every vmax.
    #[default]
    Relative,
    /// Fixed physical references (`absolute_speed`, `absolute_accel`), so that a speed
    /// threshold can appear.
    Absolute,
}

/// Which neighbours ORCA-FL's controllers shape.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FuzzyNeighbors {
    /// Only the nearest, as in the paper (the others keep ORCA's 1/2 and their velocity).
    #[default]
    Nearest,
    /// Every neighbour.
    All,
}

/// ORCA-FL's settings: which controllers, and how physical values map into their universes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fuzzy {
    /// FLC1 (responsibility) as a .fis path; `None` = the built-in `agent/fis/flc1.fis`.
    pub flc1: Option<String>,
    /// FLC2 (prediction) as a .fis path; `None` = the built-in `agent/fis/flc2.fis`.
    pub flc2: Option<String>,
    /// The distance input at the sensor range (distance is a share of the range).
    pub distance_at_range: f32,
    /// The speed input at the robot's speed limit.
    pub speed_at_limit: f32,
    /// The acceleration input at the robot's acceleration limit (or at `max_speed / dt` when
    /// the limit is infinite).
    pub accel_at_limit: f32,
    /// The density input per neighbour sensed.
    pub density_per_neighbor: f32,
    /// Which neighbours the controllers shape.
    pub neighbors: FuzzyNeighbors,
    /// How the robot's share is set.
    pub shares: Shares,
    /// How the neighbour's velocity is predicted.
    pub prediction: Prediction,
    /// What happens to inputs outside a universe.
    pub scaling: Scaling,
    /// What speeds and accelerations are relative to.
    pub inputs: Inputs,
    /// With absolute inputs: the speed (m/s) that maps to `speed_at_limit`.
    pub absolute_speed: f32,
    /// With absolute inputs: the acceleration (m/s²) that maps to `accel_at_limit`.
    pub absolute_accel: f32,
    /// Whether the controllers shape the moving obstacles too (their share stays whole
    /// otherwise: a mover does not avoid).
    pub movers: bool,
}

impl Fuzzy {
    /// The `orca-fl-robust` preset over these settings: reciprocal shares, reachable
    /// predictions, clamped inputs with |a| = a_max on the peak of the Dcc and Acc terms,
    /// and every neighbour shaped (a pair's shares only add up to one when both shape it).
    pub fn robust(&self) -> Self {
        Self {
            shares: Shares::Reciprocal,
            prediction: Prediction::Reachable,
            scaling: Scaling::Clamped,
            accel_at_limit: 250.0,
            neighbors: FuzzyNeighbors::All,
            ..self.clone()
        }
    }

    /// Whether any setting differs from the paper's reading.
    pub fn departs_from_paper(&self) -> bool {
        self.shares != Shares::Paper
            || self.prediction != Prediction::Paper
            || self.scaling != Scaling::Paper
            || self.inputs != Inputs::Relative
            || self.movers
    }
}

impl Default for Fuzzy {
    fn default() -> Self {
        // The universes of the paper's controllers: distance [0 100], velocity [0 200],
        // acceleration [-500 500], density counted in neighbours.
        Self {
            flc1: None,
            flc2: None,
            distance_at_range: 100.0,
            speed_at_limit: 200.0,
            accel_at_limit: 500.0,
            density_per_neighbor: 1.0,
            neighbors: FuzzyNeighbors::Nearest,
            shares: Shares::Paper,
            prediction: Prediction::Paper,
            scaling: Scaling::Paper,
            inputs: Inputs::Relative,
            // The paper's fastest runs, and its acceleration limit.
            absolute_speed: 30.0,
            absolute_accel: 20.0,
            movers: false,
        }
    }
}

/// A whole scenario, checked.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    /// Its name.
    pub name: String,
    /// One line on what it is.
    pub description: String,
    /// Time step (s).
    pub dt: f32,
    /// The run stops after this many steps at the latest.
    pub max_steps: u64,
    /// Seed of every random choice of the run (sensing noise, radio loss).
    pub seed: u64,
    /// Which ORCA rules the robots use.
    pub orca: OrcaVariant,
    /// The robots.
    pub robots: Vec<RobotSpec>,
    /// Static obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Moving obstacles.
    pub movers: Vec<Mover>,
    /// Sensor noise.
    pub sensing: Sensing,
    /// The radio.
    pub medium: Medium,
    /// ORCA-FL's settings.
    pub fuzzy: Fuzzy,
    /// What ORCA takes into account beyond RVO2.
    pub avoidance: Avoidance,
    /// The map the walls came from, if the scenario names one.
    pub map: Option<MapInfo>,
    /// How robots find their way, and what they do when stuck.
    pub planner: Planner,
}

/// Which controller the robots run: the two of the paper, and each with the robust parts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Algorithm {
    /// ORCA, each robot taking half of the avoidance, with the scenario's `[avoidance]`.
    Orca,
    /// ORCA-FL as the paper reads: fuzzy responsibility (FLC1) and prediction (FLC2), with
    /// the scenario's `[fuzzy]` and `[avoidance]`.
    OrcaFl,
    /// ORCA that respects the robot's limits: `[avoidance]` all on (the default).
    #[default]
    OrcaRobust,
    /// ORCA-FL that keeps reciprocity, over robust ORCA: `[avoidance]` all on and
    /// [`Fuzzy::robust`].
    OrcaFlRobust,
    /// The velocity obstacle (a baseline: see `agent::baselines`), with the scenario's
    /// `[avoidance]` margins.
    Vo,
    /// The reciprocal velocity obstacle (a baseline).
    Rvo,
    /// The hybrid reciprocal velocity obstacle (a baseline).
    Hrvo,
    /// The dynamic window approach (a baseline).
    Dwa,
}

impl Algorithm {
    /// Every algorithm, in the order tables list them.
    pub const ALL: [Algorithm; 8] = [
        Algorithm::Orca,
        Algorithm::OrcaFl,
        Algorithm::OrcaRobust,
        Algorithm::OrcaFlRobust,
        Algorithm::Vo,
        Algorithm::Rvo,
        Algorithm::Hrvo,
        Algorithm::Dwa,
    ];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Algorithm::Orca => "orca",
            Algorithm::OrcaFl => "orca-fl",
            Algorithm::OrcaRobust => "orca-robust",
            Algorithm::OrcaFlRobust => "orca-fl-robust",
            Algorithm::Vo => "vo",
            Algorithm::Rvo => "rvo",
            Algorithm::Hrvo => "hrvo",
            Algorithm::Dwa => "dwa",
        }
    }

    /// The algorithm of that name.
    pub fn from_name(name: &str) -> Option<Algorithm> {
        Self::ALL.into_iter().find(|algorithm| algorithm.name() == name)
    }

    /// Whether the robots run the fuzzy controllers.
    pub fn uses_fuzzy(self) -> bool {
        matches!(self, Algorithm::OrcaFl | Algorithm::OrcaFlRobust)
    }

    /// Whether the preset turns the robust parts on.
    pub fn is_robust(self) -> bool {
        matches!(self, Algorithm::OrcaRobust | Algorithm::OrcaFlRobust)
    }

    /// The scenario as this algorithm runs it: the robust presets turn their parts on over
    /// the scenario's settings; `orca` and `orca-fl` leave them as written (ablations set
    /// single knobs in the file). A robust preset on an `orca = "rvo2"` scenario is an error.
    pub fn configure(self, mut scenario: Scenario) -> Result<Scenario, PresetError> {
        if !self.is_robust() {
            return Ok(scenario);
        }
        if scenario.orca == OrcaVariant::Rvo2 {
            return Err(PresetError::Rvo2Scenario {
                algorithm: self,
                scenario: scenario.name,
            });
        }
        // The scenario's own margin and clearances stay, where it sets them (ablations).
        let written = scenario.avoidance;
        let robust = Avoidance::robust();
        let given = |value: f32, default: f32| if value > 0.0 { value } else { default };
        scenario.avoidance = Avoidance {
            margin_sigmas: written.margin_sigmas,
            mover_share: written.mover_share,
            clearance: given(written.clearance, robust.clearance),
            clearance_steps: given(written.clearance_steps, robust.clearance_steps),
            ..robust
        };
        if self == Algorithm::OrcaFlRobust {
            scenario.fuzzy = scenario.fuzzy.robust();
        }
        Ok(scenario)
    }
}

impl fmt::Display for Algorithm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why an algorithm cannot run a scenario.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PresetError {
    /// A robust preset was asked of a scenario that must decide exactly as RVO2.
    Rvo2Scenario {
        /// The preset.
        algorithm: Algorithm,
        /// The scenario's name.
        scenario: String,
    },
}

impl fmt::Display for PresetError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PresetError::Rvo2Scenario { algorithm, scenario } => write!(
                f,
                "--algorithm {algorithm}: `{scenario}` sets orca = \"rvo2\" (RVO2's rules exactly), which the robust parts would change; use orca or orca-fl"
            ),
        }
    }
}

impl std::error::Error for PresetError {}

/// Why a scenario could not be loaded.
#[derive(Debug)]
pub enum LoadError {
    /// The file could not be read.
    Io {
        /// The path given.
        path: String,
        /// What the OS said.
        source: std::io::Error,
    },
    /// No built-in scenario has that name, and it is no file either.
    Unknown(String),
    /// The text is not a valid scenario.
    Invalid(ScenarioError),
}

impl fmt::Display for LoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LoadError::Io { path, source } => write!(f, "cannot read {path}: {source}"),
            LoadError::Unknown(name) => write!(
                f,
                "no scenario named `{name}` (built-in: {}), and no such file",
                builtin_names().collect::<Vec<_>>().join(", ")
            ),
            LoadError::Invalid(error) => error.fmt(f),
        }
    }
}

impl std::error::Error for LoadError {}

/// What is wrong with a scenario text, and where.
#[derive(Clone, Debug, PartialEq)]
pub struct ScenarioError {
    /// The file (or built-in name).
    pub file: String,
    /// 1-based line.
    pub line: usize,
    /// The key, such as `agents[3].radius`; empty for syntax errors.
    pub key: String,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.key.is_empty() {
            write!(f, "{}:{}: {}", self.file, self.line, self.message)
        } else {
            write!(f, "{}:{}: `{}`: {}", self.file, self.line, self.key, self.message)
        }
    }
}

impl std::error::Error for ScenarioError {}

fn line_of(source: &str, offset: usize) -> usize {
    source.as_bytes()[..offset.min(source.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

impl Scenario {
    /// A built-in scenario by name, or else a TOML file by path.
    pub fn load(name_or_path: &str) -> Result<Scenario, LoadError> {
        if let Some(text) = builtin(name_or_path) {
            return Scenario::read(text, name_or_path, Maps::Builtin).map_err(LoadError::Invalid);
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            return Err(LoadError::Unknown(name_or_path.to_string()));
        }
        let text = std::fs::read_to_string(path).map_err(|source| LoadError::Io {
            path: name_or_path.to_string(),
            source,
        })?;
        Scenario::from_toml(&text, name_or_path).map_err(LoadError::Invalid)
    }

    /// Parses and checks a scenario; `file` names it in errors, and a map it names is found
    /// relative to `file`'s directory.
    pub fn from_toml(text: &str, file: &str) -> Result<Scenario, ScenarioError> {
        let directory = Path::new(file).parent().unwrap_or(Path::new(""));
        Scenario::read(text, file, Maps::Directory(directory))
    }

    fn read(text: &str, file: &str, maps: Maps<'_>) -> Result<Scenario, ScenarioError> {
        let document = DeTable::parse(text).map_err(|error| ScenarioError {
            file: file.to_string(),
            line: error.span().map_or(1, |span| line_of(text, span.start)),
            key: String::new(),
            message: error.message().trim().to_string(),
        })?;
        read_scenario(Table::root(&document), maps).map_err(|complaint| ScenarioError {
            file: file.to_string(),
            line: line_of(text, complaint.span.start),
            key: complaint.key,
            message: complaint.message,
        })
    }

    /// Sets every robot's speed limit and preferred speed to `vmax` (the paper's experiments
    /// are run at several).
    pub fn with_vmax(mut self, vmax: f32) -> Scenario {
        for robot in &mut self.robots {
            robot.params.max_speed = vmax;
            robot.params.pref_speed = vmax;
        }
        self
    }

    /// How far and how many neighbours robot `index` considers: its `neighbor_dist` and
    /// `max_neighbors`, or with the physical horizon every robot within
    /// 2 r + 2 v tau + 2 v²/(2 a), at the scenario's largest radius, speed, time horizon and
    /// braking distance: nothing farther can come into contact within the time horizon, even
    /// if both only start braking at its end. The same for every robot, so that when one robot
    /// of a pair considers the other, the other considers it too. Bounded by the medium's
    /// range, the farthest a robot can hear.
    pub fn neighbor_limits(&self, index: usize) -> (f32, usize) {
        let params = &self.robots[index].params;
        match self.physical_reach() {
            None => (params.neighbor_dist, params.max_neighbors),
            Some(reach) => (reach, self.robots.len().saturating_sub(1)),
        }
    }

    /// [`Scenario::neighbor_limits`] of every robot, in order, the physical reach computed
    /// once (it takes a pass over all robots).
    pub fn all_neighbor_limits(&self) -> Vec<(f32, usize)> {
        let physical = self.physical_reach();
        let others = self.robots.len().saturating_sub(1);
        self.robots
            .iter()
            .map(|robot| {
                physical.map_or((robot.params.neighbor_dist, robot.params.max_neighbors), |reach| {
                    (reach, others)
                })
            })
            .collect()
    }

    /// The physical horizon's reach, `None` with the fixed horizon.
    fn physical_reach(&self) -> Option<f32> {
        if self.avoidance.horizon == Horizon::Fixed {
            return None;
        }
        let (widest, fastest, longest, braking) =
            self.robots
                .iter()
                .fold((0.0_f32, 0.0_f32, 0.0_f32, 0.0_f32), |(r, v, t, b), robot| {
                    let p = &robot.params;
                    (
                        r.max(p.radius),
                        v.max(p.max_speed),
                        t.max(p.time_horizon),
                        b.max(p.braking_distance(p.max_speed)),
                    )
                });
        Some((2.0 * (widest + fastest * longest + braking)).min(self.medium.range))
    }

    /// The farthest any robot looks for neighbours (m), and the largest `neighbor_dist` (the
    /// reach of the density the reciprocal controllers count): what a robot must hear of.
    pub fn widest_neighbor_reach(&self) -> f32 {
        let widest = self
            .all_neighbor_limits()
            .iter()
            .map(|&(range, _)| range)
            .fold(0.0, f32::max);
        let density = self
            .robots
            .iter()
            .map(|robot| robot.params.neighbor_dist)
            .fold(0.0, f32::max);
        widest + density
    }

    /// Sends robot `robot` to `goal` instead (`--goal`); an error says why not: no such
    /// robot, or a goal in a wall or off the map.
    pub fn set_goal(&mut self, robot: usize, goal: Vec2) -> Result<(), String> {
        let Some(spec) = self.robots.get(robot) else {
            return Err(format!("no robot {robot}: the scenario has {}", self.robots.len()));
        };
        if !goal.is_finite() {
            return Err(format!("({}, {}) is not a point", goal.x, goal.y));
        }
        let first = first_goal_obstacle(self.planner.route, &self.obstacles, self.map.as_ref());
        if let Some(message) = walled_in(
            first,
            goal,
            spec.params.radius,
            "has its goal",
            &self.obstacles,
            self.map.as_ref(),
        ) {
            return Err(format!("robot {robot}: {message}"));
        }
        self.robots[robot].goal = goal;
        Ok(())
    }

    /// The static obstacles as the polygons ORCA avoids.
    pub fn obstacle_polygons(&self) -> Vec<Vec<Vec2>> {
        self.obstacles.iter().map(Obstacle::polygon).collect()
    }
}

/// Robot parameters being read, and whether `pref_speed` was given anywhere so far (if not,
/// it follows `max_speed`).
#[derive(Clone, Copy)]
struct ParamsRead {
    params: RobotParams,
    pref_speed_given: bool,
}

/// Reads the robot parameter keys present in `table` over `base`.
fn read_params(table: &mut Table<'_>, base: ParamsRead) -> reader::Result<ParamsRead> {
    let ParamsRead {
        mut params,
        mut pref_speed_given,
    } = base;
    let float = |value: f64| value as f32;
    if let Some(v) = table.number("radius", Bound::Positive)? {
        params.radius = float(v);
    }
    if let Some(v) = table.number("max_speed", Bound::Positive)? {
        params.max_speed = float(v);
        if !pref_speed_given {
            params.pref_speed = float(v);
        }
    }
    if let Some(v) = table.number("pref_speed", Bound::NonNegative)? {
        params.pref_speed = float(v);
        pref_speed_given = true;
    }
    if let Some(v) = table.number_or_inf("max_accel", Bound::Positive)? {
        params.max_accel = float(v);
    }
    if let Some(v) = table.number("neighbor_dist", Bound::NonNegative)? {
        params.neighbor_dist = float(v);
    }
    if let Some(v) = table.integer("max_neighbors")? {
        params.max_neighbors = usize::try_from(v).unwrap_or(usize::MAX);
    }
    if let Some(v) = table.number("time_horizon", Bound::Positive)? {
        params.time_horizon = float(v);
    }
    if let Some(v) = table.number("time_horizon_obst", Bound::Positive)? {
        params.time_horizon_obst = float(v);
    }
    if let Some(v) = table.number("goal_tolerance", Bound::NonNegative)? {
        params.goal_tolerance = float(v);
    }
    if let Some(v) = table.number_or_inf("arrival_speed", Bound::NonNegative)? {
        params.arrival_speed = float(v);
    }
    if let Some(approach) = table.choice(
        "approach",
        &[("brake", GoalApproach::Brake), ("rvo2", GoalApproach::Rvo2)],
    )? {
        params.approach = approach;
    }
    Ok(ParamsRead {
        params,
        pref_speed_given,
    })
}

/// A robot and the place in the source that made it (for overlap complaints).
struct Placed {
    spec: RobotSpec,
    span: Range<usize>,
    key: String,
}

/// Where the maps a scenario names are found.
#[derive(Clone, Copy, Debug)]
enum Maps<'a> {
    /// Among the built-in maps (a built-in scenario's).
    Builtin,
    /// Relative to this directory (a scenario file's).
    Directory(&'a Path),
}

impl Maps<'_> {
    fn load(self, name: &str) -> Result<map::LoadedMap, MapError> {
        match self {
            Maps::Directory(directory) => map::load(&directory.join(name)),
            Maps::Builtin => {
                let file = |name: &str| {
                    BUILTIN_MAPS
                        .iter()
                        .find(|(file, _)| *file == name)
                        .map(|(_, bytes)| *bytes)
                };
                let not_found = || std::io::Error::from(std::io::ErrorKind::NotFound);
                let text = file(name)
                    .and_then(|bytes| std::str::from_utf8(bytes).ok())
                    .ok_or_else(|| MapError::Read {
                        path: name.to_string(),
                        source: not_found(),
                    })?;
                map::from_yaml(text, name, |image| {
                    file(image)
                        .map(<[u8]>::to_vec)
                        .ok_or_else(|| (image.to_string(), not_found()))
                })
            }
        }
    }
}

fn read_scenario(mut root: Table<'_>, maps: Maps<'_>) -> reader::Result<Scenario> {
    let name = root.string("name")?.map(|(name, _)| name);
    let name = root.required("name", name)?;
    let description = root.string("description")?.map_or(String::new(), |(d, _)| d);
    let dt = root.number("dt", Bound::Positive)?;
    let dt = root.required("dt", dt)? as f32;
    let max_steps = root.integer("max_steps")?;
    let max_steps = root.required("max_steps", max_steps)?;
    let seed = root.integer("seed")?.unwrap_or(0);
    let orca = root
        .choice(
            "orca",
            &[("rvo2", OrcaVariant::Rvo2), ("corrected", OrcaVariant::Corrected)],
        )?
        .unwrap_or_default();

    let builtin_defaults = ParamsRead {
        params: RobotParams::DEFAULT,
        pref_speed_given: false,
    };
    let defaults = match root.table("defaults")? {
        Some(mut table) => {
            let params = read_params(&mut table, builtin_defaults)?;
            table.finish()?;
            params
        }
        None => builtin_defaults,
    };

    let mut robots: Vec<Placed> = Vec::new();
    for mut table in root.tables("agents")? {
        if robots.len() >= MAX_ROBOTS {
            return Err(table.complaint(format!("more than {MAX_ROBOTS} robots: a run has at most {MAX_ROBOTS}")));
        }
        let start = table.point("start")?;
        let (start, span) = table.required("start", start)?;
        let goal = table.point("goal")?;
        let (goal, _) = table.required("goal", goal)?;
        let params = read_params(&mut table, defaults)?.params;
        let key = table.key_path("start");
        table.finish()?;
        robots.push(Placed {
            spec: RobotSpec { start, goal, params },
            span,
            key,
        });
    }
    for mut table in root.tables("circle")? {
        read_circle(&mut table, defaults, seed, &mut robots)?;
        table.finish()?;
    }
    for mut table in root.tables("grid")? {
        read_grid(&mut table, defaults, seed, &mut robots)?;
        table.finish()?;
    }
    for mut table in root.tables("random")? {
        read_random(&mut table, defaults, seed, &mut robots)?;
        table.finish()?;
    }

    let mut obstacles = Vec::new();
    for mut table in root.tables("obstacles")? {
        obstacles.push(read_obstacle(&mut table)?);
        table.finish()?;
    }
    let mut map = None;
    if let Some((name, span)) = root.string("map")? {
        let loaded = maps.load(&name).map_err(|error| Complaint {
            span,
            key: "map".into(),
            message: error.to_string(),
        })?;
        let (lower, upper) = loaded.grid.bounds();
        map = Some(MapInfo {
            file: name,
            resolution: loaded.grid.resolution,
            lower,
            upper,
            first_obstacle: obstacles.len(),
        });
        obstacles.extend(loaded.grid.rectangles().into_iter().map(Obstacle::Polygon));
    }
    let mut movers = Vec::new();
    let mut walkers = Vec::new();
    for mut table in root.tables("movers")? {
        movers.push(read_mover(&mut table, movers.len(), seed, &mut walkers)?);
        table.finish()?;
    }

    let mut sensing = Sensing::default();
    if let Some(mut table) = root.table("sensing")? {
        if let Some(v) = table.number("position_sigma", Bound::NonNegative)? {
            sensing.position_sigma = v as f32;
        }
        if let Some(v) = table.number("velocity_sigma", Bound::NonNegative)? {
            sensing.velocity_sigma = v as f32;
        }
        if let Some(v) = table.number_or_inf("range", Bound::Positive)? {
            sensing.range = v as f32;
        }
        if let Some(v) = table.number("dropout", Bound::Probability)? {
            sensing.dropout = v as f32;
        }
        if let Some(mut lidar) = table.table("lidar")? {
            if let Some(v) = lidar.integer("beams")? {
                sensing.lidar.beams = u32::try_from(v)
                    .ok()
                    .filter(|beams| (1..=MAX_BEAMS).contains(beams))
                    .ok_or_else(|| lidar.complaint_about("beams", format!("{v} is not 1 to {MAX_BEAMS}")))?;
            }
            if let Some(v) = lidar.number("range", Bound::Positive)? {
                sensing.lidar.range = v as f32;
            }
            if let Some(v) = lidar.number("range_sigma", Bound::NonNegative)? {
                sensing.lidar.range_sigma = v as f32;
            }
            if let Some(v) = lidar.number("dropout", Bound::Probability)? {
                sensing.lidar.dropout = v as f32;
            }
            lidar.finish()?;
        }
        if let Some(mut odometry) = table.table("odometry")? {
            if let Some(v) = odometry.number("scale_sigma", Bound::NonNegative)? {
                sensing.odometry.scale_sigma = v as f32;
            }
            if let Some(v) = odometry.number("step_sigma", Bound::NonNegative)? {
                sensing.odometry.step_sigma = v as f32;
            }
            if let Some(v) = odometry.number("bias_walk", Bound::NonNegative)? {
                sensing.odometry.bias_walk = v as f32;
            }
            odometry.finish()?;
        }
        table.finish()?;
    }
    let mut medium = Medium::default();
    if let Some(mut table) = root.table("medium")? {
        if let Some(v) = table.number_or_inf("range", Bound::Positive)? {
            medium.range = v as f32;
        }
        if let Some(v) = table.number("loss", Bound::Probability)? {
            medium.loss = v as f32;
        }
        if let Some(v) = table.integer("delay_ticks")? {
            medium.delay_ticks = u32::try_from(v)
                .ok()
                .filter(|&ticks| ticks <= MAX_DELAY_TICKS)
                .ok_or_else(|| table.complaint_about("delay_ticks", format!("{v} is more than {MAX_DELAY_TICKS}")))?;
        }
        table.finish()?;
    }
    let mut fuzzy = Fuzzy::default();
    if let Some(mut table) = root.table("fuzzy")? {
        fuzzy.flc1 = table.string("flc1")?.map(|(path, _)| path);
        fuzzy.flc2 = table.string("flc2")?.map(|(path, _)| path);
        if let Some(v) = table.number("distance_at_range", Bound::Positive)? {
            fuzzy.distance_at_range = v as f32;
        }
        if let Some(v) = table.number("speed_at_limit", Bound::Positive)? {
            fuzzy.speed_at_limit = v as f32;
        }
        if let Some(v) = table.number("accel_at_limit", Bound::Positive)? {
            fuzzy.accel_at_limit = v as f32;
        }
        if let Some(v) = table.number("density_per_neighbor", Bound::NonNegative)? {
            fuzzy.density_per_neighbor = v as f32;
        }
        if let Some(neighbors) = table.choice(
            "neighbors",
            &[("nearest", FuzzyNeighbors::Nearest), ("all", FuzzyNeighbors::All)],
        )? {
            fuzzy.neighbors = neighbors;
        }
        if let Some(shares) = table.choice(
            "shares",
            &[
                ("paper", Shares::Paper),
                ("reciprocal", Shares::Reciprocal),
                ("half", Shares::Half),
            ],
        )? {
            fuzzy.shares = shares;
        }
        if let Some(prediction) = table.choice(
            "prediction",
            &[
                ("paper", Prediction::Paper),
                ("reachable", Prediction::Reachable),
                ("off", Prediction::Off),
            ],
        )? {
            fuzzy.prediction = prediction;
        }
        if let Some(scaling) = table.choice("scaling", &[("paper", Scaling::Paper), ("clamped", Scaling::Clamped)])? {
            fuzzy.scaling = scaling;
        }
        if let Some(inputs) = table.choice(
            "inputs",
            &[("relative", Inputs::Relative), ("absolute", Inputs::Absolute)],
        )? {
            fuzzy.inputs = inputs;
        }
        if let Some(v) = table.number("absolute_speed", Bound::Positive)? {
            fuzzy.absolute_speed = v as f32;
        }
        if let Some(v) = table.number("absolute_accel", Bound::Positive)? {
            fuzzy.absolute_accel = v as f32;
        }
        if let Some(movers) = table.boolean("movers")? {
            fuzzy.movers = movers;
        }
        table.finish()?;
    }
    let mut avoidance = Avoidance::default();
    if let Some(mut table) = root.table("avoidance")? {
        // Every knob here changes RVO2's decisions: an `orca = "rvo2"` scenario may not turn one on.
        let rvo2 = |table: &Table<'_>, key: &str, on: bool| {
            if on && orca == OrcaVariant::Rvo2 {
                Err(table.complaint_about(
                    key,
                    "not with orca = \"rvo2\", which decides exactly as RVO2".to_string(),
                ))
            } else {
                Ok(())
            }
        };
        if let Some(on) = table.boolean("acceleration")? {
            rvo2(&table, "acceleration", on)?;
            avoidance.acceleration = on;
        }
        if let Some(on) = table.boolean("uncertainty")? {
            rvo2(&table, "uncertainty", on)?;
            avoidance.uncertainty = on;
        }
        if let Some(v) = table.number("margin_sigmas", Bound::NonNegative)? {
            avoidance.margin_sigmas = v as f32;
        }
        if let Some(v) = table.number("clearance", Bound::NonNegative)? {
            rvo2(&table, "clearance", v > 0.0)?;
            avoidance.clearance = v as f32;
        }
        if let Some(v) = table.number("clearance_steps", Bound::NonNegative)? {
            rvo2(&table, "clearance_steps", v > 0.0)?;
            avoidance.clearance_steps = v as f32;
        }
        if let Some(v) = table.number("mover_share", Bound::Probability)? {
            rvo2(&table, "mover_share", v != 1.0)?;
            if v == 0.0 {
                return Err(table.complaint_about(
                    "mover_share",
                    "must be more than 0: a robot must take some of a mover's avoidance",
                ));
            }
            avoidance.mover_share = v as f32;
        }
        if let Some(horizon) = table.choice("horizon", &[("fixed", Horizon::Fixed), ("physical", Horizon::Physical)])? {
            rvo2(&table, "horizon", horizon == Horizon::Physical)?;
            avoidance.horizon = horizon;
        }
        table.finish()?;
    }
    let mut planner = Planner {
        route: if map.is_some() { Route::Planned } else { Route::Straight },
        ..Planner::default()
    };
    if let Some(mut table) = root.table("planner")? {
        if let Some(route) = table.choice("route", &[("straight", Route::Straight), ("planned", Route::Planned)])? {
            planner.route = route;
        }
        if let Some(v) = table.number("resolution", Bound::Positive)? {
            planner.resolution = Some(v as f32);
        }
        if let Some(v) = table.number("clearance", Bound::NonNegative)? {
            planner.clearance = v as f32;
        }
        if let Some(v) = table.number("stuck_speed", Bound::Probability)? {
            planner.stuck_speed = v as f32;
        }
        if let Some(v) = table.number("stuck_after", Bound::Positive)? {
            planner.stuck_after = v as f32;
        }
        if let Some(unstick) = table.choice(
            "unstick",
            &[("nothing", Unstick::Nothing), ("right-hand", Unstick::RightHand)],
        )? {
            planner.unstick = unstick;
        }
        table.finish()?;
    }
    let root_span = root.span();
    root.finish()?;

    if robots.is_empty() {
        return Err(Complaint {
            span: root_span.start..root_span.start,
            key: String::new(),
            message: "no robots: add [[agents]], [[circle]] or [[grid]]".into(),
        });
    }
    check_placement(&robots, &obstacles, &movers, map.as_ref(), planner.route)?;

    let mut scenario = Scenario {
        name,
        description,
        dt,
        max_steps,
        seed,
        orca,
        robots: robots.into_iter().map(|placed| placed.spec).collect(),
        obstacles,
        movers,
        sensing,
        medium,
        fuzzy,
        avoidance,
        map,
        planner,
    };
    route_walkers(&mut scenario, &walkers)?;
    Ok(scenario)
}

/// Plans each walker's route over the scenario's static obstacles, long enough for the run.
fn route_walkers(scenario: &mut Scenario, walkers: &[Walker]) -> reader::Result<()> {
    if walkers.is_empty() {
        return Ok(());
    }
    let grid = crate::planning::PlanningGrid::of(scenario).map_err(|error| Complaint {
        span: walkers[0].span.clone(),
        key: walkers[0].key.clone(),
        message: error.to_string(),
    })?;
    let run = scenario.dt * scenario.max_steps.min(u64::from(u32::MAX)) as f32;
    for Walker { index, seed, span, key } in walkers {
        let mover = &scenario.movers[*index];
        let length = mover.speed * run;
        let route = grid
            .walk(mover.waypoints[0], mover.shape.bounding_radius(), length, *seed)
            .map_err(|message| Complaint {
                span: span.clone(),
                key: key.clone(),
                message,
            })?;
        scenario.movers[*index].waypoints = route;
    }
    Ok(())
}

/// The longest delay of the medium (ticks): an hour at dt 0.1, and far from any integer's end.
pub const MAX_DELAY_TICKS: u32 = 36_000;

/// At most this many robots in a run (the protocol's roster, `proto::codec::MAX_ROBOTS`, is
/// this one limit): checked while a scenario is read, before any robot is placed.
pub const MAX_ROBOTS: usize = 1 << 16;

/// The most beams a LIDAR may have: a quarter of a degree apart (a thousand robots' scans of a
/// tick then fit the largest message).
pub const MAX_BEAMS: u32 = 1440;

/// How many more robots a scenario that has `robots` may place.
fn room_for_robots(robots: &[Placed]) -> u64 {
    MAX_ROBOTS.saturating_sub(robots.len()) as u64
}

fn too_many_robots(count: u64, robots: &[Placed]) -> String {
    match robots.len() {
        0 => format!("{count} robots are more than the {MAX_ROBOTS} a run may have"),
        placed => format!("{count} robots after the {placed} before are more than the {MAX_ROBOTS} a run may have"),
    }
}

/// `[[circle]]`: `count` robots evenly on a circle, each heading for the antipodal point.
fn read_circle(table: &mut Table<'_>, defaults: ParamsRead, seed: u64, robots: &mut Vec<Placed>) -> reader::Result<()> {
    let count = table.integer("count")?;
    let count = table.required("count", count)?;
    let radius = table.number("radius", Bound::Positive)?;
    let circle_radius = table.required("radius", radius)?;
    let center = table.point("center")?.map_or(Vec2::ZERO, |(c, _)| c);
    let phase = table.number("phase", Bound::Finite)?.unwrap_or(0.0);
    let jitter = table.number("jitter", Bound::NonNegative)?.unwrap_or(0.0) as f32;
    // `radius` here was the circle's (each key is read once); a robot's is `robot_radius`.
    let mut params = read_params(table, defaults)?.params;
    if let Some(v) = table.number("robot_radius", Bound::Positive)? {
        params.radius = v as f32;
    }
    if count > room_for_robots(robots) {
        return Err(table.complaint_about("count", too_many_robots(count, robots)));
    }
    let key = table.key_path("count");
    for i in 0..count {
        // RVO2's circle example computes the angle in f32; f64 here, rounded once.
        let angle = phase + i as f64 * std::f64::consts::TAU / count as f64;
        let offset = Vec2::new(
            (circle_radius * angle.cos()) as f32,
            (circle_radius * angle.sin()) as f32,
        );
        let nudge = jitter * jitter_unit(seed, robots.len());
        robots.push(Placed {
            spec: RobotSpec {
                start: center + offset + nudge,
                goal: center - offset,
                params,
            },
            span: table.span(),
            key: key.clone(),
        });
    }
    Ok(())
}

/// Draws before `[[random]]` gives up placing a robot.
const RANDOM_ATTEMPTS: usize = 10_000;

/// `[[random]]`: `count` robots whose starts, and whose goals, are drawn uniformly in the
/// rectangle `size` around `center`, each start at least `spacing` (centre to centre) from
/// every robot's start placed before, each goal from the goals of this block; seeded by
/// `layout_seed` (the scenario's `seed` by default), so that a file is one layout whatever
/// the noise's seed. Starts inside obstacles are refused after, as for every robot.
fn read_random(table: &mut Table<'_>, defaults: ParamsRead, seed: u64, robots: &mut Vec<Placed>) -> reader::Result<()> {
    let count = table.integer("count")?;
    let count = table.required("count", count)?;
    let size = table.point("size")?;
    let (size, _) = table.required("size", size)?;
    let center = table.point("center")?.map_or(Vec2::ZERO, |(c, _)| c);
    let layout_seed = table.integer("layout_seed")?.unwrap_or(seed);
    let spacing = table.number("spacing", Bound::Positive)?.map(|v| v as f32);
    let params = read_params(table, defaults)?.params;
    if !(size.x > 0.0 && size.y > 0.0) {
        return Err(table.complaint_about("size", "a rectangle's width and height must be positive"));
    }
    if count > room_for_robots(robots) {
        return Err(table.complaint_about("count", too_many_robots(count, robots)));
    }
    // Apart by a robot's diameter and a metre of room, unless told.
    let spacing = spacing.unwrap_or(2.0 * params.radius + 1.0);
    let key = table.key_path("count");
    let mut draws = 0usize;
    let mut draw = |taken: &dyn Fn(Vec2) -> bool| -> Option<Vec2> {
        for _ in 0..RANDOM_ATTEMPTS {
            let unit = jitter_unit(layout_seed ^ 0x005E_ED0F_1A70, draws);
            draws += 1;
            let point = center + unit * size * 0.5;
            if !taken(point) {
                return Some(point);
            }
        }
        None
    };
    let first = robots.len();
    for _ in 0..count {
        let crowded = || {
            table.complaint_about(
                "count",
                format!("{count} robots do not fit {} x {} m, {spacing} m apart", size.x, size.y),
            )
        };
        let start = draw(&|point: Vec2| robots.iter().any(|placed| placed.spec.start.distance(point) < spacing))
            .ok_or_else(crowded)?;
        let goal = draw(&|point: Vec2| {
            robots[first..]
                .iter()
                .any(|placed| placed.spec.goal.distance(point) < spacing)
        })
        .ok_or_else(crowded)?;
        robots.push(Placed {
            spec: RobotSpec { start, goal, params },
            span: table.span(),
            key: key.clone(),
        });
    }
    Ok(())
}

/// `[[grid]]`: `rows` x `columns` robots from `origin`, `spacing` apart, each heading for
/// `goal` (all the same point) or its start plus `goal_offset`.
fn read_grid(table: &mut Table<'_>, defaults: ParamsRead, seed: u64, robots: &mut Vec<Placed>) -> reader::Result<()> {
    let origin = table.point("origin")?;
    let (origin, _) = table.required("origin", origin)?;
    let rows = table.integer("rows")?;
    let rows = table.required("rows", rows)?;
    let columns = table.integer("columns")?;
    let columns = table.required("columns", columns)?;
    let spacing = table.point_or_scalar("spacing")?;
    let spacing = table.required("spacing", spacing)?;
    let goal = table.point("goal")?.map(|(g, _)| g);
    let goal_offset = table.point("goal_offset")?.map(|(g, _)| g);
    let jitter = table.number("jitter", Bound::NonNegative)?.unwrap_or(0.0) as f32;
    let params = read_params(table, defaults)?.params;
    if rows.saturating_mul(columns) > room_for_robots(robots) {
        return Err(table.complaint(format!(
            "{rows} x {columns}: {}",
            too_many_robots(rows.saturating_mul(columns), robots)
        )));
    }
    let goal_of = |start: Vec2| match (goal, goal_offset) {
        (Some(goal), None) => Ok(goal),
        (None, Some(offset)) => Ok(start + offset),
        (None, None) => Err(table.complaint("needs `goal` or `goal_offset`")),
        (Some(_), Some(_)) => Err(table.complaint("give `goal` or `goal_offset`, not both")),
    };
    goal_of(origin)?;
    let key = table.key_path("origin");
    for row in 0..rows {
        for column in 0..columns {
            let start = origin
                + Vec2::new(column as f32 * spacing.x, row as f32 * spacing.y)
                + jitter * jitter_unit(seed, robots.len());
            robots.push(Placed {
                spec: RobotSpec {
                    start,
                    goal: goal_of(start)?,
                    params,
                },
                span: table.span(),
                key: key.clone(),
            });
        }
    }
    Ok(())
}

fn read_polygon(table: &mut Table<'_>, key: &str) -> reader::Result<Option<Vec<Vec2>>> {
    let Some((vertices, span)) = table.points(key)? else {
        return Ok(None);
    };
    let wrong = |message: String| Complaint {
        span: span.clone(),
        key: table.key_path(key),
        message,
    };
    if vertices.len() < 2 {
        return Err(wrong(format!(
            "a polygon needs at least 2 vertices, got {}",
            vertices.len()
        )));
    }
    for i in 0..vertices.len() {
        let next = (i + 1) % vertices.len();
        if vertices[i] == vertices[next] {
            return Err(wrong(format!("vertices {i} and {next} are the same point")));
        }
    }
    if vertices.len() >= 3 {
        let area = geometry::signed_area(&vertices);
        if area < 0.0 {
            return Err(wrong(
                "the polygon is clockwise; list its vertices counter-clockwise".into(),
            ));
        }
        if area == 0.0 {
            return Err(wrong("the polygon has no area".into()));
        }
    }
    Ok(Some(vertices))
}

fn read_obstacle(table: &mut Table<'_>) -> reader::Result<Obstacle> {
    if let Some(vertices) = read_polygon(table, "vertices")? {
        return Ok(Obstacle::Polygon(vertices));
    }
    let center = table.point("center")?.map(|(c, _)| c);
    let radius = table.number("radius", Bound::Positive)?;
    let sides = table.integer("sides")?.unwrap_or(32);
    match (center, radius) {
        (Some(center), Some(radius)) => {
            if !(3..=1024).contains(&sides) {
                return Err(table.complaint_about("sides", format!("must be between 3 and 1024, got {sides}")));
            }
            Ok(Obstacle::Disc {
                center,
                radius: radius as f32,
                sides: sides as u32,
            })
        }
        _ => Err(table.complaint("an obstacle needs `vertices`, or `center` and `radius`")),
    }
}

/// A walker to route once the obstacles are known.
struct Walker {
    /// The mover's index.
    index: usize,
    /// The seed of its places.
    seed: u64,
    /// Where it was written, and its key (for errors).
    span: Range<usize>,
    key: String,
}

fn read_mover(table: &mut Table<'_>, index: usize, seed: u64, walkers: &mut Vec<Walker>) -> reader::Result<Mover> {
    let shape = if let Some(vertices) = read_polygon(table, "vertices")? {
        MoverShape::Polygon(vertices)
    } else if let Some(radius) = table.number("radius", Bound::Positive)? {
        MoverShape::Disc(radius as f32)
    } else {
        return Err(table.complaint("a mover needs `radius` or `vertices` (around its centre)"));
    };
    let waypoints = table.points("waypoints")?;
    let (waypoints, span) = table.required("waypoints", waypoints)?;
    if waypoints.is_empty() {
        return Err(Complaint {
            span,
            key: table.key_path("waypoints"),
            message: "needs at least one waypoint".into(),
        });
    }
    let speed = table.number("speed", Bound::NonNegative)?;
    let speed = table.required("speed", speed)? as f32;
    let motion = table
        .choice(
            "motion",
            &[
                ("loop", Motion::Loop),
                ("back-and-forth", Motion::BackAndForth),
                ("walk", Motion::Walk),
            ],
        )?
        .unwrap_or(Motion::BackAndForth);
    let walk_seed = table.integer("walk_seed")?;
    if walk_seed.is_some() && motion != Motion::Walk {
        return Err(table.complaint_about("walk_seed", "only for motion = \"walk\""));
    }
    if motion == Motion::Walk {
        // Two walkers of one scenario walk apart unless their seeds say otherwise.
        walkers.push(Walker {
            index,
            seed: walk_seed.unwrap_or(seed.wrapping_add(index as u64)),
            span: table.span(),
            key: table.key_path("waypoints"),
        });
    }
    Ok(Mover {
        shape,
        waypoints,
        speed,
        motion,
    })
}

/// A point in the unit square [-1, 1]², fixed by the scenario seed and the robot's index:
/// generators use it to break the perfect symmetry in which ORCA robots can deadlock.
fn jitter_unit(seed: u64, index: usize) -> Vec2 {
    // splitmix64: enough for this, and stable across platforms and crate versions.
    let mut state = seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let mut next = || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    let unit = |bits: u64| (bits >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0;
    Vec2::new(unit(next()), unit(next()))
}

/// The first obstacle a goal may not lie in: any, for a robot that plans (no path reaches a
/// goal inside an obstacle); else only a map's walls, for RVO2's examples and crowds put
/// goals where robots can only push against an obstacle, and the paper's robots do so.
fn first_goal_obstacle(route: Route, obstacles: &[Obstacle], map: Option<&MapInfo>) -> usize {
    match (route, map) {
        (Route::Planned, _) => 0,
        (Route::Straight, Some(map)) => map.first_obstacle,
        (Route::Straight, None) => obstacles.len(),
    }
}

/// What is wrong with a robot of `radius` that `what`s ("starts", "has its goal") at `point`:
/// inside a static obstacle from the `first` on (a map's wall), or outside the map.
fn walled_in(
    first: usize,
    point: Vec2,
    radius: f32,
    what: &str,
    obstacles: &[Obstacle],
    map: Option<&MapInfo>,
) -> Option<String> {
    let walls = map.map_or(usize::MAX, |map| map.first_obstacle);
    for (index, obstacle) in obstacles.iter().enumerate().skip(first) {
        if obstacle.signed_distance(point) < radius {
            let name = match map {
                Some(map) if index >= walls => format!("a wall of map {}", map.file),
                _ => format!("obstacles[{index}]"),
            };
            return Some(format!(
                "a robot of radius {radius} {what} at ({}, {}), inside {name}",
                point.x, point.y
            ));
        }
    }
    if let Some(map) = map
        && !(point.cmpge(map.lower + radius).all() && point.cmple(map.upper - radius).all())
    {
        return Some(format!(
            "a robot of radius {radius} {what} at ({}, {}), outside map {} ({}, {}) to ({}, {})",
            point.x, point.y, map.file, map.lower.x, map.lower.y, map.upper.x, map.upper.y
        ));
    }
    None
}

/// No robot may start inside an obstacle, a mover's starting place, or another robot, nor
/// have its goal inside a map's wall (or, when robots plan, inside any obstacle); with a map,
/// both lie on it.
fn check_placement(
    robots: &[Placed],
    obstacles: &[Obstacle],
    movers: &[Mover],
    map: Option<&MapInfo>,
    route: Route,
) -> reader::Result<()> {
    let goals_from = first_goal_obstacle(route, obstacles, map);
    for placed in robots {
        let spec = &placed.spec;
        let complaint = |message: String| Complaint {
            span: placed.span.clone(),
            key: placed.key.clone(),
            message,
        };
        let radius = spec.params.radius;
        for (index, mover) in movers.iter().enumerate() {
            let at = mover.waypoints[0];
            let distance = match &mover.shape {
                MoverShape::Disc(radius) => spec.start.distance(at) - radius,
                MoverShape::Polygon(vertices) => {
                    let placed: Vec<Vec2> = vertices.iter().map(|v| *v + at).collect();
                    geometry::polygon_signed_distance(&placed, spec.start)
                }
            };
            if distance < radius {
                return Err(complaint(format!(
                    "a robot at ({}, {}) of radius {radius} starts inside movers[{index}]",
                    spec.start.x, spec.start.y
                )));
            }
        }
        for (first, what, point) in [(0, "starts", spec.start), (goals_from, "has its goal", spec.goal)] {
            if let Some(message) = walled_in(first, point, radius, what, obstacles, map) {
                return Err(complaint(message));
            }
        }
    }
    // Sort by x so that only robots within reach along x are compared.
    let max_radius = robots.iter().map(|p| p.spec.params.radius).fold(0.0, f32::max);
    let mut order: Vec<usize> = (0..robots.len()).collect();
    order.sort_by(|&a, &b| robots[a].spec.start.x.total_cmp(&robots[b].spec.start.x));
    for (k, &i) in order.iter().enumerate() {
        let a = &robots[i].spec;
        for &j in &order[k + 1..] {
            let b = &robots[j].spec;
            if b.start.x - a.start.x >= 2.0 * max_radius {
                break;
            }
            if a.start.distance(b.start) < a.params.radius + b.params.radius {
                let (first, second) = if i < j { (i, j) } else { (j, i) };
                return Err(Complaint {
                    span: robots[second].span.clone(),
                    key: robots[second].key.clone(),
                    message: format!(
                        "robots {first} and {second} start overlapping, at ({}, {}) and ({}, {})",
                        robots[first].spec.start.x,
                        robots[first].spec.start.y,
                        robots[second].spec.start.x,
                        robots[second].spec.start.y
                    ),
                });
            }
        }
    }
    Ok(())
}
