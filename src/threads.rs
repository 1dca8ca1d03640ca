//! The whole swarm in one process: the observer, the world and every robot's agent, each on a
//! thread of its own over the `inproc` transport, running the very role functions the
//! processes run (`roles::observer::observe`, `roles::world::serve`, `roles::agent::drive`).
//! What differs from a process swarm is only the transport: in lockstep it gives the same
//! trace, and a test runs a whole swarm this way in a fraction of a second.
//!
//! Threads cannot be killed as processes can: a world that fails is followed by the launcher's
//! Stop, but an observer that fails (its trace file cannot be written, say) only says so once
//! the world has run its course, and so does a robot whose thread would not start (the world
//! waits its join timeout for it).

use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use observer::report::Report;
use proto::inproc::Network;
use proto::message::{Control, ControlKind, Message, Peer};
use proto::{RunId, Sizing, Topic, Transport};

use crate::link::{Link, LinkError};
use crate::options::{ArgsError, DEFAULT_WORLD_SILENCE_S, OutputArgs, RunArgs};
use crate::roles;
use crate::roles::agent::AgentError;
use crate::roles::observer::ObserverError;
use crate::roles::world::WorldError;

/// Payloads a subscriber may hold unread per publisher: 25 s of ticks at dt 0.1.
const THREADS_QUEUE: usize = 256;

/// After a world that failed, how long the launcher repeats its Stop for the other roles.
const STOP_PATIENCE: Duration = Duration::from_secs(10);

/// How often it repeats it.
const STOP_REPEAT: Duration = Duration::from_millis(100);

/// Why a swarm of threads could not run, or failed.
#[derive(Debug, thiserror::Error)]
pub enum ThreadsError {
    /// The run's arguments are wrong.
    #[error(transparent)]
    Args(#[from] ArgsError),
    /// A thread would not start.
    #[error("cannot start the {role}'s thread: {source}")]
    Spawn { role: String, source: std::io::Error },
    /// A role's thread panicked.
    #[error("the {role}'s thread panicked: {message}")]
    Panicked { role: String, message: String },
    /// The world failed.
    #[error(transparent)]
    World(#[from] WorldError),
    /// The observer failed.
    #[error(transparent)]
    Observer(#[from] ObserverError),
    /// The observer ended before it listened, yet without an error.
    #[error("the observer ended before it listened")]
    ObserverNotListening,
    /// A robot's agent failed.
    #[error("robot {robot}'s agent: {source}")]
    Agent { robot: u32, source: AgentError },
    /// The launcher's Stop could not be sent after the world failed.
    #[error(transparent)]
    Link(#[from] LinkError),
}

/// How a swarm of threads ended.
#[derive(Debug)]
pub struct Finished {
    /// The world's outcome.
    pub world: roles::world::Outcome,
    /// Each robot's agent's, by robot id.
    pub agents: Vec<Result<roles::agent::Outcome, ThreadsError>>,
    /// The observer's report.
    pub report: Report,
}

/// Runs the swarm `args` describe, with the observer writing what `outputs` ask for.
pub fn run(args: &RunArgs, outputs: &OutputArgs) -> Result<Finished, ThreadsError> {
    let sizing = roles::world::sizing(args)?;
    // Deeper queues than the processes' (memory is cheap here): with two cores shared by
    // many threads (swarms run side by side, as the tests do), the observer was starved for
    // more ticks than 16 and missed their Truth, so that the run's counts left them out.
    let network = Network::new(Sizing {
        queue: sizing.queue.max(THREADS_QUEUE),
        ..sizing
    });
    let run = RunId::new("in-threads").map_err(ArgsError::from)?;
    // Made on the thread that uses it: a link is not `Send`.
    let link = |peer: Peer| {
        let (network, run) = (network.clone(), run.clone());
        move || Link::over(Box::new(network.connect(peer)) as Box<dyn Transport>, run)
    };
    let silence = Duration::from_secs(DEFAULT_WORLD_SILENCE_S);
    thread::scope(|scope| {
        // The observer first, and the world once it listens, so that no Truth is missed.
        let (ready, subscribed) = mpsc::channel();
        let observer_link = link(Peer::Observer);
        let observer = thread::Builder::new()
            .name("observer".into())
            .spawn_scoped(scope, move || {
                roles::observer::observe(observer_link(), outputs, silence, move || {
                    let _ = ready.send(());
                })
            })
            .map_err(|source| spawn_failed("observer", source))?;
        if subscribed.recv().is_err() {
            // The observer ended before it listened: its error says why.
            join("observer", observer)??;
            return Err(ThreadsError::ObserverNotListening);
        }
        let world_link = link(Peer::World);
        let world = thread::Builder::new()
            .name("world".into())
            .spawn_scoped(scope, move || roles::world::serve(args, world_link()))
            .map_err(|source| spawn_failed("world", source))?;
        let mut agents = Vec::with_capacity(sizing.robots);
        for id in 0..sizing.robots as u32 {
            let agent_link = link(Peer::Robot(id));
            let agent = thread::Builder::new()
                .name(format!("robot-{id}"))
                .spawn_scoped(scope, move || {
                    roles::agent::drive(id, agent_link(), sizing.direct, silence)
                })
                .map_err(|source| spawn_failed(&format!("robot {id}"), source))?;
            agents.push(agent);
        }
        let world = join("world", world).and_then(|outcome| Ok(outcome?));
        if let Err(error) = &world {
            // A world that failed before it ticked told no one to stop: the launcher does, until
            // every agent and the observer have ended (one not listening yet would miss a
            // single Stop: the transport keeps no Control for latecomers).
            let mut launcher = link(Peer::Launcher)();
            let stop = Message::Control(Control::new(ControlKind::Stop, format!("the world failed: {error}")));
            let deadline = Instant::now() + STOP_PATIENCE;
            match launcher.advertise(Topic::Control) {
                Ok(control) => {
                    while !(observer.is_finished() && agents.iter().all(|agent| agent.is_finished()))
                        && Instant::now() < deadline
                    {
                        if let Err(error) = launcher.send(control, 0, &stop) {
                            tracing::warn!("cannot tell the roles to stop: {error}");
                        }
                        thread::sleep(STOP_REPEAT);
                    }
                }
                Err(error) => tracing::warn!("cannot tell the roles to stop: {error}"),
            }
        }
        let agents = agents
            .into_iter()
            .enumerate()
            .map(|(id, agent)| {
                join(&format!("robot {id}"), agent).and_then(|outcome| {
                    outcome.map_err(|source| ThreadsError::Agent {
                        robot: id as u32,
                        source,
                    })
                })
            })
            .collect();
        let report = join("observer", observer)?;
        Ok(Finished {
            world: world?,
            report: report?,
            agents,
        })
    })
}

/// The value a role's thread returned, or what its panic said.
fn join<T>(role: &str, handle: thread::ScopedJoinHandle<'_, T>) -> Result<T, ThreadsError> {
    handle.join().map_err(|panic| ThreadsError::Panicked {
        role: role.to_string(),
        message: panic_message(panic),
    })
}

/// What a panic said, if it said it in words.
pub fn panic_message(panic: Box<dyn std::any::Any + Send>) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|text| text.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_default()
}

fn spawn_failed(role: &str, source: std::io::Error) -> ThreadsError {
    ThreadsError::Spawn {
        role: role.to_string(),
        source,
    }
}
