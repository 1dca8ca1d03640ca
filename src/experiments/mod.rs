//! Experiments made of many swarm runs: the paper's Table III (`swarm table`) and collisions
//! against speed (`swarm sweep`). Each configuration runs as the multi-process swarm once per
//! seed of the sensing noise; the reports are summarised over the seeds.

pub mod paper;
pub mod stats;
pub mod sweep;
pub mod table;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Args;

use serde::{Deserialize, Serialize};

use crate::launch::{self, Launch, LaunchError};
use crate::options::{AlgorithmArg, ArgsError, LinkArgs, OutputArgs, RunArgs, SensingArg, TransportKind};
use stats::Summary;

/// One configuration: a scenario, a speed, an algorithm and how its robots sense.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// A built-in scenario name or a .toml path.
    pub scenario: String,
    /// Speed limit and preferred speed (m/s).
    pub vmax: f32,
    /// The controller.
    pub algorithm: AlgorithmArg,
    /// How the robots sense.
    pub sensing: SensingArg,
}

impl Config {
    /// The arm it belongs to, by name: its algorithm, and its sensing too when an experiment
    /// compares several (`orca-fl-robust lidar`).
    pub fn arm(&self, with_sensing: bool) -> String {
        if with_sensing {
            format!("{} {}", algorithm_name(self.algorithm), self.sensing.mode().name())
        } else {
            algorithm_name(self.algorithm).to_string()
        }
    }
}

/// The most runs per configuration: more is a mistake, not an experiment.
pub const MAX_SEEDS: u64 = 10_000;

/// The flags `swarm table` and `swarm sweep` share.
#[derive(Args, Clone, Debug)]
pub struct BatchArgs {
    /// Runs per configuration, one per seed of the sensing noise: seeds 1..=K (default: 10
    /// for `table`, 5 for `sweep`).
    #[arg(long)]
    pub seeds: Option<u64>,
    /// Stop each run after this many steps at the latest (a short check: the numbers are then
    /// not the experiment's).
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// The transport of the runs.
    #[arg(long, value_enum, default_value_t = TransportKind::Ipc)]
    pub transport: TransportKind,
    /// `noisy` (the scenario's sensing noise), `ideal` (none: the seeds then differ only
    /// where the scenario has radio loss) or `lidar` (odometry and scans); `swarm sweep` takes
    /// a list, each an arm of every algorithm (`ideal,lidar`), paired with the first.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "noisy")]
    pub sensing: Vec<SensingArg>,
    /// `straight` at the goal or along `planned` paths, instead of each scenario's
    /// `[planner] route`.
    #[arg(long, value_enum)]
    pub route: Option<crate::options::RouteArg>,
    /// Overlaps shallower than this are contact, not collision (m; the observer's default
    /// 0.0001 otherwise).
    #[arg(long, allow_negative_numbers = true)]
    pub contact_tolerance: Option<f32>,
    /// Write the table as Markdown here too.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write the results as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// The controllers of the orca-fl-tuned arm: a directory `swarm tune` wrote (its
    /// flc1.fis, flc2.fis and tuning.json, which names the preset they were tuned in).
    #[arg(long)]
    pub tuned: Option<PathBuf>,
}

/// The tuned controllers of the orca-fl-tuned arm.
#[derive(Clone, Debug, PartialEq)]
pub struct Tuned {
    /// Their .fis files.
    pub flc1: PathBuf,
    pub flc2: PathBuf,
    /// The preset they were tuned in.
    pub base: AlgorithmArg,
}

impl Tuned {
    /// What `swarm tune` wrote into `dir`, checked: the files parse, the preset is ORCA-FL's.
    pub fn load(dir: &Path) -> Result<Tuned, ExperimentError> {
        let bad = |why: String| ExperimentError::Tuned {
            path: dir.to_path_buf(),
            why,
        };
        let made = dir.join("tuning.json");
        let text = std::fs::read_to_string(&made).map_err(|error| bad(format!("{}: {error}", made.display())))?;
        let made: serde_json::Value =
            serde_json::from_str(&text).map_err(|error| bad(format!("tuning.json: {error}")))?;
        let base = match made["configuration"]["base"].as_str() {
            Some("orca-fl") => AlgorithmArg::OrcaFl,
            Some("orca-fl-robust") => AlgorithmArg::OrcaFlRobust,
            other => {
                return Err(bad(format!(
                    "tuning.json names no ORCA-FL preset as its base: {other:?}"
                )));
            }
        };
        let tuned = Tuned {
            flc1: dir.join("flc1.fis"),
            flc2: dir.join("flc2.fis"),
            base,
        };
        for path in [&tuned.flc1, &tuned.flc2] {
            let text = agent::controllers::read_fis(&path.to_string_lossy()).map_err(|error| bad(error.to_string()))?;
            agent::fuzzy::fis_file::parse(&text).map_err(|error| bad(format!("{}: {error}", path.display())))?;
        }
        Ok(tuned)
    }
}

impl BatchArgs {
    /// Prints the Markdown table (with a line on the sensing when ideal, and one on what did
    /// not run if interrupted) and writes it and the JSON of `results` where asked.
    pub fn write(
        &self,
        mut markdown: String,
        results: &impl Serialize,
        finished: &Finished,
    ) -> Result<(), ExperimentError> {
        if self.sensing == [SensingArg::Ideal] {
            markdown.push_str("Ideal sensing: no noise.\n");
        } else if self.sensing == [SensingArg::Lidar] {
            markdown.push_str("LIDAR sensing: every robot localises itself by odometry and scans.\n");
        }
        if let Some(dir) = &self.tuned {
            markdown.push_str(&format!("orca-fl-tuned: the controllers in {}.\n", dir.display()));
        }
        if finished.interrupted {
            markdown.push_str(&format!(
                "Interrupted: {} of {} configurations ran; the others are missing.\n",
                finished.outcomes.len(),
                finished.configurations
            ));
        }
        print!("{markdown}");
        if let Some(path) = &self.out {
            std::fs::write(path, &markdown).map_err(|source| ExperimentError::Write {
                path: path.clone(),
                source,
            })?;
        }
        if let Some(path) = &self.json {
            let json = serde_json::to_string_pretty(results)?;
            std::fs::write(path, json + "\n").map_err(|source| ExperimentError::Write {
                path: path.clone(),
                source,
            })?;
        }
        Ok(())
    }
}

/// What [`Batch::run_all`] finished: an outcome per configuration, in order; fewer than the
/// configurations if it was interrupted.
#[derive(Clone, Debug)]
pub struct Finished {
    /// One per configuration that ran over all its seeds.
    pub outcomes: Vec<Outcome>,
    /// Whether Ctrl-C (or SIGTERM) stopped it before the last configuration.
    pub interrupted: bool,
    /// How many configurations there were.
    pub configurations: usize,
}

impl Finished {
    /// The outcomes, or after an interruption the error to end with (once what ran is
    /// written).
    pub fn into_result(self) -> Result<Vec<Outcome>, ExperimentError> {
        if self.interrupted {
            return Err(ExperimentError::Interrupted {
                ran: self.outcomes.len(),
                of: self.configurations,
            });
        }
        Ok(self.outcomes)
    }
}

/// The exit of `swarm table` or `swarm sweep`: 0 when every run gave a report.
pub fn exit_code(command: &str, result: Result<Vec<Outcome>, ExperimentError>) -> ExitCode {
    match result {
        Ok(outcomes) => {
            let failed: usize = outcomes.iter().map(|outcome| outcome.runs_failed).sum();
            if failed == 0 {
                ExitCode::SUCCESS
            } else {
                eprintln!("swarm {command}: {failed} runs failed (see runs_failed)");
                ExitCode::FAILURE
            }
        }
        Err(error) => {
            eprintln!("swarm {command}: {error}");
            ExitCode::FAILURE
        }
    }
}

/// What every run of an experiment shares.
#[derive(Clone, Debug)]
pub struct Batch {
    /// The seeds of the sensing noise, one run each.
    pub seeds: Vec<u64>,
    /// Stop each run after this many steps at the latest, instead of the scenario's.
    pub max_steps: Option<u64>,
    /// The transport.
    pub transport: TransportKind,
    /// The route, instead of the scenario's.
    pub route: Option<crate::options::RouteArg>,
    /// How the observer counts (the report path is set per run).
    pub observer: OutputArgs,
    /// Where the runs' reports are written while they are read.
    pub scratch: PathBuf,
    /// The orca-fl-tuned arm's controllers, if given.
    pub tuned: Option<Tuned>,
}

impl Batch {
    /// A batch of `args` over seeds `1..=seeds`, with a scratch directory of its own.
    pub fn new(args: &BatchArgs, seeds: u64) -> Result<Batch, ExperimentError> {
        if !(1..=MAX_SEEDS).contains(&seeds) {
            return Err(ExperimentError::Seeds(seeds));
        }
        let observer = OutputArgs {
            contact_tolerance: args.contact_tolerance,
            ..OutputArgs::default()
        };
        observer.settings()?;
        let tuned = args.tuned.as_deref().map(Tuned::load).transpose()?;
        let scratch = std::env::temp_dir().join(format!("orca-swarm-{}", launch::fresh_run_id().as_str()));
        std::fs::create_dir_all(&scratch).map_err(|source| ExperimentError::Write {
            path: scratch.clone(),
            source,
        })?;
        Ok(Batch {
            seeds: (1..=seeds).collect(),
            max_steps: args.max_steps,
            transport: args.transport,
            route: args.route,
            observer,
            scratch,
            tuned,
        })
    }

    /// Runs every configuration over the seeds, showing progress; stops at Ctrl-C, keeping
    /// the configurations that ran over all their seeds. Every scenario is loaded first, so
    /// that a bad one is an error before any run.
    pub fn run_all(&self, configs: &[Config]) -> Result<Finished, ExperimentError> {
        if self.tuned.is_none()
            && configs
                .iter()
                .any(|config| config.algorithm == AlgorithmArg::OrcaFlTuned)
        {
            return Err(ExperimentError::TunedWithoutDirectory);
        }
        let mut time_steps = Vec::new();
        for config in configs {
            let scenario =
                world::scenario::Scenario::load(&config.scenario).map_err(|source| ExperimentError::Scenario {
                    scenario: config.scenario.clone(),
                    source,
                })?;
            time_steps.push(scenario.dt);
        }
        let bar = progress(configs.len() as u64 * self.seeds.len() as u64);
        let mut outcomes = Vec::new();
        let mut interrupted = false;
        'configs: for (config, dt) in configs.iter().zip(time_steps) {
            let label = format!("{} {} m/s {}", config.scenario, config.vmax, config.arm(true));
            if let Some(bar) = &bar {
                bar.set_message(label.clone());
            }
            let mut results = Vec::new();
            let mut failed_seeds = Vec::new();
            for &seed in &self.seeds {
                match run_once(config, seed, self) {
                    Ok(result) => results.push(result),
                    Err(RunError::Interrupted) => {
                        interrupted = true;
                        break 'configs;
                    }
                    Err(error) => {
                        tracing::error!("{label}, seed {seed}: {error}");
                        failed_seeds.push(seed);
                    }
                }
                if let Some(bar) = &bar {
                    bar.inc(1);
                }
            }
            let outcome = Outcome::of(results, failed_seeds, dt);
            if bar.is_none() {
                eprintln!("{label}: {} collisions", outcome.collisions.display(1));
            }
            outcomes.push(outcome);
        }
        if let Some(bar) = &bar {
            bar.finish_and_clear();
        }
        Ok(Finished {
            outcomes,
            interrupted,
            configurations: configs.len(),
        })
    }
}

impl Drop for Batch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.scratch);
    }
}

/// What a run's report says that experiments summarise (a part of the observer's JSON).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
pub struct RunResult {
    /// The seed of the run.
    #[serde(default)]
    pub seed: u64,
    /// Robots in the scenario.
    pub robots: usize,
    /// Steps taken.
    pub steps: u64,
    /// Simulated time (s).
    pub sim_time_s: f32,
    /// Wall-clock time of the run (s).
    pub wall_time_s: f64,
    /// Collision events.
    pub collisions: CollisionCount,
    /// Robots that arrived at some step.
    pub arrived: usize,
    /// The first step at which every live robot had arrived at once.
    pub all_arrived_step: Option<u64>,
    /// Robots oscillating at their goals.
    pub oscillating: usize,
    /// Deadlocks (stretches of a robot stuck away from its goal).
    #[serde(default)]
    pub deadlocks: usize,
    /// Share of the robots at their goals at the end, never lost.
    #[serde(default)]
    pub success_rate: f64,
    /// Mean time to goal of the robots that arrived (s).
    #[serde(default)]
    pub mean_time_to_goal_s: Option<f64>,
    /// Mean distance travelled per robot (m).
    #[serde(default)]
    pub mean_path_length: f64,
    /// Smallest surface distance of two robots (m).
    #[serde(default)]
    pub min_separation: Option<f64>,
    /// Robot-seconds within the comfort distance of a mover.
    #[serde(default)]
    pub discomfort_s: f64,
    /// The root mean square of the robots' position errors (m).
    #[serde(default)]
    pub localization_rms: Option<f64>,
    /// Highest robot speed (m/s).
    pub max_speed_seen: f32,
    /// Highest acceleration (m/s²).
    pub max_accel_seen: f32,
    /// Robots lost.
    pub lost: usize,
    /// Collision events by cause.
    #[serde(default)]
    pub collision_causes: observer::causes::CauseCounts,
    /// Pairs overlapping at a tick, summed over the ticks (another way to count collisions:
    /// one that grows with how long each lasted).
    #[serde(default)]
    pub overlap_ticks: observer::metrics::OverlapTicks,
}

/// The collision counts of a report.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
pub struct CollisionCount {
    /// Robot pairs.
    pub robot_robot: u64,
    /// Robots and obstacles, movers included.
    pub robot_obstacle: u64,
    /// Both.
    pub total: u64,
}

/// Why a run of an experiment gave no result.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The swarm could not run.
    #[error("the run failed: {0}")]
    Launch(#[from] LaunchError),
    /// The report could not be read.
    #[error("no usable report: {}: {source}", path.display())]
    ReportMissing { path: PathBuf, source: std::io::Error },
    /// The report is not the observer's JSON.
    #[error("no usable report: {}: {source}", path.display())]
    ReportInvalid { path: PathBuf, source: serde_json::Error },
    /// The observer missed ticks: the report's counts leave them out.
    #[error("incomplete report: {}: the observer missed {missed} ticks", path.display())]
    Incomplete { path: PathBuf, missed: u64 },
    /// Ctrl-C or SIGTERM.
    #[error("interrupted")]
    Interrupted,
}

/// Why an experiment (`swarm table`, `swarm sweep`) could not run, or ended early.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// An argument is wrong.
    #[error(transparent)]
    Args(#[from] ArgsError),
    /// `--seeds` out of bounds.
    #[error("--seeds must be between 1 and {MAX_SEEDS}, not {0}")]
    Seeds(u64),
    /// `--algorithms` names none.
    #[error("no algorithms")]
    NoAlgorithms,
    /// `--algorithms` names one twice.
    #[error("--algorithms: {} is listed twice", .0.name())]
    AlgorithmTwice(AlgorithmArg),
    /// `--sensing` names one twice, or none.
    #[error("--sensing: {0}")]
    Sensing(&'static str),
    /// `swarm table` given other than one `--sensing`.
    #[error("swarm table runs one --sensing, not {0} (compare several with swarm sweep)")]
    TableSensing(usize),
    /// `--vmax` is not a list or range of speeds.
    #[error("{0}")]
    Speeds(#[from] sweep::SpeedsError),
    /// A configuration's scenario does not load.
    #[error("scenario {scenario}: {source}")]
    Scenario {
        scenario: String,
        source: world::scenario::LoadError,
    },
    /// An output could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Write { path: PathBuf, source: std::io::Error },
    /// The results would not serialise.
    #[error("the results as JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// The paper's table, built in, does not parse.
    #[error("paper_table3.csv line {line}: {what}")]
    PaperTable { line: usize, what: &'static str },
    /// The plot has no font.
    #[error(transparent)]
    Font(#[from] observer::plot::FontError),
    /// Every run failed: nothing to plot.
    #[error("no run gave a report: nothing to plot")]
    NothingToPlot,
    /// The plot could not be drawn.
    #[error("cannot draw {}: {source}", path.display())]
    Draw {
        path: PathBuf,
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// `--tuned` does not hold what `swarm tune` writes.
    #[error("--tuned {}: {why}", path.display())]
    Tuned { path: PathBuf, why: String },
    /// The orca-fl-tuned arm without `--tuned`.
    #[error("the orca-fl-tuned arm runs the controllers of --tuned DIR (what `swarm tune --out DIR` wrote): give it")]
    TunedWithoutDirectory,
    /// Ctrl-C or SIGTERM stopped it (what ran is written).
    #[error("interrupted after {ran} of {of} configurations (what ran is written)")]
    Interrupted { ran: usize, of: usize },
}

/// Runs `config` once as the multi-process swarm, with `seed`, and reads its report. A run
/// that fails is tried once more (a fresh run id), so that one bad start does not leave a hole.
pub fn run_once(config: &Config, seed: u64, batch: &Batch) -> Result<RunResult, RunError> {
    let mut last = None;
    for _attempt in 0..2 {
        if launch::interrupted() {
            return Err(RunError::Interrupted);
        }
        match try_run(config, seed, batch) {
            Ok(result) => return Ok(result),
            Err(RunError::Interrupted) => return Err(RunError::Interrupted),
            Err(error) => {
                tracing::warn!(
                    "{} at {} m/s, {:?}, seed {seed}: {error}",
                    config.scenario,
                    config.vmax,
                    config.algorithm
                );
                last = Some(error);
            }
        }
    }
    Err(last.unwrap_or(RunError::Interrupted))
}

/// The run of `config` with `seed`: the orca-fl-tuned arm as its preset with the tuned files.
fn run_args(config: &Config, seed: u64, batch: &Batch) -> RunArgs {
    let mut run = RunArgs {
        algorithm: config.algorithm,
        vmax: Some(config.vmax),
        seed: Some(seed),
        max_steps: batch.max_steps,
        sensing: config.sensing,
        route: batch.route,
        ..RunArgs::new(&config.scenario)
    };
    if config.algorithm == AlgorithmArg::OrcaFlTuned
        && let Some(tuned) = &batch.tuned
    {
        run.algorithm = tuned.base;
        run.flc1 = Some(tuned.flc1.clone());
        run.flc2 = Some(tuned.flc2.clone());
    }
    run
}

fn try_run(config: &Config, seed: u64, batch: &Batch) -> Result<RunResult, RunError> {
    let run_id = launch::fresh_run_id();
    let report = batch.scratch.join(format!("{}.json", run_id.as_str()));
    let options = Launch {
        run: run_args(config, seed, batch),
        link: LinkArgs::local(run_id.as_str(), batch.transport),
        outputs: OutputArgs {
            report: Some(report.clone()),
            ..batch.observer.clone()
        },
        quiet: true,
        bridge: false,
    };
    let ended = launch::launch(&options);
    if launch::interrupted() {
        return Err(RunError::Interrupted);
    }
    let ended = ended?;
    if !ended.failed_agents.is_empty() {
        tracing::warn!("agents {:?} ended abnormally", ended.failed_agents);
    }
    let result = read_report(&report, seed);
    let _ = std::fs::remove_file(&report);
    result
}

/// Reads the part of a run's JSON report that experiments use.
pub fn read_report(path: &Path, seed: u64) -> Result<RunResult, RunError> {
    let text = std::fs::read_to_string(path).map_err(|source| RunError::ReportMissing {
        path: path.to_path_buf(),
        source,
    })?;
    let invalid = |source| RunError::ReportInvalid {
        path: path.to_path_buf(),
        source,
    };
    let mut result: RunResult = serde_json::from_str(&text).map_err(invalid)?;
    // Ticks whose Truth never reached the observer are missing from every count: such a run
    // is no measurement (run_once runs it again).
    let completeness: Completeness = serde_json::from_str(&text).map_err(invalid)?;
    if completeness.missed_truths > 0 {
        return Err(RunError::Incomplete {
            path: path.to_path_buf(),
            missed: completeness.missed_truths,
        });
    }
    result.seed = seed;
    Ok(result)
}

/// Whether a report covers every tick.
#[derive(Deserialize)]
struct Completeness {
    /// Ticks whose Truth the observer missed (absent in reports from before it was counted).
    #[serde(default)]
    missed_truths: u64,
}

/// A configuration summarised over its seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Outcome {
    /// Robots in the scenario.
    pub robots: usize,
    /// Runs that gave a report.
    pub runs: usize,
    /// Runs that failed twice (no report).
    pub runs_failed: usize,
    /// The seeds of those runs.
    pub failed_seeds: Vec<u64>,
    /// Runs in which every robot arrived.
    pub runs_all_arrived: usize,
    /// Steps until every robot had arrived, over the runs where they did; `None` when in no
    /// run they did (the paper's "-").
    pub steps: Option<Summary>,
    /// Simulated time until then (s).
    pub sim_time_s: Option<f64>,
    /// Wall-clock time of a run (s), every run.
    pub wall_time_s: Summary,
    /// Collision events per run.
    pub collisions: Summary,
    /// Robot-robot collision events per run.
    pub robot_robot: Summary,
    /// Robots that arrived, per run.
    pub arrived: Summary,
    /// Robots oscillating at their goals, per run.
    pub oscillating: Summary,
    /// Deadlocks per run.
    pub deadlocks: Summary,
    /// Success rate per run (CrowdNav's metrics, these five).
    pub success_rate: Summary,
    /// Mean time to goal per run, over the runs where some robot arrived (s).
    pub time_to_goal_s: Option<Summary>,
    /// Mean path length per run (m).
    pub path_length: Summary,
    /// The smallest robot-robot gap per run (m), over the runs with two robots or more.
    pub min_separation: Option<Summary>,
    /// Discomfort per run (robot-s).
    pub discomfort_s: Summary,
    /// The robots' position error per run (m, RMS over its robot-ticks), over the runs that
    /// had one.
    pub localization_rms: Option<Summary>,
    /// Robots lost, per run.
    pub lost: Summary,
    /// Highest robot speed in any run (m/s).
    pub max_speed_seen: f32,
    /// Highest acceleration in any run (m/s²).
    pub max_accel_seen: f32,
    /// Each run that gave a report, with its seed.
    pub per_seed: Vec<RunResult>,
    /// Collision events by cause, summed over the runs.
    pub collision_causes: observer::causes::CauseCounts,
}

/// The summary of what `pick` gives, over the results that have it.
fn some_of(results: &[RunResult], pick: &dyn Fn(&RunResult) -> Option<f64>) -> Option<Summary> {
    let values: Vec<f64> = results.iter().filter_map(pick).collect();
    (!values.is_empty()).then(|| Summary::of(&values))
}

impl Outcome {
    /// ` (N runs failed)`, or nothing when none did: for the Markdown tables.
    pub fn failed_note(&self) -> String {
        if self.runs_failed > 0 {
            format!(" ({} runs failed)", self.runs_failed)
        } else {
            String::new()
        }
    }

    /// The summary of `results` (the runs that gave a report), with the seeds of the runs that
    /// did not.
    pub fn of(results: Vec<RunResult>, failed_seeds: Vec<u64>, dt: f32) -> Outcome {
        let values = |pick: &dyn Fn(&RunResult) -> f64| Summary::of(&results.iter().map(pick).collect::<Vec<_>>());
        let arrival_steps: Vec<f64> = results
            .iter()
            .filter_map(|result| result.all_arrived_step.map(|step| step as f64))
            .collect();
        let steps = (!arrival_steps.is_empty()).then(|| Summary::of(&arrival_steps));
        Outcome {
            robots: results.first().map_or(0, |result| result.robots),
            runs: results.len(),
            runs_failed: failed_seeds.len(),
            failed_seeds,
            runs_all_arrived: arrival_steps.len(),
            sim_time_s: steps.map(|steps| steps.mean * f64::from(dt)),
            steps,
            wall_time_s: values(&|result| result.wall_time_s),
            collisions: values(&|result| result.collisions.total as f64),
            robot_robot: values(&|result| result.collisions.robot_robot as f64),
            arrived: values(&|result| result.arrived as f64),
            oscillating: values(&|result| result.oscillating as f64),
            deadlocks: values(&|result| result.deadlocks as f64),
            success_rate: values(&|result| result.success_rate),
            time_to_goal_s: some_of(&results, &|result| result.mean_time_to_goal_s),
            path_length: values(&|result| result.mean_path_length),
            min_separation: some_of(&results, &|result| result.min_separation),
            discomfort_s: values(&|result| result.discomfort_s),
            localization_rms: some_of(&results, &|result| result.localization_rms),
            lost: values(&|result| result.lost as f64),
            max_speed_seen: results.iter().map(|result| result.max_speed_seen).fold(0.0, f32::max),
            max_accel_seen: results.iter().map(|result| result.max_accel_seen).fold(0.0, f32::max),
            collision_causes: results
                .iter()
                .fold(observer::causes::CauseCounts::default(), |mut sum, result| {
                    sum.add(&result.collision_causes);
                    sum
                }),
            per_seed: results,
        }
    }

    /// Collision events of each run that gave a report, by seed.
    pub fn collisions_by_seed(&self) -> BTreeMap<u64, f64> {
        self.per_seed
            .iter()
            .map(|result| (result.seed, result.collisions.total as f64))
            .collect()
    }

    /// The step at which every robot had arrived, by seed, for the runs where they did.
    pub fn arrival_steps_by_seed(&self) -> BTreeMap<u64, f64> {
        self.per_seed
            .iter()
            .filter_map(|result| result.all_arrived_step.map(|step| (result.seed, step as f64)))
            .collect()
    }
}

/// One algorithm against the baseline (the first of `--algorithms`) in one cell (scenario,
/// vmax), paired over the seeds: for each seed where both runs gave a report, `arm - baseline`.
/// In the JSON it is the `paired` field of the arm's row (table) or point (sweep), `null` for the
/// baseline's own:
///
/// `{"scenario", "vmax", "baseline", "algorithm", "pairs", "seeds", "collisions_difference",
/// "collisions_below_zero", "steps_pairs", "steps_difference"}`, the differences being
/// [`Summary`]s (`{"count", "mean", "ci95", "min", "max"}`, `ci95` Student's t over the pairs).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Paired {
    /// The cell's scenario.
    pub scenario: String,
    /// The cell's speed (m/s).
    pub vmax: f32,
    /// The baseline's name.
    pub baseline: String,
    /// The arm's name.
    pub algorithm: String,
    /// Seeds where both runs gave a report.
    pub pairs: usize,
    /// Those seeds, in order.
    pub seeds: Vec<u64>,
    /// Collision events per run, the arm's minus the baseline's, over the pairs; `null` with none.
    pub collisions_difference: Option<Summary>,
    /// Whether the upper end of its 95% interval is below zero (the arm collides less); `null`
    /// with fewer than two pairs.
    pub collisions_below_zero: Option<bool>,
    /// Seeds where every robot arrived in both runs.
    pub steps_pairs: usize,
    /// Steps until every robot had arrived, the arm's minus the baseline's, over those seeds;
    /// `null` with none.
    pub steps_difference: Option<Summary>,
}

impl Paired {
    /// `arm` against `baseline` (each its name and outcome) in the cell `scenario` at `vmax`.
    pub fn of(scenario: &str, vmax: f32, baseline: (&str, &Outcome), arm: (&str, &Outcome)) -> Paired {
        let (seeds, collisions) =
            stats::paired_differences(&baseline.1.collisions_by_seed(), &arm.1.collisions_by_seed());
        let (_, steps) = stats::paired_differences(&baseline.1.arrival_steps_by_seed(), &arm.1.arrival_steps_by_seed());
        let summary = |values: &[f64]| (!values.is_empty()).then(|| Summary::of(values));
        let collisions_difference = summary(&collisions);
        Paired {
            scenario: scenario.to_string(),
            vmax,
            baseline: baseline.0.to_string(),
            algorithm: arm.0.to_string(),
            pairs: seeds.len(),
            seeds,
            collisions_below_zero: collisions_difference
                .and_then(|difference| difference.ci95.map(|half| difference.mean + half < 0.0)),
            collisions_difference,
            steps_pairs: steps.len(),
            steps_difference: summary(&steps),
        }
    }
}

/// For each configuration that ran (`outcomes[i]` is `configs[i]`'s), its paired difference
/// against its baseline in the same scenario and speed: the first configuration's algorithm,
/// or, for a sensing other than the first configuration's, its own algorithm sensing as that
/// one does. `None` for the first configuration's arm and where the baseline did not run.
/// Arms are named with their sensing when `with_sensing`.
pub fn pair_with_baseline(configs: &[Config], outcomes: &[Outcome], with_sensing: bool) -> Vec<Option<Paired>> {
    let ran: Vec<(&Config, &Outcome)> = configs.iter().zip(outcomes).collect();
    let Some(first) = configs.first() else {
        return Vec::new();
    };
    // An arm of another sensing is paired with its own algorithm sensing as the first does:
    // what the sensing costs; an arm of the first sensing with the first algorithm.
    let baseline_of = |config: &Config| {
        if config.sensing == first.sensing {
            (first.algorithm, first.sensing)
        } else {
            (config.algorithm, first.sensing)
        }
    };
    ran.iter()
        .map(|&(config, outcome)| {
            let baseline = baseline_of(config);
            if (config.algorithm, config.sensing) == baseline {
                return None;
            }
            let &(base_config, base) = ran.iter().find(|(other, _)| {
                (other.algorithm, other.sensing) == baseline
                    && other.scenario == config.scenario
                    && other.vmax == config.vmax
            })?;
            Some(Paired::of(
                &config.scenario,
                config.vmax,
                (&base_config.arm(with_sensing), base),
                (&config.arm(with_sensing), outcome),
            ))
        })
        .collect()
}

/// The paired differences as a Markdown table (with a line on how to read it); nothing when
/// there are none.
pub fn paired_markdown<'a>(paired: impl IntoIterator<Item = &'a Paired>) -> String {
    let mut out = String::new();
    for (index, pair) in paired.into_iter().enumerate() {
        if index == 0 {
            let _ = writeln!(
                out,
                "| scenario | vmax | arm - baseline | pairs | collisions difference (mean ± 95%) | interval below zero |"
            );
            let _ = writeln!(out, "|---|---|---|---|---|---|");
        }
        let below = match pair.collisions_below_zero {
            Some(true) => "yes",
            Some(false) => "no",
            None => "-",
        };
        let _ = writeln!(
            out,
            "| {} | {} | {} - {} | {} | {} | {below} |",
            pair.scenario,
            pair.vmax,
            pair.algorithm,
            pair.baseline,
            pair.pairs,
            pair.collisions_difference
                .map_or_else(|| "-".to_string(), |difference| difference.display(2)),
        );
    }
    if !out.is_empty() {
        let _ = writeln!(
            out,
            "\nPaired by seed: per seed where both runs gave a report, the arm's collisions minus the baseline's; \
             mean ± half the 95% interval (Student's t over the pairs). interval below zero: yes when its upper end \
             is below zero (the arm collides less), - with fewer than two pairs."
        );
    }
    out
}

/// `--algorithms`: at least one, none twice (the first is the baseline of the paired differences).
pub fn check_algorithms(algorithms: &[AlgorithmArg]) -> Result<(), ExperimentError> {
    if algorithms.is_empty() {
        return Err(ExperimentError::NoAlgorithms);
    }
    for (index, algorithm) in algorithms.iter().enumerate() {
        if algorithms[..index].contains(algorithm) {
            return Err(ExperimentError::AlgorithmTwice(*algorithm));
        }
    }
    Ok(())
}

/// `--sensing`'s list: at least one, none twice.
pub fn check_sensings(sensings: &[SensingArg]) -> Result<(), ExperimentError> {
    if sensings.is_empty() {
        return Err(ExperimentError::Sensing("no sensing named"));
    }
    for (index, sensing) in sensings.iter().enumerate() {
        if sensings[..index].contains(sensing) {
            return Err(ExperimentError::Sensing("one named twice"));
        }
    }
    Ok(())
}

/// The algorithm's name on the command line and in the JSON.
pub fn algorithm_name(algorithm: AlgorithmArg) -> &'static str {
    algorithm.name()
}

/// A progress bar over `runs` runs on a terminal, else nothing.
pub fn progress(runs: u64) -> Option<indicatif::ProgressBar> {
    progress_of(runs, "run")
}

/// A progress bar over `count` things called `what` on a terminal, else nothing.
pub fn progress_of(count: u64, what: &str) -> Option<indicatif::ProgressBar> {
    use std::io::IsTerminal;
    std::io::stderr().is_terminal().then(|| {
        let bar = indicatif::ProgressBar::new(count);
        let template = format!("{{elapsed_precise}} [{{bar:40}}] {what} {{pos}}/{{len}} {{msg}} (eta {{eta}})");
        bar.set_style(
            indicatif::ProgressStyle::with_template(&template)
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A run of `seed` with `collisions`, every robot arrived at `arrived` if some.
    pub(crate) fn result(seed: u64, collisions: u64, arrived: Option<u64>) -> RunResult {
        RunResult {
            seed,
            robots: 10,
            steps: arrived.unwrap_or(2000),
            sim_time_s: 0.0,
            wall_time_s: 1.0,
            collisions: CollisionCount {
                robot_robot: collisions,
                robot_obstacle: 0,
                total: collisions,
            },
            arrived: 10,
            all_arrived_step: arrived,
            oscillating: 0,
            deadlocks: 0,
            success_rate: 1.0,
            mean_time_to_goal_s: None,
            mean_path_length: 0.0,
            min_separation: None,
            discomfort_s: 0.0,
            localization_rms: None,
            max_speed_seen: 10.0,
            max_accel_seen: 20.0,
            lost: 0,
            collision_causes: Default::default(),
            overlap_ticks: Default::default(),
        }
    }

    /// A report whose observer missed ticks is no result (its collisions are undercounted);
    /// one that missed none, or says nothing of it, is.
    #[test]
    fn a_report_with_missed_ticks_is_no_result() {
        let dir = std::env::temp_dir().join(format!("orca-swarm-missed-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut report = serde_json::to_value(result(1, 3, Some(100))).unwrap();
        let path = dir.join("report.json");
        std::fs::write(&path, report.to_string()).unwrap();
        assert_eq!(read_report(&path, 7).unwrap().collisions.total, 3);
        report["missed_truths"] = serde_json::json!(0);
        std::fs::write(&path, report.to_string()).unwrap();
        assert!(read_report(&path, 7).is_ok());
        report["missed_truths"] = serde_json::json!(4);
        std::fs::write(&path, report.to_string()).unwrap();
        let outcome = read_report(&path, 7);
        let _ = std::fs::remove_dir_all(&dir);
        assert!(
            matches!(outcome, Err(RunError::Incomplete { missed: 4, .. })),
            "{outcome:?}"
        );
    }

    fn outcome(collisions: &[(u64, u64)], failed_seeds: Vec<u64>) -> Outcome {
        Outcome::of(
            collisions
                .iter()
                .map(|&(seed, count)| result(seed, count, None))
                .collect(),
            failed_seeds,
            0.1,
        )
    }

    #[test]
    fn paired_difference_of_known_values() {
        let baseline = outcome(&[(1, 3), (2, 5), (3, 4)], vec![]);
        let arm = outcome(&[(1, 1), (2, 2), (3, 2)], vec![]);
        let paired = Paired::of(
            "circle",
            20.0,
            (algorithm_name(AlgorithmArg::Orca), &baseline),
            (algorithm_name(AlgorithmArg::OrcaRobust), &arm),
        );
        assert_eq!((paired.pairs, paired.seeds.clone()), (3, vec![1, 2, 3]));
        let difference = paired.collisions_difference.unwrap();
        // Differences -2, -3, -2: mean -7/3; sample variance ((1/3)² + (2/3)² + (1/3)²) / 2 = 1/3,
        // standard error sqrt(1/3 / 3) = 1/3, t(2) = 4.303.
        assert!((difference.mean + 7.0 / 3.0).abs() < 1e-12, "{difference:?}");
        assert!((difference.ci95.unwrap() - 4.303 / 3.0).abs() < 1e-12, "{difference:?}");
        assert_eq!((difference.min, difference.max), (-3.0, -2.0));
        // Upper end -2.333 + 1.434 = -0.899.
        assert_eq!(paired.collisions_below_zero, Some(true));
        assert_eq!(
            (paired.baseline.as_str(), paired.algorithm.as_str()),
            ("orca", "orca-robust")
        );
        assert_eq!((paired.steps_pairs, paired.steps_difference), (0, None));
        let table = paired_markdown([&paired]);
        assert!(table.starts_with(
            "| scenario | vmax | arm - baseline | pairs | collisions difference (mean ± 95%) | interval below zero |\n|---|---|---|---|---|---|\n"
        ));
        assert!(
            table.contains("| circle | 20 | orca-robust - orca | 3 | -2.33 ± 1.43 | yes |"),
            "{table}"
        );
    }

    #[test]
    fn seeds_that_failed_in_one_arm_are_left_out_of_the_pairs() {
        let baseline = outcome(&[(1, 3), (2, 5), (4, 4)], vec![3]);
        let arm = outcome(&[(1, 4), (3, 2), (4, 6)], vec![2]);
        let paired = Paired::of(
            "blocks",
            10.0,
            (algorithm_name(AlgorithmArg::Orca), &baseline),
            (algorithm_name(AlgorithmArg::OrcaFl), &arm),
        );
        assert_eq!(baseline.failed_seeds, [3]);
        assert_eq!(baseline.runs_failed, 1);
        assert_eq!((paired.pairs, paired.seeds.clone()), (2, vec![1, 4]));
        let difference = paired.collisions_difference.unwrap();
        assert_eq!((difference.count, difference.mean), (2, 1.5));
        // Differences 1 and 2: the interval 1.5 ± 12.706 * 0.5 is not below zero.
        assert_eq!(paired.collisions_below_zero, Some(false));
        assert!(paired_markdown([&paired]).contains("| blocks | 10 | orca-fl - orca | 2 | 1.50 ± 6.35 | no |"));
        // One pair: no interval; none: no difference.
        let lone = outcome(&[(2, 9)], vec![1, 3, 4]);
        let one = Paired::of(
            "blocks",
            10.0,
            (algorithm_name(AlgorithmArg::Orca), &baseline),
            (algorithm_name(AlgorithmArg::OrcaFl), &lone),
        );
        assert_eq!((one.pairs, one.collisions_below_zero), (1, None));
        assert!(paired_markdown([&one]).contains("| orca-fl - orca | 1 | 4.00 | - |"));
        let none = Paired::of(
            "blocks",
            10.0,
            (algorithm_name(AlgorithmArg::Orca), &baseline),
            (algorithm_name(AlgorithmArg::OrcaFl), &outcome(&[], vec![1])),
        );
        assert_eq!(
            (none.pairs, none.collisions_difference, none.collisions_below_zero),
            (0, None, None)
        );
        assert!(paired_markdown([&none]).contains("| orca-fl - orca | 0 | - | - |"));
        assert_eq!(paired_markdown([]), "");
    }

    #[test]
    fn steps_are_paired_where_both_arrived() {
        let baseline = Outcome::of(
            vec![result(1, 0, Some(100)), result(2, 0, None), result(3, 0, Some(120))],
            vec![],
            0.1,
        );
        let arm = Outcome::of(
            vec![result(1, 0, Some(90)), result(2, 0, Some(80)), result(3, 0, Some(100))],
            vec![],
            0.1,
        );
        let paired = Paired::of(
            "circle",
            10.0,
            (algorithm_name(AlgorithmArg::Orca), &baseline),
            (algorithm_name(AlgorithmArg::OrcaFl), &arm),
        );
        assert_eq!((paired.pairs, paired.steps_pairs), (3, 2));
        assert_eq!(paired.steps_difference.unwrap().mean, -15.0);
        let difference = paired.collisions_difference.unwrap();
        assert_eq!((difference.mean, difference.ci95), (0.0, Some(0.0)));
        assert_eq!(paired.collisions_below_zero, Some(false));
    }

    #[test]
    fn an_arm_of_another_sensing_is_paired_with_its_algorithm_sensing_as_the_first() {
        let config = |algorithm, sensing| Config {
            scenario: "maze".into(),
            vmax: 2.0,
            algorithm,
            sensing,
        };
        let configs = [
            config(AlgorithmArg::OrcaFlRobust, SensingArg::Ideal),
            config(AlgorithmArg::OrcaRobust, SensingArg::Ideal),
            config(AlgorithmArg::OrcaFlRobust, SensingArg::Lidar),
            config(AlgorithmArg::OrcaRobust, SensingArg::Lidar),
        ];
        let outcomes: Vec<Outcome> = (0..4).map(|index| outcome(&[(1, index), (2, index)], vec![])).collect();
        let paired = pair_with_baseline(&configs, &outcomes, true);
        let names: Vec<Option<(String, String)>> = paired
            .iter()
            .map(|pair| {
                pair.as_ref()
                    .map(|pair| (pair.algorithm.clone(), pair.baseline.clone()))
            })
            .collect();
        let pair = |arm: &str, baseline: &str| Some((arm.to_string(), baseline.to_string()));
        assert_eq!(
            names,
            [
                None,
                pair("orca-robust ideal", "orca-fl-robust ideal"),
                pair("orca-fl-robust lidar", "orca-fl-robust ideal"),
                pair("orca-robust lidar", "orca-robust ideal"),
            ]
        );
        // orca-robust lidar (3 a run) against orca-robust ideal (1 a run).
        assert_eq!(paired[3].as_ref().unwrap().collisions_difference.unwrap().mean, 2.0);
    }

    #[test]
    fn every_arm_is_paired_with_the_first_algorithm_in_its_cell() {
        let config = |vmax, algorithm| Config {
            scenario: "circle".into(),
            vmax,
            algorithm,
            sensing: SensingArg::Noisy,
        };
        let algorithms = [AlgorithmArg::OrcaFl, AlgorithmArg::Orca, AlgorithmArg::OrcaRobust];
        let configs: Vec<Config> = [10.0, 20.0]
            .into_iter()
            .flat_map(|vmax| algorithms.map(|algorithm| config(vmax, algorithm)))
            .collect();
        // Interrupted: the second cell's baseline and one arm ran.
        let outcomes: Vec<Outcome> = (0..5)
            .map(|index| outcome(&[(1, index), (2, 2 * index)], vec![]))
            .collect();
        let paired = pair_with_baseline(&configs, &outcomes, false);
        assert_eq!(paired.len(), 5);
        assert!(paired[0].is_none() && paired[3].is_none());
        let robust_10 = paired[2].as_ref().unwrap();
        assert_eq!(
            (
                robust_10.vmax,
                robust_10.baseline.as_str(),
                robust_10.algorithm.as_str()
            ),
            (10.0, "orca-fl", "orca-robust")
        );
        // Seed 1: 2 - 0, seed 2: 4 - 0.
        assert_eq!(robust_10.collisions_difference.unwrap().mean, 3.0);
        let orca_20 = paired[4].as_ref().unwrap();
        assert_eq!((orca_20.vmax, orca_20.algorithm.as_str()), (20.0, "orca"));
        // Seed 1: 4 - 3, seed 2: 8 - 6.
        assert_eq!(orca_20.collisions_difference.unwrap().mean, 1.5);
        let json = serde_json::to_value(orca_20).unwrap();
        for key in [
            "scenario",
            "vmax",
            "baseline",
            "algorithm",
            "pairs",
            "seeds",
            "collisions_difference",
            "collisions_below_zero",
        ] {
            assert!(json.get(key).is_some(), "{key} missing");
        }
        assert!(json["collisions_difference"]["mean"].is_number() && json["collisions_difference"]["ci95"].is_number());
    }

    #[test]
    fn algorithms_must_be_distinct_and_some() {
        assert!(check_algorithms(&[AlgorithmArg::Orca, AlgorithmArg::OrcaFlRobust]).is_ok());
        assert!(check_algorithms(&[]).is_err());
        let twice = check_algorithms(&[AlgorithmArg::Orca, AlgorithmArg::OrcaFl, AlgorithmArg::Orca])
            .unwrap_err()
            .to_string();
        assert!(twice.contains("orca is listed twice"), "{twice}");
    }
}
