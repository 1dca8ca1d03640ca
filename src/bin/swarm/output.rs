//! What the subcommands share: printing to stdout, loading a scenario as `check` and
//! `simulate` do, and turning a result into the exit.

use std::error::Error;
use std::io::Write;
use std::process::ExitCode;

use world::scenario::Scenario;

/// A subcommand's result.
pub type Outcome = Result<(), Box<dyn Error>>;

/// The exit of a subcommand: its error, if any, on stderr.
pub fn finish(result: Outcome) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("swarm: {error}");
            ExitCode::FAILURE
        }
    }
}

/// A closed pipe on stdout (`swarm ... | head`) ends the output quietly; other errors are errors.
pub fn quiet_pipe(result: std::io::Result<()>) -> Outcome {
    match result {
        Err(error) if error.kind() != std::io::ErrorKind::BrokenPipe => {
            Err(format!("writing to stdout: {error}").into())
        }
        _ => Ok(()),
    }
}

/// Prints `text` to stdout.
pub fn print(text: &str) -> Outcome {
    let mut stdout = std::io::stdout().lock();
    quiet_pipe(stdout.write_all(text.as_bytes()).and_then(|()| stdout.flush()))
}

/// The scenario `name`, with the controllers it names read and the paths of its planning
/// robots found (a scenario that passes `check` must run), and the speed limit `vmax` if
/// given.
pub fn load(name: &str, vmax: Option<f32>) -> Result<Scenario, Box<dyn Error>> {
    let scenario = Scenario::load(name)?;
    agent::controllers::orca_fl(&scenario.fuzzy, scenario.sensing.range)
        .map_err(|error| format!("{name}: [fuzzy]: {error}"))?;
    world::planning::check_routes(&scenario).map_err(|error| format!("{name}: {error}"))?;
    match vmax {
        Some(v) if !(v.is_finite() && v > 0.0) => Err(format!("--vmax must be a positive number, got {v}").into()),
        Some(v) => Ok(scenario.with_vmax(v)),
        None => Ok(scenario),
    }
}
