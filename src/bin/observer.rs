//! `observer`: the observer role of an orca-swarm run (see `swarm observer --help`).

use std::process::ExitCode;

use clap::Parser;
use orca_swarm::commands::{ObserverCommand, init_logging};

#[derive(Parser)]
#[command(name = "observer", version, about = "The observer of an orca-swarm run")]
struct Cli {
    #[command(flatten)]
    command: ObserverCommand,
}

fn main() -> ExitCode {
    init_logging();
    Cli::parse().command.execute()
}
