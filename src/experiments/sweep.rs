//! `swarm sweep`: collisions against vmax for ORCA and ORCA-FL, to find the speed above which
//! one beats the other (the paper's "threshold").

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Args;
use plotters::prelude::*;
use serde::Serialize;

use super::{Batch, Config, Outcome, RunError, algorithm_name, progress, run_config};
use crate::launch;
use crate::options::{AlgorithmArg, SensingArg, TransportKind};

/// `swarm sweep`.
#[derive(Args, Clone, Debug)]
pub struct SweepCommand {
    /// A built-in scenario name or a .toml path.
    pub scenario: String,
    /// The speeds (m/s): `start:stop:step` (stop included) or a list `10,20,30`.
    #[arg(long, default_value = "5:40:5")]
    pub vmax: String,
    /// Runs per speed and algorithm, one per seed of the sensing noise (seeds 1..=K).
    #[arg(long, default_value_t = 5)]
    pub seeds: u64,
    /// The algorithms compared.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "orca,orca-fl")]
    pub algorithms: Vec<AlgorithmArg>,
    /// Draw collisions against vmax here (.svg or .png).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Write the points as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the table as Markdown here too.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Stop each run after this many steps at the latest.
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// The transport of the runs.
    #[arg(long, value_enum, default_value_t = TransportKind::Ipc)]
    pub transport: TransportKind,
    /// `noisy` (the scenario's sensing noise) or `ideal` (none: the seeds then differ only
    /// where the scenario has radio loss).
    #[arg(long, value_enum, default_value_t = SensingArg::Noisy)]
    pub sensing: SensingArg,
    /// Overlaps shallower than this are contact, not collision (m; the observer's default
    /// 0.0001 otherwise).
    #[arg(long)]
    pub contact_tolerance: Option<f32>,
}

/// One point of the sweep.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Point {
    /// m/s.
    pub vmax: f32,
    /// `orca` or `orca-fl`.
    pub algorithm: String,
    /// Everything measured.
    pub outcome: Outcome,
}

/// Parses `5:40:5` (stop included) or `10,20,30` into speeds.
pub fn parse_speeds(text: &str) -> Result<Vec<f32>, String> {
    let number = |part: &str| {
        part.trim()
            .parse::<f32>()
            .ok()
            .filter(|value| value.is_finite() && *value > 0.0)
            .ok_or_else(|| format!("`{part}` is not a positive speed"))
    };
    let parts: Vec<&str> = text.split(':').collect();
    let speeds = match parts[..] {
        [start, stop, step] => {
            let (start, stop, step) = (number(start)?, number(stop)?, number(step)?);
            if stop < start {
                return Err(format!("`{text}`: the range is empty"));
            }
            let count = ((stop - start) / step + 1e-4).floor() as usize + 1;
            if count > 1000 {
                return Err(format!("`{text}`: {count} speeds is too many"));
            }
            (0..count).map(|i| start + step * i as f32).collect()
        }
        [_] => text.split(',').map(number).collect::<Result<Vec<_>, _>>()?,
        _ => return Err(format!("`{text}`: expected start:stop:step or a list a,b,c")),
    };
    if speeds.is_empty() {
        return Err("no speeds".into());
    }
    Ok(speeds)
}

impl SweepCommand {
    /// Runs it.
    pub fn execute(&self) -> ExitCode {
        launch::catch_interrupts();
        match self.run() {
            Ok(points) if points.iter().all(|point| point.outcome.runs_failed == 0) => ExitCode::SUCCESS,
            Ok(_) => {
                eprintln!("swarm sweep: some runs failed (see runs_failed)");
                ExitCode::FAILURE
            }
            Err(error) => {
                eprintln!("swarm sweep: {error}");
                ExitCode::FAILURE
            }
        }
    }

    fn run(&self) -> Result<Vec<Point>, String> {
        let speeds = parse_speeds(&self.vmax)?;
        if self.algorithms.is_empty() {
            return Err("no algorithms".into());
        }
        // A bad scenario or an unusable font is an error now, not after an hour of runs.
        world::scenario::Scenario::load(&self.scenario).map_err(|error| error.to_string())?;
        if self.plot.is_some() {
            observer::plot::register_font().map_err(|error| error.to_string())?;
        }
        let batch = Batch::new(self.seeds, self.max_steps, self.transport, self.sensing, self.contact_tolerance)?;
        let bar = progress((speeds.len() * self.algorithms.len()) as u64 * self.seeds);
        let mut points = Vec::new();
        for &vmax in &speeds {
            for &algorithm in &self.algorithms {
                let label = format!("{vmax} m/s {}", algorithm_name(algorithm));
                if let Some(bar) = &bar {
                    bar.set_message(label.clone());
                }
                let config = Config {
                    scenario: self.scenario.clone(),
                    vmax,
                    algorithm,
                };
                let outcome = run_config(&config, &batch, || {
                    if let Some(bar) = &bar {
                        bar.inc(1);
                    }
                })
                .map_err(|error| match error {
                    RunError::Interrupted => "interrupted".to_string(),
                    other => format!("{label}: {other}"),
                })?;
                if bar.is_none() {
                    eprintln!("{label}: {} collisions", outcome.collisions.display(1));
                }
                points.push(Point {
                    vmax,
                    algorithm: algorithm_name(algorithm).to_string(),
                    outcome,
                });
            }
        }
        if let Some(bar) = &bar {
            bar.finish_and_clear();
        }
        let mut table = markdown(&self.scenario, &points, self.seeds);
        if self.sensing == SensingArg::Ideal {
            table.push_str("Ideal sensing: no noise.\n");
        }
        print!("{table}");
        if let Some(path) = &self.out {
            std::fs::write(path, &table).map_err(|error| format!("cannot write {}: {error}", path.display()))?;
        }
        if let Some(path) = &self.json {
            let json = serde_json::to_string_pretty(&points).map_err(|error| error.to_string())?;
            std::fs::write(path, json + "\n").map_err(|error| format!("cannot write {}: {error}", path.display()))?;
        }
        if let Some(path) = &self.plot {
            plot(path, &self.scenario, &points, self.seeds)?;
        }
        Ok(points)
    }
}

/// The sweep as a Markdown table.
pub fn markdown(scenario: &str, points: &[Point], seeds: u64) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "| scenario | vmax | algorithm | collisions | robot-robot | steps | arrived | oscillating |");
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|");
    for point in points {
        let outcome = &point.outcome;
        let steps = outcome.steps.map_or_else(
            || "-".to_string(),
            |steps| format!("{:.0} ({}/{} runs)", steps.mean, outcome.runs_all_arrived, outcome.runs),
        );
        let _ = writeln!(
            out,
            "| {scenario} | {} | {} | {} | {} | {steps} | {:.1}/{} | {:.1} |",
            point.vmax,
            point.algorithm,
            outcome.collisions.display(1),
            outcome.robot_robot.display(1),
            outcome.arrived.mean,
            outcome.robots,
            outcome.oscillating.mean,
        );
    }
    let _ = writeln!(out, "\n{seeds} seed(s) per point; collisions: mean ± half the 95% interval over seeds.");
    out
}

/// Collisions against vmax, a line per algorithm, with the 95% intervals as bars.
pub fn plot(path: &Path, scenario: &str, points: &[Point], seeds: u64) -> Result<(), String> {
    observer::plot::register_font().map_err(|error| error.to_string())?;
    let size = (800, 500);
    let is_png = path.extension().is_some_and(|extension| extension.eq_ignore_ascii_case("png"));
    let result = if is_png {
        draw(BitMapBackend::new(path, size).into_drawing_area(), scenario, points, seeds)
    } else {
        draw(SVGBackend::new(path, size).into_drawing_area(), scenario, points, seeds)
    };
    result.map_err(|error| format!("cannot draw {}: {error}", path.display()))
}

fn draw<DB: DrawingBackend>(
    area: DrawingArea<DB, plotters::coord::Shift>,
    scenario: &str,
    points: &[Point],
    seeds: u64,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let failed = |error: &dyn std::fmt::Display| error.to_string();
    area.fill(&WHITE).map_err(|error| failed(&error))?;
    let low = |point: &Point| point.outcome.collisions.mean - point.outcome.collisions.ci95.unwrap_or(0.0);
    let high = |point: &Point| point.outcome.collisions.mean + point.outcome.collisions.ci95.unwrap_or(0.0);
    let (min_v, max_v) = points
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), point| (lo.min(point.vmax), hi.max(point.vmax)));
    let top = points.iter().map(high).fold(1.0, f64::max) * 1.1;
    let margin = ((max_v - min_v) * 0.05).max(1.0);
    let mut chart = ChartBuilder::on(&area)
        .caption(format!("{scenario}: collisions against vmax ({seeds} seeds per point, 95% intervals)"), ("sans-serif", 18))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d((min_v - margin)..(max_v + margin), 0.0..top)
        .map_err(|error| failed(&error))?;
    chart
        .configure_mesh()
        .x_desc("vmax (m/s)")
        .y_desc("collisions per run")
        .draw()
        .map_err(|error| failed(&error))?;
    let mut algorithms: Vec<&str> = points.iter().map(|point| point.algorithm.as_str()).collect();
    algorithms.dedup();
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
            .map_err(|error| failed(&error))?
            .label(*algorithm)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        chart
            .draw_series(series.iter().map(|point| Circle::new((point.vmax, point.outcome.collisions.mean), 4, color.filled())))
            .map_err(|error| failed(&error))?;
        chart
            .draw_series(series.iter().map(|point| {
                PathElement::new(vec![(point.vmax, low(point).max(0.0)), (point.vmax, high(point))], color.stroke_width(1))
            }))
            .map_err(|error| failed(&error))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|error| failed(&error))?;
    area.present().map_err(|error| failed(&error))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speeds_from_a_range_or_a_list() {
        assert_eq!(parse_speeds("5:40:5").unwrap(), vec![5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0]);
        assert_eq!(parse_speeds("10,20,30").unwrap(), vec![10.0, 20.0, 30.0]);
        assert_eq!(parse_speeds("0.5:1.5:0.5").unwrap(), vec![0.5, 1.0, 1.5]);
        assert_eq!(parse_speeds("12").unwrap(), vec![12.0]);
    }

    #[test]
    fn bad_speeds_are_errors() {
        for text in ["", "40:5:5", "5:40:0", "5:40", "a,b", "-5", "5:1e9:0.001", "NaN"] {
            assert!(parse_speeds(text).is_err(), "{text:?} accepted");
        }
    }
}
