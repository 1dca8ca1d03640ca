//! `world`: the world role of an orca-swarm run (see `swarm world --help`).

use std::process::ExitCode;

use clap::Parser;
use orca_swarm::commands::{WorldCommand, init_logging};

#[derive(Parser)]
#[command(name = "world", version, about = "The world of an orca-swarm run")]
struct Cli {
    #[command(flatten)]
    command: WorldCommand,
}

fn main() -> ExitCode {
    init_logging();
    Cli::parse().command.execute()
}
