//! A role's connection to its run: a transport chosen by the command line, with the codec
//! on top (typed send, checked receive, rejections counted and logged now and then).

use std::time::{Duration, Instant};

use proto::batch::BatchBuilder;
use proto::codec::{self, Acceptance, DecodeError, EncodeError};
use proto::message::{Broadcast, Envelope, Header, Message, MessageKind, PROTOCOL_VERSION, Peer};
use proto::transport::{OpenError, ReceiveError, SendError, WaitError};
use proto::{PublisherId, Rejections, RunId, Sizing, SubscriberId, Subscription, Topic, Transport};
use world::scenario::Scenario;

use crate::options::{ArgsError, LinkArgs, TransportKind};

/// Why a link could not be opened, or failed.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The link's arguments are wrong.
    #[error(transparent)]
    Args(#[from] ArgsError),
    /// The transport would not open for this peer.
    #[error("cannot connect {peer} to the run: {source}")]
    Connect { peer: Peer, source: OpenError },
    /// Asked to end while connecting.
    #[error("interrupted while connecting")]
    Interrupted,
    /// A publisher would not open.
    #[error("cannot publish {topic:?}: {source}")]
    Advertise { topic: Topic, source: OpenError },
    /// A subscription would not open.
    #[error("cannot subscribe to {subscription:?}: {source}")]
    Subscribe {
        subscription: Subscription,
        source: OpenError,
    },
    /// A message would not encode.
    #[error("cannot encode a message of tick {tick}: {source}")]
    Encode { tick: u64, source: EncodeError },
    /// A robot's message out of order in a batch.
    #[error("robot {robot} out of order or outside a batch of {robots}")]
    Batch { robot: u32, robots: usize },
    /// A message would not go out.
    #[error("cannot send a message of tick {tick}: {source}")]
    Send { tick: u64, source: SendError },
    /// Reading a subscription failed.
    #[error("cannot receive: {0}")]
    Receive(#[from] ReceiveError),
    /// Waiting failed, or was interrupted.
    #[error(transparent)]
    Wait(#[from] WaitError),
}

/// Tells a world that is gone from one that is only quiet: when it was last heard, against
/// the patience of `--world-silence-s` ([`LinkArgs::world_silence`]): that long once it ticks,
/// five times as long before (a debug build starting 1000 agents measured gaps of 10 s
/// between the heartbeats of a world waiting for everyone to join).
#[derive(Clone, Copy, Debug)]
pub struct WorldWatch {
    heard: Instant,
    silence: Duration,
}

impl WorldWatch {
    /// The world was heard just now; it may be silent for `silence` once it ticks.
    pub fn new(silence: Duration) -> Self {
        Self {
            heard: Instant::now(),
            silence,
        }
    }

    /// Notes whether the world `spoke` since the last call; if it did not and has been silent
    /// beyond patience (`ticking`: whether it has ticked yet), what to say about it.
    pub fn silent_too_long(&mut self, spoke: bool, ticking: bool) -> Option<WorldGone> {
        if spoke {
            self.heard = Instant::now();
            return None;
        }
        let patience = if ticking { self.silence } else { self.silence * 5 };
        (self.heard.elapsed() >= patience).then_some(WorldGone { patience })
    }
}

/// The world was silent beyond patience.
#[derive(Clone, Copy, Debug, thiserror::Error)]
#[error("heard nothing from the world for {patience:?}: it is gone, or the link to it is")]
pub struct WorldGone {
    /// How long it was silent.
    pub patience: Duration,
}

/// A connection with the codec on top.
pub struct Link {
    transport: Box<dyn Transport>,
    run: RunId,
    accept: Acceptance,
    rejections: Rejections,
    subscriptions: Vec<Subscription>,
    /// This process's incarnation (see [`Header::incarnation`]).
    incarnation: u32,
    /// Scratch of [`Link::receive_frames_near`]: the broadcasts read of a Frame.
    near: Vec<Broadcast>,
    /// Scratch of the senders: the message being encoded.
    encoded: Vec<u8>,
}

/// Opens the transport the arguments name.
pub fn connect_transport(
    args: &LinkArgs,
    run: &RunId,
    peer: Peer,
    sizing: Sizing,
) -> Result<Box<dyn Transport>, LinkError> {
    args.check_secure([peer])?;
    match args.transport {
        TransportKind::Ipc => match &args.ipc_domain {
            Some(domain) => proto::ipc::connect_in(run, domain, peer, sizing),
            None => proto::ipc::connect(run, peer, sizing),
        }
        .map(|endpoint| Box::new(endpoint) as Box<dyn Transport>)
        .map_err(|source| LinkError::Connect { peer, source }),
        TransportKind::Zenoh => crate::zenoh_link::connect(args, run, peer, sizing),
    }
}

impl Link {
    /// Connects `peer` to the run the arguments name.
    pub fn connect(args: &LinkArgs, peer: Peer, sizing: Sizing) -> Result<Link, LinkError> {
        let run = args.run()?;
        // A termination request while connecting would kill the process halfway through
        // creating its iceoryx2 node, which then stays behind neither alive nor dead: from
        // here on Ctrl-C and SIGTERM are noted, and end the process cleanly at its next wait.
        crate::launch::catch_interrupts();
        let transport = connect_transport(args, &run, peer, sizing)?;
        if crate::launch::interrupted() {
            return Err(LinkError::Interrupted);
        }
        Ok(Self::over(transport, run))
    }

    /// The codec over an open transport.
    pub fn over(transport: Box<dyn Transport>, run: RunId) -> Link {
        Link {
            accept: Acceptance::new(&run),
            transport,
            run,
            rejections: Rejections::default(),
            subscriptions: Vec::new(),
            incarnation: rand::random(),
            near: Vec::new(),
            encoded: Vec::new(),
        }
    }

    /// This process's incarnation, which every message it sends carries.
    pub fn incarnation(&self) -> u32 {
        self.incarnation
    }

    /// The run.
    pub fn run(&self) -> &RunId {
        &self.run
    }

    /// From now on, ids and lengths are checked against this scenario's roster.
    pub fn set_roster(&mut self, scenario: &Scenario) {
        self.accept = self.accept.with_roster(scenario);
    }

    /// Opens a publisher.
    pub fn advertise(&mut self, topic: Topic) -> Result<PublisherId, LinkError> {
        self.transport
            .advertise(topic)
            .map_err(|source| LinkError::Advertise { topic, source })
    }

    /// Opens a subscription.
    pub fn subscribe(&mut self, subscription: Subscription) -> Result<SubscriberId, LinkError> {
        let id = self
            .transport
            .subscribe(subscription)
            .map_err(|source| LinkError::Subscribe { subscription, source })?;
        if self.subscriptions.len() <= id.0 {
            self.subscriptions.resize(id.0 + 1, subscription);
        }
        self.subscriptions[id.0] = subscription;
        Ok(id)
    }

    /// Closes a subscription (see [`proto::Transport::unsubscribe`]).
    pub fn unsubscribe(&mut self, subscriber: SubscriberId) -> Result<(), LinkError> {
        Ok(self.transport.unsubscribe(subscriber)?)
    }

    /// Encodes and publishes `message` for `tick`.
    pub fn send(&mut self, publisher: PublisherId, tick: u64, message: &Message) -> Result<(), LinkError> {
        codec::encode_into(self.header(tick), message, &mut self.encoded)
            .map_err(|source| LinkError::Encode { tick, source })?;
        self.transport
            .publish(publisher, &self.encoded)
            .map_err(|source| LinkError::Send { tick, source })
    }

    /// Encodes each robot's message for `tick` into one batch of a run of `robots` robots
    /// (see `proto::batch`), in increasing robot id, and publishes it.
    pub fn send_batch(
        &mut self,
        publisher: PublisherId,
        tick: u64,
        robots: usize,
        messages: &[(u32, Message)],
    ) -> Result<(), LinkError> {
        let header = self.header(tick);
        let mut batch = BatchBuilder::new(robots);
        for (robot, message) in messages {
            codec::encode_into(header, message, &mut self.encoded)
                .map_err(|source| LinkError::Encode { tick, source })?;
            if !batch.push(*robot, &self.encoded) {
                return Err(LinkError::Batch { robot: *robot, robots });
            }
        }
        self.transport
            .publish(publisher, &batch.to_bytes())
            .map_err(|source| LinkError::Send { tick, source })
    }

    fn header(&self, tick: u64) -> Header {
        Header {
            version: PROTOCOL_VERSION,
            run: self.run.token(),
            tick,
            sender: self.transport.peer(),
            incarnation: self.incarnation,
        }
    }

    /// Hands every valid message waiting on `subscriber` to `deliver`; invalid ones are
    /// counted and dropped. Returns how many were delivered.
    pub fn receive(&mut self, subscriber: SubscriberId, mut deliver: impl FnMut(Envelope)) -> Result<usize, LinkError> {
        let kind = self
            .subscriptions
            .get(subscriber.0)
            .map_or(MessageKind::Control, |subscription| subscription.kind());
        let accept = self.accept;
        let rejections = &mut self.rejections;
        let mut delivered = 0;
        self.transport
            .drain_vouched(
                subscriber,
                &mut |vouched, payload| match codec::decode_kind(payload, &accept, kind) {
                    // The codec has checked that the message is its sender's to send; the key it
                    // came on must be that sender's too (a robot putting a Command of another on
                    // its own key would otherwise speak for it).
                    Ok(envelope) if vouched.is_some_and(|vouched| vouched != envelope.header.sender) => rejections
                        .count(
                            kind.name(),
                            &DecodeError::Impostor {
                                kind,
                                claimed: envelope.header.sender,
                                vouched: vouched.unwrap_or(envelope.header.sender),
                            },
                        ),
                    Ok(envelope) => {
                        delivered += 1;
                        deliver(envelope);
                    }
                    Err(error) => rejections.count(kind.name(), &error),
                },
            )?;
        Ok(delivered)
    }

    /// Reads every valid Frame waiting on `subscriber` in place, handing `deliver` its tick
    /// and its broadcasts in the cells within `reach` of `at` (every one within `reach`, and
    /// some a little farther: the caller picks). A Frame that does not pass, or a broadcast read
    /// from it that does not, is counted and dropped whole. Returns how many were delivered.
    pub fn receive_frames_near(
        &mut self,
        subscriber: SubscriberId,
        (at, reach): (glam::Vec2, f32),
        mut deliver: impl FnMut(u64, &[Broadcast]),
    ) -> Result<usize, LinkError> {
        let accept = self.accept;
        let rejections = &mut self.rejections;
        let name = MessageKind::Frame.name();
        let mut delivered = 0;
        let near = &mut self.near;
        self.transport.drain_vouched(subscriber, &mut |vouched, payload| {
            near.clear();
            let read = codec::view_frame(payload, &accept).and_then(|view| {
                let tick = view.header.tick;
                view.frame.near(at, reach, |broadcast| {
                    codec::check_broadcast(&broadcast, tick, &accept)?;
                    near.push(broadcast);
                    Ok::<(), DecodeError>(())
                })?;
                Ok(view.header)
            });
            match read {
                Ok(header) if vouched.is_some_and(|vouched| vouched != header.sender) => rejections.count(
                    name,
                    &DecodeError::Impostor {
                        kind: MessageKind::Frame,
                        claimed: header.sender,
                        vouched: vouched.unwrap_or(header.sender),
                    },
                ),
                Ok(header) => {
                    delivered += 1;
                    deliver(header.tick, near);
                }
                Err(error) => rejections.count(name, &error),
            }
        })?;
        Ok(delivered)
    }

    /// Blocks until something may have arrived, or `timeout`.
    pub fn wait(&mut self, timeout: Duration) -> Result<(), WaitError> {
        // Whichever handler took a termination request, the transport's (iceoryx2 installs
        // its own) or ours (`Link::connect`), the wait reports it.
        // iceoryx2's flag is reset once read: ours keeps it for every later look.
        if let Err(error) = self.transport.wait(timeout) {
            if matches!(error, WaitError::Interrupted) {
                crate::launch::note_interrupt();
            }
            return Err(error);
        }
        if crate::launch::interrupted() {
            return Err(WaitError::Interrupted);
        }
        Ok(())
    }

    /// Peers gone since the last call.
    pub fn departed(&mut self) -> Result<Vec<Peer>, WaitError> {
        self.transport.departed()
    }

    /// Messages rejected so far.
    pub fn rejected(&self) -> u64 {
        self.rejections.total()
    }
}
