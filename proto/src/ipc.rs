//! iceoryx2 0.10: zero-copy shared memory between the processes of one machine.
//!
//! Topics travel on a few publish-subscribe services of `[u8]` slices (the codec's bytes),
//! each with an event service of the same name: a publisher sends a sample, then notifies; a
//! subscriber's listener wakes the waiting process (its descriptors are polled in one call,
//! as a WaitSet does, without building a WaitSet on every wait). A subscriber reads each
//! sample in place ([`Transport::drain`] hands out the shared-memory slice itself), so the
//! Frame of a tick is one sample that every agent reads without a copy, and so is the Sense
//! batch of a tick, of which each agent reads only its own record.
//!
//! Channels: topics that go the same way between the same peers share one service, the
//! sample's user header (a byte naming the message kind) telling them apart. The world then
//! holds four connections per agent (Setup, Control, the downlink of Senses and Frames, the
//! uplink of States, Commands and Readys), each a few file descriptors, instead of one service per
//! topic and robot: with 1000 agents that was more descriptors than a process may have. The
//! uplink (and the direct medium's Commands), which only the world reads, is split by robot
//! into shards of 32, each its own pair of services, so that the world drains only the shards
//! it was notified on (see [`shards`]). A
//! sample that arrives for another subscription of the same endpoint than the one being
//! drained is held (zero-copy, a few at most; copied beyond that; of a Sense batch only the
//! robot's record, copied) until that one is drained.
//!
//! Names: services `orca-swarm/<space>/<channel>`, nodes `<space>/<peer>`, all under the file
//! prefix `orca_swarm_`, so that runs never meet. The space is the run's id, or for the robots
//! behind a bridge `<run>@<domain>` ([`connect_in`]): two bridges of one run on one machine
//! (test hosts sharing a /dev/shm) then never meet either.
//!
//! Sizing: every limit (publishers, subscribers, nodes, queue depth) comes from [`Sizing`];
//! every peer of a run must connect with the same sizing, or opening a service fails with a
//! clear error. iceoryx2's own dead-node scans on every node creation, service open and drop
//! are switched off (with 1000 agents they cost minutes and gigabytes): dead peers are found
//! by [`Transport::departed`], which also removes their stale resources.

use std::collections::{BTreeSet, HashMap, VecDeque};
use std::rc::Rc;
use std::time::{Duration, Instant};

use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::node::{NodeDetails, NodeView};
use iceoryx2::port::LoanError;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::batch::Batch;
use crate::codec::{DEFAULT_MAX_PAYLOAD, RunId};
use crate::message::{MAX_REASON, MessageKind, Peer};
use crate::route::{Channel, route};
use crate::transport::{
    OpenError, PublisherId, ReceiveError, SendError, Sizing, SubscriberId, Subscription, Topic, Transport, WaitError,
    may_publish,
};

const BACKEND: &str = "ipc";

/// How long to retry opening a service that another process is creating right now.
const OPEN_PATIENCE: Duration = Duration::from_secs(10);

/// The event id a late Setup subscriber sends, so that the world's endpoint wakes and hands
/// it the retained Setup.
const JOINED: EventId = EventId::new(1);

/// The user header of every sample: which kind of message it carries.
type Tag = u8;

type PubSub = publish_subscribe::PortFactory<ipc::Service, [u8], Tag>;
type Event = event::PortFactory<ipc::Service>;
type ReceivedSample = Sample<ipc::Service, [u8], Tag>;

/// The service `kind` travels on (see [`Route`](crate::route::Route)).
fn channel_of(kind: MessageKind, sizing: &Sizing) -> Channel {
    let route = route(kind);
    if sizing.direct {
        route.direct_channel
    } else {
        route.channel
    }
}

/// A sample's user header.
fn tag(kind: MessageKind) -> Tag {
    route(kind).tag
}

/// Robots per shard of a channel that only the world reads (the floor shards its uplink alike).
pub(crate) const SHARD_ROBOTS: usize = 32;

/// One pair of iceoryx2 services (publish-subscribe and event): a channel, or one shard of it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Service {
    channel: Channel,
    shard: usize,
}

/// How many shards `channel` is split into. iceoryx2's `receive` looks at a subscriber's
/// connections from the first on every call, so draining one sample from each of N
/// publishers costs N²/2 looks: with a thousand robots on one uplink that was a fifth of a
/// tick. The channels that only the world reads (the uplink of the relay medium, the
/// Commands of the direct one) are split by robot into shards of [`SHARD_ROBOTS`], each with
/// its own event, and the world drains only the shards it was notified on. Channels that
/// every agent reads stay whole: an agent would otherwise wait on every shard.
fn shards(channel: Channel, sizing: &Sizing) -> usize {
    let world_only = match channel {
        Channel::Uplink => !sizing.direct,
        Channel::Commands => true,
        _ => false,
    };
    if world_only {
        sizing.robots.div_ceil(SHARD_ROBOTS).max(1)
    } else {
        1
    }
}

/// The service `topic` is published on.
fn service_of(topic: Topic, sizing: &Sizing) -> Service {
    let channel = channel_of(topic.kind(), sizing);
    let shard = match topic {
        Topic::State(robot) | Topic::Command(robot) | Topic::Ready(robot) => robot as usize % shards(channel, sizing),
        _ => 0,
    };
    Service { channel, shard }
}

/// A channel this endpoint publishes on (shared by its topics there).
struct ChannelPublisher {
    service: Service,
    /// The fixed sample size of its channel, if it has one (see [`Limits::fixed`]).
    fixed_slice: Option<usize>,
    publisher: Publisher<ipc::Service, [u8], Tag>,
    notifier: Notifier<ipc::Service>,
    // Ports keep their services alive; the factories are kept for update_connections.
    _services: (PubSub, Event),
}

/// A channel this endpoint receives from (shared by its subscriptions there).
struct ChannelSubscriber {
    service: Service,
    /// Whether its channel is split into shards: then `drain` skips it unless notified.
    sharded: bool,
    subscriber: Subscriber<ipc::Service, [u8], Tag>,
    listener: Listener<ipc::Service>,
    /// Samples that may be held for other subscriptions at once (below iceoryx2's borrow limit,
    /// so that receiving never fails for it).
    hold_limit: usize,
    /// Whether samples may be waiting: since it opened (history, samples sent before its
    /// listener existed) or since its listener was notified, until a drain empties it or
    /// iceoryx2 says there are none (a notification without a sample: the world wakes Setup
    /// subscribers whenever one joins). `wait` asks iceoryx2 only then: it checks every
    /// connection, and with a thousand publishers on the uplink that was a scan of a thousand
    /// shared-memory segments on every wake-up of the world.
    may_have_samples: bool,
    _services: (PubSub, Event),
}

/// A payload received for a subscription while another was being drained.
#[derive(Clone)]
enum Held {
    /// The shared-memory sample itself.
    Sample(Rc<ReceivedSample>),
    /// A copy, once enough samples are held.
    Copy(Rc<[u8]>),
    /// A robot's record of a Sense batch, copied out of it (empty if the batch is corrupt).
    Record(Box<[u8]>),
}

impl Held {
    /// Hands this payload to `deliver` as [`deliver_to`] does; returns how many were handed on.
    fn deliver(&self, subscription: Subscription, deliver: &mut dyn FnMut(&[u8])) -> usize {
        match self {
            Held::Sample(sample) => deliver_to(subscription, sample.payload(), deliver),
            Held::Copy(bytes) => deliver_to(subscription, bytes, deliver),
            // Already this robot's record.
            Held::Record(record) => {
                deliver(record);
                1
            }
        }
    }
}

struct OpenSubscription {
    subscription: Subscription,
    /// Indices into the endpoint's channel subscribers: one, or every shard of a channel.
    channels: Vec<usize>,
    /// Received for this subscription, not yet drained, oldest first.
    held: VecDeque<Held>,
}

/// What `robot` is handed of a Sense batch ([`Batch::delivery`]); a batch that cannot be read
/// at all, an empty payload.
fn record_of(payload: &[u8], robot: u32) -> Option<&[u8]> {
    match Batch::open(payload) {
        Ok(batch) => batch.delivery(robot),
        Err(_) => Some(&[]),
    }
}

/// Hands `payload` (a sample of `subscription`'s kind) to `deliver`, a Sense batch as this
/// robot's record only; returns how many payloads were handed on.
fn deliver_to(subscription: Subscription, payload: &[u8], deliver: &mut dyn FnMut(&[u8])) -> usize {
    match subscription {
        Subscription::Sense(robot) => match record_of(payload, robot) {
            Some(record) => {
                deliver(record);
                1
            }
            None => 0,
        },
        _ => {
            deliver(payload);
            1
        }
    }
}

/// Receives from one channel until it is empty (or [`DRAIN_SLICE`] is over): what is for
/// subscription `me` (its index, what it is, its channel's index) goes to `deliver`, what the
/// endpoint's other subscriptions of the channel want is held for them. Returns how many
/// payloads `deliver` got.
fn receive_into(
    receiver: &mut ChannelSubscriber,
    subscriptions: &mut [Option<OpenSubscription>],
    (me, subscription, channel): (usize, Subscription, usize),
    deliver: &mut dyn FnMut(&[u8]),
) -> Result<usize, ReceiveError> {
    let wanted = tag(subscription.kind());
    let mut held_samples: usize = subscriptions
        .iter()
        .flatten()
        .filter(|open| open.channels.contains(&channel))
        .map(|open| open.held.iter().filter(|held| matches!(held, Held::Sample(_))).count())
        .sum();
    let mut count = 0;
    let (mut looked, mut until) = (0usize, None);
    loop {
        looked += 1;
        // The slice is timed from the first look at the clock, every few samples: most
        // drains find one sample or none, and read no clock.
        if looked.is_multiple_of(DRAIN_CLOCK_EVERY) {
            let now = Instant::now();
            if now >= *until.get_or_insert(now + DRAIN_SLICE) {
                // More may be there: the next `wait` must not sleep on it.
                receiver.may_have_samples = true;
                return Ok(count);
            }
        }
        let sample = match receiver.subscriber.receive() {
            Ok(Some(sample)) => sample,
            Ok(None) => {
                receiver.may_have_samples = false;
                return Ok(count);
            }
            Err(error) => {
                return Err(ReceiveError::Backend {
                    backend: BACKEND,
                    message: format!("{error:?}"),
                });
            }
        };
        let kind = *sample.user_header();
        let mut others = subscriptions
            .iter_mut()
            .enumerate()
            .filter_map(|(index, open)| Some((index, open.as_mut()?)))
            .filter(|(index, other)| {
                *index != me && other.channels.contains(&channel) && tag(other.subscription.kind()) == kind
            })
            .map(|(_, other)| other)
            .peekable();
        if others.peek().is_none() {
            // Nobody else here wants it: read in place and let go (or just let go).
            if kind == wanted {
                count += deliver_to(subscription, sample.payload(), deliver);
            }
            continue;
        }
        if kind == tag(MessageKind::Sense) {
            // Only the robot's own record is kept, as a copy: a few hundred bytes, and no
            // batch stays pinned in the world's pool while this process decides.
            for other in others {
                let Subscription::Sense(robot) = other.subscription else {
                    continue;
                };
                if let Some(record) = record_of(sample.payload(), robot) {
                    other.held.push_back(Held::Record(record.into()));
                }
            }
            if kind == wanted {
                count += deliver_to(subscription, sample.payload(), deliver);
            }
            continue;
        }
        let held = if held_samples < receiver.hold_limit {
            held_samples += 1;
            Held::Sample(Rc::new(sample))
        } else {
            Held::Copy(Rc::from(sample.payload()))
        };
        for other in others {
            other.held.push_back(held.clone());
        }
        if kind == wanted {
            count += held.deliver(subscription, deliver);
        }
    }
}

/// One peer's connection to a run over shared memory.
pub struct Endpoint {
    peer: Peer,
    /// `<run>` or `<run>@<domain>`: the prefix of its services' and nodes' names.
    space: String,
    sizing: Sizing,
    node: Node<ipc::Service>,
    config: Config,
    /// Per [`PublisherId`]: its topic and its channel publisher.
    publishers: Vec<(Topic, usize)>,
    channel_publishers: Vec<ChannelPublisher>,
    /// Per [`SubscriberId`]; `None` once unsubscribed.
    subscriptions: Vec<Option<OpenSubscription>>,
    /// `None` once the last subscription of its channel closed.
    channel_subscribers: Vec<Option<ChannelSubscriber>>,
    /// Hears late Setup subscribers (only where Setup is published).
    joiners: Option<Listener<ipc::Service>>,
    /// Peers seen alive by `departed`, to notice the ones that left cleanly.
    alive: BTreeSet<Peer>,
    /// The peer of every node `departed` has read the details of.
    known_nodes: HashMap<UniqueNodeId, Peer>,
    /// Scratch of `wait`.
    poll_fds: Vec<libc::pollfd>,
    /// When `wait` last asked iceoryx2 whether termination was requested.
    termination_asked: Instant,
}

fn backend_error(what: impl Into<String>, error: impl std::fmt::Debug) -> OpenError {
    OpenError::Backend {
        backend: BACKEND,
        what: what.into(),
        message: format!("{error:?}"),
    }
}

/// The node name of a peer: `<space>/world`, `<space>/observer`, `<space>/launcher`,
/// `<space>/robot-<id>`; a bridge's, which never joins as itself, `<space>/bridge-<first>-<last>`.
fn node_name(space: &str, peer: Peer) -> String {
    match peer {
        Peer::World => format!("{space}/world"),
        Peer::Observer => format!("{space}/observer"),
        Peer::Launcher => format!("{space}/launcher"),
        Peer::Robot(id) => format!("{space}/robot-{id}"),
        Peer::Bridge { first, last } => format!("{space}/bridge-{first}-{last}"),
    }
}

/// The peer of a node of `space`; `None` for other spaces' nodes.
fn peer_of(space: &str, node_name: &str) -> Option<Peer> {
    let role = node_name.strip_prefix(space)?.strip_prefix('/')?;
    match role {
        "world" => Some(Peer::World),
        "observer" => Some(Peer::Observer),
        "launcher" => Some(Peer::Launcher),
        other => other.strip_prefix("robot-")?.parse().ok().map(Peer::Robot),
    }
}

/// Where iceoryx2 keeps the files of its nodes and services when its configuration leaves
/// that to its default (a directory on whatever holds /tmp): on the shared-memory file
/// system, if there is one. Every node of a thousand-robot run creates a directory and a few
/// small files there, and every service its own: on this project's ext4 test machine that
/// start took twice as long as on tmpfs (docs/PERFORMANCE.md).
pub const TMPFS_ROOT: &str = "/dev/shm/orca-swarm-iceoryx2/";

/// The iceoryx2 configuration of every run: orca-swarm's own file prefix (iceoryx2 keeps one
/// small management segment per prefix for good, so not one per run), its files in
/// [`TMPFS_ROOT`] unless configured elsewhere, no automatic dead-node scans.
pub fn run_config() -> Result<Config, OpenError> {
    let mut config = Config::global_config().clone();
    config.global.prefix = FileName::new(b"orca_swarm_").map_err(|error| backend_error("the file prefix", error))?;
    let default_root = Config::default().global.root_path().to_string();
    if config.global.root_path().to_string() == default_root && std::path::Path::new("/dev/shm").is_dir() {
        let root = Path::new(TMPFS_ROOT.as_bytes()).map_err(|error| backend_error("the root path", error))?;
        config.global.set_root_path(&root);
    }
    config.global.node.cleanup_dead_nodes_on_creation = false;
    config.global.node.cleanup_dead_nodes_on_destruction = false;
    config.global.service.cleanup_dead_nodes_on_open = false;
    Ok(config)
}

/// The directory iceoryx2 keeps a run's node details in (one directory per node).
pub fn node_dir(config: &Config) -> std::path::PathBuf {
    std::path::PathBuf::from(config.global.node_dir().to_string())
}

/// Limits of one channel's services.
#[derive(Clone, Copy, Debug)]
struct Limits {
    publishers: usize,
    subscribers: usize,
    nodes: usize,
    history: usize,
    buffer: usize,
    borrowed: usize,
    initial_slice: usize,
    /// Whether samples are at most `initial_slice` bytes, in a data segment of fixed size:
    /// iceoryx2 keeps a table of a few hundred kilobytes for every growable segment, in the
    /// publisher and in every subscriber's view of it (with a thousand agents, most of the
    /// world's memory and of each agent's).
    fixed: bool,
}

/// The largest Control sample: a reason of [`MAX_REASON`] bytes and the rest (a test pins it).
const CONTROL_SLICE: usize = MAX_REASON + 128;

/// The largest uplink sample (a State, Command or Ready with its header): fixed-size
/// messages, the largest under 70 bytes (a test pins that they fit).
const UPLINK_SLICE: usize = 128;

/// Room for processes beyond the roster: the launcher, a restarted observer, a tool that
/// listens in.
const SPARE: usize = 4;

/// Publishers gone with samples unread or borrowed that an agent's subscriber keeps track of
/// (see `connect`): every publisher of the channels it hears, and at least its borrow limit.
const AGENT_EXPIRED_CONNECTIONS: usize = 2 * SPARE;

/// Downlink samples an agent may have queued: about four ticks of Sense and Frame.
const DOWNLINK_BUFFER: usize = 8;

/// Subscribers of a broadcast channel assumed to hold on to different samples at once; see
/// [`preallocated_samples`].
const STRAGGLERS: usize = 32;

/// About the longest one `drain` goes on (timed from its first look at the clock, at its
/// [`DRAIN_CLOCK_EVERY`]th sample): under a steady stream (a thousand agents saying hello
/// while the world is short of CPU) it would otherwise never return, and the caller never
/// get to its other work (the world's heartbeat). What is left waits for the next drain, and
/// `wait` returns at once for it.
const DRAIN_SLICE: Duration = Duration::from_millis(50);

/// How often `wait` looks for a termination request at most, unless a signal interrupts it
/// or it times out. A Ctrl-C that comes while the process works (not while it waits) is
/// noticed by the first wait that returns 5 ms or more after the last look: while messages
/// come, within a few milliseconds; idle, when a wait times out, as before.
const TERMINATION_CHECK_INTERVAL: Duration = Duration::from_millis(5);

/// Samples a drain receives between two looks at the clock for [`DRAIN_SLICE`].
const DRAIN_CLOCK_EVERY: usize = 32;

/// How long `publish` waits for a subscriber to give back a sample when the pool is empty.
const POOL_PATIENCE: Duration = Duration::from_secs(2);

/// Samples a publisher on `channel` preallocates. iceoryx2 reserves, per publisher,
/// subscribers x (buffer + borrowed) samples, and every connection's queues are as long: for
/// a channel that every agent subscribes to, that grows as N² (8 GiB of shared memory with
/// 1000 agents). But a broadcast sample goes to every subscriber at once: the queues all
/// hold the same, most recent `buffer` samples, and only a subscriber that stalls while
/// borrowing keeps older ones. So broadcast channels reserve for [`STRAGGLERS`] such
/// subscribers; beyond that `publish` waits a little for samples to come back.
fn preallocated_samples(limits: &Limits, worst_case: usize) -> usize {
    let loans = 2;
    let bounded = limits.buffer + limits.history + limits.borrowed * limits.subscribers.min(STRAGGLERS) + loans;
    bounded.min(worst_case)
}

fn limits(channel: Channel, sizing: &Sizing) -> Limits {
    let limits = whole_channel_limits(channel, sizing);
    match shards(channel, sizing) {
        1 => limits,
        // A shard's publishers are its robots' agents and the same room for more.
        shards => Limits {
            publishers: sizing.robots.div_ceil(shards) + SPARE,
            ..limits
        },
    }
}

fn whole_channel_limits(channel: Channel, sizing: &Sizing) -> Limits {
    let robots = sizing.robots.max(1);
    let everyone = robots + SPARE;
    let queue = sizing.queue.max(1);
    let base = Limits {
        publishers: 1,
        subscribers: SPARE,
        nodes: everyone,
        history: 0,
        buffer: queue,
        borrowed: 2,
        initial_slice: 256,
        fixed: false,
    };
    match channel {
        Channel::Setup => Limits {
            subscribers: everyone,
            history: 1,
            buffer: 2,
            initial_slice: 4096 + 128 * robots,
            ..base
        },
        Channel::Control => Limits {
            publishers: SPARE,
            subscribers: everyone,
            initial_slice: CONTROL_SLICE,
            fixed: true,
            ..base
        },
        Channel::Downlink => Limits {
            subscribers: everyone,
            // Read within a tick or two: a short queue keeps the pool small (it holds
            // subscribers x (buffer + borrowed) samples, though only those in use are touched).
            buffer: DOWNLINK_BUFFER,
            // An agent drains Sense and Frame one after the other: one held, one received.
            borrowed: 4,
            // The larger of a Frame (at most 44 bytes a broadcast: a record and a cell of the
            // index) and a Sense batch (an offset, the
            // pose, the lost-robot bitmap and a few movers a robot).
            initial_slice: 64 + robots * (96 + robots.div_ceil(8)).max(48),
            ..base
        },
        // Room for a few more agents than robots: a second process claiming a taken id (which
        // the world refuses) or one restarted while its dead predecessor's port is not yet
        // cleaned up must not take the place of a robot's own agent.
        Channel::Uplink => Limits {
            publishers: everyone,
            subscribers: if sizing.direct { everyone } else { SPARE },
            initial_slice: UPLINK_SLICE,
            fixed: true,
            ..base
        },
        Channel::Commands => Limits {
            publishers: everyone,
            initial_slice: UPLINK_SLICE,
            fixed: true,
            ..base
        },
        Channel::Truth => Limits {
            // The observer must see every tick: a deep queue lets it fall behind for a while.
            buffer: queue.max(256),
            // A robot's truth: its state and what its last decision reported, at most 48 bytes.
            initial_slice: 64 + 48 * robots,
            ..base
        },
    }
}

impl Endpoint {
    fn service_name(&self, service: Service) -> Result<ServiceName, OpenError> {
        let name = if shards(service.channel, &self.sizing) > 1 {
            format!("orca-swarm/{}/{}-{}", self.space, service.channel.name(), service.shard)
        } else {
            format!("orca-swarm/{}/{}", self.space, service.channel.name())
        };
        ServiceName::new(&name).map_err(|error| backend_error(name, error))
    }

    /// Opens (or creates) the pair of services of a channel, retrying while another process is
    /// halfway through creating them.
    fn open_services(&self, service: Service) -> Result<(PubSub, Event), OpenError> {
        let name = self.service_name(service)?;
        let limits = limits(service.channel, &self.sizing);
        let channel = service.channel;
        let deadline = Instant::now() + OPEN_PATIENCE;
        let pubsub = loop {
            let result = self
                .node
                .service_builder(&name)
                .publish_subscribe::<[u8]>()
                .user_header::<Tag>()
                .max_publishers(limits.publishers)
                .max_subscribers(limits.subscribers)
                .max_nodes(limits.nodes)
                .history_size(limits.history)
                .subscriber_max_buffer_size(limits.buffer)
                .subscriber_max_borrowed_samples(limits.borrowed)
                .enable_safe_overflow(true)
                .open_or_create();
            match result {
                Ok(service) => break service,
                Err(error) if Instant::now() < deadline && pubsub_is_transient(&error) => {
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(error) => return Err(backend_error(format!("service {}", name.as_str()), error)),
            }
        };
        let notifiers = match channel {
            // Setup subscribers notify too (JOINED).
            Channel::Setup => limits.publishers + limits.subscribers,
            _ => limits.publishers,
        };
        let event = loop {
            let result = self
                .node
                .service_builder(&name)
                .event()
                .max_notifiers(notifiers)
                .max_listeners(limits.subscribers + 1)
                .max_nodes(limits.nodes)
                .event_id_max_value(1)
                .open_or_create();
            match result {
                Ok(service) => break service,
                Err(error) if Instant::now() < deadline && event_is_transient(&error) => {
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(error) => return Err(backend_error(format!("event service {}", name.as_str()), error)),
            }
        };
        Ok((pubsub, event))
    }

    /// This endpoint's publisher on `channel`, opened on first use.
    fn channel_publisher(&mut self, service: Service) -> Result<usize, OpenError> {
        if let Some(index) = self.channel_publishers.iter().position(|open| open.service == service) {
            return Ok(index);
        }
        let channel = service.channel;
        let (pubsub, event) = self.open_services(service)?;
        let limits = limits(channel, &self.sizing);
        let publisher = pubsub
            .publisher_builder()
            .override_sample_preallocation(move |worst_case| preallocated_samples(&limits, worst_case))
            .initial_max_slice_len(limits.initial_slice)
            .allocation_strategy(if limits.fixed {
                AllocationStrategy::Static
            } else {
                AllocationStrategy::PowerOfTwo
            })
            .create()
            .map_err(|error| backend_error(format!("publisher on {}", channel.name()), error))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|error| backend_error(format!("notifier on {}", channel.name()), error))?;
        if channel == Channel::Setup && self.joiners.is_none() {
            let listener = event
                .listener_builder()
                .create()
                .map_err(|error| backend_error("listener for Setup joiners", error))?;
            self.joiners = Some(listener);
        }
        self.channel_publishers.push(ChannelPublisher {
            service,
            fixed_slice: limits.fixed.then_some(limits.initial_slice),
            publisher,
            notifier,
            _services: (pubsub, event),
        });
        Ok(self.channel_publishers.len() - 1)
    }

    /// This endpoint's subscriber on `channel`, opened on first use.
    fn channel_subscriber(&mut self, service: Service) -> Result<usize, OpenError> {
        if let Some(index) = self
            .channel_subscribers
            .iter()
            .position(|open| open.as_ref().is_some_and(|open| open.service == service))
        {
            return Ok(index);
        }
        let channel = service.channel;
        let (pubsub, event) = self.open_services(service)?;
        let limits = limits(channel, &self.sizing);
        let mut builder = pubsub.subscriber_builder().buffer_size(limits.buffer);
        if limits.history > 0 {
            builder = builder.history_request(limits.history);
        }
        let subscriber = builder
            .create()
            .map_err(|error| backend_error(format!("subscriber on {}", channel.name()), error))?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|error| backend_error(format!("listener on {}", channel.name()), error))?;
        if channel == Channel::Setup {
            // Tell the world's endpoint that someone wants the retained Setup.
            let notifier = event
                .notifier_builder()
                .create()
                .map_err(|error| backend_error("notifier for Setup", error))?;
            // Nobody listening yet is fine: the world sends history when it connects.
            let _ = notifier.notify_with_custom_event_id(JOINED);
        }
        self.channel_subscribers.push(Some(ChannelSubscriber {
            service,
            sharded: shards(channel, &self.sizing) > 1,
            subscriber,
            listener,
            hold_limit: limits.borrowed.saturating_sub(1),
            may_have_samples: true,
            _services: (pubsub, event),
        }));
        Ok(self.channel_subscribers.len() - 1)
    }
}

/// Whether opening or creating a publish-subscribe service failed only because another
/// process of the run is creating it (or a crashed one left it half-made, which
/// `open_or_create` repairs) at this moment: tried again until the deadline. Matched by
/// variant, so that an iceoryx2 upgrade that renames one fails to compile here.
fn pubsub_is_transient(error: &PublishSubscribeOpenOrCreateError) -> bool {
    match error {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(open) => matches!(
            open,
            PublishSubscribeOpenError::DoesNotExist
                | PublishSubscribeOpenError::InternalFailure
                | PublishSubscribeOpenError::ServiceInCorruptedState
                | PublishSubscribeOpenError::HangsInCreation
        ),
        PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(create) => matches!(
            create,
            PublishSubscribeCreateError::AlreadyExists
                | PublishSubscribeCreateError::IsBeingCreatedByAnotherInstance
                | PublishSubscribeCreateError::InternalFailure
                | PublishSubscribeCreateError::ServiceInCorruptedState
                | PublishSubscribeCreateError::HangsInCreation
        ),
        PublishSubscribeOpenOrCreateError::SystemInFlux => true,
    }
}

/// [`pubsub_is_transient`] for the event service of a channel.
fn event_is_transient(error: &EventOpenOrCreateError) -> bool {
    match error {
        EventOpenOrCreateError::EventOpenError(open) => matches!(
            open,
            EventOpenError::DoesNotExist
                | EventOpenError::InternalFailure
                | EventOpenError::ServiceInCorruptedState
                | EventOpenError::HangsInCreation
        ),
        EventOpenOrCreateError::EventCreateError(create) => matches!(
            create,
            EventCreateError::AlreadyExists
                | EventCreateError::IsBeingCreatedByAnotherInstance
                | EventCreateError::InternalFailure
                | EventCreateError::ServiceInCorruptedState
        ),
        EventOpenOrCreateError::SystemInFlux => true,
    }
}

/// Connects `peer` to `run`. Every peer of the run must pass the same `sizing`.
pub fn connect(run: &RunId, peer: Peer, sizing: Sizing) -> Result<Endpoint, OpenError> {
    open(run.as_str().to_string(), peer, sizing)
}

/// Connects `peer` to the robots of `run` behind one bridge, in their own `domain` (a name
/// of the run id's characters): the bridge joins it as [`Peer::World`], for which it stands
/// in there, and its robots as themselves. Peers of other domains, or of none, never meet them.
pub fn connect_in(run: &RunId, domain: &str, peer: Peer, sizing: Sizing) -> Result<Endpoint, OpenError> {
    RunId::new(domain).map_err(|error| OpenError::Backend {
        backend: BACKEND,
        what: format!("the domain {domain:?}"),
        message: error.to_string(),
    })?;
    open(format!("{run}@{domain}"), peer, sizing)
}

fn open(space: String, peer: Peer, sizing: Sizing) -> Result<Endpoint, OpenError> {
    quiet_logs();
    crate::transport::raise_open_files_limit();
    let mut config = run_config()?;
    if matches!(peer, Peer::Robot(_)) && !sizing.direct {
        // A subscriber keeps room for this many publishers that left with samples unread or
        // borrowed, a few kilobytes each (iceoryx2's default is 128: about half a megabyte
        // per subscriber). An agent of the relay medium hears at most SPARE publishers on a
        // channel (Control's); below a subscriber's borrow limit iceoryx2 takes that instead.
        config.defaults.publish_subscribe.subscriber_expired_connection_buffer = AGENT_EXPIRED_CONNECTIONS;
    }
    let name = NodeName::new(&node_name(&space, peer)).map_err(|error| backend_error("node name", error))?;
    let node = NodeBuilder::new()
        .name(&name)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(|error| backend_error("node", error))?;
    if peer == Peer::World {
        // Stale resources of an earlier run with this id, whose processes died.
        node.try_cleanup_dead_nodes();
    }
    Ok(Endpoint {
        peer,
        space,
        sizing,
        node,
        config,
        publishers: Vec::new(),
        channel_publishers: Vec::new(),
        subscriptions: Vec::new(),
        channel_subscribers: Vec::new(),
        joiners: None,
        alive: BTreeSet::new(),
        known_nodes: HashMap::new(),
        poll_fds: Vec::new(),
        termination_asked: Instant::now(),
    })
}

/// iceoryx2 logs warnings (such as "no config file") to stderr: errors only, unless
/// `IOX2_LOG_LEVEL` says otherwise.
pub(crate) fn quiet_logs() {
    static LOG_LEVEL: std::sync::Once = std::sync::Once::new();
    LOG_LEVEL.call_once(|| set_log_level_from_env_or(LogLevel::Error));
}

impl Endpoint {
    /// As [`Transport::wait`], and also woken when `also` becomes readable (a process that
    /// hears another transport too: the bridge, whose zenoh side signals a descriptor).
    pub fn wait_on(&mut self, timeout: Duration, also: Option<std::os::fd::RawFd>) -> Result<(), WaitError> {
        let failed = |error: &dyn std::fmt::Debug| WaitError::Backend {
            backend: BACKEND,
            message: format!("{error:?}"),
        };
        // Samples may already be waiting (held for a subscription, sent before this
        // subscriber's listener existed, history, or notified and not yet drained): do not
        // sleep on them.
        let mut waiting = false;
        for open in self.channel_subscribers.iter_mut().flatten() {
            if open.sharded && !open.may_have_samples {
                // A shard's listener can be left marked notified with no datagram to wake
                // the poll (a notification that lands while the listener empties its
                // socket): every later notifier then skips the datagram. Only a read clears
                // that; the world reads its shards' listeners before it sleeps.
                let _ = open.listener.try_wait(|_| open.may_have_samples = true);
                waiting |= open.may_have_samples;
                continue;
            }
            if !open.may_have_samples {
                continue;
            }
            // If iceoryx2 cannot tell, the flag stays, so that the next drain receives and
            // reports what fails; the wait still sleeps (a lasting failure must not spin).
            if let Ok(has) = open.subscriber.has_samples() {
                open.may_have_samples = has;
                waiting |= has;
            }
        }
        let pending = waiting || self.subscriptions.iter().flatten().any(|open| !open.held.is_empty());
        // Whether to ask about termination whatever the time since the last look: a signal
        // cut the wait short, or it slept its whole timeout (idle, the look costs nothing).
        let mut must_ask = false;
        if !pending {
            // The listeners' descriptors, polled in one system call: what a WaitSet does,
            // without building one (and opening /proc) on every wait.
            self.poll_fds.clear();
            let listeners = self
                .channel_subscribers
                .iter()
                .flatten()
                .map(|open| &open.listener)
                .chain(self.joiners.iter());
            for listener in listeners {
                // SAFETY: the descriptor stays owned by the listener, which outlives the poll.
                let fd = unsafe { listener.file_descriptor().native_handle() };
                self.poll_fds.push(libc::pollfd {
                    fd,
                    events: libc::POLLIN,
                    revents: 0,
                });
            }
            self.poll_fds.extend(also.map(|fd| libc::pollfd {
                fd,
                events: libc::POLLIN,
                revents: 0,
            }));
            if self.poll_fds.is_empty() {
                // The node's own sleep reports a termination request.
                if self.node.wait(timeout).is_err() {
                    return Err(WaitError::Interrupted);
                }
            } else {
                let timeout = libc::timespec {
                    tv_sec: timeout.as_secs().min(i32::MAX as u64) as libc::time_t,
                    tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
                };
                // SAFETY: the array and the timespec live across the call; no signal mask.
                let ready = unsafe {
                    libc::ppoll(
                        self.poll_fds.as_mut_ptr(),
                        self.poll_fds.len() as libc::nfds_t,
                        &timeout,
                        std::ptr::null(),
                    )
                };
                if ready < 0 {
                    let error = std::io::Error::last_os_error();
                    if error.kind() != std::io::ErrorKind::Interrupted {
                        return Err(failed(&error));
                    }
                    must_ask = true;
                }
                must_ask |= ready == 0;
            }
        }
        // Consume the notifications: the samples themselves are drained by `drain`.
        for open in self.channel_subscribers.iter_mut().flatten() {
            let mut notified = false;
            let _ = open.listener.try_wait(|_| notified = true);
            open.may_have_samples |= notified;
        }
        let mut joined = false;
        if let Some(listener) = &self.joiners {
            let _ = listener.try_wait(|activation| joined |= activation.id == JOINED);
        }
        // A late Setup subscriber: connect it, which hands it the retained Setup, and wake it.
        // Only then: the other publishers connect new subscribers when they send.
        if joined {
            for open in self
                .channel_publishers
                .iter()
                .filter(|open| open.service.channel == Channel::Setup)
            {
                let _ = open.publisher.update_connections();
                let _ = open.notifier.notify();
            }
        }
        // Ctrl-C and SIGTERM set iceoryx2's termination flag; the node reports it. Asking
        // takes a process-wide lock, which was a few percent of an agent's time when asked
        // on every wake-up: now when a signal cut the wait short or it timed out, and else
        // once the last look is TERMINATION_CHECK_INTERVAL old.
        let now = Instant::now();
        if !must_ask && now.duration_since(self.termination_asked) < TERMINATION_CHECK_INTERVAL {
            return Ok(());
        }
        self.termination_asked = now;
        match self.node.wait(Duration::ZERO) {
            Ok(()) => Ok(()),
            Err(_) => Err(WaitError::Interrupted),
        }
    }

    /// Opens a publisher on `topic` whatever this peer may publish itself: for a bridge,
    /// which publishes here, standing in for the world, the States that robots elsewhere sent
    /// (the direct medium). It vouches for nobody: receivers check every header, as always on
    /// ipc.
    pub fn advertise_forwarded(&mut self, topic: Topic) -> Result<PublisherId, OpenError> {
        let channel = self.channel_publisher(service_of(topic, &self.sizing))?;
        self.publishers.push((topic, channel));
        Ok(PublisherId(self.publishers.len() - 1))
    }
}

impl Transport for Endpoint {
    fn backend(&self) -> &'static str {
        BACKEND
    }

    fn peer(&self) -> Peer {
        self.peer
    }

    fn advertise(&mut self, topic: Topic) -> Result<PublisherId, OpenError> {
        if !may_publish(self.peer, topic) {
            return Err(OpenError::NotAllowed { peer: self.peer, topic });
        }
        self.advertise_forwarded(topic)
    }

    fn subscribe(&mut self, subscription: Subscription) -> Result<SubscriberId, OpenError> {
        let channel = channel_of(subscription.kind(), &self.sizing);
        // A subscription on a sharded channel is of every robot's messages: every shard.
        let channels = (0..shards(channel, &self.sizing))
            .map(|shard| self.channel_subscriber(Service { channel, shard }))
            .collect::<Result<Vec<_>, _>>()?;
        self.subscriptions.push(Some(OpenSubscription {
            subscription,
            channels,
            held: VecDeque::new(),
        }));
        Ok(SubscriberId(self.subscriptions.len() - 1))
    }

    fn publish(&mut self, publisher: PublisherId, payload: &[u8]) -> Result<(), SendError> {
        if payload.len() > DEFAULT_MAX_PAYLOAD {
            return Err(SendError::Oversized {
                len: payload.len(),
                max: DEFAULT_MAX_PAYLOAD,
            });
        }
        let &(topic, channel) = self
            .publishers
            .get(publisher.0)
            .ok_or(SendError::UnknownPublisher(publisher))?;
        if topic == Topic::Senses {
            // Its agents each read only their record: refuse here what none could read.
            Batch::open(payload)?;
        }
        let open = &self.channel_publishers[channel];
        if let Some(max) = open.fixed_slice
            && payload.len() > max
        {
            return Err(SendError::Oversized {
                len: payload.len(),
                max,
            });
        }
        let failed = |error: &dyn std::fmt::Debug| SendError::Backend {
            backend: BACKEND,
            message: format!("{topic:?}: {error:?}"),
        };
        let deadline = Instant::now() + POOL_PATIENCE;
        let mut sample = loop {
            match open.publisher.loan_slice_uninit(payload.len()) {
                Ok(sample) => break sample,
                // Every sample is held by some subscriber (see `preallocated_samples`).
                Err(LoanError::OutOfMemory) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(1));
                }
                Err(error) => return Err(failed(&error)),
            }
        };
        *sample.user_header_mut() = tag(topic.kind());
        sample
            .write_from_slice(payload)
            .send()
            .map_err(|error| failed(&error))?;
        open.notifier.notify().map_err(|error| failed(&error))?;
        Ok(())
    }

    fn drain(&mut self, subscriber: SubscriberId, deliver: &mut dyn FnMut(&[u8])) -> Result<usize, ReceiveError> {
        let open = self
            .subscriptions
            .get_mut(subscriber.0)
            .and_then(Option::as_mut)
            .ok_or(ReceiveError::UnknownSubscriber(subscriber))?;
        let subscription = open.subscription;
        let shards = open.channels.len();
        let mut count = 0;
        // What arrived earlier, while another subscription of the channel was drained.
        for held in std::mem::take(&mut open.held) {
            count += held.deliver(subscription, deliver);
        }
        for shard in 0..shards {
            // By index: the subscriptions are lent to `receive_into` below.
            let Some(channel) = self.subscriptions[subscriber.0]
                .as_ref()
                .map(|open| open.channels[shard])
            else {
                return Err(ReceiveError::UnknownSubscriber(subscriber));
            };
            // Borrowed in place (it is a kilobyte and a half: moving it out and back was a
            // copy each way on every drain).
            let Some(receiver) = self.channel_subscribers.get_mut(channel).and_then(Option::as_mut) else {
                return Err(ReceiveError::UnknownSubscriber(subscriber));
            };
            if receiver.sharded && !receiver.may_have_samples {
                // A shard holds nothing new unless it was notified since it was last emptied
                // (publishers notify after sending): asking its listener is one system call,
                // where iceoryx2's `receive` would look at every connection.
                let _ = receiver.listener.try_wait(|_| receiver.may_have_samples = true);
                if !receiver.may_have_samples {
                    continue;
                }
            }
            let me = (subscriber.0, subscription, channel);
            count += receive_into(receiver, &mut self.subscriptions, me, deliver)?;
        }
        Ok(count)
    }

    fn unsubscribe(&mut self, subscriber: SubscriberId) -> Result<(), ReceiveError> {
        let closed = self
            .subscriptions
            .get_mut(subscriber.0)
            .and_then(Option::take)
            .ok_or(ReceiveError::UnknownSubscriber(subscriber))?;
        // The last subscription of its channel closes the channel's subscriber and listener
        // too: no more wake-ups from there, and the publishers let go of their connections.
        for &channel in &closed.channels {
            let channel_in_use = self
                .subscriptions
                .iter()
                .flatten()
                .any(|open| open.channels.contains(&channel));
            if !channel_in_use && let Some(slot) = self.channel_subscribers.get_mut(channel) {
                *slot = None;
            }
        }
        Ok(())
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), WaitError> {
        self.wait_on(timeout, None)
    }

    fn departed(&mut self) -> Result<Vec<Peer>, WaitError> {
        let mut now_alive = BTreeSet::new();
        let mut dead = Vec::new();
        let (space, known) = (self.space.as_str(), &mut self.known_nodes);
        // A node whose details cannot be read this time (being written, or momentarily
        // inaccessible) is the peer it was at the last listing: not a departure.
        let mut listed_ids = Vec::new();
        let mut peer_of_node = |id: &UniqueNodeId, details: Option<&NodeDetails>| {
            listed_ids.push(*id);
            match details.and_then(|details| peer_of(space, details.name().as_str())) {
                Some(peer) => {
                    known.insert(*id, peer);
                    Some(peer)
                }
                None => known.get(id).copied(),
            }
        };
        let listed = Node::<ipc::Service>::list(&self.config, |state| {
            match state {
                NodeState::Alive(view) => {
                    if let Some(peer) = peer_of_node(view.id(), view.details().as_ref()) {
                        now_alive.insert(peer);
                    }
                }
                NodeState::Dead(view) => {
                    if let Some(peer) = peer_of_node(view.id(), view.details().as_ref()) {
                        dead.push((*view.id(), peer));
                    }
                    // The world cleans up after the dead (the agents do not scan).
                    let _ = view.try_remove_stale_resources();
                }
                NodeState::Inaccessible(id) | NodeState::Undefined(id) => {
                    if let Some(peer) = peer_of_node(&id, None) {
                        now_alive.insert(peer);
                    }
                }
            }
            CallbackProgression::Continue
        });
        // Forget the nodes that are gone from the list, and the dead (cleaned up just now).
        let listed_ids: std::collections::HashSet<UniqueNodeId> = listed_ids.into_iter().collect();
        self.known_nodes.retain(|id, _| listed_ids.contains(id));
        let dead: Vec<Peer> = dead
            .into_iter()
            .map(|(id, peer)| {
                self.known_nodes.remove(&id);
                peer
            })
            .collect();
        listed.map_err(|error| WaitError::Backend {
            backend: BACKEND,
            message: format!("listing nodes: {error:?}"),
        })?;
        now_alive.remove(&self.peer);
        let mut gone: Vec<Peer> = self.alive.difference(&now_alive).copied().collect();
        // A dead node is a departure even when another node of the same peer lives: a
        // process restarted at once after a crash must be told from its predecessor.
        for peer in dead {
            if !gone.contains(&peer) {
                gone.push(peer);
            }
        }
        gone.sort();
        self.alive = now_alive;
        Ok(gone)
    }
}

/// Removes the shared memory and files that dead orca-swarm processes left behind (of every
/// run); returns how many dead nodes were cleaned.
pub fn remove_stale_resources() -> Result<u64, OpenError> {
    quiet_logs();
    let config = run_config()?;
    let mut cleaned = 0;
    Node::<ipc::Service>::list(&config, |state| {
        if let NodeState::Dead(view) = state
            && view.try_remove_stale_resources().is_ok()
        {
            cleaned += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(|error| backend_error("listing nodes", error))?;
    Ok(cleaned)
}

/// What [`clean`] removed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Cleaned {
    /// Dead nodes whose shared memory and files were removed.
    pub dead_nodes: u64,
    /// Node directories of no live process that iceoryx2's own cleanup leaves (a process
    /// killed while it created its node leaves one that is neither alive nor dead to it).
    pub orphaned_directories: u64,
}

/// Removes what orca-swarm processes that died left behind, of every run: dead nodes' shared
/// memory and files ([`remove_stale_resources`]), then node directories of ours that are not
/// listed as alive, have no monitor (the liveness token every live node holds) and that
/// nothing has touched for `untouched_for` (a node being created now looks the same for a
/// moment, hence the wait), with what is left of their monitor files.
pub fn clean(untouched_for: std::time::Duration) -> Result<Cleaned, OpenError> {
    let dead_nodes = remove_stale_resources()?;
    let config = run_config()?;
    // Nodes that may belong to a live process; the others (dead ones whose removal failed,
    // undefined ones: killed halfway through their creation) are left to the age test below.
    let mut maybe_alive = std::collections::HashSet::new();
    Node::<ipc::Service>::list(&config, |state| {
        if matches!(state, NodeState::Alive(_) | NodeState::Inaccessible(_)) {
            maybe_alive.insert(state.node_id().value());
        }
        CallbackProgression::Continue
    })
    .map_err(|error| backend_error("listing nodes", error))?;
    let prefix = "orca_swarm_";
    let node_dir = node_dir(&config);
    let mut orphaned_directories = 0;
    let Ok(entries) = std::fs::read_dir(&node_dir) else {
        return Ok(Cleaned {
            dead_nodes,
            orphaned_directories,
        });
    };
    for entry in entries.filter_map(Result::ok) {
        let path = entry.path();
        let Some(id) = entry.file_name().to_str().and_then(|name| name.parse::<u128>().ok()) else {
            continue;
        };
        if !path.is_dir() || maybe_alive.contains(&id) {
            continue;
        }
        let Ok(files) = std::fs::read_dir(&path) else { continue };
        let files: Vec<_> = files.filter_map(Result::ok).collect();
        let ours = files
            .iter()
            .all(|file| file.file_name().to_str().is_some_and(|name| name.starts_with(prefix)));
        let untouched = |path: &std::path::Path| {
            std::fs::metadata(path)
                .and_then(|metadata| metadata.modified())
                .ok()
                .and_then(|modified| modified.elapsed().ok())
                .is_some_and(|age| age >= untouched_for)
        };
        // The node's monitor files sit beside its directory, named by its id.
        let monitors: Vec<std::path::PathBuf> = ["node_monitor", "node_monitor_context", "node_monitor_owner_lock"]
            .iter()
            .map(|suffix| node_dir.join(format!("{prefix}{id}.{suffix}")))
            .filter(|monitor| monitor.exists())
            .collect();
        // A node's monitor is its liveness token, made with it: a live node always has one.
        let has_monitor = node_dir.join(format!("{prefix}{id}.node_monitor")).exists();
        if ours
            && !has_monitor
            && untouched(&path)
            && files.iter().all(|file| untouched(&file.path()))
            && monitors.iter().all(|monitor| untouched(monitor))
            && std::fs::remove_dir_all(&path).is_ok()
        {
            for monitor in monitors {
                let _ = std::fs::remove_file(monitor);
            }
            orphaned_directories += 1;
        }
    }
    Ok(Cleaned {
        dead_nodes,
        orphaned_directories,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::BatchBuilder;

    #[test]
    fn a_runs_files_sit_on_tmpfs_when_the_machine_has_one() {
        let config = run_config().unwrap();
        if std::path::Path::new("/dev/shm").is_dir() {
            assert!(node_dir(&config).starts_with(TMPFS_ROOT), "{:?}", node_dir(&config));
            assert!(config.global.service_dir().to_string().starts_with(TMPFS_ROOT));
        }
    }

    #[test]
    fn a_robot_gets_its_record_nothing_or_for_a_corrupt_batch_an_empty_payload() {
        let mut batch = BatchBuilder::new(3);
        assert!(batch.push(1, b"one"));
        let bytes = batch.to_bytes();
        let got = |subscription, payload: &[u8]| {
            let mut got = Vec::new();
            let count = deliver_to(subscription, payload, &mut |record| got.push(record.to_vec()));
            assert_eq!(count, got.len());
            got
        };
        assert_eq!(got(Subscription::Sense(1), &bytes), vec![b"one".to_vec()]);
        assert!(got(Subscription::Sense(0), &bytes).is_empty());
        // Not a batch: handed on empty, so that the codec rejects it and it is counted.
        assert_eq!(got(Subscription::Sense(1), &bytes[..6]), vec![Vec::<u8>::new()]);
        // Other kinds go through whole.
        assert_eq!(got(Subscription::Frame, &bytes), vec![bytes.clone()]);
    }

    #[test]
    fn only_the_channels_the_world_alone_reads_are_sharded_and_every_robot_has_one() {
        let relay = Sizing::new(1000);
        let direct = Sizing { direct: true, ..relay };
        assert_eq!(shards(Channel::Uplink, &relay), 1000usize.div_ceil(SHARD_ROBOTS));
        assert_eq!(
            shards(Channel::Uplink, &direct),
            1,
            "every agent reads the direct uplink"
        );
        assert_eq!(shards(Channel::Commands, &direct), 1000usize.div_ceil(SHARD_ROBOTS));
        assert_eq!(shards(Channel::Downlink, &relay), 1);
        assert_eq!(shards(Channel::Uplink, &Sizing::new(16)), 1);
        // A shard has room for its robots' agents: ids beyond the roster (refused by the
        // world, but they may connect) land in some shard too.
        let per_shard = limits(Channel::Uplink, &relay).publishers;
        let mut in_shard = vec![0; shards(Channel::Uplink, &relay)];
        for robot in 0..1000 {
            let service = service_of(Topic::State(robot), &relay);
            assert_eq!(service, service_of(Topic::Command(robot), &relay));
            in_shard[service.shard] += 1;
        }
        assert!(in_shard.iter().all(|&count| count + SPARE <= per_shard), "{in_shard:?}");
        assert_eq!(service_of(Topic::State(u32::MAX), &relay).channel, Channel::Uplink);
    }

    /// Robots of several shards publish every uplink kind; the world gets each robot's
    /// messages, each kind apart, draining with and without waiting first.
    #[test]
    fn the_world_hears_every_shard_of_the_uplink() {
        let sizing = Sizing::new(70);
        assert_eq!(shards(Channel::Uplink, &sizing), 3);
        let run = RunId::new(&format!("ipc-shards-{}", std::process::id())).unwrap();
        let mut world = connect(&run, Peer::World, sizing).unwrap();
        let states = world.subscribe(Subscription::States).unwrap();
        let commands = world.subscribe(Subscription::Commands).unwrap();
        let readys = world.subscribe(Subscription::Readys).unwrap();
        let robots = [0u32, 31, 32, 33, 64, 69];
        let mut agents: Vec<_> = robots
            .iter()
            .map(|&robot| {
                let mut agent = connect(&run, Peer::Robot(robot), sizing).unwrap();
                let ports = [Topic::State(robot), Topic::Command(robot), Topic::Ready(robot)]
                    .map(|topic| agent.advertise(topic).unwrap());
                (robot, agent, ports)
            })
            .collect();
        for round in 0..2u8 {
            for (robot, agent, ports) in &mut agents {
                for (kind, port) in ports.iter().enumerate() {
                    agent.publish(*port, &[round, kind as u8, *robot as u8]).unwrap();
                }
            }
            let mut got: [Vec<Vec<u8>>; 3] = Default::default();
            let deadline = Instant::now() + Duration::from_secs(10);
            while got.iter().any(|kind| kind.len() < robots.len()) && Instant::now() < deadline {
                // The second round drains before it waits: what was sent since the shard was
                // last emptied is there without a wait.
                if round == 0 {
                    world.wait(Duration::from_millis(50)).unwrap();
                }
                for (kind, subscriber) in [states, commands, readys].into_iter().enumerate() {
                    world
                        .drain(subscriber, &mut |payload| got[kind].push(payload.to_vec()))
                        .unwrap();
                }
            }
            for (kind, payloads) in got.iter_mut().enumerate() {
                payloads.sort();
                let wanted: Vec<Vec<u8>> = robots
                    .iter()
                    .map(|&robot| vec![round, kind as u8, robot as u8])
                    .collect();
                assert_eq!(*payloads, wanted, "round {round}, kind {kind}");
            }
        }
    }

    /// Uplink samples live in fixed-size slots: the largest of each kind must fit.
    #[test]
    fn the_largest_uplink_messages_fit_the_uplink_slot() {
        use crate::message::{Command, Header, Message, Ready, Share, State};
        let header = Header {
            version: u16::MAX,
            run: u64::MAX,
            tick: u64::MAX,
            sender: Peer::Robot(u32::MAX),
            incarnation: u32::MAX,
        };
        let robot = u32::MAX;
        let speed = glam::Vec2::splat(f32::MAX);
        for message in [
            Message::State(State {
                robot,
                position: speed,
                velocity: speed,
                radius: f32::MAX,
            }),
            Message::Command(Command {
                robot,
                velocity: speed,
                fallback: true,
                nearest: Some(Share {
                    neighbor: u32::MAX,
                    share: 1.0,
                }),
            }),
            Message::Ready(Ready { robot }),
        ] {
            let bytes = crate::codec::encode(header, &message).unwrap();
            assert!(bytes.len() <= UPLINK_SLICE, "{} bytes: {message:?}", bytes.len());
        }
        // Control too, with the longest reason a Control may have (any longer is cut).
        let reason = "é".repeat(MAX_REASON);
        let control = crate::message::Control::new(
            crate::message::ControlKind::Refused {
                robot,
                incarnation: u32::MAX,
            },
            reason,
        );
        assert!(control.reason.len() <= MAX_REASON && control.reason.ends_with('…'));
        let bytes = crate::codec::encode(header, &Message::Control(control)).unwrap();
        assert!(bytes.len() <= CONTROL_SLICE, "{} bytes", bytes.len());
        assert!(limits(Channel::Control, &Sizing::new(16)).fixed);
        assert!(limits(Channel::Uplink, &Sizing::new(16)).fixed);
        assert!(limits(Channel::Commands, &Sizing::new(16)).fixed);
    }

    #[test]
    fn broadcast_pools_stay_small_with_many_subscribers() {
        let sizing = Sizing::new(1000);
        for channel in [
            Channel::Setup,
            Channel::Control,
            Channel::Downlink,
            Channel::Uplink,
            Channel::Commands,
            Channel::Truth,
        ] {
            let limits = limits(channel, &sizing);
            let worst_case = limits.subscribers * (limits.buffer + limits.borrowed) + limits.history + 2;
            let reserved = preallocated_samples(&limits, worst_case);
            assert!(reserved <= worst_case);
            assert!(reserved <= 300, "{channel:?} reserves {reserved} samples");
            assert!(
                reserved >= limits.buffer + limits.history + limits.borrowed,
                "{channel:?}"
            );
        }
    }
}
