//! The one interface every process talks through. A backend moves opaque payloads (the
//! codec's bytes) between peers of one run; it never looks inside them.
//!
//! The model is publish-subscribe on a fixed set of topics (one per message kind, some per
//! robot; the world's Sense of a tick goes out as one [`batch`](crate::batch) of a record per
//! robot, each robot receiving only its own). A process opens its publishers and subscriptions once, then loops: `wait` until
//! something may have arrived, `drain` each subscription (everything waiting, oldest first),
//! `publish`. Waiting blocks in the OS (no busy polling); a wake-up may be spurious.

use std::time::Duration;

use crate::message::{MessageKind, Peer};
use crate::route::route;
#[cfg(doc)]
use crate::route::{Route, Senders};

/// Where a payload is published.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Topic {
    /// The run's Setup, kept for late joiners (world).
    Setup,
    /// Sense for every robot (world): each payload is a [`batch`](crate::batch) whose record
    /// `i` goes to robot `i`'s [`Subscription::Sense`].
    Senses,
    /// One robot's State broadcast (that robot).
    State(u32),
    /// The medium's Frame (world).
    Frame,
    /// One robot's Command (that robot).
    Command(u32),
    /// Truth (world).
    Truth,
    /// Run control (world, launcher).
    Control,
    /// One robot's Ready (that robot).
    Ready(u32),
}

/// What a subscriber receives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Subscription {
    /// The Setup: the last one published, even if published before subscribing.
    Setup,
    /// Sense for one robot: its record of each [`Topic::Senses`] batch.
    Sense(u32),
    /// Every robot's State broadcasts.
    States,
    /// Frames.
    Frame,
    /// Every robot's Commands.
    Commands,
    /// Truth.
    Truth,
    /// Run control.
    Control,
    /// Every robot's Readys.
    Readys,
}

impl Topic {
    /// The kind of message it carries.
    pub fn kind(self) -> MessageKind {
        match self {
            Topic::Setup => MessageKind::Setup,
            Topic::Senses => MessageKind::Sense,
            Topic::State(_) => MessageKind::State,
            Topic::Frame => MessageKind::Frame,
            Topic::Command(_) => MessageKind::Command,
            Topic::Truth => MessageKind::Truth,
            Topic::Control => MessageKind::Control,
            Topic::Ready(_) => MessageKind::Ready,
        }
    }

    /// The topic of `kind`; for a robot's own kinds ([`Senders::OwnRobot`]), robot `robot`'s.
    pub fn of(kind: MessageKind, robot: u32) -> Topic {
        match kind {
            MessageKind::Setup => Topic::Setup,
            MessageKind::Sense => Topic::Senses,
            MessageKind::State => Topic::State(robot),
            MessageKind::Frame => Topic::Frame,
            MessageKind::Command => Topic::Command(robot),
            MessageKind::Truth => Topic::Truth,
            MessageKind::Control => Topic::Control,
            MessageKind::Ready => Topic::Ready(robot),
        }
    }

    /// The robot it belongs to, for a robot's own topics.
    pub fn robot(self) -> Option<u32> {
        match self {
            Topic::State(id) | Topic::Command(id) | Topic::Ready(id) => Some(id),
            _ => None,
        }
    }

    /// Whether a subscription receives what is published here (for [`Topic::Senses`]: its
    /// robot's record of it): each kind has one topic and one subscription.
    pub fn matches(self, subscription: Subscription) -> bool {
        self.kind() == subscription.kind()
    }
}

impl Subscription {
    /// The kind of message it receives.
    pub fn kind(self) -> MessageKind {
        match self {
            Subscription::Setup => MessageKind::Setup,
            Subscription::Sense(_) => MessageKind::Sense,
            Subscription::States => MessageKind::State,
            Subscription::Frame => MessageKind::Frame,
            Subscription::Commands => MessageKind::Command,
            Subscription::Truth => MessageKind::Truth,
            Subscription::Control => MessageKind::Control,
            Subscription::Readys => MessageKind::Ready,
        }
    }
}

/// A publisher opened by [`Transport::advertise`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PublisherId(pub usize);

/// A subscription opened by [`Transport::subscribe`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SubscriberId(pub usize);

/// How large a run is: backends size their resources (queues, connections, shared memory)
/// from it instead of leaving library defaults.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sizing {
    /// Robots in the run.
    pub robots: usize,
    /// Whether every agent subscribes to every State (`--medium direct`).
    pub direct: bool,
    /// Payloads a subscriber may hold unread per publisher before the oldest is dropped.
    pub queue: usize,
}

impl Sizing {
    /// A run of `robots` robots through the relay.
    pub fn new(robots: usize) -> Self {
        Self {
            robots,
            direct: false,
            queue: 16,
        }
    }
}

/// Why a connection, publisher or subscription could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The backend refused (shared memory, network, configuration); its message says why.
    #[error("{backend}: cannot open {what}: {message}")]
    Backend {
        /// Which backend.
        backend: &'static str,
        /// What was being opened.
        what: String,
        /// The backend's reason.
        message: String,
    },
    /// This peer may not publish on that topic (a robot publishing another's State, ...).
    #[error("{peer} may not publish {topic:?}")]
    NotAllowed {
        /// The peer.
        peer: Peer,
        /// The topic.
        topic: Topic,
    },
}

/// Why a payload could not be published.
#[derive(Debug, thiserror::Error)]
pub enum SendError {
    /// No such publisher.
    #[error("no publisher {0:?}")]
    UnknownPublisher(PublisherId),
    /// A [`Topic::Senses`] payload that is not a readable batch.
    #[error("not a batch: {0}")]
    Batch(#[from] crate::batch::BatchError),
    /// Larger than the backend carries.
    #[error("payload of {len} bytes, at most {max}")]
    Oversized {
        /// Its length.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// The backend failed; its message says why.
    #[error("{backend}: send failed: {message}")]
    Backend {
        /// Which backend.
        backend: &'static str,
        /// The backend's reason.
        message: String,
    },
}

/// Why receiving failed.
#[derive(Debug, thiserror::Error)]
pub enum ReceiveError {
    /// No such subscription.
    #[error("no subscription {0:?}")]
    UnknownSubscriber(SubscriberId),
    /// The backend failed; its message says why.
    #[error("{backend}: receive failed: {message}")]
    Backend {
        /// Which backend.
        backend: &'static str,
        /// The backend's reason.
        message: String,
    },
}

/// Why waiting or asking for departed peers failed.
#[derive(Debug, thiserror::Error)]
pub enum WaitError {
    /// Interrupted by a signal (Ctrl-C): the caller should stop.
    #[error("interrupted")]
    Interrupted,
    /// The backend failed; its message says why.
    #[error("{backend}: {message}")]
    Backend {
        /// Which backend.
        backend: &'static str,
        /// The backend's reason.
        message: String,
    },
}

/// A peer's connection to the run.
pub trait Transport {
    /// Which backend (for logs).
    fn backend(&self) -> &'static str;

    /// Who this endpoint is.
    fn peer(&self) -> Peer;

    /// Opens a publisher on `topic`.
    fn advertise(&mut self, topic: Topic) -> Result<PublisherId, OpenError>;

    /// Opens a subscription.
    fn subscribe(&mut self, subscription: Subscription) -> Result<SubscriberId, OpenError>;

    /// Publishes one payload (to every current subscriber; for [`Topic::Setup`] also to
    /// later ones; for [`Topic::Senses`] a batch, each record to its robot, an empty record to
    /// nobody).
    fn publish(&mut self, publisher: PublisherId, payload: &[u8]) -> Result<(), SendError>;

    /// Hands every payload waiting on `subscriber` to `deliver`, oldest first per sender;
    /// returns how many. The slice may be the shared-memory sample itself: read it in place.
    /// A batch that cannot be read is handed on as an empty payload, which the codec rejects
    /// (and the receiver counts).
    fn drain(&mut self, subscriber: SubscriberId, deliver: &mut dyn FnMut(&[u8])) -> Result<usize, ReceiveError>;

    /// As [`drain`](Self::drain), with the sender the transport vouches for, if it can: on
    /// zenoh the one the key names (which, in a secured run, zenoh's access control lets no
    /// one else put on). A receiver drops a message that names another sender. ipc and
    /// inproc vouch for nobody.
    fn drain_vouched(
        &mut self,
        subscriber: SubscriberId,
        deliver: &mut dyn FnMut(Option<Peer>, &[u8]),
    ) -> Result<usize, ReceiveError> {
        self.drain(subscriber, &mut |payload| deliver(None, payload))
    }

    /// Closes a subscription: nothing more arrives on it and what waits there is dropped; its
    /// id is unknown afterwards. (An agent closes its Setup subscription once it has the Setup:
    /// on ipc, every later joiner would wake it otherwise.)
    fn unsubscribe(&mut self, subscriber: SubscriberId) -> Result<(), ReceiveError>;

    /// Blocks until something may have arrived on any subscription, or `timeout` passes.
    fn wait(&mut self, timeout: Duration) -> Result<(), WaitError>;

    /// Peers of the run that have gone (exited or died) since the last call; a process of a
    /// peer that died is reported even if another process of that peer has come since.
    fn departed(&mut self) -> Result<Vec<Peer>, WaitError>;
}

/// Whether `peer` may publish on `topic` ([`Route::senders`]): robots only their own State,
/// Command and Ready, the world the rest, the launcher Control; a bridge what its robots may.
pub fn may_publish(peer: Peer, topic: Topic) -> bool {
    let senders = route(topic.kind()).senders;
    match (peer, topic.robot()) {
        (Peer::Bridge { .. }, Some(robot)) => peer.speaks_for(robot) && senders.allow(Peer::Robot(robot), Some(robot)),
        _ => senders.allow(peer, topic.robot()),
    }
}

/// Raises the soft limit on open files to the hard limit, once per process (the world holds
/// several descriptors per agent, on every backend); a failure is logged, not fatal (a small
/// run needs few files).
pub(crate) fn raise_open_files_limit() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        #[cfg(unix)]
        {
            let mut limit = libc::rlimit {
                rlim_cur: 0,
                rlim_max: 0,
            };
            // SAFETY: getrlimit writes into the struct it is given, which outlives the call.
            if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) } != 0 {
                tracing::warn!("cannot read the open files limit: {}", std::io::Error::last_os_error());
                return;
            }
            if limit.rlim_cur < limit.rlim_max {
                let wanted = libc::rlimit {
                    rlim_cur: limit.rlim_max,
                    rlim_max: limit.rlim_max,
                };
                // SAFETY: setrlimit only reads the struct it is given.
                if unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &wanted) } != 0 {
                    tracing::warn!(
                        "cannot raise the open files limit from {} to {}: {}",
                        limit.rlim_cur,
                        limit.rlim_max,
                        std::io::Error::last_os_error()
                    );
                }
            }
        }
    });
}
