//! The whole swarm in one process: the observer, the world and every robot's agent, each on a
//! thread of its own over the `inproc` transport, running the very role functions the
//! processes run (`roles::observer::observe`, `roles::world::serve`, `roles::agent::drive`).
//! What differs from a process swarm is only the transport: in lockstep it gives the same
//! trace, and a test runs a whole swarm this way in a fraction of a second.

use std::sync::mpsc;
use std::thread;
use std::time::Duration;

use observer::report::Report;
use proto::inproc::Network;
use proto::message::{Control, ControlKind, Message, Peer};
use proto::{RunId, Topic, Transport};

use crate::link::Link;
use crate::options::{DEFAULT_WORLD_SILENCE_S, OutputArgs, RunArgs};
use crate::roles;

/// How a swarm of threads ended.
#[derive(Debug)]
pub struct Finished {
    /// The world's outcome.
    pub world: roles::world::Outcome,
    /// Each robot's agent's, by robot id.
    pub agents: Vec<Result<roles::agent::Outcome, String>>,
    /// The observer's report.
    pub report: Report,
}

/// Runs the swarm `args` describe, with the observer writing what `outputs` ask for.
pub fn run(args: &RunArgs, outputs: &OutputArgs) -> Result<Finished, String> {
    let sizing = roles::world::sizing(args)?;
    let network = Network::new(sizing);
    let run = RunId::new("in-threads").map_err(|error| error.to_string())?;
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
            .map_err(|error| format!("cannot start the observer's thread: {error}"))?;
        if subscribed.recv().is_err() {
            return Err(join("observer", observer)
                .and_then(|report| report)
                .err()
                .unwrap_or_default());
        }
        let world_link = link(Peer::World);
        let world = thread::Builder::new()
            .name("world".into())
            .spawn_scoped(scope, move || roles::world::serve(args, world_link()))
            .map_err(|error| format!("cannot start the world's thread: {error}"))?;
        let mut agents = Vec::with_capacity(sizing.robots);
        for id in 0..sizing.robots as u32 {
            let agent_link = link(Peer::Robot(id));
            let agent = thread::Builder::new()
                .name(format!("robot-{id}"))
                .spawn_scoped(scope, move || {
                    roles::agent::drive(id, agent_link(), sizing.direct, silence)
                })
                .map_err(|error| format!("cannot start robot {id}'s thread: {error}"))?;
            agents.push(agent);
        }
        let world = join("world", world).and_then(|outcome| outcome);
        if let Err(error) = &world {
            // A world that failed before it ticked told no one to stop: the launcher does.
            let mut launcher = link(Peer::Launcher)();
            let stop = Message::Control(Control {
                kind: ControlKind::Stop,
                reason: format!("the world failed: {error}"),
            });
            launcher
                .advertise(Topic::Control)
                .and_then(|control| launcher.send(control, 0, &stop))?;
        }
        let agents = agents
            .into_iter()
            .enumerate()
            .map(|(id, agent)| join(&format!("robot {id}"), agent).and_then(|outcome| outcome))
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
fn join<T>(role: &str, handle: thread::ScopedJoinHandle<'_, T>) -> Result<T, String> {
    handle.join().map_err(|panic| {
        let message = panic
            .downcast_ref::<&str>()
            .map(|text| text.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_default();
        format!("the {role}'s thread panicked: {message}")
    })
}
