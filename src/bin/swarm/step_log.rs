//! `swarm step-log`: what every robot knew and chose at every step, as JSON lines (what
//! RVO2 needs to repeat each decision: tools/rvo2_agreement.py).

use std::io::{BufWriter, Write};

use clap::{Args, ValueEnum};
use world::scenario::{OrcaVariant, Scenario};

use crate::output::{Outcome, load, quiet_pipe};

/// ORCA's rules, as `--orca` names them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum OrcaArg {
    /// Exactly RVO2's.
    Rvo2,
    /// RVO2's with its corner cases corrected.
    Corrected,
}

impl From<OrcaArg> for OrcaVariant {
    fn from(value: OrcaArg) -> Self {
        match value {
            OrcaArg::Rvo2 => OrcaVariant::Rvo2,
            OrcaArg::Corrected => OrcaVariant::Corrected,
        }
    }
}

/// `swarm step-log`.
#[derive(Args)]
pub struct StepLogArgs {
    /// Built-in name or path to a .toml file.
    scenario: String,
    /// Stop after this many steps (default: the scenario's end).
    #[arg(long)]
    steps: Option<u64>,
    /// Robot speed limit and preferred speed (m/s), instead of the scenario's.
    #[arg(long, allow_negative_numbers = true)]
    vmax: Option<f32>,
    /// ORCA's rules, instead of the scenario's.
    #[arg(long, value_enum)]
    orca: Option<OrcaArg>,
}

impl StepLogArgs {
    /// Runs it.
    pub fn execute(&self) -> Outcome {
        let mut scenario = load(&self.scenario, self.vmax)?;
        if let Some(orca) = self.orca {
            scenario.orca = orca.into();
        }
        quiet_pipe(step_log(&scenario, self.steps))
    }
}

fn step_log(scenario: &Scenario, steps: Option<u64>) -> std::io::Result<()> {
    let mut runner = agent::runner::Runner::new(scenario);
    let limit = steps.unwrap_or(u64::MAX);
    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    while runner.tick() < limit && !runner.finished() {
        runner.step();
        let robots: Vec<[f32; 8]> = runner
            .last_step()
            .iter()
            .map(|s| {
                [
                    s.body.position.x,
                    s.body.position.y,
                    s.body.velocity.x,
                    s.body.velocity.y,
                    s.preferred_velocity.x,
                    s.preferred_velocity.y,
                    s.chosen.x,
                    s.chosen.y,
                ]
            })
            .collect();
        let line = serde_json::json!({ "tick": runner.tick() - 1, "robots": robots });
        writeln!(out, "{line}")?;
    }
    out.flush()
}
