//! `swarm tune`: ORCA-FL's controllers tuned by a genetic algorithm ([`agent::tuning`]), each
//! genome judged by whole swarm runs stepped in this process ([`crate::stepped`]: the roles'
//! own state machines, sensing noise and all) on the training scenarios (or, with
//! `--fitness monte-carlo`, by [`agent::encounters`]), and the best of each generation judged
//! again on test scenarios and seeds it never saw; or learned by the robots themselves
//! ([`fql`]).
//!
//! A genome's cost is lexicographic: first its collisions, each weighted by how long the
//! pair stayed overlapping (1 per collision and 0.1 per tick of overlap: a deeper overlap takes
//! longer to leave, and the observer reports no depth), then, below 0.1 in all, the time the
//! runs took until every robot had arrived (1 for a run where some never did). The output is
//! the best genome's FLC1 and FLC2 as .fis files, a JSON of how they were made, and the
//! learning curve; after each generation the state is saved (`checkpoint.json`), and a tune
//! started again with the same configuration and `--out` goes on from there.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use agent::fuzzy::{Fis, fis_file};
use agent::tuning::{self, Breeding, Genome, OutputTerms};
use clap::{Args, ValueEnum};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::options::{AlgorithmArg, RunArgs};
use crate::threads;

pub mod fql;

/// How the controllers are tuned.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// A genetic algorithm over the membership functions and the rules' consequents.
    Ga,
    /// Fuzzy Q-learning of the rules' consequents, each robot learning as it decides.
    Fql,
}

/// Where a genome's training cost comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Fitness {
    /// Swarm runs of the training scenarios.
    #[default]
    Runs,
    /// The paper's Monte Carlo simulation of Ornstein-Uhlenbeck inputs: one robot of each
    /// training scenario crossing a neighbour whose velocity is such a process
    /// ([`agent::encounters`]). The test is judged by runs all the same.
    MonteCarlo,
}

/// `swarm tune`.
#[derive(Args, Clone, Debug)]
pub struct TuneCommand {
    /// How: `ga` (a genetic algorithm) or `fql` (fuzzy Q-learning).
    #[arg(long, value_enum, default_value_t = Method::Ga)]
    pub method: Method,
    /// ga: where the training cost comes from: `runs` or `monte-carlo`.
    #[arg(long, value_enum, default_value_t = Fitness::Runs)]
    pub fitness: Fitness,
    /// ga with --fitness monte-carlo: encounters per training scenario, speed and seed
    /// (default 50).
    #[arg(long)]
    pub encounters: Option<usize>,
    /// fql: rounds of episodes (default 30; 3 with --quick). A round runs every training
    /// scenario at every speed once, side by side, from the same tables.
    #[arg(long)]
    pub episodes: Option<usize>,
    /// fql: each robot learns its own table (`per-robot`), or all share one (`shared`).
    #[arg(long, value_enum, default_value_t = fql::Tables::PerRobot)]
    pub tables: fql::Tables,
    /// fql: the step size of the q-values (default 0.02).
    #[arg(long)]
    pub alpha: Option<f64>,
    /// fql: which controllers learn: `both`, `flc1` or `flc2`.
    #[arg(long, value_enum, default_value_t = fql::Learn::Both)]
    pub learn: fql::Learn,
    /// fql: the chance of exploring at the first round (default 0.1; it falls to a tenth of
    /// it by round 29).
    #[arg(long)]
    pub epsilon: Option<f64>,
    /// Scenarios to tune on, comma-separated (built-in names or .toml paths).
    #[arg(long, value_delimiter = ',', required = true)]
    pub train: Vec<String>,
    /// Scenarios to judge the tuned controllers on, none of them a training one.
    #[arg(long, value_delimiter = ',', required = true)]
    pub test: Vec<String>,
    /// Seeds of the sensing noise per scenario and speed: 1..=K for training, K+1..=2K for the
    /// test (default 3; 1 with --quick).
    #[arg(long)]
    pub seeds: Option<u64>,
    /// Speed limits to run each scenario at (m/s), comma-separated (default 20,30; 20 with
    /// --quick).
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub vmax: Vec<f32>,
    /// Generations (default 25, the paper's; 3 with --quick).
    #[arg(long)]
    pub generations: Option<usize>,
    /// Genomes per generation (default 200, the paper's; 8 with --quick).
    #[arg(long)]
    pub population: Option<usize>,
    /// The preset the tuned controllers run in: `orca-fl` (the paper's reading) or
    /// `orca-fl-robust`.
    #[arg(long, value_enum, default_value_t = AlgorithmArg::OrcaFl)]
    pub base: AlgorithmArg,
    /// Stop each run after this many steps at the latest (default the scenario's; 400 with
    /// --quick).
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// Seed of the genetic algorithm's draws.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Swarm runs at once (default: the machine's cores).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Where the controllers, the JSON, the learning curve and the checkpoint go.
    #[arg(long, default_value = "tuned")]
    pub out: PathBuf,
    /// A short tune to try the command: the smaller defaults above.
    #[arg(long)]
    pub quick: bool,
}

/// The most genomes, generations or seeds a tune takes: more is a mistake, not a tune.
const LARGEST: u64 = 10_000;

/// The most swarms run at once (each is a thread per robot).
const MAX_WORKERS: usize = 64;

/// Why a tune cannot start or failed.
#[derive(Debug, thiserror::Error)]
pub enum TuneError {
    /// A set of scenarios is empty.
    #[error("--{0} names no scenario")]
    NoScenarios(&'static str),
    /// A scenario is in both sets.
    #[error("{0} is both a training and a test scenario: the test must be unseen")]
    Overlap(String),
    /// A scenario is named twice in one set.
    #[error("{0} is named twice in --{1}")]
    Repeated(String, &'static str),
    /// A scenario does not load, or cannot run as asked.
    #[error("{scenario}: {source}")]
    Scenario {
        scenario: String,
        source: crate::options::ArgsError,
    },
    /// A count is out of its range.
    #[error("{flag} must be at least {least} and at most {LARGEST}, not {value}")]
    Count { flag: &'static str, least: u64, value: u64 },
    /// A speed limit is not a positive number.
    #[error("--vmax {0}: a speed limit must be a positive number")]
    Speed(f32),
    /// A speed limit is named twice (its runs would count twice).
    #[error("--vmax {0} is named twice")]
    SpeedTwice(f32),
    /// `--workers` out of its range.
    #[error("--workers must be between 1 and {MAX_WORKERS}, not {0}")]
    Workers(usize),
    /// The base preset has no controllers to tune.
    #[error("--base {0}: the controllers are tuned in orca-fl or orca-fl-robust")]
    Base(&'static str),
    /// The built-in controllers cannot be tuned (a programming error if it happens).
    #[error(transparent)]
    Template(#[from] tuning::TemplateError),
    /// The checkpoint in `--out` is of another tune.
    #[error(
        "{path}: a checkpoint of another configuration ({what} differs); use another --out, or remove it to start afresh"
    )]
    OtherCheckpoint { path: PathBuf, what: String },
    /// The checkpoint cannot be read.
    #[error("{path}: not a checkpoint of swarm tune: {why}")]
    BadCheckpoint { path: PathBuf, why: String },
    /// A file could not be written.
    #[error("cannot write {path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
    /// A run panicked.
    #[error("a run panicked: {0}")]
    Panicked(String),
    /// Another tune writes to the same `--out`.
    #[error("{0}: another tune is writing here")]
    Busy(PathBuf),
    /// The learning curve could not be drawn.
    #[error("the learning curve: {0}")]
    Plot(String),
    /// Controllers that do not fit ORCA-FL (a programming error if it happens).
    #[error("the controllers: {0}")]
    Controllers(String),
    /// A flag of the other method.
    #[error("{0} is a flag of --method {1}")]
    NotForMethod(&'static str, &'static str),
    /// `--epsilon` or `--alpha` is not between 0 and 1.
    #[error("{0} {1}: must be between 0 and 1")]
    Rate(&'static str, f64),
    /// The built-in controllers cannot be learned (a programming error if it happens).
    #[error(transparent)]
    Table(#[from] agent::learning::TableError),
    /// A stepped run failed.
    #[error("{scenario} at vmax {vmax}, seed {seed}: {source}")]
    Stepped {
        scenario: String,
        vmax: f32,
        seed: u64,
        source: Box<crate::stepped::SteppedError>,
    },
}

/// Everything that decides a tune's result: a checkpoint goes on only under the same.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Configuration {
    pub method: Method,
    pub train: Vec<String>,
    pub test: Vec<String>,
    pub train_seeds: Vec<u64>,
    pub test_seeds: Vec<u64>,
    pub vmax: Vec<f32>,
    pub base: String,
    pub max_steps: Option<u64>,
    pub generations: usize,
    pub breeding: Breeding,
    /// Where the training cost comes from: swarm runs, or Monte Carlo encounters (how many
    /// per training scenario, speed and seed).
    #[serde(default)]
    pub fitness: Fitness,
    #[serde(default)]
    pub encounters: Option<usize>,
    pub seed: u64,
    /// The controllers tuning starts from (MATLAB .fis text).
    pub flc1: String,
    pub flc2: String,
    /// The text of every scenario, training then test: a file edited since is another tune.
    pub scenario_texts: Vec<String>,
}

/// What the runs of one genome on one set came to.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// Runs.
    pub runs: usize,
    /// Collision events, summed.
    pub collisions: u64,
    /// Ticks a pair stayed overlapping, summed.
    pub overlap_ticks: u64,
    /// The share of its `max_steps` each run took until all had arrived (1 where not all
    /// did), summed.
    pub time: f64,
    /// Runs in which every robot arrived.
    pub completed: usize,
    /// Robots that never arrived, summed over the runs.
    pub unarrived: u64,
}

impl Score {
    /// The score of one run's `report`, of a scenario of `max_steps`.
    pub fn of(report: &observer::report::Report, max_steps: u64) -> Score {
        // A share of the steps the run may take (the run ends when all have arrived).
        let time = match report.all_arrived_step {
            Some(step) if report.lost == 0 => step as f64 / max_steps.max(1) as f64,
            _ => 1.0,
        };
        Score {
            runs: 1,
            collisions: report.collisions.total,
            overlap_ticks: report.overlap_ticks.robot_robot + report.overlap_ticks.robot_obstacle,
            time: time.min(1.0),
            completed: usize::from(report.all_arrived_step.is_some() && report.lost == 0),
            unarrived: report.robots.saturating_sub(report.arrived) as u64,
        }
    }

    /// The cost: weighted collisions and robots that never arrived (each as bad as a
    /// collision: else a controller that stalls the swarm before it can collide would win),
    /// then time below 0.1 in all.
    pub fn cost(&self) -> f64 {
        let weighted = self.collisions as f64 + 0.1 * self.overlap_ticks as f64 + self.unarrived as f64;
        weighted + 0.099 * self.time / self.runs.max(1) as f64
    }

    /// The cost per run, to compare sets of different sizes.
    pub fn cost_per_run(&self) -> f64 {
        self.cost() / self.runs.max(1) as f64
    }
}

/// One generation's outcome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Generation {
    pub generation: usize,
    /// The best genome's training score and the mean cost of the generation.
    pub best: Score,
    pub mean_cost: f64,
    /// The best genome's score on the test set.
    pub test: Score,
    /// Seconds the generation took.
    pub seconds: f64,
    /// Every genome's training cost, in the population's order (genome 0 of generation 0 is
    /// the untuned controllers).
    pub costs: Vec<f64>,
}

/// A tune's state between generations.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Checkpoint {
    pub configuration: Configuration,
    /// The untuned controllers' scores: on training, on the test.
    pub untuned: (Score, Score),
    /// The population to judge next, of generation `history.len()`.
    pub population: Vec<Genome>,
    /// The training scores already known of it (the elite's, carried over unchanged).
    pub known: Vec<Option<Score>>,
    pub history: Vec<Generation>,
    /// The best genome so far and its training score.
    pub best: Option<(Genome, Score)>,
}

/// How the results were made, beside the .fis files.
#[derive(Serialize)]
struct Made<'a> {
    configuration: &'a Configuration,
    untuned: (Score, Score),
    tuned: (Score, Score),
    untuned_cost: (f64, f64),
    tuned_cost: (f64, f64),
    history: &'a [Generation],
    seconds: f64,
}

impl TuneCommand {
    /// Runs it, saying what failed.
    pub fn execute(&self) -> ExitCode {
        let tuned = match self.method {
            Method::Ga => self.tune(),
            Method::Fql => fql::tune(self),
        };
        match tuned {
            Ok(()) => ExitCode::SUCCESS,
            Err(error) => {
                eprintln!("error: {error}");
                ExitCode::FAILURE
            }
        }
    }

    /// The configuration the flags ask for, checked (every scenario loaded) before any run.
    pub fn configuration(&self) -> Result<Configuration, TuneError> {
        match self.method {
            Method::Ga => {
                for (flag, given) in [
                    ("--episodes", self.episodes.is_some()),
                    ("--tables", self.tables != fql::Tables::PerRobot),
                    ("--learn", self.learn != fql::Learn::Both),
                    ("--alpha", self.alpha.is_some()),
                    ("--epsilon", self.epsilon.is_some()),
                ] {
                    if given {
                        return Err(TuneError::NotForMethod(flag, "fql"));
                    }
                }
            }
            Method::Fql => {
                for (flag, given) in [
                    ("--population", self.population.is_some()),
                    ("--generations", self.generations.is_some()),
                    ("--fitness", self.fitness != Fitness::Runs),
                    ("--encounters", self.encounters.is_some()),
                ] {
                    if given {
                        return Err(TuneError::NotForMethod(flag, "ga"));
                    }
                }
            }
        }
        // A file is the same scenario by any path that names it.
        let identity =
            |name: &String| std::fs::canonicalize(name).map_or(name.clone(), |path| path.display().to_string());
        let train: Vec<String> = self.train.iter().map(identity).collect();
        let test: Vec<String> = self.test.iter().map(identity).collect();
        for (flag, set, names) in [("train", &train, &self.train), ("test", &test, &self.test)] {
            if set.is_empty() || set.iter().all(|name| name.trim().is_empty()) {
                return Err(TuneError::NoScenarios(flag));
            }
            for (i, name) in set.iter().enumerate() {
                if set[..i].contains(name) {
                    return Err(TuneError::Repeated(names[i].clone(), flag));
                }
            }
        }
        if let Some(both) = train.iter().position(|name| test.contains(name)) {
            return Err(TuneError::Overlap(self.train[both].clone()));
        }
        let algorithm = proto::message::Algorithm::from(self.base);
        if !algorithm.uses_fuzzy() || self.base == AlgorithmArg::OrcaFlTuned {
            return Err(TuneError::Base(self.base.name()));
        }
        let quick = |full: usize, short: usize| if self.quick { short } else { full };
        let population = self.population.unwrap_or(quick(200, 8));
        let generations = self.generations.unwrap_or(quick(25, 3));
        let seeds = self.seeds.unwrap_or(quick(3, 1) as u64);
        for (flag, least, value) in [
            ("--population", 2, population as u64),
            ("--generations", 1, generations as u64),
            ("--seeds", 1, seeds),
        ] {
            if !(least..=LARGEST).contains(&value) {
                return Err(TuneError::Count { flag, least, value });
            }
        }
        let vmax = if self.vmax.is_empty() {
            if self.quick { vec![20.0] } else { vec![20.0, 30.0] }
        } else {
            self.vmax.clone()
        };
        if let Some(&bad) = vmax.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
            return Err(TuneError::Speed(bad));
        }
        if let Some((_, &twice)) = vmax.iter().enumerate().find(|(i, v)| vmax[..*i].contains(v)) {
            return Err(TuneError::SpeedTwice(twice));
        }
        if self.fitness == Fitness::Runs && self.encounters.is_some() {
            return Err(TuneError::NotForMethod("--encounters", "ga --fitness monte-carlo"));
        }
        if let Some(count) = self.encounters
            && !(1..=LARGEST).contains(&(count as u64))
        {
            return Err(TuneError::Count {
                flag: "--encounters",
                least: 1,
                value: count as u64,
            });
        }
        let max_steps = self.max_steps.or(self.quick.then_some(400));
        // Each scenario as a run would load it, so that a bad one fails now, not mid-tune.
        for scenario in self.train.iter().chain(&self.test) {
            let mut args = RunArgs::new(scenario.clone());
            args.algorithm = self.base;
            args.vmax = Some(vmax[0]);
            args.max_steps = max_steps;
            args.scenario().map_err(|source| TuneError::Scenario {
                scenario: scenario.clone(),
                source,
            })?;
        }
        let breeding = Breeding {
            population,
            elite: Breeding::default().elite.min(population - 1),
            ..Breeding::default()
        };
        Ok(Configuration {
            method: self.method,
            train: self.train.clone(),
            test: self.test.clone(),
            train_seeds: (1..=seeds).collect(),
            test_seeds: (seeds + 1..=2 * seeds).collect(),
            vmax,
            base: algorithm.name().to_string(),
            max_steps,
            generations,
            breeding,
            fitness: self.fitness,
            encounters: match self.fitness {
                Fitness::Runs => None,
                Fitness::MonteCarlo => Some(
                    self.encounters
                        .unwrap_or(agent::encounters::Encounters::default().count),
                ),
            },
            seed: self.seed,
            flc1: agent::controllers::FLC1.to_string(),
            flc2: agent::controllers::FLC2.to_string(),
            scenario_texts: self
                .train
                .iter()
                .chain(&self.test)
                .map(|name| {
                    world::scenario::builtin(name)
                        .map(str::to_string)
                        .or_else(|| std::fs::read_to_string(name).ok())
                        .unwrap_or_default()
                })
                .collect(),
        })
    }

    /// Runs at once: `--workers`, or the machine's cores.
    fn workers(&self) -> Result<usize, TuneError> {
        let workers = self.workers.unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map_or(1, usize::from)
                .min(MAX_WORKERS)
        });
        if !(1..=MAX_WORKERS).contains(&workers) {
            return Err(TuneError::Workers(workers));
        }
        Ok(workers)
    }

    fn tune(&self) -> Result<(), TuneError> {
        let configuration = self.configuration()?;
        let began = Instant::now();
        std::fs::create_dir_all(&self.out).map_err(|source| TuneError::Write {
            path: self.out.clone(),
            source,
        })?;
        let templates = (parse(&configuration.flc1), parse(&configuration.flc2));
        let terms = OutputTerms::of(&templates.0, &templates.1);
        let checkpoint_path = self.out.join("checkpoint.json");
        let workers = self.workers()?;
        let _lock = lock(&self.out)?;
        let judge = Judge {
            configuration: &configuration,
            templates: &templates,
            base: self.base,
            work: self.out.join("work"),
            workers,
        };
        let mut state = match read_checkpoint(&checkpoint_path, &configuration)? {
            Some(mut state) => {
                state.configuration = configuration.clone();
                eprintln!(
                    "going on from generation {} of {} ({})",
                    state.history.len(),
                    configuration.generations,
                    checkpoint_path.display()
                );
                state
            }
            None => {
                let seed = Genome::of(&templates.0, &templates.1)?;
                let mut rng = generation_rng(configuration.seed, 0);
                let population = tuning::first_generation(&seed, &configuration.breeding, terms, &mut rng);
                eprintln!("judging the untuned controllers");
                let untuned = (
                    judge.score(&seed, Set::Train, "untuned")?,
                    judge.score(&seed, Set::Test, "untuned")?,
                );
                Checkpoint {
                    configuration: configuration.clone(),
                    untuned,
                    known: vec![None; population.len()],
                    population,
                    history: Vec::new(),
                    best: None,
                }
            }
        };
        let bar = crate::experiments::progress_of(
            ((configuration.generations - state.history.len().min(configuration.generations))
                * configuration.breeding.population) as u64,
            "genome",
        );
        while state.history.len() < configuration.generations {
            let generation = state.history.len();
            let started = Instant::now();
            let scores = judge.scores(&state.population, &state.known, generation, bar.as_ref())?;
            let _ = std::fs::remove_dir_all(&judge.work);
            let costs: Vec<f64> = scores.iter().map(Score::cost).collect();
            let order = tuning::ranking(&costs);
            let (best, best_score) = (state.population[order[0]].clone(), scores[order[0]]);
            let test = judge.score(&best, Set::Test, &format!("g{generation}-test"))?;
            let mean_cost = costs.iter().sum::<f64>() / costs.len() as f64;
            if state
                .best
                .as_ref()
                .is_none_or(|(_, score)| best_score.cost() < score.cost())
            {
                state.best = Some((best.clone(), best_score));
            }
            state.history.push(Generation {
                generation,
                best: best_score,
                mean_cost,
                test,
                seconds: started.elapsed().as_secs_f64(),
                costs: costs.clone(),
            });
            let line = format!(
                "generation {generation}: best {:.3} (collisions {}, overlap ticks {}), mean {mean_cost:.3}, test {:.3}",
                best_score.cost(),
                best_score.collisions,
                best_score.overlap_ticks,
                test.cost()
            );
            match &bar {
                Some(bar) => bar.println(line),
                None => eprintln!("{line}"),
            }
            let mut rng = generation_rng(configuration.seed, generation as u64 + 1);
            state.population =
                tuning::next_generation(&state.population, &costs, &configuration.breeding, terms, &mut rng);
            // The elite come first, unchanged: their scores stand (a lockstep run repeats).
            let elite = configuration.breeding.elite.min(order.len());
            state.known = (0..state.population.len())
                .map(|i| (i < elite).then(|| scores[order[i]]))
                .collect();
            write_atomically(
                &checkpoint_path,
                &serde_json::to_string(&state).expect("a checkpoint serialises"),
            )?;
        }
        if let Some(bar) = &bar {
            bar.finish_and_clear();
        }
        let (best, best_score) = state.best.clone().expect("at least one generation ran");
        let (flc1, flc2) = best.apply(&templates.0, &templates.1)?;
        let tuned_test = judge.score(&best, Set::Test, "tuned-test")?;
        let _ = std::fs::remove_dir_all(&judge.work);
        write_atomically(&self.out.join("flc1.fis"), &fis_file::write(&flc1))?;
        write_atomically(&self.out.join("flc2.fis"), &fis_file::write(&flc2))?;
        let made = Made {
            configuration: &configuration,
            untuned: state.untuned,
            tuned: (best_score, tuned_test),
            untuned_cost: (state.untuned.0.cost(), state.untuned.1.cost()),
            tuned_cost: (best_score.cost(), tuned_test.cost()),
            history: &state.history,
            seconds: began.elapsed().as_secs_f64(),
        };
        write_atomically(
            &self.out.join("tuning.json"),
            &(serde_json::to_string_pretty(&made).expect("a summary serialises") + "\n"),
        )?;
        plot_learning_curve(&self.out.join("learning-curve.svg"), &state)?;
        println!(
            "untuned: train {:.3}, test {:.3}\ntuned:   train {:.3}, test {:.3}\nwrote {}/flc1.fis, flc2.fis, tuning.json, learning-curve.svg ({:.0} s)",
            made.untuned_cost.0,
            made.untuned_cost.1,
            made.tuned_cost.0,
            made.tuned_cost.1,
            self.out.display(),
            made.seconds
        );
        Ok(())
    }
}

/// The built-in controllers, which parse (a test says so).
fn parse(text: &str) -> Fis {
    fis_file::parse(text).expect("the built-in controllers parse")
}

/// The draws of generation `generation`'s breeding: one stream each, so that a tune gone on
/// from a checkpoint breeds as one that never stopped.
fn generation_rng(seed: u64, generation: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(generation);
    rng
}

/// The checkpoint at `path`, if it is one of `method`; `None` if there is none.
fn read_json<T: serde::de::DeserializeOwned>(path: &Path, method: Method) -> Result<Option<T>, TuneError> {
    let bad = |why: String| TuneError::BadCheckpoint {
        path: path.to_path_buf(),
        why,
    };
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(error) => return Err(bad(error.to_string())),
    };
    // A checkpoint of the other method has other fields: say so, not which field is missing.
    if let Ok(value) = serde_json::from_str::<serde_json::Value>(&text)
        && let Some(theirs) = value["configuration"]["method"].as_str()
        && serde_json::to_value(method)
            .ok()
            .and_then(|ours| ours.as_str().map(|ours| ours != theirs))
            == Some(true)
    {
        return Err(TuneError::OtherCheckpoint {
            path: path.to_path_buf(),
            what: "method".to_string(),
        });
    }
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|error| bad(error.to_string()))
}

/// Whether a checkpoint's configuration (`theirs`) is `ours`; if not, which key differs.
fn same_configuration<C: Serialize>(path: &Path, theirs: &C, ours: &C) -> Result<(), TuneError> {
    let theirs = serde_json::to_value(theirs).expect("a configuration serialises");
    let ours = serde_json::to_value(ours).expect("a configuration serialises");
    if theirs == ours {
        return Ok(());
    }
    let what = ours
        .as_object()
        .expect("a configuration is an object")
        .iter()
        .find(|(key, value)| theirs.get(key.as_str()) != Some(value))
        .map_or("the configuration".to_string(), |(key, _)| key.clone());
    Err(TuneError::OtherCheckpoint {
        path: path.to_path_buf(),
        what,
    })
}

/// The checkpoint at `path` if it is of `configuration`; `None` if there is none.
fn read_checkpoint(path: &Path, configuration: &Configuration) -> Result<Option<Checkpoint>, TuneError> {
    let Some(checkpoint) = read_json::<Checkpoint>(path, Method::Ga)? else {
        return Ok(None);
    };
    let bad = |why: String| TuneError::BadCheckpoint {
        path: path.to_path_buf(),
        why,
    };
    // More generations (or fewer, down to those done) go on from the same state.
    let theirs = Configuration {
        generations: configuration.generations,
        ..checkpoint.configuration.clone()
    };
    same_configuration(path, &theirs, configuration)?;
    if checkpoint.population.len() != configuration.breeding.population {
        return Err(bad("its population does not fit its configuration".into()));
    }
    if checkpoint.history.len() > configuration.generations {
        return Err(TuneError::OtherCheckpoint {
            path: path.to_path_buf(),
            what: format!("generations: it has run {}", checkpoint.history.len()),
        });
    }
    if checkpoint.best.is_some() == checkpoint.history.is_empty() {
        return Err(bad(
            "a best genome with no generation run, or generations without one".into()
        ));
    }
    if checkpoint.known.len() != checkpoint.population.len() {
        return Err(bad("its known scores do not fit its population".into()));
    }
    let templates = (parse(&configuration.flc1), parse(&configuration.flc2));
    for genome in checkpoint
        .population
        .iter()
        .chain(checkpoint.best.as_ref().map(|(genome, _)| genome))
    {
        genome
            .check(&templates.0, &templates.1)
            .map_err(|error| bad(error.to_string()))?;
    }
    Ok(Some(checkpoint))
}

/// Holds `out/lock` locked while the tune runs, so that two tunes never write to one
/// directory; the kernel releases it however the process ends.
fn lock(out: &Path) -> Result<std::fs::File, TuneError> {
    use std::os::fd::AsRawFd;
    let path = out.join("lock");
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(|source| TuneError::Write { path, source })?;
    // SAFETY: flock on a descriptor this function owns.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        return Err(TuneError::Busy(out.to_path_buf()));
    }
    Ok(file)
}

/// Writes `text` to `path` by way of a file beside it, so that a tune killed while writing
/// leaves the old file or the new, never half of one.
fn write_atomically(path: &Path, text: &str) -> Result<(), TuneError> {
    let partial = path.with_extension("partial");
    let failed = |source| TuneError::Write {
        path: path.to_path_buf(),
        source,
    };
    std::fs::write(&partial, text).map_err(failed)?;
    std::fs::rename(&partial, path).map_err(failed)
}

/// Which set a genome is judged on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Set {
    Train,
    Test,
}

/// Judges genomes by swarm runs.
struct Judge<'a> {
    configuration: &'a Configuration,
    templates: &'a (Fis, Fis),
    base: AlgorithmArg,
    /// Where the candidates' .fis files go while they run.
    work: PathBuf,
    workers: usize,
}

impl Judge<'_> {
    /// The runs of `set`: (scenario, vmax, seed).
    fn runs(&self, set: Set) -> Vec<(String, f32, u64)> {
        let c = self.configuration;
        match set {
            Set::Train => runs_of(&c.train, &c.vmax, &c.train_seeds),
            Set::Test => runs_of(&c.test, &c.vmax, &c.test_seeds),
        }
    }

    /// Writes `genome`'s controllers under `work/<name>/`.
    fn write(&self, genome: &Genome, name: &str) -> Result<(PathBuf, PathBuf), TuneError> {
        let dir = self.work.join(name);
        std::fs::create_dir_all(&dir).map_err(|source| TuneError::Write {
            path: dir.clone(),
            source,
        })?;
        let (flc1, flc2) = genome.apply(&self.templates.0, &self.templates.1)?;
        let paths = (dir.join("flc1.fis"), dir.join("flc2.fis"));
        for (path, fis) in [(&paths.0, &flc1), (&paths.1, &flc2)] {
            std::fs::write(path, fis_file::write(fis)).map_err(|source| TuneError::Write {
                path: path.clone(),
                source,
            })?;
        }
        Ok(paths)
    }

    /// One swarm run of the controllers at `paths`.
    fn run(&self, paths: &(PathBuf, PathBuf), (scenario, vmax, seed): &(String, f32, u64)) -> Result<Score, TuneError> {
        let mut args = RunArgs::new(scenario.clone());
        args.algorithm = self.base;
        args.vmax = Some(*vmax);
        args.seed = Some(*seed);
        args.max_steps = self.configuration.max_steps;
        args.flc1 = Some(paths.0.clone());
        args.flc2 = Some(paths.1.clone());
        // Stepped in this thread: the same decisions as a lockstep swarm of threads or
        // processes (a test compares their reports), without a transport to wait on.
        let report = crate::stepped::run(&args, Vec::new(), Default::default())
            .map_err(|source| TuneError::Stepped {
                scenario: scenario.clone(),
                vmax: *vmax,
                seed: *seed,
                source: Box::new(source),
            })?
            .report;
        let max_steps = args.scenario().map_or(report.steps, |scenario| scenario.max_steps);
        Ok(Score::of(&report, max_steps))
    }

    /// `genome` in the Monte Carlo encounters of one training scenario at one speed and seed:
    /// its first robot's parameters and the scenario's rules and fuzzy settings.
    fn monte_carlo(&self, genome: &Genome, (scenario, vmax, seed): &(String, f32, u64)) -> Result<Score, TuneError> {
        let mut args = RunArgs::new(scenario.clone());
        args.algorithm = self.base;
        args.vmax = Some(*vmax);
        args.seed = Some(*seed);
        let loaded = args.scenario().map_err(|source| TuneError::Scenario {
            scenario: scenario.clone(),
            source,
        })?;
        let (flc1, flc2) = genome.apply(&self.templates.0, &self.templates.1)?;
        let policy = agent::policy::OrcaFl::new(flc1, flc2, &loaded.fuzzy, loaded.sensing.range)
            .map_err(|error| TuneError::Controllers(error.to_string()))?;
        let encounters = agent::encounters::Encounters {
            count: self.configuration.encounters.unwrap_or_default(),
            ..agent::encounters::Encounters::default()
        };
        let Some(spec) = loaded.robots.first() else {
            return Ok(Score::default());
        };
        let outcome = agent::encounters::run(
            &agent::policy::Policy::OrcaFl(policy),
            spec,
            &agent::decide::Rules::of(&loaded),
            &encounters,
            *seed,
        );
        Ok(Score {
            runs: outcome.encounters,
            collisions: outcome.collisions,
            overlap_ticks: outcome.overlap_ticks,
            time: outcome.time,
            completed: outcome.encounters - outcome.unarrived as usize,
            unarrived: outcome.unarrived,
        })
    }

    /// `genome` on every run of `set`.
    fn score(&self, genome: &Genome, set: Set, name: &str) -> Result<Score, TuneError> {
        let runs = self.runs(set);
        if set == Set::Train && self.configuration.fitness == Fitness::MonteCarlo {
            let scores = parallel(runs.len(), self.workers, |i| self.monte_carlo(genome, &runs[i]))?;
            return Ok(sum(&scores));
        }
        let paths = self.write(genome, name)?;
        let scores = parallel(runs.len(), self.workers, |i| self.run(&paths, &runs[i]))?;
        Ok(sum(&scores))
    }

    /// Every genome of `population` on the training runs, `workers` runs at once.
    /// The genomes whose score is not `known` are run; the known ones keep theirs.
    fn scores(
        &self,
        population: &[Genome],
        known: &[Option<Score>],
        generation: usize,
        bar: Option<&indicatif::ProgressBar>,
    ) -> Result<Vec<Score>, TuneError> {
        let runs = self.runs(Set::Train);
        let unknown: Vec<usize> = (0..population.len()).filter(|&i| known[i].is_none()).collect();
        if let Some(bar) = bar {
            bar.inc((population.len() - unknown.len()) as u64);
        }
        let monte_carlo = self.configuration.fitness == Fitness::MonteCarlo;
        let paths = if monte_carlo {
            Vec::new()
        } else {
            unknown
                .iter()
                .map(|&i| self.write(&population[i], &format!("g{generation}-{i}")))
                .collect::<Result<Vec<_>, _>>()?
        };
        let each = parallel(unknown.len() * runs.len(), self.workers, |k| {
            let score = if monte_carlo {
                self.monte_carlo(&population[unknown[k / runs.len()]], &runs[k % runs.len()])
            } else {
                self.run(&paths[k / runs.len()], &runs[k % runs.len()])
            };
            if let Some(bar) = bar
                && k % runs.len() == runs.len() - 1
            {
                bar.inc(1);
            }
            score
        })?;
        let mut judged = each.chunks(runs.len()).map(sum);
        Ok(known
            .iter()
            .map(|known| known.unwrap_or_else(|| judged.next().expect("one sum per genome run")))
            .collect())
    }
}

/// Every (scenario, vmax, seed) of `scenarios` at the speeds and seeds given, in that order.
fn runs_of(scenarios: &[String], vmax: &[f32], seeds: &[u64]) -> Vec<(String, f32, u64)> {
    let mut runs = Vec::new();
    for scenario in scenarios {
        for &vmax in vmax {
            for &seed in seeds {
                runs.push((scenario.clone(), vmax, seed));
            }
        }
    }
    runs
}

/// The sum of `scores`.
fn sum(scores: &[Score]) -> Score {
    scores.iter().fold(Score::default(), |total, score| Score {
        runs: total.runs + score.runs,
        collisions: total.collisions + score.collisions,
        overlap_ticks: total.overlap_ticks + score.overlap_ticks,
        time: total.time + score.time,
        completed: total.completed + score.completed,
        unarrived: total.unarrived + score.unarrived,
    })
}

/// `job(0..count)` on `workers` threads, the results in order; the first error ends it.
fn parallel<T: Send>(
    count: usize,
    workers: usize,
    job: impl Fn(usize) -> Result<T, TuneError> + Sync,
) -> Result<Vec<T>, TuneError> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<T, TuneError>>>> = Mutex::new((0..count).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..workers.min(count) {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    if k >= count {
                        return;
                    }
                    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| job(k)))
                        .unwrap_or_else(|panic| Err(TuneError::Panicked(threads::panic_message(panic))));
                    let failed = result.is_err();
                    results.lock().unwrap_or_else(|poisoned| poisoned.into_inner())[k] = Some(result);
                    if failed {
                        // No more work taken: the error ends the tune.
                        next.store(count, Ordering::Relaxed);
                    }
                }
            });
        }
    });
    let results = results.into_inner().unwrap_or_else(|poisoned| poisoned.into_inner());
    // After an error the jobs not taken are `None`: the first error in order is the answer.
    if let Some(position) = results.iter().position(|result| matches!(result, Some(Err(_)))) {
        return Err(results
            .into_iter()
            .nth(position)
            .flatten()
            .expect("found above")
            .err()
            .expect("an error"));
    }
    Ok(results
        .into_iter()
        .map(|result| match result {
            Some(Ok(value)) => value,
            _ => unreachable!("without an error every job runs"),
        })
        .collect())
}

/// The learning curve: the best and mean training cost and the best's test cost, by
/// generation, the untuned controllers' as dashed lines.
fn plot_learning_curve(path: &Path, state: &Checkpoint) -> Result<(), TuneError> {
    use plotters::style::{BLUE, RED, RGBColor};
    // Costs per run: the sets have different numbers of runs.
    let history = &state.history;
    let series = [
        (
            "best, training",
            BLUE,
            history.iter().map(|g| g.best.cost_per_run()).collect(),
        ),
        (
            "mean, training",
            RGBColor(120, 160, 230),
            history
                .iter()
                .map(|g| g.mean_cost / g.best.runs.max(1) as f64)
                .collect(),
        ),
        (
            "best, test",
            RED,
            history.iter().map(|g| g.test.cost_per_run()).collect(),
        ),
    ];
    plot_curves(
        path,
        "swarm tune: cost per run by generation (lower is better)",
        "generation",
        &series,
        (state.untuned.0.cost_per_run(), state.untuned.1.cost_per_run()),
    )
}

/// Draws `series` (a label, a colour and a value per step each) against the step, with the
/// untuned controllers' (training, test) cost per run as dashed lines.
fn plot_curves(
    path: &Path,
    caption: &str,
    steps: &str,
    series: &[(&str, plotters::style::RGBColor, Vec<f64>)],
    untuned: (f64, f64),
) -> Result<(), TuneError> {
    use plotters::prelude::*;
    observer::plot::register_font().map_err(|error| TuneError::Plot(error.to_string()))?;
    let failed = |error: &dyn std::fmt::Display| TuneError::Plot(error.to_string());
    let area = SVGBackend::new(path, (800, 500)).into_drawing_area();
    area.fill(&WHITE).map_err(|e| failed(&e))?;
    let top = series
        .iter()
        .flat_map(|(_, _, values)| values.iter().copied())
        .chain([untuned.0, untuned.1])
        .filter(|cost| cost.is_finite())
        .fold(1.0, f64::max)
        * 1.1;
    let count = series.iter().map(|(_, _, values)| values.len()).max().unwrap_or(0);
    let last = count.saturating_sub(1).max(1) as f64;
    let mut chart = ChartBuilder::on(&area)
        .caption(caption, ("sans-serif", 18))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..last, 0.0..top)
        .map_err(|e| failed(&e))?;
    chart
        .configure_mesh()
        .x_desc(steps)
        .y_desc("cost per run (weighted collisions and unarrived robots, then time)")
        .draw()
        .map_err(|e| failed(&e))?;
    for (label, color, values) in series {
        let color = *color;
        chart
            .draw_series(LineSeries::new(
                values.iter().enumerate().map(|(step, &value)| (step as f64, value)),
                color.stroke_width(2),
            ))
            .map_err(|e| failed(&e))?
            .label(*label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
    }
    for (label, color, cost) in [
        ("untuned, training", BLUE, untuned.0),
        ("untuned, test", RED, untuned.1),
    ] {
        chart
            .draw_series(DashedLineSeries::new(
                [(0.0, cost), (last, cost)],
                6,
                4,
                color.stroke_width(1),
            ))
            .map_err(|e| failed(&e))?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| failed(&e))?;
    area.present().map_err(|e| failed(&e))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A run that stalls its robots costs more than one that collides once and arrives: else
    /// the tune would breed controllers that never move.
    #[test]
    fn robots_that_never_arrive_cost_as_collisions_do() {
        let stalled = Score {
            runs: 1,
            time: 1.0,
            unarrived: 4,
            ..Score::default()
        };
        let collided = Score {
            runs: 1,
            collisions: 1,
            overlap_ticks: 3,
            time: 0.2,
            completed: 1,
            ..Score::default()
        };
        assert!(
            stalled.cost() > collided.cost(),
            "{} against {}",
            stalled.cost(),
            collided.cost()
        );
        // Below the collisions, the sooner the better.
        let slower = Score { time: 0.3, ..collided };
        assert!(collided.cost() < slower.cost() && slower.cost() < collided.cost() + 0.1);
    }
}
