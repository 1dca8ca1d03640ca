//! `swarm table`: the paper's Table III, reproduced. Five experiments x vmax 10, 20, 30 x the
//! algorithms (ORCA and ORCA-FL unless `--algorithms` says otherwise), each run as the
//! multi-process swarm over seeds of the sensing noise, with the paper's numbers beside ours
//! where it has them, and each algorithm after the first paired by seed against the first.
//!
//! The JSON is an array of [`Row`]s; a row's `paired` is its difference against the baseline
//! (see [`Paired`]).

use std::fmt::Write as _;
use std::process::ExitCode;

use clap::Args;
use serde::Serialize;

use super::paper::{PaperCell, table_iii};
use super::{
    Batch, BatchArgs, Config, ExperimentError, Outcome, Paired, algorithm_name, check_algorithms, exit_code,
    pair_with_baseline, paired_markdown,
};
use crate::launch;
use crate::options::{AlgorithmArg, SensingArg};

/// The speeds of the table (m/s).
pub const SPEEDS: [f32; 3] = [10.0, 20.0, 30.0];

/// `swarm table`.
#[derive(Args, Clone, Debug)]
pub struct TableCommand {
    /// One seed per cell (`--seeds 1`).
    #[arg(long)]
    pub quick: bool,
    /// The algorithms run in every cell; the first is the baseline the others are paired
    /// against, seed by seed.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "orca,orca-fl")]
    pub algorithms: Vec<AlgorithmArg>,
    #[command(flatten)]
    pub batch: BatchArgs,
}

/// One configuration of the table: the paper's experiment, what runs, and the paper's cell for
/// it if the paper ran that algorithm.
#[derive(Clone, Debug, PartialEq)]
pub struct Planned {
    /// The paper's experiment number (1-5).
    pub experiment: u8,
    /// What runs.
    pub config: Config,
    /// The paper's numbers; `None` for an algorithm it did not run.
    pub paper: Option<PaperCell>,
}

/// Every configuration of the table: experiment by experiment, speed by speed as the paper's
/// table reads, and in each the `algorithms` in their order.
pub fn plan(algorithms: &[AlgorithmArg], sensing: SensingArg) -> Result<Vec<Planned>, ExperimentError> {
    let cells = table_iii()?;
    let mut experiments: Vec<(u8, f32, String)> = cells
        .iter()
        .map(|cell| (cell.experiment, cell.vmax, cell.scenario.clone()))
        .collect();
    experiments.sort_by(|a, b| (a.0, a.1).partial_cmp(&(b.0, b.1)).unwrap_or(std::cmp::Ordering::Equal));
    experiments.dedup();
    Ok(experiments
        .into_iter()
        .flat_map(|(experiment, vmax, scenario)| {
            let cells = &cells;
            algorithms.iter().map(move |&algorithm| Planned {
                experiment,
                config: Config {
                    scenario: scenario.clone(),
                    vmax,
                    algorithm,
                    sensing,
                },
                paper: cells
                    .iter()
                    .find(|cell| cell.experiment == experiment && cell.vmax == vmax && cell.algorithm == algorithm)
                    .cloned(),
            })
        })
        .collect())
}

/// One row of the table: one configuration, the paper's numbers beside ours where it has them.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Row {
    /// The paper's experiment number (1-5).
    pub experiment: u8,
    /// Our scenario for it.
    pub scenario: String,
    /// m/s.
    pub vmax: f32,
    /// The algorithm's name (`orca`, `orca-fl`, `orca-robust`, `orca-fl-robust`).
    pub algorithm: String,
    /// Mean steps until every robot had arrived, over the runs where they did; `null` when
    /// in none (the paper's "-").
    pub steps: Option<f64>,
    /// Mean collision events per run.
    pub collisions: f64,
    /// Half the 95% confidence interval of `collisions` (`null` with one seed).
    pub collisions_ci95: Option<f64>,
    /// Whether the paper ran this algorithm here (`orca`, `orca-fl`); if not, every `paper_`
    /// field is `null`.
    pub in_paper: bool,
    /// The paper's steps (`null`: its "-", or not in the paper).
    pub paper_steps: Option<u32>,
    /// The paper's "elapsed time" (s), its simulator's wall-clock time.
    pub paper_elapsed_s: Option<f64>,
    /// The paper's collisions (`null`: not in the paper).
    pub paper_collisions: Option<u32>,
    /// Everything measured.
    pub outcome: Outcome,
    /// This algorithm against the first of `--algorithms`, paired by seed; `null` for the first
    /// itself.
    pub paired: Option<Paired>,
}

impl Row {
    fn new(planned: &Planned, outcome: Outcome, paired: Option<Paired>) -> Row {
        let paper = planned.paper.as_ref();
        Row {
            experiment: planned.experiment,
            scenario: planned.config.scenario.clone(),
            vmax: planned.config.vmax,
            algorithm: algorithm_name(planned.config.algorithm).to_string(),
            steps: outcome.steps.map(|steps| steps.mean),
            collisions: outcome.collisions.mean,
            collisions_ci95: outcome.collisions.ci95,
            in_paper: paper.is_some(),
            paper_steps: paper.and_then(|cell| cell.steps),
            paper_elapsed_s: paper.and_then(|cell| cell.elapsed_s),
            paper_collisions: paper.map(|cell| cell.collisions),
            outcome,
            paired,
        }
    }
}

impl TableCommand {
    /// Runs it.
    pub fn execute(&self) -> ExitCode {
        launch::catch_interrupts();
        exit_code("table", self.run())
    }

    fn run(&self) -> Result<Vec<Outcome>, ExperimentError> {
        let seeds = if self.quick { 1 } else { self.batch.seeds.unwrap_or(10) };
        check_algorithms(&self.algorithms)?;
        let &[sensing] = self.batch.sensing.as_slice() else {
            return Err(ExperimentError::TableSensing(self.batch.sensing.len()));
        };
        let planned = plan(&self.algorithms, sensing)?;
        let batch = Batch::new(&self.batch, seeds)?;
        let configs: Vec<Config> = planned.iter().map(|planned| planned.config.clone()).collect();
        let finished = batch.run_all(&configs)?;
        let paired = pair_with_baseline(&configs, &finished.outcomes, false);
        let rows: Vec<Row> = planned
            .iter()
            .zip(finished.outcomes.iter().cloned())
            .zip(paired)
            .map(|((planned, outcome), paired)| Row::new(planned, outcome, paired))
            .collect();
        self.batch.write(markdown(&rows, seeds), &rows, &finished)?;
        finished.into_result()
    }
}

/// `-` for a value that does not exist.
fn or_dash<T>(value: Option<T>, show: impl Fn(T) -> String) -> String {
    value.map_or_else(|| "-".to_string(), show)
}

/// The rows as a Markdown table, ours beside the paper's, then the paired differences.
pub fn markdown(rows: &[Row], seeds: u64) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "| exp | scenario | vmax | algorithm | steps | paper steps | sim time (s) | wall (s) | paper elapsed (s) | collisions | paper collisions | causes (all runs) | arrived | oscillating | max speed | max accel |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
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
            "| {} | {} | {} | {} | {steps} | {} | {} | {:.2} | {} | {}{failed} | {} | {} | {:.1}/{} | {:.1} | {:.1} | {:.1} |",
            row.experiment,
            row.scenario,
            row.vmax,
            row.algorithm,
            or_dash(row.paper_steps, |steps| steps.to_string()),
            or_dash(outcome.sim_time_s, |time| format!("{time:.1}")),
            outcome.wall_time_s.mean,
            or_dash(row.paper_elapsed_s, |elapsed| format!("{elapsed:.1}")),
            outcome.collisions.display(1),
            or_dash(row.paper_collisions, |collisions| collisions.to_string()),
            outcome.collision_causes.display(),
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
         collisions: mean ± half the 95% interval over seeds. causes: the observer's class of each collision event (docs/observer.md), summed over the runs. arrived, oscillating: robots per run (mean). \
         wall: our wall-clock time per run; the paper's elapsed time reads as its simulator's wall-clock time."
    );
    if rows.iter().any(|row| !row.in_paper) {
        let _ = writeln!(out, "paper columns: - for an algorithm the paper did not run.");
    }
    let paired = paired_markdown(rows.iter().filter_map(|row| row.paired.as_ref()));
    if !paired.is_empty() {
        let _ = write!(out, "\n{paired}");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::tests::result;
    use crate::options::AlgorithmArg;

    fn cell() -> Planned {
        Planned {
            experiment: 4,
            config: Config {
                scenario: "moving-disc".into(),
                vmax: 20.0,
                algorithm: AlgorithmArg::OrcaFl,
                sensing: SensingArg::Noisy,
            },
            paper: Some(PaperCell {
                experiment: 4,
                scenario: "moving-disc".into(),
                algorithm: AlgorithmArg::OrcaFl,
                vmax: 20.0,
                steps: None,
                elapsed_s: None,
                collisions: 5,
            }),
        }
    }

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        table: TableCommand,
    }

    fn parse(args: &[&str]) -> Result<Vec<AlgorithmArg>, clap::Error> {
        use clap::Parser as _;
        Cli::try_parse_from(std::iter::once("table").chain(args.iter().copied())).map(|cli| cli.table.algorithms)
    }

    #[test]
    fn steps_count_only_runs_where_every_robot_arrived() {
        let outcome = Outcome::of(
            vec![result(1, 2, Some(100)), result(2, 4, None), result(3, 6, Some(120))],
            vec![],
            0.1,
        );
        let row = Row::new(&cell(), outcome, None);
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
        let row = Row::new(&cell(), Outcome::of(vec![result(1, 3, None)], vec![2], 0.1), None);
        assert_eq!(row.steps, None);
        let table = markdown(std::slice::from_ref(&row), 2);
        assert!(table.contains("| 4 | moving-disc | 20 | orca-fl | - | - |"), "{table}");
        assert!(table.contains("3.0 (1 runs failed)"), "{table}");
        let json = serde_json::to_value(&row).unwrap();
        for key in [
            "experiment",
            "vmax",
            "algorithm",
            "steps",
            "collisions",
            "paper_collisions",
        ] {
            assert!(json.get(key).is_some(), "{key} missing");
        }
        assert!(json["steps"].is_null());
        assert_eq!(
            (json["paper_collisions"].as_u64(), json["in_paper"].as_bool()),
            (Some(5), Some(true))
        );
        assert!(json["paired"].is_null());
        assert_eq!(json["outcome"]["failed_seeds"], serde_json::json!([2]));
    }

    #[test]
    fn algorithms_parse_as_a_list_defaulting_to_the_papers() {
        assert_eq!(parse(&[]).unwrap(), [AlgorithmArg::Orca, AlgorithmArg::OrcaFl]);
        assert_eq!(
            parse(&["--algorithms", "orca-robust,orca,orca-fl-robust"]).unwrap(),
            [AlgorithmArg::OrcaRobust, AlgorithmArg::Orca, AlgorithmArg::OrcaFlRobust]
        );
        assert_eq!(
            parse(&["--algorithms", "orca-fl", "--quick"]).unwrap(),
            [AlgorithmArg::OrcaFl]
        );
        assert!(parse(&["--algorithms", "orca,fast"]).is_err());
    }

    #[test]
    fn the_default_plan_is_the_papers_table_in_its_order() {
        let planned = plan(&[AlgorithmArg::Orca, AlgorithmArg::OrcaFl], SensingArg::Noisy).unwrap();
        assert_eq!(planned.len(), 30);
        assert!(planned.iter().all(|planned| {
            planned.paper.as_ref().is_some_and(|cell| {
                cell.algorithm == planned.config.algorithm
                    && cell.vmax == planned.config.vmax
                    && cell.scenario == planned.config.scenario
            })
        }));
        let order: Vec<(u8, f32, AlgorithmArg)> = planned
            .iter()
            .take(4)
            .map(|planned| (planned.experiment, planned.config.vmax, planned.config.algorithm))
            .collect();
        assert_eq!(
            order,
            [
                (1, 10.0, AlgorithmArg::Orca),
                (1, 10.0, AlgorithmArg::OrcaFl),
                (1, 20.0, AlgorithmArg::Orca),
                (1, 20.0, AlgorithmArg::OrcaFl)
            ]
        );
        assert_eq!(planned[29].experiment, 5);
    }

    #[test]
    fn a_row_for_orca_robust_has_no_paper_numbers() {
        let planned = plan(&[AlgorithmArg::Orca, AlgorithmArg::OrcaRobust], SensingArg::Noisy).unwrap();
        assert_eq!(planned.len(), 30);
        for pair in planned.chunks(2) {
            assert_eq!(
                (pair[0].config.algorithm, pair[1].config.algorithm),
                (AlgorithmArg::Orca, AlgorithmArg::OrcaRobust)
            );
            assert!(pair[0].paper.is_some() && pair[1].paper.is_none());
            assert_eq!(
                (&pair[0].config.scenario, pair[0].config.vmax),
                (&pair[1].config.scenario, pair[1].config.vmax)
            );
        }
        let blocks: Vec<&Planned> = planned
            .iter()
            .filter(|planned| planned.config.scenario == "blocks" && planned.config.vmax == 10.0)
            .collect();
        let baseline = Outcome::of(
            vec![result(1, 3, None), result(2, 5, None), result(3, 4, None)],
            vec![],
            0.1,
        );
        let arm = Outcome::of(
            vec![result(1, 1, None), result(2, 2, None), result(3, 2, None)],
            vec![],
            0.1,
        );
        let paired = Paired::of("blocks", 10.0, ("orca", &baseline), ("orca-robust", &arm));
        let rows = [
            Row::new(blocks[0], baseline, None),
            Row::new(blocks[1], arm, Some(paired)),
        ];
        let robust = &rows[1];
        assert_eq!((robust.algorithm.as_str(), robust.in_paper), ("orca-robust", false));
        assert_eq!(
            (robust.paper_steps, robust.paper_elapsed_s, robust.paper_collisions),
            (None, None, None)
        );
        let json = serde_json::to_value(robust).unwrap();
        for key in ["paper_steps", "paper_elapsed_s", "paper_collisions"] {
            assert!(json[key].is_null(), "{key}: {json}");
        }
        assert_eq!(json["paired"]["baseline"], "orca");
        assert_eq!(json["paired"]["pairs"], 3);
        let table = markdown(&rows, 3);
        assert!(table.contains("| 2 | blocks | 10 | orca | - | 313 |"), "{table}");
        assert!(
            table.contains("| 2 | blocks | 10 | orca-robust | - | - | - |"),
            "{table}"
        );
        assert!(table.contains(" | 98 | "), "{table}");
        assert!(
            table.contains("paper columns: - for an algorithm the paper did not run."),
            "{table}"
        );
        let second = table
            .split("| scenario | vmax | arm - baseline |")
            .nth(1)
            .expect("the paired table");
        assert!(
            second.contains("| blocks | 10 | orca-robust - orca | 3 | -2.33 ± 1.43 | yes |"),
            "{table}"
        );
    }
}
