//! The role commands, shared by the `swarm` subcommands and the `world`, `agent` and
//! `observer` binaries.

use std::io::Write;
use std::process::ExitCode;

use clap::Args;

use crate::launch;
use crate::options::{LinkArgs, OutputArgs, RunArgs, SizingArgs, TransportKind};

/// Logs to stderr; `RUST_LOG` chooses the level (default: our warnings, zenoh's errors).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        tracing_subscriber::EnvFilter::new("warn,zenoh=error,zenoh_transport=error,zenoh_link_tls=error")
    });
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// `world`: the world of a run.
#[derive(Args, Clone, Debug)]
pub struct WorldCommand {
    #[command(flatten)]
    pub run: RunArgs,
    #[command(flatten)]
    pub link: LinkArgs,
}

impl WorldCommand {
    /// Runs it.
    pub fn execute(&self) -> ExitCode {
        match crate::roles::world::run(&self.run, &self.link) {
            Ok(outcome) => {
                tracing::info!(
                    "world: {} steps, {}, lost {:?}, {} messages rejected",
                    outcome.steps,
                    outcome.ending.reason(),
                    outcome.lost,
                    outcome.rejected
                );
                if outcome.ending == crate::roles::world::Ending::AllLost {
                    eprintln!("world: every robot was lost (tick {})", outcome.steps);
                    return ExitCode::from(crate::roles::world::EVERY_ROBOT_LOST_EXIT);
                }
                ExitCode::SUCCESS
            }
            Err(error) => {
                eprintln!("world: {error}");
                ExitCode::FAILURE
            }
        }
    }
}

/// `agent`: one robot of a run.
#[derive(Args, Clone, Debug)]
pub struct AgentCommand {
    /// The robot (its index in the scenario).
    #[arg(long)]
    pub id: u32,
    #[command(flatten)]
    pub sizing: SizingArgs,
    #[command(flatten)]
    pub link: LinkArgs,
}

impl AgentCommand {
    /// Runs it.
    pub fn execute(&self) -> ExitCode {
        match crate::roles::agent::run(self.id, &self.link, self.sizing.sizing()) {
            Ok(outcome) => {
                tracing::info!(
                    "agent {}: {} ticks decided ({})",
                    self.id,
                    outcome.decided,
                    outcome.reason
                );
                ExitCode::SUCCESS
            }
            Err(error) => {
                eprintln!("agent {}: {error}", self.id);
                ExitCode::FAILURE
            }
        }
    }
}

/// `observer`: tallies a run and writes its report.
#[derive(Args, Clone, Debug)]
pub struct ObserverCommand {
    #[command(flatten)]
    pub sizing: SizingArgs,
    #[command(flatten)]
    pub link: LinkArgs,
    #[command(flatten)]
    pub outputs: OutputArgs,
}

impl ObserverCommand {
    /// Runs it: prints `ready` once listening, the summary table at the end.
    pub fn execute(&self) -> ExitCode {
        let ready = || {
            let mut out = std::io::stdout();
            let _ = writeln!(out, "ready");
            let _ = out.flush();
        };
        match crate::roles::observer::run(&self.link, self.sizing.sizing(), &self.outputs, ready) {
            Ok(report) => {
                print!("{}", report.summary_table());
                ExitCode::SUCCESS
            }
            Err(error) => {
                eprintln!("observer: {error}");
                ExitCode::FAILURE
            }
        }
    }
}

/// `swarm run`: the whole swarm on this machine.
#[derive(Args, Clone, Debug)]
pub struct RunCommand {
    #[command(flatten)]
    pub run: RunArgs,
    #[command(flatten)]
    pub link: LinkArgs,
    #[command(flatten)]
    pub outputs: OutputArgs,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// With `--transport zenoh`: the agents over shared memory behind one bridge process,
    /// which alone speaks zenoh to the world for them (as `swarm agents --bridge` on a host).
    #[arg(long)]
    pub bridge: bool,
}

impl RunCommand {
    /// Runs it; exit 0 when the run completed (collisions are results, not errors).
    pub fn execute(&self) -> ExitCode {
        launch::catch_interrupts();
        let options = launch::Launch {
            run: self.run.clone(),
            link: self.link.clone(),
            outputs: self.outputs.clone(),
            quiet: self.quiet,
            bridge: self.bridge,
        };
        match launch::launch(&options) {
            Ok(ended) => {
                print!("{}", ended.summary);
                if let Some(traffic) = &ended.bridge {
                    println!(
                        "bridge: {:.0} bytes a tick over {} ticks, {} rejected",
                        traffic.bytes_per_tick(),
                        traffic.last_tick,
                        traffic.rejected
                    );
                }
                if !ended.failed_agents.is_empty() {
                    println!("agent processes that ended abnormally: {:?}", ended.failed_agents);
                }
                if ended.every_robot_lost {
                    eprintln!("swarm run: every robot was lost");
                    return ExitCode::FAILURE;
                }
                ExitCode::SUCCESS
            }
            Err(error) => {
                eprintln!("swarm run: {error}");
                ExitCode::FAILURE
            }
        }
    }
}

/// `swarm agents`: some robots of a run, one process each, on this machine.
#[derive(Args, Clone, Debug)]
pub struct AgentsCommand {
    /// Which robots: `0-15`, `3`, `0-3,8-11`.
    #[arg(long)]
    pub ids: String,
    /// zenoh: run the agents over shared memory behind one bridge process (`swarm bridge`),
    /// which alone speaks zenoh for them; the ids must be one range.
    #[arg(long)]
    pub bridge: bool,
    #[command(flatten)]
    pub sizing: SizingArgs,
    #[command(flatten)]
    pub link: LinkArgs,
}

/// `swarm bridge`: carries one host's robots between their shared memory and zenoh.
#[derive(Args, Clone, Debug)]
pub struct BridgeCommand {
    /// Its robots: one range, such as `8-15`.
    #[arg(long)]
    pub ids: String,
    #[command(flatten)]
    pub sizing: SizingArgs,
    /// How to reach the run (its zenoh side; `--transport` is zenoh whatever it says).
    #[command(flatten)]
    pub link: LinkArgs,
}

impl BridgeCommand {
    /// Runs the bridge to the end of its run; prints `ready` once open, and at the end what
    /// went through it as one line of JSON.
    pub fn execute(&self) -> ExitCode {
        let result = (|| -> Result<crate::roles::bridge::Traffic, Box<dyn std::error::Error>> {
            let ids = parse_ids(&self.ids)?;
            let robots = launch::one_range(&ids).ok_or_else(|| launch::LaunchError::BridgeRange(self.ids.clone()))?;
            if *robots.end() as usize >= self.sizing.robots {
                return Err(IdsError::NotInRun {
                    id: *robots.end(),
                    robots: self.sizing.robots,
                }
                .into());
            }
            let mut link = self.link.clone();
            link.transport = TransportKind::Zenoh;
            link.check_secure([proto::message::Peer::Bridge {
                first: *robots.start(),
                last: *robots.end(),
            }])?;
            let ready = || {
                let mut out = std::io::stdout();
                let _ = writeln!(out, "ready");
                let _ = out.flush();
            };
            let domain = link.ipc_domain.clone();
            Ok(crate::roles::bridge::run(
                robots,
                domain.as_deref(),
                &link,
                self.sizing.sizing(),
                ready,
            )?)
        })();
        match result {
            Ok(traffic) => {
                tracing::info!(
                    "bridge of robots {}-{}: {} ticks, {:.0} bytes a tick, {} rejected ({})",
                    traffic.robots[0],
                    traffic.robots[1],
                    traffic.last_tick,
                    traffic.bytes_per_tick(),
                    traffic.rejected,
                    traffic.ending
                );
                println!("{}", serde_json::to_string(&traffic).unwrap_or_default());
                ExitCode::SUCCESS
            }
            Err(error) => {
                eprintln!("swarm bridge: {error}");
                ExitCode::FAILURE
            }
        }
    }
}

/// What is wrong with `--ids`.
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
pub enum IdsError {
    /// A part is not a number.
    #[error("`{0}` is not a robot id")]
    NotAnId(String),
    /// An id no run may have.
    #[error("robot id {0} is beyond the largest a run may have, {max}", max = world::scenario::MAX_ROBOTS - 1)]
    Beyond(u32),
    /// A range whose last is below its first.
    #[error("`{0}`: the range is empty")]
    EmptyRange(String),
    /// More ids than a run may have robots.
    #[error("more than {max} robot ids", max = world::scenario::MAX_ROBOTS)]
    TooMany,
    /// None at all.
    #[error("no robot ids")]
    None,
    /// An id twice.
    #[error("robot id {0} is given twice: one process per robot")]
    Twice(u32),
    /// An id beyond the run's roster.
    #[error("robot id {id} is not in a run of {robots} robots (ids 0 to {})", robots - 1)]
    NotInRun { id: u32, robots: usize },
}

/// Parses `0-15`, `3`, `0-3,8-11`.
pub fn parse_ids(text: &str) -> Result<Vec<u32>, IdsError> {
    let mut ids = Vec::new();
    let largest = world::scenario::MAX_ROBOTS - 1;
    for part in text.split(',').map(str::trim).filter(|part| !part.is_empty()) {
        let number = |s: &str| match s.trim().parse::<u32>() {
            Ok(id) if id as usize <= largest => Ok(id),
            Ok(id) => Err(IdsError::Beyond(id)),
            Err(_) => Err(IdsError::NotAnId(s.to_string())),
        };
        match part.split_once('-') {
            Some((first, last)) => {
                let (first, last) = (number(first)?, number(last)?);
                if first > last {
                    return Err(IdsError::EmptyRange(part.to_string()));
                }
                if ids.len() + (last - first) as usize >= world::scenario::MAX_ROBOTS {
                    return Err(IdsError::TooMany);
                }
                ids.extend(first..=last);
            }
            None => {
                if ids.len() >= world::scenario::MAX_ROBOTS {
                    return Err(IdsError::TooMany);
                }
                ids.push(number(part)?);
            }
        }
    }
    if ids.is_empty() {
        return Err(IdsError::None);
    }
    let mut sorted = ids.clone();
    sorted.sort_unstable();
    if let Some(pair) = sorted.windows(2).find(|pair| pair[0] == pair[1]) {
        return Err(IdsError::Twice(pair[0]));
    }
    Ok(ids)
}

impl AgentsCommand {
    /// Starts the agents and waits for them.
    pub fn execute(&self) -> ExitCode {
        let result = (|| -> Result<usize, Box<dyn std::error::Error>> {
            let ids = parse_ids(&self.ids)?;
            if let Some(&beyond) = ids.iter().find(|&&id| id as usize >= self.sizing.robots) {
                return Err(IdsError::NotInRun {
                    id: beyond,
                    robots: self.sizing.robots,
                }
                .into());
            }
            // Behind a bridge the robots need no keys of their own: the bridge's role is
            // checked when it starts.
            if !self.bridge {
                self.link
                    .check_secure(ids.iter().map(|&id| proto::message::Peer::Robot(id)))?;
            }
            let run = self.link.run()?;
            Ok(launch::run_agents(ids, &self.link, &run, &self.sizing, self.bridge)?)
        })();
        match result {
            Ok(0) => ExitCode::SUCCESS,
            Ok(_) => ExitCode::FAILURE,
            Err(error) => {
                eprintln!("swarm agents: {error}");
                ExitCode::FAILURE
            }
        }
    }
}
