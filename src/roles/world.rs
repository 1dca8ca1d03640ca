//! The world process: the run's clock and its medium, a shell over the [`Referee`] (the
//! simulation, whose messages count, who is lost, what Senses and Truth say). What is here is
//! what needs the link and the wall clock: reading the uplink, waiting for the robots within a
//! tick, asking the transport who departed, sending, the Stop, the heartbeat.

use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};

use proto::message::{
    Broadcast, Clock, Control, ControlKind, Frame, MediumMode, Message, Peer, Setup, State, WORLD_HEARTBEAT,
};
use proto::transport::WaitError;
use proto::{PublisherId, Sizing, SubscriberId, Subscription, Topic};
use world::simulation;

use crate::link::{Link, LinkError};
use crate::options::{ArgsError, LinkArgs, RunArgs};
pub use crate::referee::Ending;
use crate::referee::{Heard, Referee, Refusal, Uplink, Wanted};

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

struct World {
    link: Link,
    referee: Referee,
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
}

/// The transport's layout for the run `args` describe.
pub fn sizing(args: &RunArgs) -> Result<Sizing, ArgsError> {
    Ok(Sizing {
        direct: args.medium() == MediumMode::Direct,
        ..Sizing::new(args.scenario()?.robots.len())
    })
}

/// The Setup of the run `args` describe: what every role is told of it.
pub fn setup(args: &RunArgs) -> Result<Setup, WorldError> {
    let scenario = args.scenario()?;
    let (flc1, flc2) = agent::controllers::texts(&scenario.fuzzy)?;
    Ok(Setup {
        scenario,
        algorithm: args.algorithm.into(),
        flc1,
        flc2,
        clock: args.clock(),
        medium: args.medium(),
        sensing: args.sensing.mode(),
    })
}

/// Connects the world to the run the link arguments name, and runs it until it ends.
pub fn run(args: &RunArgs, link_args: &LinkArgs) -> Result<Outcome, WorldError> {
    let link = Link::connect(link_args, Peer::World, sizing(args)?)?;
    serve(args, link)
}

/// Runs the world over `link` until the run ends, then tells everyone to stop.
pub fn serve(args: &RunArgs, mut link: Link) -> Result<Outcome, WorldError> {
    let setup = setup(args)?;
    let scenario = setup.scenario.clone();
    let medium = setup.medium;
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
    link.send(setup_publisher, 0, &Message::Setup(Box::new(setup)))?;

    let mut world = World {
        referee: Referee::new(&scenario, args.sensing.mode()),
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
        let stop = Message::Control(Control::new(ControlKind::Stop, reason));
        // Messages are read and dropped from now on, and claim nothing.
        self.referee.close();
        let deadline = Instant::now() + STOP_LINGER;
        let mut listeners: Vec<Peer> = self
            .referee
            .simulation()
            .live()
            .map(|id| Peer::Robot(id as u32))
            .collect();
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
            if let Some(ending) = self.referee.ending(tick) {
                break ending;
            }
            tick += 1;
            match self.clock {
                Clock::Lockstep => self.lockstep_tick(tick)?,
                Clock::Realtime { speed } => self.realtime_tick(tick, speed)?,
            }
            self.referee.integrate();
            self.publish_truth(tick)?;
        };
        if ending == Ending::AllLost {
            tracing::warn!("every robot was lost by tick {tick}: the run ends");
        }
        Ok(Outcome {
            steps: tick,
            ending,
            lost: self.referee.simulation().lost().map(|id| id as u32).collect(),
            rejected: self.link.rejected(),
        })
    }

    /// Waits until every robot has said it is Ready; the ones that do not within `timeout`
    /// start lost.
    fn join(&mut self, timeout: Duration) -> Result<(), WorldError> {
        let deadline = Instant::now() + timeout;
        let robots = self.referee.simulation().robots().len();
        let mut joined = Uplink::default();
        while joined.ready.len() < robots && Instant::now() < deadline {
            self.wait(Duration::from_millis(100))?;
            self.receive_uplink(0, true, &mut joined)?;
        }
        if !self.referee.start(&joined.ready) {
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
            let alive = Message::Control(Control::new(ControlKind::Alive, ""));
            // Only a heartbeat: if it cannot go out now, the next one may.
            if let Err(error) = self.link.send(self.control, 0, &alive) {
                tracing::debug!("cannot say the world is still there: {error}");
            }
        }
    }

    fn send_senses(&mut self, tick: u64) -> Result<(), WorldError> {
        let senses = self.referee.senses();
        self.link
            .send_batch(self.sense, tick, self.referee.simulation().robots().len(), &senses)?;
        // Ticking is saying it is alive (the observer gets the tick's Truth): no heartbeat
        // wakes the agents while ticks come. Except that a lost robot's agent, which may still
        // be there, gets no Sense: then the heartbeat goes on.
        if self.referee.simulation().lost().next().is_none() {
            self.last_spoke = Instant::now();
        }
        // A tick that never waits must still say it.
        self.heartbeat_if_due();
        Ok(())
    }

    /// Reads what came up from the robots, Readys, States and Commands all, and has the
    /// referee judge it for `tick` (`exact`: see [`Referee::judge`]): whichever a tick waits
    /// for, the others are read too, so that they neither wait unread (making every wait
    /// return at once) nor are lost (with a delayed medium a robot decides on older
    /// broadcasts, and its Command may come before the Frame went out).
    fn receive_uplink(&mut self, tick: u64, exact: bool, uplink: &mut Uplink) -> Result<(), WorldError> {
        let mut heard = Heard::default();
        self.link.receive(self.readys, |envelope| {
            if let Message::Ready(ready) = envelope.message {
                heard.readys.push((envelope.header.incarnation, ready.robot));
            }
        })?;
        if let Some(subscriber) = self.states {
            self.link.receive(subscriber, |envelope| {
                if let Message::State(state) = envelope.message {
                    heard
                        .states
                        .push((envelope.header.incarnation, envelope.header.tick, state));
                }
            })?;
        }
        self.link.receive(self.commands, |envelope| {
            if let Message::Command(command) = envelope.message {
                heard
                    .commands
                    .push((envelope.header.incarnation, envelope.header.tick, command));
            }
        })?;
        let (link, gone) = (&mut self.link, &mut self.gone);
        let mut departures = || robots_departed(link, gone);
        let refusals = self
            .referee
            .judge((tick, exact), heard, Instant::now(), &mut departures, uplink);
        for Refusal { robot, incarnation } in refusals {
            let refusal = Message::Control(Control::new(
                ControlKind::Refused { robot, incarnation },
                format!("robot {robot} is driven by another agent process"),
            ));
            if let Err(error) = self.link.send(self.control, 0, &refusal) {
                tracing::warn!("cannot tell a refused agent of robot {robot}: {error}");
            }
        }
        Ok(())
    }

    /// Reads the uplink until every live robot's message of `tick` of the `wanted` kind came
    /// or the tick's timeout passed.
    fn gather(&mut self, tick: u64, uplink: &mut Uplink, wanted: Wanted) -> Result<(), WorldError> {
        let deadline = Instant::now() + self.tick_timeout;
        let mut next_departure_check = Instant::now() + DEPARTURE_CHECK;
        loop {
            self.receive_uplink(tick, true, uplink)?;
            if self.referee.heard_all(uplink, wanted) {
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
            self.referee.confirm_departures(now, |id| uplink.has(wanted, id));
            if self.referee.heard_all(uplink, wanted) {
                return Ok(());
            }
            self.wait((deadline - now).min(DEPARTURE_CHECK))?;
        }
    }

    /// Notes the robots the transport reports gone.
    fn note_departures(&mut self, now: Instant) {
        let robots = robots_departed(&mut self.link, &mut self.gone);
        self.referee.reported_gone(robots, now);
    }

    /// Peers gone since the last look (noted in `gone`).
    fn departed(&mut self) -> Vec<Peer> {
        peers_departed(&mut self.link, &mut self.gone)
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
            self.referee.note_localization_errors(&uplink.states);
            // States that come later missed the Frame: they are read and dropped.
            self.relay(tick, std::mem::take(&mut uplink.states))?;
        }
        self.gather(tick, &mut uplink, Wanted::Commands)?;
        self.referee.act_on(
            tick,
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
        let period = crate::options::realtime_period(self.referee.simulation().scenario().dt, speed)?;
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
        self.referee
            .act_on(tick, &commands, silent_ticks, "no command for a second");
        let now = Instant::now();
        if tick.is_multiple_of(10) {
            self.note_departures(now);
        }
        self.referee.confirm_departures(now, |id| commands.contains_key(&id));
        Ok(())
    }

    fn publish_truth(&mut self, tick: u64) -> Result<(), WorldError> {
        let truth = self.referee.truth(self.link.rejected());
        Ok(self.link.send(self.truth, tick, &Message::Truth(truth))?)
    }
}

/// Peers gone since the last look, noted in `gone`. A failed look (a node halfway through its
/// creation can make listing fail) is logged and tried again later: the tick's timeout still
/// holds.
fn peers_departed(link: &mut Link, gone: &mut BTreeSet<Peer>) -> Vec<Peer> {
    match link.departed() {
        Ok(peers) => {
            gone.extend(peers.iter().copied());
            peers
        }
        Err(error) => {
            tracing::debug!("cannot tell which peers are gone yet: {error}");
            Vec::new()
        }
    }
}

/// The robots among [`peers_departed`].
fn robots_departed(link: &mut Link, gone: &mut BTreeSet<Peer>) -> Vec<u32> {
    peers_departed(link, gone)
        .into_iter()
        .filter_map(|peer| match peer {
            Peer::Robot(id) => Some(id),
            _ => None,
        })
        .collect()
}
