//! `swarm scenarios`: the built-in scenarios, each with its one line.

use clap::Args;
use world::scenario::{BUILTIN, Scenario};

use crate::output::{Outcome, print};

/// `swarm scenarios`.
#[derive(Args)]
pub struct ScenariosArgs {}

impl ScenariosArgs {
    /// Runs it.
    pub fn execute(&self) -> Outcome {
        let mut text = String::new();
        let width = BUILTIN.iter().map(|(name, _)| name.len()).max().unwrap_or(0);
        for (name, _) in BUILTIN {
            match Scenario::load(name) {
                Ok(scenario) => text += &format!("{name:<width$} {}\n", scenario.description),
                Err(error) => text += &format!("{name:<width$} (broken: {error})\n"),
            }
        }
        print(&text)
    }
}
