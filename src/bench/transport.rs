//! `swarm bench transport`: one-way latency and message rate of each backend, between two
//! endpoints of one run in two threads of this process (each its own iceoryx2 node or zenoh
//! session), every wake-up through the backend's wait.
//!
//! Latency: the world publishes a Frame (what every agent reads each tick), the robot answers
//! with a State as soon as it wakes; one-way latency is half of that round trip. Rate: the
//! world sends windows of 8 payloads (as many as ipc's downlink queue holds) and waits for the
//! robot's one State per 8 received, so every message counted arrived.

use std::time::{Duration, Instant};

use proto::message::Peer;
use proto::transport::{OpenError, ReceiveError, SendError, WaitError};
use proto::{RunId, Sizing, Subscription, Topic, Transport};

use crate::link::LinkError;
use crate::options::{LinkArgs, TransportKind};

/// Why a transport could not be measured.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// An endpoint would not connect.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The run id made for the measurement is not one.
    #[error(transparent)]
    RunId(#[from] proto::codec::RunIdError),
    /// No free local port for zenoh.
    #[error("no free local port: {0}")]
    NoPort(std::io::Error),
    /// A publisher or subscription would not open.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// A payload would not go out.
    #[error(transparent)]
    Send(#[from] SendError),
    /// Reading failed.
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    /// Waiting failed, or was interrupted.
    #[error(transparent)]
    Wait(#[from] WaitError),
    /// The other end did not answer.
    #[error("no answer within {0:?}")]
    NoAnswer(Duration),
    /// The echoing thread panicked.
    #[error("the echo thread panicked")]
    EchoPanicked,
}

/// One backend's figures.
#[derive(Clone, Debug)]
pub struct TransportFigures {
    /// Which backend.
    pub backend: &'static str,
    /// Payload size (bytes).
    pub payload: usize,
    /// Median one-way latency (µs).
    pub p50_us: f64,
    /// 99th percentile one-way latency (µs).
    pub p99_us: f64,
    /// Messages per second, one way, in windows of 8.
    pub messages_per_second: f64,
}

/// Messages sent per acknowledgement when measuring the rate.
const WINDOW: usize = 8;

/// How long to wait for anything before giving up.
const PATIENCE: Duration = Duration::from_secs(10);

fn connect(kind: TransportKind, run: &RunId, peer: Peer, world_port: u16) -> Result<Box<dyn Transport>, BenchError> {
    let sizing = Sizing::new(1);
    let mut link = LinkArgs::local(run.as_str(), kind);
    if kind == TransportKind::Zenoh {
        let endpoint = format!("tcp/127.0.0.1:{world_port}");
        if peer == Peer::World {
            link.listen.push(endpoint);
        } else {
            link.connect.push(endpoint);
        }
    }
    Ok(crate::link::connect_transport(&link, run, peer, sizing)?)
}

/// Receives at least one payload on `subscriber`, waiting as needed.
fn await_one(endpoint: &mut dyn Transport, subscriber: proto::SubscriberId) -> Result<usize, BenchError> {
    let deadline = Instant::now() + PATIENCE;
    loop {
        let got = endpoint.drain(subscriber, &mut |_| {})?;
        if got > 0 {
            return Ok(got);
        }
        if Instant::now() >= deadline {
            return Err(BenchError::NoAnswer(PATIENCE));
        }
        endpoint.wait(Duration::from_millis(100))?;
    }
}

/// Measures `kind` with `round_trips` samples of `payload` bytes.
pub fn measure(kind: TransportKind, payload: usize, round_trips: usize) -> Result<TransportFigures, BenchError> {
    let run = crate::launch::fresh_run_id();
    let run = RunId::new(&format!("{}-{}", run.as_str(), kind.name()))?;
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|listener| listener.local_addr())
        .map_err(BenchError::NoPort)?
        .port();
    let (ready_sender, ready_receiver) = std::sync::mpsc::channel::<()>();
    // The world first: with zenoh it listens, and the robot connects to it.
    let mut world = connect(kind, &run, Peer::World, port)?;
    let answers = world.subscribe(Subscription::States)?;
    let frames = world.advertise(Topic::Frame)?;
    std::thread::scope(|scope| {
        let robot_run = run.clone();
        let echo = scope.spawn(move || -> Result<(), BenchError> {
            let mut robot = connect(kind, &robot_run, Peer::Robot(0), port)?;
            let frames = robot.subscribe(Subscription::Frame)?;
            let answers = robot.advertise(Topic::State(0))?;
            let _ = ready_sender.send(());
            let answer = [0u8; 16];
            // A frame's first byte says when to answer: 1 at once (latency), 2 after every
            // WINDOW frames (rate, so the sender never overruns the queue); a 1-byte frame
            // says stop.
            let mut unanswered = 0;
            loop {
                let mut stop = false;
                let mut due = 0;
                let deadline = Instant::now() + PATIENCE;
                let got = loop {
                    let got = robot.drain(frames, &mut |frame| {
                        stop |= frame.len() == 1;
                        match frame.first() {
                            Some(1) => due += 1,
                            Some(2) => {
                                unanswered += 1;
                                if unanswered == WINDOW {
                                    unanswered = 0;
                                    due += 1;
                                }
                            }
                            _ => {}
                        }
                    })?;
                    if got > 0 || Instant::now() >= deadline {
                        break got;
                    }
                    robot.wait(Duration::from_millis(100))?;
                };
                if stop || got == 0 {
                    return Ok(());
                }
                for _ in 0..due {
                    robot.publish(answers, &answer)?;
                }
            }
        });
        let measured = (|| -> Result<TransportFigures, BenchError> {
            ready_receiver
                .recv_timeout(PATIENCE)
                .map_err(|_| BenchError::NoAnswer(PATIENCE))?;
            let mut message = vec![1u8; payload.max(2)];
            // Warm up: connections, routes, caches.
            for _ in 0..50 {
                world.publish(frames, &message)?;
                await_one(world.as_mut(), answers)?;
            }
            let mut one_way = Vec::with_capacity(round_trips);
            for _ in 0..round_trips {
                let start = Instant::now();
                world.publish(frames, &message)?;
                await_one(world.as_mut(), answers)?;
                one_way.push(start.elapsed().as_secs_f64() * 1e6 / 2.0);
            }
            message[0] = 2;
            let windows = (round_trips / WINDOW).max(10);
            let start = Instant::now();
            for _ in 0..windows {
                for _ in 0..WINDOW {
                    world.publish(frames, &message)?;
                }
                await_one(world.as_mut(), answers)?;
            }
            let rate = (windows * WINDOW) as f64 / start.elapsed().as_secs_f64();
            world.publish(frames, &[0u8])?;
            one_way.sort_by(f64::total_cmp);
            let percentile = |p: f64| one_way[((one_way.len() - 1) as f64 * p).round() as usize];
            Ok(TransportFigures {
                backend: kind.name(),
                payload,
                p50_us: percentile(0.5),
                p99_us: percentile(0.99),
                messages_per_second: rate,
            })
        })();
        let echoed = echo.join().map_err(|_| BenchError::EchoPanicked)?;
        let figures = measured?;
        echoed?;
        Ok(figures)
    })
}
