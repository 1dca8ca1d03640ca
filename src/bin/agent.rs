//! `agent`: the agent role of an orca-swarm run (see `swarm agent --help`).

use std::process::ExitCode;

use clap::Parser;
use orca_swarm::commands::{AgentCommand, init_logging};

#[derive(Parser)]
#[command(name = "agent", version, about = "The agent of an orca-swarm run")]
struct Cli {
    #[command(flatten)]
    command: AgentCommand,
}

fn main() -> ExitCode {
    init_logging();
    Cli::parse().command.execute()
}
