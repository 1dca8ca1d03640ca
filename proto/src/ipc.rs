//! iceoryx2 0.10: zero-copy shared memory between the processes of one machine.
//!
//! Every topic is a publish-subscribe service of `[u8]` slices (the codec's bytes) plus an
//! event service of the same name: a publisher sends a sample, then notifies; a subscriber's
//! listener wakes the waiting process (its descriptors are polled in one call, as a WaitSet
//! does, without building a WaitSet on every wait). A subscriber reads each sample in place
//! ([`Transport::drain`] hands out the shared-memory slice itself), so the Frame of a tick is
//! one sample that every agent reads without a copy.
//!
//! Names: services `orca-swarm/<run>/<message>` (`.../sense/<id>` per robot), nodes
//! `<run>/<peer>`, all under the file prefix `orca_swarm_`, so that runs never meet.
//!
//! Sizing: every limit (publishers, subscribers, nodes, queue depth) comes from [`Sizing`];
//! every peer of a run must connect with the same sizing, or opening a service fails with a
//! clear error. iceoryx2's own dead-node scans on every node creation, service open and drop
//! are switched off (with 1000 agents they cost minutes and gigabytes): dead peers are found
//! by [`Transport::departed`], which also removes their stale resources.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::codec::{DEFAULT_MAX_PAYLOAD, RunId};
use crate::message::{MessageKind, Peer};
use crate::transport::{
    OpenError, PublisherId, ReceiveError, SendError, Sizing, Subscription, SubscriberId, Topic, Transport, WaitError,
    may_publish,
};

const BACKEND: &str = "ipc";

/// How long to retry opening a service that another process is creating right now.
const OPEN_PATIENCE: Duration = Duration::from_secs(10);

/// The event id a late Setup subscriber sends, so that the world's endpoint wakes and hands
/// it the retained Setup.
const JOINED: EventId = EventId::new(1);

type PubSub = publish_subscribe::PortFactory<ipc::Service, [u8], ()>;
type Event = event::PortFactory<ipc::Service>;

struct OpenPublisher {
    topic: Topic,
    publisher: Publisher<ipc::Service, [u8], ()>,
    notifier: Notifier<ipc::Service>,
    // Ports keep their services alive; the factories are kept for update_connections.
    _services: (PubSub, Event),
}

struct OpenSubscriber {
    subscriber: Subscriber<ipc::Service, [u8], ()>,
    listener: Listener<ipc::Service>,
    _services: (PubSub, Event),
}

/// One peer's connection to a run over shared memory.
pub struct Endpoint {
    peer: Peer,
    run: RunId,
    sizing: Sizing,
    node: Node<ipc::Service>,
    config: Config,
    publishers: Vec<OpenPublisher>,
    subscribers: Vec<OpenSubscriber>,
    /// Hears late Setup subscribers (only where Setup is published).
    joiners: Option<Listener<ipc::Service>>,
    /// Peers seen alive by `departed`, to notice the ones that left cleanly.
    alive: BTreeSet<Peer>,
    /// Scratch of `wait`.
    poll_fds: Vec<libc::pollfd>,
}

fn backend_error(what: impl Into<String>, error: impl std::fmt::Debug) -> OpenError {
    OpenError::Backend {
        backend: BACKEND,
        what: what.into(),
        message: format!("{error:?}"),
    }
}

/// The node name of a peer: `<run>/world`, `<run>/observer`, `<run>/launcher`,
/// `<run>/robot-<id>`.
fn node_name(run: &RunId, peer: Peer) -> String {
    match peer {
        Peer::World => format!("{run}/world"),
        Peer::Observer => format!("{run}/observer"),
        Peer::Launcher => format!("{run}/launcher"),
        Peer::Robot(id) => format!("{run}/robot-{id}"),
    }
}

/// The peer of a node of `run`; `None` for other runs' nodes.
fn peer_of(run: &RunId, node_name: &str) -> Option<Peer> {
    let role = node_name.strip_prefix(run.as_str())?.strip_prefix('/')?;
    match role {
        "world" => Some(Peer::World),
        "observer" => Some(Peer::Observer),
        "launcher" => Some(Peer::Launcher),
        other => other.strip_prefix("robot-")?.parse().ok().map(Peer::Robot),
    }
}

/// The iceoryx2 configuration of every run: orca-swarm's own file prefix (iceoryx2 keeps one
/// small management segment per prefix for good, so not one per run), no automatic dead-node
/// scans.
pub fn run_config() -> Result<Config, OpenError> {
    let mut config = Config::global_config().clone();
    config.global.prefix =
        FileName::new(b"orca_swarm_").map_err(|error| backend_error("the file prefix", error))?;
    config.global.node.cleanup_dead_nodes_on_creation = false;
    config.global.node.cleanup_dead_nodes_on_destruction = false;
    config.global.service.cleanup_dead_nodes_on_open = false;
    Ok(config)
}

/// Limits of one topic's services.
#[derive(Clone, Copy, Debug)]
struct Limits {
    publishers: usize,
    subscribers: usize,
    nodes: usize,
    history: usize,
    buffer: usize,
    initial_slice: usize,
}

/// Room for processes beyond the roster: the launcher, a restarted observer, a tool that
/// listens in.
const SPARE: usize = 4;

fn limits(kind: MessageKind, sizing: &Sizing) -> Limits {
    let robots = sizing.robots.max(1);
    let everyone = robots + SPARE;
    let queue = sizing.queue.max(1);
    let base = Limits {
        publishers: 1,
        subscribers: SPARE,
        nodes: everyone,
        history: 0,
        buffer: queue,
        initial_slice: 256,
    };
    match kind {
        MessageKind::Setup => Limits {
            subscribers: everyone,
            history: 1,
            buffer: 2,
            initial_slice: 4096 + 128 * robots,
            ..base
        },
        MessageKind::Sense => Limits { nodes: SPARE, ..base },
        MessageKind::State => Limits {
            publishers: robots,
            subscribers: if sizing.direct { everyone } else { SPARE },
            initial_slice: 64,
            ..base
        },
        MessageKind::Frame => Limits {
            subscribers: everyone,
            // A frame is read within its tick: a short queue keeps the pool small (the pool
            // holds subscribers x (buffer + borrowed) samples).
            buffer: 2,
            initial_slice: 64 + 48 * robots,
            ..base
        },
        MessageKind::Command => Limits {
            publishers: robots,
            initial_slice: 64,
            ..base
        },
        MessageKind::Truth => Limits {
            // The observer must see every tick: a deep queue lets it fall behind for a while.
            buffer: queue.max(256),
            initial_slice: 64 + 24 * robots,
            ..base
        },
        MessageKind::Control => Limits {
            publishers: SPARE,
            subscribers: everyone,
            ..base
        },
    }
}

impl Endpoint {
    fn service_name(&self, kind: MessageKind, robot: Option<u32>) -> Result<ServiceName, OpenError> {
        let name = match robot {
            Some(id) => format!("orca-swarm/{}/{}/{id}", self.run, kind.name()),
            None => format!("orca-swarm/{}/{}", self.run, kind.name()),
        };
        ServiceName::new(&name).map_err(|error| backend_error(name, error))
    }

    /// Opens (or creates) the pair of services of a topic, retrying while another process is
    /// halfway through creating them.
    fn open_services(&self, kind: MessageKind, robot: Option<u32>) -> Result<(PubSub, Event), OpenError> {
        let name = self.service_name(kind, robot)?;
        let limits = limits(kind, &self.sizing);
        let deadline = Instant::now() + OPEN_PATIENCE;
        let pubsub = loop {
            let result = self
                .node
                .service_builder(&name)
                .publish_subscribe::<[u8]>()
                .max_publishers(limits.publishers)
                .max_subscribers(limits.subscribers)
                .max_nodes(limits.nodes)
                .history_size(limits.history)
                .subscriber_max_buffer_size(limits.buffer)
                .subscriber_max_borrowed_samples(2)
                .enable_safe_overflow(true)
                .open_or_create();
            match result {
                Ok(service) => break service,
                Err(error) if Instant::now() < deadline && is_transient(&format!("{error:?}")) => {
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(error) => return Err(backend_error(format!("service {}", name.as_str()), error)),
            }
        };
        let notifiers = match kind {
            // Setup subscribers notify too (JOINED).
            MessageKind::Setup => limits.publishers + limits.subscribers,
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
                Err(error) if Instant::now() < deadline && is_transient(&format!("{error:?}")) => {
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(error) => return Err(backend_error(format!("event service {}", name.as_str()), error)),
            }
        };
        Ok((pubsub, event))
    }
}

/// Errors of a service that is being created or removed by another process at this moment.
fn is_transient(error: &str) -> bool {
    ["IsBeingCreatedByAnotherInstance", "InternalFailure", "DoesNotExist", "AlreadyExists", "ServiceInCorruptedState", "HangsInCreation"]
        .iter()
        .any(|name| error.contains(name))
}

/// Connects `peer` to `run`. Every peer of the run must pass the same `sizing`.
pub fn connect(run: &RunId, peer: Peer, sizing: Sizing) -> Result<Endpoint, OpenError> {
    quiet_logs();
    raise_file_limit();
    let config = run_config()?;
    let name = NodeName::new(&node_name(run, peer)).map_err(|error| backend_error("node name", error))?;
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
        run: run.clone(),
        sizing,
        node,
        config,
        publishers: Vec::new(),
        subscribers: Vec::new(),
        joiners: None,
        alive: BTreeSet::new(),
        poll_fds: Vec::new(),
    })
}

/// iceoryx2 logs warnings (such as "no config file") to stderr: errors only, unless
/// `IOX2_LOG_LEVEL` says otherwise.
fn quiet_logs() {
    static LOG_LEVEL: std::sync::Once = std::sync::Once::new();
    LOG_LEVEL.call_once(|| set_log_level_from_env_or(LogLevel::Error));
}

/// The world holds several descriptors per agent (sockets of listeners and notifiers):
/// raise the soft limit of open files to the hard limit.
fn raise_file_limit() {
    // SAFETY: getrlimit/setrlimit only read and write the struct passed.
    unsafe {
        let mut limit = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) == 0 && limit.rlim_cur < limit.rlim_max {
            limit.rlim_cur = limit.rlim_max;
            libc::setrlimit(libc::RLIMIT_NOFILE, &limit);
        }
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
        let robot = match topic {
            Topic::Sense(id) => Some(id),
            _ => None,
        };
        let (pubsub, event) = self.open_services(topic.kind(), robot)?;
        let limits = limits(topic.kind(), &self.sizing);
        let publisher = pubsub
            .publisher_builder()
            .initial_max_slice_len(limits.initial_slice)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|error| backend_error(format!("publisher {topic:?}"), error))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|error| backend_error(format!("notifier {topic:?}"), error))?;
        if topic == Topic::Setup && self.joiners.is_none() {
            let listener = event
                .listener_builder()
                .create()
                .map_err(|error| backend_error("listener for Setup joiners", error))?;
            self.joiners = Some(listener);
        }
        self.publishers.push(OpenPublisher {
            topic,
            publisher,
            notifier,
            _services: (pubsub, event),
        });
        Ok(PublisherId(self.publishers.len() - 1))
    }

    fn subscribe(&mut self, subscription: Subscription) -> Result<SubscriberId, OpenError> {
        let robot = match subscription {
            Subscription::Sense(id) => Some(id),
            _ => None,
        };
        let (pubsub, event) = self.open_services(subscription.kind(), robot)?;
        let limits = limits(subscription.kind(), &self.sizing);
        let mut builder = pubsub.subscriber_builder().buffer_size(limits.buffer);
        if limits.history > 0 {
            builder = builder.history_request(limits.history);
        }
        let subscriber = builder
            .create()
            .map_err(|error| backend_error(format!("subscriber {subscription:?}"), error))?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|error| backend_error(format!("listener {subscription:?}"), error))?;
        if subscription == Subscription::Setup {
            // Tell the world's endpoint that someone wants the retained Setup.
            let notifier = event
                .notifier_builder()
                .create()
                .map_err(|error| backend_error("notifier for Setup", error))?;
            // Nobody listening yet is fine: the world sends history when it connects.
            let _ = notifier.notify_with_custom_event_id(JOINED);
        }
        self.subscribers.push(OpenSubscriber {
            subscriber,
            listener,
            _services: (pubsub, event),
        });
        Ok(SubscriberId(self.subscribers.len() - 1))
    }

    fn publish(&mut self, publisher: PublisherId, payload: &[u8]) -> Result<(), SendError> {
        if payload.len() > DEFAULT_MAX_PAYLOAD {
            return Err(SendError::Oversized {
                len: payload.len(),
                max: DEFAULT_MAX_PAYLOAD,
            });
        }
        let open = self
            .publishers
            .get(publisher.0)
            .ok_or(SendError::UnknownPublisher(publisher))?;
        let failed = |error: &dyn std::fmt::Debug| SendError::Backend {
            backend: BACKEND,
            message: format!("{:?}: {error:?}", open.topic),
        };
        let sample = open
            .publisher
            .loan_slice_uninit(payload.len())
            .map_err(|error| failed(&error))?;
        sample.write_from_slice(payload).send().map_err(|error| failed(&error))?;
        open.notifier.notify().map_err(|error| failed(&error))?;
        Ok(())
    }

    fn drain(&mut self, subscriber: SubscriberId, deliver: &mut dyn FnMut(&[u8])) -> Result<usize, ReceiveError> {
        let open = self
            .subscribers
            .get(subscriber.0)
            .ok_or(ReceiveError::UnknownSubscriber(subscriber))?;
        let mut count = 0;
        loop {
            match open.subscriber.receive() {
                Ok(Some(sample)) => {
                    deliver(sample.payload());
                    count += 1;
                }
                Ok(None) => return Ok(count),
                Err(error) => {
                    return Err(ReceiveError::Backend {
                        backend: BACKEND,
                        message: format!("{error:?}"),
                    });
                }
            }
        }
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), WaitError> {
        let failed = |error: &dyn std::fmt::Debug| WaitError::Backend {
            backend: BACKEND,
            message: format!("{error:?}"),
        };
        // Samples may already be waiting (sent before this subscriber's listener existed, or
        // history): do not sleep on them.
        let pending = self
            .subscribers
            .iter()
            .any(|open| open.subscriber.has_samples().unwrap_or(false));
        if !pending {
            // The listeners' descriptors, polled in one system call: what a WaitSet does,
            // without building one (and opening /proc) on every wait.
            self.poll_fds.clear();
            let listeners = self.subscribers.iter().map(|open| &open.listener).chain(self.joiners.iter());
            for listener in listeners {
                // SAFETY: the descriptor stays owned by the listener, which outlives the poll.
                let fd = unsafe { listener.file_descriptor().native_handle() };
                self.poll_fds.push(libc::pollfd {
                    fd,
                    events: libc::POLLIN,
                    revents: 0,
                });
            }
            if self.poll_fds.is_empty() {
                let _ = self.node.wait(timeout);
            } else {
                let timeout = libc::timespec {
                    tv_sec: timeout.as_secs().min(i32::MAX as u64) as libc::time_t,
                    tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
                };
                // SAFETY: the array and the timespec live across the call; no signal mask.
                let ready = unsafe {
                    libc::ppoll(self.poll_fds.as_mut_ptr(), self.poll_fds.len() as libc::nfds_t, &timeout, std::ptr::null())
                };
                if ready < 0 {
                    let error = std::io::Error::last_os_error();
                    if error.kind() != std::io::ErrorKind::Interrupted {
                        return Err(failed(&error));
                    }
                }
            }
        }
        // Consume the notifications: the samples themselves are drained by `drain`.
        for open in &self.subscribers {
            let _ = open.listener.try_wait(|_| {});
        }
        let mut joined = false;
        if let Some(listener) = &self.joiners {
            let _ = listener.try_wait(|activation| joined |= activation.id == JOINED);
        }
        // A late Setup subscriber: connect it, which hands it the retained Setup, and wake it.
        // Only then: the other publishers connect new subscribers when they send, and
        // updating a thousand Sense publishers on every wake-up starved the agents starting.
        if joined {
            for open in self.publishers.iter().filter(|open| open.topic == Topic::Setup) {
                let _ = open.publisher.update_connections();
                let _ = open.notifier.notify();
            }
        }
        // Ctrl-C and SIGTERM set iceoryx2's termination flag; the node reports it.
        match self.node.wait(Duration::ZERO) {
            Ok(()) => Ok(()),
            Err(_) => Err(WaitError::Interrupted),
        }
    }

    fn departed(&mut self) -> Result<Vec<Peer>, WaitError> {
        let mut now_alive = BTreeSet::new();
        let mut dead = Vec::new();
        let listed = Node::<ipc::Service>::list(&self.config, |state| {
            match state {
                NodeState::Alive(view) => {
                    if let Some(peer) = view.details().as_ref().and_then(|details| peer_of(&self.run, details.name().as_str())) {
                        now_alive.insert(peer);
                    }
                }
                NodeState::Dead(view) => {
                    if let Some(peer) = view.details().as_ref().and_then(|details| peer_of(&self.run, details.name().as_str())) {
                        dead.push(peer);
                    }
                    // The world cleans up after the dead (the agents do not scan).
                    let _ = view.try_remove_stale_resources();
                }
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
            }
            CallbackProgression::Continue
        });
        listed.map_err(|error| WaitError::Backend {
            backend: BACKEND,
            message: format!("listing nodes: {error:?}"),
        })?;
        now_alive.remove(&self.peer);
        let mut gone: Vec<Peer> = self.alive.difference(&now_alive).copied().collect();
        for peer in dead {
            if !gone.contains(&peer) {
                gone.push(peer);
            }
        }
        gone.retain(|peer| !now_alive.contains(peer));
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
