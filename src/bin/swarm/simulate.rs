//! `swarm simulate`: a scenario run in one process (the in-process runner: no transport, no
//! noise), summarised.

use std::error::Error;
use std::path::PathBuf;

use clap::Args;
use orca_swarm::options::AlgorithmArg;
use world::scenario::Scenario;

use crate::output::{Outcome, load, print};

/// `swarm simulate`.
#[derive(Args)]
pub struct SimulateArgs {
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
    trace: Option<PathBuf>,
    /// `exact`: every robot knows every state of the step; `lidar`: each knows itself from
    /// drifting odometry and a LIDAR scan matched against the map, the movers only from its
    /// scans, the others from their beliefs (`agent::localize`).
    #[arg(long, value_enum, default_value_t = RunnerSensing::Exact)]
    sensing: RunnerSensing,
    /// The seed of the noise of the LIDAR and odometry, instead of the scenario's.
    #[arg(long)]
    seed: Option<u64>,
}

/// How the robots of `swarm simulate` know where they are.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum RunnerSensing {
    /// Every state exactly.
    Exact,
    /// Odometry and a LIDAR against the map.
    Lidar,
}

impl SimulateArgs {
    /// Runs it.
    pub fn execute(&self) -> Outcome {
        let mut scenario = load(&self.scenario, self.vmax)?;
        if let Some(limit) = self.max_steps {
            scenario.max_steps = limit;
        }
        if self.algorithm == AlgorithmArg::OrcaFlTuned {
            return Err("swarm simulate runs the built-in controllers; run tuned ones with `swarm run --algorithm orca-fl-tuned --flc1 F --flc2 F`".into());
        }
        let mut scenario = proto::message::Algorithm::from(self.algorithm).configure(scenario)?;
        if let Some(seed) = self.seed {
            scenario.seed = seed;
        }
        simulate(
            &scenario,
            self.algorithm,
            self.trace.as_deref(),
            self.sensing == RunnerSensing::Lidar,
        )
    }
}

fn policy(algorithm: AlgorithmArg, scenario: &Scenario) -> Result<agent::policy::Policy, Box<dyn Error>> {
    let algorithm = proto::message::Algorithm::from(algorithm);
    if let Some(baseline) = agent::policy::baseline(algorithm) {
        return Ok(agent::policy::Policy::Baseline(baseline));
    }
    if !algorithm.uses_fuzzy() {
        return Ok(agent::policy::Policy::Orca);
    }
    Ok(agent::controllers::orca_fl(&scenario.fuzzy, scenario.sensing.range).map(agent::policy::Policy::OrcaFl)?)
}

fn simulate(scenario: &Scenario, algorithm: AlgorithmArg, trace: Option<&std::path::Path>, lidar: bool) -> Outcome {
    let algorithm_name = algorithm.name();
    let policy = policy(algorithm, scenario)?;
    let mut runner = if lidar {
        agent::runner::Runner::with_lidar(scenario, policy)
    } else {
        agent::runner::Runner::with_policy(scenario, policy)
    };
    // Collisions as the observer counts them, from the true states.
    let mut tally = observer::metrics::Tally::new(scenario);
    tally.observe(0, runner.bodies(), &[], runner.movers())?;
    let mut trace = match trace {
        Some(path) => {
            let file =
                std::fs::File::create(path).map_err(|error| format!("cannot write {}: {error}", path.display()))?;
            let mut writer = observer::trace::TraceWriter::new(file, scenario.dt)?;
            writer.write_tick(0, runner.bodies())?;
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
    let mut tally_error = None;
    runner.run(|r| {
        if let Err(error) = tally.observe(r.tick(), r.bodies(), &[], r.movers()) {
            tally_error.get_or_insert(error);
        }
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
    if let Some(error) = tally_error {
        return Err(format!("tally: {error}").into());
    }
    if let Some(error) = trace_error {
        return Err(format!("trace: {error}").into());
    }
    if let Some(writer) = trace {
        writer.finish().map_err(|error| format!("trace: {error}"))?;
    }
    let arrived = runner.arrived_count();
    let robot_steps = runner.tick() as f64 * scenario.robots.len() as f64;
    let gap = if min_gap.is_finite() {
        format!("{min_gap:.3} m")
    } else {
        "-".into()
    };
    let collisions = tally.collisions();
    let localization = match (runner.localization_rms(), runner.odometry_rms()) {
        (Some(rms), Some(odometry)) => {
            format!("{rms:.3} m RMS position error (LIDAR and odometry; the odometers alone {odometry:.3} m)")
        }
        _ => "exact".to_string(),
    };
    print(&format!(
        "scenario          {}\nalgorithm         {algorithm_name}\nrobots            {}\nsteps             {}{}\nsimulated time    {:.2} s\n\
         arrived           {arrived} of {}\nclosest robots    {gap} between surfaces (negative: overlap)\n\
         collisions        {} ({} robot-robot, {} robot-obstacle)\nlocalization      {localization}\n\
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
        collisions.total,
        collisions.robot_robot,
        collisions.robot_obstacle,
        runner.fallbacks(),
        wall * 1e9 / robot_steps.max(1.0),
    ))
}
