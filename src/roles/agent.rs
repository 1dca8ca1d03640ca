//! The agent process: one robot. It knows the run from Setup, itself from Sense, and its
//! neighbours only from their State broadcasts (through the medium's Frame, or directly);
//! its `Brain` decides, and it sends the Command. What is here is what needs the link and the
//! wall clock: saying it is ready, bearing a refusal, noticing that the world is gone.

use std::time::{Duration, Instant};

use proto::medium::Simulated;
use proto::message::{ControlKind, MediumMode, Message, Peer, Ready, Sense, Setup};
use proto::transport::WaitError;
use proto::{PublisherId, Sizing, SubscriberId, Subscription, Topic};

use crate::brain::{Brain, SetupError};
use crate::link::{Link, LinkError, WorldGone, WorldWatch};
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

/// Why an agent could not drive its robot, or stopped.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// Waiting on the link failed.
    #[error(transparent)]
    Wait(#[from] WaitError),
    /// No Setup came.
    #[error("no Setup within {0:?}: is the world running with this run id?")]
    NoSetup(Duration),
    /// The agent was started for the other medium (the transport lays out its services by it:
    /// ipc puts Commands elsewhere for a direct run, so a mismatch would never reach the world).
    #[error("this run's medium is {}: start the agent {} --direct", medium_name(*.0), if *.0 == MediumMode::Direct { "with" } else { "without" })]
    WrongMedium(MediumMode),
    /// The robot cannot take part in this run.
    #[error(transparent)]
    Setup(#[from] SetupError),
    /// The world refused this process beyond patience: another drives the robot.
    #[error(
        "the world refused this process as robot {0}'s agent: another agent process drives robot {0} \
         (one process per robot; a robot is given to a new process only once it is lost or its process gone)"
    )]
    Refused(u32),
    /// The world went silent.
    #[error(transparent)]
    WorldGone(#[from] WorldGone),
}

fn medium_name(medium: MediumMode) -> &'static str {
    match medium {
        MediumMode::Direct => "direct",
        MediumMode::Relay => "relay",
    }
}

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
pub fn run(id: u32, link_args: &LinkArgs, sizing: Sizing) -> Result<Outcome, AgentError> {
    let link = Link::connect(link_args, Peer::Robot(id), sizing)?;
    drive(id, link, sizing.direct, link_args.world_silence())
}

/// Drives robot `id` over `link` (laid out for the direct medium if `direct`) until the world
/// says stop, or has been silent for longer than `world_silence` allows (see [`WorldWatch`]).
pub fn drive(id: u32, mut link: Link, direct: bool, world_silence: Duration) -> Result<Outcome, AgentError> {
    let control = link.subscribe(Subscription::Control)?;
    let Some((mut brain, ports)) = join(id, &mut link, direct, control)? else {
        return Ok(Outcome {
            decided: 0,
            rejected: link.rejected(),
            reason: "stopped before the run began".into(),
        });
    };
    let mut greeting = Greeting::new(Instant::now());
    let mut decided = 0;
    // The Setup came from the world just now.
    let mut world_watch = WorldWatch::new(world_silence);
    let incarnation = link.incarnation();
    let reason = loop {
        let started = brain.started();
        if greeting.hello_due(Instant::now(), started, brain.left_out()) {
            link.send(ports.ready, 0, &Message::Ready(Ready { robot: id }))?;
            greeting.said_hello(Instant::now());
        }
        if link.wait(Duration::from_millis(500)).is_err() {
            break "interrupted".to_string();
        }
        let control = hear_control(&mut link, ports.control, Process { robot: id, incarnation })?;
        if !greeting.bear(control.refused, Instant::now()) {
            return Err(AgentError::Refused(id));
        }
        if let Some(reason) = control.stop {
            break reason;
        }
        let mut newest: Option<(u64, Sense)> = None;
        link.receive(ports.sense, |envelope| {
            if let Message::Sense(sensed) = envelope.message
                && brain.wants_sense(envelope.header.tick)
                && newest.as_ref().is_none_or(|(tick, _)| envelope.header.tick > *tick)
            {
                newest = Some((envelope.header.tick, sensed));
            }
        })?;
        if let Some(gone) = world_watch.silent_too_long(control.world_spoke || newest.is_some(), started) {
            return Err(gone.into());
        }
        if let Some((tick, sensed)) = newest {
            // A new tick: believe and broadcast once.
            let state = brain.sense(tick, sensed, Instant::now());
            link.send(ports.state, tick, &Message::State(state))?;
        }
        if ports.relayed {
            // Only the part of the Frame near the robot is read.
            let reach = brain.frame_reach();
            link.receive_frames_near(ports.broadcasts, reach, |tick, broadcasts| {
                brain.hear_broadcasts(tick, broadcasts)
            })?;
        } else {
            link.receive(ports.broadcasts, |envelope| {
                if let Message::State(state) = envelope.message {
                    brain.hear_state(envelope.header.tick, state);
                }
            })?;
        }
        if let Some(command) = brain.decide(Instant::now()) {
            // The tick decided is the one the Sense was of: the brain's own.
            link.send(ports.command, brain.decided_tick(), &Message::Command(command))?;
            decided += 1;
        }
    };
    Ok(Outcome {
        decided,
        rejected: link.rejected(),
        reason,
    })
}

/// What an agent listens and speaks on once it has the Setup.
struct Ports {
    control: SubscriberId,
    sense: SubscriberId,
    /// The Frames (relay medium) or every robot's States (direct).
    broadcasts: SubscriberId,
    /// Whether `broadcasts` is of Frames.
    relayed: bool,
    state: PublisherId,
    command: PublisherId,
    ready: PublisherId,
}

/// Waits for the run's Setup and opens what the robot needs in it; `None` if the run stopped
/// first.
fn join(id: u32, link: &mut Link, direct: bool, control: SubscriberId) -> Result<Option<(Brain, Ports)>, AgentError> {
    let setup_subscriber = link.subscribe(Subscription::Setup)?;
    let setup = wait_for_setup(link, setup_subscriber, control)?;
    // One Setup a run: on ipc every later joiner would wake this agent otherwise.
    link.unsubscribe(setup_subscriber)?;
    let Some(setup) = setup else {
        return Ok(None);
    };
    link.set_roster(&setup.scenario);
    if (setup.medium == MediumMode::Direct) != direct {
        // The transport lays out its services by the medium (ipc puts Commands elsewhere for
        // a direct run): a mismatch would never reach the world.
        return Err(AgentError::WrongMedium(setup.medium));
    }
    let radio = Simulated {
        medium: setup.scenario.medium,
        seed: setup.scenario.seed,
    };
    let medium = setup.medium;
    let brain = Brain::new(id, setup, Box::new(radio))?;
    let ports = Ports {
        control,
        sense: link.subscribe(Subscription::Sense(id))?,
        broadcasts: match medium {
            MediumMode::Relay => link.subscribe(Subscription::Frame)?,
            MediumMode::Direct => link.subscribe(Subscription::States)?,
        },
        relayed: medium == MediumMode::Relay,
        state: link.advertise(Topic::State(id))?,
        command: link.advertise(Topic::Command(id))?,
        ready: link.advertise(Topic::Ready(id))?,
    };
    Ok(Some((brain, ports)))
}

/// Which agent process this is: its robot and its incarnation.
#[derive(Clone, Copy)]
struct Process {
    robot: u32,
    incarnation: u32,
}

/// What Control said since the last look.
struct ControlNews {
    /// The Stop's reason.
    stop: Option<String>,
    /// Whether the world refused this process.
    refused: bool,
    /// Whether the world said anything.
    world_spoke: bool,
}

/// Reads Control: a Stop from anyone who may send one, a refusal of `me` from the world only.
fn hear_control(link: &mut Link, control: SubscriberId, me: Process) -> Result<ControlNews, AgentError> {
    let mut heard = ControlNews {
        stop: None,
        refused: false,
        world_spoke: false,
    };
    link.receive(control, |envelope| {
        let from_world = envelope.header.sender == Peer::World;
        heard.world_spoke |= from_world;
        if let Message::Control(control) = envelope.message {
            if control.kind == ControlKind::Stop {
                heard.stop = Some(control.reason);
            } else if from_world
                && control.kind
                    == (ControlKind::Refused {
                        robot: me.robot,
                        incarnation: me.incarnation,
                    })
            {
                heard.refused = true;
            }
        }
    })?;
    Ok(heard)
}

fn wait_for_setup(
    link: &mut Link,
    setup_subscriber: SubscriberId,
    control: SubscriberId,
) -> Result<Option<Setup>, AgentError> {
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
            stopped |= matches!(&envelope.message, Message::Control(control) if control.kind == ControlKind::Stop);
        })?;
        if stopped {
            return Ok(None);
        }
        if Instant::now() >= deadline {
            return Err(AgentError::NoSetup(SETUP_PATIENCE));
        }
        link.wait(Duration::from_millis(200))?;
    }
}

/// When an agent says it is ready, and how long it bears a refusal: its side of the claims
/// (`world::claims`). Pure: the time is handed in.
#[derive(Clone, Copy, Debug)]
struct Greeting {
    last_hello: Option<Instant>,
    hello_every: Duration,
    /// Since when the world has refused this process, while it does.
    first_refused: Option<Instant>,
    last_refused: Instant,
}

impl Greeting {
    fn new(now: Instant) -> Self {
        Self {
            last_hello: None,
            hello_every: HELLO_FIRST,
            first_refused: None,
            last_refused: now,
        }
    }

    /// Whether to say it is ready now: until the first Sense (`started`), repeated with a
    /// growing pause in case the world's subscription was not connected yet; after it, every
    /// [`REJOIN_HELLO`] while the run ticks on without this robot (`left_out`) or the world
    /// refuses it.
    fn hello_due(&self, now: Instant, started: bool, left_out: bool) -> bool {
        let since = |pause: Duration| self.last_hello.is_none_or(|at| now.duration_since(at) >= pause);
        let again = left_out || self.first_refused.is_some();
        (again && since(REJOIN_HELLO)) || (!started && since(self.hello_every))
    }

    fn said_hello(&mut self, now: Instant) {
        if self.last_hello.is_some() {
            self.hello_every = (self.hello_every * 2).min(HELLO_AT_MOST);
        }
        self.last_hello = Some(now);
    }

    /// Notes whether the world just `refused` this process; whether to go on (a refusal
    /// borne longer than [`REFUSAL_PATIENCE`] ends the agent).
    fn bear(&mut self, refused: bool, now: Instant) -> bool {
        if refused {
            self.first_refused.get_or_insert(now);
            self.last_refused = now;
        } else if now.duration_since(self.last_refused) >= 3 * REJOIN_HELLO {
            // No longer refused, though still asking: the robot is this process's now.
            self.first_refused = None;
        }
        self.first_refused
            .is_none_or(|at| now.duration_since(at) < REFUSAL_PATIENCE)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hellos_slow_down_until_the_first_sense_and_stop_after_it() {
        let start = Instant::now();
        let mut greeting = Greeting::new(start);
        assert!(greeting.hello_due(start, false, false));
        greeting.said_hello(start);
        assert!(!greeting.hello_due(start + HELLO_FIRST / 2, false, false));
        assert!(greeting.hello_due(start + HELLO_FIRST, false, false));
        greeting.said_hello(start + HELLO_FIRST);
        // The pause doubled.
        assert!(!greeting.hello_due(start + HELLO_FIRST * 2, false, false));
        assert!(greeting.hello_due(start + HELLO_FIRST * 3, false, false));
        // Once sensed, no more hellos unless left out.
        assert!(!greeting.hello_due(start + Duration::from_secs(60), true, false));
        assert!(greeting.hello_due(start + Duration::from_secs(60), true, true));
    }

    #[test]
    fn a_refusal_is_borne_for_a_while_then_ends_the_agent() {
        let start = Instant::now();
        let mut greeting = Greeting::new(start);
        assert!(greeting.bear(true, start));
        // Refused: it asks again every second even though it has sensed.
        greeting.said_hello(start);
        assert!(greeting.hello_due(start + REJOIN_HELLO, true, false));
        assert!(greeting.bear(true, start + REFUSAL_PATIENCE / 2));
        assert!(!greeting.bear(true, start + REFUSAL_PATIENCE));
        // A refusal that stops is forgotten.
        let mut greeting = Greeting::new(start);
        greeting.bear(true, start);
        let later = start + 3 * REJOIN_HELLO;
        assert!(greeting.bear(false, later));
        assert!(greeting.bear(false, later + REFUSAL_PATIENCE * 2));
    }
}
