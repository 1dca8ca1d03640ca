//! A robot's mind: what it believes of itself and its neighbours, and what it decides. Pure, as
//! the cores it calls (`agent::decide`, `agent::estimator`): it is handed its Sense, the
//! broadcasts it heard, the clock and the radio that says which broadcasts reach it, and gives
//! the State it broadcasts and the Command it sends. The agent process moves messages between it
//! and the link; nothing here knows of one.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use agent::decide::{Decider, PerceivedMover, Rules};
use agent::estimator::{KalmanConfig, KalmanTrack, NeighborEstimator};
use agent::learning::{Learner, Reward};
use agent::localize::Perception;
use agent::navigate::Navigator;
use agent::orca::{NearestNeighbors, Neighbor, ObstacleSet, select_obstacle_neighbors};
use agent::policy::{Motion, Policy};
use glam::Vec2;
use proto::medium::Radio;
use proto::message::{Broadcast, Clock, Command, Frame, LostRobot, MediumMode, Reading, Sense, Setup, Share, State};
use world::physics::Body;
use world::scenario::{RobotSpec, Scenario};
use world::sensing::Mode;

/// Direct medium, lockstep: how long to wait for the other robots' States of a tick.
pub const DIRECT_PATIENCE: Duration = Duration::from_secs(2);

/// Robots within this many neighbour distances are tracked by the estimator.
const TRACKING_REACH: f32 = 2.0;

/// A track not updated for this many ticks is dropped (the robot went out of reach).
const FORGET_AFTER_TICKS: u64 = 20;

/// Ticks of broadcasts kept (for the medium's delay).
const KEPT_TICKS: u64 = 64;

/// A tick sensed and broadcast, waiting for its neighbours' broadcasts.
struct Current {
    tick: u64,
    sensed: Sense,
    own: Body,
    since: Instant,
}

/// How far from itself a robot keeps relayed broadcasts: the tracking reach, plus what it and
/// the other robot can move (both at the fastest robot's speed) while a broadcast is delayed,
/// plus a step of slack. A noisy own position errs by centimetres; this errs by metres.
fn kept_reach(id: usize, scenario: &Scenario) -> f32 {
    let fastest = scenario
        .robots
        .iter()
        .map(|robot| robot.params.max_speed)
        .fold(0.0, f32::max);
    let ticks = scenario.medium.delay_ticks as f32 + 2.0;
    tracking_reach(id, scenario) + 2.0 * fastest * scenario.dt * ticks + scenario.robots[id].params.radius
}

/// How far from itself a robot tracks others: twice its neighbour range, and at least as far
/// as the density of its farthest neighbour reaches (the reciprocal controllers count it).
fn tracking_reach(id: usize, scenario: &Scenario) -> f32 {
    (TRACKING_REACH * scenario.neighbor_limits(id).0).max(scenario.widest_neighbor_reach())
}

/// Why a robot cannot take part in a run.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// The robot is not in the run's scenario.
    #[error("robot {robot} is not in the scenario of {robots} robots")]
    NotInScenario { robot: u32, robots: usize },
    /// The run's fuzzy controllers do not load.
    #[error("the run's fuzzy controllers: {0}")]
    Controllers(#[from] agent::controllers::LoadError),
}

/// One robot's decision state for a run.
pub struct Brain {
    id: u32,
    spec: RobotSpec,
    setup: Setup,
    /// Which broadcasts reach this robot.
    radio: Box<dyn Radio>,
    /// The tick being worked on: sensed, believed and broadcast, not yet decided.
    current: Option<Current>,
    /// The last tick decided.
    decided_tick: u64,
    /// The tick of this robot's last Sense, and of the newest broadcast heard.
    last_sensed: u64,
    newest_broadcast: u64,
    obstacles: ObstacleSet,
    policy: Policy,
    decider: Decider,
    nearest: NearestNeighbors,
    estimator: NeighborEstimator,
    own_track: Option<KalmanTrack>,
    own_tick: u64,
    /// The velocity the robot broadcast last, and its tick: its acceleration as its
    /// neighbours compute it.
    own_previous: Option<(u64, Vec2)>,
    rules: Rules,
    /// Each neighbour's last broadcast velocity and its tick (ideal sensing: exact
    /// accelerations by differences).
    previous_velocity: BTreeMap<u32, (u64, Vec2)>,
    /// Broadcasts heard, by the tick they were sent in.
    heard: BTreeMap<u64, Heard>,
    /// Where the robot last believed it was.
    last_position: Vec2,
    /// Relayed broadcasts from farther than this (squared, m²) from `last_position` are not
    /// kept: they are beyond the tracking reach even after the medium's delay.
    kept_reach_sq: f32,
    /// Its neighbour range and count.
    limits: (f32, usize),
    /// Broadcasts from within this (squared, m²) are tracked and candidates.
    tracked_sq: f32,
    neighbors: Vec<Neighbor>,
    motions: Vec<Motion>,
    candidates: Vec<State>,
    /// While it learns (ORCA-FL-RL): the learner and what it is rewarded for.
    learning: Option<Learning>,
    /// Its way to its goal (a planned path, or straight), and its stuck timers.
    navigator: Navigator,
    /// Once it reads odometry and scans: what it makes of them.
    scanning: Option<Box<Scanning>>,
    /// Scratch: the movers and lost robots it avoids this decision.
    perceived: Vec<PerceivedMover>,
}

/// A robot that localises itself by odometry and LIDAR against its map ([`Mode::Lidar`]).
struct Scanning {
    perception: Perception,
    /// The map's walls, as the scans see them.
    walls: world::walls::Walls,
    /// The tick of its last reading.
    tick: u64,
    /// Scratch: the robots whose returns are theirs, not a mover's (position, radius).
    heard_discs: Vec<(Vec2, f32)>,
}

/// A robot learning as it decides ([`agent::learning`]).
struct Learning {
    learner: Learner,
    reward: Reward,
    /// Its believed distance to its goal at the last decision.
    last_distance: Option<f32>,
    /// Whether it has been at its goal (the arrival is rewarded once).
    arrived: bool,
    /// Scratch for the obstacle edges near.
    edges: Vec<(f32, usize)>,
}

/// Why a robot cannot learn with a learner.
#[derive(Debug, thiserror::Error)]
pub enum CannotLearn {
    /// Its policy has no fuzzy controllers.
    #[error("robot {0} runs no fuzzy controllers to learn")]
    NoControllers(u32),
    /// The learner's table is of other rules or terms than the robot's controllers.
    #[error("robot {robot}: the learner's table is for {table:?} (rules, terms), the controllers have {controllers:?}")]
    OtherControllers {
        robot: u32,
        table: [(usize, usize); 2],
        controllers: [(usize, usize); 2],
    },
}

impl Brain {
    /// Robot `id`'s mind for the run `setup` describes, hearing through `radio`.
    pub fn new(id: u32, setup: Setup, radio: Box<dyn Radio>) -> Result<Brain, SetupError> {
        let scenario = &setup.scenario;
        let spec = *scenario.robots.get(id as usize).ok_or(SetupError::NotInScenario {
            robot: id,
            robots: scenario.robots.len(),
        })?;
        // The robust presets arrive already applied to the scenario's settings.
        let policy = if setup.algorithm.uses_fuzzy() {
            Policy::OrcaFl(agent::controllers::orca_fl_from_texts(
                &setup.flc1,
                &setup.flc2,
                &scenario.fuzzy,
                scenario.sensing.range,
            )?)
        } else if let Some(baseline) = agent::policy::baseline(setup.algorithm) {
            Policy::Baseline(baseline)
        } else {
            Policy::Orca
        };
        Ok(Brain {
            id,
            spec,
            radio,
            current: None,
            decided_tick: 0,
            last_sensed: 0,
            newest_broadcast: 0,
            obstacles: ObstacleSet::new(scenario.obstacle_polygons().iter().map(Vec::as_slice)),
            policy,
            decider: Decider::default(),
            nearest: NearestNeighbors::default(),
            estimator: NeighborEstimator::new(KalmanConfig {
                position_sigma: scenario.sensing.position_sigma.max(1e-3),
                velocity_sigma: scenario.sensing.velocity_sigma.max(1e-3),
                ..KalmanConfig::default()
            }),
            own_track: None,
            own_tick: 0,
            own_previous: None,
            rules: Rules::of(scenario),
            previous_velocity: BTreeMap::new(),
            heard: BTreeMap::new(),
            last_position: spec.start,
            kept_reach_sq: kept_reach(id as usize, scenario).powi(2),
            // Fixed for the run: worked out once, not at every decision (the physical horizon
            // takes a pass over all robots).
            limits: scenario.neighbor_limits(id as usize),
            tracked_sq: tracking_reach(id as usize, scenario).powi(2),
            neighbors: Vec::new(),
            motions: Vec::new(),
            candidates: Vec::new(),
            learning: None,
            // Every robot plans for itself, on the walls its Setup holds.
            navigator: Navigator::new(
                id as usize,
                &spec,
                &scenario.planner,
                agent::navigate::shared_grid(scenario),
            ),
            scanning: None,
            perceived: Vec::new(),
            setup,
        })
    }

    /// From now on the robot learns its controllers' consequents as it decides, with
    /// `learner`, rewarded as `reward` says.
    pub fn learn(&mut self, learner: Learner, reward: Reward) -> Result<(), CannotLearn> {
        let Policy::OrcaFl(orca_fl) = &mut self.policy else {
            return Err(CannotLearn::NoControllers(self.id));
        };
        let (table, controllers) = (learner.table().rule_shape(), orca_fl.rule_shape());
        if table != controllers {
            return Err(CannotLearn::OtherControllers {
                robot: self.id,
                table,
                controllers,
            });
        }
        orca_fl.record_firing();
        self.learning = Some(Learning {
            learner,
            reward,
            last_distance: None,
            arrived: false,
            edges: Vec::new(),
        });
        Ok(())
    }

    /// The learner, done learning (the run is over), if the robot learns.
    pub fn into_learner(self) -> Option<Learner> {
        let mut learning = self.learning?;
        learning.learner.finish();
        Some(learning.learner)
    }

    /// What the last decision led to, as the robot perceives it now: it is at `own`, hears
    /// `candidates`, avoids `perceived` (the movers and lost robots it senses).
    fn reward(
        learning: &mut Learning,
        spec: &RobotSpec,
        obstacles: &ObstacleSet,
        own: Body,
        candidates: &[State],
        perceived: &[PerceivedMover],
        scenario: &Scenario,
    ) -> f64 {
        let params = &spec.params;
        let radius = params.radius;
        let distance = own.position.distance(spec.goal);
        let step = (params.pref_speed * scenario.dt).max(1e-6);
        let progress = learning
            .last_distance
            .map_or(0.0, |last| f64::from((last - distance) / step));
        learning.last_distance = Some(distance);
        let arrived = !learning.arrived && spec.has_arrived(own);
        learning.arrived |= arrived;
        let reach = radius * (1.0 + learning.reward.near as f32);
        select_obstacle_neighbors(obstacles, own.position, reach, &mut learning.edges);
        let obstacle_gap = learning
            .edges
            .iter()
            .map(|&(distance_sq, _)| distance_sq.sqrt() - radius)
            .reduce(f32::min);
        let robots = candidates
            .iter()
            .map(|state| own.position.distance(state.position) - radius - state.radius);
        let movers = perceived
            .iter()
            .map(|mover| own.position.distance(mover.position) - radius - mover.radius);
        let gaps = robots.chain(movers).chain(obstacle_gap).map(f64::from);
        learning.reward.of(progress, gaps, f64::from(radius), arrived)
    }

    /// Whether a Sense of `tick` is news: past the last tick decided, and newer than the one
    /// under way (in realtime, a newer Sense replaces a tick not yet decided).
    pub fn wants_sense(&self, tick: u64) -> bool {
        tick > self.decided_tick && self.current.as_ref().is_none_or(|current| tick > current.tick)
    }

    /// The last tick decided (0 before the first).
    pub fn decided_tick(&self) -> u64 {
        self.decided_tick
    }

    /// Whether a Sense came yet.
    pub fn started(&self) -> bool {
        self.last_sensed > 0
    }

    /// Whether the run ticks on without this robot: broadcasts of two ticks past its last
    /// Sense (its robot was lost: the agent stalled, or its link was down).
    pub fn left_out(&self) -> bool {
        self.started() && self.newest_broadcast > self.last_sensed.saturating_add(1)
    }

    /// Takes the Sense of a new `tick` (see [`Brain::wants_sense`]) come at `now`: what the
    /// robot believes of itself, as the State it broadcasts.
    pub fn sense(&mut self, tick: u64, sensed: Sense, now: Instant) -> State {
        self.last_sensed = tick;
        let own = self.believe(tick, &sensed);
        self.last_position = own.position;
        self.current = Some(Current {
            tick,
            sensed,
            own,
            since: now,
        });
        State {
            robot: self.id,
            position: own.position,
            velocity: own.velocity,
            radius: self.spec.params.radius,
        }
    }

    /// Takes the world's Frame of `tick` (the relay medium).
    pub fn hear_frame(&mut self, tick: u64, frame: Frame) {
        self.hear_broadcasts(tick, &frame.broadcasts);
    }

    /// Where and how far the broadcasts of a Frame matter to this robot: a Frame read in
    /// place need hand [`Brain::hear_broadcasts`] only those (and may hand more).
    pub fn frame_reach(&self) -> (Vec2, f32) {
        (self.last_position, self.kept_reach_sq.sqrt())
    }

    /// Takes the world's Frame of `tick` (the relay medium): its broadcasts, or those of them
    /// within [`Brain::frame_reach`] and any others.
    pub fn hear_broadcasts(&mut self, tick: u64, broadcasts: &[Broadcast]) {
        self.newest_broadcast = self.newest_broadcast.max(tick);
        // The Frame came, even if empty.
        self.heard.entry(tick).or_default();
        // Only robots that can matter are kept: with hundreds of robots, keeping every
        // broadcast of the Frame was most of an agent's time.
        let mut touched = None;
        for broadcast in broadcasts {
            if broadcast.state.position.distance_squared(self.last_position) <= self.kept_reach_sq {
                self.heard.entry(broadcast.sent).or_default().push(broadcast.state);
                touched = match touched {
                    None => Some((broadcast.sent, broadcast.sent)),
                    Some((low, high)) => Some((broadcast.sent.min(low), broadcast.sent.max(high))),
                };
            }
        }
        if let Some((low, high)) = touched {
            for (_, heard) in self.heard.range_mut(low..=high) {
                heard.settle();
            }
        }
    }

    /// Takes another robot's State of `tick` (the direct medium).
    pub fn hear_state(&mut self, tick: u64, state: State) {
        self.newest_broadcast = self.newest_broadcast.max(tick);
        self.heard.entry(tick).or_default().insert(state);
    }

    /// The Command of the tick under way, once what it waits for has come by `now` (lockstep:
    /// every broadcast of the tick; realtime: the tick's Frame, or nothing in direct), and the
    /// tick decided; `None` while it waits, or with no tick under way.
    pub fn decide(&mut self, now: Instant) -> Option<Command> {
        let current = self.current.as_ref()?;
        let ready = if self.setup.clock == Clock::Lockstep {
            self.has_all_broadcasts(
                current.tick,
                &current.sensed,
                now.saturating_duration_since(current.since),
            )
        } else {
            self.setup.medium == MediumMode::Direct || self.heard.contains_key(&current.tick)
        };
        if !ready {
            return None;
        }
        let Current { tick, sensed, own, .. } = self.current.take()?;
        let command = self.command(tick, own, &sensed);
        self.decided_tick = tick;
        self.forget_before(tick.saturating_sub(KEPT_TICKS));
        Some(command)
    }

    /// What the robot believes of itself: a pose reading itself when sensing is ideal, else
    /// the reading filtered (constant-acceleration Kalman); from odometry and a scan, what its
    /// perception makes of them.
    fn believe(&mut self, tick: u64, sensed: &Sense) -> Body {
        let (position, velocity) = match &sensed.own {
            Reading::Pose { position, velocity } => (*position, *velocity),
            Reading::Scan { odometer, ranges } => {
                return self.localize(tick, *odometer, ranges, &sensed.lost_in_range);
            }
        };
        let reading = Body { position, velocity };
        if self.setup.sensing == Mode::Ideal {
            return reading;
        }
        let dt = self.setup.scenario.dt;
        match &mut self.own_track {
            None => {
                self.own_track = Some(KalmanTrack::new(
                    reading.position,
                    reading.velocity,
                    self.estimator.config(),
                ));
                self.own_tick = tick;
                reading
            }
            Some(track) => {
                // One tick since the last reading (a skipped tick is predicted over too).
                let _ = track.predict(dt * tick.saturating_sub(self.own_tick).max(1) as f32);
                let _ = track.update(reading.position, Some(reading.velocity));
                self.own_tick = tick;
                Body {
                    position: track.position(),
                    velocity: track.velocity(),
                }
            }
        }
    }

    /// Where the robot is by its `odometer` and scan `ranges` of `tick`: the returns near the
    /// robots it hears from (where their last whole tick's broadcasts put them, moved on by
    /// their velocities since) and near the lost robots `lost_in_range` are theirs.
    fn localize(&mut self, tick: u64, odometer: Vec2, ranges: &[f32], lost_in_range: &[LostRobot]) -> Body {
        let scenario = &self.setup.scenario;
        let spec = &self.spec;
        let scanning = self.scanning.get_or_insert_with(|| {
            Box::new(Scanning {
                // An agent taken on mid-run knows only its robot's odometer.
                perception: if tick <= 1 {
                    Perception::new(spec.start, spec.params.max_speed)
                } else {
                    Perception::resumed(odometer, spec.params.max_speed)
                },
                walls: world::walls::Walls::of(&scenario.obstacle_polygons()),
                tick: tick.saturating_sub(1),
                heard_discs: Vec::new(),
            })
        });
        scanning.heard_discs.clear();
        // The tick under way may be heard only in part (direct medium): the one before.
        if let Some((&heard_tick, heard)) = self.heard.range(..tick).next_back() {
            let ahead = scenario.dt * tick.saturating_sub(heard_tick) as f32;
            scanning.heard_discs.extend(
                heard
                    .states()
                    .iter()
                    .filter(|state| state.robot != self.id)
                    .map(|state| (state.position + state.velocity * ahead, state.radius)),
            );
        }
        scanning.heard_discs.extend(
            lost_in_range
                .iter()
                .filter_map(|lost| Some((lost.position, scenario.robots.get(lost.robot as usize)?.params.radius))),
        );
        // A skipped tick (realtime) is one longer step: the odometer counted it all.
        let dt = scenario.dt * tick.saturating_sub(scanning.tick).max(1) as f32;
        scanning.tick = tick;
        scanning.perception.update(
            odometer,
            ranges,
            &scanning.heard_discs,
            dt,
            &scenario.sensing,
            &scanning.walls,
        )
    }

    /// The tick whose broadcasts the robot uses at `tick` (the medium's delay).
    fn heard_tick(&self, tick: u64) -> u64 {
        tick.saturating_sub(u64::from(self.setup.scenario.medium.delay_ticks))
            .max(1)
    }

    /// Lockstep: whether the broadcasts of the tick are all in (relay: the Frame came;
    /// direct: every live robot's State, or the patience ran out).
    fn has_all_broadcasts(&self, tick: u64, sensed: &Sense, waited: Duration) -> bool {
        let wanted = self.heard_tick(tick);
        match self.setup.medium {
            MediumMode::Relay => self.heard.contains_key(&tick) || wanted < tick,
            MediumMode::Direct => {
                if waited >= DIRECT_PATIENCE {
                    return true;
                }
                let heard = self.heard.get(&wanted);
                let robots = self.setup.scenario.robots.len() as u32;
                (0..robots).all(|robot| {
                    robot == self.id || sensed.lost.contains(robot) || heard.is_some_and(|h| h.contains(robot))
                })
            }
        }
    }

    fn forget_before(&mut self, tick: u64) {
        self.heard = self.heard.split_off(&tick);
    }

    /// The robot's Command for `tick`: its velocity, and what it reports of its decision.
    fn command(&mut self, tick: u64, own: Body, sensed: &Sense) -> Command {
        let scenario = &self.setup.scenario;
        let dt = scenario.dt;
        let heard_tick = self.heard_tick(tick);
        // Only robots within the tracking reach matter: neighbours are nearer, and a robot
        // is tracked before it becomes one.
        let params = &self.spec.params;
        let (range, count) = self.limits;
        let tracked_sq = self.tracked_sq;
        self.candidates.clear();
        if let Some(states) = self.heard.get(&heard_tick) {
            for state in states.states() {
                if state.robot != self.id
                    && (own.position - state.position).length_squared() <= tracked_sq
                    && self
                        .radio
                        .receives(heard_tick, state.robot, self.id, state.position, own.position)
                {
                    self.candidates.push(*state);
                }
            }
        }
        // Track the candidates (within twice the neighbour distance), so that a robot's
        // acceleration is known by the time it becomes a neighbour; farther ones cost filter
        // updates for nothing (with 100 robots they were most of an agent's time).
        let ideal = self.setup.sensing == Mode::Ideal;
        if !ideal {
            for state in &self.candidates {
                let _ = self
                    .estimator
                    .observe(state.robot, heard_tick, dt, state.position, Some(state.velocity));
            }
            self.estimator.forget_older_than(heard_tick, FORGET_AFTER_TICKS);
        }
        // The reciprocal controllers need what both robots of a pair compute alike: the
        // accelerations from consecutive broadcasts (an estimator's are each robot's own), and
        // the robots around each robot as broadcast.
        let fuzzy = &scenario.fuzzy;
        let from_broadcasts = ideal
            || fuzzy.shares == world::scenario::Shares::Reciprocal
            || fuzzy.prediction == world::scenario::Prediction::Reachable;
        let count_density = fuzzy.prediction == world::scenario::Prediction::Reachable;
        let me = (self.id, own.position);
        // Robots within the subject's own `neighbor_dist` of it, itself not counted: the
        // candidates (every robot heard but this one) and this one; as the runner counts.
        let density_around = |subject: (u32, Vec2), candidates: &[State]| {
            let (subject_id, at) = subject;
            let reach = scenario
                .robots
                .get(subject_id as usize)
                .map_or(params.neighbor_dist, |robot| robot.params.neighbor_dist);
            let positions = candidates
                .iter()
                .filter(|other| other.robot != subject_id)
                .map(|other| other.position)
                .chain((subject_id != me.0).then_some(me.1));
            agent::decide::count_within(at, reach, positions)
        };
        // A robot's own position error (none with ideal sensing: no filter); its neighbours'
        // broadcasts err alike (same sensors, same filter), so theirs is taken to be the same.
        let position_sigma = match (&self.scanning, &self.own_track) {
            (Some(scanning), _) => scanning.perception.sigma(),
            (None, Some(track)) => track.position_std().max_element(),
            (None, None) => 0.0,
        };
        self.nearest.reset(count, range);
        for (index, state) in self.candidates.iter().enumerate() {
            self.nearest
                .offer((own.position - state.position).length_squared(), index);
        }
        self.neighbors.clear();
        self.motions.clear();
        for index in self.nearest.ids() {
            let state = self.candidates[index];
            self.neighbors
                .push(Neighbor::reciprocal(state.position, state.velocity, state.radius));
            let acceleration = if from_broadcasts {
                match self.previous_velocity.get(&state.robot) {
                    Some(&(previous_tick, previous)) if previous_tick.checked_add(1) == Some(heard_tick) => {
                        (state.velocity - previous) / dt
                    }
                    _ => Vec2::ZERO,
                }
            } else {
                self.estimator
                    .get(state.robot)
                    .map_or(Vec2::ZERO, |track| track.acceleration())
            };
            let limits = scenario
                .robots
                .get(state.robot as usize)
                .map_or(params, |robot| &robot.params);
            self.motions.push(Motion {
                acceleration,
                max_speed: limits.max_speed,
                max_accel: limits.max_accel,
                density: if count_density {
                    density_around((state.robot, state.position), &self.candidates)
                } else {
                    0
                },
                position_sigma,
            });
        }
        for state in &self.candidates {
            self.previous_velocity.insert(state.robot, (heard_tick, state.velocity));
        }
        let own_acceleration = match self.own_previous {
            Some((previous_tick, previous)) if previous_tick.checked_add(1) == Some(tick) => {
                (own.velocity - previous) / dt
            }
            _ => Vec2::ZERO,
        };
        self.own_previous = Some((tick, own.velocity));
        let own_motion = Motion {
            acceleration: own_acceleration,
            max_speed: params.max_speed,
            max_accel: params.max_accel,
            density: if count_density {
                density_around(me, &self.candidates)
            } else {
                0
            },
            position_sigma,
        };
        let sensed_sigma = if ideal { 0.0 } else { scenario.sensing.position_sigma };
        self.perceived.clear();
        // What a scan makes out, or the movers the world senses for the robot (a Sense of
        // scans has none).
        if let Some(scanning) = &self.scanning {
            self.perceived.extend(scanning.perception.movers());
        }
        self.perceived.extend(sensed.movers.iter().filter_map(|mover| {
            let shape = &scenario.movers.get(mover.index as usize)?.shape;
            Some(PerceivedMover {
                position: mover.position,
                velocity: mover.velocity,
                radius: shape.bounding_radius(),
                position_sigma: sensed_sigma,
            })
        }));
        self.perceived.extend(sensed.lost_in_range.iter().filter_map(|lost| {
            Some(PerceivedMover {
                position: lost.position,
                velocity: Vec2::ZERO,
                radius: scenario.robots.get(lost.robot as usize)?.params.radius,
                position_sigma: sensed_sigma,
            })
        }));
        let reward = match &mut self.learning {
            Some(learning) => {
                let reward = Self::reward(
                    learning,
                    &self.spec,
                    &self.obstacles,
                    own,
                    &self.candidates,
                    &self.perceived,
                    scenario,
                );
                if let Policy::OrcaFl(orca_fl) = &mut self.policy {
                    let [flc1, flc2] = learning.learner.choose();
                    orca_fl.set_consequents(flc1, flc2);
                }
                Some(reward)
            }
            None => None,
        };
        // The stuck timers run on simulated time: a realtime robot may skip ticks.
        let since = tick.saturating_sub(self.decided_tick).max(1) as f32 * dt;
        let heading = self.navigator.heading(&self.spec, own, since, &self.neighbors);
        let choice = self.decider.decide(
            &self.spec,
            &self.rules,
            &self.obstacles,
            own,
            heading,
            &own_motion,
            &self.neighbors,
            &self.motions,
            self.perceived.iter().copied(),
            &self.policy,
        );
        if let (Some(learning), Some(reward), Policy::OrcaFl(orca_fl)) = (&mut self.learning, reward, &self.policy)
            && let Some(firing) = orca_fl.take_firing()
        {
            learning.learner.learn(reward, &firing);
        }
        let nearest = self
            .nearest
            .ids()
            .next()
            .zip(self.decider.shaped_neighbors().first())
            .filter(|(_, neighbor)| (0.0..=1.0).contains(&neighbor.responsibility))
            .map(|(index, neighbor)| Share {
                neighbor: self.candidates[index].robot,
                share: neighbor.responsibility,
            });
        Command {
            robot: self.id,
            velocity: choice.decision.velocity,
            fallback: choice.decision.used_fallback,
            nearest,
        }
    }
}

/// The broadcasts of one tick that a robot heard, one per robot in ascending robot order (the
/// order a map keyed by robot gave; a map's nodes were allocated and freed for every
/// broadcast of every tick). A robot heard twice keeps the one heard last.
#[derive(Clone, Debug, Default)]
struct Heard(Vec<State>);

impl Heard {
    /// Adds `state`, in its place.
    fn insert(&mut self, state: State) {
        match self.0.binary_search_by_key(&state.robot, |heard| heard.robot) {
            Ok(at) => self.0[at] = state,
            Err(at) => self.0.insert(at, state),
        }
    }

    /// Adds `state` at the end, out of order until [`Heard::settle`].
    fn push(&mut self, state: State) {
        self.0.push(state);
    }

    /// Back in robot order after [`Heard::push`]es, the last of each robot kept.
    fn settle(&mut self) {
        // Stable: of one robot's, the last pushed is last, and `dedup` keeps the first of a run.
        self.0.sort_by_key(|heard| heard.robot);
        self.0.reverse();
        self.0.dedup_by_key(|heard| heard.robot);
        self.0.reverse();
    }

    fn contains(&self, robot: u32) -> bool {
        self.0.binary_search_by_key(&robot, |heard| heard.robot).is_ok()
    }

    /// In ascending robot order.
    fn states(&self) -> &[State] {
        &self.0
    }
}

#[cfg(test)]
mod tests {
    use proto::medium::Simulated;
    use proto::message::{Algorithm, Broadcast, LostSet};

    use super::*;

    #[test]
    fn heard_broadcasts_stay_in_robot_order_and_the_last_of_a_robot_counts() {
        let at = |robot: u32, x: f32| State {
            robot,
            position: Vec2::new(x, 0.0),
            velocity: Vec2::ZERO,
            radius: 1.0,
        };
        let mut heard = Heard::default();
        heard.insert(at(5, 0.0));
        heard.insert(at(2, 0.0));
        heard.insert(at(5, 1.0));
        for state in [at(9, 0.0), at(2, 2.0), at(0, 0.0), at(9, 3.0), at(2, 4.0)] {
            heard.push(state);
        }
        heard.settle();
        assert_eq!(heard.states(), &[at(0, 0.0), at(2, 4.0), at(5, 1.0), at(9, 3.0)]);
        assert!(heard.contains(9) && !heard.contains(3));
    }

    /// Robots 0 and 1 head-on, 20 m apart, ORCA, ideal sensing.
    fn setup(clock: Clock, medium: MediumMode) -> Setup {
        let text = "name = \"head-on\"\ndt = 0.25\nmax_steps = 100\n\
                    [[agents]]\nstart = [-10.0, 0.0]\ngoal = [10.0, 0.0]\n\
                    [[agents]]\nstart = [10.0, 0.0]\ngoal = [-10.0, 0.0]\n";
        Setup {
            scenario: Scenario::from_toml(text, "head-on.toml").unwrap(),
            algorithm: Algorithm::Orca,
            flc1: String::new(),
            flc2: String::new(),
            clock,
            medium,
            sensing: Mode::Ideal,
        }
    }

    /// Hears nothing at all.
    struct Deaf;

    impl Radio for Deaf {
        fn receives(&self, _: u64, _: u32, _: u32, _: Vec2, _: Vec2) -> bool {
            false
        }
    }

    fn brain(setup: Setup, radio: Box<dyn Radio>) -> Brain {
        Brain::new(0, setup, radio).unwrap()
    }

    fn perfect(setup: &Setup) -> Box<dyn Radio> {
        Box::new(Simulated {
            medium: setup.scenario.medium,
            seed: setup.scenario.seed,
        })
    }

    fn sense(robot: u32, position: Vec2, lost: LostSet) -> Sense {
        Sense {
            robot,
            own: Reading::Pose {
                position,
                velocity: Vec2::ZERO,
            },
            movers: Vec::new(),
            lost,
            lost_in_range: Vec::new(),
        }
    }

    fn state(robot: u32, x: f32) -> State {
        State {
            robot,
            position: Vec2::new(x, 0.0),
            velocity: Vec2::ZERO,
            radius: 1.5,
        }
    }

    fn frame(tick: u64, states: &[State]) -> Frame {
        Frame {
            broadcasts: states.iter().map(|&state| Broadcast { sent: tick, state }).collect(),
        }
    }

    /// Robot 0 of `office` sensing by LIDAR: the scenario, its brain, and the world that
    /// casts its scans.
    fn office_by_lidar() -> (Scenario, Brain, world::simulation::Simulation) {
        let scenario = Scenario::load("office").unwrap();
        let setup = Setup {
            scenario: scenario.clone(),
            sensing: Mode::Lidar,
            ..setup(Clock::Lockstep, MediumMode::Relay)
        };
        let brain = brain(setup.clone(), perfect(&setup));
        let world = world::simulation::Simulation::new(&scenario, Mode::Lidar);
        (scenario, brain, world)
    }

    /// Wheels slipping a centimetre a tick, 40 cm in all: the scans against the map keep the
    /// robot's belief where it is, and it broadcasts that.
    #[test]
    fn a_robot_that_scans_stays_on_the_map_while_its_wheels_slip() {
        let (scenario, mut brain, mut world) = office_by_lidar();
        let mut bodies: Vec<Body> = world.bodies().collect();
        let start = bodies[0].position;
        let step = (scenario.robots[0].goal - start).normalize_or_zero() * 0.01;
        let slip = Vec2::new(0.01, 0.0);
        let now = Instant::now();
        let mut errors = Vec::new();
        for tick in 1..=40u64 {
            bodies[0].position += step;
            world.set_bodies(&bodies);
            let sensed = world.sense().remove(0);
            let mut message = Sense::of(sensed, LostSet::new(scenario.robots.len()));
            let Reading::Scan { odometer, .. } = &mut message.own else {
                panic!("no scan: {:?}", message.own);
            };
            *odometer += slip * tick as f32;
            let broadcast = brain.sense(tick, message, now);
            errors.push(broadcast.position.distance(bodies[0].position));
        }
        let worst = errors.iter().copied().fold(0.0, f32::max);
        assert!(
            worst < 0.1,
            "{worst} m off, the odometer 0.4 m off at the end: {errors:?}"
        );
    }

    /// A new agent process taking over a robot mid-run (its last one died) knows only the
    /// odometer: it starts there at rest, not at the start with the whole way as one step.
    #[test]
    fn a_robot_taken_over_mid_run_starts_at_its_odometer_at_rest() {
        let (scenario, mut brain, mut world) = office_by_lidar();
        let mut bodies: Vec<Body> = world.bodies().collect();
        let start = bodies[0].position;
        bodies[0].position += (scenario.robots[0].goal - start).normalize_or_zero() * 1.0;
        world.set_bodies(&bodies);
        let message = Sense::of(world.sense().remove(0), LostSet::new(scenario.robots.len()));
        let broadcast = brain.sense(50, message, Instant::now());
        assert_eq!(broadcast.velocity, Vec2::ZERO);
        let error = broadcast.position.distance(bodies[0].position);
        assert!(error < 0.1, "{error} m off");
    }

    #[test]
    fn a_tick_is_broadcast_at_its_sense_and_decided_when_its_frame_comes() {
        let setup = setup(Clock::Lockstep, MediumMode::Relay);
        let mut brain = brain(setup.clone(), perfect(&setup));
        let now = Instant::now();
        assert!(brain.wants_sense(1) && !brain.started());
        let broadcast = brain.sense(1, sense(0, Vec2::new(-10.0, 0.0), LostSet::new(2)), now);
        assert_eq!(broadcast, state(0, -10.0));
        assert!(brain.decide(now).is_none(), "decided before the Frame");
        brain.hear_frame(1, frame(1, &[state(0, -10.0), state(1, 10.0)]));
        let command = brain.decide(now).expect("decided once the Frame came");
        assert_eq!((command.robot, brain.decided_tick()), (0, 1));
        assert!(command.velocity.x > 0.0, "toward the goal: {command:?}");
        // Decided: that tick is no longer news, the next is; nothing more to decide.
        assert!(!brain.wants_sense(1) && brain.wants_sense(2));
        assert!(brain.decide(now).is_none());
    }

    #[test]
    fn only_what_the_radio_lets_through_is_avoided() {
        let setup = setup(Clock::Lockstep, MediumMode::Relay);
        let decide = |radio: Box<dyn Radio>| {
            let mut brain = brain(setup.clone(), radio);
            brain.sense(1, sense(0, Vec2::new(-10.0, 0.0), LostSet::new(2)), Instant::now());
            // Robot 1 comes head-on at its full speed, 8 m away (within the neighbour range).
            let mut oncoming = state(1, -2.0);
            oncoming.velocity = Vec2::new(-2.0, 0.0);
            brain.hear_frame(1, frame(1, &[oncoming]));
            brain.decide(Instant::now()).unwrap().velocity
        };
        // Deaf, it heads straight for its goal at its preferred speed.
        assert_eq!(decide(Box::new(Deaf)), Vec2::new(2.0, 0.0));
        let avoiding = decide(perfect(&setup));
        assert!(
            avoiding != Vec2::new(2.0, 0.0),
            "hearing robot 1, it gives way: {avoiding}"
        );
    }

    #[test]
    fn direct_waits_for_every_live_robot_or_its_patience() {
        let setup = setup(Clock::Lockstep, MediumMode::Direct);
        let now = Instant::now();
        let mut brain = brain(setup.clone(), perfect(&setup));
        brain.sense(1, sense(0, Vec2::new(-10.0, 0.0), LostSet::new(2)), now);
        assert!(brain.decide(now).is_none(), "robot 1's State is missing");
        brain.hear_state(1, state(1, 10.0));
        assert!(brain.decide(now).is_some());
        // Robot 1 silent: decided once the patience is out, or at once if robot 1 is lost.
        brain.sense(2, sense(0, Vec2::new(-10.0, 0.0), LostSet::new(2)), now);
        assert!(brain.decide(now + DIRECT_PATIENCE / 2).is_none());
        assert!(brain.decide(now + DIRECT_PATIENCE).is_some());
        let mut lost = LostSet::new(2);
        lost.insert(1);
        brain.sense(3, sense(0, Vec2::new(-10.0, 0.0), lost), now);
        assert!(brain.decide(now).is_some());
    }

    #[test]
    fn realtime_relay_decides_at_the_frame_and_direct_at_once() {
        let setup_relay = setup(Clock::Realtime { speed: 1.0 }, MediumMode::Relay);
        let mut relay = brain(setup_relay.clone(), perfect(&setup_relay));
        relay.sense(1, sense(0, Vec2::new(-10.0, 0.0), LostSet::new(2)), Instant::now());
        assert!(relay.decide(Instant::now()).is_none());
        // A newer Sense replaces the tick not yet decided.
        assert!(relay.wants_sense(2));
        relay.sense(2, sense(0, Vec2::new(-9.5, 0.0), LostSet::new(2)), Instant::now());
        relay.hear_frame(2, frame(2, &[]));
        assert!(relay.decide(Instant::now()).is_some());
        assert_eq!(relay.decided_tick(), 2);
        let setup_direct = setup(Clock::Realtime { speed: 1.0 }, MediumMode::Direct);
        let mut direct = brain(setup_direct.clone(), perfect(&setup_direct));
        direct.sense(1, sense(0, Vec2::new(-10.0, 0.0), LostSet::new(2)), Instant::now());
        assert!(direct.decide(Instant::now()).is_some());
    }

    #[test]
    fn broadcasts_two_ticks_past_the_last_sense_mean_the_robot_was_left_out() {
        let setup = setup(Clock::Lockstep, MediumMode::Relay);
        let mut brain = brain(setup.clone(), perfect(&setup));
        brain.hear_frame(5, frame(5, &[]));
        assert!(!brain.left_out(), "not before the first Sense");
        brain.sense(1, sense(0, Vec2::new(-10.0, 0.0), LostSet::new(2)), Instant::now());
        assert!(brain.left_out());
        brain.sense(4, sense(0, Vec2::new(-10.0, 0.0), LostSet::new(2)), Instant::now());
        assert!(!brain.left_out(), "tick 5 is the next");
    }

    #[test]
    fn a_learner_of_other_controllers_is_refused() {
        use agent::fuzzy::fis_file;
        use agent::learning::{Learner, QTable, Rates, Reward};
        let templates = (
            fis_file::parse(agent::controllers::FLC1).unwrap(),
            fis_file::parse(agent::controllers::FLC2).unwrap(),
        );
        let learner = |table: QTable| Learner::new(table, Rates::default(), [true; 2], 1);
        let table = QTable::of(&templates.0, &templates.1).unwrap();
        // ORCA has no controllers to learn.
        let orca = setup(Clock::Lockstep, MediumMode::Relay);
        let error = brain(orca.clone(), perfect(&orca))
            .learn(learner(table.clone()), Reward::default())
            .unwrap_err();
        assert!(matches!(error, CannotLearn::NoControllers(0)), "{error}");
        let fuzzy = Setup {
            algorithm: Algorithm::OrcaFl,
            flc1: agent::controllers::FLC1.to_string(),
            flc2: agent::controllers::FLC2.to_string(),
            ..orca
        };
        let mut fewer = templates.0.clone();
        fewer.rules.pop();
        let other = QTable::of(&fewer, &templates.1).unwrap();
        let error = brain(fuzzy.clone(), perfect(&fuzzy))
            .learn(learner(other), Reward::default())
            .unwrap_err();
        assert!(matches!(error, CannotLearn::OtherControllers { .. }), "{error}");
        brain(fuzzy.clone(), perfect(&fuzzy))
            .learn(learner(table), Reward::default())
            .expect("a table of its controllers is taken");
    }

    #[test]
    fn a_robot_outside_the_scenario_is_refused() {
        let setup = setup(Clock::Lockstep, MediumMode::Relay);
        let error = Brain::new(2, setup.clone(), perfect(&setup)).err().unwrap();
        assert_eq!(error.to_string(), "robot 2 is not in the scenario of 2 robots");
    }
}
