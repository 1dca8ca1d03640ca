//! `swarm bench`: measurements of the whole system.

use clap::{Args, Subcommand};
use orca_swarm::options::TransportKind;

use crate::output::Outcome;

/// `swarm bench`.
#[derive(Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    command: BenchCommand,
}

#[derive(Subcommand)]
enum BenchCommand {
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
            BenchCommand::Transport {
                samples,
                payloads,
                backends,
            } => transport(*samples, payloads, backends),
        }
    }
}

fn transport(samples: usize, payloads: &[usize], backends: &[TransportKind]) -> Outcome {
    println!(
        "{:<8} {:>8} {:>12} {:>12} {:>14}",
        "backend", "payload", "p50 (us)", "p99 (us)", "messages/s"
    );
    for &backend in backends {
        for &payload in payloads {
            let figures = orca_swarm::bench::transport(backend, payload, samples.max(10))?;
            println!(
                "{:<8} {:>8} {:>12.1} {:>12.1} {:>14.0}",
                figures.backend, figures.payload, figures.p50_us, figures.p99_us, figures.messages_per_second
            );
        }
    }
    Ok(())
}
