//! `swarm tune --method fql`: ORCA-FL-RL, the rules' consequents learned by fuzzy Q-learning
//! ([`agent::learning`]) inside each robot's decision loop, from its own reward. Episodes are
//! whole swarm runs stepped in this process ([`crate::stepped`]: the roles' own state
//! machines, noise and all). A round runs every training scenario at every speed once, side
//! by side on the workers, each robot from its table of the round's start; the round's end
//! merges what the robots learned ([`QTable::merge`]): robot `i` of every episode into table
//! `i` (per robot), or every robot into the one table (shared). After each round the greedy
//! controllers (each rule's best consequent) are judged on the test scenarios and seeds, and
//! the state is saved (`checkpoint.json`); a tune started again with the same configuration
//! goes on from there.

use std::path::{Path, PathBuf};
use std::time::Instant;

use agent::fuzzy::{Fis, fis_file};
use agent::learning::{Learner, QTable, Rates, Reward};
use clap::ValueEnum;
use serde::{Deserialize, Serialize};

use super::{Score, Set, TuneCommand, TuneError, lock, parallel, parse, runs_of, sum, write_atomically};
use crate::options::RunArgs;

/// Whose experience a table holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Tables {
    /// One per robot (robot `i` of every scenario learns table `i`): decentralized.
    PerRobot,
    /// One for the swarm: every robot learns into it.
    Shared,
}

/// Which controllers learn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Learn {
    /// FLC1 and FLC2.
    Both,
    /// FLC1 (the shares) alone; FLC2 keeps its rules.
    Flc1,
    /// FLC2 (the predictions) alone.
    Flc2,
}

impl Learn {
    /// Whether (FLC1, FLC2) learn.
    pub fn controllers(self) -> [bool; 2] {
        match self {
            Learn::Both => [true, true],
            Learn::Flc1 => [true, false],
            Learn::Flc2 => [false, true],
        }
    }
}

/// Everything that decides a learning tune's result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Configuration {
    pub method: super::Method,
    pub train: Vec<String>,
    pub test: Vec<String>,
    pub train_seeds: Vec<u64>,
    pub test_seeds: Vec<u64>,
    pub vmax: Vec<f32>,
    pub base: String,
    pub max_steps: Option<u64>,
    /// Rounds.
    pub episodes: usize,
    pub tables: Tables,
    pub learn: Learn,
    pub rates: Rates,
    pub reward: Reward,
    pub seed: u64,
    pub flc1: String,
    pub flc2: String,
    pub scenario_texts: Vec<String>,
}

/// One round's outcome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Round {
    pub round: usize,
    /// Its exploration chance and the training seed it ran.
    pub epsilon: f64,
    pub seed: u64,
    /// The exploring episodes' score.
    pub train: Score,
    /// The reward the robots took, per robot and episode.
    pub mean_return: f64,
    /// The greedy controllers' score on the test set after the round.
    pub test: Score,
    /// Rules whose best consequent is not the template's: (FLC1, FLC2).
    pub changed_rules: (usize, usize),
    pub seconds: f64,
}

/// A learning tune's state between rounds.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Checkpoint {
    pub configuration: Configuration,
    /// The untuned controllers' scores: on training, on the test.
    pub untuned: (Score, Score),
    /// One per robot (the most robots of any training scenario), or one shared.
    pub tables: Vec<QTable>,
    pub history: Vec<Round>,
}

/// How the results were made, beside the .fis files.
#[derive(Serialize)]
struct Made<'a> {
    configuration: &'a Configuration,
    untuned: (Score, Score),
    tuned: (Score, Score),
    untuned_cost: (f64, f64),
    tuned_cost: (f64, f64),
    changed_rules: (usize, usize),
    history: &'a [Round],
    seconds: f64,
}

/// The configuration the flags ask for, checked before any run.
pub fn configuration(command: &TuneCommand) -> Result<Configuration, TuneError> {
    let common = command.configuration()?;
    let episodes = command.episodes.unwrap_or(if command.quick { 3 } else { 30 });
    if !(1..=super::LARGEST).contains(&(episodes as u64)) {
        return Err(TuneError::Count {
            flag: "--episodes",
            least: 1,
            value: episodes as u64,
        });
    }
    let defaults = Rates::default();
    let (epsilon, alpha) = (
        command.epsilon.unwrap_or(defaults.epsilon),
        command.alpha.unwrap_or(defaults.alpha),
    );
    for (flag, value) in [("--epsilon", epsilon), ("--alpha", alpha)] {
        if !(value.is_finite() && (0.0..=1.0).contains(&value)) {
            return Err(TuneError::Rate(flag, value));
        }
    }
    Ok(Configuration {
        method: common.method,
        train: common.train,
        test: common.test,
        train_seeds: common.train_seeds,
        test_seeds: common.test_seeds,
        vmax: common.vmax,
        base: common.base,
        max_steps: common.max_steps,
        episodes,
        tables: command.tables,
        learn: command.learn,
        rates: Rates {
            epsilon,
            alpha,
            ..defaults
        },
        reward: Reward::default(),
        seed: common.seed,
        flc1: common.flc1,
        flc2: common.flc2,
        scenario_texts: common.scenario_texts,
    })
}

/// Runs the learning tune `command` asks for.
pub fn tune(command: &TuneCommand) -> Result<(), TuneError> {
    let configuration = configuration(command)?;
    let began = Instant::now();
    let out = &command.out;
    std::fs::create_dir_all(out).map_err(|source| TuneError::Write {
        path: out.clone(),
        source,
    })?;
    let workers = command.workers()?;
    let _lock = lock(out)?;
    let templates = (parse(&configuration.flc1), parse(&configuration.flc2));
    let fresh = QTable::of(&templates.0, &templates.1)?;
    let work = out.join("work");
    let school = School {
        configuration: &configuration,
        command,
        templates: write_controllers(&work.join("templates"), &templates)?,
        work,
        workers,
    };
    let checkpoint_path = out.join("checkpoint.json");
    let mut state = match read_checkpoint(&checkpoint_path, &configuration, &templates)? {
        Some(state) if configuration.tables == Tables::PerRobot && state.tables.len() != school.most_robots()? => {
            return Err(TuneError::BadCheckpoint {
                path: checkpoint_path,
                why: format!(
                    "it holds {} tables, not one per robot of the training scenarios",
                    state.tables.len()
                ),
            });
        }
        Some(state) => {
            eprintln!(
                "going on from round {} of {} ({})",
                state.history.len(),
                configuration.episodes,
                checkpoint_path.display()
            );
            state
        }
        None => {
            eprintln!("judging the untuned controllers");
            let untuned = (
                school.judge(&templates, Set::Train, "untuned")?,
                school.judge(&templates, Set::Test, "untuned")?,
            );
            let count = match configuration.tables {
                Tables::Shared => 1,
                Tables::PerRobot => school.most_robots()?,
            };
            Checkpoint {
                configuration: configuration.clone(),
                untuned,
                tables: vec![fresh.clone(); count],
                history: Vec::new(),
            }
        }
    };
    let episodes = school.episodes();
    let left = configuration.episodes - state.history.len().min(configuration.episodes);
    let bar = crate::experiments::progress_of((left * episodes.len()) as u64, "episode");
    while state.history.len() < configuration.episodes {
        let round = state.history.len();
        let started = Instant::now();
        let epsilon = epsilon_of(&configuration, round);
        let seed = configuration.train_seeds[round % configuration.train_seeds.len()];
        let rates = Rates {
            epsilon,
            ..configuration.rates
        };
        let learned = parallel(episodes.len(), workers, |episode| {
            let result = school.episode(&state.tables, &episodes[episode], seed, rates, (round, episode));
            if let Some(bar) = &bar {
                bar.inc(1);
            }
            result
        })?;
        state.tables = merged(&state.tables, &learned, configuration.tables);
        let greedy = fleet(&state.tables, &fresh).apply(&templates.0, &templates.1)?;
        let test = school.judge(&greedy, Set::Test, &format!("r{round}-test"))?;
        let robots: usize = learned.iter().map(|(_, learners)| learners.len()).sum();
        let returns: f64 = learned
            .iter()
            .flat_map(|(_, learners)| learners.iter().map(Learner::returned))
            .sum();
        let train = sum(&learned.iter().map(|(score, _)| *score).collect::<Vec<_>>());
        let entry = Round {
            round,
            epsilon,
            seed,
            train,
            mean_return: returns / robots.max(1) as f64,
            test,
            changed_rules: fleet(&state.tables, &fresh).changed_rules(),
            seconds: started.elapsed().as_secs_f64(),
        };
        let line = format!(
            "round {round}: exploring {:.3} a run (collisions {}), return {:.2} a robot, greedy test {:.3} a run, rules changed {:?}",
            train.cost_per_run(),
            train.collisions,
            entry.mean_return,
            test.cost_per_run(),
            entry.changed_rules
        );
        match &bar {
            Some(bar) => bar.println(line),
            None => eprintln!("{line}"),
        }
        state.history.push(entry);
        write_atomically(
            &checkpoint_path,
            &serde_json::to_string(&state).expect("a checkpoint serialises"),
        )?;
    }
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    let table = fleet(&state.tables, &fresh);
    let (flc1, flc2) = table.apply(&templates.0, &templates.1)?;
    let tuned = (
        school.judge(&(flc1.clone(), flc2.clone()), Set::Train, "tuned-train")?,
        school.judge(&(flc1.clone(), flc2.clone()), Set::Test, "tuned-test")?,
    );
    let _ = std::fs::remove_dir_all(&school.work);
    write_atomically(&out.join("flc1.fis"), &fis_file::write(&flc1))?;
    write_atomically(&out.join("flc2.fis"), &fis_file::write(&flc2))?;
    write_atomically(
        &out.join("q-table.json"),
        &(serde_json::to_string_pretty(&table).expect("a table serialises") + "\n"),
    )?;
    let made = Made {
        configuration: &configuration,
        untuned: state.untuned,
        tuned,
        untuned_cost: (state.untuned.0.cost(), state.untuned.1.cost()),
        tuned_cost: (tuned.0.cost(), tuned.1.cost()),
        changed_rules: table.changed_rules(),
        history: &state.history,
        seconds: began.elapsed().as_secs_f64(),
    };
    write_atomically(
        &out.join("tuning.json"),
        &(serde_json::to_string_pretty(&made).expect("a summary serialises") + "\n"),
    )?;
    plot_learning_curve(&out.join("learning-curve.svg"), &state)?;
    println!(
        "untuned: train {:.3}, test {:.3}\nlearned: train {:.3}, test {:.3} ({} and {} rules changed)\nwrote {}/flc1.fis, flc2.fis, q-table.json, tuning.json, learning-curve.svg ({:.0} s)",
        made.untuned_cost.0,
        made.untuned_cost.1,
        made.tuned_cost.0,
        made.tuned_cost.1,
        made.changed_rules.0,
        made.changed_rules.1,
        out.display(),
        made.seconds
    );
    Ok(())
}

/// Rounds over which exploration falls to a tenth: the default tune's.
const EXPLORATION_ROUNDS: f64 = 29.0;

/// The round's exploration chance: from `epsilon` at the first round down to a tenth of it
/// at round 29 (the default tune's last), geometrically, and a tenth from there on. It does
/// not depend on `--episodes`, so that a tune gone on with more rounds explores as one asked
/// for them from the start.
fn epsilon_of(configuration: &Configuration, round: usize) -> f64 {
    configuration.rates.epsilon * 0.1f64.powf((round as f64 / EXPLORATION_ROUNDS).min(1.0))
}

/// The tables after a round: each moved by what its robots learned in the round's episodes.
fn merged(tables: &[QTable], learned: &[(Score, Vec<Learner>)], kind: Tables) -> Vec<QTable> {
    match kind {
        Tables::Shared => {
            let all: Vec<&QTable> = learned
                .iter()
                .flat_map(|(_, learners)| learners.iter().map(Learner::table))
                .collect();
            vec![QTable::merge(&tables[0], &all)]
        }
        Tables::PerRobot => tables
            .iter()
            .enumerate()
            .map(|(robot, table)| {
                let robots: Vec<&QTable> = learned
                    .iter()
                    .filter_map(|(_, learners)| learners.get(robot).map(Learner::table))
                    .collect();
                QTable::merge(table, &robots)
            })
            .collect(),
    }
}

/// The one table the swarm's controllers are made from: each value the mean over the tables
/// that tried it (`fresh`: the untried table).
fn fleet(tables: &[QTable], fresh: &QTable) -> QTable {
    if let [table] = tables {
        return table.clone();
    }
    QTable::merge(fresh, &tables.iter().collect::<Vec<_>>())
}

/// Runs episodes and judges controllers.
struct School<'a> {
    configuration: &'a Configuration,
    command: &'a TuneCommand,
    /// Where controllers being judged are written.
    work: PathBuf,
    /// The template controllers, written into `work`.
    templates: (PathBuf, PathBuf),
    workers: usize,
}

/// One training episode: a scenario at a speed.
type Episode = (String, f32);

impl School<'_> {
    /// The runs of a training round: every training scenario at every speed.
    fn episodes(&self) -> Vec<Episode> {
        let c = self.configuration;
        c.train
            .iter()
            .flat_map(|scenario| c.vmax.iter().map(move |&vmax| (scenario.clone(), vmax)))
            .collect()
    }

    /// A run of `scenario` with the template controllers (whatever the scenario names: the
    /// tables are of the templates' rules).
    fn args(&self, scenario: &str, vmax: f32, seed: u64) -> RunArgs {
        let mut args = RunArgs::new(scenario.to_string());
        args.algorithm = self.command.base;
        args.vmax = Some(vmax);
        args.seed = Some(seed);
        args.max_steps = self.configuration.max_steps;
        args.flc1 = Some(self.templates.0.clone());
        args.flc2 = Some(self.templates.1.clone());
        args
    }

    /// The most robots of any training scenario.
    fn most_robots(&self) -> Result<usize, TuneError> {
        let mut most = 0;
        for (scenario, vmax) in self.episodes() {
            let args = self.args(&scenario, vmax, 1);
            let loaded = args
                .scenario()
                .map_err(|source| TuneError::Scenario { scenario, source })?;
            most = most.max(loaded.robots.len());
        }
        Ok(most)
    }

    /// One episode, its robots learning from `tables`: its score and its learners.
    fn episode(
        &self,
        tables: &[QTable],
        (scenario, vmax): &Episode,
        seed: u64,
        rates: Rates,
        (round, episode): (usize, usize),
    ) -> Result<(Score, Vec<Learner>), TuneError> {
        let args = self.args(scenario, *vmax, seed);
        let robots = args
            .scenario()
            .map_err(|source| TuneError::Scenario {
                scenario: scenario.clone(),
                source,
            })?
            .robots
            .len();
        let learners = (0..robots)
            .map(|robot| {
                let table = tables.get(robot).unwrap_or(&tables[0]).clone();
                Learner::new(
                    table,
                    rates,
                    self.configuration.learn.controllers(),
                    draws(self.configuration.seed, round, episode, robot),
                )
            })
            .collect();
        let stepped = self.stepped(&args, learners)?;
        let max_steps = args.scenario().map_or(stepped.report.steps, |s| s.max_steps);
        Ok((Score::of(&stepped.report, max_steps), stepped.learners))
    }

    fn stepped(&self, args: &RunArgs, learners: Vec<Learner>) -> Result<crate::stepped::Stepped, TuneError> {
        crate::stepped::run(args, learners, self.configuration.reward).map_err(|source| TuneError::Stepped {
            scenario: args.scenario.clone(),
            vmax: args.vmax.unwrap_or_default(),
            seed: args.seed.unwrap_or_default(),
            source: Box::new(source),
        })
    }

    /// `controllers` (not learning) on every run of `set`.
    fn judge(&self, controllers: &(Fis, Fis), set: Set, name: &str) -> Result<Score, TuneError> {
        let paths = write_controllers(&self.work.join(name), controllers)?;
        let c = self.configuration;
        let runs = match set {
            Set::Train => runs_of(&c.train, &c.vmax, &c.train_seeds),
            Set::Test => runs_of(&c.test, &c.vmax, &c.test_seeds),
        };
        let scores = parallel(runs.len(), self.workers, |i| {
            let (scenario, vmax, seed) = &runs[i];
            let mut args = self.args(scenario, *vmax, *seed);
            args.flc1 = Some(paths.0.clone());
            args.flc2 = Some(paths.1.clone());
            let stepped = self.stepped(&args, Vec::new())?;
            let max_steps = args.scenario().map_or(stepped.report.steps, |s| s.max_steps);
            Ok(Score::of(&stepped.report, max_steps))
        })?;
        Ok(sum(&scores))
    }
}

/// Writes `controllers` into `dir` as flc1.fis and flc2.fis; their paths.
fn write_controllers(dir: &Path, controllers: &(Fis, Fis)) -> Result<(PathBuf, PathBuf), TuneError> {
    std::fs::create_dir_all(dir).map_err(|source| TuneError::Write {
        path: dir.to_path_buf(),
        source,
    })?;
    let paths = (dir.join("flc1.fis"), dir.join("flc2.fis"));
    for (path, fis) in [(&paths.0, &controllers.0), (&paths.1, &controllers.1)] {
        write_atomically(path, &fis_file::write(fis))?;
    }
    Ok(paths)
}

/// The seed of robot `robot`'s draws in episode `episode` of round `round`: every learner its
/// own stream, the same however the episodes fall on the workers.
fn draws(seed: u64, round: usize, episode: usize, robot: usize) -> u64 {
    // SplitMix64's finaliser over the four numbers packed together.
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add((round as u64) << 40 | (episode as u64) << 20 | robot as u64);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The checkpoint at `path` if it is of `configuration`; `None` if there is none.
fn read_checkpoint(
    path: &Path,
    configuration: &Configuration,
    templates: &(Fis, Fis),
) -> Result<Option<Checkpoint>, TuneError> {
    let Some(checkpoint) = super::read_json::<Checkpoint>(path, super::Method::Fql)? else {
        return Ok(None);
    };
    let bad = |why: String| TuneError::BadCheckpoint {
        path: path.to_path_buf(),
        why,
    };
    // More rounds (or fewer, down to those done) go on from the same state.
    let theirs = Configuration {
        episodes: configuration.episodes,
        ..checkpoint.configuration.clone()
    };
    super::same_configuration(path, &theirs, configuration)?;
    if checkpoint.history.len() > configuration.episodes {
        return Err(TuneError::OtherCheckpoint {
            path: path.to_path_buf(),
            what: format!("episodes: it has run {} rounds", checkpoint.history.len()),
        });
    }
    if checkpoint.tables.is_empty() || (configuration.tables == Tables::Shared && checkpoint.tables.len() != 1) {
        return Err(bad("its tables do not fit its configuration".into()));
    }
    for table in &checkpoint.tables {
        table
            .check(&templates.0, &templates.1)
            .map_err(|error| bad(error.to_string()))?;
    }
    Ok(Some(checkpoint))
}

/// The learning curve: the exploring episodes' and the greedy controllers' cost per run by
/// round, the untuned controllers' as dashed lines.
fn plot_learning_curve(path: &Path, state: &Checkpoint) -> Result<(), TuneError> {
    let series: [(&str, plotters::style::RGBColor, Vec<f64>); 2] = [
        (
            "exploring, training",
            plotters::style::BLUE,
            state.history.iter().map(|r| r.train.cost_per_run()).collect(),
        ),
        (
            "greedy, test",
            plotters::style::RED,
            state.history.iter().map(|r| r.test.cost_per_run()).collect(),
        ),
    ];
    super::plot_curves(
        path,
        "swarm tune --method fql: cost per run by round (lower is better)",
        "round",
        &series,
        (state.untuned.0.cost_per_run(), state.untuned.1.cost_per_run()),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_learner_draws_from_its_own_stream() {
        let mut seen = std::collections::BTreeSet::new();
        for round in 0..4 {
            for episode in 0..4 {
                for robot in 0..16 {
                    assert!(seen.insert(draws(1, round, episode, robot)));
                }
            }
        }
        assert_ne!(draws(1, 0, 0, 0), draws(2, 0, 0, 0));
    }

    #[test]
    fn exploration_falls_to_a_tenth_by_round_29_whatever_the_rounds() {
        let mut configuration = Configuration {
            method: super::super::Method::Fql,
            train: Vec::new(),
            test: Vec::new(),
            train_seeds: vec![1],
            test_seeds: vec![2],
            vmax: vec![20.0],
            base: "orca-fl".into(),
            max_steps: None,
            episodes: 11,
            tables: Tables::PerRobot,
            learn: Learn::Both,
            rates: Rates::default(),
            reward: Reward::default(),
            seed: 1,
            flc1: String::new(),
            flc2: String::new(),
            scenario_texts: Vec::new(),
        };
        assert_eq!(epsilon_of(&configuration, 0), 0.1);
        assert!((epsilon_of(&configuration, 29) - 0.01).abs() < 1e-12);
        assert!((epsilon_of(&configuration, 100) - 0.01).abs() < 1e-12);
        // However many rounds are asked for.
        let at_ten = epsilon_of(&configuration, 10);
        configuration.episodes = 100;
        assert_eq!(epsilon_of(&configuration, 10), at_ten);
    }
}
