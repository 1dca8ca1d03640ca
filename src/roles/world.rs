//! The world process: the run's clock and its medium, over `world::simulation` (the robots' true
//! states, their orders, sensing, who is lost) and `world::presence` (which agent process drives
//! which robot, which are gone). What is here is what needs the link and the wall clock: waiting
//! for the robots within a tick, asking the transport who departed, the Stop, the heartbeat.

use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};

use proto::message::{
    Broadcast, Clock, Command, Control, ControlKind, Frame, LostSet, MediumMode, Message, Peer, Sense, Setup, State,
    TrueMover, TrueRobot, Truth, WORLD_HEARTBEAT,
};
use proto::transport::WaitError;
use proto::{PublisherId, Sizing, SubscriberId, Subscription, Topic};
use world::presence::{Presence, Verdict};
use world::simulation::{self, Event, Simulation};

use crate::link::{Link, LinkError};
use crate::options::{ArgsError, LinkArgs, RunArgs, SensingArg};

/// While waiting within a tick, how often to look for robots whose process is gone.
const DEPARTURE_CHECK: Duration = Duration::from_millis(500);

/// After the Stop, how long the world stays at most for its robots and observer to leave: a
/// transport may drop what a departed publisher sent and was not read yet (iceoryx2 does), so
/// the world keeps its publishers, and repeats the Stop, until they are gone. Longer than the
/// observer waits for Truth still under way, so that a lagging observer reads it all.
const STOP_LINGER: Duration = Duration::from_secs(6);

/// How often the Stop is repeated while lingering.
const STOP_REPEAT: Duration = Duration::from_millis(250);

/// The world's exit status when every robot was lost: the run ended, but nothing was left of it.
pub const EVERY_ROBOT_LOST_EXIT: u8 = 3;

/// Why the world could not run, or stopped.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// The run's arguments are wrong.
    #[error(transparent)]
    Args(#[from] ArgsError),
    /// The fuzzy controllers do not load.
    #[error("the fuzzy controllers: {0}")]
    Controllers(#[from] agent::controllers::LoadError),
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// Waiting on the link failed, or was interrupted.
    #[error(transparent)]
    Wait(#[from] WaitError),
    /// No robot said it was ready in time.
    #[error("no robot joined within {0:?}")]
    NoneJoined(Duration),
}

/// Why a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ending {
    /// Every live robot was at its goal (and at least one robot was live).
    AllArrived,
    /// `max_steps` was reached.
    MaxSteps,
    /// Every robot was declared lost.
    AllLost,
}

impl Ending {
    /// The reason the Stop gives.
    pub fn reason(self) -> &'static str {
        match self {
            Ending::AllArrived => "every robot arrived",
            Ending::MaxSteps => "max_steps reached",
            Ending::AllLost => "every robot was lost",
        }
    }
}

/// How the run ended.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// Steps taken.
    pub steps: u64,
    /// Why it ended.
    pub ending: Ending,
    /// Robots declared lost, ascending.
    pub lost: Vec<u32>,
    /// Messages rejected by the world.
    pub rejected: u64,
}

/// What came up from the robots during one tick, by robot.
#[derive(Default)]
struct Uplink {
    states: BTreeMap<u32, State>,
    commands: BTreeMap<u32, Command>,
    ready: BTreeSet<u32>,
}

/// Which of the uplink's kinds a tick waits for.
#[derive(Clone, Copy)]
enum Wanted {
    States,
    Commands,
}

struct World {
    link: Link,
    simulation: Simulation,
    clock: Clock,
    sense: PublisherId,
    frame: Option<PublisherId>,
    truth: PublisherId,
    control: PublisherId,
    states: Option<SubscriberId>,
    commands: SubscriberId,
    readys: SubscriberId,
    tick_timeout: Duration,
    /// Every peer the transport has reported gone.
    gone: BTreeSet<Peer>,
    /// When the world last said something every agent and the observer hear (a tick, while no
    /// robot is lost, or a heartbeat): a heartbeat is due [`WORLD_HEARTBEAT`] after it.
    last_spoke: Instant,
    /// Which agent process drives each robot, which the transport reported gone.
    presence: Presence,
}

/// The transport's layout for the run `args` describe.
pub fn sizing(args: &RunArgs) -> Result<Sizing, ArgsError> {
    Ok(Sizing {
        direct: args.medium() == MediumMode::Direct,
        ..Sizing::new(args.scenario()?.robots.len())
    })
}

/// Connects the world to the run the link arguments name, and runs it until it ends.
pub fn run(args: &RunArgs, link_args: &LinkArgs) -> Result<Outcome, WorldError> {
    let link = Link::connect(link_args, Peer::World, sizing(args)?)?;
    serve(args, link)
}

/// Runs the world over `link` until the run ends, then tells everyone to stop.
pub fn serve(args: &RunArgs, mut link: Link) -> Result<Outcome, WorldError> {
    let scenario = args.scenario()?;
    let (flc1, flc2) = agent::controllers::texts(&scenario.fuzzy)?;
    let medium = args.medium();
    link.set_roster(&scenario);
    let commands = link.subscribe(Subscription::Commands)?;
    let readys = link.subscribe(Subscription::Readys)?;
    let states = match medium {
        MediumMode::Relay => Some(link.subscribe(Subscription::States)?),
        MediumMode::Direct => None,
    };
    let setup_publisher = link.advertise(Topic::Setup)?;
    let sense = link.advertise(Topic::Senses)?;
    let frame = match medium {
        MediumMode::Relay => Some(link.advertise(Topic::Frame)?),
        MediumMode::Direct => None,
    };
    let truth = link.advertise(Topic::Truth)?;
    let control = link.advertise(Topic::Control)?;
    let setup = Setup {
        scenario: scenario.clone(),
        algorithm: args.algorithm.into(),
        flc1,
        flc2,
        clock: args.clock(),
        medium,
        ideal_sensing: args.sensing == SensingArg::Ideal,
    };
    link.send(setup_publisher, 0, &Message::Setup(Box::new(setup)))?;

    let robot_count = scenario.robots.len();
    let mut world = World {
        simulation: Simulation::new(&scenario, args.sensing == SensingArg::Ideal),
        clock: args.clock(),
        link,
        sense,
        frame,
        truth,
        control,
        states,
        commands,
        readys,
        tick_timeout: Duration::from_millis(args.tick_timeout_ms.max(1)),
        gone: BTreeSet::new(),
        last_spoke: Instant::now(),
        presence: Presence::new(robot_count),
    };
    let result = world.run(Duration::from_millis(args.join_timeout_ms));
    // Whatever happened, tell everyone to stop, so that no agent waits forever.
    let reason = match &result {
        Ok(outcome) => outcome.ending.reason().to_string(),
        Err(error) => format!("the world failed: {error}"),
    };
    let last_tick = result.as_ref().map_or(0, |outcome| outcome.steps);
    world.stop(last_tick, &reason);
    result
}

impl World {
    /// Sends the Stop and stays until the live robots and the observer have left (or
    /// [`STOP_LINGER`]), repeating it for anyone who missed it.
    fn stop(&mut self, last_tick: u64, reason: &str) {
        let stop = Message::Control(Control {
            kind: ControlKind::Stop,
            reason: reason.to_string(),
        });
        // Messages are read and dropped from now on, and claim nothing.
        self.presence.close();
        let deadline = Instant::now() + STOP_LINGER;
        let mut listeners: Vec<Peer> = self.simulation.live().map(|id| Peer::Robot(id as u32)).collect();
        listeners.push(Peer::Observer);
        loop {
            let _ = self.link.send(self.control, last_tick, &stop);
            let repeat = Instant::now() + STOP_REPEAT;
            while Instant::now() < repeat.min(deadline) {
                // Late commands and states are of no use now; left unread, they would make
                // every wait return at once and this loop spin.
                let _ = self.receive_uplink(u64::MAX, false, &mut Uplink::default());
                if self.link.wait(Duration::from_millis(20)).is_err() {
                    // Interrupted: every wait returns at once from now on.
                    std::thread::sleep(Duration::from_millis(20));
                }
                self.departed();
                listeners.retain(|peer| !self.gone.contains(peer));
                if listeners.is_empty() {
                    return;
                }
            }
            if Instant::now() >= deadline {
                tracing::debug!("stopping with {} peers still there: {listeners:?}", listeners.len());
                return;
            }
        }
    }

    fn run(&mut self, join_timeout: Duration) -> Result<Outcome, WorldError> {
        self.join(join_timeout)?;
        self.publish_truth(0)?;
        let mut tick = 0;
        let ending = loop {
            if self.simulation.live().next().is_none() {
                break Ending::AllLost;
            }
            if self.simulation.all_arrived() {
                break Ending::AllArrived;
            }
            if tick >= self.simulation.scenario().max_steps {
                break Ending::MaxSteps;
            }
            tick += 1;
            match self.clock {
                Clock::Lockstep => self.lockstep_tick(tick)?,
                Clock::Realtime { speed } => self.realtime_tick(tick, speed)?,
            }
            self.simulation.integrate();
            self.publish_truth(tick)?;
        };
        if ending == Ending::AllLost {
            tracing::warn!("every robot was lost by tick {tick}: the run ends");
        }
        Ok(Outcome {
            steps: tick,
            ending,
            lost: self.simulation.lost().map(|id| id as u32).collect(),
            rejected: self.link.rejected(),
        })
    }

    /// Waits until every robot has said it is Ready; the ones that do not within `timeout`
    /// start lost.
    fn join(&mut self, timeout: Duration) -> Result<(), WorldError> {
        let deadline = Instant::now() + timeout;
        let mut joined = vec![false; self.simulation.robots().len()];
        while joined.contains(&false) && Instant::now() < deadline {
            self.wait(Duration::from_millis(100))?;
            let mut hellos = Uplink::default();
            self.receive_uplink(0, true, &mut hellos)?;
            for &id in &hellos.ready {
                if let Some(joined) = joined.get_mut(id as usize) {
                    *joined = true;
                }
            }
        }
        for (id, _) in joined.iter().enumerate().filter(|(_, joined)| !**joined) {
            tracing::warn!("robot {id} did not join within {timeout:?}: lost");
            self.simulation.declare_lost(id);
        }
        if self.simulation.live().next().is_none() {
            return Err(WorldError::NoneJoined(timeout));
        }
        // Who is there now: departures are told against this (and one seen already counts).
        self.note_departures(Instant::now());
        Ok(())
    }

    /// Waits for the robots, saying now and then that the world is still there.
    fn wait(&mut self, timeout: Duration) -> Result<(), WorldError> {
        self.heartbeat_if_due();
        let next_heartbeat = WORLD_HEARTBEAT.saturating_sub(self.last_spoke.elapsed());
        Ok(self.link.wait(timeout.min(next_heartbeat))?)
    }

    /// Says the world is still there if it has said nothing to everyone for a while.
    fn heartbeat_if_due(&mut self) {
        if self.last_spoke.elapsed() >= WORLD_HEARTBEAT {
            self.last_spoke = Instant::now();
            let alive = Message::Control(Control {
                kind: ControlKind::Alive,
                reason: String::new(),
            });
            // Only a heartbeat: if it cannot go out now, the next one may.
            if let Err(error) = self.link.send(self.control, 0, &alive) {
                tracing::debug!("cannot say the world is still there: {error}");
            }
        }
    }

    fn send_senses(&mut self, tick: u64) -> Result<(), WorldError> {
        let mut lost = LostSet::new(self.simulation.robots().len());
        for id in self.simulation.lost() {
            lost.insert(id as u32);
        }
        let senses: Vec<(u32, Message)> = self
            .simulation
            .sense()
            .into_iter()
            .map(|sensed| (sensed.robot, Message::Sense(Sense::of(sensed, lost.clone()))))
            .collect();
        self.link
            .send_batch(self.sense, tick, self.simulation.robots().len(), &senses)?;
        // Ticking is saying it is alive (the observer gets the tick's Truth): no heartbeat
        // wakes the agents while ticks come. Except that a lost robot's agent, which may still
        // be there, gets no Sense: then the heartbeat goes on.
        if self.simulation.lost().next().is_none() {
            self.last_spoke = Instant::now();
        }
        // A tick that never waits must still say it.
        self.heartbeat_if_due();
        Ok(())
    }

    /// Reads what came up from the robots during `tick`, Readys, States and Commands all:
    /// whichever a tick waits for, the others are read too, so that they neither wait unread
    /// (making every wait return at once) nor are lost (with a delayed medium a robot decides
    /// on older broadcasts, and its Command may come before the Frame went out). `exact`
    /// (lockstep): only messages of `tick` itself; else (realtime, where late is still news)
    /// any up to it. A Command for another tick is ignored and counted.
    fn receive_uplink(&mut self, tick: u64, exact: bool, uplink: &mut Uplink) -> Result<(), WorldError> {
        // Ticks begin at 1: nothing is of tick 0.
        let wanted = |of: u64| of != 0 && if exact { of == tick } else { of <= tick };
        // Read first, then judged by who sent them (the claims need the world).
        let mut readys = Vec::new();
        self.link.receive(self.readys, |envelope| {
            if let Message::Ready(ready) = envelope.message {
                readys.push((envelope.header.incarnation, ready.robot));
            }
        })?;
        let mut states = Vec::new();
        if let Some(subscriber) = self.states {
            self.link.receive(subscriber, |envelope| {
                if let Message::State(state) = envelope.message {
                    states.push((envelope.header.incarnation, envelope.header.tick, state));
                }
            })?;
        }
        let mut commands = Vec::new();
        self.link.receive(self.commands, |envelope| {
            if let Message::Command(command) = envelope.message {
                commands.push((envelope.header.incarnation, envelope.header.tick, command));
            }
        })?;
        // Only what is news claims a robot: a Ready (before the start, and again from an agent
        // that hears no Sense), or a message of the tick under way. A robot's stale messages
        // do not take it back.
        for (incarnation, robot) in readys {
            if self.admit(robot, incarnation) {
                uplink.ready.insert(robot);
            }
        }
        for (incarnation, of, state) in states {
            if wanted(of) && self.admit(state.robot, incarnation) {
                uplink.states.insert(state.robot, state);
            }
        }
        let mut ignored = 0;
        for (incarnation, of, command) in commands {
            if !wanted(of) {
                ignored += 1;
                tracing::debug!(
                    "ignored a Command of robot {} for tick {of} at tick {tick}",
                    command.robot
                );
                continue;
            }
            if self.admit(command.robot, incarnation) {
                uplink.commands.insert(command.robot, command);
            }
        }
        if ignored > 0 && self.simulation.ignored_orders() == 0 {
            tracing::warn!("ignored a Command for another tick than {tick} (counted in the report)");
        }
        self.simulation.count_ignored(ignored);
        Ok(())
    }

    /// Whether a message of `robot` from the agent process `incarnation` is to be acted on
    /// (see `world::presence`): a lost robot is taken back by whoever comes for it, and a
    /// second process claiming a driven robot is told it is refused.
    fn admit(&mut self, robot: u32, incarnation: u32) -> bool {
        let id = robot as usize;
        let Some(lost) = self.simulation.robots().get(id).map(|robot| robot.lost) else {
            return false;
        };
        if self.presence.should_look(id, incarnation, lost) {
            // A new process for a live robot: restarted at once after a crash, its
            // predecessor may be gone already though not yet seen to be. Look before refusing.
            self.note_departures(Instant::now());
        }
        let tell = match self.presence.admit(id, incarnation, lost, Instant::now()) {
            Verdict::Act => return true,
            Verdict::Reclaimed => {
                self.simulation.reclaim(id);
                tracing::warn!(
                    "robot {id} is taken back by an agent (process {incarnation:08x}): it goes on from where it stopped"
                );
                return true;
            }
            Verdict::Refused { tell } => {
                let driver = self.presence.driver(id).unwrap_or_default();
                tracing::warn!(
                    "refused a second agent process for robot {id} ({incarnation:08x}): process {driver:08x} drives it"
                );
                tell
            }
            Verdict::Ignored { tell } => tell,
        };
        if tell {
            let refusal = Message::Control(Control {
                kind: ControlKind::Refused {
                    robot: id as u32,
                    incarnation,
                },
                reason: format!("robot {id} is driven by another agent process"),
            });
            if let Err(error) = self.link.send(self.control, 0, &refusal) {
                tracing::warn!("cannot tell a refused agent of robot {id}: {error}");
            }
        }
        false
    }

    /// Reads the uplink until every live robot's message of `tick` of the `wanted` kind came
    /// or the tick's timeout passed.
    fn gather(&mut self, tick: u64, uplink: &mut Uplink, wanted: Wanted) -> Result<(), WorldError> {
        let deadline = Instant::now() + self.tick_timeout;
        let mut next_departure_check = Instant::now() + DEPARTURE_CHECK;
        loop {
            self.receive_uplink(tick, true, uplink)?;
            let spoke = |id: u32| match wanted {
                Wanted::States => uplink.states.contains_key(&id),
                Wanted::Commands => uplink.commands.contains_key(&id),
            };
            // A robot reported gone that speaks was not gone (a transport's report can flap).
            self.presence.spoke_where(|id| spoke(id as u32));
            if self.simulation.expected().all(|id| spoke(id as u32)) {
                return Ok(());
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(());
            }
            // A slow tick: see whether someone died rather than wait out the timeout.
            if now >= next_departure_check {
                next_departure_check = now + DEPARTURE_CHECK;
                self.note_departures(now);
            }
            self.confirm_departures(now, spoke);
            if self.simulation.expected().all(|id| spoke(id as u32)) {
                return Ok(());
            }
            self.wait((deadline - now).min(DEPARTURE_CHECK))?;
        }
    }

    /// Notes the robots the transport reports gone.
    fn note_departures(&mut self, now: Instant) {
        for peer in self.departed() {
            if let Peer::Robot(id) = peer {
                self.presence.reported_gone(id as usize, now);
            }
        }
    }

    /// Declares lost the robots reported gone a while ago that have not spoken since
    /// (`spoke`): silence confirms the report.
    fn confirm_departures(&mut self, now: Instant, spoke: impl Fn(u32) -> bool) {
        for id in self.presence.confirmed_gone(now, |id| spoke(id as u32)) {
            self.declare_lost(id, "its process is gone");
        }
    }

    /// Peers gone since the last look. A failed look (a node halfway through its creation
    /// can make listing fail) is logged and tried again later: the tick's timeout still holds.
    fn departed(&mut self) -> Vec<Peer> {
        match self.link.departed() {
            Ok(peers) => {
                self.gone.extend(peers.iter().copied());
                peers
            }
            Err(error) => {
                tracing::debug!("cannot tell which peers are gone yet: {error}");
                Vec::new()
            }
        }
    }

    fn declare_lost(&mut self, id: usize, why: &str) {
        if self.simulation.declare_lost(id) {
            tracing::warn!("robot {id} is lost: {why}; it stops and stays as an obstacle");
        }
    }

    fn relay(&mut self, tick: u64, states: BTreeMap<u32, State>) -> Result<(), WorldError> {
        if let Some(frame) = self.frame {
            let broadcasts = states
                .into_values()
                .map(|state| Broadcast { sent: tick, state })
                .collect();
            self.link.send(frame, tick, &Message::Frame(Frame { broadcasts }))?;
        }
        Ok(())
    }

    fn lockstep_tick(&mut self, tick: u64) -> Result<(), WorldError> {
        self.send_senses(tick)?;
        let mut uplink = Uplink::default();
        if self.states.is_some() {
            self.gather(tick, &mut uplink, Wanted::States)?;
            // Lockstep only: in realtime a State may be of an older tick, and the error would
            // count its age.
            self.simulation
                .note_belief_errors(uplink.states.values().map(|state| (state.robot, state.position)));
            // States that come later missed the Frame: they are read and dropped.
            self.relay(tick, std::mem::take(&mut uplink.states))?;
        }
        self.gather(tick, &mut uplink, Wanted::Commands)?;
        self.apply_commands(
            &uplink.commands,
            simulation::lost_after_missed(None),
            "it missed its commands",
        );
        Ok(())
    }

    /// Realtime: the tick lasts dt / speed of wall-clock time; the Frame goes out at its
    /// middle with the broadcasts that came, and the robots' newest commands act at its end.
    fn realtime_tick(&mut self, tick: u64, speed: f32) -> Result<(), WorldError> {
        let start = Instant::now();
        let period = crate::options::realtime_period(self.simulation.scenario().dt, speed)?;
        self.send_senses(tick)?;
        // The newest of each robot, whatever its tick: in real time, late is still news.
        let mut uplink = Uplink::default();
        let mut relayed = false;
        loop {
            let elapsed = start.elapsed();
            self.receive_uplink(tick, false, &mut uplink)?;
            if !relayed && elapsed >= period / 2 {
                relayed = true;
                self.relay(tick, std::mem::take(&mut uplink.states))?;
            }
            if elapsed >= period {
                break;
            }
            let next = if relayed { period } else { period / 2 };
            self.wait(next.saturating_sub(elapsed))?;
        }
        let commands = uplink.commands;
        // A robot silent for a whole second of wall-clock time, or whose process is gone, is lost.
        let silent_ticks = simulation::lost_after_missed(Some(period.as_secs_f64()));
        self.apply_commands(&commands, silent_ticks, "no command for a second");
        let now = Instant::now();
        if tick.is_multiple_of(10) {
            self.note_departures(now);
        }
        self.presence.spoke_where(|id| commands.contains_key(&(id as u32)));
        self.confirm_departures(now, |id| commands.contains_key(&id));
        Ok(())
    }

    /// Makes each expected robot's Command of the tick the one it acts on (`world::simulation`); a
    /// robot lost for missing `lost_after` in a row is lost because `why`.
    fn apply_commands(&mut self, commands: &BTreeMap<u32, Command>, lost_after: u32, why: &str) {
        let mut lost = Vec::new();
        let mut clamped = self.simulation.clamped_orders();
        let order_of = |id: usize| commands.get(&(id as u32)).map(Command::order);
        self.simulation.apply(order_of, lost_after, |event| match event {
            Event::Clamped { robot, speed, limit } => {
                if clamped == 0 {
                    tracing::warn!(
                        "robot {robot} was commanded {speed:.2} m/s, past its limit of {limit} m/s: cut to it (counted in the report)"
                    );
                }
                clamped += 1;
            }
            Event::Refused { robot } => tracing::debug!("robot {robot} was commanded a velocity that is not finite"),
            Event::Missed { robot, in_a_row } => tracing::debug!("robot {robot} missed a tick ({in_a_row} in a row)"),
            Event::Lost { robot } => lost.push(robot),
        });
        for robot in lost {
            tracing::warn!("robot {robot} is lost: {why}; it stops and stays as an obstacle");
        }
    }

    fn publish_truth(&mut self, tick: u64) -> Result<(), WorldError> {
        let truth = Truth {
            robots: self.simulation.robots().iter().map(TrueRobot::of).collect(),
            movers: self
                .simulation
                .movers()
                .iter()
                .map(|body| TrueMover {
                    position: body.position,
                    velocity: body.velocity,
                })
                .collect(),
            rejected_messages: self.link.rejected(),
            rejoined: self.presence.rejoined(),
            refused_claimants: self.presence.refused(),
            clamped_commands: self.simulation.clamped_orders(),
            ignored_commands: self.simulation.ignored_orders(),
        };
        Ok(self.link.send(self.truth, tick, &Message::Truth(truth))?)
    }
}
