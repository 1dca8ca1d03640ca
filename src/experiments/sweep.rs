//! `swarm sweep`: collisions against vmax for ORCA and ORCA-FL (or the `--algorithms`), to find
//! the speed above which one beats the other (the paper's "threshold"); each algorithm after the
//! first is paired by seed against the first at every speed.
//!
//! The JSON is an array of [`Point`]s; a point's `paired` is its difference against the
//! baseline (see [`Paired`]).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Args;
use plotters::prelude::*;
use serde::Serialize;

use super::{
    Batch, BatchArgs, Config, ExperimentError, Outcome, Paired, check_algorithms, check_sensings, exit_code,
    pair_with_baseline, paired_markdown,
};
use crate::launch;
use crate::options::AlgorithmArg;

/// `swarm sweep`.
#[derive(Args, Clone, Debug)]
pub struct SweepCommand {
    /// A built-in scenario name or a .toml path.
    pub scenario: String,
    /// The speeds (m/s): `start:stop:step` (stop included) or a list `10,20,30`.
    #[arg(long, default_value = "5:40:5")]
    pub vmax: String,
    /// The algorithms compared; the first is the baseline the others are paired against, seed
    /// by seed.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "orca,orca-fl")]
    pub algorithms: Vec<AlgorithmArg>,
    /// Draw collisions against vmax here (.svg or .png).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    #[command(flatten)]
    pub batch: BatchArgs,
}

/// One point of the sweep.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Point {
    /// m/s.
    pub vmax: f32,
    /// The algorithm's name.
    pub algorithm: String,
    /// Everything measured.
    pub outcome: Outcome,
    /// This algorithm against the first of `--algorithms` at this speed, paired by seed;
    /// `null` for the first itself.
    pub paired: Option<Paired>,
}

/// The most speeds a sweep takes.
pub const MAX_SPEEDS: usize = 1000;

/// Parses `5:40:5` (stop included) or `10,20,30` into speeds.
/// What is wrong with `--vmax`'s speeds.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum SpeedsError {
    /// A part is not a positive speed.
    #[error("`{0}` is not a positive speed")]
    NotASpeed(String),
    /// A range whose stop is below its start.
    #[error("`{0}`: the range is empty")]
    EmptyRange(String),
    /// More than [`MAX_SPEEDS`].
    #[error("`{0}`: more than {MAX_SPEEDS} speeds")]
    TooMany(String),
    /// Neither a range nor a list.
    #[error("`{0}`: expected start:stop:step or a list a,b,c")]
    Form(String),
    /// Nothing at all.
    #[error("no speeds")]
    None,
}

pub fn parse_speeds(text: &str) -> Result<Vec<f32>, SpeedsError> {
    let number = |part: &str| {
        part.trim()
            .parse::<f32>()
            .ok()
            .filter(|value| value.is_finite() && *value > 0.0)
            .ok_or_else(|| SpeedsError::NotASpeed(part.to_string()))
    };
    let parts: Vec<&str> = text.split(':').collect();
    let speeds = match parts[..] {
        [start, stop, step] => {
            let (start, stop, step) = (number(start)?, number(stop)?, number(step)?);
            if stop < start {
                return Err(SpeedsError::EmptyRange(text.to_string()));
            }
            let (start, stop, step) = (f64::from(start), f64::from(stop), f64::from(step));
            let steps = ((stop - start) / step + 1e-4).floor();
            if !(steps < MAX_SPEEDS as f64) {
                return Err(SpeedsError::TooMany(text.to_string()));
            }
            // Computed in f64 and rounded to 1e-4 m/s, so that 0.1 steps read 0.7, not 0.70000005.
            (0..=steps as usize)
                .map(|i| ((start + step * i as f64) * 1e4).round() as f32 / 1e4)
                .collect()
        }
        [_] => text.split(',').map(number).collect::<Result<Vec<_>, _>>()?,
        _ => return Err(SpeedsError::Form(text.to_string())),
    };
    if speeds.is_empty() {
        return Err(SpeedsError::None);
    }
    Ok(speeds)
}

impl SweepCommand {
    /// Runs it.
    pub fn execute(&self) -> ExitCode {
        launch::catch_interrupts();
        exit_code("sweep", self.run())
    }

    fn run(&self) -> Result<Vec<Outcome>, ExperimentError> {
        let speeds = parse_speeds(&self.vmax)?;
        check_algorithms(&self.algorithms)?;
        check_sensings(&self.batch.sensing)?;
        // An unusable font is an error now, not after an hour of runs.
        if self.plot.is_some() {
            observer::plot::register_font()?;
        }
        let seeds = self.batch.seeds.unwrap_or(5);
        let batch = Batch::new(&self.batch, seeds)?;
        let sensings = &self.batch.sensing;
        let configs: Vec<Config> = speeds
            .iter()
            .flat_map(|&vmax| {
                sensings.iter().flat_map(move |&sensing| {
                    self.algorithms.iter().map(move |&algorithm| Config {
                        scenario: self.scenario.clone(),
                        vmax,
                        algorithm,
                        sensing,
                    })
                })
            })
            .collect();
        let finished = batch.run_all(&configs)?;
        let with_sensing = sensings.len() > 1;
        let paired = pair_with_baseline(&configs, &finished.outcomes, with_sensing);
        let points: Vec<Point> = configs
            .iter()
            .zip(finished.outcomes.iter().cloned())
            .zip(paired)
            .map(|((config, outcome), paired)| Point {
                vmax: config.vmax,
                algorithm: config.arm(with_sensing),
                outcome,
                paired,
            })
            .collect();
        self.batch
            .write(markdown(&self.scenario, &points, seeds), &points, &finished)?;
        if let Some(path) = &self.plot
            && let Err(error) = plot(path, &self.scenario, &points, seeds)
        {
            // Interrupted early there may be nothing to draw: the interruption is the error then.
            if !finished.interrupted {
                return Err(error);
            }
            tracing::warn!("no plot: {error}");
        }
        finished.into_result()
    }
}

/// The sweep as a Markdown table, then the paired differences.
pub fn markdown(scenario: &str, points: &[Point], seeds: u64) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "| scenario | vmax | algorithm | collisions | robot-robot | causes (all runs) | steps | arrived | oscillating | deadlocks |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|");
    for point in points {
        let outcome = &point.outcome;
        let steps = outcome.steps.map_or_else(
            || "-".to_string(),
            |steps| format!("{:.0} ({}/{} runs)", steps.mean, outcome.runs_all_arrived, outcome.runs),
        );
        let failed = outcome.failed_note();
        let _ = writeln!(
            out,
            "| {scenario} | {} | {} | {}{failed} | {} | {} | {steps} | {:.1}/{} | {:.1} | {} |",
            point.vmax,
            point.algorithm,
            outcome.collisions.display(1),
            outcome.robot_robot.display(1),
            outcome.collision_causes.display(),
            outcome.arrived.mean,
            outcome.robots,
            outcome.oscillating.mean,
            outcome.deadlocks.display(1),
        );
    }
    let _ = writeln!(
        out,
        "\n{seeds} seed(s) per point; collisions: mean ± half the 95% interval over seeds; causes: the observer's class of each collision event, summed over the runs."
    );
    let _ = writeln!(
        out,
        "\n| scenario | vmax | algorithm | success rate | time to goal (s) | path length (m) | min separation (m) | discomfort (robot-s) | position error (m RMS) |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|");
    let or_dash =
        |summary: Option<crate::experiments::Summary>| summary.map_or_else(|| "-".to_string(), |s| s.display(2));
    for point in points {
        let outcome = &point.outcome;
        let _ = writeln!(
            out,
            "| {scenario} | {} | {} | {} | {} | {} | {} | {} | {} |",
            point.vmax,
            point.algorithm,
            outcome.success_rate.display(2),
            or_dash(outcome.time_to_goal_s),
            outcome.path_length.display(1),
            or_dash(outcome.min_separation),
            outcome.discomfort_s.display(1),
            outcome
                .localization_rms
                .map_or_else(|| "-".to_string(), |summary| summary.display(3)),
        );
    }
    let _ = writeln!(
        out,
        "\nCrowdNav's metrics, mean ± half the 95% interval over seeds: success rate, the share of robots at their goals at the end; time to goal, of the robots that arrived; path length per robot; min separation, the smallest surface gap of two robots in a run; discomfort, robot-seconds within {} m of a mover (the walking person); position error, the root mean square of each broadcast position's distance from the truth in a run.",
        observer::metrics::COMFORT_DISTANCE
    );
    let paired = paired_markdown(points.iter().filter_map(|point| point.paired.as_ref()));
    if !paired.is_empty() {
        let _ = write!(out, "\n{paired}");
    }
    out
}

/// Collisions against vmax, a line per algorithm, with the 95% intervals as bars.
pub fn plot(path: &Path, scenario: &str, points: &[Point], seeds: u64) -> Result<(), ExperimentError> {
    observer::plot::register_font()?;
    // A point whose every run failed has nothing to show (its zeros are not a measurement).
    let points: Vec<Point> = points.iter().filter(|point| point.outcome.runs > 0).cloned().collect();
    if points.is_empty() {
        return Err(ExperimentError::NothingToPlot);
    }
    let points = points.as_slice();
    let size = (800, 500);
    let is_png = path
        .extension()
        .is_some_and(|extension| extension.eq_ignore_ascii_case("png"));
    let result = if is_png {
        draw(
            BitMapBackend::new(path, size).into_drawing_area(),
            scenario,
            points,
            seeds,
        )
    } else {
        draw(SVGBackend::new(path, size).into_drawing_area(), scenario, points, seeds)
    };
    result.map_err(|source| ExperimentError::Draw {
        path: path.to_path_buf(),
        source,
    })
}

fn draw<DB: DrawingBackend>(
    area: DrawingArea<DB, plotters::coord::Shift>,
    scenario: &str,
    points: &[Point],
    seeds: u64,
) -> Result<(), Box<dyn std::error::Error + Send + Sync>>
where
    DB::ErrorType: 'static,
{
    let failed =
        |error: DrawingAreaErrorKind<DB::ErrorType>| -> Box<dyn std::error::Error + Send + Sync> { Box::new(error) };
    area.fill(&WHITE).map_err(failed)?;
    let low = |point: &Point| point.outcome.collisions.mean - point.outcome.collisions.ci95.unwrap_or(0.0);
    let high = |point: &Point| point.outcome.collisions.mean + point.outcome.collisions.ci95.unwrap_or(0.0);
    let (min_v, max_v) = points
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), point| {
            (lo.min(point.vmax), hi.max(point.vmax))
        });
    let top = points.iter().map(high).fold(1.0, f64::max) * 1.1;
    let margin = ((max_v - min_v) * 0.05).max(1.0);
    let mut chart = ChartBuilder::on(&area)
        .caption(
            format!("{scenario}: collisions against vmax ({seeds} seeds per point, 95% intervals)"),
            ("sans-serif", 18),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d((min_v - margin)..(max_v + margin), 0.0..top)
        .map_err(failed)?;
    chart
        .configure_mesh()
        .x_desc("vmax (m/s)")
        .y_desc("collisions per run")
        .draw()
        .map_err(failed)?;
    let mut algorithms: Vec<&str> = points.iter().map(|point| point.algorithm.as_str()).collect();
    algorithms.sort_unstable();
    algorithms.dedup();
    for (index, algorithm) in algorithms.iter().enumerate() {
        let color = Palette99::pick(index).to_rgba();
        let series: Vec<&Point> = points.iter().filter(|point| point.algorithm == *algorithm).collect();
        chart
            .draw_series(LineSeries::new(
                series.iter().map(|point| (point.vmax, point.outcome.collisions.mean)),
                color.stroke_width(2),
            ))
            .map_err(failed)?
            .label(*algorithm)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        chart
            .draw_series(
                series
                    .iter()
                    .map(|point| Circle::new((point.vmax, point.outcome.collisions.mean), 4, color.filled())),
            )
            .map_err(failed)?;
        chart
            .draw_series(series.iter().map(|point| {
                PathElement::new(
                    vec![(point.vmax, low(point).max(0.0)), (point.vmax, high(point))],
                    color.stroke_width(1),
                )
            }))
            .map_err(failed)?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(failed)?;
    area.present().map_err(failed)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speeds_from_a_range_or_a_list() {
        assert_eq!(
            parse_speeds("5:40:5").unwrap(),
            vec![5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0]
        );
        assert_eq!(parse_speeds("10,20,30").unwrap(), vec![10.0, 20.0, 30.0]);
        assert_eq!(parse_speeds("0.5:1.5:0.5").unwrap(), vec![0.5, 1.0, 1.5]);
        assert_eq!(parse_speeds("12").unwrap(), vec![12.0]);
        assert_eq!(
            parse_speeds("0.1:0.7:0.1").unwrap(),
            vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]
        );
    }

    #[test]
    fn the_markdown_has_the_paired_table_after_the_points() {
        let run = |seed, collisions| crate::experiments::tests::result(seed, collisions, None);
        let configs: Vec<Config> = [AlgorithmArg::Orca, AlgorithmArg::OrcaFl]
            .map(|algorithm| Config {
                scenario: "circle".into(),
                vmax: 15.0,
                algorithm,
                sensing: crate::options::SensingArg::Noisy,
            })
            .to_vec();
        let outcomes = vec![
            Outcome::of(vec![run(1, 3), run(2, 5), run(3, 4)], vec![], 0.1),
            Outcome::of(vec![run(1, 1), run(2, 2), run(3, 2), run(4, 0)], vec![], 0.1),
        ];
        let paired = pair_with_baseline(&configs, &outcomes, false);
        let points: Vec<Point> = configs
            .iter()
            .zip(outcomes)
            .zip(paired)
            .map(|((config, outcome), paired)| Point {
                vmax: config.vmax,
                algorithm: config.arm(false),
                outcome,
                paired,
            })
            .collect();
        assert!(points[0].paired.is_none());
        assert_eq!(points[1].paired.as_ref().unwrap().seeds, [1, 2, 3]);
        let table = markdown("circle", &points, 3);
        let (main, second) = table
            .split_once("| scenario | vmax | arm - baseline |")
            .expect("the paired table");
        assert!(main.contains("| circle | 15 | orca-fl |"), "{table}");
        assert!(
            second.contains("| circle | 15 | orca-fl - orca | 3 | -2.33 ± 1.43 | yes |"),
            "{table}"
        );
        let json = serde_json::to_value(&points).unwrap();
        assert!(json[0]["paired"].is_null());
        assert_eq!(json[1]["paired"]["collisions_below_zero"], true);
    }

    #[test]
    fn bad_speeds_are_errors() {
        for text in [
            "",
            "40:5:5",
            "5:40:0",
            "5:40",
            "a,b",
            "-5",
            "5:1e9:0.001",
            "1:1e30:1",
            "1:3e38:1e-30",
            "NaN",
        ] {
            assert!(parse_speeds(text).is_err(), "{text:?} accepted");
        }
    }
}
