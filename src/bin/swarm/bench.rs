//! `swarm bench`: measurements of the whole system.

use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, Subcommand};
use orca_swarm::bench::suite;
use orca_swarm::options::TransportKind;
use proto::floor::{FloorError, FloorTransport};

use crate::output::{Outcome, print};

/// `swarm bench`: without a subcommand, the swarm beside its floor, the ORCA core and the
/// fuzzy controllers, all in one run (see `orca_swarm::bench::suite`).
#[derive(Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BenchArgs {
    #[command(subcommand)]
    command: Option<BenchCommand>,
    /// Only the small swarms (16 and 100 robots, ipc and zenoh): a few minutes.
    #[arg(long)]
    quick: bool,
    /// Write the figures as JSON here.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Write the table as Markdown here (it is printed either way).
    #[arg(long, value_name = "FILE.md")]
    out: Option<PathBuf>,
}

#[derive(Subcommand)]
enum BenchCommand {
    /// The floor alone: the swarm's hops a tick over the bare transport, with as many agent
    /// processes (for profiling it, or a quick look).
    Floor {
        /// The transport.
        #[arg(long, value_enum, default_value = "ipc")]
        transport: TransportKind,
        /// Agent processes.
        #[arg(long, default_value_t = 100)]
        agents: usize,
        /// Ticks timed.
        #[arg(long, default_value_t = 200)]
        ticks: u64,
    },
    /// One agent of the floor (started by `swarm bench` itself): answers the floor's world
    /// over bare iceoryx2, or zenoh, until it says stop.
    #[command(hide = true)]
    FloorAgent {
        /// The floor run's id.
        #[arg(long)]
        run: String,
        /// Agents in the run.
        #[arg(long)]
        agents: usize,
        /// This agent's robot.
        #[arg(long)]
        robot: u32,
        /// Over zenoh, to the world's endpoint (else over iceoryx2).
        #[arg(long, value_name = "ENDPOINT")]
        zenoh: Option<String>,
    },
    /// One-way latency (p50, p99) and messages per second of each transport backend.
    Transport {
        /// Round trips timed per backend and payload.
        #[arg(long, default_value_t = 2000)]
        samples: usize,
        /// Payload sizes (bytes).
        #[arg(long, value_delimiter = ',', default_value = "32,4096")]
        payloads: Vec<usize>,
        /// Backends to measure.
        #[arg(long, value_enum, value_delimiter = ',', default_value = "ipc,zenoh")]
        backends: Vec<TransportKind>,
    },
}

impl BenchArgs {
    /// Runs it.
    pub fn execute(&self) -> Outcome {
        match &self.command {
            None => self.suite(),
            Some(BenchCommand::Floor {
                transport,
                agents,
                ticks,
            }) => {
                let agents = (*agents).max(1);
                let floor = suite::floor(*transport, agents, (*ticks).max(1))?;
                print(&format!(
                    "{} agents over {}: {:.1} ticks/s, tick p50 {:.0} us, p99 {:.0} us\n",
                    agents,
                    transport.name(),
                    floor.ticks_per_s,
                    floor.p50_us,
                    floor.p99_us
                ))
            }
            Some(BenchCommand::FloorAgent {
                run,
                agents,
                robot,
                zenoh,
            }) => {
                let transport = match zenoh {
                    Some(endpoint) => FloorTransport::Zenoh {
                        endpoint: endpoint.clone(),
                    },
                    None => FloorTransport::Ipc,
                };
                match proto::floor::agent(&transport, run, *agents, *robot, FLOOR_AGENT_PATIENCE) {
                    // Stopped by the bench (it ends its agents so when it is interrupted itself).
                    Ok(_) | Err(FloorError::Interrupted) => Ok(()),
                    Err(error) => Err(error.into()),
                }
            }
            Some(BenchCommand::Transport {
                samples,
                payloads,
                backends,
            }) => transport(*samples, payloads, backends),
        }
    }

    fn suite(&self) -> Outcome {
        let scratch = std::env::temp_dir().join(format!("orca-swarm-bench-{}", std::process::id()));
        std::fs::create_dir_all(&scratch).map_err(|error| format!("{}: {error}", scratch.display()))?;
        let plan = suite::Plan { quick: self.quick };
        let measured = suite::measure(plan, &scratch, |what| eprintln!("swarm bench: {what}"));
        let _ = std::fs::remove_dir_all(&scratch);
        let figures = measured?;
        let table = figures.markdown();
        if let Some(path) = &self.json {
            let json = serde_json::to_string_pretty(&figures)?;
            std::fs::write(path, json + "\n").map_err(|error| format!("{}: {error}", path.display()))?;
        }
        if let Some(path) = &self.out {
            std::fs::write(path, &table).map_err(|error| format!("{}: {error}", path.display()))?;
        }
        print(&table)
    }
}

/// How long a floor agent waits for the floor's world before it gives up.
const FLOOR_AGENT_PATIENCE: Duration = Duration::from_secs(120);

fn transport(samples: usize, payloads: &[usize], backends: &[TransportKind]) -> Outcome {
    println!(
        "{:<8} {:>8} {:>12} {:>12} {:>14}",
        "backend", "payload", "p50 (us)", "p99 (us)", "messages/s"
    );
    for &backend in backends {
        for &payload in payloads {
            let figures = orca_swarm::bench::transport::measure(backend, payload, samples.max(10))?;
            println!(
                "{:<8} {:>8} {:>12.1} {:>12.1} {:>14.0}",
                figures.backend, figures.payload, figures.p50_us, figures.p99_us, figures.messages_per_second
            );
        }
    }
    Ok(())
}
