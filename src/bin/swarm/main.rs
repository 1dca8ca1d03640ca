//! `swarm`: the orca-swarm launcher and tools. One module per subcommand, each an arguments
//! struct with its `execute`; the swarm's own commands (run, world, agents, observer, table,
//! sweep) live in the library, the tools here.

mod bench;
mod check;
mod clean;
mod fis;
mod output;
mod scenarios;
mod secure;
mod simulate;
mod step_log;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use orca_swarm::commands::{AgentCommand, AgentsCommand, BridgeCommand, ObserverCommand, RunCommand, WorldCommand};
use orca_swarm::experiments::sweep::SweepCommand;
use orca_swarm::experiments::table::TableCommand;
use orca_swarm::tune::TuneCommand;

use crate::output::finish;

#[derive(Parser)]
#[command(
    name = "swarm",
    version,
    about = "Decentralized multi-robot collision avoidance (ORCA, ORCA-FL)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario as a swarm: the world, the observer and one agent process per robot.
    Run(RunCommand),
    /// Start the world of a run on this machine (it listens; agents and observer join).
    World(WorldCommand),
    /// Start agent processes for some robots of a run on this machine.
    Agents(AgentsCommand),
    /// Carry one host's robots between their shared memory and zenoh (what `swarm agents
    /// --bridge` starts beside them).
    Bridge(BridgeCommand),
    /// Start one agent (what `swarm run` and `swarm agents` start per robot).
    #[command(hide = true)]
    Agent(AgentCommand),
    /// Start the observer of a run on this machine (start it before the world).
    Observer(ObserverCommand),
    /// The paper's Table III: five experiments x vmax 10, 20, 30 x the algorithms (ORCA and
    /// ORCA-FL unless --algorithms says otherwise), each run as the swarm over seeds of the
    /// sensing noise, the paper's numbers beside ours, each arm paired with the first by seed.
    Table(TableCommand),
    /// Collisions against vmax for the algorithms on one scenario, plotted, each arm paired
    /// with the first by seed.
    Sweep(SweepCommand),
    /// Tune ORCA-FL's controllers by a genetic algorithm on training scenarios, each genome
    /// judged by whole swarm runs in this process, the best judged again on unseen test
    /// scenarios and seeds; writes .fis files, a JSON of how, and the learning curve.
    Tune(TuneCommand),
    /// Measurements of the whole system.
    Bench(bench::BenchArgs),
    /// Fuzzy inference systems in MATLAB's .fis format (`flc1`, `flc2` name the built-in ones).
    Fis(fis::FisArgs),
    /// Keys and zenoh configurations for secured runs (`--secure DIR`).
    Secure(secure::SecureArgs),
    /// List the built-in scenarios.
    Scenarios(scenarios::ScenariosArgs),
    /// Remove what crashed runs left in iceoryx2's shared memory and directories on this
    /// machine (dead processes' nodes, and node directories a process killed while starting
    /// left, once untouched for a minute); live runs are not touched.
    Clean(clean::CleanArgs),
    /// Check a scenario (a built-in name or a .toml path) and summarise it.
    Check(check::CheckArgs),
    /// Run a scenario in one process (no transport, no noise) and print a summary.
    Simulate(simulate::SimulateArgs),
    /// Run a scenario in one process with ORCA and print, per step, what every robot knew and
    /// chose, as JSON lines: {"tick", "robots": [[x, y, vx, vy, pref_vx, pref_vy, new_vx,
    /// new_vy], ...]} (what RVO2 needs to repeat each decision).
    StepLog(step_log::StepLogArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    orca_swarm::commands::init_logging();
    match cli.command {
        Command::Run(command) => command.execute(),
        Command::World(command) => command.execute(),
        Command::Agents(command) => command.execute(),
        Command::Bridge(command) => command.execute(),
        Command::Agent(command) => command.execute(),
        Command::Observer(command) => command.execute(),
        Command::Table(command) => command.execute(),
        Command::Sweep(command) => command.execute(),
        Command::Tune(command) => command.execute(),
        Command::Bench(command) => finish(command.execute()),
        Command::Fis(command) => finish(command.execute()),
        Command::Secure(command) => finish(command.execute()),
        Command::Scenarios(command) => finish(command.execute()),
        Command::Clean(command) => finish(command.execute()),
        Command::Check(command) => finish(command.execute()),
        Command::Simulate(command) => finish(command.execute()),
        Command::StepLog(command) => finish(command.execute()),
    }
}
