//! `swarm`: the orca-swarm launcher and tools.

use std::io::{BufWriter, Write};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use orca_swarm::options::AlgorithmArg;
use world::scenario::{BUILTIN, OrcaVariant, Scenario};

#[derive(Parser)]
#[command(
    name = "swarm",
    version,
    about = "Decentralized multi-robot collision avoidance (ORCA, ORCA-FL)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum BenchCommand {
    /// One-way latency (p50, p99) and messages per second of each transport backend.
    Transport {
        /// Round trips timed per backend and payload.
        #[arg(long, default_value_t = 2000)]
        samples: usize,
        /// Payload sizes (bytes).
        #[arg(long, value_delimiter = ',', default_value = "32,4096")]
        payloads: Vec<usize>,
        /// Backends to measure.
        #[arg(long, value_delimiter = ',', default_value = "ipc,zenoh")]
        backends: Vec<String>,
    },
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario as a swarm: the world, the observer and one agent process per robot.
    Run(orca_swarm::commands::RunCommand),
    /// Start the world of a run on this machine (it listens; agents and observer join).
    World(orca_swarm::commands::WorldCommand),
    /// Start agent processes for some robots of a run on this machine.
    Agents(orca_swarm::commands::AgentsCommand),
    /// Start one agent (what `swarm run` and `swarm agents` start per robot).
    #[command(hide = true)]
    Agent(orca_swarm::commands::AgentCommand),
    /// Start the observer of a run on this machine (start it before the world).
    Observer(orca_swarm::commands::ObserverCommand),
    /// The paper's Table III: five experiments x vmax 10, 20, 30 x the algorithms (ORCA and
    /// ORCA-FL unless --algorithms says otherwise), each run as the swarm over seeds of the
    /// sensing noise, the paper's numbers beside ours, each arm paired with the first by seed.
    Table(orca_swarm::experiments::table::TableCommand),
    /// Collisions against vmax for the algorithms on one scenario, plotted, each arm paired
    /// with the first by seed.
    Sweep(orca_swarm::experiments::sweep::SweepCommand),
    /// Measurements of the whole system.
    Bench {
        #[command(subcommand)]
        command: BenchCommand,
    },
    /// Fuzzy inference systems in MATLAB's .fis format (`flc1`, `flc2` name the built-in ones).
    Fis {
        #[command(subcommand)]
        command: FisCommand,
    },
    /// Keys and zenoh configurations for secured runs (`--secure DIR`).
    Secure {
        #[command(subcommand)]
        command: SecureCommand,
    },
    /// List the built-in scenarios.
    Scenarios,
    /// Remove what crashed runs left in iceoryx2's shared memory and directories on this
    /// machine (dead processes' nodes, and node directories a process killed while starting
    /// left, once untouched for a minute); live runs are not touched.
    Clean,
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
        /// `orca`, `orca-fl` (the paper's fuzzy responsibility and prediction), or their
        /// robust presets `orca-robust` and `orca-fl-robust`.
        #[arg(long, value_enum, default_value_t = AlgorithmArg::OrcaRobust)]
        algorithm: AlgorithmArg,
        /// Robot speed limit and preferred speed (m/s), instead of the scenario's.
        #[arg(long, allow_negative_numbers = true)]
        vmax: Option<f32>,
        /// Stop after this many steps at the latest, instead of the scenario's `max_steps`.
        #[arg(long)]
        max_steps: Option<u64>,
        /// Write the trace CSV here (`tick,time,id,x,y,vx,vy`, as `swarm run --trace`).
        #[arg(long)]
        trace: Option<std::path::PathBuf>,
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
        #[arg(long, allow_negative_numbers = true)]
        vmax: Option<f32>,
        /// ORCA's rules: `rvo2` (exactly RVO2's) or `corrected`, instead of the scenario's.
        #[arg(long, value_parser = ["rvo2", "corrected"])]
        orca: Option<String>,
    },
}

#[derive(Subcommand)]
enum SecureCommand {
    /// Make a certificate authority and, for each role (world, observer, launcher, robot-K
    /// for K in 0..N), a certificate, a private key and a complete zenoh configuration
    /// (DIR/ROLE.json5: mutual TLS and the run's access-control list) that any zenoh client
    /// opens with `Config::from_file`. Copy each machine only the files of its roles, and
    /// keep ca-key.pem off the robots.
    Init {
        /// A new (or empty) directory.
        directory: std::path::PathBuf,
        /// The roster: robots 0..N get an identity.
        #[arg(long)]
        robots: u64,
        /// How long the certificates stay valid (days).
        #[arg(long, default_value_t = 365)]
        days: u32,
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
    let resolution = if matlab {
        Resolution::Samples(101)
    } else {
        Resolution::Exact
    };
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
fn fis_surface(name: &str, out: &str, x: usize, y: usize, fixed: Option<f64>, points: usize) -> Result<(), String> {
    use plotters::prelude::*;
    let fis = load_fis(name)?;
    let inputs = fis.inputs.len();
    if x == 0 || y == 0 || x > inputs || y > inputs || x == y {
        return Err(format!(
            "--x and --y must be two different inputs between 1 and {inputs}"
        ));
    }
    if fis.outputs.is_empty() {
        return Err("the system has no output".into());
    }
    let png = out.ends_with(".png");
    if !png && !out.ends_with(".svg") {
        return Err(format!("--out must end in .svg or .png, got {out}"));
    }
    register_font()?;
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
        draw_surface(BitMapBackend::new(out, size).into_drawing_area(), &surface)
    } else {
        draw_surface(SVGBackend::new(out, size).into_drawing_area(), &surface)
    };
    drawn.map_err(|error| format!("drawing {out}: {error}"))
}

/// Plots lay out their text with a TrueType font: the one `ORCA_SWARM_FONT` names, or DejaVu
/// Sans where Debian's fonts-dejavu-core puts it.
fn register_font() -> Result<(), String> {
    const DEFAULT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
    let path = std::env::var("ORCA_SWARM_FONT").unwrap_or_else(|_| DEFAULT.to_string());
    let bytes = std::fs::read(&path).map_err(|error| {
        format!("plots need a TrueType font: cannot read {path} ({error}); set ORCA_SWARM_FONT to one")
    })?;
    // plotters keeps fonts for the life of the program.
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, bytes)
        .map_err(|_| format!("{path} is not a usable TrueType font"))
}

fn draw_surface<DB: plotters::prelude::DrawingBackend>(
    area: plotters::prelude::DrawingArea<DB, plotters::coord::Shift>,
    surface: &Surface,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    use plotters::prelude::*;
    let text = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    area.fill(&WHITE).map_err(text)?;
    let [zlo, zhi] = surface.z_range;
    let mut chart = ChartBuilder::on(&area)
        .caption(surface.caption.as_str(), ("sans-serif", 20))
        .margin(20)
        .build_cartesian_3d(
            surface.x_range[0]..surface.x_range[1],
            zlo..zhi,
            surface.y_range[0]..surface.y_range[1],
        )
        .map_err(text)?;
    chart.with_projection(|mut projection| {
        projection.yaw = 0.6;
        projection.pitch = 0.35;
        projection.scale = 0.85;
        projection.into_matrix()
    });
    chart.configure_axes().draw().map_err(text)?;
    // Look a value up on the grid (the series asks for exactly the grid points).
    let index = |axis: &[f64], v: f64| axis.iter().position(|&a| a == v).unwrap_or(0);
    let value = |a: f64, b: f64| surface.values[index(&surface.xs, a)][index(&surface.ys, b)];
    chart
        .draw_series(
            SurfaceSeries::xoz(surface.xs.iter().copied(), surface.ys.iter().copied(), value).style_func(&|&v| {
                let share = ((v - zlo) / (zhi - zlo)).clamp(0.0, 1.0);
                HSLColor(0.66 * (1.0 - share), 0.8, 0.5).mix(0.9).filled()
            }),
        )
        .map_err(text)?;
    area.present().map_err(text)
}

fn fis_show(name: &str) -> Result<(), String> {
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

fn load(name: &str, vmax: Option<f32>) -> Result<Scenario, String> {
    let scenario = Scenario::load(name).map_err(|error| error.to_string())?;
    // The controllers it names too: a scenario that passes `check` must run.
    agent::controllers::orca_fl(&scenario.fuzzy, scenario.sensing.range)
        .map_err(|error| format!("{name}: [fuzzy]: {error}"))?;
    match vmax {
        Some(v) if !(v.is_finite() && v > 0.0) => Err(format!("--vmax must be a positive number, got {v}")),
        Some(v) => Ok(scenario.with_vmax(v)),
        None => Ok(scenario),
    }
}

fn policy(algorithm: AlgorithmArg, scenario: &Scenario) -> Result<agent::policy::Policy, String> {
    if !proto::message::Algorithm::from(algorithm).uses_fuzzy() {
        return Ok(agent::policy::Policy::Orca);
    }
    agent::controllers::orca_fl(&scenario.fuzzy, scenario.sensing.range)
        .map(agent::policy::Policy::OrcaFl)
        .map_err(|error| error.to_string())
}

fn simulate(scenario: &Scenario, algorithm: AlgorithmArg, trace: Option<&std::path::Path>) -> Result<(), String> {
    let algorithm_name = algorithm.name();
    let mut runner = agent::runner::Runner::with_policy(scenario, policy(algorithm, scenario)?);
    let mut trace = match trace {
        Some(path) => {
            let file =
                std::fs::File::create(path).map_err(|error| format!("cannot write {}: {error}", path.display()))?;
            let mut writer = observer::trace::TraceWriter::new(file, scenario.dt).map_err(|error| error.to_string())?;
            writer
                .write_tick(0, runner.bodies())
                .map_err(|error| error.to_string())?;
            Some(writer)
        }
        None => None,
    };
    let mut trace_error = None;
    let began = std::time::Instant::now();
    // Closest approach between two robots' surfaces at any tick.
    let mut min_gap = f32::INFINITY;
    let mut positions = Vec::new();
    let mut grid = agent::orca::NeighborGrid::default();
    let mut nearest = agent::orca::NearestNeighbors::default();
    let max_radius = scenario.robots.iter().map(|r| r.params.radius).fold(0.0, f32::max);
    runner.run(|r| {
        if let Some(writer) = trace.as_mut()
            && let Err(error) = writer.write_tick(r.tick(), r.bodies())
        {
            trace_error.get_or_insert(error);
        }
        positions.clear();
        positions.extend(r.bodies().iter().map(|b| b.position));
        grid.rebuild(&positions, 4.0 * max_radius + 1.0);
        for (id, &p) in positions.iter().enumerate() {
            nearest.reset(1, 4.0 * max_radius + 1.0);
            grid.query(p, id, &mut nearest);
            for &(dist_sq, other) in nearest.entries() {
                let gap = dist_sq.sqrt() - scenario.robots[id].params.radius - scenario.robots[other].params.radius;
                min_gap = min_gap.min(gap);
            }
        }
    });
    let wall = began.elapsed().as_secs_f64();
    if let Some(error) = trace_error {
        return Err(format!("trace: {error}"));
    }
    if let Some(writer) = trace {
        writer.finish().map_err(|error| format!("trace: {error}"))?;
    }
    let arrived = scenario
        .robots
        .iter()
        .zip(runner.bodies())
        .filter(|(spec, body)| spec.has_arrived(**body))
        .count();
    let robot_steps = runner.tick() as f64 * scenario.robots.len() as f64;
    let gap = if min_gap.is_finite() {
        format!("{min_gap:.3} m")
    } else {
        "-".into()
    };
    print(&format!(
        "scenario          {}\nalgorithm         {algorithm_name}\nrobots            {}\nsteps             {}{}\nsimulated time    {:.2} s\n\
         arrived           {arrived} of {}\nclosest robots    {gap} between surfaces (negative: overlap)\n\
         fallback choices  {} robot-steps\nwall time         {wall:.3} s ({:.0} ns per robot-step)\n",
        scenario.name,
        scenario.robots.len(),
        runner.tick(),
        if runner.all_arrived() {
            ""
        } else {
            " (max_steps reached)"
        },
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
        Err(error) if error.kind() != std::io::ErrorKind::BrokenPipe => Err(format!("writing to stdout: {error}")),
        _ => Ok(()),
    }
}

fn print(text: &str) -> Result<(), String> {
    let mut stdout = std::io::stdout().lock();
    quiet_pipe(stdout.write_all(text.as_bytes()).and_then(|()| stdout.flush()))
}

fn bench_transport(samples: usize, payloads: &[usize], backends: &[String]) -> Result<(), String> {
    println!(
        "{:<8} {:>8} {:>12} {:>12} {:>14}",
        "backend", "payload", "p50 (us)", "p99 (us)", "messages/s"
    );
    for backend in backends {
        let kind: &'static str = match backend.as_str() {
            "ipc" => "ipc",
            "zenoh" => "zenoh",
            other => return Err(format!("no backend `{other}` (ipc, zenoh)")),
        };
        for &payload in payloads {
            let figures =
                orca_swarm::bench::transport(kind, payload, samples.max(10)).map_err(|error| error.to_string())?;
            println!(
                "{:<8} {:>8} {:>12.1} {:>12.1} {:>14.0}",
                figures.backend, figures.payload, figures.p50_us, figures.p99_us, figures.messages_per_second
            );
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    orca_swarm::commands::init_logging();
    let result = match cli.command {
        Command::Run(command) => return command.execute(),
        Command::Table(command) => return command.execute(),
        Command::Sweep(command) => return command.execute(),
        Command::World(command) => return command.execute(),
        Command::Agents(command) => return command.execute(),
        Command::Agent(command) => return command.execute(),
        Command::Observer(command) => return command.execute(),
        Command::Bench {
            command:
                BenchCommand::Transport {
                    samples,
                    payloads,
                    backends,
                },
        } => bench_transport(samples, &payloads, &backends),
        Command::Fis {
            command: FisCommand::Eval { fis, inputs, matlab },
        } => fis_eval(&fis, &inputs, matlab),
        Command::Fis {
            command: FisCommand::Show { fis },
        } => fis_show(&fis),
        Command::Fis {
            command:
                FisCommand::Surface {
                    fis,
                    out,
                    x,
                    y,
                    fixed,
                    points,
                },
        } => fis_surface(&fis, &out, x, y, fixed, points),
        Command::Clean => proto::ipc::clean(orca_swarm::launch::ORPHANED_NODE_AGE)
            .map_err(|error| error.to_string())
            .and_then(|cleaned| {
                print(&format!(
                    "removed {} dead nodes and {} orphaned node directories\n",
                    cleaned.dead_nodes, cleaned.orphaned_directories
                ))
            }),
        Command::Secure {
            command:
                SecureCommand::Init {
                    directory,
                    robots,
                    days,
                },
        } => proto::secure::init(&directory, robots, days)
            .map_err(|error| error.to_string())
            .and_then(|directory| {
                print(&format!(
                    "wrote a certificate authority and the keys and zenoh configurations of the world, observer, \
                     launcher and robots 0..{robots} to {}\n",
                    directory.display()
                ))
            }),
        Command::Scenarios => {
            let mut text = String::new();
            let width = BUILTIN.iter().map(|(name, _)| name.len()).max().unwrap_or(0);
            for (name, _) in BUILTIN {
                match Scenario::load(name) {
                    Ok(scenario) => text += &format!("{name:<width$} {}\n", scenario.description),
                    Err(error) => text += &format!("{name:<width$} (broken: {error})\n"),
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
            trace,
        } => load(&scenario, vmax).and_then(|mut s| {
            if let Some(limit) = max_steps {
                s.max_steps = limit;
            }
            let s = proto::message::Algorithm::from(algorithm)
                .configure(s)
                .map_err(|error| error.to_string())?;
            simulate(&s, algorithm, trace.as_deref())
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
