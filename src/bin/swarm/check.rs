//! `swarm check`: a scenario checked and summarised, or printed as resolved.

use clap::Args;

use crate::output::{Outcome, load, print};

/// `swarm check`.
#[derive(Args)]
pub struct CheckArgs {
    /// Built-in name or path to a .toml file.
    scenario: String,
    /// Print the scenario as resolved (every robot, obstacles as the polygons ORCA avoids)
    /// as JSON; infinite limits are null.
    #[arg(long)]
    json: bool,
}

impl CheckArgs {
    /// Runs it.
    pub fn execute(&self) -> Outcome {
        let scenario = load(&self.scenario, None)?;
        if self.json {
            let resolved = serde_json::json!({
                "scenario": &scenario,
                "obstacle_polygons": scenario.obstacle_polygons(),
            });
            return print(&format!("{resolved}\n"));
        }
        print(&format!(
            "{}: {} robots, {} obstacles, {} movers, dt {} s, at most {} steps\n",
            scenario.name,
            scenario.robots.len(),
            scenario.obstacles.len(),
            scenario.movers.len(),
            scenario.dt,
            scenario.max_steps
        ))
    }
}
