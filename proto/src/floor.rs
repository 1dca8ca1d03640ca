//! A benchmark's floor: the swarm's pattern of messages over a transport's own API, and
//! nothing else. Each tick the world sends one sample that every agent reads and each agent
//! answers with one, twice (world -> N agents -> world -> N agents -> world: the Sense and
//! State, the Frame and Command of a lockstep tick), every wake-up through the transport's own
//! (iceoryx2's events; zenoh's subscriber channel), no codec, no batches, no avoidance. On
//! zenoh the sessions are configured as the swarm's (`zenoh::session_config`: the relay's
//! star around the world). `swarm bench` runs it beside the swarm, with as many processes, so
//! that every swarm figure is also a ratio to what the transport allows on the machine at
//! that moment.
//!
//! On iceoryx2 the way up is sharded as the swarm's uplink is (`ipc::shards`): robot r
//! publishes on shard r mod K of at most 32 robots, and the world drains only the shards it
//! was notified on, so that the floor has no N² scan the swarm does not have.
//!
//! A sample is 16 bytes: the tick (u64), the hop (u32: 1 and 2 within a tick, [`HELLO`] and
//! [`STOP`] around the run) and the robot (u32), little-endian.

use std::time::{Duration, Instant};

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use zenoh::Wait;
use zenoh::handlers::{FifoChannel, FifoChannelHandler};
use zenoh::sample::Sample;

use crate::codec::MAX_ROBOTS;
use crate::ipc::run_config;
use crate::message::Peer;
use crate::transport::Sizing;
use crate::zenoh::ZenohOptions;

/// The hop an agent says it is there with.
pub const HELLO: u32 = u32::MAX - 1;

/// The hop the world ends the run with.
pub const STOP: u32 = u32::MAX;

const SAMPLE: usize = 16;

/// How often an agent says hello until the run begins.
const HELLO_EVERY: Duration = Duration::from_millis(100);

/// Why the floor could not be measured.
#[derive(Debug, thiserror::Error)]
pub enum FloorError {
    /// iceoryx2 refused to open a node, service or port.
    #[error("iceoryx2: cannot open {what}: {message}")]
    Open {
        /// What was being opened.
        what: &'static str,
        /// iceoryx2's reason.
        message: String,
    },
    /// A sample could not be sent, received or waited for.
    #[error("iceoryx2: {what} failed: {message}")]
    Io {
        /// What failed.
        what: &'static str,
        /// iceoryx2's reason.
        message: String,
    },
    /// The other side did not answer in time.
    #[error("no {waiting} within {patience:?}")]
    Timeout {
        /// What was awaited.
        waiting: String,
        /// How long it was awaited.
        patience: Duration,
    },
    /// A signal (Ctrl-C, SIGTERM) asked this process to end.
    #[error("interrupted")]
    Interrupted,
    /// The run has no agents, or more than a run may have.
    #[error("a floor run has 1 to {max} agents, not {agents}")]
    AgentCount {
        /// How many were asked for.
        agents: usize,
        /// The most a run may have.
        max: usize,
    },
    /// The robot id is not one of the run's.
    #[error("robot {robot} is not one of the {agents} agents")]
    UnknownRobot {
        /// The id.
        robot: u32,
        /// How many agents the run has.
        agents: usize,
    },
}

fn open_error<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> FloorError {
    move |error| FloorError::Open {
        what,
        message: format!("{error:?}"),
    }
}

fn io_error(what: &'static str, error: &dyn std::fmt::Debug) -> FloorError {
    FloorError::Io {
        what,
        message: format!("{error:?}"),
    }
}

fn encode(tick: u64, hop: u32, robot: u32) -> [u8; SAMPLE] {
    let mut bytes = [0; SAMPLE];
    bytes[..8].copy_from_slice(&tick.to_le_bytes());
    bytes[8..12].copy_from_slice(&hop.to_le_bytes());
    bytes[12..].copy_from_slice(&robot.to_le_bytes());
    bytes
}

fn decode(bytes: &[u8]) -> Option<(u64, u32, u32)> {
    let bytes: &[u8; SAMPLE] = bytes.try_into().ok()?;
    let tick = u64::from_le_bytes(bytes[..8].try_into().ok()?);
    let hop = u32::from_le_bytes(bytes[8..12].try_into().ok()?);
    let robot = u32::from_le_bytes(bytes[12..].try_into().ok()?);
    Some((tick, hop, robot))
}

/// Which transport a floor runs on.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FloorTransport {
    /// iceoryx2.
    Ipc,
    /// zenoh, the world listening on `endpoint` (such as `tcp/127.0.0.1:7447`).
    Zenoh {
        /// The world's endpoint.
        endpoint: String,
    },
}

/// Sends samples one way.
trait Sending {
    fn send(&self, sample: [u8; SAMPLE]) -> Result<(), FloorError>;
}

/// Receives samples the other way.
trait Receiving {
    /// Waits up to `timeout` for a sample (returns at once if one waits), then hands every
    /// sample waiting to `each`.
    fn receive(&self, timeout: Duration, each: &mut dyn FnMut(u64, u32, u32)) -> Result<(), FloorError>;
}

/// One end of a floor run: where it sends, where it receives, and what keeps them open
/// (dropped last).
struct Ends {
    out: Box<dyn Sending>,
    inbound: Box<dyn Receiving>,
    _connection: Box<dyn std::any::Any>,
}

/// `who`'s ends of run `run` of `agents`: sending on `out`, receiving on `inbound` (`down`
/// or `up`).
fn open(transport: &FloorTransport, run: &str, who: Who, agents: usize) -> Result<Ends, FloorError> {
    if agents == 0 || agents > MAX_ROBOTS {
        return Err(FloorError::AgentCount {
            agents,
            max: MAX_ROBOTS,
        });
    }
    let (out, inbound) = match who {
        Who::World => ("down", "up"),
        Who::Robot(_) => ("up", "down"),
    };
    match transport {
        FloorTransport::Ipc => ipc_ends(run, who, agents, (out, inbound)),
        FloorTransport::Zenoh { endpoint } => zenoh_ends(endpoint, run, who, agents, (out, inbound)),
    }
}

/// The world, or an agent.
#[derive(Clone, Copy, Debug)]
enum Who {
    World,
    Robot(u32),
}

type IpcSubscriber = Subscriber<ipc::Service, [u8], ()>;
type PubSubFactory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u8], ()>;
type EventFactory = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

struct IpcSending {
    publisher: Publisher<ipc::Service, [u8], ()>,
    notifier: Notifier<ipc::Service>,
}

impl Sending for IpcSending {
    fn send(&self, sample: [u8; SAMPLE]) -> Result<(), FloorError> {
        let loaned = self
            .publisher
            .loan_slice_uninit(SAMPLE)
            .map_err(|error| io_error("loan", &error))?;
        loaned
            .write_from_slice(&sample)
            .send()
            .map_err(|error| io_error("send", &error))?;
        self.notifier.notify().map_err(|error| io_error("notify", &error))?;
        Ok(())
    }
}

struct IpcReceiving {
    subscriber: IpcSubscriber,
    listener: Listener<ipc::Service>,
    /// Its ports' node, dropped after them. iceoryx2 catches SIGINT and SIGTERM once it runs
    /// and only notes them: the node says whether one came.
    node: Node<ipc::Service>,
}

/// Hands every sample waiting on `subscriber` to `each`; whether any came.
fn drain_subscriber(subscriber: &IpcSubscriber, each: &mut dyn FnMut(u64, u32, u32)) -> Result<bool, FloorError> {
    let mut any = false;
    while let Some(sample) = subscriber.receive().map_err(|error| io_error("receive", &error))? {
        any = true;
        if let Some((tick, hop, robot)) = decode(sample.payload()) {
            each(tick, hop, robot);
        }
    }
    Ok(any)
}

impl IpcReceiving {
    fn drain(&self, each: &mut dyn FnMut(u64, u32, u32)) -> Result<bool, FloorError> {
        drain_subscriber(&self.subscriber, each)
    }
}

impl Receiving for IpcReceiving {
    fn receive(&self, timeout: Duration, each: &mut dyn FnMut(u64, u32, u32)) -> Result<(), FloorError> {
        if !self.drain(each)? {
            self.listener.timed_wait(|_| {}, timeout).map_err(|error| match error {
                ListenerWaitError::InterruptSignal => FloorError::Interrupted,
                other => io_error("wait", &other),
            })?;
            self.drain(each)?;
        }
        if self.node.wait(Duration::ZERO).is_err() {
            return Err(FloorError::Interrupted);
        }
        Ok(())
    }
}

/// The world's way up over several shards: each drained only once its listener was notified.
struct IpcReceivingShards {
    shards: Vec<(IpcSubscriber, Listener<ipc::Service>)>,
    node: Node<ipc::Service>,
}

impl IpcReceivingShards {
    /// Drains the shards whose listener has a notification; whether any sample came.
    fn drain_notified(&self, each: &mut dyn FnMut(u64, u32, u32)) -> Result<bool, FloorError> {
        let mut any = false;
        for (subscriber, listener) in &self.shards {
            let mut notified = false;
            listener
                .try_wait(|_| notified = true)
                .map_err(|error| io_error("wait", &error))?;
            if notified {
                any |= drain_subscriber(subscriber, each)?;
            }
        }
        Ok(any)
    }
}

impl Receiving for IpcReceivingShards {
    fn receive(&self, timeout: Duration, each: &mut dyn FnMut(u64, u32, u32)) -> Result<(), FloorError> {
        if !self.drain_notified(each)? {
            let mut fds: Vec<libc::pollfd> = self
                .shards
                .iter()
                .map(|(_, listener)| libc::pollfd {
                    // SAFETY: the descriptor stays owned by the listener, which outlives the poll.
                    fd: unsafe { listener.file_descriptor().native_handle() },
                    events: libc::POLLIN,
                    revents: 0,
                })
                .collect();
            let timeout = libc::timespec {
                tv_sec: timeout.as_secs().min(i32::MAX as u64) as libc::time_t,
                tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
            };
            // SAFETY: the array and the timespec live across the call; no signal mask.
            let ready = unsafe { libc::ppoll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, &timeout, std::ptr::null()) };
            if ready < 0 {
                let error = std::io::Error::last_os_error();
                if error.kind() != std::io::ErrorKind::Interrupted {
                    return Err(io_error("poll", &error));
                }
            }
            self.drain_notified(each)?;
        }
        if self.node.wait(Duration::ZERO).is_err() {
            return Err(FloorError::Interrupted);
        }
        Ok(())
    }
}

fn ipc_ends(run: &str, who: Who, agents: usize, (out, inbound): (&str, &str)) -> Result<Ends, FloorError> {
    crate::ipc::quiet_logs();
    crate::transport::raise_open_files_limit();
    let config = run_config().map_err(|error| FloorError::Open {
        what: "the configuration",
        message: error.to_string(),
    })?;
    let node_name = match who {
        Who::World => format!("floor-{run}/world"),
        Who::Robot(robot) => format!("floor-{run}/robot-{robot}"),
    };
    let name = NodeName::new(&node_name).map_err(open_error("a node name"))?;
    let node = NodeBuilder::new()
        .name(&name)
        .config(&config)
        .create::<ipc::Service>()
        .map_err(open_error("a node"))?;
    let everyone = agents + 2;
    let shards = agents.div_ceil(crate::ipc::SHARD_ROBOTS).max(1);
    let service = |way: &str, shard: usize| {
        if way == "up" && shards > 1 {
            format!("orca-swarm-floor/{run}/up-{shard}")
        } else {
            format!("orca-swarm-floor/{run}/{way}")
        }
    };
    let services = |way: &str, shard: usize| -> Result<_, FloorError> {
        let service_name = ServiceName::new(&service(way, shard)).map_err(open_error("a service name"))?;
        // Sized as the swarm's channels are: iceoryx2 walks every slot a port may have, so an
        // agent's ports on a way with room for every agent at both ends cost it O(N) a sample.
        let (senders, receivers) = if way == "down" {
            (2, everyone)
        } else {
            (agents.div_ceil(shards) + 2, 2)
        };
        let pubsub = node
            .service_builder(&service_name)
            .publish_subscribe::<[u8]>()
            .max_publishers(senders)
            .max_subscribers(receivers)
            .max_nodes(everyone)
            .history_size(0)
            .subscriber_max_buffer_size(4)
            .subscriber_max_borrowed_samples(2)
            .open_or_create()
            .map_err(open_error("a publish-subscribe service"))?;
        let event = node
            .service_builder(&service_name)
            .event()
            .max_notifiers(senders)
            .max_listeners(receivers)
            .max_nodes(everyone)
            .open_or_create()
            .map_err(open_error("an event service"))?;
        Ok((pubsub, event))
    };
    let shard_of = |who: Who| match who {
        Who::Robot(robot) => robot as usize % shards,
        Who::World => 0,
    };
    let (pubsub, event) = services(out, shard_of(who))?;
    let sending = IpcSending {
        publisher: pubsub
            .publisher_builder()
            .initial_max_slice_len(SAMPLE)
            .create()
            .map_err(open_error("a publisher"))?,
        notifier: event.notifier_builder().create().map_err(open_error("a notifier"))?,
    };
    let receiving = |(pubsub, event): (PubSubFactory, EventFactory)| -> Result<_, FloorError> {
        let subscriber = pubsub
            .subscriber_builder()
            .buffer_size(4)
            .create()
            .map_err(open_error("a subscriber"))?;
        let listener = event.listener_builder().create().map_err(open_error("a listener"))?;
        Ok((subscriber, listener))
    };
    let inbound: Box<dyn Receiving> = match who {
        Who::World if shards > 1 => Box::new(IpcReceivingShards {
            shards: (0..shards)
                .map(|shard| receiving(services(inbound, shard)?))
                .collect::<Result<_, _>>()?,
            node,
        }),
        _ => {
            let (subscriber, listener) = receiving(services(inbound, 0)?)?;
            Box::new(IpcReceiving {
                subscriber,
                listener,
                node,
            })
        }
    };
    Ok(Ends {
        out: Box::new(sending),
        inbound,
        _connection: Box::new(()),
    })
}

struct ZenohSending(zenoh::pubsub::Publisher<'static>);

impl Sending for ZenohSending {
    fn send(&self, sample: [u8; SAMPLE]) -> Result<(), FloorError> {
        self.0
            .put(sample.to_vec())
            .wait()
            .map_err(|error| io_error("put", &error))
    }
}

struct ZenohReceiving(zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>);

impl Receiving for ZenohReceiving {
    fn receive(&self, timeout: Duration, each: &mut dyn FnMut(u64, u32, u32)) -> Result<(), FloorError> {
        let mut next = self
            .0
            .recv_timeout(timeout)
            .map_err(|error| io_error("receive", &error))?;
        while let Some(sample) = next {
            if let Some((tick, hop, robot)) = decode(&sample.payload().to_bytes()) {
                each(tick, hop, robot);
            }
            next = self.0.try_recv().map_err(|error| io_error("receive", &error))?;
        }
        Ok(())
    }
}

fn zenoh_ends(
    endpoint: &str,
    run: &str,
    who: Who,
    agents: usize,
    (out, inbound): (&str, &str),
) -> Result<Ends, FloorError> {
    let (peer, options) = match who {
        Who::World => (
            Peer::World,
            ZenohOptions {
                listen: vec![endpoint.to_string()],
                ..ZenohOptions::default()
            },
        ),
        Who::Robot(robot) => (
            Peer::Robot(robot),
            ZenohOptions {
                connect: vec![endpoint.to_string()],
                ..ZenohOptions::default()
            },
        ),
    };
    let config =
        crate::zenoh::session_config(peer, Sizing::new(agents), &options).map_err(|error| FloorError::Open {
            what: "a session's configuration",
            message: error.to_string(),
        })?;
    let session = zenoh::open(config).wait().map_err(open_error("a session"))?;
    let prefix = format!("orca-swarm-floor/{run}");
    let publisher_key = match who {
        Who::World => format!("{prefix}/{out}"),
        Who::Robot(robot) => format!("{prefix}/{out}/{robot}"),
    };
    let subscriber_key = match who {
        Who::World => format!("{prefix}/{inbound}/*"),
        Who::Robot(_) => format!("{prefix}/{inbound}"),
    };
    let publisher = crate::zenoh::declare_publisher(&session, publisher_key).map_err(|error| FloorError::Open {
        what: "a publisher",
        message: error.to_string(),
    })?;
    let subscriber = session
        .declare_subscriber(subscriber_key)
        .with(FifoChannel::new(4 * agents + 16))
        .wait()
        .map_err(open_error("a subscriber"))?;
    Ok(Ends {
        out: Box::new(ZenohSending(publisher)),
        inbound: Box::new(ZenohReceiving(subscriber)),
        _connection: Box::new(session),
    })
}

/// How long the world waits for the answers to a sample before it sends it again (a zenoh
/// agent's subscription may not have reached the world before the first tick).
const RESEND_AFTER: Duration = Duration::from_secs(1);

/// The world's end of a floor run of `agents` agents.
pub struct FloorWorld {
    agents: usize,
    ends: Ends,
    heard: Vec<bool>,
}

impl FloorWorld {
    /// Opens run `run` for `agents` agents (before they start: nothing sent earlier is kept).
    pub fn open(transport: &FloorTransport, run: &str, agents: usize) -> Result<Self, FloorError> {
        Ok(Self {
            agents,
            ends: open(transport, run, Who::World, agents)?,
            heard: vec![false; agents],
        })
    }

    /// Waits until every agent said hello.
    pub fn join(&mut self, patience: Duration) -> Result<(), FloorError> {
        self.await_all(0, HELLO, patience)
    }

    /// One tick: both hops down and back up.
    pub fn tick(&mut self, tick: u64, patience: Duration) -> Result<(), FloorError> {
        for hop in [1, 2] {
            self.ends.out.send(encode(tick, hop, 0))?;
            self.await_all(tick, hop, patience)?;
        }
        Ok(())
    }

    /// Tells every agent the run is over.
    pub fn stop(&mut self) -> Result<(), FloorError> {
        self.ends.out.send(encode(0, STOP, 0))
    }

    fn await_all(&mut self, tick: u64, hop: u32, patience: Duration) -> Result<(), FloorError> {
        self.heard.fill(false);
        let mut missing = self.agents;
        let began = Instant::now();
        let deadline = began + patience;
        let mut sent = began;
        let heard = &mut self.heard;
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Err(FloorError::Timeout {
                    waiting: format!("answer of {missing} agents to hop {hop} of tick {tick}"),
                    patience,
                });
            }
            if hop != HELLO && now.duration_since(sent) >= RESEND_AFTER {
                self.ends.out.send(encode(tick, hop, 0))?;
                sent = now;
            }
            self.ends
                .inbound
                .receive(RESEND_AFTER.min(deadline - now), &mut |of, their_hop, robot| {
                    let hello = hop == HELLO && their_hop == HELLO;
                    if (hello || (of == tick && their_hop == hop))
                        && let Some(slot) = heard.get_mut(robot as usize)
                        && !*slot
                    {
                        *slot = true;
                        missing -= 1;
                    }
                })?;
            if missing == 0 {
                return Ok(());
            }
        }
    }
}

/// Robot `robot`'s agent of floor run `run` of `agents`: answers every sample of the world
/// until its Stop; returns how many it answered. Gives up when the world says nothing for
/// `patience`, before the first tick as after.
pub fn agent(
    transport: &FloorTransport,
    run: &str,
    agents: usize,
    robot: u32,
    patience: Duration,
) -> Result<u64, FloorError> {
    if robot as usize >= agents {
        return Err(FloorError::UnknownRobot { robot, agents });
    }
    let ends = open(transport, run, Who::Robot(robot), agents)?;
    let mut answered = 0;
    let mut started = false;
    let mut last_heard = Instant::now();
    let mut last_hello = None::<Instant>;
    loop {
        if !started && last_hello.is_none_or(|at| at.elapsed() >= HELLO_EVERY) {
            ends.out.send(encode(0, HELLO, robot))?;
            last_hello = Some(Instant::now());
        }
        let mut stop = false;
        let mut samples = Vec::new();
        ends.inbound
            .receive(if started { patience } else { HELLO_EVERY }, &mut |tick, hop, _| {
                if hop == STOP {
                    stop = true;
                } else {
                    samples.push((tick, hop));
                }
            })?;
        if stop {
            return Ok(answered);
        }
        if samples.is_empty() {
            // Before the first tick too: a world that never came, or died, ends its agents.
            if last_heard.elapsed() >= patience {
                return Err(FloorError::Timeout {
                    waiting: "sample from the world".into(),
                    patience,
                });
            }
            continue;
        }
        started = true;
        last_heard = Instant::now();
        for (tick, hop) in samples {
            ends.out.send(encode(tick, hop, robot))?;
            answered += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sample_reads_back_and_a_short_one_does_not() {
        let bytes = encode(7, 2, 999);
        assert_eq!(decode(&bytes), Some((7, 2, 999)));
        assert_eq!(decode(&bytes[..15]), None);
    }

    fn agents_in_threads_answer_every_hop_and_stop(transport: FloorTransport, name: &str, count: usize) {
        let run = format!("floor-test-{name}-{}", std::process::id());
        let mut world = FloorWorld::open(&transport, &run, count).unwrap();
        let patience = Duration::from_secs(10);
        let agents: Vec<_> = (0..count as u32)
            .map(|robot| {
                let (run, transport) = (run.clone(), transport.clone());
                std::thread::spawn(move || agent(&transport, &run, count, robot, patience))
            })
            .collect();
        world.join(patience).unwrap();
        for tick in 1..=5 {
            world.tick(tick, patience).unwrap();
        }
        world.stop().unwrap();
        for agent in agents {
            assert_eq!(agent.join().unwrap().unwrap(), 10);
        }
    }

    #[test]
    fn an_agent_without_a_world_gives_up() {
        let run = format!("floor-test-alone-{}", std::process::id());
        let error = agent(&FloorTransport::Ipc, &run, 1, 0, Duration::from_millis(300)).unwrap_err();
        assert!(matches!(error, FloorError::Timeout { .. }), "{error}");
    }

    #[test]
    fn two_ipc_agents_answer_every_hop_and_stop() {
        agents_in_threads_answer_every_hop_and_stop(FloorTransport::Ipc, "ipc", 2);
    }

    /// 40 agents: the way up in two shards.
    #[test]
    fn ipc_agents_of_two_shards_answer_every_hop_and_stop() {
        agents_in_threads_answer_every_hop_and_stop(FloorTransport::Ipc, "ipc-shards", 40);
    }

    #[test]
    fn two_zenoh_agents_answer_every_hop_and_stop() {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|listener| listener.local_addr())
            .unwrap()
            .port();
        let endpoint = format!("tcp/127.0.0.1:{port}");
        agents_in_threads_answer_every_hop_and_stop(FloorTransport::Zenoh { endpoint }, "zenoh", 2);
    }
}
