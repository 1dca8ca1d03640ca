//! zenoh: the swarm across machines (or on one, over loopback TCP). Every process opens one
//! zenoh session in peer mode and connects to the endpoints it is given (`connect`: the
//! world's, which listens) and, if enabled, to those multicast scouting finds. Peers do not
//! route for each other, so who connects to whom follows [`Sizing::direct`]:
//!
//! - relay medium (`direct: false`): a star around the world. Gossip is off; every message
//!   of such a run goes to or from the world, and a mesh would cost N² connections, each with
//!   its keep-alives.
//! - direct medium: robots hear each other's States, so gossip is on: the world tells every
//!   peer of the others, and they connect to each other (a full mesh). Opening a session
//!   waits for the peers it connects to explicitly; those gossip tells of connect a moment
//!   later, so robot-to-robot traffic can miss the first instants of a run: the world ticks
//!   only once every robot has said it is ready, not right after connecting.
//!
//! # Key space
//!
//! Everything of run `<run>` lives under `orca-swarm/<run>/`:
//!
//! (the kinds' names and who may send them: [`route`](crate::route))
//!
//! | key                                   | what                                   |
//! |---------------------------------------|----------------------------------------|
//! | `orca-swarm/<run>/setup/world`        | Setup (retained, see below)            |
//! | `orca-swarm/<run>/sense/<robot>`      | Sense for robot `<robot>` (world)      |
//! | `orca-swarm/<run>/state/<robot>`      | robot `<robot>`'s State                |
//! | `orca-swarm/<run>/frame/world`        | the medium's Frame                     |
//! | `orca-swarm/<run>/command/<robot>`    | robot `<robot>`'s Command              |
//! | `orca-swarm/<run>/ready/<robot>`      | robot `<robot>`'s Ready                |
//! | `orca-swarm/<run>/truth/world`        | Truth                                  |
//! | `orca-swarm/<run>/control/world`      | Control from the world                 |
//! | `orca-swarm/<run>/control/launcher`   | Control from the launcher              |
//! | `orca-swarm/<run>/alive/<peer>/<process>` | liveliness token of every process  |
//! | `orca-swarm/<run>/sync/<peer>`        | queryable used by `subscribe` (below)  |
//! | `orca-swarm/<run>/batch/<kind>/<first>-<last>` | a batch of robots `first..=last` (below) |
//!
//! `<robot>` is the robot id in decimal; `<peer>` is `world`, `robot/<id>`, `observer`,
//! `launcher` or `bridge/<first>-<last>` (a host's bridge, which speaks for those robots). Subscriptions use one-chunk wildcards (`orca-swarm/<run>/state/*`). A sample
//! whose key does not parse, or names a sender that may not publish it (`frame/launcher`), is
//! dropped by the receiving endpoint before it reaches a queue.
//!
//! # Batches between the world and the bridges
//!
//! A bridge (`swarm bridge`) carries the robots of one host; zenoh costs about 10 µs of CPU a
//! message at each end, so what goes between it and the world goes in batches
//! ([`crate::batch`], a record per robot): the bridge puts its robots' States, Commands and
//! Readys as `batch/state/<first>-<last>` and so on ([`Endpoint::publish_batch`]), and the
//! world's endpoint, which sees the bridges' liveliness tokens (`alive/bridge/<first>-<last>/..`),
//! puts a tick's Senses of a live bridge's robots as one `batch/sense/<first>-<last>` instead of
//! `sense/<robot>` each. Record `i` of such a batch is robot `first + i`'s. A subscription of every robot's States (Commands, Readys) also
//! receives the batches, each record as its robot's message, vouched for as that robot's only
//! if the key's range holds it; a bridge's Sense subscriptions receive its batch of Senses.
//! A bridge also declares, for each of its robots alive on its host, the token
//! `alive/robot/<id>/<process>` the robot's own process would.
//!
//! # Payload
//!
//! The payload of every sample is the codec's bytes, unchanged: the postcard encoding of an
//! [`Envelope`](crate::message::Envelope) (see [`codec`](crate::codec)), with encoding
//! `application/octet-stream`. Nothing else is added on the wire (no attachment, no
//! timestamp), so any zenoh client can read them.
//!
//! Delivery is reliable (zenoh's default reliability, over TCP) and in order per sender:
//! every publisher uses congestion control `Block` and the same priority (`Data`), so one
//! peer's messages of all kinds also stay in the order it sent them (a Setup before the first
//! Frame, the last Frame before a Control). A publisher that outruns a stalled subscriber
//! blocks; the subscriber's own queue holds at most [`Sizing::queue`] payloads per sender and
//! topic and drops the oldest beyond, as every backend does. Payloads above
//! [`DEFAULT_MAX_PAYLOAD`] are refused at `publish`, and zenoh's defragmentation buffer is
//! capped a little above it so that a larger message is dropped on arrival.
//!
//! # Setup for late joiners
//!
//! When the world advertises [`Topic::Setup`] it also declares a queryable on
//! `orca-swarm/<run>/setup/world` that replies with the last Setup published (nothing before
//! the first). `subscribe(Subscription::Setup)` declares the subscriber and then issues a
//! `get` on `orca-swarm/<run>/setup/*`; the reply lands in the same queue. If the same Setup
//! arrives both ways, the copy equal byte for byte to the last Setup received on that
//! subscription is dropped, so a late joiner sees it once.
//!
//! A peer whose session opened before it could reach the world (an agent started first, its
//! link to the world coming up later) finds no queryable to answer and may miss the put too.
//! So until a Setup arrives, the subscription asks again every [`SETUP_ASK_AGAIN`], from
//! `wait`.
//!
//! # Subscriptions take effect before `subscribe` returns
//!
//! zenoh spreads a subscriber's declaration asynchronously: a peer that publishes right after
//! another subscribed could still route past it. So `subscribe` ends with a barrier: a `get`
//! on `orca-swarm/<run>/sync/<publishers>` (the peers that may publish to that subscription:
//! `world`, `robot/*`, or all roles for Control), which every endpoint answers with an empty
//! final reply. zenoh sends the declaration before the query on each link and the remote
//! processes them in order, so once every such peer has answered it routes to the new
//! subscriber. Peers that join later learn of it while opening their session (zenoh waits for
//! the declarations of the peers it connects to). The barrier gives up after a few seconds.
//!
//! # Liveliness
//!
//! Every endpoint declares the liveliness token `orca-swarm/<run>/alive/<peer>/<process>` (for
//! example `alive/robot/3/5f0c9a1e77d2b403`, `alive/world/...`; `<process>` is a random number
//! of the endpoint, so that a second process of a peer has a token of its own, and the first
//! one's death is still seen) and subscribes to `orca-swarm/<run>/alive/**`; a token
//! that goes away is a departed peer ([`Transport::departed`]). A clean exit undeclares the
//! token; a killed process (even SIGKILL) has its TCP connections closed by the kernel, which
//! its peers see at once; a machine or network that goes silent is caught by zenoh's link
//! lease, [`LEASE`] (10 s, zenoh's own, with a keep-alive every second): such a peer is
//! reported within about 10 s, while a process starved of CPU for a few seconds is not taken
//! for dead, and a link cut for 3 s survives (TCP resends what was sent into the cut only
//! on its backoff, 3.0 and then 6.2 s after the first loss: a 5 s lease lost the robots
//! behind a cut of 3.5 s, `tests/hosts.rs`).
//!
//! # Listening in from another zenoh client
//!
//! Any zenoh 1.x client can join a run and watch it, for example from Python
//! (`pip install eclipse-zenoh`). In client mode, connected to the world's listening
//! endpoint, it sees everything: a peer routes for its clients, passing their subscriptions on
//! to the other peers. (A listener in peer mode sees the world's messages only, or in a direct
//! run, thanks to gossip, everyone's.)
//!
//! ```python
//! import zenoh
//! config = zenoh.Config()
//! config.insert_json5("mode", '"client"')
//! config.insert_json5("connect/endpoints", '["tcp/127.0.0.1:7447"]')
//! config.insert_json5("scouting/multicast/enabled", "false")
//! with zenoh.open(config) as session:
//!     def show(sample):
//!         print(sample.key_expr, len(sample.payload.to_bytes()))  # postcard bytes
//!     session.declare_subscriber("orca-swarm/<run>/**", show)
//!     for reply in session.get("orca-swarm/<run>/setup/*"):  # the retained Setup
//!         print(reply.ok.key_expr)
//!     session.liveliness().declare_subscriber("orca-swarm/<run>/alive/**", show, history=True)
//!     input()
//! ```
//!
//! The bytes decode as postcard (`Envelope { header, message }`, see [`message`](crate::message)).
//!
//! A secured run (`--secure DIR`, see [`crate::secure`]) lets in only sessions with a
//! certificate of its authority, and each only as far as its role may go: start from the
//! configuration of a role that may listen to what you want, such as
//! `zenoh.Config.from_file("DIR/observer.json5")` (Setup, Truth, Control), connect to a
//! `tls/` endpoint, and a subscription beyond the role's keys is refused.
//!
//! # Threads
//!
//! The endpoint uses zenoh's blocking API (`.wait()`) from the caller's thread; zenoh runs its
//! own multi-threaded tokio runtime (it panics under a current-thread one: do not call this
//! from inside one). Subscriber callbacks copy each payload into one queue per endpoint,
//! guarded by a mutex and a condition variable, so `wait` sleeps in the OS until something
//! arrives.

use std::collections::{HashMap, VecDeque};
use std::ops::RangeInclusive;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::config::EndPoint;
use zenoh::key_expr::KeyExpr;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::{ConsolidationMode, Query, QueryTarget, Queryable, Reply};
use zenoh::sample::{Locality, Sample, SampleKind};

use crate::batch::Batch;
use crate::codec::{DEFAULT_MAX_PAYLOAD, MAX_ROBOTS, RunId};
use crate::message::{MessageKind, Peer};
use crate::queue::PerSender;
use crate::route::{KeyedBy, Senders, kind_named, route};
use crate::transport::{
    OpenError, PublisherId, ReceiveError, SendError, Sizing, SubscriberId, Subscription, Topic, Transport, WaitError,
    may_publish,
};

const BACKEND: &str = "zenoh";

/// The first chunk of every key.
const ROOT: &str = "orca-swarm";

/// The first chunk after the run of a batch's key (`batch/<kind>/<first>-<last>`).
const BATCH: &str = "batch";

/// zenoh's link lease: a peer that sends nothing (not even a keep-alive) for this long is
/// dropped, and with it its liveliness token.
pub const LEASE: Duration = Duration::from_secs(10);

/// Keep-alives sent per lease when idle: one a second.
const KEEP_ALIVES_PER_LEASE: u32 = 10;

/// How long opening a session waits, at most, for the peers it connects to (and those gossip
/// tells of) to connect and send their declarations; zenoh's 500 ms is short on a loaded
/// machine. Opening returns as soon as they have, except that zenoh 1.10 can miss it when a
/// declaration overtakes the end of its connect task (more likely with several `connect`
/// endpoints) and then waits all of it.
const OPEN_DELAY: Duration = Duration::from_secs(2);

/// How long `subscribe` waits for the publishers' acknowledgement (see the module doc).
const BARRIER_TIMEOUT: Duration = Duration::from_secs(3);

/// How long the late joiner's Setup query stays open.
const SETUP_QUERY_TIMEOUT: Duration = Duration::from_secs(10);

/// How often a Setup subscription that has no Setup yet asks for it again.
const SETUP_ASK_AGAIN: Duration = Duration::from_secs(1);

/// Where a peer listens (after `tcp/` or `tls/`) when given nothing to listen on and only
/// loopback peers to connect to.
const LOOPBACK_LISTEN: &str = "127.0.0.1:0";

/// Where a secured peer given nothing to listen on listens (after `tls/`): zenoh's default
/// address.
const EVERY_INTERFACE_LISTEN: &str = "[::]:0";

/// Room for zenoh's own headers above the largest payload in the defragmentation buffer.
const FRAGMENT_SLACK: usize = 64 << 10;

/// Where a zenoh endpoint listens and whom it connects to.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ZenohOptions {
    /// Endpoints to listen on, such as `tcp/0.0.0.0:7447`. Empty: a free port on 127.0.0.1 if
    /// every `connect` endpoint is on loopback (one machine), else zenoh's default
    /// (`tcp/[::]:0`, every interface, a free port).
    pub listen: Vec<String>,
    /// Endpoints to connect to, such as `tcp/192.168.1.10:7447` (the world's).
    pub connect: Vec<String>,
    /// Whether to find peers by UDP multicast scouting too.
    pub multicast_scouting: bool,
    /// A secured run's directory (made by `swarm secure init`): the session opens with this
    /// role's configuration from it (TLS with client certificates, the run's access-control
    /// list; see [`crate::secure`]), and every endpoint must be a `tls/` one.
    pub secure: Option<std::path::PathBuf>,
}

/// Opens `peer`'s zenoh session for `run`.
///
/// Also raises this process's soft limit on open files to the hard limit (once): the world of
/// a large run holds a TCP connection to every peer (and in a direct run, every peer does).
pub fn connect(run: &RunId, peer: Peer, sizing: Sizing, options: &ZenohOptions) -> Result<Endpoint, OpenError> {
    crate::transport::raise_open_files_limit();
    let config = session_config(peer, sizing, options)?;
    let session = zenoh::open(config)
        .wait()
        .map_err(|error| open_error("a session", error))?;
    let prefix: Arc<str> = format!("{ROOT}/{run}/").into();
    let inbox = Arc::new(Inbox::new(sizing.queue.max(1)));

    let liveliness = {
        let inbox = Arc::clone(&inbox);
        let prefix = Arc::clone(&prefix);
        session
            .liveliness()
            .declare_subscriber(format!("{prefix}alive/**"))
            .history(true)
            .callback(move |sample: Sample| {
                let token = sample
                    .key_expr()
                    .as_str()
                    .strip_prefix(&*prefix)
                    .and_then(|rest| rest.strip_prefix("alive/"))
                    .and_then(|rest| rest.rsplit_once('/'))
                    .and_then(|(peer, _process)| parse_peer(peer));
                let Some(token) = token else {
                    tracing::debug!("zenoh: a liveliness token {} of no known peer", sample.key_expr());
                    return;
                };
                if let Peer::Bridge { first, last } = token {
                    inbox.bridge(
                        sample.key_expr().as_str(),
                        first..=last,
                        sample.kind() == SampleKind::Put,
                    );
                }
                if sample.kind() == SampleKind::Delete && token != peer {
                    inbox.depart(token);
                }
            })
            .wait()
            .map_err(|error| open_error("the liveliness subscriber", error))?
    };
    // Answers barrier queries by dropping them: zenoh then sends the final reply.
    let sync = session
        .declare_queryable(format!("{prefix}sync/{}", peer_key(peer)))
        .callback(|_query: Query| {})
        .wait()
        .map_err(|error| open_error("the sync queryable", error))?;
    let token = session
        .liveliness()
        .declare_token(format!("{prefix}alive/{}/{:016x}", peer_key(peer), process_nonce()))
        .wait()
        .map_err(|error| open_error("the liveliness token", error))?;

    Ok(Endpoint {
        _token: token,
        robot_tokens: HashMap::new(),
        _liveliness: liveliness,
        _sync: sync,
        setup_queryable: None,
        retained_setup: Arc::new(Mutex::new(None)),
        unanswered_setup: Vec::new(),
        subscribers: HashMap::new(),
        batch_subscribers: HashMap::new(),
        sense_batches: None,
        sense_batch_publishers: HashMap::new(),
        batch_publishers: HashMap::new(),
        publishers: Vec::new(),
        inbox,
        prefix,
        peer,
        session,
    })
}

/// One peer's zenoh session. Dropping it undeclares everything (its peers see it depart) and
/// closes the session.
pub struct Endpoint {
    // Declared entities come first so that they are undeclared before the session closes.
    _token: LivelinessToken,
    /// A bridge's: the liveliness token of each robot behind it that is alive there.
    robot_tokens: HashMap<u32, LivelinessToken>,
    _liveliness: Subscriber<()>,
    _sync: Queryable<()>,
    /// The world's Setup queryable, once it advertises Setup.
    setup_queryable: Option<Queryable<()>>,
    /// The last Setup published, which the queryable replies with.
    retained_setup: Arc<Mutex<Option<ZBytes>>>,
    /// Setup subscriptions that have received no Setup yet.
    unanswered_setup: Vec<SetupAsk>,
    /// By queue ([`SubscriberId`]).
    subscribers: HashMap<usize, Subscriber<()>>,
    /// By queue: the subscriber of the batches of that subscription's kind.
    batch_subscribers: HashMap<usize, Subscriber<()>>,
    /// A bridge's: the subscriber of its robots' Senses in one batch a tick.
    sense_batches: Option<Subscriber<()>>,
    /// The world's: the publisher of each bridge's Senses, by its robots.
    sense_batch_publishers: HashMap<(u32, u32), Publisher<'static>>,
    /// A bridge's: its batch publisher of each kind.
    batch_publishers: HashMap<MessageKind, Publisher<'static>>,
    publishers: Vec<Outlet>,
    inbox: Arc<Inbox>,
    /// `orca-swarm/<run>/`.
    prefix: Arc<str>,
    peer: Peer,
    session: zenoh::Session,
}

/// A Setup subscription still waiting for its Setup, and when to ask for it again.
struct SetupAsk {
    key: String,
    deliver: Delivery,
    again: Instant,
}

enum Outlet {
    /// One key.
    Key {
        topic: Topic,
        publisher: Publisher<'static>,
    },
    /// [`Topic::Senses`]: a batch is split into `sense/<robot>` keys, a publisher for each,
    /// declared at its robot's first record.
    PerRobot {
        publishers: HashMap<u32, Publisher<'static>>,
    },
}

/// The publisher `id` of `publishers`, declared on the key `key` names at its first use.
fn publisher_of<'a, K: std::hash::Hash + Eq>(
    session: &zenoh::Session,
    publishers: &'a mut HashMap<K, Publisher<'static>>,
    id: K,
    key: impl FnOnce() -> String,
) -> Result<&'a Publisher<'static>, SendError> {
    match publishers.entry(id) {
        std::collections::hash_map::Entry::Occupied(entry) => Ok(entry.into_mut()),
        std::collections::hash_map::Entry::Vacant(entry) => Ok(entry.insert(
            declare_publisher(session, key()).map_err(|error| SendError::Backend {
                backend: BACKEND,
                message: error.to_string(),
            })?,
        )),
    }
}

pub(crate) fn declare_publisher(session: &zenoh::Session, key: String) -> Result<Publisher<'static>, OpenError> {
    session
        .declare_publisher(key.clone())
        .congestion_control(CongestionControl::Block)
        .priority(Priority::Data)
        .encoding(Encoding::APPLICATION_OCTET_STREAM)
        .wait()
        .map_err(|error| open_error(&format!("a publisher on {key}"), error))
}

impl Endpoint {
    /// A descriptor that becomes readable whenever a payload arrives or a peer departs, for a
    /// process that waits on other descriptors too (a bridge, polling its shared memory's
    /// as well) instead of in [`Transport::wait`]. Call [`prepare_wait`](Self::prepare_wait)
    /// before each sleep on it.
    pub fn arrival_descriptor(&mut self) -> Result<std::os::fd::RawFd, OpenError> {
        use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
        if let Some(fd) = self.inbox.arrivals.get() {
            return Ok(fd.as_raw_fd());
        }
        // SAFETY: eventfd has no preconditions; the descriptor it returns is owned at once.
        let raw = unsafe { libc::eventfd(0, libc::EFD_NONBLOCK | libc::EFD_CLOEXEC) };
        if raw < 0 {
            return Err(open_error("an eventfd", std::io::Error::last_os_error()));
        }
        // SAFETY: `raw` is a fresh descriptor nothing else owns.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        let raw = fd.as_raw_fd();
        let _ = self.inbox.arrivals.set(fd);
        Ok(raw)
    }

    /// What [`Transport::wait`] does before it sleeps, for a process that sleeps on
    /// [`arrival_descriptor`](Self::arrival_descriptor) instead: clears the descriptor, asks
    /// again for a Setup that has not come if that is due, and returns how long the caller may
    /// sleep at most (zero if something waits already).
    pub fn prepare_wait(&mut self) -> Option<Duration> {
        self.inbox.clear_arrivals();
        let again = self.ask_for_setup_again();
        if self.inbox.pending() {
            return Some(Duration::ZERO);
        }
        again.map(|again| again.saturating_duration_since(Instant::now()))
    }

    /// A bridge: declares robot `robot` alive, as the robot's own process would (the token
    /// `alive/robot/<robot>/<process>`), until [`robot_departed`](Self::robot_departed). Does
    /// nothing if it is declared already; refuses a robot this bridge does not speak for.
    pub fn robot_alive(&mut self, robot: u32) -> Result<(), OpenError> {
        if !matches!(self.peer, Peer::Bridge { .. }) || !self.peer.speaks_for(robot) {
            return Err(OpenError::NotAllowed {
                peer: self.peer,
                topic: Topic::State(robot),
            });
        }
        if self.robot_tokens.contains_key(&robot) {
            return Ok(());
        }
        // A token of its own for each incarnation: a robot declared again after it departed
        // is a new process to its peers.
        let key = format!(
            "{}alive/{}/{:016x}",
            self.prefix,
            peer_key(Peer::Robot(robot)),
            process_nonce()
        );
        let token = self
            .session
            .liveliness()
            .declare_token(key)
            .wait()
            .map_err(|error| open_error("a robot's liveliness token", error))?;
        self.robot_tokens.insert(robot, token);
        Ok(())
    }

    /// A bridge: robot `robot`'s process is gone; its token goes, and its peers see it depart.
    pub fn robot_departed(&mut self, robot: u32) {
        if let Some(token) = self.robot_tokens.remove(&robot)
            && let Err(error) = token.undeclare().wait()
        {
            tracing::debug!("zenoh: cannot undeclare robot {robot}'s liveliness token: {error}");
        }
    }

    /// Subscribes the batches a subscription receives too: for every robot's States, Commands
    /// or Readys the bridges' batches of them; for a bridge's Sense of one of its robots, the
    /// world's batch of its robots' Senses (declared at the first).
    fn subscribe_batches(&mut self, subscription: Subscription, queue: usize) -> Result<(), OpenError> {
        let prefix = Arc::clone(&self.prefix);
        let inbox = Arc::clone(&self.inbox);
        let declare = |key: String, queue: Option<usize>| {
            let on = key.clone();
            self.session
                .declare_subscriber(key.clone())
                .callback(move |sample: Sample| {
                    if sample.kind() == SampleKind::Put {
                        let key = sample.key_expr().as_str();
                        inbox.push_batch(&prefix, key, &sample.payload().to_bytes(), queue);
                    }
                })
                .wait()
                .map_err(|error| open_error(&format!("a subscriber on {on}"), error))
        };
        match (subscription, self.peer) {
            (Subscription::States | Subscription::Commands | Subscription::Readys, _) => {
                let key = format!("{}{BATCH}/{}/*", self.prefix, subscription.kind().name());
                let subscriber = declare(key, Some(queue))?;
                self.batch_subscribers.insert(queue, subscriber);
            }
            (Subscription::Sense(robot), Peer::Bridge { first, last }) if self.peer.speaks_for(robot) => {
                lock(&self.inbox.state).sense_queues.insert(robot, queue);
                if self.sense_batches.is_none() {
                    let key = batch_key(&self.prefix, MessageKind::Sense, &(first..=last));
                    self.sense_batches = Some(declare(key, None)?);
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// A bridge: publishes a [`Batch`] of its robots' messages of `kind` (States, Commands,
    /// Readys) as one sample on `batch/<kind>/<first>-<last>`, instead of one a robot: every
    /// subscriber of that kind receives each record as its robot's own message. Record `i` is
    /// robot `first + i`'s; records beyond `last` are dropped by the receivers.
    pub fn publish_batch(&mut self, kind: MessageKind, batch: &[u8]) -> Result<(), SendError> {
        let Peer::Bridge { first, last } = self.peer else {
            return Err(SendError::Backend {
                backend: BACKEND,
                message: format!("{} publishes no batches", self.peer),
            });
        };
        if route(kind).senders != Senders::OwnRobot {
            return Err(SendError::Backend {
                backend: BACKEND,
                message: format!("a bridge sends no batch of {}", kind.name()),
            });
        }
        if batch.len() > DEFAULT_MAX_PAYLOAD {
            return Err(SendError::Oversized {
                len: batch.len(),
                max: DEFAULT_MAX_PAYLOAD,
            });
        }
        let publisher = publisher_of(&self.session, &mut self.batch_publishers, kind, || {
            batch_key(&self.prefix, kind, &(first..=last))
        })?;
        publisher
            .put(ZBytes::from(batch))
            .wait()
            .map_err(|error| SendError::Backend {
                backend: BACKEND,
                message: error.to_string(),
            })
    }

    /// Forgets the Setup subscriptions that have their Setup and asks again for the others
    /// that are due; returns when the next is due.
    fn ask_for_setup_again(&mut self) -> Option<Instant> {
        let inbox = Arc::clone(&self.inbox);
        self.unanswered_setup.retain(|ask| !inbox.has_setup(ask.deliver.queue));
        let now = Instant::now();
        for ask in self.unanswered_setup.iter_mut().filter(|ask| ask.again <= now) {
            if let Err(error) = ask_for_setup(&self.session, &ask.key, &ask.deliver) {
                tracing::warn!("zenoh: cannot ask again for the Setup on {}: {error}", ask.key);
            }
            ask.again = now + SETUP_ASK_AGAIN;
        }
        self.unanswered_setup.iter().map(|ask| ask.again).min()
    }

    /// Waits until the peers that may publish to `subscription` know of it (see the module
    /// doc); gives up after [`BARRIER_TIMEOUT`].
    fn barrier(&self, subscription: Subscription) {
        let publishers = match route(subscription.kind()).senders {
            Senders::World => "world",
            // Robots, and the bridges that speak for them (`robot/<id>`, `bridge/<first>-<last>`).
            Senders::OwnRobot => "*/*",
            Senders::WorldOrLauncher => "*",
        };
        let replies = match self
            .session
            .get(format!("{}sync/{publishers}", self.prefix))
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .allowed_destination(Locality::Remote)
            .timeout(BARRIER_TIMEOUT)
            .wait()
        {
            Ok(replies) => replies,
            Err(error) => {
                tracing::warn!("zenoh: cannot ask the publishers of {subscription:?} to acknowledge it: {error}");
                return;
            }
        };
        // zenoh closes the channel on the final reply of every peer, or at the query's timeout;
        // the deadline only guards against a channel that would never close.
        let deadline = Instant::now() + BARRIER_TIMEOUT + Duration::from_secs(1);
        loop {
            match replies.recv_deadline(deadline) {
                Ok(Some(_)) => {}
                Ok(None) => {
                    tracing::warn!("zenoh: the publishers of {subscription:?} did not acknowledge it in time");
                    return;
                }
                Err(_) => return,
            }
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
        if topic == Topic::Senses {
            self.publishers.push(Outlet::PerRobot {
                publishers: HashMap::new(),
            });
            return Ok(PublisherId(self.publishers.len() - 1));
        }
        let key = topic_key(&self.prefix, topic, self.peer);
        let publisher = declare_publisher(&self.session, key.clone())?;
        if topic == Topic::Setup && self.setup_queryable.is_none() {
            let retained = Arc::clone(&self.retained_setup);
            let reply_key = publisher.key_expr().clone();
            let queryable = self
                .session
                .declare_queryable(key.clone())
                .callback(move |query: Query| reply_setup(&query, &reply_key, &retained))
                .wait()
                .map_err(|error| open_error(&format!("the Setup queryable on {key}"), error))?;
            self.setup_queryable = Some(queryable);
        }
        self.publishers.push(Outlet::Key { topic, publisher });
        Ok(PublisherId(self.publishers.len() - 1))
    }

    fn subscribe(&mut self, subscription: Subscription) -> Result<SubscriberId, OpenError> {
        let queue = self.inbox.add_queue(subscription);
        let key = subscription_key(&self.prefix, subscription);
        let deliver = Delivery {
            inbox: Arc::clone(&self.inbox),
            prefix: Arc::clone(&self.prefix),
            queue,
            subscription,
        };
        let subscriber = {
            let deliver = deliver.clone();
            self.session
                .declare_subscriber(key.clone())
                .callback(move |sample: Sample| deliver.sample(&sample))
                .wait()
                .map_err(|error| open_error(&format!("a subscriber on {key}"), error))?
        };
        self.subscribe_batches(subscription, queue)?;
        if subscription == Subscription::Setup {
            ask_for_setup(&self.session, &key, &deliver)
                .map_err(|error| open_error(&format!("the Setup query on {key}"), error))?;
            self.unanswered_setup.push(SetupAsk {
                key,
                deliver,
                again: Instant::now() + SETUP_ASK_AGAIN,
            });
        }
        self.barrier(subscription);
        self.subscribers.insert(queue, subscriber);
        Ok(SubscriberId(queue))
    }

    fn publish(&mut self, publisher: PublisherId, payload: &[u8]) -> Result<(), SendError> {
        let outlet = self
            .publishers
            .get_mut(publisher.0)
            .ok_or(SendError::UnknownPublisher(publisher))?;
        let put = |publisher: &Publisher<'static>, payload: &[u8]| {
            if payload.len() > DEFAULT_MAX_PAYLOAD {
                return Err(SendError::Oversized {
                    len: payload.len(),
                    max: DEFAULT_MAX_PAYLOAD,
                });
            }
            publisher
                .put(ZBytes::from(payload))
                .wait()
                .map_err(|error| SendError::Backend {
                    backend: BACKEND,
                    message: error.to_string(),
                })
        };
        match outlet {
            Outlet::Key { topic, publisher } => {
                if *topic == Topic::Setup {
                    // Retained before it is sent, so that a query racing the put still finds it.
                    *lock(&self.retained_setup) = Some(ZBytes::from(payload));
                }
                put(publisher, payload)
            }
            Outlet::PerRobot { publishers } => {
                let batch = Batch::open(payload)?;
                // The robots behind a live bridge: one sample for them all.
                let bridges = self.inbox.bridges();
                for robots in &bridges {
                    let mut part = crate::batch::BatchBuilder::new(robots.clone().count());
                    let mut any = false;
                    for robot in robots.clone() {
                        if let Some(record) = batch.delivery(robot) {
                            any |= part.push(robot - robots.start(), record);
                        }
                    }
                    if !any {
                        continue;
                    }
                    let publisher = publisher_of(
                        &self.session,
                        &mut self.sense_batch_publishers,
                        (*robots.start(), *robots.end()),
                        || batch_key(&self.prefix, MessageKind::Sense, robots),
                    )?;
                    put(publisher, &part.to_bytes())?;
                }
                for robot in 0..batch.robots() as u32 {
                    if bridges.iter().any(|robots| robots.contains(&robot)) {
                        continue;
                    }
                    // As on every backend, a record that cannot be read reaches its robot
                    // empty, for the codec to reject; the others go out all the same.
                    let Some(record) = batch.delivery(robot) else { continue };
                    let publisher = publisher_of(&self.session, publishers, robot, || sense_key(&self.prefix, robot))?;
                    put(publisher, record)?;
                }
                Ok(())
            }
        }
    }

    fn drain(&mut self, subscriber: SubscriberId, deliver: &mut dyn FnMut(&[u8])) -> Result<usize, ReceiveError> {
        let payloads = self
            .inbox
            .take(subscriber.0)
            .ok_or(ReceiveError::UnknownSubscriber(subscriber))?;
        for (_, payload) in &payloads {
            deliver(payload);
        }
        Ok(payloads.len())
    }

    fn drain_vouched(
        &mut self,
        subscriber: SubscriberId,
        deliver: &mut dyn FnMut(Option<Peer>, &[u8]),
    ) -> Result<usize, ReceiveError> {
        let payloads = self
            .inbox
            .take(subscriber.0)
            .ok_or(ReceiveError::UnknownSubscriber(subscriber))?;
        for ((_, sender), payload) in &payloads {
            deliver(Some(*sender), payload);
        }
        Ok(payloads.len())
    }

    fn unsubscribe(&mut self, subscriber: SubscriberId) -> Result<(), ReceiveError> {
        let declared = self
            .subscribers
            .remove(&subscriber.0)
            .ok_or(ReceiveError::UnknownSubscriber(subscriber))?;
        self.unanswered_setup.retain(|ask| ask.deliver.queue != subscriber.0);
        if let Some(batches) = self.batch_subscribers.remove(&subscriber.0)
            && let Err(error) = batches.undeclare().wait()
        {
            tracing::debug!("zenoh: cannot undeclare a batch subscriber: {error}");
        }
        // The queue goes first: what the callback still delivers is dropped.
        self.inbox.close_queue(subscriber.0);
        if let Err(error) = declared.undeclare().wait() {
            tracing::debug!("zenoh: cannot undeclare a subscriber: {error}");
        }
        Ok(())
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), WaitError> {
        let timeout = match self.ask_for_setup_again() {
            Some(again) => timeout.min(again.saturating_duration_since(Instant::now())),
            None => timeout,
        };
        self.inbox.wait(timeout);
        Ok(())
    }

    fn departed(&mut self) -> Result<Vec<Peer>, WaitError> {
        Ok(self.inbox.departed())
    }
}

/// Asks every peer's Setup queryable (the world's) for the Setup; replies go to `deliver`.
fn ask_for_setup(session: &zenoh::Session, key: &str, deliver: &Delivery) -> zenoh::Result<()> {
    let deliver = deliver.clone();
    session
        .get(key)
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .timeout(SETUP_QUERY_TIMEOUT)
        .callback(move |reply: Reply| {
            if let Ok(sample) = reply.result() {
                deliver.sample(sample);
            }
        })
        .wait()
}

/// The world's Setup queryable: replies with the last Setup, if any.
fn reply_setup(query: &Query, key: &KeyExpr<'static>, retained: &Mutex<Option<ZBytes>>) {
    let Some(setup) = lock(retained).clone() else {
        return;
    };
    if let Err(error) = query
        .reply(key.clone(), setup)
        .encoding(Encoding::APPLICATION_OCTET_STREAM)
        .wait()
    {
        tracing::warn!("zenoh: cannot reply with the Setup: {error}");
    }
}

/// What a subscriber callback needs to queue a sample.
#[derive(Clone)]
struct Delivery {
    inbox: Arc<Inbox>,
    prefix: Arc<str>,
    queue: usize,
    subscription: Subscription,
}

impl Delivery {
    fn sample(&self, sample: &Sample) {
        if sample.kind() != SampleKind::Put {
            return;
        }
        let key = sample.key_expr().as_str();
        match parse_topic_key(&self.prefix, key) {
            Some(sender) if sender.0.matches(self.subscription) => {
                self.inbox.push(self.queue, sender, &sample.payload().to_bytes());
            }
            _ => self.inbox.stray(key),
        }
    }
}

/// Who sent a payload: the topic and the peer, as the key says.
type Sender = (Topic, Peer);

/// Everything received by one endpoint, filled by zenoh's callbacks.
struct Inbox {
    state: Mutex<InboxState>,
    /// Signalled on every payload queued and every departure.
    changed: Condvar,
    /// An eventfd made readable by every arrival and departure, once asked for
    /// ([`Endpoint::arrival_descriptor`]); owned here, so that it outlives every callback.
    arrivals: std::sync::OnceLock<std::os::fd::OwnedFd>,
}

struct InboxState {
    /// One per subscription, indexed by [`SubscriberId`].
    queues: Vec<Queue>,
    /// Payloads held per sender before the oldest is dropped.
    limit: usize,
    departed: Vec<Peer>,
    /// Whether a departure arrived that `wait` has not yet returned for.
    departure_unseen: bool,
    /// Payloads dropped because their sender's queue was full.
    overflowed: u64,
    /// Samples dropped because their key is not one of ours.
    strays: u64,
    /// The bridges alive: the robots of each live bridge token, by the token's key (one per
    /// process; a token put twice is one).
    bridges: HashMap<String, RangeInclusive<u32>>,
    /// A bridge's: the queue of each of its robots' Sense subscription.
    sense_queues: HashMap<u32, usize>,
}

struct Queue {
    subscription: Subscription,
    /// Unsubscribed: nothing more is queued here, and `take` knows it no more.
    closed: bool,
    payloads: PerSender<Sender>,
    /// The last Setup received (Setup subscriptions only), to drop the same one arriving twice.
    last_setup: Option<Vec<u8>>,
}

fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic elsewhere while holding the lock leaves plain data behind: keep going.
    mutex.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl InboxState {
    /// Queues a payload; returns whether it was (not on a closed queue, nor a repeated Setup).
    fn queue(&mut self, queue: usize, sender: Sender, payload: &[u8]) -> bool {
        let Some(queue) = self.queues.get_mut(queue).filter(|queue| !queue.closed) else {
            return false;
        };
        if queue.subscription == Subscription::Setup {
            if queue.last_setup.as_deref() == Some(payload) {
                return false;
            }
            queue.last_setup = Some(payload.to_vec());
        }
        if queue.payloads.push(sender, payload.to_vec()) {
            self.overflowed += 1;
            if crate::codec::is_power_of_ten(self.overflowed) {
                tracing::warn!(
                    "zenoh: {} payloads dropped so far, their subscriber's queue full ({} per sender)",
                    self.overflowed,
                    self.limit
                );
            }
        }
        true
    }
}

impl Inbox {
    fn new(limit: usize) -> Self {
        Self {
            state: Mutex::new(InboxState {
                queues: Vec::new(),
                limit,
                departed: Vec::new(),
                departure_unseen: false,
                overflowed: 0,
                strays: 0,
                bridges: HashMap::new(),
                sense_queues: HashMap::new(),
            }),
            changed: Condvar::new(),
            arrivals: std::sync::OnceLock::new(),
        }
    }

    /// Wakes whoever waits: the condition variable, and the arrival descriptor if there is one.
    fn wake(&self) {
        self.changed.notify_all();
        if let Some(fd) = self.arrivals.get() {
            use std::os::fd::AsRawFd;
            let one = 1u64.to_ne_bytes();
            // SAFETY: writes 8 bytes from a live buffer to a descriptor this inbox owns. A
            // full counter (never, at 2^64 - 1) or any error leaves it readable: no wake lost.
            unsafe { libc::write(fd.as_raw_fd(), one.as_ptr().cast(), one.len()) };
        }
    }

    /// A bridge's token `key` came (`alive`) or went.
    fn bridge(&self, key: &str, robots: RangeInclusive<u32>, alive: bool) {
        let mut state = lock(&self.state);
        if alive {
            state.bridges.insert(key.to_string(), robots);
        } else {
            state.bridges.remove(key);
        }
    }

    /// The robots' ranges of the bridges alive, each once, in order.
    fn bridges(&self) -> Vec<RangeInclusive<u32>> {
        let mut bridges: Vec<RangeInclusive<u32>> = lock(&self.state).bridges.values().cloned().collect();
        bridges.sort_by_key(|robots| (*robots.start(), *robots.end()));
        bridges.dedup();
        bridges
    }

    /// Queues each record of a batch on `key` (`batch/<kind>/<first>-<last>`) as its robot's
    /// message, vouched for as that robot's (the bridge the key names speaks for it) or, for
    /// Senses, the world's; records of robots outside the key's range, an unreadable batch or
    /// a key not of this run are strays.
    /// `queue`: the queue of a subscription of every robot's messages (States, Commands,
    /// Readys), or `None` for a bridge's Senses, each to its robot's queue.
    fn push_batch(&self, prefix: &str, key: &str, payload: &[u8], queue: Option<usize>) {
        let (Some((kind, robots)), Ok(batch)) = (parse_batch_key(prefix, key), Batch::open(payload)) else {
            return self.stray(key);
        };
        let mut state = lock(&self.state);
        let (mut queued, mut strays) = (false, 0);
        for index in 0..batch.robots() as u32 {
            let Some(record) = batch.delivery(index) else { continue };
            let robot = robots.start().saturating_add(index);
            let target = queue.or_else(|| state.sense_queues.get(&robot).copied());
            let Some(target) = target.filter(|_| robots.contains(&robot)) else {
                strays += 1;
                continue;
            };
            let sender = match kind {
                MessageKind::Sense => Peer::World,
                _ => Peer::Robot(robot),
            };
            queued |= state.queue(target, (Topic::of(kind, robot), sender), record);
        }
        drop(state);
        for _ in 0..strays {
            self.stray(key);
        }
        if queued {
            self.wake();
        }
    }

    /// Clears the arrival descriptor's readiness.
    fn clear_arrivals(&self) {
        if let Some(fd) = self.arrivals.get() {
            use std::os::fd::AsRawFd;
            let mut count = [0u8; 8];
            // SAFETY: reads at most 8 bytes into a live buffer from a non-blocking eventfd.
            unsafe { libc::read(fd.as_raw_fd(), count.as_mut_ptr().cast(), count.len()) };
        }
    }

    /// Whether something waits to be drained, or a departure to be asked for; the latter is
    /// reported once.
    fn pending(&self) -> bool {
        let mut state = lock(&self.state);
        let pending = state.queues.iter().any(|queue| !queue.payloads.is_empty()) || state.departure_unseen;
        state.departure_unseen = false;
        pending
    }

    fn add_queue(&self, subscription: Subscription) -> usize {
        let mut state = lock(&self.state);
        let limit = state.limit;
        state.queues.push(Queue {
            subscription,
            closed: false,
            payloads: PerSender::new(limit),
            last_setup: None,
        });
        state.queues.len() - 1
    }

    fn push(&self, queue: usize, sender: Sender, payload: &[u8]) {
        let mut state = lock(&self.state);
        let queued = state.queue(queue, sender, payload);
        drop(state);
        if queued {
            self.wake();
        }
    }

    fn close_queue(&self, queue: usize) {
        if let Some(queue) = lock(&self.state).queues.get_mut(queue) {
            queue.closed = true;
            queue.payloads.clear();
        }
    }

    /// Whether a Setup subscription has received a Setup.
    fn has_setup(&self, queue: usize) -> bool {
        lock(&self.state)
            .queues
            .get(queue)
            .is_some_and(|queue| queue.last_setup.is_some())
    }

    fn stray(&self, key: &str) {
        let mut state = lock(&self.state);
        state.strays += 1;
        if crate::codec::is_power_of_ten(state.strays) {
            tracing::warn!(
                "zenoh: {} samples on keys not of this run's senders dropped so far, such as {key}",
                state.strays
            );
        }
    }

    fn take(&self, queue: usize) -> Option<VecDeque<(Sender, Vec<u8>)>> {
        let mut state = lock(&self.state);
        let queue = state.queues.get_mut(queue).filter(|queue| !queue.closed)?;
        Some(queue.payloads.take())
    }

    fn depart(&self, peer: Peer) {
        let mut state = lock(&self.state);
        state.departed.push(peer);
        state.departure_unseen = true;
        drop(state);
        self.wake();
    }

    fn departed(&self) -> Vec<Peer> {
        std::mem::take(&mut lock(&self.state).departed)
    }

    fn wait(&self, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        let mut state = lock(&self.state);
        loop {
            let pending = state.queues.iter().any(|queue| !queue.payloads.is_empty());
            let now = Instant::now();
            if pending || state.departure_unseen || now >= deadline {
                state.departure_unseen = false;
                return;
            }
            state = self
                .changed
                .wait_timeout(state, deadline - now)
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .0;
        }
    }
}

/// `world`, `robot/3`, `observer`, `launcher`.
fn peer_key(peer: Peer) -> String {
    match peer {
        Peer::World => "world".into(),
        Peer::Robot(id) => format!("robot/{id}"),
        Peer::Observer => "observer".into(),
        Peer::Launcher => "launcher".into(),
        Peer::Bridge { first, last } => format!("bridge/{first}-{last}"),
    }
}

fn parse_peer(key: &str) -> Option<Peer> {
    match key {
        "world" => Some(Peer::World),
        "observer" => Some(Peer::Observer),
        "launcher" => Some(Peer::Launcher),
        _ => {
            if let Some(robot) = key.strip_prefix("robot/") {
                return parse_robot(robot).map(Peer::Robot);
            }
            let (first, last) = key.strip_prefix("bridge/")?.split_once('-')?;
            let (first, last) = (parse_robot(first)?, parse_robot(last)?);
            (first <= last).then_some(Peer::Bridge { first, last })
        }
    }
}

fn parse_robot(chunk: &str) -> Option<u32> {
    // Digits only, as the publishers write them (`u32::from_str` would take `+3` too).
    if chunk.is_empty() || !chunk.bytes().all(|byte| byte.is_ascii_digit()) {
        return None;
    }
    chunk.parse().ok().filter(|&id| (id as usize) < MAX_ROBOTS)
}

/// The key `peer` publishes `topic` on (see [`Route::keyed_by`](crate::route::Route)).
fn topic_key(prefix: &str, topic: Topic, peer: Peer) -> String {
    let route = route(topic.kind());
    match (route.keyed_by, topic.robot()) {
        (KeyedBy::Robot, Some(id)) => format!("{prefix}{}/{id}", route.name),
        _ => format!("{prefix}{}/{}", route.name, peer_key(peer)),
    }
}

/// The key of a batch of `kind` for or of robots `robots` (see [`Endpoint::publish_batch`]).
fn batch_key(prefix: &str, kind: MessageKind, robots: &RangeInclusive<u32>) -> String {
    format!("{prefix}{BATCH}/{}/{}-{}", kind.name(), robots.start(), robots.end())
}

/// The kind and robots of a batch key: Senses from the world, or what a bridge may send.
fn parse_batch_key(prefix: &str, key: &str) -> Option<(MessageKind, RangeInclusive<u32>)> {
    let rest = key.strip_prefix(prefix)?.strip_prefix(BATCH)?.strip_prefix('/')?;
    let (name, robots) = rest.split_once('/')?;
    let kind = kind_named(name)?;
    let Peer::Bridge { first, last } = parse_peer(&format!("bridge/{robots}"))? else {
        return None;
    };
    let batched = kind == MessageKind::Sense || route(kind).senders == Senders::OwnRobot;
    batched.then_some((kind, first..=last))
}

/// The key robot `robot`'s Sense is published on.
fn sense_key(prefix: &str, robot: u32) -> String {
    format!("{prefix}{}/{robot}", MessageKind::Sense.name())
}

/// The key expression a subscription listens on.
fn subscription_key(prefix: &str, subscription: Subscription) -> String {
    let kind = subscription.kind().name();
    match subscription {
        Subscription::Sense(id) => sense_key(prefix, id),
        _ => format!("{prefix}{kind}/*"),
    }
}

/// The topic and sender a key names, if it is one of this run's and the sender may publish
/// there.
fn parse_topic_key(prefix: &str, key: &str) -> Option<Sender> {
    let (name, rest) = key.strip_prefix(prefix)?.split_once('/')?;
    let route = route(kind_named(name)?);
    let (robot, sender) = match (route.keyed_by, route.senders) {
        (KeyedBy::Robot, Senders::OwnRobot) => {
            let id = parse_robot(rest)?;
            (id, Peer::Robot(id))
        }
        // Which robot's Sense is checked by zenoh itself: a Sense subscription names its key
        // whole.
        (KeyedBy::Robot, _) => (parse_robot(rest)?, Peer::World),
        (KeyedBy::Sender, _) => (0, parse_peer(rest)?),
    };
    let topic = Topic::of(route.kind, robot);
    may_publish(sender, topic).then_some((topic, sender))
}

/// zenoh's configuration for one peer of a run of `sizing`.
pub(crate) fn session_config(peer: Peer, sizing: Sizing, options: &ZenohOptions) -> Result<zenoh::Config, OpenError> {
    if options.secure.is_some() && sizing.direct {
        // Measured on one machine (docs/security.md): in the direct medium's mesh, zenoh
        // 1.10's TLS links stalled for seconds at a time (its TLS writes are not flushed), so
        // that robots decided without each other's States and runs took 10 to 100 times as
        // long.
        return Err(open_error(
            "a secured session",
            "secured runs take the relay medium: over the direct medium's mesh, zenoh's TLS links stalled for \
             seconds (see docs/security.md)",
        ));
    }
    let mut config = match &options.secure {
        Some(directory) => secured_config(directory, peer, sizing, options)?,
        None => zenoh::Config::default(),
    };
    let mut set = |key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|error| open_error(&format!("the configuration ({key} = {value})"), error))
    };
    set("mode", json_string("peer"))?;
    let listen = if options.listen.is_empty()
        && !options.connect.is_empty()
        && options.connect.iter().all(|endpoint| on_loopback(endpoint))
    {
        // One machine: other peers reach this one where it reaches them, and zenoh does not
        // tell others of the loopback addresses it finds by itself on `[::]`.
        let protocol = if options.secure.is_some() { "tls" } else { "tcp" };
        vec![format!("{protocol}/{LOOPBACK_LISTEN}")]
    } else if options.listen.is_empty() && options.secure.is_some() {
        // zenoh's default listener is a plain TCP one; a secured peer listens on TLS.
        vec![format!("tls/{EVERY_INTERFACE_LISTEN}")]
    } else {
        options.listen.clone()
    };
    if !listen.is_empty() {
        set("listen/endpoints", endpoint_list(&listen)?)?;
    }
    // An unsecured listener beyond loopback is open to anyone.
    let exposed: Vec<&str> = if options.secure.is_some() {
        Vec::new()
    } else if listen.is_empty() {
        vec!["every interface (zenoh's default, tcp/[::]:0)"]
    } else {
        listen
            .iter()
            .filter(|endpoint| !on_loopback(endpoint))
            .map(String::as_str)
            .collect()
    };
    for endpoint in exposed {
        tracing::warn!(
            "zenoh listens on {endpoint} without authentication or encryption: anyone who can reach it can read \
             the run, drive its robots and stop it (unsecured zenoh is for loopback experiments; secure a run \
             with `swarm secure init` and --secure)"
        );
    }
    set("connect/endpoints", endpoint_list(&options.connect)?)?;
    set("scouting/multicast/enabled", options.multicast_scouting.to_string())?;
    // Gossip tells every peer of the others so that they connect to each other: needed when
    // robots talk to each other (the direct medium); otherwise everything goes to or from the
    // world, and a full mesh would cost N² connections, each with its keep-alives.
    set("scouting/gossip/enabled", sizing.direct.to_string())?;
    set("scouting/delay", OPEN_DELAY.as_millis().to_string())?;
    set("transport/link/tx/lease", LEASE.as_millis().to_string())?;
    set("transport/link/tx/keep_alive", KEEP_ALIVES_PER_LEASE.to_string())?;
    // The world holds a session with every peer (in a direct run, every peer does), and at
    // start-up they all connect at once: zenoh's defaults (1000 sessions, 100 pending
    // handshakes) are below a 1000-robot run.
    let peers = sizing.robots.saturating_add(64);
    set("transport/unicast/max_sessions", peers.max(1000).to_string())?;
    set("transport/unicast/accept_pending", peers.max(100).to_string())?;
    // zenoh would reassemble up to 1 GiB; nothing of ours is larger than the codec's limit.
    set(
        "transport/link/rx/max_message_size",
        (DEFAULT_MAX_PAYLOAD + FRAGMENT_SLACK).to_string(),
    )?;
    Ok(config)
}

/// A secured role's configuration from its run's directory, checked: TLS with client
/// certificates and an enabled access-control list, and nothing but `tls/` endpoints given.
fn secured_config(
    directory: &std::path::Path,
    peer: Peer,
    sizing: Sizing,
    options: &ZenohOptions,
) -> Result<zenoh::Config, OpenError> {
    let path = crate::secure::config_path(directory, peer);
    let what = format!("the secured configuration {}", path.display());
    if !path.is_file() {
        return Err(open_error(
            &what,
            format!(
                "no such file: `{}` is not a directory made by `swarm secure init` for {} (its --robots too few?)",
                directory.display(),
                crate::secure::common_name(peer)
            ),
        ));
    }
    let mut config = zenoh::Config::from_file(&path).map_err(|error| open_error(&what, error))?;
    // The run's access-control list as this process knows it, not as the file says: a file
    // that was changed (to allow everything, say) must not open the run.
    let robots = u32::try_from(sizing.robots).unwrap_or(u32::MAX);
    let roster = crate::secure::Roster::of_directory(directory, robots).map_err(|error| open_error(&what, error))?;
    if let Peer::Bridge { first, last } = peer
        && !roster.bridges().contains(&(first..=last))
    {
        return Err(open_error(
            &what,
            format!(
                "{} names no bridge {first}-{last}: make the keys with `swarm secure init --bridge {first}-{last}`",
                directory.join(crate::secure::BRIDGES).display()
            ),
        ));
    }
    let list = serde_json::to_string(&crate::secure::access_control(&roster)).unwrap_or_default();
    config
        .insert_json5("access_control", &list)
        .map_err(|error| open_error(&what, error))?;
    // The files the configuration names by absolute path, found in the directory instead:
    // a copy of it elsewhere (on another machine) still works.
    let name = crate::secure::common_name(peer);
    let files = [
        ("root_ca_certificate", crate::secure::AUTHORITY_CERTIFICATE.to_string()),
        ("listen_certificate", format!("{name}.pem")),
        ("listen_private_key", format!("{name}-key.pem")),
        ("connect_certificate", format!("{name}.pem")),
        ("connect_private_key", format!("{name}-key.pem")),
    ];
    for (key, file) in files {
        let file = directory.join(file);
        let file = std::fs::canonicalize(&file).map_err(|error| open_error(&format!("{}", file.display()), error))?;
        config
            .insert_json5(
                &format!("transport/link/tls/{key}"),
                &json_string(&file.display().to_string()),
            )
            .map_err(|error| open_error(&what, error))?;
    }
    let get = |key: &str| config.get_json(key).unwrap_or_default();
    if get("access_control/enabled") != "true" || get("transport/link/tls/enable_mtls") != "true" {
        return Err(open_error(
            &what,
            "it does not enable both mutual TLS and access control",
        ));
    }
    for endpoint in options.listen.iter().chain(&options.connect) {
        if !endpoint.starts_with("tls/") {
            return Err(open_error(
                &format!("endpoint {endpoint:?}"),
                "a secured run takes only tls/ endpoints",
            ));
        }
    }
    Ok(config)
}

/// Whether an endpoint's address is a loopback one (`tcp/127.0.0.1:7447`, `tcp/[::1]:7447`,
/// `tcp/localhost:7447`).
fn on_loopback(endpoint: &str) -> bool {
    let address = endpoint.split_once('/').map_or(endpoint, |(_, address)| address);
    let address = address.split(['?', '#']).next().unwrap_or(address);
    let host = address.rsplit_once(':').map_or(address, |(host, _)| host);
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host == "localhost" || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// A JSON list of endpoints, each checked by zenoh's parser first for a clear error.
fn endpoint_list(endpoints: &[String]) -> Result<String, OpenError> {
    let mut quoted = Vec::with_capacity(endpoints.len());
    for endpoint in endpoints {
        endpoint
            .parse::<EndPoint>()
            .map_err(|error| open_error(&format!("endpoint {endpoint:?}"), error))?;
        quoted.push(json_string(endpoint));
    }
    Ok(format!("[{}]", quoted.join(",")))
}

fn json_string(text: &str) -> String {
    let mut quoted = String::with_capacity(text.len() + 2);
    quoted.push('"');
    for character in text.chars() {
        match character {
            '"' => quoted.push_str("\\\""),
            '\\' => quoted.push_str("\\\\"),
            c if c.is_control() => quoted.push_str(&format!("\\u{:04x}", u32::from(c))),
            c => quoted.push(c),
        }
    }
    quoted.push('"');
    quoted
}

fn open_error(what: &str, error: impl std::fmt::Display) -> OpenError {
    OpenError::Backend {
        backend: BACKEND,
        what: what.to_string(),
        message: error.to_string(),
    }
}

/// A random number for a liveliness token, drawn afresh on every call (std's hasher keys are
/// random, and differ from one `RandomState` to the next).
fn process_nonce() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut hasher = std::collections::hash_map::RandomState::new().build_hasher();
    hasher.write_u32(std::process::id());
    hasher.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    const PREFIX: &str = "orca-swarm/r1/";

    #[test]
    fn keys_name_the_sender() {
        assert_eq!(
            topic_key(PREFIX, Topic::State(17), Peer::Robot(17)),
            "orca-swarm/r1/state/17"
        );
        assert_eq!(
            topic_key(PREFIX, Topic::Command(17), Peer::Robot(17)),
            "orca-swarm/r1/command/17"
        );
        assert_eq!(
            topic_key(PREFIX, Topic::Ready(17), Peer::Robot(17)),
            "orca-swarm/r1/ready/17"
        );
        assert_eq!(sense_key(PREFIX, 17), "orca-swarm/r1/sense/17");
        assert_eq!(
            topic_key(PREFIX, Topic::Setup, Peer::World),
            "orca-swarm/r1/setup/world"
        );
        assert_eq!(
            topic_key(PREFIX, Topic::Frame, Peer::World),
            "orca-swarm/r1/frame/world"
        );
        assert_eq!(
            topic_key(PREFIX, Topic::Truth, Peer::World),
            "orca-swarm/r1/truth/world"
        );
        assert_eq!(
            topic_key(PREFIX, Topic::Control, Peer::World),
            "orca-swarm/r1/control/world"
        );
        assert_eq!(
            topic_key(PREFIX, Topic::Control, Peer::Launcher),
            "orca-swarm/r1/control/launcher"
        );
        assert_eq!(subscription_key(PREFIX, Subscription::States), "orca-swarm/r1/state/*");
        assert_eq!(
            subscription_key(PREFIX, Subscription::Sense(4)),
            "orca-swarm/r1/sense/4"
        );
        assert_eq!(subscription_key(PREFIX, Subscription::Setup), "orca-swarm/r1/setup/*");
    }

    #[test]
    fn keys_parse_back_and_strangers_do_not() {
        for (topic, peer) in [
            (Topic::State(3), Peer::Robot(3)),
            (Topic::Command(0), Peer::Robot(0)),
            (Topic::Ready(5), Peer::Robot(5)),
            (Topic::Setup, Peer::World),
            (Topic::Frame, Peer::World),
            (Topic::Truth, Peer::World),
            (Topic::Control, Peer::World),
            (Topic::Control, Peer::Launcher),
        ] {
            assert_eq!(
                parse_topic_key(PREFIX, &topic_key(PREFIX, topic, peer)),
                Some((topic, peer))
            );
        }
        assert_eq!(
            parse_topic_key(PREFIX, &sense_key(PREFIX, 9)),
            Some((Topic::Senses, Peer::World))
        );
        for stranger in [
            "orca-swarm/r2/state/3",
            "orca-swarm/r1/state/+3",
            "orca-swarm/r1/state/x",
            "orca-swarm/r1/sense/world",
            "orca-swarm/r1/state/3/extra",
            "orca-swarm/r1/state/99999999999",
            "orca-swarm/r1/frame/launcher",
            "orca-swarm/r1/ready/world",
            "orca-swarm/r1/command/robot/3",
            "orca-swarm/r1/truth/robot/3",
            "orca-swarm/r1/nonsense/world",
        ] {
            assert_eq!(parse_topic_key(PREFIX, stranger), None, "{stranger}");
        }
        for peer in [Peer::World, Peer::Robot(12), Peer::Observer, Peer::Launcher] {
            assert_eq!(parse_peer(&peer_key(peer)), Some(peer));
        }
    }

    #[test]
    fn batch_keys_name_a_bridges_robots_and_only_kinds_that_batch() {
        let key = batch_key(PREFIX, MessageKind::State, &(8..=15));
        assert_eq!(key, "orca-swarm/r1/batch/state/8-15");
        assert_eq!(parse_batch_key(PREFIX, &key), Some((MessageKind::State, 8..=15)));
        assert_eq!(
            parse_batch_key(PREFIX, "orca-swarm/r1/batch/sense/0-7"),
            Some((MessageKind::Sense, 0..=7))
        );
        for stranger in [
            "orca-swarm/r1/batch/frame/0-7",
            "orca-swarm/r1/batch/truth/0-7",
            "orca-swarm/r1/batch/control/0-7",
            "orca-swarm/r1/batch/state/7-0",
            "orca-swarm/r1/batch/state/8",
            "orca-swarm/r1/batch/state/8-15/x",
            "orca-swarm/r2/batch/state/8-15",
            "orca-swarm/r1/batch/state/0-99999999999",
        ] {
            assert_eq!(parse_batch_key(PREFIX, stranger), None, "{stranger}");
        }
        let bridge = Peer::Bridge { first: 8, last: 15 };
        assert_eq!(parse_peer(&peer_key(bridge)), Some(bridge));
        assert_eq!(parse_peer("bridge/15-8"), None);
    }

    /// A bridge's batch reaches a subscriber as each robot's own message, vouched for as that
    /// robot's, record `i` being robot `first + i`'s; a record beyond the key's range is a
    /// stray, and so is a batch that does not read.
    #[test]
    fn a_batch_is_each_robots_message_within_its_keys_range_only() {
        let inbox = Inbox::new(4);
        let states = inbox.add_queue(Subscription::States);
        let mut batch = crate::batch::BatchBuilder::new(9);
        assert!(batch.push(0, b"robot 8"));
        assert!(batch.push(7, b"robot 15"));
        assert!(batch.push(8, b"robot 16, not the bridge's"));
        inbox.push_batch(
            PREFIX,
            "orca-swarm/r1/batch/state/8-15",
            &batch.to_bytes(),
            Some(states),
        );
        let got: Vec<(Sender, Vec<u8>)> = inbox.take(states).unwrap().into_iter().collect();
        assert_eq!(
            got,
            vec![
                ((Topic::State(8), Peer::Robot(8)), b"robot 8".to_vec()),
                ((Topic::State(15), Peer::Robot(15)), b"robot 15".to_vec()),
            ]
        );
        assert_eq!(lock(&inbox.state).strays, 1);
        inbox.push_batch(PREFIX, "orca-swarm/r1/batch/state/8-15", b"\xff\xff", Some(states));
        inbox.push_batch(
            PREFIX,
            "orca-swarm/r1/batch/frame/8-15",
            &batch.to_bytes(),
            Some(states),
        );
        assert_eq!(lock(&inbox.state).strays, 3);
        assert!(inbox.take(states).unwrap().is_empty());
        // A bridge's Senses: each record to its robot's Sense queue, as the world's.
        let sense = inbox.add_queue(Subscription::Sense(9));
        lock(&inbox.state).sense_queues.insert(9, sense);
        let mut senses = crate::batch::BatchBuilder::new(8);
        assert!(senses.push(1, b"for 9"));
        inbox.push_batch(PREFIX, "orca-swarm/r1/batch/sense/8-15", &senses.to_bytes(), None);
        let got: Vec<(Sender, Vec<u8>)> = inbox.take(sense).unwrap().into_iter().collect();
        assert_eq!(got, vec![((Topic::Senses, Peer::World), b"for 9".to_vec())]);
    }

    /// A token put twice (its history reply racing its declaration) is one: the bridge is
    /// forgotten once its tokens are gone, and its robots' Senses go out one by one again.
    #[test]
    fn the_world_knows_a_bridge_while_one_of_its_tokens_lives() {
        let inbox = Inbox::new(4);
        inbox.bridge("alive/bridge/0-7/a", 0..=7, true);
        inbox.bridge("alive/bridge/0-7/a", 0..=7, true);
        inbox.bridge("alive/bridge/0-7/b", 0..=7, true);
        inbox.bridge("alive/bridge/8-15/c", 8..=15, true);
        inbox.bridge("alive/bridge/0-7/a", 0..=7, false);
        assert_eq!(inbox.bridges(), vec![0..=7, 8..=15]);
        inbox.bridge("alive/bridge/0-7/b", 0..=7, false);
        inbox.bridge("alive/bridge/20-30/d", 20..=30, false);
        assert_eq!(inbox.bridges(), vec![8..=15]);
    }

    #[test]
    fn a_full_queue_drops_its_senders_oldest_and_a_repeated_setup_is_dropped() {
        let inbox = Inbox::new(2);
        let states = inbox.add_queue(Subscription::States);
        let setup = inbox.add_queue(Subscription::Setup);
        let one = (Topic::State(1), Peer::Robot(1));
        let two = (Topic::State(2), Peer::Robot(2));
        for payload in [b"1a", b"1b", b"1c"] {
            inbox.push(states, one, payload);
        }
        inbox.push(states, two, b"2a");
        let got: Vec<Vec<u8>> = inbox.take(states).unwrap().into_iter().map(|(_, p)| p).collect();
        assert_eq!(got, vec![b"1b".to_vec(), b"1c".to_vec(), b"2a".to_vec()]);
        let world = (Topic::Setup, Peer::World);
        inbox.push(setup, world, b"setup");
        inbox.push(setup, world, b"setup");
        assert_eq!(inbox.take(setup).unwrap().len(), 1);
        inbox.push(setup, world, b"setup");
        assert_eq!(inbox.take(setup).unwrap().len(), 0);
    }

    /// The launcher starts agents right after the world, and on another machine they may
    /// start first: an agent whose session opened before the world listened still gets the
    /// Setup the world published before their link came up.
    #[test]
    fn a_robot_that_started_before_the_world_listened_still_gets_the_setup() {
        let run = RunId::new(&format!("early-agent-{}", std::process::id())).unwrap();
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|listener| listener.local_addr())
            .unwrap()
            .port();
        let world_endpoint = format!("tcp/127.0.0.1:{port}");
        let options = |listen: &[&String], connect: &[&String]| ZenohOptions {
            listen: listen.iter().map(|endpoint| endpoint.to_string()).collect(),
            connect: connect.iter().map(|endpoint| endpoint.to_string()).collect(),
            multicast_scouting: false,
            secure: None,
        };
        let mut agent = connect(&run, Peer::Robot(0), Sizing::new(1), &options(&[], &[&world_endpoint])).unwrap();
        let setup = agent.subscribe(Subscription::Setup).unwrap();
        let mut world = connect(&run, Peer::World, Sizing::new(1), &options(&[&world_endpoint], &[])).unwrap();
        let publisher = world.advertise(Topic::Setup).unwrap();
        world.publish(publisher, b"the setup").unwrap();
        let deadline = Instant::now() + Duration::from_secs(20);
        let mut got = Vec::new();
        while got.is_empty() && Instant::now() < deadline {
            agent.wait(Duration::from_millis(100)).unwrap();
            agent.drain(setup, &mut |payload| got.push(payload.to_vec())).unwrap();
        }
        assert_eq!(got, vec![b"the setup".to_vec()]);
    }

    #[test]
    fn endpoints_are_checked() {
        assert!(endpoint_list(&["tcp/127.0.0.1:7447".into()]).is_ok());
        assert!(endpoint_list(&["not an endpoint".into()]).is_err());
        assert_eq!(json_string("a\"b\\"), r#""a\"b\\""#);
        assert!(on_loopback("tcp/127.0.0.1:7447"));
        assert!(on_loopback("tcp/[::1]:7447"));
        assert!(on_loopback("tcp/localhost:7447#iface=lo"));
        assert!(!on_loopback("tcp/192.168.1.10:7447"));
        assert!(!on_loopback("tcp/[::]:7447"));
    }
}
