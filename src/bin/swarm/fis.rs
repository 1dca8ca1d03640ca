//! `swarm fis`: the fuzzy inference systems in MATLAB's .fis format, evaluated, shown in words
//! and plotted as control surfaces.

use std::error::Error;

use clap::{Args, Subcommand};
use plotters::drawing::DrawingAreaErrorKind;

use crate::output::{Outcome, print};

/// `swarm fis`.
#[derive(Args)]
pub struct FisArgs {
    #[command(subcommand)]
    command: FisCommand,
}

impl FisArgs {
    /// Runs it.
    pub fn execute(&self) -> Outcome {
        match &self.command {
            FisCommand::Eval { fis, inputs, matlab } => fis_eval(fis, inputs, *matlab),
            FisCommand::Show { fis } => fis_show(fis),
            FisCommand::Surface {
                fis,
                out,
                x,
                y,
                fixed,
                points,
            } => fis_surface(fis, out, *x, *y, *fixed, *points),
        }
    }
}

#[derive(Subcommand)]
enum FisCommand {
    /// Evaluate: inputs as arguments, or CSV rows on stdin; one output row per line, at full
    /// precision.
    Eval {
        /// A .fis file, or `flc1` / `flc2`.
        fis: String,
        /// The inputs, in the system's order (none: read CSV rows from stdin).
        #[arg(allow_negative_numbers = true)]
        inputs: Vec<f64>,
        /// MATLAB's 101-point sampled defuzzification instead of the exact one.
        #[arg(long)]
        matlab: bool,
    },
    /// Print the variables, terms and rules in words.
    Show {
        /// A .fis file, or `flc1` / `flc2`.
        fis: String,
    },
    /// Plot the control surface of the first output over two inputs, the others fixed.
    Surface {
        /// A .fis file, or `flc1` / `flc2`.
        fis: String,
        /// The picture: .svg or .png (text needs a TrueType font, see ORCA_SWARM_FONT).
        #[arg(long)]
        out: String,
        /// The input along the first axis (1-based).
        #[arg(long, default_value_t = 1)]
        x: usize,
        /// The input along the second axis (1-based).
        #[arg(long, default_value_t = 2)]
        y: usize,
        /// The value of the other inputs (default: the middle of each range).
        #[arg(long, allow_negative_numbers = true)]
        fixed: Option<f64>,
        /// Grid points per axis.
        #[arg(long, default_value_t = 41)]
        points: usize,
    },
}

fn load_fis(name: &str) -> Result<agent::fuzzy::Fis, Box<dyn Error>> {
    let text = match name {
        "flc1" => agent::controllers::FLC1.to_string(),
        "flc2" => agent::controllers::FLC2.to_string(),
        path => std::fs::read_to_string(path).map_err(|error| format!("cannot read {path}: {error}"))?,
    };
    Ok(agent::fuzzy::fis_file::parse(&text).map_err(|error| format!("{name}: {error}"))?)
}

fn fis_eval(name: &str, inputs: &[f64], matlab: bool) -> Outcome {
    use agent::fuzzy::Resolution;
    let fis = load_fis(name)?;
    let resolution = if matlab {
        Resolution::Samples(101)
    } else {
        Resolution::Exact
    };
    let row = |values: &[f64]| -> Result<String, Box<dyn Error>> {
        let outputs = fis.evaluate(values, resolution).map_err(|error| error.to_string())?;
        Ok(outputs.iter().map(|y| format!("{y:?}")).collect::<Vec<_>>().join(","))
    };
    if !inputs.is_empty() {
        return print(&format!("{}\n", row(inputs)?));
    }
    let mut text = String::new();
    for (number, line) in std::io::stdin().lines().enumerate() {
        let line = line.map_err(|error| format!("reading stdin: {error}"))?;
        if line.trim().is_empty() {
            continue;
        }
        let values: Vec<f64> = line
            .split(',')
            .map(|field| field.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|error| format!("stdin line {}: {error}", number + 1))?;
        text += &row(&values).map_err(|error| format!("stdin line {}: {error}", number + 1))?;
        text.push('\n');
    }
    print(&text)
}

/// A control surface sampled on a grid, ready to draw.
struct Surface {
    caption: String,
    x_range: [f64; 2],
    y_range: [f64; 2],
    z_range: [f64; 2],
    xs: Vec<f64>,
    ys: Vec<f64>,
    /// values[i][j] at (xs[i], ys[j]).
    values: Vec<Vec<f64>>,
}

/// The control surface as a 3-D plot, like MATLAB's `gensurf`.
fn fis_surface(name: &str, out: &str, x: usize, y: usize, fixed: Option<f64>, points: usize) -> Outcome {
    use plotters::prelude::*;
    let fis = load_fis(name)?;
    let inputs = fis.inputs.len();
    if x == 0 || y == 0 || x > inputs || y > inputs || x == y {
        return Err(format!("--x and --y must be two different inputs between 1 and {inputs}").into());
    }
    if fis.outputs.is_empty() {
        return Err("the system has no output".into());
    }
    let png = out.ends_with(".png");
    if !png && !out.ends_with(".svg") {
        return Err(format!("--out must end in .svg or .png, got {out}").into());
    }
    observer::plot::register_font()?;
    let points = points.clamp(2, 400);
    let (xi, yi) = (x - 1, y - 1);
    let base: Vec<f64> = fis
        .inputs
        .iter()
        .map(|v| fixed.unwrap_or(0.5 * (v.range[0] + v.range[1])))
        .collect();
    let axis = |i: usize| -> Vec<f64> {
        let [lo, hi] = fis.inputs[i].range;
        (0..points)
            .map(|k| lo + (hi - lo) * k as f64 / (points - 1) as f64)
            .collect()
    };
    let (xs, ys) = (axis(xi), axis(yi));
    let mut values = Vec::with_capacity(xs.len());
    let mut point = base.clone();
    for &a in &xs {
        let mut column = Vec::with_capacity(ys.len());
        for &b in &ys {
            point[xi] = a;
            point[yi] = b;
            let value = fis
                .evaluate(&point, agent::fuzzy::Resolution::Exact)
                .map_err(|e| e.to_string())?;
            column.push(value[0]);
        }
        values.push(column);
    }
    let others: Vec<String> = (0..inputs)
        .filter(|&i| i != xi && i != yi)
        .map(|i| format!("{} = {}", fis.inputs[i].name, base[i]))
        .collect();
    let mut caption = format!(
        "{}: {} over {} and {}",
        fis.name, fis.outputs[0].name, fis.inputs[xi].name, fis.inputs[yi].name
    );
    if !others.is_empty() {
        caption += &format!(" ({})", others.join(", "));
    }
    let surface = Surface {
        caption,
        x_range: fis.inputs[xi].range,
        y_range: fis.inputs[yi].range,
        z_range: fis.outputs[0].range,
        xs,
        ys,
        values,
    };
    let size = (900, 700);
    let drawn = if png {
        draw_surface(BitMapBackend::new(out, size).into_drawing_area(), &surface).map_err(|error| error.to_string())
    } else {
        draw_surface(SVGBackend::new(out, size).into_drawing_area(), &surface).map_err(|error| error.to_string())
    };
    Ok(drawn.map_err(|error| format!("drawing {out}: {error}"))?)
}

fn draw_surface<DB: plotters::prelude::DrawingBackend>(
    area: plotters::prelude::DrawingArea<DB, plotters::coord::Shift>,
    surface: &Surface,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    DB::ErrorType: 'static,
{
    use plotters::prelude::*;
    area.fill(&WHITE)?;
    let [zlo, zhi] = surface.z_range;
    let mut chart = ChartBuilder::on(&area)
        .caption(surface.caption.as_str(), ("sans-serif", 20))
        .margin(20)
        .build_cartesian_3d(
            surface.x_range[0]..surface.x_range[1],
            zlo..zhi,
            surface.y_range[0]..surface.y_range[1],
        )?;
    chart.with_projection(|mut projection| {
        projection.yaw = 0.6;
        projection.pitch = 0.35;
        projection.scale = 0.85;
        projection.into_matrix()
    });
    chart.configure_axes().draw()?;
    // Look a value up on the grid (the series asks for exactly the grid points).
    let index = |axis: &[f64], v: f64| axis.iter().position(|&a| a == v).unwrap_or(0);
    let value = |a: f64, b: f64| surface.values[index(&surface.xs, a)][index(&surface.ys, b)];
    chart.draw_series(
        SurfaceSeries::xoz(surface.xs.iter().copied(), surface.ys.iter().copied(), value).style_func(&|&v| {
            let share = ((v - zlo) / (zhi - zlo)).clamp(0.0, 1.0);
            HSLColor(0.66 * (1.0 - share), 0.8, 0.5).mix(0.9).filled()
        }),
    )?;
    area.present()
}

fn fis_show(name: &str) -> Outcome {
    let fis = load_fis(name)?;
    let mut text = format!(
        "{}: {} inputs, {} outputs, {} rules\n",
        fis.name,
        fis.inputs.len(),
        fis.outputs.len(),
        fis.rules.len()
    );
    for (kind, variables) in [("input", &fis.inputs), ("output", &fis.outputs)] {
        for variable in variables.iter() {
            text += &format!(
                "{kind} {} in [{}, {}]:",
                variable.name, variable.range[0], variable.range[1]
            );
            for term in &variable.terms {
                text += &format!(
                    " {} {}{:?}",
                    term.name,
                    term.membership.matlab_name(),
                    term.membership.params()
                );
            }
            text.push('\n');
        }
    }
    let clause = |variable: &agent::fuzzy::Variable, term: i32| {
        let name = &variable.terms[term.unsigned_abs() as usize - 1].name;
        if term < 0 {
            format!("{} is not {name}", variable.name)
        } else {
            format!("{} is {name}", variable.name)
        }
    };
    for (index, rule) in fis.rules.iter().enumerate() {
        let joiner = match rule.connection {
            agent::fuzzy::Connection::And => " and ",
            agent::fuzzy::Connection::Or => " or ",
        };
        let conditions: Vec<String> = rule
            .antecedent
            .iter()
            .zip(&fis.inputs)
            .filter(|(term, _)| **term != 0)
            .map(|(&term, variable)| clause(variable, term))
            .collect();
        let conclusions: Vec<String> = rule
            .consequent
            .iter()
            .zip(&fis.outputs)
            .filter(|(term, _)| **term != 0)
            .map(|(&term, variable)| clause(variable, term))
            .collect();
        text += &format!(
            "{:>3}. if {} then {} ({})\n",
            index + 1,
            conditions.join(joiner),
            conclusions.join(" and "),
            rule.weight
        );
    }
    print(&text)
}
