//! A host's bridge (`swarm bridge`): the robots of one host talk over shared memory exactly as
//! in a local run, and the bridge alone speaks zenoh for them. To those robots it stands in for
//! the world (it joins their ipc domain as the world); to the world and the other hosts it
//! speaks for those robots (their messages go out in its batches, each record read as its
//! robot's own, and their liveliness tokens say which of them are alive), so that neither the
//! world's code nor the agents' knows it is there (the world's zenoh endpoint does: it batches
//! a bridge's Senses).
//!
//! What crosses the host's boundary, and nothing else:
//!
//! | from zenoh to the host          | from the host to zenoh                |
//! |---------------------------------|---------------------------------------|
//! | Setup, Control                  | its robots' States, Commands, Readys  |
//! | `sense/<k>` for its robots only, as one batch per tick | liveliness of its robots |
//! | the Frame, once for the host    |                                       |
//! | direct medium: the other robots' States |                               |
//!
//! Every payload is forwarded as it came, byte for byte (its header names its author, never the
//! bridge). The bridge reads only headers: a message that names another sender than its key,
//! or a robot of another host, or another run, is refused and counted; the receivers check the
//! whole as they always do. Its counters (messages and bytes each way, by kind) are its report.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::ops::RangeInclusive;
use std::time::{Duration, Instant};

use proto::batch::BatchBuilder;
use proto::codec::{self, Acceptance, DecodeError, Rejections};
use proto::message::{ControlKind, Header, Message, MessageKind, Peer};
use proto::route::{Senders, route};
use proto::transport::{OpenError, ReceiveError, SendError, WaitError};
use proto::{PublisherId, RunId, Sizing, SubscriberId, Subscription, Topic, Transport};
use serde::{Deserialize, Serialize};

use crate::link::{LinkError, WorldGone, WorldWatch};
use crate::options::LinkArgs;

/// How often, at most, the bridge asks which of its robots' processes are gone: a listing of
/// every iceoryx2 node on the machine, whose details iceoryx2 reads and parses one by one, so
/// in a thread of its own ([`DepartureWatch`]), and less often where a listing is long (see
/// [`LISTING_SHARE`]).
const DEPARTURES_EVERY: Duration = Duration::from_millis(500);

/// The most of its time the departures thread spends listing: it waits 1 / LISTING_SHARE - 1
/// times as long as the last listing took. (Four bridges of 250 robots on one machine, each
/// listing all 1000 nodes every 0.5 s, took 29 % of the machine's CPU: about 70 ms a listing.)
const LISTING_SHARE: u32 = 40;

/// How long the world may be silent after zenoh said its session ended before the bridge takes
/// it for gone: its heartbeat comes every second, and a link that comes back carries it again.
const WORLD_DEPARTED_GRACE: Duration = Duration::from_secs(5);

/// How long what a robot sent may wait for the others' of its kind, to go out in one sample:
/// until as many robots have sent one as the world sensed of the host's live ones, or this
/// long. (In lockstep all of them
/// answer every tick; zenoh costs about 10 µs a sample at each end.)
const FLUSH_AFTER: Duration = Duration::from_millis(2);

/// The longest one wait sleeps.
const LONGEST_WAIT: Duration = Duration::from_millis(200);

/// Once the world has said stop: how long the robots have to leave before the bridge ends
/// anyway.
const STOP_GRACE: Duration = Duration::from_secs(10);

/// The ipc domain of the robots `first..=last` behind a bridge, unless one is given.
pub fn default_domain(robots: &RangeInclusive<u32>) -> String {
    format!("bridge-{}-{}", robots.start(), robots.end())
}

/// Why a bridge ended before its run did.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// A side would not open.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// A publisher or subscription would not open.
    #[error("cannot open {what}: {source}")]
    Open {
        /// On which side, for what.
        what: String,
        /// Why.
        source: OpenError,
    },
    /// Forwarding failed.
    #[error("cannot forward: {0}")]
    Send(#[from] SendError),
    /// Reading a side failed.
    #[error("cannot receive: {0}")]
    Receive(#[from] ReceiveError),
    /// Waiting failed.
    #[error("cannot wait: {0}")]
    Wait(WaitError),
    /// The world's process is gone (zenoh saw its session end).
    #[error("the world is gone")]
    WorldDeparted,
    /// The world was silent beyond patience.
    #[error(transparent)]
    WorldGone(#[from] WorldGone),
}

/// Messages and bytes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Flow {
    /// Payloads.
    pub messages: u64,
    /// Their bytes.
    pub bytes: u64,
}

/// Counts a payload of `bytes` of `kind` (without a new key's allocation on every message).
fn tally(flows: &mut BTreeMap<String, Flow>, kind: &str, bytes: usize) {
    let flow = match flows.get_mut(kind) {
        Some(flow) => flow,
        None => flows.entry(kind.to_string()).or_default(),
    };
    flow.messages += 1;
    flow.bytes += bytes as u64;
}

/// What went through a bridge.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Traffic {
    /// Its robots.
    pub robots: [u32; 2],
    /// The last tick it carried Senses of (ticks count from 1: the ticks it carried, unless
    /// it joined late).
    pub last_tick: u64,
    /// Received from zenoh and forwarded to the host's robots, by kind (as received: a
    /// tick's Senses are one ipc sample, and count here once per robot).
    pub to_robots: BTreeMap<String, Flow>,
    /// Received from the host's robots and forwarded to zenoh, by kind.
    pub from_robots: BTreeMap<String, Flow>,
    /// Payloads refused.
    pub rejected: u64,
    /// Why it ended: `stopped` (the world said so), `interrupted`.
    pub ending: String,
}

impl Traffic {
    /// Both directions' bytes, per tick seen.
    pub fn bytes_per_tick(&self) -> f64 {
        let bytes: u64 = self
            .to_robots
            .values()
            .chain(self.from_robots.values())
            .map(|flow| flow.bytes)
            .sum();
        bytes as f64 / self.last_tick.max(1) as f64
    }
}

/// The batches that carry `records` (robot, payload) of a run of `robots` robots: each robot's
/// first record in the first, its second in the second, and so on (a batch holds one record a
/// robot, in increasing id). Takes the records.
///
/// Record `i` of a batch is robot `first + i`'s, of `count` records.
fn batches(records: &mut Vec<(u32, Vec<u8>)>, first: u32, count: usize) -> Vec<Vec<u8>> {
    // Stable: each robot's records stay in the order they came.
    records.sort_by_key(|(robot, _)| *robot);
    let mut rounds: Vec<BatchBuilder> = Vec::new();
    let mut previous = None;
    let mut round = 0;
    for (robot, payload) in records.drain(..) {
        round = if previous == Some(robot) { round + 1 } else { 0 };
        previous = Some(robot);
        if rounds.len() <= round {
            rounds.push(BatchBuilder::new(count));
        }
        // Ids were checked against the bridge's robots, which are within the run.
        let pushed = robot >= first && rounds[round].push(robot - first, &payload);
        debug_assert!(pushed, "robot {robot} outside a batch of {count} from {first}");
    }
    rounds.iter().map(BatchBuilder::to_bytes).collect()
}

/// Checks a payload from zenoh, which the transport vouches came from `vouched` (the sender
/// its key names): its header must be of this run and name that sender, one that may send
/// `kind`. Returns the header.
pub fn admit_from_wide(
    payload: &[u8],
    vouched: Option<Peer>,
    kind: MessageKind,
    accept: &Acceptance,
) -> Result<Header, DecodeError> {
    let header = codec::read_header(payload, accept)?;
    let claimed = header.sender;
    if let Some(vouched) = vouched
        && vouched != claimed
    {
        return Err(DecodeError::Impostor { kind, claimed, vouched });
    }
    let robot = match claimed {
        Peer::Robot(id) => Some(id),
        _ => None,
    };
    if !route(kind).senders.allow(claimed, robot) {
        return Err(DecodeError::WrongSender { kind, sender: claimed });
    }
    Ok(header)
}

/// What to do with a payload one of the host's robots sent.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FromHost {
    /// Forward it: robot `robot`'s, one of this bridge's.
    Forward {
        /// The robot.
        robot: u32,
        /// Its header.
        header: Header,
    },
    /// A State of a robot elsewhere, which the bridge itself put here (the direct medium):
    /// not news to zenoh.
    Echo,
}

/// Checks a payload of `kind` from the host's shared memory: it must be of this run and
/// name one of `robots` as its sender; a State of another robot is the bridge's own echo.
pub fn admit_from_host(
    payload: &[u8],
    kind: MessageKind,
    robots: &RangeInclusive<u32>,
    accept: &Acceptance,
) -> Result<FromHost, DecodeError> {
    let header = codec::read_header(payload, accept)?;
    debug_assert_eq!(route(kind).senders, Senders::OwnRobot);
    match header.sender {
        Peer::Robot(robot) if robots.contains(&robot) => Ok(FromHost::Forward { robot, header }),
        Peer::Robot(_) if kind == MessageKind::State => Ok(FromHost::Echo),
        sender => Err(DecodeError::WrongSender { kind, sender }),
    }
}

/// The zenoh side: one session for the host.
struct Wide {
    endpoint: proto::zenoh::Endpoint,
    /// Setup, Frame (relay) and Control, each with the kind it carries.
    world: Vec<(MessageKind, SubscriberId)>,
    /// Each robot's Sense, in id order.
    senses: Vec<(u32, SubscriberId)>,
    /// The direct medium: every robot's States.
    states: Option<SubscriberId>,
}

/// The host's side: the robots' ipc domain, where the bridge is the world.
struct Local {
    endpoint: proto::ipc::Endpoint,
    /// Publishers of the kinds in [`Wide::world`], by kind.
    world: HashMap<MessageKind, PublisherId>,
    senses: PublisherId,
    /// The direct medium: the States of robots elsewhere, per robot (`None`: it could not be
    /// opened).
    states: HashMap<u32, Option<PublisherId>>,
    /// The robots' States, Commands and Readys.
    from_robots: Vec<(MessageKind, SubscriberId)>,
}

/// A running bridge.
struct Bridge {
    robots: RangeInclusive<u32>,
    run_robots: usize,
    accept: Acceptance,
    wide: Wide,
    local: Local,
    rejections: Rejections,
    traffic: Traffic,
    /// Robots whose process is alive on the host, as far as the bridge has seen (their
    /// liveliness tokens are declared).
    alive: BTreeSet<u32>,
    /// When the world said stop.
    stopped: Option<Instant>,
    /// Scratch: the Senses drained, by robot, oldest first.
    senses: Vec<(u32, Vec<u8>)>,
    /// The robots of the latest Senses forwarded: whose States and Commands are awaited (a
    /// lost robot's agent lives on, unsensed and silent).
    sensed: BTreeSet<u32>,
    /// What the robots sent that waits to go out, by kind (see [`FLUSH_AFTER`]).
    outgoing: Vec<Outgoing>,
    watch: DepartureWatch,
}

/// Which robot processes left the bridge's domain, found by a thread of its own with a node of
/// its own there (`<space>/bridge-<first>-<last>`): the forwarding never waits for a listing.
struct DepartureWatch {
    gone: std::sync::mpsc::Receiver<Vec<Peer>>,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl DepartureWatch {
    fn start(run: &RunId, domain: &str, peer: Peer, sizing: Sizing) -> Result<Self, BridgeError> {
        use std::sync::atomic::{AtomicBool, Ordering};
        let (run, domain) = (run.clone(), domain.to_string());
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let (report, gone) = std::sync::mpsc::channel();
        let (opened, is_open) = std::sync::mpsc::channel();
        let stopping = std::sync::Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("departures".into())
            .spawn(move || {
                let mut endpoint = match proto::ipc::connect_in(&run, &domain, peer, sizing) {
                    Ok(endpoint) => {
                        let _ = opened.send(Ok(()));
                        endpoint
                    }
                    Err(error) => {
                        let _ = opened.send(Err(error));
                        return;
                    }
                };
                let slice = Duration::from_millis(50);
                let (mut asked, mut every) = (Instant::now(), DEPARTURES_EVERY);
                while !stopping.load(Ordering::Relaxed) {
                    std::thread::sleep(slice);
                    if asked.elapsed() < every {
                        continue;
                    }
                    asked = Instant::now();
                    let departed = endpoint.departed();
                    every = DEPARTURES_EVERY.max(asked.elapsed() * (LISTING_SHARE - 1));
                    match departed {
                        Ok(peers) if peers.is_empty() => {}
                        Ok(peers) => {
                            if report.send(peers).is_err() {
                                return;
                            }
                        }
                        Err(error) => tracing::debug!("bridge: cannot tell which robots are gone yet: {error}"),
                    }
                }
            })
            .map_err(|error| BridgeError::Open {
                what: "the departures thread".into(),
                source: OpenError::Backend {
                    backend: "ipc",
                    what: "a thread".into(),
                    message: error.to_string(),
                },
            })?;
        let watch = DepartureWatch {
            gone,
            stop,
            thread: Some(thread),
        };
        match is_open.recv() {
            Ok(Ok(())) => Ok(watch),
            Ok(Err(source)) => Err(BridgeError::Open {
                what: "ipc, to watch for departures".into(),
                source,
            }),
            Err(_) => Err(BridgeError::Open {
                what: "ipc, to watch for departures".into(),
                source: OpenError::Backend {
                    backend: "ipc",
                    what: "a node".into(),
                    message: "the thread ended".into(),
                },
            }),
        }
    }

    /// The peers found gone since the last call.
    fn take(&self) -> Vec<Peer> {
        self.gone.try_iter().flatten().collect()
    }
}

impl Drop for DepartureWatch {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// A kind's records from the host's robots not yet sent on.
#[derive(Default)]
struct Outgoing {
    records: Vec<(u32, Vec<u8>)>,
    /// The robots among them.
    robots: BTreeSet<u32>,
    /// When the oldest came.
    since: Option<Instant>,
}

/// Runs the bridge of `robots` of the run `link` names: zenoh as `link` says, the robots'
/// ipc domain `domain` (or [`default_domain`]). Calls `ready` once both sides are open (the
/// robots may start then). Returns what went through once the world has said stop and the
/// robots have left, or on Ctrl-C.
pub fn run(
    robots: RangeInclusive<u32>,
    domain: Option<&str>,
    link: &LinkArgs,
    sizing: Sizing,
    ready: impl FnOnce(),
) -> Result<Traffic, BridgeError> {
    let run = link.run().map_err(LinkError::from)?;
    crate::launch::catch_interrupts();
    let mut bridge = Bridge::open(&run, robots, domain, link, sizing)?;
    if crate::launch::interrupted() {
        return Ok(bridge.ending("interrupted"));
    }
    ready();
    bridge.forward(link.world_silence())
}

fn open_error(what: impl Into<String>) -> impl FnOnce(OpenError) -> BridgeError {
    let what = what.into();
    move |source| BridgeError::Open { what, source }
}

impl Bridge {
    fn open(
        run: &RunId,
        robots: RangeInclusive<u32>,
        domain: Option<&str>,
        link: &LinkArgs,
        sizing: Sizing,
    ) -> Result<Bridge, BridgeError> {
        let peer = Peer::Bridge {
            first: *robots.start(),
            last: *robots.end(),
        };
        // zenoh first: its subscriptions are in place before the robots can say anything.
        let mut endpoint = crate::zenoh_link::endpoint(link, run, peer, sizing)?;
        let subscribe = |endpoint: &mut proto::zenoh::Endpoint, subscription| {
            endpoint
                .subscribe(subscription)
                .map_err(open_error(format!("zenoh {subscription:?}")))
        };
        let mut world_kinds = vec![MessageKind::Setup, MessageKind::Control];
        if !sizing.direct {
            world_kinds.insert(1, MessageKind::Frame);
        }
        let mut world = Vec::new();
        for &kind in &world_kinds {
            let subscription = match kind {
                MessageKind::Setup => Subscription::Setup,
                MessageKind::Frame => Subscription::Frame,
                _ => Subscription::Control,
            };
            world.push((kind, subscribe(&mut endpoint, subscription)?));
        }
        let senses = robots
            .clone()
            .map(|robot| Ok((robot, subscribe(&mut endpoint, Subscription::Sense(robot))?)))
            .collect::<Result<Vec<_>, BridgeError>>()?;
        let states = if sizing.direct {
            Some(subscribe(&mut endpoint, Subscription::States)?)
        } else {
            None
        };
        let wide = Wide {
            endpoint,
            world,
            senses,
            states,
        };

        let domain = domain.map_or_else(|| default_domain(&robots), str::to_string);
        let mut endpoint =
            proto::ipc::connect_in(run, &domain, Peer::World, sizing).map_err(|source| LinkError::Connect {
                peer: Peer::World,
                source,
            })?;
        let mut local_world = HashMap::new();
        for &kind in &world_kinds {
            let topic = Topic::of(kind, 0);
            local_world.insert(
                kind,
                endpoint
                    .advertise(topic)
                    .map_err(open_error(format!("ipc {topic:?}")))?,
            );
        }
        let senses_out = endpoint.advertise(Topic::Senses).map_err(open_error("ipc Senses"))?;
        let mut from_robots = Vec::new();
        for (kind, subscription) in [
            (MessageKind::State, Subscription::States),
            (MessageKind::Command, Subscription::Commands),
            (MessageKind::Ready, Subscription::Readys),
        ] {
            from_robots.push((
                kind,
                endpoint
                    .subscribe(subscription)
                    .map_err(open_error(format!("ipc {subscription:?}")))?,
            ));
        }
        let local = Local {
            endpoint,
            world: local_world,
            senses: senses_out,
            states: HashMap::new(),
            from_robots,
        };
        let count = robots.clone().count();
        let watch = DepartureWatch::start(run, &domain, peer, sizing)?;
        Ok(Bridge {
            traffic: Traffic {
                robots: [*robots.start(), *robots.end()],
                ..Traffic::default()
            },
            robots,
            run_robots: sizing.robots,
            accept: Acceptance::new(run),
            wide,
            local,
            rejections: Rejections::default(),
            alive: BTreeSet::new(),
            stopped: None,
            senses: Vec::with_capacity(count),
            sensed: BTreeSet::new(),
            outgoing: (0..3).map(|_| Outgoing::default()).collect(),
            watch,
        })
    }

    /// The loop: wait on both sides at once, forward what came, watch who left.
    fn forward(&mut self, world_silence: Duration) -> Result<Traffic, BridgeError> {
        let arrivals = self
            .wide
            .endpoint
            .arrival_descriptor()
            .map_err(open_error("zenoh's arrival descriptor"))?;
        let mut world_watch = WorldWatch::new(world_silence);
        // When zenoh said the world's session ended, if nothing came from it since.
        let mut world_departed: Option<Instant> = None;
        loop {
            let flush_due = self.flush(false)?;
            let mut sleep = self
                .wide
                .endpoint
                .prepare_wait()
                .map_or(LONGEST_WAIT, |due| due.min(LONGEST_WAIT));
            if let Some(due) = flush_due {
                sleep = sleep.min(due.saturating_duration_since(Instant::now()));
            }
            match self.local.endpoint.wait_on(sleep, Some(arrivals)) {
                Ok(()) if !crate::launch::interrupted() => {}
                // iceoryx2's flag, or ours (a SIGTERM that came before iceoryx2 took over).
                Ok(()) | Err(WaitError::Interrupted) => return Ok(self.ending("interrupted")),
                Err(error) => return Err(BridgeError::Wait(error)),
            }
            let spoke = self.forward_to_robots()?;
            self.forward_from_robots()?;
            self.flush(false)?;
            if self.departures()? && world_departed.is_none() && self.stopped.is_none() {
                tracing::warn!("zenoh says the world's session ended: it is gone unless it speaks again");
                world_departed = Some(Instant::now());
            }
            // A link that drops and comes back (a TLS handshake lost on a loaded machine was
            // seen to) ends the world's session for a moment: the world is gone only if it
            // stays silent after. Once it has said stop it may leave before the robots have:
            // they have the Stop, and the bridge waits for them below.
            if spoke {
                world_departed = None;
            }
            if self.stopped.is_none()
                && world_departed.is_some_and(|departed| departed.elapsed() >= WORLD_DEPARTED_GRACE)
            {
                return Err(BridgeError::WorldDeparted);
            }
            if let Some(stopped) = self.stopped {
                if self.alive.is_empty() || stopped.elapsed() >= STOP_GRACE {
                    return Ok(self.ending("stopped"));
                }
            } else {
                world_watch
                    .silent_too_long(spoke, self.traffic.last_tick > 0)
                    .map_or(Ok(()), Err)?;
            }
        }
    }

    fn ending(&mut self, ending: &'static str) -> Traffic {
        // What the robots sent since the last read, too.
        if let Err(error) = self.forward_from_robots().and_then(|()| self.flush(true).map(|_| ())) {
            tracing::warn!("bridge: cannot send on what its robots sent last: {error}");
        }
        self.traffic.ending = ending.to_string();
        self.traffic.rejected = self.rejections.total();
        self.traffic.clone()
    }

    /// Forwards what came from zenoh; returns whether the world said anything.
    fn forward_to_robots(&mut self) -> Result<bool, BridgeError> {
        let Bridge {
            robots,
            wide,
            local,
            accept,
            rejections,
            traffic,
            stopped,
            senses,
            sensed,
            run_robots,
            ..
        } = self;
        let mut spoke = false;
        let mut failed = None;

        // The world's Setup, Frames and Control taken first and sent after the Senses: a Frame
        // (or the Stop) follows its tick's Senses, which are thus drained below if it was here.
        let mut from_world = Vec::new();
        for &(kind, subscriber) in &wide.world {
            wide.endpoint
                .drain_vouched(
                    subscriber,
                    &mut |vouched, payload| match admit_from_wide(payload, vouched, kind, accept) {
                        Ok(_) => from_world.push((kind, vouched, payload.to_vec())),
                        Err(error) => rejections.count(kind.name(), &error),
                    },
                )?;
        }
        for &(robot, subscriber) in &wide.senses {
            wide.endpoint
                .drain_vouched(subscriber, &mut |vouched, payload| match admit_from_wide(
                    payload,
                    vouched,
                    MessageKind::Sense,
                    accept,
                ) {
                    Ok(header) => {
                        traffic.last_tick = traffic.last_tick.max(header.tick);
                        tally(&mut traffic.to_robots, "sense", payload.len());
                        senses.push((robot, payload.to_vec()));
                    }
                    Err(error) => rejections.count(&format!("sense/{robot}"), &error),
                })?;
        }
        if !senses.is_empty() {
            spoke = true;
            // The robots the world sensed this time: those whose messages are awaited.
            sensed.clear();
            sensed.extend(senses.iter().map(|(robot, _)| *robot));
            for batch in batches(senses, 0, *run_robots) {
                local.endpoint.publish(local.senses, &batch)?;
            }
        }
        for (kind, vouched, payload) in from_world {
            if kind == MessageKind::Control
                && let Ok(envelope) = codec::decode_kind(&payload, accept, kind)
                && let Message::Control(control) = &envelope.message
                && control.kind == ControlKind::Stop
                && envelope.header.sender == Peer::World
            {
                stopped.get_or_insert_with(Instant::now);
            }
            spoke |= vouched == Some(Peer::World);
            tally(&mut traffic.to_robots, kind.name(), payload.len());
            local.endpoint.publish(local.world[&kind], &payload)?;
        }

        if let Some(subscriber) = wide.states {
            wide.endpoint.drain_vouched(subscriber, &mut |vouched, payload| {
                if failed.is_some() {
                    return;
                }
                let robot = match admit_from_wide(payload, vouched, MessageKind::State, accept) {
                    Ok(Header {
                        sender: Peer::Robot(robot),
                        ..
                    }) => robot,
                    Ok(_) => return,
                    Err(error) => {
                        rejections.count("state", &error);
                        return;
                    }
                };
                // This host's own, as zenoh hands a session what it put itself.
                if robots.contains(&robot) {
                    return;
                }
                let publisher = match local.states.get(&robot) {
                    Some(&Some(publisher)) => publisher,
                    Some(None) => return,
                    None => match local.endpoint.advertise_forwarded(Topic::State(robot)) {
                        Ok(publisher) => {
                            local.states.insert(robot, Some(publisher));
                            publisher
                        }
                        Err(error) => {
                            // Once: the robot's States are not forwarded from now on.
                            tracing::warn!("bridge: cannot forward robot {robot}'s States: {error}");
                            local.states.insert(robot, None);
                            return;
                        }
                    },
                };
                tally(&mut traffic.to_robots, "state", payload.len());
                if let Err(error) = local.endpoint.publish(publisher, payload) {
                    failed = Some(error);
                }
            })?;
        }
        match failed {
            Some(error) => Err(error.into()),
            None => Ok(spoke),
        }
    }

    /// Takes in what the host's robots sent and declares alive each robot heard from; sends
    /// it on ([`flush`](Self::flush)).
    fn forward_from_robots(&mut self) -> Result<(), BridgeError> {
        let Bridge {
            robots,
            wide,
            local,
            accept,
            rejections,
            traffic,
            alive,
            outgoing,
            ..
        } = self;
        for (&(kind, subscriber), outgoing) in local.from_robots.iter().zip(outgoing.iter_mut()) {
            local.endpoint.drain(subscriber, &mut |payload| {
                let robot = match admit_from_host(payload, kind, robots, accept) {
                    Ok(FromHost::Forward { robot, .. }) => robot,
                    Ok(FromHost::Echo) => return,
                    Err(error) => {
                        rejections.count(kind.name(), &error);
                        return;
                    }
                };
                if alive.insert(robot)
                    && let Err(error) = wide.endpoint.robot_alive(robot)
                {
                    tracing::warn!("bridge: cannot declare robot {robot} alive: {error}");
                }
                tally(&mut traffic.from_robots, kind.name(), payload.len());
                outgoing.records.push((robot, payload.to_vec()));
                outgoing.robots.insert(robot);
                outgoing.since.get_or_insert_with(Instant::now);
            })?;
        }
        Ok(())
    }

    /// Sends on, one zenoh sample per kind and round (see [`batches`]), what is due: every
    /// kind once as many robots have sent one of it as the world sensed of the live ones, or once its oldest has
    /// waited [`FLUSH_AFTER`]; Readys at once; everything if `all`. Returns when the next is
    /// due.
    fn flush(&mut self, all: bool) -> Result<Option<Instant>, BridgeError> {
        let (first, count) = (*self.robots.start(), self.robots.clone().count());
        let mut next: Option<Instant> = None;
        let awaited = self.sensed.iter().filter(|robot| self.alive.contains(robot)).count();
        for (&(kind, _), outgoing) in self.local.from_robots.iter().zip(self.outgoing.iter_mut()) {
            let Some(since) = outgoing.since else { continue };
            let due =
                all || kind == MessageKind::Ready || outgoing.robots.len() >= awaited || since.elapsed() >= FLUSH_AFTER;
            if !due {
                let at = since + FLUSH_AFTER;
                next = Some(next.map_or(at, |next| next.min(at)));
                continue;
            }
            for batch in batches(&mut outgoing.records, first, count) {
                self.wide.endpoint.publish_batch(kind, &batch)?;
            }
            outgoing.robots.clear();
            outgoing.since = None;
        }
        Ok(next)
    }

    /// Robots whose process left the host lose their token; returns whether the world left.
    fn departures(&mut self) -> Result<bool, BridgeError> {
        for peer in self.watch.take() {
            if let Peer::Robot(robot) = peer
                && self.alive.remove(&robot)
            {
                self.wide.endpoint.robot_departed(robot);
            }
        }
        let wide_gone = self.wide.endpoint.departed().map_err(BridgeError::Wait)?;
        Ok(wide_gone.contains(&Peer::World))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::message::{Frame, PROTOCOL_VERSION, Ready};

    fn payload(run: &RunId, sender: Peer, message: &Message) -> Vec<u8> {
        let header = Header {
            version: PROTOCOL_VERSION,
            run: run.token(),
            tick: 7,
            sender,
            incarnation: 1,
        };
        codec::encode(header, message).unwrap()
    }

    fn ready() -> Message {
        Message::Ready(Ready { robot: 3 })
    }

    #[test]
    fn a_bridge_forwards_only_its_own_robots() {
        let run = RunId::new("bridge-test").unwrap();
        let accept = Acceptance::new(&run);
        let robots = 0..=7;
        let from = |sender, kind| admit_from_host(&payload(&run, sender, &ready()), kind, &robots, &accept);
        assert!(matches!(
            from(Peer::Robot(3), MessageKind::Command),
            Ok(FromHost::Forward { robot: 3, .. })
        ));
        assert!(matches!(
            from(Peer::Robot(9), MessageKind::Command),
            Err(DecodeError::WrongSender { .. })
        ));
        assert_eq!(from(Peer::Robot(9), MessageKind::State), Ok(FromHost::Echo));
        assert!(matches!(
            from(Peer::World, MessageKind::Ready),
            Err(DecodeError::WrongSender { .. })
        ));
        let bridge = Peer::Bridge { first: 0, last: 7 };
        assert!(matches!(
            from(bridge, MessageKind::Command),
            Err(DecodeError::WrongSender { .. })
        ));
        let other_run = RunId::new("another").unwrap();
        assert!(matches!(
            admit_from_host(
                &payload(&other_run, Peer::Robot(3), &ready()),
                MessageKind::Command,
                &robots,
                &accept
            ),
            Err(DecodeError::WrongRun { .. })
        ));
        assert!(admit_from_host(b"\x01\x02", MessageKind::Command, &robots, &accept).is_err());
    }

    #[test]
    fn a_bridge_refuses_from_zenoh_what_names_another_sender_than_its_key() {
        let run = RunId::new("bridge-test").unwrap();
        let accept = Acceptance::new(&run);
        let frame = Message::Frame(Frame { broadcasts: Vec::new() });
        let world = payload(&run, Peer::World, &frame);
        assert!(admit_from_wide(&world, Some(Peer::World), MessageKind::Frame, &accept).is_ok());
        // A robot's payload naming the world, on a key of the world's: zenoh's access control
        // keeps the key the world's; the header must agree with it.
        let forged = payload(&run, Peer::Robot(2), &frame);
        assert!(matches!(
            admit_from_wide(&forged, Some(Peer::World), MessageKind::Frame, &accept),
            Err(DecodeError::Impostor { .. })
        ));
        // The key a robot's, the header the world's: refused too.
        assert!(matches!(
            admit_from_wide(&world, Some(Peer::Robot(2)), MessageKind::State, &accept),
            Err(DecodeError::Impostor { .. })
        ));
        // No sender vouched for: the kind's own rule still holds.
        assert!(matches!(
            admit_from_wide(&forged, None, MessageKind::Frame, &accept),
            Err(DecodeError::WrongSender { .. })
        ));
    }
}
