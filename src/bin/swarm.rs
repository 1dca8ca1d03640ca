//! `swarm`: the orca-swarm launcher and tools.

use std::io::{BufWriter, Write};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use world::scenario::{BUILTIN, OrcaVariant, Scenario};

#[derive(Parser)]
#[command(name = "swarm", version, about = "Decentralized multi-robot collision avoidance (ORCA, ORCA-FL)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fuzzy inference systems in MATLAB's .fis format (`flc1`, `flc2` name the built-in ones).
    Fis {
        #[command(subcommand)]
        command: FisCommand,
    },
    /// List the built-in scenarios.
    Scenarios,
    /// Check a scenario (a built-in name or a .toml path) and summarise it.
    Check {
        /// Built-in name or path to a .toml file.
        scenario: String,
        /// Print the scenario as resolved (every robot, obstacles as the polygons ORCA avoids)
        /// as JSON; infinite limits are null.
        #[arg(long)]
        json: bool,
    },
    /// Run a scenario in one process (no transport, no noise) and print a summary.
    Simulate {
        /// Built-in name or path to a .toml file.
        scenario: String,
        /// `orca` or `orca-fl` (the paper's fuzzy responsibility and prediction).
        #[arg(long, default_value = "orca-fl", value_parser = ["orca", "orca-fl"])]
        algorithm: String,
        /// Robot speed limit and preferred speed (m/s), instead of the scenario's.
        #[arg(long)]
        vmax: Option<f32>,
        /// Stop after this many steps at the latest, instead of the scenario's `max_steps`.
        #[arg(long)]
        max_steps: Option<u64>,
    },
    /// Run a scenario in one process with ORCA and print, per step, what every robot knew and
    /// chose, as JSON lines: {"tick", "robots": [[x, y, vx, vy, pref_vx, pref_vy, new_vx,
    /// new_vy], ...]} (what RVO2 needs to repeat each decision).
    StepLog {
        /// Built-in name or path to a .toml file.
        scenario: String,
        /// Stop after this many steps (default: the scenario's end).
        #[arg(long)]
        steps: Option<u64>,
        /// Robot speed limit and preferred speed (m/s), instead of the scenario's.
        #[arg(long)]
        vmax: Option<f32>,
        /// ORCA's rules: `rvo2` (exactly RVO2's) or `corrected`, instead of the scenario's.
        #[arg(long, value_parser = ["rvo2", "corrected"])]
        orca: Option<String>,
    },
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
}

fn load_fis(name: &str) -> Result<agent::fuzzy::Fis, String> {
    let text = match name {
        "flc1" => agent::controllers::FLC1.to_string(),
        "flc2" => agent::controllers::FLC2.to_string(),
        path => std::fs::read_to_string(path).map_err(|error| format!("cannot read {path}: {error}"))?,
    };
    agent::fuzzy::fis_file::parse(&text).map_err(|error| format!("{name}: {error}"))
}

fn fis_eval(name: &str, inputs: &[f64], matlab: bool) -> Result<(), String> {
    use agent::fuzzy::Resolution;
    let fis = load_fis(name)?;
    let resolution = if matlab { Resolution::Samples(101) } else { Resolution::Exact };
    let row = |values: &[f64]| -> Result<String, String> {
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

fn fis_show(name: &str) -> Result<(), String> {
    let fis = load_fis(name)?;
    let mut text = format!("{}: {} inputs, {} outputs, {} rules\n", fis.name, fis.inputs.len(), fis.outputs.len(), fis.rules.len());
    for (kind, variables) in [("input", &fis.inputs), ("output", &fis.outputs)] {
        for variable in variables.iter() {
            text += &format!("{kind} {} in [{}, {}]:", variable.name, variable.range[0], variable.range[1]);
            for term in &variable.terms {
                text += &format!(" {} {}{:?}", term.name, term.membership.matlab_name(), term.membership.params());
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

fn load(name: &str, vmax: Option<f32>) -> Result<Scenario, String> {
    let scenario = Scenario::load(name).map_err(|error| error.to_string())?;
    match vmax {
        Some(v) if !(v.is_finite() && v > 0.0) => Err(format!("--vmax must be a positive number, got {v}")),
        Some(v) => Ok(scenario.with_vmax(v)),
        None => Ok(scenario),
    }
}

fn policy(algorithm: &str, scenario: &Scenario) -> Result<agent::policy::Policy, String> {
    match algorithm {
        "orca" => Ok(agent::policy::Policy::Orca),
        _ => agent::controllers::orca_fl(&scenario.fuzzy, scenario.sensing.range)
            .map(agent::policy::Policy::OrcaFl)
            .map_err(|error| error.to_string()),
    }
}

fn simulate(scenario: &Scenario, algorithm: &str) -> Result<(), String> {
    let mut runner = agent::runner::Runner::with_policy(scenario, policy(algorithm, scenario)?);
    let began = std::time::Instant::now();
    // Closest approach between two robots' surfaces at any tick.
    let mut min_gap = f32::INFINITY;
    let mut positions = Vec::new();
    let mut grid = agent::orca::NeighborGrid::default();
    let mut nearest = agent::orca::NearestNeighbors::default();
    let max_radius = scenario.robots.iter().map(|r| r.params.radius).fold(0.0, f32::max);
    runner.run(|r| {
        positions.clear();
        positions.extend(r.bodies().iter().map(|b| b.position));
        grid.rebuild(&positions, 4.0 * max_radius + 1.0);
        for (id, &p) in positions.iter().enumerate() {
            nearest.reset(1, 4.0 * max_radius + 1.0);
            grid.query(p, id, &mut nearest);
            for &(dist_sq, other) in nearest.entries() {
                let gap = dist_sq.sqrt()
                    - scenario.robots[id].params.radius
                    - scenario.robots[other].params.radius;
                min_gap = min_gap.min(gap);
            }
        }
    });
    let wall = began.elapsed().as_secs_f64();
    let arrived = scenario
        .robots
        .iter()
        .zip(runner.bodies())
        .filter(|(spec, body)| body.position.distance(spec.goal) <= spec.params.goal_tolerance)
        .count();
    let robot_steps = runner.tick() as f64 * scenario.robots.len() as f64;
    let gap = if min_gap.is_finite() { format!("{min_gap:.3} m") } else { "-".into() };
    print(&format!(
        "scenario          {}\nalgorithm         {algorithm}\nrobots            {}\nsteps             {}{}\nsimulated time    {:.2} s\n\
         arrived           {arrived} of {}\nclosest robots    {gap} between surfaces (negative: overlap)\n\
         fallback choices  {} robot-steps\nwall time         {wall:.3} s ({:.0} ns per robot-step)\n",
        scenario.name,
        scenario.robots.len(),
        runner.tick(),
        if runner.all_arrived() { "" } else { " (max_steps reached)" },
        runner.tick() as f64 * f64::from(scenario.dt),
        scenario.robots.len(),
        runner.fallbacks(),
        wall * 1e9 / robot_steps.max(1.0),
    ))
}

fn step_log(scenario: &Scenario, steps: Option<u64>) -> std::io::Result<()> {
    let mut runner = agent::runner::Runner::new(scenario);
    let limit = steps.unwrap_or(u64::MAX);
    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    while runner.tick() < limit && !runner.finished() {
        runner.step();
        let robots: Vec<[f32; 8]> = runner
            .last_step()
            .iter()
            .map(|s| {
                [
                    s.body.position.x,
                    s.body.position.y,
                    s.body.velocity.x,
                    s.body.velocity.y,
                    s.preferred_velocity.x,
                    s.preferred_velocity.y,
                    s.chosen.x,
                    s.chosen.y,
                ]
            })
            .collect();
        let line = serde_json::json!({ "tick": runner.tick() - 1, "robots": robots });
        writeln!(out, "{line}")?;
    }
    out.flush()
}

/// A closed pipe on stdout (`swarm ... | head`) ends the output quietly; other errors are errors.
fn quiet_pipe(result: std::io::Result<()>) -> Result<(), String> {
    match result {
        Err(error) if error.kind() != std::io::ErrorKind::BrokenPipe => {
            Err(format!("writing to stdout: {error}"))
        }
        _ => Ok(()),
    }
}

fn print(text: &str) -> Result<(), String> {
    let mut stdout = std::io::stdout().lock();
    quiet_pipe(stdout.write_all(text.as_bytes()).and_then(|()| stdout.flush()))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Fis {
            command: FisCommand::Eval { fis, inputs, matlab },
        } => fis_eval(&fis, &inputs, matlab),
        Command::Fis {
            command: FisCommand::Show { fis },
        } => fis_show(&fis),
        Command::Scenarios => {
            let mut text = String::new();
            for (name, _) in BUILTIN {
                match Scenario::load(name) {
                    Ok(scenario) => text += &format!("{name:<14} {}\n", scenario.description),
                    Err(error) => text += &format!("{name:<14} (broken: {error})\n"),
                }
            }
            print(&text)
        }
        Command::Check { scenario, json: true } => load(&scenario, None).and_then(|s| {
            let resolved = serde_json::json!({
                "scenario": &s,
                "obstacle_polygons": s.obstacle_polygons(),
            });
            print(&format!("{resolved}\n"))
        }),
        Command::Check { scenario, json: false } => load(&scenario, None).and_then(|s| {
            print(&format!(
                "{}: {} robots, {} obstacles, {} movers, dt {} s, at most {} steps\n",
                s.name,
                s.robots.len(),
                s.obstacles.len(),
                s.movers.len(),
                s.dt,
                s.max_steps
            ))
        }),
        Command::Simulate {
            scenario,
            algorithm,
            vmax,
            max_steps,
        } => load(&scenario, vmax).and_then(|mut s| {
            if let Some(limit) = max_steps {
                s.max_steps = limit;
            }
            simulate(&s, &algorithm)
        }),
        Command::StepLog {
            scenario,
            steps,
            vmax,
            orca,
        } => load(&scenario, vmax).and_then(|mut s| {
            match orca.as_deref() {
                Some("rvo2") => s.orca = OrcaVariant::Rvo2,
                Some(_) => s.orca = OrcaVariant::Corrected,
                None => {}
            }
            quiet_pipe(step_log(&s, steps))
        }),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("swarm: {message}");
            ExitCode::FAILURE
        }
    }
}
