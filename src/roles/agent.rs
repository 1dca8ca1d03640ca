//! The agent process: one robot. It knows the run from Setup, itself from Sense, and its
//! neighbours only from their State broadcasts (through the medium's Frame, or directly);
//! it decides with `agent::decide` and sends its Command. A thin shell.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use agent::decide::{Decider, PerceivedMover, Rules};
use agent::estimator::{KalmanConfig, KalmanTrack, NeighborEstimator};
use agent::orca::{NearestNeighbors, Neighbor, ObstacleSet};
use agent::policy::{Motion, Policy};
use glam::Vec2;
use proto::message::{Clock, Command, ControlKind, MediumMode, Message, Peer, Sense, Setup, Share, State};
use proto::{Sizing, Subscription, Topic};
use world::physics::Body;

use crate::link::{Link, WorldWatch};
use crate::options::LinkArgs;

/// How long an agent waits for the run's Setup.
pub const SETUP_PATIENCE: Duration = Duration::from_secs(120);

/// How soon an agent first repeats that it is ready, until the first Sense comes; each repeat
/// waits twice as long as the last, up to [`HELLO_AT_MOST`]: a thousand agents saying hello
/// twice a second kept a world short of CPU busy reading hellos.
const HELLO_FIRST: Duration = Duration::from_millis(500);

/// The longest an agent waits between two hellos.
const HELLO_AT_MOST: Duration = Duration::from_secs(4);

/// Once ticking, how often an agent that sees the run tick on without it (broadcasts of two
/// ticks past its last Sense) says it is ready again: its robot was lost (the agent was
/// stalled, or its link down), and the world gives a lost robot back to whoever says so.
const REJOIN_HELLO: Duration = Duration::from_secs(1);

/// How long a refused agent goes on asking before it gives up with an error: restarted at
/// once after a crash, it may be refused until the world learns its predecessor is gone.
const REFUSAL_PATIENCE: Duration = Duration::from_secs(5);

/// Direct medium, lockstep: how long to wait for the other robots' States of a tick.
const DIRECT_PATIENCE: Duration = Duration::from_secs(2);

/// Robots within this many neighbour distances are tracked by the estimator.
const TRACKING_REACH: f32 = 2.0;

/// A track not updated for this many ticks is dropped (the robot went out of reach).
const FORGET_AFTER_TICKS: u64 = 20;

/// Ticks of broadcasts kept (for the medium's delay).
const KEPT_TICKS: u64 = 64;

/// How the agent's run ended.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// Ticks it decided.
    pub decided: u64,
    /// Messages it rejected.
    pub rejected: u64,
    /// Why it stopped.
    pub reason: String,
}

/// Connects robot `id` to the run the arguments name, and drives it until the world says stop.
pub fn run(id: u32, link_args: &LinkArgs, sizing: Sizing) -> Result<Outcome, String> {
    let link = Link::connect(link_args, Peer::Robot(id), sizing)?;
    drive(id, link, sizing.direct, link_args.world_silence())
}

/// Drives robot `id` over `link` (laid out for the direct medium if `direct`) until the world
/// says stop, or has been silent for longer than `world_silence` allows (see [`WorldWatch`]).
pub fn drive(id: u32, mut link: Link, direct: bool, world_silence: Duration) -> Result<Outcome, String> {
    let setup_subscriber = link.subscribe(Subscription::Setup)?;
    let control = link.subscribe(Subscription::Control)?;
    let setup = wait_for_setup(&mut link, setup_subscriber, control)?;
    // One Setup a run: on ipc every later joiner would wake this agent otherwise.
    link.unsubscribe(setup_subscriber)?;
    let Some(setup) = setup else {
        return Ok(Outcome {
            decided: 0,
            rejected: link.rejected(),
            reason: "stopped before the run began".into(),
        });
    };
    let scenario = &setup.scenario;
    let spec = *scenario
        .robots
        .get(id as usize)
        .ok_or_else(|| format!("robot {id} is not in the scenario of {} robots", scenario.robots.len()))?;
    link.set_roster(scenario);
    if (setup.medium == MediumMode::Direct) != direct {
        // The transport lays out its services by the medium (ipc puts Commands elsewhere for
        // a direct run): a mismatch would never reach the world.
        let (medium, flag) = match setup.medium {
            MediumMode::Direct => ("direct", "with"),
            MediumMode::Relay => ("relay", "without"),
        };
        return Err(format!(
            "this run's medium is {medium}: start the agent {flag} --direct"
        ));
    }
    // The robust presets arrive already applied to the scenario's settings.
    let policy = if setup.algorithm.uses_fuzzy() {
        Policy::OrcaFl(
            agent::controllers::orca_fl_from_texts(&setup.flc1, &setup.flc2, &scenario.fuzzy, scenario.sensing.range)
                .map_err(|error| error.to_string())?,
        )
    } else {
        Policy::Orca
    };
    let sense = link.subscribe(Subscription::Sense(id))?;
    let broadcasts = match setup.medium {
        MediumMode::Relay => link.subscribe(Subscription::Frame)?,
        MediumMode::Direct => link.subscribe(Subscription::States)?,
    };
    let state_publisher = link.advertise(Topic::State(id))?;
    let command_publisher = link.advertise(Topic::Command(id))?;

    let mut robot = Robot {
        id,
        spec,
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
        setup: setup.clone(),
    };

    let mut last_hello = None::<Instant>;
    let mut hello_every = HELLO_FIRST;
    let mut started = false;
    // The tick being worked on: sensed, believed and broadcast, not yet decided.
    let mut current: Option<Current> = None;
    let mut decided_tick = 0;
    let mut decided = 0;
    let lockstep = setup.clock == Clock::Lockstep;
    // The Setup came from the world just now.
    let mut world_watch = WorldWatch::new(world_silence);
    let incarnation = link.incarnation();
    // The newest tick of any broadcast heard, and of this robot's last Sense.
    let mut newest_broadcast = 0u64;
    let mut last_sensed = 0u64;
    let mut first_refused = None::<Instant>;
    let mut last_refused = Instant::now();
    loop {
        let left_out = started && newest_broadcast > last_sensed.saturating_add(1);
        let again = left_out || first_refused.is_some();
        let rejoin = again && last_hello.is_none_or(|at| at.elapsed() >= REJOIN_HELLO);
        if rejoin || (!started && last_hello.is_none_or(|at| at.elapsed() >= hello_every)) {
            // Ready: a Command of tick 0. Repeated until the world starts, in case the world's
            // subscription was not connected yet.
            link.send(
                command_publisher,
                0,
                &Message::Command(Command::velocity(id, Vec2::ZERO)),
            )?;
            if last_hello.is_some() {
                hello_every = (hello_every * 2).min(HELLO_AT_MOST);
            }
            last_hello = Some(Instant::now());
        }
        if link.wait(Duration::from_millis(500)).is_err() {
            return Ok(Outcome {
                decided,
                rejected: link.rejected(),
                reason: "interrupted".into(),
            });
        }
        let mut stop = None;
        let mut refused = false;
        let mut world_spoke = false;
        link.receive(control, |envelope| {
            world_spoke |= envelope.header.sender == Peer::World;
            if let Message::Control(control) = envelope.message {
                if control.kind.ends_run() {
                    stop = Some(control.reason);
                } else if control.kind == (ControlKind::Refused { robot: id, incarnation })
                    && envelope.header.sender == Peer::World
                {
                    refused = true;
                }
            }
        })?;
        if refused {
            first_refused.get_or_insert_with(Instant::now);
            last_refused = Instant::now();
        } else if last_refused.elapsed() >= 3 * REJOIN_HELLO {
            // No longer refused, though still asking: the robot is this process's now.
            first_refused = None;
        }
        if first_refused.is_some_and(|at| at.elapsed() >= REFUSAL_PATIENCE) {
            return Err(format!(
                "the world refused this process as robot {id}'s agent: another agent process drives robot {id} \
                 (one process per robot; a robot is given to a new process only once it is lost or its process gone)"
            ));
        }
        if let Some(reason) = stop {
            return Ok(Outcome {
                decided,
                rejected: link.rejected(),
                reason,
            });
        }
        let mut newest: Option<(u64, Sense)> = None;
        link.receive(sense, |envelope| {
            if let Message::Sense(sensed) = envelope.message
                && envelope.header.tick > decided_tick
                && current
                    .as_ref()
                    .is_none_or(|current: &Current| envelope.header.tick > current.tick)
                && newest.as_ref().is_none_or(|(tick, _)| envelope.header.tick > *tick)
            {
                newest = Some((envelope.header.tick, sensed));
            }
        })?;
        if let Some(gone) = world_watch.silent_too_long(world_spoke || newest.is_some(), started) {
            return Err(gone);
        }
        if let Some((tick, sensed)) = newest {
            // A new tick: believe and broadcast once (a newer Sense replaces a tick not yet
            // decided, in realtime).
            started = true;
            last_sensed = tick;
            let own = robot.believe(tick, &sensed);
            robot.last_position = own.position;
            link.send(
                state_publisher,
                tick,
                &Message::State(State {
                    robot: id,
                    position: own.position,
                    velocity: own.velocity,
                    radius: spec.params.radius,
                }),
            )?;
            current = Some(Current {
                tick,
                sensed,
                own,
                since: Instant::now(),
            });
        }
        let (heard, here, reach_sq) = (&mut robot.heard, robot.last_position, robot.kept_reach_sq);
        link.receive(broadcasts, |envelope| {
            let tick = envelope.header.tick;
            newest_broadcast = newest_broadcast.max(tick);
            match envelope.message {
                Message::Frame(frame) => {
                    // The Frame came, even if empty.
                    heard.entry(tick).or_default();
                    // Only robots that can matter are kept: with hundreds of robots, keeping
                    // every broadcast of the Frame was most of an agent's time.
                    for broadcast in frame.broadcasts {
                        if broadcast.state.position.distance_squared(here) <= reach_sq {
                            heard
                                .entry(broadcast.sent)
                                .or_default()
                                .insert(broadcast.state.robot, broadcast.state);
                        }
                    }
                }
                Message::State(state) => {
                    heard.entry(tick).or_default().insert(state.robot, state);
                }
                _ => {}
            }
        })?;
        let Some(Current {
            tick,
            sensed,
            own,
            since,
        }) = current.take()
        else {
            continue;
        };
        let ready = if lockstep {
            robot.has_all_broadcasts(tick, &sensed, since)
        } else {
            // Realtime relay: decide when this tick's Frame comes; direct: at once.
            setup.medium == MediumMode::Direct || robot.heard.contains_key(&tick)
        };
        if !ready {
            current = Some(Current {
                tick,
                sensed,
                own,
                since,
            });
            continue;
        }
        let command = robot.decide(tick, own, &sensed);
        link.send(command_publisher, tick, &Message::Command(command))?;
        decided_tick = tick;
        decided += 1;
        robot.forget_before(tick.saturating_sub(KEPT_TICKS));
    }
}

/// A tick sensed and broadcast, waiting for its neighbours' broadcasts.
struct Current {
    tick: u64,
    sensed: Sense,
    own: Body,
    since: Instant,
}

fn wait_for_setup(
    link: &mut Link,
    setup_subscriber: proto::SubscriberId,
    control: proto::SubscriberId,
) -> Result<Option<Setup>, String> {
    let deadline = Instant::now() + SETUP_PATIENCE;
    loop {
        let mut setup = None;
        link.receive(setup_subscriber, |envelope| {
            if let Message::Setup(received) = envelope.message {
                setup = Some(*received);
            }
        })?;
        if setup.is_some() {
            return Ok(setup);
        }
        let mut stopped = false;
        link.receive(control, |envelope| {
            stopped |= matches!(&envelope.message, Message::Control(control) if control.kind.ends_run());
        })?;
        if stopped {
            return Ok(None);
        }
        if Instant::now() >= deadline {
            return Err(format!(
                "no Setup within {SETUP_PATIENCE:?}: is the world running with this run id?"
            ));
        }
        link.wait(Duration::from_millis(200))
            .map_err(|error| error.to_string())?;
    }
}

/// How far from itself a robot keeps relayed broadcasts: the tracking reach, plus what it and
/// the other robot can move (both at the fastest robot's speed) while a broadcast is delayed,
/// plus a step of slack. A noisy own position errs by centimetres; this errs by metres.
fn kept_reach(id: usize, scenario: &world::scenario::Scenario) -> f32 {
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
fn tracking_reach(id: usize, scenario: &world::scenario::Scenario) -> f32 {
    (TRACKING_REACH * scenario.neighbor_limits(id).0).max(scenario.widest_neighbor_reach())
}

struct Robot {
    id: u32,
    spec: world::scenario::RobotSpec,
    setup: Setup,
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
    heard: BTreeMap<u64, BTreeMap<u32, State>>,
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
}

impl Robot {
    /// What the robot believes of itself: the reading itself when sensing is ideal, else the
    /// reading filtered (constant-acceleration Kalman).
    fn believe(&mut self, tick: u64, sensed: &Sense) -> Body {
        let reading = Body {
            position: sensed.position,
            velocity: sensed.velocity,
        };
        if self.setup.ideal_sensing {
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

    /// The tick whose broadcasts the robot uses at `tick` (the medium's delay).
    fn heard_tick(&self, tick: u64) -> u64 {
        tick.saturating_sub(u64::from(self.setup.scenario.medium.delay_ticks))
            .max(1)
    }

    /// Lockstep: whether the broadcasts of the tick are all in (relay: the Frame came;
    /// direct: every live robot's State, or the patience ran out).
    fn has_all_broadcasts(&self, tick: u64, sensed: &Sense, since: Instant) -> bool {
        let wanted = self.heard_tick(tick);
        match self.setup.medium {
            MediumMode::Relay => self.heard.contains_key(&tick) || wanted < tick,
            MediumMode::Direct => {
                if since.elapsed() >= DIRECT_PATIENCE {
                    return true;
                }
                let heard = self.heard.get(&wanted);
                let robots = self.setup.scenario.robots.len() as u32;
                (0..robots).all(|robot| {
                    robot == self.id || sensed.lost.contains(robot) || heard.is_some_and(|h| h.contains_key(&robot))
                })
            }
        }
    }

    fn forget_before(&mut self, tick: u64) {
        self.heard = self.heard.split_off(&tick);
    }

    /// The robot's Command for `tick`: its velocity, and what it reports of its decision.
    fn decide(&mut self, tick: u64, own: Body, sensed: &Sense) -> Command {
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
            for state in states.values() {
                if state.robot != self.id
                    && (own.position - state.position).length_squared() <= tracked_sq
                    && proto::medium::receives(
                        &scenario.medium,
                        scenario.seed,
                        heard_tick,
                        state.robot,
                        self.id,
                        state.position,
                        own.position,
                    )
                {
                    self.candidates.push(*state);
                }
            }
        }
        // Track the candidates (within twice the neighbour distance), so that a robot's
        // acceleration is known by the time it becomes a neighbour; farther ones cost filter
        // updates for nothing (with 100 robots they were most of an agent's time).
        if !self.setup.ideal_sensing {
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
        let from_broadcasts = self.setup.ideal_sensing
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
        let position_sigma = self
            .own_track
            .as_ref()
            .map_or(0.0, |track| track.position_std().max_element());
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
        let sensed_sigma = if self.setup.ideal_sensing {
            0.0
        } else {
            scenario.sensing.position_sigma
        };
        let movers = sensed
            .movers
            .iter()
            .filter_map(|mover| {
                let shape = &scenario.movers.get(mover.index as usize)?.shape;
                Some(PerceivedMover {
                    position: mover.position,
                    velocity: mover.velocity,
                    radius: shape.bounding_radius(),
                    position_sigma: sensed_sigma,
                })
            })
            .chain(sensed.lost_in_range.iter().filter_map(|lost| {
                Some(PerceivedMover {
                    position: lost.position,
                    velocity: Vec2::ZERO,
                    radius: scenario.robots.get(lost.robot as usize)?.params.radius,
                    position_sigma: sensed_sigma,
                })
            }));
        let choice = self.decider.decide(
            &self.spec,
            &self.rules,
            &self.obstacles,
            own,
            &own_motion,
            &self.neighbors,
            &self.motions,
            movers,
            &self.policy,
        );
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
