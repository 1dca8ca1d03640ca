//! Channels inside one process: the reference backend for tests and the in-process swarm.
//! A [`Network`] is one run; every [`Endpoint`] connected to it is one peer.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use crate::batch::Batch;
use crate::message::Peer;
use crate::queue::PerSender;
use crate::transport::{
    OpenError, PublisherId, ReceiveError, SendError, Sizing, SubscriberId, Subscription, Topic, Transport, WaitError,
    may_publish,
};

const BACKEND: &str = "inproc";

/// One run's channels.
#[derive(Clone)]
pub struct Network {
    shared: Arc<Shared>,
}

struct Shared {
    state: Mutex<State>,
}

#[derive(Default)]
struct State {
    sizing: Option<Sizing>,
    /// The last Setup published.
    setup: Option<Vec<u8>>,
    subscribers: Vec<Queue>,
    peers: Vec<PeerEntry>,
    /// Each endpoint's own, by its index: signalled when something is queued for it or a peer
    /// departs. One for all would wake every robot's thread at every robot's message: with a
    /// swarm or two of tens of robots on two cores, most of the time went to threads woken
    /// for nothing.
    wakers: Vec<Arc<Condvar>>,
    /// Bumped on every publish and departure, so that a waiter knows whether to sleep.
    generation: u64,
}

struct Queue {
    endpoint: usize,
    subscription: Subscription,
    /// Unsubscribed: nothing more is queued here.
    closed: bool,
    /// Per sender topic, so that one flooding sender cannot push out another's payloads.
    payloads: PerSender<Topic>,
}

struct PeerEntry {
    peer: Peer,
    alive: bool,
    /// Endpoints that have not yet been told of this departure.
    unseen_by: Vec<usize>,
}

impl Network {
    /// A new, empty run.
    pub fn new(sizing: Sizing) -> Self {
        Self {
            shared: Arc::new(Shared {
                state: Mutex::new(State {
                    sizing: Some(sizing),
                    ..State::default()
                }),
            }),
        }
    }

    /// Connects a peer.
    pub fn connect(&self, peer: Peer) -> Endpoint {
        let mut state = lock(&self.shared);
        let index = state.peers.len();
        state.peers.push(PeerEntry {
            peer,
            alive: true,
            unseen_by: Vec::new(),
        });
        let waker = Arc::new(Condvar::new());
        state.wakers.push(Arc::clone(&waker));
        Endpoint {
            shared: Arc::clone(&self.shared),
            waker,
            index,
            peer,
            publishers: Vec::new(),
            subscribers: Vec::new(),
            seen_generation: 0,
        }
    }
}

fn lock(shared: &Shared) -> MutexGuard<'_, State> {
    // A panic elsewhere while holding the lock leaves plain data behind: keep going.
    shared.state.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// One peer's connection to a [`Network`].
pub struct Endpoint {
    shared: Arc<Shared>,
    /// This endpoint's entry in the network's `wakers`.
    waker: Arc<Condvar>,
    index: usize,
    peer: Peer,
    publishers: Vec<Topic>,
    /// Indices into the network's queues; `None` once unsubscribed.
    subscribers: Vec<Option<usize>>,
    seen_generation: u64,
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
        self.publishers.push(topic);
        Ok(PublisherId(self.publishers.len() - 1))
    }

    fn subscribe(&mut self, subscription: Subscription) -> Result<SubscriberId, OpenError> {
        let mut state = lock(&self.shared);
        let mut payloads = PerSender::new(state.sizing.map_or(16, |sizing| sizing.queue));
        if subscription == Subscription::Setup
            && let Some(setup) = &state.setup
        {
            payloads.push(Topic::Setup, setup.clone());
        }
        state.subscribers.push(Queue {
            endpoint: self.index,
            subscription,
            closed: false,
            payloads,
        });
        self.subscribers.push(Some(state.subscribers.len() - 1));
        Ok(SubscriberId(self.subscribers.len() - 1))
    }

    fn publish(&mut self, publisher: PublisherId, payload: &[u8]) -> Result<(), SendError> {
        let topic = *self
            .publishers
            .get(publisher.0)
            .ok_or(SendError::UnknownPublisher(publisher))?;
        let batch = match topic {
            Topic::Senses => Some(Batch::open(payload)?),
            _ => None,
        };
        let mut guard = lock(&self.shared);
        let state = &mut *guard;
        if topic == Topic::Setup {
            state.setup = Some(payload.to_vec());
        }
        for queue in state
            .subscribers
            .iter_mut()
            .filter(|queue| !queue.closed && topic.matches(queue.subscription))
        {
            // A batch is split here: each robot gets its own record (a bad one as an empty
            // payload, for the codec to reject).
            let payload = match (batch, queue.subscription) {
                (Some(batch), Subscription::Sense(robot)) => match batch.delivery(robot) {
                    Some(record) => record,
                    None => continue,
                },
                _ => payload,
            };
            queue.payloads.push(topic, payload.to_vec());
            // Under the lock, so that the waiter cannot miss it between its check and its sleep.
            state.wakers[queue.endpoint].notify_one();
        }
        state.generation += 1;
        Ok(())
    }

    fn drain(&mut self, subscriber: SubscriberId, deliver: &mut dyn FnMut(&[u8])) -> Result<usize, ReceiveError> {
        let queue_index = self
            .subscribers
            .get(subscriber.0)
            .copied()
            .flatten()
            .ok_or(ReceiveError::UnknownSubscriber(subscriber))?;
        let payloads = lock(&self.shared).subscribers[queue_index].payloads.take();
        let count = payloads.len();
        for (_, payload) in &payloads {
            deliver(payload);
        }
        Ok(count)
    }

    fn unsubscribe(&mut self, subscriber: SubscriberId) -> Result<(), ReceiveError> {
        let queue_index = self
            .subscribers
            .get_mut(subscriber.0)
            .and_then(Option::take)
            .ok_or(ReceiveError::UnknownSubscriber(subscriber))?;
        let mut state = lock(&self.shared);
        let queue = &mut state.subscribers[queue_index];
        queue.closed = true;
        queue.payloads.clear();
        Ok(())
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), WaitError> {
        let deadline = Instant::now() + timeout;
        let mut state = lock(&self.shared);
        loop {
            let pending = self
                .subscribers
                .iter()
                .flatten()
                .any(|&queue| !state.subscribers[queue].payloads.is_empty());
            if pending || state.generation != self.seen_generation && self.has_departure(&state) {
                self.seen_generation = state.generation;
                return Ok(());
            }
            let now = Instant::now();
            if now >= deadline {
                self.seen_generation = state.generation;
                return Ok(());
            }
            state = self
                .waker
                .wait_timeout(state, deadline - now)
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .0;
        }
    }

    fn departed(&mut self) -> Result<Vec<Peer>, WaitError> {
        let mut state = lock(&self.shared);
        let me = self.index;
        let mut gone = Vec::new();
        for entry in &mut state.peers {
            if let Some(position) = entry.unseen_by.iter().position(|&endpoint| endpoint == me) {
                entry.unseen_by.swap_remove(position);
                gone.push(entry.peer);
            }
        }
        Ok(gone)
    }
}

impl Endpoint {
    fn has_departure(&self, state: &State) -> bool {
        state.peers.iter().any(|entry| entry.unseen_by.contains(&self.index))
    }
}

impl Drop for Endpoint {
    fn drop(&mut self) {
        let mut state = lock(&self.shared);
        let me = self.index;
        // Everyone else connected now hears of the departure.
        let others: Vec<usize> = (0..state.peers.len())
            .filter(|&index| index != me && state.peers[index].alive)
            .collect();
        let entry = &mut state.peers[me];
        entry.alive = false;
        entry.unseen_by = others;
        for queue in state.subscribers.iter_mut().filter(|queue| queue.endpoint == me) {
            queue.payloads.clear();
            // A dropped endpoint's queue receives nothing more.
            queue.subscription = Subscription::Sense(u32::MAX);
        }
        state.generation += 1;
        for waker in &state.wakers {
            waker.notify_one();
        }
    }
}
