//! `swarm table`: the paper's Table III, reproduced. Five experiments x vmax 10, 20, 30 x ORCA
//! and ORCA-FL, each run as the multi-process swarm over seeds of the sensing noise, with the
//! paper's numbers beside ours.

use std::fmt::Write as _;
use std::process::ExitCode;

use clap::Args;
use serde::Serialize;

use super::paper::{PaperCell, table_iii};
use super::{Batch, BatchArgs, Config, Outcome, algorithm_name, exit_code};
use crate::launch;

/// The speeds of the table (m/s).
pub const SPEEDS: [f32; 3] = [10.0, 20.0, 30.0];

/// `swarm table`.
#[derive(Args, Clone, Debug)]
pub struct TableCommand {
    /// One seed per cell (`--seeds 1`).
    #[arg(long)]
    pub quick: bool,
    #[command(flatten)]
    pub batch: BatchArgs,
}

/// One row of the table: one cell of the paper's, ours beside it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Row {
    /// The paper's experiment number (1-5).
    pub experiment: u8,
    /// Our scenario for it.
    pub scenario: String,
    /// m/s.
    pub vmax: f32,
    /// `orca` or `orca-fl`.
    pub algorithm: String,
    /// Mean steps until every robot had arrived, over the runs where they did; `null` when
    /// in none (the paper's "-").
    pub steps: Option<f64>,
    /// Mean collision events per run.
    pub collisions: f64,
    /// Half the 95% confidence interval of `collisions` (`null` with one seed).
    pub collisions_ci95: Option<f64>,
    /// The paper's steps (`null`: its "-").
    pub paper_steps: Option<u32>,
    /// The paper's "elapsed time" (s), its simulator's wall-clock time.
    pub paper_elapsed_s: Option<f64>,
    /// The paper's collisions.
    pub paper_collisions: u32,
    /// Everything measured.
    pub outcome: Outcome,
}

impl Row {
    fn new(cell: &PaperCell, outcome: Outcome) -> Row {
        Row {
            experiment: cell.experiment,
            scenario: cell.scenario.clone(),
            vmax: cell.vmax,
            algorithm: algorithm_name(cell.algorithm).to_string(),
            steps: outcome.steps.map(|steps| steps.mean),
            collisions: outcome.collisions.mean,
            collisions_ci95: outcome.collisions.ci95,
            paper_steps: cell.steps,
            paper_elapsed_s: cell.elapsed_s,
            paper_collisions: cell.collisions,
            outcome,
        }
    }
}

impl TableCommand {
    /// Runs it.
    pub fn execute(&self) -> ExitCode {
        launch::catch_interrupts();
        exit_code("table", self.run())
    }

    fn run(&self) -> Result<Vec<Outcome>, String> {
        let seeds = if self.quick { 1 } else { self.batch.seeds.unwrap_or(10) };
        let batch = Batch::new(&self.batch, seeds)?;
        let mut cells = table_iii()?;
        // Experiment by experiment, as the paper's table reads.
        cells.sort_by_key(|cell| (cell.experiment, cell.vmax as u32, cell.algorithm as u8));
        let configs: Vec<Config> = cells
            .iter()
            .map(|cell| Config {
                scenario: cell.scenario.clone(),
                vmax: cell.vmax,
                algorithm: cell.algorithm,
            })
            .collect();
        let finished = batch.run_all(&configs)?;
        let rows: Vec<Row> = cells
            .iter()
            .zip(finished.outcomes.iter().cloned())
            .map(|(cell, outcome)| Row::new(cell, outcome))
            .collect();
        self.batch.write(markdown(&rows, seeds), &rows, &finished)?;
        finished.into_result()
    }
}

/// `-` for a value that does not exist.
fn or_dash<T>(value: Option<T>, show: impl Fn(T) -> String) -> String {
    value.map_or_else(|| "-".to_string(), show)
}

/// The rows as a Markdown table, ours beside the paper's.
pub fn markdown(rows: &[Row], seeds: u64) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "| exp | scenario | vmax | algorithm | steps | paper steps | sim time (s) | wall (s) | paper elapsed (s) | collisions | paper collisions | arrived | oscillating | max speed | max accel |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for row in rows {
        let outcome = &row.outcome;
        let steps = match outcome.steps {
            None => "-".to_string(),
            Some(steps) if outcome.runs_all_arrived < outcome.runs => {
                format!("{:.0} ({}/{} runs)", steps.mean, outcome.runs_all_arrived, outcome.runs)
            }
            Some(steps) => format!("{:.0}", steps.mean),
        };
        let failed = outcome.failed_note();
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {steps} | {} | {} | {:.2} | {} | {}{failed} | {} | {:.1}/{} | {:.1} | {:.1} | {:.1} |",
            row.experiment,
            row.scenario,
            row.vmax,
            row.algorithm,
            or_dash(row.paper_steps, |steps| steps.to_string()),
            or_dash(outcome.sim_time_s, |time| format!("{time:.1}")),
            outcome.wall_time_s.mean,
            or_dash(row.paper_elapsed_s, |elapsed| format!("{elapsed:.1}")),
            outcome.collisions.display(1),
            row.paper_collisions,
            outcome.arrived.mean,
            outcome.robots,
            outcome.oscillating.mean,
            outcome.max_speed_seen,
            outcome.max_accel_seen,
        );
    }
    let _ = writeln!(
        out,
        "\n{seeds} seed(s) per cell. steps, sim time: until every robot had arrived (mean over the runs where they did; - in none). \
         collisions: mean ± half the 95% interval over seeds. arrived, oscillating: robots per run (mean). \
         wall: our wall-clock time per run; the paper's elapsed time reads as its simulator's wall-clock time."
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::{CollisionCount, RunResult};
    use crate::options::AlgorithmArg;

    fn result(seed: u64, collisions: u64, all_arrived_step: Option<u64>) -> RunResult {
        RunResult {
            seed,
            robots: 10,
            steps: all_arrived_step.unwrap_or(2000),
            sim_time_s: 0.0,
            wall_time_s: 1.0,
            collisions: CollisionCount {
                robot_robot: collisions,
                robot_obstacle: 0,
                total: collisions,
            },
            arrived: 10,
            all_arrived_step,
            oscillating: 0,
            max_speed_seen: 10.0,
            max_accel_seen: 20.0,
            lost: 0,
        }
    }

    fn cell() -> PaperCell {
        PaperCell {
            experiment: 4,
            scenario: "moving-disc".into(),
            algorithm: AlgorithmArg::OrcaFl,
            vmax: 20.0,
            steps: None,
            elapsed_s: None,
            collisions: 5,
        }
    }

    #[test]
    fn steps_count_only_runs_where_every_robot_arrived() {
        let outcome = Outcome::of(vec![result(1, 2, Some(100)), result(2, 4, None), result(3, 6, Some(120))], 0, 0.1);
        let row = Row::new(&cell(), outcome);
        assert_eq!(row.steps, Some(110.0));
        assert_eq!(row.outcome.runs_all_arrived, 2);
        assert!((row.outcome.sim_time_s.unwrap() - 11.0).abs() < 1e-5);
        assert_eq!(row.collisions, 4.0);
        assert!(row.collisions_ci95.unwrap() > 0.0);
        let table = markdown(&[row], 3);
        assert!(table.contains("| 110 (2/3 runs) | - |"), "{table}");
    }

    #[test]
    fn no_run_arriving_is_a_dash_and_failures_are_shown() {
        let row = Row::new(&cell(), Outcome::of(vec![result(1, 3, None)], 1, 0.1));
        assert_eq!(row.steps, None);
        let table = markdown(std::slice::from_ref(&row), 2);
        assert!(table.contains("| 4 | moving-disc | 20 | orca-fl | - | - |"), "{table}");
        assert!(table.contains("3.0 (1 runs failed)"), "{table}");
        let json = serde_json::to_value(&row).unwrap();
        for key in ["experiment", "vmax", "algorithm", "steps", "collisions", "paper_collisions"] {
            assert!(json.get(key).is_some(), "{key} missing");
        }
        assert!(json["steps"].is_null());
    }
}
