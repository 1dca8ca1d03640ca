//! The messages of the swarm. Every one travels as an [`Envelope`]: a [`Header`] (protocol
//! version, run, tick, sender) and one [`Message`], postcard-encoded (see `codec`).

use std::time::Duration;

use glam::Vec2;
use serde::{Deserialize, Serialize};
use world::scenario::Scenario;
use world::sensing::Mode;
pub use world::sensing::Reading;

/// Bumped whenever an encoding changes; a receiver rejects every other version.
pub const PROTOCOL_VERSION: u16 = 11;

/// Who sent a message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Peer {
    /// The world process (physics, sensing, the medium).
    World,
    /// The agent process of robot `id` (its index in the scenario).
    Robot(u32),
    /// The observer process.
    Observer,
    /// The `swarm` launcher.
    Launcher,
    /// A host's bridge (`swarm bridge`), carrying robots `first..=last` between that host's
    /// shared memory and zenoh. It forwards its robots' messages and authors none: a message
    /// whose header names a bridge is refused everywhere.
    Bridge {
        /// Its first robot.
        first: u32,
        /// Its last robot.
        last: u32,
    },
}

impl Peer {
    /// Whether this peer speaks for robot `robot`: the robot itself, or its bridge.
    pub fn speaks_for(self, robot: u32) -> bool {
        match self {
            Peer::Robot(id) => id == robot,
            Peer::Bridge { first, last } => (first..=last).contains(&robot),
            _ => false,
        }
    }
}

impl std::fmt::Display for Peer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Peer::World => f.write_str("world"),
            Peer::Robot(id) => write!(f, "robot {id}"),
            Peer::Observer => f.write_str("observer"),
            Peer::Launcher => f.write_str("launcher"),
            Peer::Bridge { first, last } => write!(f, "the bridge of robots {first}-{last}"),
        }
    }
}

/// What every message starts with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub version: u16,
    /// The run's token (`RunId::token`): messages of other runs are rejected.
    pub run: u64,
    /// The simulation tick the message belongs to.
    pub tick: u64,
    /// Who sent it.
    pub sender: Peer,
    /// Which process of that peer: a number each process draws at random when it connects.
    /// The world drives a robot on the messages of one incarnation at a time, so that a
    /// second process claiming a robot is told apart and refused, and one that comes back
    /// after its robot was lost is known as new.
    pub incarnation: u32,
}

/// Which controller the robots run (see [`world::scenario::Algorithm`]).
pub use world::scenario::Algorithm;

/// How the world advances time.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub enum Clock {
    /// Every tick waits for every live robot: deterministic.
    #[default]
    Lockstep,
    /// Ticks follow the wall clock times `speed`; robots act on the newest data they have.
    Realtime {
        /// Simulated seconds per wall-clock second.
        speed: f32,
    },
}

/// How State broadcasts reach the other robots.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum MediumMode {
    /// The world's medium gathers a tick's broadcasts into one Frame.
    #[default]
    Relay,
    /// Every agent listens to every other agent's State itself.
    Direct,
}

/// The run as every process needs to know it: published once by the world, kept for late
/// joiners.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Setup {
    /// The scenario, resolved (robots, limits, obstacles, movers, sensing, medium, fuzzy).
    pub scenario: Scenario,
    /// The controller every robot runs.
    pub algorithm: Algorithm,
    /// FLC1 (responsibility) in MATLAB .fis text, so that agents on other machines need no
    /// files.
    pub flc1: String,
    /// FLC2 (prediction) in MATLAB .fis text.
    pub flc2: String,
    /// The clock.
    pub clock: Clock,
    /// Whether broadcasts go through the world's medium.
    pub medium: MediumMode,
    /// How robots sense themselves and the movers: with the scenario's noise, without, or by
    /// odometry and LIDAR.
    pub sensing: Mode,
}

/// A moving obstacle as a robot senses it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensedMover {
    /// Index of the mover in the scenario (its shape is in Setup).
    pub index: u32,
    /// Sensed centre (m).
    pub position: Vec2,
    /// Sensed velocity (m/s).
    pub velocity: Vec2,
}

/// What robot `robot` senses at the start of a tick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sense {
    /// The robot it is for.
    pub robot: u32,
    /// What it reads of itself.
    pub own: Reading,
    /// Moving obstacles within sensor range (none with [`Mode::Lidar`]: they are in the
    /// scan).
    pub movers: Vec<SensedMover>,
    /// Every robot declared lost so far: no broadcast will come from them.
    pub lost: LostSet,
    /// The lost robots within sensor range, ascending: stopped discs to avoid.
    pub lost_in_range: Vec<LostRobot>,
}

impl Sense {
    /// What the world's state machine sensed for one robot, as its message; `lost` is every
    /// robot lost so far.
    pub fn of(sensed: Sensed, lost: LostSet) -> Sense {
        Sense {
            robot: sensed.robot,
            own: sensed.own,
            movers: sensed
                .movers
                .into_iter()
                .map(|(index, seen)| SensedMover {
                    index,
                    position: seen.position,
                    velocity: seen.velocity,
                })
                .collect(),
            lost,
            lost_in_range: sensed
                .lost_in_range
                .into_iter()
                .map(|(robot, position)| LostRobot { robot, position })
                .collect(),
        }
    }
}

/// A set of robots as a bitmap: robot `id` is bit `id % 8` of byte `id / 8`. A thousand robots
/// take 125 bytes, whoever is in the set (a list of ids grew with every robot lost, in every
/// robot's Sense of every tick).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LostSet(Vec<u8>);

impl LostSet {
    /// The empty set for a roster of `robots`.
    pub fn new(robots: usize) -> LostSet {
        LostSet(vec![0; robots.div_ceil(8)])
    }

    /// Adds `robot` (the set grows if the roster was given too small).
    pub fn insert(&mut self, robot: u32) {
        let byte = robot as usize / 8;
        if byte >= self.0.len() {
            self.0.resize(byte + 1, 0);
        }
        self.0[byte] |= 1 << (robot % 8);
    }

    /// Whether `robot` is in the set.
    pub fn contains(&self, robot: u32) -> bool {
        self.0
            .get(robot as usize / 8)
            .is_some_and(|byte| byte & (1 << (robot % 8)) != 0)
    }

    /// The robots in the set, ascending.
    pub fn iter(&self) -> impl Iterator<Item = u32> + '_ {
        self.0.iter().enumerate().flat_map(|(index, &byte)| {
            (0..8)
                .filter(move |bit| byte & (1 << bit) != 0)
                .map(move |bit| (index * 8 + bit) as u32)
        })
    }

    /// The bitmap's length in bytes.
    pub fn byte_len(&self) -> usize {
        self.0.len()
    }
}

/// A lost robot within sensor range, as sensed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LostRobot {
    /// Its id.
    pub robot: u32,
    /// Its sensed position (m).
    pub position: Vec2,
}

/// What a robot believes of itself and broadcasts.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct State {
    /// The robot.
    pub robot: u32,
    /// Its position (m).
    pub position: Vec2,
    /// Its velocity (m/s).
    pub velocity: Vec2,
    /// Its radius (m).
    pub radius: f32,
}

/// One broadcast inside a Frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Broadcast {
    /// The tick it was sent in (earlier than the Frame's when the medium delays).
    pub sent: u64,
    /// What was sent.
    pub state: State,
}

/// A tick's broadcasts as the medium delivers them, in ascending robot order. Which of them
/// reach which robot (range, loss) is the medium's deterministic rule `medium::receives`.
/// On the wire they are grouped by cells of the plane, so that a robot can read only those
/// near it in place ([`crate::frame`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(into = "crate::frame::Layout", try_from = "crate::frame::Layout")]
pub struct Frame {
    /// The broadcasts.
    pub broadcasts: Vec<Broadcast>,
}

pub use world::simulation::Share;
use world::simulation::{Driven, Order, Sensed};

/// The velocity a robot chose for this tick, and how it came to it (for the observer's
/// diagnosis of collisions; the world passes it on in Truth).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// The robot.
    pub robot: u32,
    /// Chosen velocity (m/s); the world limits the acceleration toward it.
    pub velocity: Vec2,
    /// Whether its half-planes had no common point, so that ORCA's 3-D fallback chose.
    pub fallback: bool,
    /// Its share toward its nearest robot neighbour, if it had one.
    pub nearest: Option<Share>,
}

impl Command {
    /// A command that says only a velocity (no fallback, no share).
    pub fn velocity(robot: u32, velocity: Vec2) -> Self {
        Self {
            robot,
            velocity,
            fallback: false,
            nearest: None,
        }
    }

    /// What the world acts on: the velocity, and what the robot reported of its decision.
    pub fn order(&self) -> Order {
        Order {
            velocity: self.velocity,
            fallback: self.fallback,
            nearest: self.nearest,
        }
    }
}

impl TrueRobot {
    /// A robot of the world's state machine, as the observer is told of it.
    pub fn of(robot: &Driven) -> TrueRobot {
        TrueRobot {
            position: robot.body.position,
            velocity: robot.body.velocity,
            lost: robot.lost,
            // A lost robot's order is a bare zero (`Simulation::declare_lost`).
            commanded: robot.order.velocity,
            fallback: robot.order.fallback,
            nearest: robot.order.nearest,
            localization_error: robot.localization_error,
        }
    }
}

/// One robot's true state.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrueRobot {
    /// Position (m).
    pub position: Vec2,
    /// Velocity (m/s).
    pub velocity: Vec2,
    /// Declared lost: stopped, and no longer commanded.
    pub lost: bool,
    /// The velocity commanded for the step that led here (m/s).
    pub commanded: Vec2,
    /// Whether ORCA's 3-D fallback chose that command.
    pub fallback: bool,
    /// The robot's share toward its nearest robot neighbour in that decision.
    pub nearest: Option<Share>,
    /// How far the position the robot broadcast at the step's start was from its true one
    /// (m); `None` when the world did not see a broadcast (direct medium, or none came).
    pub localization_error: Option<f32>,
}

/// One mover's true state.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrueMover {
    /// Centre (m).
    pub position: Vec2,
    /// Velocity (m/s).
    pub velocity: Vec2,
}

/// The true state after a tick's step (tick 0: the initial state), for the observer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// Every robot, in scenario order.
    pub robots: Vec<TrueRobot>,
    /// Every mover, in scenario order.
    pub movers: Vec<TrueMover>,
    /// Messages the world has rejected so far.
    pub rejected_messages: u64,
    /// Lost robots taken back by an agent for them, so far (see `Header::incarnation`).
    pub rejoined: u64,
    /// Agent processes refused because another one drove their robot, so far.
    pub refused_claimants: u64,
    /// Commands past their robot's speed limit that the world cut to it, so far.
    pub clamped_commands: u64,
    /// Commands the world did not act on (for another tick, or not finite), so far.
    pub ignored_commands: u64,
    /// How late the Commands the world acted on came, so far.
    pub command_latency: CommandLatency,
}

/// Buckets of [`CommandLatency::ticks`]: 0 to 6 ticks late, and 7 or more.
pub const COMMAND_LATENCY_BUCKETS: usize = 8;

/// How late the Commands the world acted on came, counted once a robot and tick: a Command
/// decided on the Sense of tick t and acted on at the end of tick T is T - t ticks late. In
/// lockstep every one is 0 ticks late; in real time a slow link or a slow agent shows here.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CommandLatency {
    /// `ticks[k]`: Commands k ticks late (the last bucket: that many or more).
    pub ticks: [u64; COMMAND_LATENCY_BUCKETS],
    /// Ticks of a robot awaited (live, sensed) for which no new Command came.
    pub none: u64,
}

impl CommandLatency {
    /// Counts a Command decided for tick `of` and acted on at `tick`.
    pub fn count(&mut self, of: u64, tick: u64) {
        let late = usize::try_from(tick.saturating_sub(of)).unwrap_or(usize::MAX);
        self.ticks[late.min(COMMAND_LATENCY_BUCKETS - 1)] += 1;
    }

    /// Commands counted, and robot-ticks without one.
    pub fn total(&self) -> u64 {
        // Saturating: the counts come off the wire.
        self.ticks
            .iter()
            .fold(self.none, |sum, count| sum.saturating_add(*count))
    }
}

/// An agent's word that it is there to drive its robot: said until the first Sense comes
/// (the world waits for every robot's before the first tick), and again by an agent that
/// sees the run go on without it (its robot was lost; the world gives it back).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Ready {
    /// The robot.
    pub robot: u32,
}

/// What a Control message asks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ControlKind {
    /// The run is over (completed or stopped); finish up and report.
    Stop,
    /// The world is still there: sent every [`WORLD_HEARTBEAT`] while it waits, so that a
    /// world that says nothing for long can be told gone, whatever the transport.
    Alive,
    /// The world refuses this process as the agent of `robot`: another one (of another
    /// incarnation) drives it. The process so named ends with an error; others ignore it.
    Refused {
        /// The robot claimed.
        robot: u32,
        /// The refused process's incarnation.
        incarnation: u32,
    },
}

/// How often the world says it is still there while it waits ([`ControlKind::Alive`]). Those
/// who listen should allow many times as long (a world starved of CPU for a while, or held
/// in a long drain, is not gone).
pub const WORLD_HEARTBEAT: Duration = Duration::from_secs(1);

/// Run control, with a reason for the logs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Control {
    /// What is asked.
    pub kind: ControlKind,
    /// Why, in words: at most [`MAX_REASON`] bytes.
    pub reason: String,
}

/// The longest reason a Control may give (bytes): Control travels in fixed-size samples.
pub const MAX_REASON: usize = 1024;

impl Control {
    /// `kind`, with `reason` cut to [`MAX_REASON`] bytes (at a character boundary) if longer:
    /// a Stop must go out whatever the error it tells of.
    pub fn new(kind: ControlKind, reason: impl Into<String>) -> Self {
        let mut reason = reason.into();
        if reason.len() > MAX_REASON {
            let mut end = MAX_REASON - '…'.len_utf8();
            while !reason.is_char_boundary(end) {
                end -= 1;
            }
            reason.truncate(end);
            reason.push('…');
        }
        Control { kind, reason }
    }
}

/// Any message.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// See [`Setup`].
    Setup(Box<Setup>),
    /// See [`Sense`].
    Sense(Sense),
    /// See [`State`].
    State(State),
    /// See [`Frame`].
    Frame(Frame),
    /// See [`Command`].
    Command(Command),
    /// See [`Truth`].
    Truth(Truth),
    /// See [`Control`].
    Control(Control),
    /// See [`Ready`].
    Ready(Ready),
}

impl Message {
    /// The message's kind, for errors and counters.
    pub fn kind(&self) -> MessageKind {
        match self {
            Message::Setup(_) => MessageKind::Setup,
            Message::Sense(_) => MessageKind::Sense,
            Message::State(_) => MessageKind::State,
            Message::Frame(_) => MessageKind::Frame,
            Message::Command(_) => MessageKind::Command,
            Message::Truth(_) => MessageKind::Truth,
            Message::Control(_) => MessageKind::Control,
            Message::Ready(_) => MessageKind::Ready,
        }
    }

    /// The robot a robot's message is of (State, Command, Ready), which only that robot may
    /// send; `None` for the others.
    pub fn own_robot(&self) -> Option<u32> {
        match self {
            Message::State(state) => Some(state.robot),
            Message::Command(command) => Some(command.robot),
            Message::Ready(ready) => Some(ready.robot),
            Message::Setup(_) | Message::Sense(_) | Message::Frame(_) | Message::Truth(_) | Message::Control(_) => None,
        }
    }
}

/// The kinds of message; how each travels is its row of [`crate::route::ROUTES`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum MessageKind {
    /// Setup.
    Setup,
    /// Sense.
    Sense,
    /// State.
    State,
    /// Frame.
    Frame,
    /// Command.
    Command,
    /// Truth.
    Truth,
    /// Control.
    Control,
    /// Ready.
    Ready,
}

impl MessageKind {
    /// The lower-case name used in key expressions and logs.
    pub fn name(self) -> &'static str {
        crate::route::route(self).name
    }
}

/// A header and a message: what goes on the wire.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    /// Version, run, tick, sender.
    pub header: Header,
    /// The message.
    pub message: Message,
}
