//! One conformance suite for every backend: each case is written once against
//! `dyn Transport` and instantiated per backend by `conformance!`.

use std::process::{Child, Command};
use std::sync::atomic::{AtomicU32, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use glam::Vec2;
use proto::batch::BatchBuilder;
use proto::codec::{self, Acceptance};
use proto::message::{self as msg, Header, Message, PROTOCOL_VERSION, Peer};
use proto::{Rejections, RunId, Sizing, Subscription, Topic, Transport};

/// Generous bound on anything that should happen "soon" (2 cores, debug build, other tests).
const SOON: Duration = Duration::from_secs(10);

/// A backend under test: connects peers of one run.
pub trait Backend: Sync {
    /// The run.
    fn run(&self) -> &RunId;
    /// Connects `peer`.
    fn connect(&self, peer: Peer) -> Box<dyn Transport>;
    /// Starts `peer`, which publishes one State and then dies without saying goodbye.
    fn doomed(&self, peer: Peer) -> Doomed;
    /// Whether the backend may remake a link now and then, losing what was in flight on it
    /// (zenoh 1.10 over TLS, under two busy cores): a case that fails is run once more.
    fn links_may_be_remade(&self) -> bool {
        false
    }
}

/// A peer that will die.
pub enum Doomed {
    /// A child process (killed with SIGKILL).
    Process(Child),
    /// An endpoint in this process (dropped).
    Endpoint(Box<dyn Transport>),
}

impl Doomed {
    fn kill(self) {
        match self {
            Doomed::Process(mut child) => {
                let _ = child.kill();
                let _ = child.wait();
            }
            Doomed::Endpoint(endpoint) => drop(endpoint),
        }
    }
}

/// A run id no other test (or test process) uses.
pub fn unique_run(case: &str) -> RunId {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    RunId::new(&format!("conf-{case}-{}-{n}", std::process::id())).expect("valid run id")
}

/// Environment variable that turns this test binary into a doomed peer process.
const DOOMED_ENV: &str = "ORCA_SWARM_DOOMED_PEER";

/// Spawns this test binary as a doomed peer: `backend:run:robot`.
pub fn spawn_doomed(backend: &str, run: &RunId, robot: u32) -> Child {
    Command::new(std::env::current_exe().expect("test binary path"))
        .args(["--exact", "doomed_peer_process", "--ignored", "--nocapture"])
        .env(DOOMED_ENV, format!("{backend}:{run}:{robot}"))
        .spawn()
        .expect("spawn doomed peer")
}

/// Not a test: the body of a doomed peer process (see `spawn_doomed`).
#[test]
#[ignore]
fn doomed_peer_process() {
    let Ok(spec) = std::env::var(DOOMED_ENV) else {
        return;
    };
    let mut parts = spec.split(':');
    let (backend, run, robot) = (
        parts.next().unwrap().to_string(),
        RunId::new(parts.next().unwrap()).unwrap(),
        parts.next().unwrap().parse::<u32>().unwrap(),
    );
    let mut endpoint = backends::connect_by_name(&backend, &run, Peer::Robot(robot));
    let publisher = endpoint.advertise(Topic::State(robot)).unwrap();
    loop {
        endpoint.publish(publisher, &state_payload(&run, robot, 0)).unwrap();
        endpoint.wait(Duration::from_millis(50)).unwrap();
    }
}

fn header(run: &RunId, tick: u64, sender: Peer) -> Header {
    Header {
        version: PROTOCOL_VERSION,
        run: run.token(),
        tick,
        sender,
        incarnation: 1,
    }
}

fn state_payload(run: &RunId, robot: u32, tick: u64) -> Vec<u8> {
    codec::encode(
        header(run, tick, Peer::Robot(robot)),
        &Message::State(msg::State {
            robot,
            position: Vec2::new(robot as f32, tick as f32),
            velocity: Vec2::ZERO,
            radius: 0.5,
        }),
    )
    .unwrap()
}

/// Waits on `endpoint` and drains `subscriber` until `enough` payloads came or SOON passed.
fn collect(endpoint: &mut dyn Transport, subscriber: proto::SubscriberId, enough: usize) -> Vec<Vec<u8>> {
    let deadline = Instant::now() + SOON;
    let mut got = Vec::new();
    while got.len() < enough && Instant::now() < deadline {
        endpoint
            .drain(subscriber, &mut |payload| got.push(payload.to_vec()))
            .unwrap();
        if got.len() < enough {
            endpoint.wait(Duration::from_millis(100)).unwrap();
        }
    }
    got
}

/// What first arrives on the agent's `subscriber` (within [`SOON`]), the world waiting too
/// meanwhile, as its loop does (on ipc it hands a late Setup subscriber the retained Setup
/// from its wait).
fn first_arrival(
    world: &mut dyn Transport,
    agent: &mut dyn Transport,
    subscriber: proto::SubscriberId,
) -> Vec<Vec<u8>> {
    let deadline = Instant::now() + SOON;
    let mut got = Vec::new();
    while got.is_empty() && Instant::now() < deadline {
        world.wait(Duration::from_millis(20)).unwrap();
        agent.wait(Duration::from_millis(20)).unwrap();
        agent
            .drain(subscriber, &mut |payload| got.push(payload.to_vec()))
            .unwrap();
    }
    got
}

pub fn delivery(backend: &dyn Backend) {
    let mut world = backend.connect(Peer::World);
    let mut observer = backend.connect(Peer::Observer);
    let subscriber = observer.subscribe(Subscription::Truth).unwrap();
    let publisher = world.advertise(Topic::Truth).unwrap();
    let payloads: Vec<Vec<u8>> = (0..3u8).map(|i| vec![i; 10 + usize::from(i) * 1000]).collect();
    for payload in &payloads {
        world.publish(publisher, payload).unwrap();
    }
    assert_eq!(collect(observer.as_mut(), subscriber, 3), payloads);
}

pub fn order_per_sender(backend: &dyn Backend) {
    const ROBOTS: u32 = 4;
    const EACH: u64 = 10;
    let mut world = backend.connect(Peer::World);
    let subscriber = world.subscribe(Subscription::States).unwrap();
    let mut robots: Vec<_> = (0..ROBOTS).map(|id| backend.connect(Peer::Robot(id))).collect();
    let publishers: Vec<_> = robots
        .iter_mut()
        .enumerate()
        .map(|(id, robot)| robot.advertise(Topic::State(id as u32)).unwrap())
        .collect();
    // Interleaved: tick by tick, every robot once.
    for tick in 0..EACH {
        for (id, robot) in robots.iter_mut().enumerate() {
            robot
                .publish(publishers[id], &state_payload(backend.run(), id as u32, tick))
                .unwrap();
        }
    }
    let accept = Acceptance::new(backend.run());
    let got = collect(world.as_mut(), subscriber, (ROBOTS as u64 * EACH) as usize);
    let mut next = vec![0u64; ROBOTS as usize];
    for payload in &got {
        let envelope = codec::decode(payload, &accept).unwrap();
        let Message::State(state) = envelope.message else {
            panic!("not a State")
        };
        assert_eq!(
            envelope.header.tick, next[state.robot as usize],
            "robot {} out of order",
            state.robot
        );
        next[state.robot as usize] += 1;
    }
    assert_eq!(next, vec![EACH; ROBOTS as usize]);
}

pub fn fan_out(backend: &dyn Backend) {
    const AGENTS: u32 = 8;
    let mut world = backend.connect(Peer::World);
    let mut agents: Vec<_> = (0..AGENTS).map(|id| backend.connect(Peer::Robot(id))).collect();
    let subscribers: Vec<_> = agents
        .iter_mut()
        .map(|agent| agent.subscribe(Subscription::Frame).unwrap())
        .collect();
    let publisher = world.advertise(Topic::Frame).unwrap();
    let frame = vec![7u8; 4096];
    world.publish(publisher, &frame).unwrap();
    for (agent, subscriber) in agents.iter_mut().zip(subscribers) {
        assert_eq!(collect(agent.as_mut(), subscriber, 1), vec![frame.clone()]);
    }
}

/// A world publishing Sense batches and `robots` agents, each subscribed to its own Sense.
#[allow(clippy::type_complexity)]
fn sensed_swarm(
    backend: &dyn Backend,
    robots: u32,
) -> (
    Box<dyn Transport>,
    proto::PublisherId,
    Vec<Box<dyn Transport>>,
    Vec<proto::SubscriberId>,
) {
    let mut world = backend.connect(Peer::World);
    let mut agents: Vec<_> = (0..robots).map(|id| backend.connect(Peer::Robot(id))).collect();
    let subscribers = agents
        .iter_mut()
        .enumerate()
        .map(|(id, agent)| agent.subscribe(Subscription::Sense(id as u32)).unwrap())
        .collect();
    let publisher = world.advertise(Topic::Senses).unwrap();
    (world, publisher, agents, subscribers)
}

pub fn each_robot_gets_its_record_of_a_batch(backend: &dyn Backend) {
    const AGENTS: u32 = 4;
    let (mut world, publisher, mut agents, subscribers) = sensed_swarm(backend, AGENTS);
    // Robot 2 gets nothing this tick; the others their own, of different lengths.
    let record = |robot: u32, tick: u8| vec![tick; 8 + robot as usize * 100];
    for tick in 1..=2u8 {
        let mut batch = BatchBuilder::new(AGENTS as usize);
        for robot in [0, 1, 3] {
            assert!(batch.push(robot, &record(robot, tick)));
        }
        world.publish(publisher, &batch.to_bytes()).unwrap();
    }
    // A marker every robot gets, so that robot 2 knows nothing else is coming.
    let mut last = BatchBuilder::new(AGENTS as usize);
    for robot in 0..AGENTS {
        assert!(last.push(robot, b"last"));
    }
    world.publish(publisher, &last.to_bytes()).unwrap();
    for (robot, (agent, subscriber)) in agents.iter_mut().zip(subscribers).enumerate() {
        let robot = robot as u32;
        let expected = match robot {
            2 => vec![b"last".to_vec()],
            _ => vec![record(robot, 1), record(robot, 2), b"last".to_vec()],
        };
        assert_eq!(
            collect(agent.as_mut(), subscriber, expected.len()),
            expected,
            "robot {robot}"
        );
    }
    // Bytes that are no batch are refused before they go anywhere.
    assert!(matches!(
        world.publish(publisher, &[1, 0]),
        Err(proto::transport::SendError::Batch(_))
    ));
}

/// Scans make a Sense batch many times larger than one of poses: each robot's record of the
/// largest LIDAR (a range of 4 bytes a beam) reaches it whole, after a batch of small ones.
pub fn batches_of_the_largest_scans_arrive_whole(backend: &dyn Backend) {
    const AGENTS: u32 = 4;
    let (mut world, publisher, mut agents, subscribers) = sensed_swarm(backend, AGENTS);
    let small = |robot: u32| vec![robot as u8; 40];
    let scan = |robot: u32| -> Vec<u8> {
        (0..4 * world::scenario::MAX_BEAMS as usize + 64)
            .map(|byte| (byte as u32 * 7 + robot) as u8)
            .collect()
    };
    for record in [&small as &dyn Fn(u32) -> Vec<u8>, &scan] {
        let mut batch = BatchBuilder::new(AGENTS as usize);
        for robot in 0..AGENTS {
            assert!(batch.push(robot, &record(robot)));
        }
        world.publish(publisher, &batch.to_bytes()).unwrap();
    }
    for (robot, (agent, subscriber)) in agents.iter_mut().zip(subscribers).enumerate() {
        let robot = robot as u32;
        assert_eq!(
            collect(agent.as_mut(), subscriber, 2),
            vec![small(robot), scan(robot)],
            "robot {robot}"
        );
    }
}

pub fn a_bad_record_of_a_batch_reaches_its_robot_empty(backend: &dyn Backend) {
    const AGENTS: u32 = 4;
    let (mut world, publisher, mut agents, subscribers) = sensed_swarm(backend, AGENTS);
    let mut batch = BatchBuilder::new(AGENTS as usize);
    for robot in 0..AGENTS {
        assert!(batch.push(robot, &[b'0' + robot as u8; 4]));
    }
    let mut bytes = batch.to_bytes();
    // Robot 1's end offset (the table follows the count) points past the records: robots 1
    // and 2, whose records it bounds, cannot be read; 0 and 3 can.
    bytes[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
    world.publish(publisher, &bytes).unwrap();
    for (robot, (agent, subscriber)) in agents.iter_mut().zip(subscribers).enumerate() {
        let expected = match robot {
            1 | 2 => Vec::new(),
            _ => vec![b'0' + robot as u8; 4],
        };
        assert_eq!(collect(agent.as_mut(), subscriber, 1), vec![expected], "robot {robot}");
    }
}

pub fn kinds_from_one_sender_stay_apart(backend: &dyn Backend) {
    // One sender publishing three kinds, one receiver subscribed to each: each subscription
    // gets its own kind, in order, whichever is drained first.
    let mut world = backend.connect(Peer::World);
    let mut robot = backend.connect(Peer::Robot(1));
    let states = world.subscribe(Subscription::States).unwrap();
    let commands = world.subscribe(Subscription::Commands).unwrap();
    let readys = world.subscribe(Subscription::Readys).unwrap();
    let sense = robot.subscribe(Subscription::Sense(1)).unwrap();
    let frames = robot.subscribe(Subscription::Frame).unwrap();
    let state_publisher = robot.advertise(Topic::State(1)).unwrap();
    let command_publisher = robot.advertise(Topic::Command(1)).unwrap();
    let ready_publisher = robot.advertise(Topic::Ready(1)).unwrap();
    let sense_publisher = world.advertise(Topic::Senses).unwrap();
    let frame_publisher = world.advertise(Topic::Frame).unwrap();
    // Three ticks: within the shortest queue of any backend (ipc's downlink holds four).
    const TICKS: u8 = 3;
    for tick in 0..TICKS {
        robot.publish(state_publisher, &[b's', tick]).unwrap();
        robot.publish(command_publisher, &[b'c', tick]).unwrap();
        robot.publish(ready_publisher, &[b'r', tick]).unwrap();
        let mut batch = BatchBuilder::new(2);
        assert!(batch.push(1, &[b'n', tick]));
        world.publish(sense_publisher, &batch.to_bytes()).unwrap();
        world.publish(frame_publisher, &[b'f', tick]).unwrap();
    }
    let expect = |letter: u8| (0..TICKS).map(|tick| vec![letter, tick]).collect::<Vec<_>>();
    // Readys and Commands first, though States were sent first.
    assert_eq!(collect(world.as_mut(), readys, TICKS.into()), expect(b'r'));
    assert_eq!(collect(world.as_mut(), commands, TICKS.into()), expect(b'c'));
    assert_eq!(collect(world.as_mut(), states, TICKS.into()), expect(b's'));
    assert_eq!(collect(robot.as_mut(), frames, TICKS.into()), expect(b'f'));
    assert_eq!(collect(robot.as_mut(), sense, TICKS.into()), expect(b'n'));
}

pub fn late_joiner_gets_setup(backend: &dyn Backend) {
    let mut world = backend.connect(Peer::World);
    let publisher = world.advertise(Topic::Setup).unwrap();
    let setup = b"the run's setup".to_vec();
    world.publish(publisher, &setup).unwrap();
    world.wait(Duration::from_millis(10)).unwrap();
    // Joins after the Setup was published; the world keeps waiting (as its loop does).
    let mut agent = backend.connect(Peer::Robot(0));
    let subscriber = agent.subscribe(Subscription::Setup).unwrap();
    assert_eq!(first_arrival(world.as_mut(), agent.as_mut(), subscriber), vec![setup]);
}

pub fn early_subscriber_gets_setup(backend: &dyn Backend) {
    // An agent may start before the world: it subscribes first, and the world's one Setup
    // must still reach it.
    let mut agent = backend.connect(Peer::Robot(0));
    let subscriber = agent.subscribe(Subscription::Setup).unwrap();
    let mut world = backend.connect(Peer::World);
    let publisher = world.advertise(Topic::Setup).unwrap();
    let setup = b"the run's setup".to_vec();
    world.publish(publisher, &setup).unwrap();
    assert_eq!(first_arrival(world.as_mut(), agent.as_mut(), subscriber), vec![setup]);
}

pub fn a_closed_subscription_gets_nothing_more(backend: &dyn Backend) {
    let mut world = backend.connect(Peer::World);
    let setup_publisher = world.advertise(Topic::Setup).unwrap();
    let control_publisher = world.advertise(Topic::Control).unwrap();
    let mut agent = backend.connect(Peer::Robot(0));
    let setup = agent.subscribe(Subscription::Setup).unwrap();
    let control = agent.subscribe(Subscription::Control).unwrap();
    world.publish(setup_publisher, b"first setup").unwrap();
    assert_eq!(collect(agent.as_mut(), setup, 1), vec![b"first setup".to_vec()]);
    agent.unsubscribe(setup).unwrap();
    world.publish(setup_publisher, b"second setup").unwrap();
    world.publish(control_publisher, b"control").unwrap();
    // The other subscription goes on; the closed one is unknown now.
    assert_eq!(collect(agent.as_mut(), control, 1), vec![b"control".to_vec()]);
    assert!(matches!(
        agent.drain(setup, &mut |_| {}),
        Err(proto::transport::ReceiveError::UnknownSubscriber(_))
    ));
    assert!(matches!(
        agent.unsubscribe(setup),
        Err(proto::transport::ReceiveError::UnknownSubscriber(_))
    ));
    // Subscribing again is a late joiner: the retained Setup comes (the world keeps waiting,
    // as its loop does).
    let again = agent.subscribe(Subscription::Setup).unwrap();
    assert_eq!(
        first_arrival(world.as_mut(), agent.as_mut(), again),
        vec![b"second setup".to_vec()]
    );
}

pub fn waiting_receiver_wakes_soon(backend: &dyn Backend) {
    let mut observer = backend.connect(Peer::Observer);
    let subscriber = observer.subscribe(Subscription::Truth).unwrap();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    thread::scope(|scope| {
        scope.spawn(|| {
            let mut world = backend.connect(Peer::World);
            let publisher = world.advertise(Topic::Truth).unwrap();
            ready_tx.send(()).unwrap();
            thread::sleep(Duration::from_millis(200));
            world.publish(publisher, b"wake up").unwrap();
            // Stay connected until the receiver has it.
            world.wait(Duration::from_millis(500)).unwrap();
        });
        ready_rx.recv().unwrap();
        let start = Instant::now();
        let mut got = 0;
        while got == 0 && start.elapsed() < SOON {
            // One long wait: it must return on the publish, not at its timeout.
            observer.wait(SOON).unwrap();
            got += observer.drain(subscriber, &mut |_| {}).unwrap();
        }
        let waited = start.elapsed();
        assert_eq!(got, 1);
        assert!(waited < Duration::from_secs(3), "woke after {waited:?}");
    });
}

pub fn hostile_payloads_are_rejected_and_counted(backend: &dyn Backend) {
    let run = backend.run();
    let mut world = backend.connect(Peer::World);
    let subscriber = world.subscribe(Subscription::Commands).unwrap();
    let mut robot = backend.connect(Peer::Robot(2));
    let publisher = robot.advertise(Topic::Command(2)).unwrap();
    let command =
        |_claimed: Peer, robot: u32, velocity: Vec2| Message::Command(msg::Command::velocity(robot, velocity));
    let valid = codec::encode(header(run, 1, Peer::Robot(2)), &command(Peer::Robot(2), 2, Vec2::X)).unwrap();
    let other_run = RunId::new("someone-else").unwrap();
    let hostile: Vec<Vec<u8>> = vec![
        vec![0xff; 40],                            // garbage
        valid[..valid.len() - 3].to_vec(),         // truncated
        vec![0u8; codec::DEFAULT_MAX_PAYLOAD + 1], // oversized
        codec::encode(
            Header {
                version: PROTOCOL_VERSION + 1,
                ..header(run, 1, Peer::Robot(2))
            },
            &command(Peer::Robot(2), 2, Vec2::X),
        )
        .unwrap(),
        codec::encode(
            header(&other_run, 1, Peer::Robot(2)),
            &command(Peer::Robot(2), 2, Vec2::X),
        )
        .unwrap(),
        codec::encode(
            header(run, 1, Peer::Robot(2)),
            &command(Peer::Robot(2), 2, Vec2::new(f32::NAN, 0.0)),
        )
        .unwrap(),
        codec::encode(header(run, 1, Peer::Robot(2)), &command(Peer::Robot(2), 3, Vec2::X)).unwrap(), // speaks for robot 3
        codec::encode(header(run, 1, Peer::Robot(2)), &command(Peer::Robot(2), 9, Vec2::X)).unwrap(), // outside the roster
    ];
    let mut refused_at_send = 0;
    for payload in &hostile {
        if robot.publish(publisher, payload).is_err() {
            refused_at_send += 1;
        }
    }
    robot.publish(publisher, &valid).unwrap();
    let accept = Acceptance {
        robots: Some(4),
        movers: Some(0),
        ..Acceptance::new(run)
    };
    let got = collect(world.as_mut(), subscriber, hostile.len() + 1 - refused_at_send);
    let mut rejections = Rejections::default();
    let mut accepted = Vec::new();
    for payload in &got {
        match codec::decode_kind(payload, &accept, proto::MessageKind::Command) {
            Ok(envelope) => accepted.push(envelope),
            Err(error) => rejections.count("command", &error),
        }
    }
    assert_eq!(accepted.len(), 1, "only the valid command is accepted");
    assert_eq!(rejections.total() as usize + refused_at_send, hostile.len());
    // Oversized is the only one a backend may refuse before sending.
    assert!(refused_at_send <= 1);
}

pub fn dead_sender_is_detected(backend: &dyn Backend) {
    let mut world = backend.connect(Peer::World);
    let subscriber = world.subscribe(Subscription::States).unwrap();
    let doomed = backend.doomed(Peer::Robot(5));
    // It is alive: its State arrives.
    assert!(
        !collect(world.as_mut(), subscriber, 1).is_empty(),
        "no State from the doomed peer"
    );
    world.departed().unwrap();
    doomed.kill();
    let deadline = Instant::now() + SOON;
    let mut gone = Vec::new();
    while !gone.contains(&Peer::Robot(5)) && Instant::now() < deadline {
        world.wait(Duration::from_millis(100)).unwrap();
        world.drain(subscriber, &mut |_| {}).unwrap();
        gone.extend(world.departed().unwrap());
    }
    assert!(
        gone.contains(&Peer::Robot(5)),
        "the dead robot was not reported: {gone:?}"
    );
}

pub fn clean_exit_is_detected(backend: &dyn Backend) {
    let mut world = backend.connect(Peer::World);
    let observer = backend.connect(Peer::Observer);
    world.departed().unwrap();
    drop(observer);
    let deadline = Instant::now() + SOON;
    let mut gone = Vec::new();
    while !gone.contains(&Peer::Observer) && Instant::now() < deadline {
        world.wait(Duration::from_millis(100)).unwrap();
        gone.extend(world.departed().unwrap());
    }
    assert!(
        gone.contains(&Peer::Observer),
        "the departed observer was not reported: {gone:?}"
    );
}

macro_rules! conformance {
    ($backend:ident) => {
        mod $backend {
            use super::*;

            fn backend(case: &str) -> impl Backend {
                backends::$backend(unique_run(case))
            }

            /// Runs `case` on a new backend, and once more on another if it failed where
            /// links may be remade.
            fn check(case: &str, test: fn(&dyn Backend)) {
                let first = backend(case);
                if !first.links_may_be_remade() {
                    return test(&first);
                }
                let failed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| test(&first))).is_err();
                drop(first);
                if failed {
                    eprintln!("{case}: failed once where links may be remade; once more");
                    test(&backend(&format!("{case}-again")));
                }
            }

            #[test]
            fn delivery() {
                check("delivery", super::delivery);
            }
            #[test]
            fn order_per_sender() {
                check("order", super::order_per_sender);
            }
            #[test]
            fn fan_out() {
                check("fanout", super::fan_out);
            }
            #[test]
            fn each_robot_gets_its_record_of_a_batch() {
                check("batch", super::each_robot_gets_its_record_of_a_batch);
            }
            #[test]
            fn batches_of_the_largest_scans_arrive_whole() {
                check("scans", super::batches_of_the_largest_scans_arrive_whole);
            }
            #[test]
            fn a_bad_record_of_a_batch_reaches_its_robot_empty() {
                check(
                    "badrecord",
                    super::a_bad_record_of_a_batch_reaches_its_robot_empty,
                );
            }
            #[test]
            fn kinds_from_one_sender_stay_apart() {
                check("apart", super::kinds_from_one_sender_stay_apart);
            }
            #[test]
            fn late_joiner_gets_setup() {
                check("late", super::late_joiner_gets_setup);
            }
            #[test]
            fn early_subscriber_gets_setup() {
                check("early", super::early_subscriber_gets_setup);
            }
            #[test]
            fn a_closed_subscription_gets_nothing_more() {
                check("closed", super::a_closed_subscription_gets_nothing_more);
            }
            #[test]
            fn waiting_receiver_wakes_soon() {
                check("wake", super::waiting_receiver_wakes_soon);
            }
            #[test]
            fn hostile_payloads_are_rejected_and_counted() {
                check("hostile", super::hostile_payloads_are_rejected_and_counted);
            }
            #[test]
            fn dead_sender_is_detected() {
                check("dead", super::dead_sender_is_detected);
            }
            #[test]
            fn clean_exit_is_detected() {
                check("exit", super::clean_exit_is_detected);
            }
        }
    };
}

mod backends {
    use super::*;

    /// Connects by backend name, for doomed peer processes.
    pub fn connect_by_name(name: &str, run: &RunId, peer: Peer) -> Box<dyn Transport> {
        match name {
            "ipc" => Box::new(proto::ipc::connect(run, peer, Sizing::new(16)).unwrap()),
            "zenoh" | "zenoh_secure" => {
                let others = std::env::var(ZENOH_PEERS_ENV).expect("where the zenoh peers listen");
                let others: Vec<String> = others.split(',').filter(|e| !e.is_empty()).map(String::from).collect();
                let keys = std::env::var_os(ZENOH_KEYS_ENV).map(std::path::PathBuf::from);
                Box::new(zenoh_connect(run, peer, &others, keys.as_deref()).0)
            }
            other => panic!("no process backend {other}"),
        }
    }

    pub struct Inproc {
        run: RunId,
        network: proto::inproc::Network,
    }

    pub fn inproc(run: RunId) -> Inproc {
        Inproc {
            run,
            network: proto::inproc::Network::new(Sizing::new(16)),
        }
    }

    impl Backend for Inproc {
        fn run(&self) -> &RunId {
            &self.run
        }
        fn connect(&self, peer: Peer) -> Box<dyn Transport> {
            Box::new(self.network.connect(peer))
        }
        fn doomed(&self, peer: Peer) -> Doomed {
            let Peer::Robot(robot) = peer else {
                panic!("doomed peers are robots")
            };
            let mut endpoint = self.connect(peer);
            let publisher = endpoint.advertise(Topic::State(robot)).unwrap();
            endpoint
                .publish(publisher, &state_payload(&self.run, robot, 0))
                .unwrap();
            Doomed::Endpoint(endpoint)
        }
    }

    pub struct Ipc {
        run: RunId,
    }

    pub fn ipc(run: RunId) -> Ipc {
        Ipc { run }
    }

    impl Backend for Ipc {
        fn run(&self) -> &RunId {
            &self.run
        }
        fn connect(&self, peer: Peer) -> Box<dyn Transport> {
            Box::new(proto::ipc::connect(&self.run, peer, Sizing::new(16)).unwrap())
        }
        fn doomed(&self, peer: Peer) -> Doomed {
            let Peer::Robot(robot) = peer else {
                panic!("doomed peers are robots")
            };
            Doomed::Process(spawn_doomed("ipc", &self.run, robot))
        }
    }

    /// zenoh, over loopback TCP with scouting off. Every peer listens on a loopback port the
    /// test chose and connects to every peer connected before it, so that peers may come in
    /// any order (a test connects the observer before the world): zenoh peers do not route
    /// for each other, gossip is off at this sizing (relay), and opening a session waits for
    /// the peers it connects to and their declarations.
    pub struct Zenoh {
        run: RunId,
        /// Where the peers connected so far listen (`tcp/127.0.0.1:<port>`).
        listening: std::sync::Mutex<Vec<String>>,
        /// A secured run's keys (`proto::secure::init`), removed with the backend.
        keys: Option<std::path::PathBuf>,
    }

    impl Drop for Zenoh {
        fn drop(&mut self) {
            if let Some(keys) = &self.keys {
                let _ = std::fs::remove_dir_all(keys);
            }
        }
    }

    /// Where a doomed zenoh peer process finds the others: endpoints separated by `,`.
    const ZENOH_PEERS_ENV: &str = "ORCA_SWARM_ZENOH_PEERS";

    /// Where a doomed secured zenoh peer finds its run's keys.
    const ZENOH_KEYS_ENV: &str = "ORCA_SWARM_ZENOH_KEYS";

    pub fn zenoh(run: RunId) -> Zenoh {
        Zenoh {
            run,
            listening: std::sync::Mutex::new(Vec::new()),
            keys: None,
        }
    }

    /// zenoh as a secured run: mutual TLS and the run's access-control list, over loopback.
    pub fn zenoh_secure(run: RunId) -> Zenoh {
        let keys = std::env::temp_dir().join(format!("orca-swarm-conformance-keys-{run}"));
        let _ = std::fs::remove_dir_all(&keys);
        proto::secure::init(&keys, 16, &[], 1).expect("the run's keys");
        Zenoh {
            run,
            listening: std::sync::Mutex::new(Vec::new()),
            keys: Some(keys),
        }
    }

    /// Connects `peer` to `others`, listening on a free loopback port (secured with `keys`,
    /// if given); returns the endpoint and where it listens.
    fn zenoh_connect(
        run: &RunId,
        peer: Peer,
        others: &[String],
        keys: Option<&std::path::Path>,
    ) -> (proto::zenoh::Endpoint, String) {
        // A free port: bound, noted and released; another try if someone takes it meanwhile.
        let mut last_error = None;
        for _ in 0..5 {
            let port = std::net::TcpListener::bind("127.0.0.1:0")
                .and_then(|listener| listener.local_addr())
                .expect("a free loopback port")
                .port();
            let protocol = if keys.is_some() { "tls" } else { "tcp" };
            let listen = format!("{protocol}/127.0.0.1:{port}");
            let options = proto::zenoh::ZenohOptions {
                listen: vec![listen.clone()],
                connect: others.to_vec(),
                multicast_scouting: false,
                secure: keys.map(std::path::Path::to_path_buf),
            };
            match proto::zenoh::connect(run, peer, Sizing::new(16), &options) {
                Ok(endpoint) => return (endpoint, listen),
                Err(error) => last_error = Some(error),
            }
        }
        panic!("cannot connect {peer} with zenoh: {last_error:?}");
    }

    impl Backend for Zenoh {
        fn run(&self) -> &RunId {
            &self.run
        }
        fn links_may_be_remade(&self) -> bool {
            self.keys.is_some()
        }
        fn connect(&self, peer: Peer) -> Box<dyn Transport> {
            // Held while connecting, so that peers connecting at once still see each other.
            let mut listening = self.listening.lock().unwrap();
            let (endpoint, listen) = zenoh_connect(&self.run, peer, &listening, self.keys.as_deref());
            listening.push(listen);
            Box::new(endpoint)
        }
        fn doomed(&self, peer: Peer) -> Doomed {
            let Peer::Robot(robot) = peer else {
                panic!("doomed peers are robots")
            };
            // As `spawn_doomed`, plus where the others listen.
            let mut command = Command::new(std::env::current_exe().expect("test binary path"));
            command
                .args(["--exact", "doomed_peer_process", "--ignored", "--nocapture"])
                .env(DOOMED_ENV, format!("zenoh:{}:{robot}", self.run))
                .env(ZENOH_PEERS_ENV, self.listening.lock().unwrap().join(","));
            if let Some(keys) = &self.keys {
                command.env(ZENOH_KEYS_ENV, keys);
            }
            let child = command.spawn().expect("spawn doomed peer");
            Doomed::Process(child)
        }
    }
}

conformance!(inproc);
conformance!(ipc);
conformance!(zenoh);
conformance!(zenoh_secure);
