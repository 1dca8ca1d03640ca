//! Command-line options shared by `swarm` and the role binaries (`world`, `agent`,
//! `observer`), so that the launcher hands each child exactly the flags it understands.

use std::ffi::OsString;
use std::path::PathBuf;

use clap::{Args, ValueEnum};
use proto::message::{Algorithm, Clock, MediumMode};
use proto::{RunId, Sizing};
use world::scenario::Scenario;

/// What is wrong with the command line's settings.
#[derive(Debug, thiserror::Error)]
pub enum ArgsError {
    /// No `--run-id` where one is needed.
    #[error("--run-id is required")]
    NoRunId,
    /// The run id given is not one.
    #[error("--run-id: {0}")]
    RunId(#[from] proto::codec::RunIdError),
    /// `--secure` with a transport other than zenoh.
    #[error("--secure is for --transport zenoh (ipc trusts every process of this user on the machine)")]
    SecureNeedsZenoh,
    /// `--secure DIR` lacks the configuration of a role this machine runs.
    #[error(
        "--secure {}: no {} (not made by `swarm secure init` for this roster, or not copied here?)",
        directory.display(),
        path.display()
    )]
    SecureRoleMissing { directory: PathBuf, path: PathBuf },
    /// The scenario does not load.
    #[error(transparent)]
    Scenario(#[from] world::scenario::LoadError),
    /// The algorithm cannot run the scenario.
    #[error(transparent)]
    Preset(#[from] world::scenario::PresetError),
    /// The fuzzy controllers the scenario names do not load.
    #[error("{scenario}: [fuzzy]: {source}")]
    Controllers {
        scenario: String,
        source: agent::controllers::LoadError,
    },
    /// A flag that must be a positive number is not.
    #[error("{flag} must be a positive number, not {value}")]
    NotPositive { flag: &'static str, value: f32 },
    /// A realtime tick outside [`REALTIME_PERIOD`].
    #[error(
        "a realtime tick would last dt / --speed = {period:.3e} s of wall-clock time (dt {dt} s, --speed {speed:e}): it must be {} to {} s",
        REALTIME_PERIOD.start(),
        REALTIME_PERIOD.end()
    )]
    RealtimePeriod { period: f64, dt: f32, speed: f32 },
    /// `--robots` is not a count a run may have.
    #[error("`{0}`: a run has 1 to {max} robots", max = world::scenario::MAX_ROBOTS)]
    RobotCount(String),
    /// orca-fl-tuned without its controllers.
    #[error("--algorithm orca-fl-tuned runs the controllers --flc1 and --flc2 name: give both")]
    TunedWithoutControllers,
    /// A controller given for an algorithm that has none.
    #[error("{flag} is for the orca-fl algorithms, not {algorithm}")]
    ControllersUnused {
        flag: &'static str,
        algorithm: &'static str,
    },
    /// A `--goal` that is not `ID=X,Y`, or names no robot, or a point in a wall.
    #[error("--goal {given}: {message}")]
    Goal { given: String, message: String },
    /// A robot that plans has no path to its goal.
    #[error("{scenario}: {source}")]
    Route {
        scenario: String,
        source: world::planning::PlanError,
    },
    /// More robots (and, sensing by LIDAR, beams) than a tick's Senses can carry.
    #[error(
        "{scenario}: --sensing {sensing}: {robots} robots' Senses take {bytes} bytes a tick, more than the {max}-byte largest message ({fix})",
        sensing = sensing.name(),
        fix = if *sensing == world::sensing::Mode::Lidar { "fewer beams in [sensing.lidar], or fewer robots" } else { "fewer robots" }
    )]
    SensesTooLarge {
        scenario: String,
        sensing: world::sensing::Mode,
        robots: usize,
        bytes: usize,
        max: usize,
    },
    /// `--contact-tolerance` is not a depth.
    #[error("--contact-tolerance must be a number of metres >= 0, not {0}")]
    ContactTolerance(f32),
}

/// Which transport.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ValueEnum)]
pub enum TransportKind {
    /// iceoryx2 shared memory (one machine).
    #[default]
    Ipc,
    /// zenoh (several machines).
    Zenoh,
}

impl TransportKind {
    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            TransportKind::Ipc => "ipc",
            TransportKind::Zenoh => "zenoh",
        }
    }
}

/// How long (s) agents and observer hear nothing from the world before they take it for gone.
pub const DEFAULT_WORLD_SILENCE_S: u64 = 60;

/// How to reach the run: every role takes these.
#[derive(Args, Clone, Debug)]
pub struct LinkArgs {
    /// The run's id (letters, digits, `_`, `-`); every process of a run uses the same one.
    #[arg(long)]
    pub run_id: Option<String>,
    /// `ipc` (iceoryx2, one machine) or `zenoh` (across machines).
    #[arg(long, value_enum, default_value_t = TransportKind::Ipc)]
    pub transport: TransportKind,
    /// zenoh endpoint to listen on, such as `tcp/0.0.0.0:7447` (the world listens).
    #[arg(long)]
    pub listen: Vec<String>,
    /// zenoh endpoint to connect to, such as `tcp/192.168.1.10:7447`.
    #[arg(long)]
    pub connect: Vec<String>,
    /// zenoh: find peers by multicast scouting too.
    #[arg(long)]
    pub multicast_scouting: bool,
    /// zenoh: a secured run, with the keys and configurations `swarm secure init` wrote to
    /// this directory (mutual TLS, access control; endpoints are `tls/...`).
    #[arg(long, value_name = "DIR")]
    pub secure: Option<PathBuf>,
    /// Agents and observer: once the world ticks, how long (s) they may hear nothing from it
    /// (it says it is alive every second while it waits) before they take it for gone and end
    /// with an error; five times as long before its first tick.
    #[arg(long, default_value_t = DEFAULT_WORLD_SILENCE_S, value_parser = clap::value_parser!(u64).range(3..=86_400))]
    pub world_silence_s: u64,
    /// ipc: the shared-memory domain of the robots behind one bridge (set by `swarm agents
    /// --bridge` for the agents it starts): they meet their bridge there, and no one else.
    #[arg(long, hide = true, value_name = "NAME")]
    pub ipc_domain: Option<String>,
}

impl LinkArgs {
    /// Run `run_id` over `transport` on this machine, with every other flag at its default (no
    /// endpoints given, no scouting, unsecured).
    pub fn local(run_id: &str, transport: TransportKind) -> Self {
        Self {
            run_id: Some(run_id.to_string()),
            transport,
            listen: Vec::new(),
            connect: Vec::new(),
            multicast_scouting: false,
            secure: None,
            world_silence_s: DEFAULT_WORLD_SILENCE_S,
            ipc_domain: None,
        }
    }

    /// How long a silent world is still taken for alive once it ticks (see
    /// [`crate::link::WorldWatch`]).
    pub fn world_silence(&self) -> std::time::Duration {
        std::time::Duration::from_secs(self.world_silence_s)
    }

    /// The run id given, checked.
    pub fn run(&self) -> Result<RunId, ArgsError> {
        let name = self.run_id.as_deref().ok_or(ArgsError::NoRunId)?;
        Ok(RunId::new(name)?)
    }

    /// The endpoints' protocol: `tls` in a secured run, else `tcp`.
    pub fn protocol(&self) -> &'static str {
        if self.secure.is_some() { "tls" } else { "tcp" }
    }

    /// Checks that `--secure` goes with zenoh and names a directory holding the configuration
    /// of each of `roles` (those this machine runs).
    pub fn check_secure(&self, roles: impl IntoIterator<Item = proto::message::Peer>) -> Result<(), ArgsError> {
        let Some(directory) = &self.secure else {
            return Ok(());
        };
        if self.transport != TransportKind::Zenoh {
            return Err(ArgsError::SecureNeedsZenoh);
        }
        for peer in roles {
            let path = proto::secure::config_path(directory, peer);
            if !path.is_file() {
                return Err(ArgsError::SecureRoleMissing {
                    directory: directory.clone(),
                    path,
                });
            }
        }
        Ok(())
    }

    /// The flags again, for a child process.
    pub fn to_args(&self, run: &RunId) -> Vec<OsString> {
        let mut args: Vec<OsString> = vec![
            "--run-id".into(),
            run.as_str().into(),
            "--transport".into(),
            self.transport
                .to_possible_value()
                .map_or("ipc".into(), |value| value.get_name().into()),
        ];
        for endpoint in &self.listen {
            args.extend(["--listen".into(), endpoint.into()]);
        }
        for endpoint in &self.connect {
            args.extend(["--connect".into(), endpoint.into()]);
        }
        if self.multicast_scouting {
            args.push("--multicast-scouting".into());
        }
        if let Some(directory) = &self.secure {
            args.extend(["--secure".into(), directory.into()]);
        }
        args.extend(["--world-silence-s".into(), self.world_silence_s.to_string().into()]);
        if let Some(domain) = &self.ipc_domain {
            args.extend(["--ipc-domain".into(), domain.into()]);
        }
        args
    }
}

/// `orca`, `orca-fl` (the paper's two) or their robust presets.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, ValueEnum)]
pub enum AlgorithmArg {
    /// ORCA, with the scenario's `[avoidance]` settings.
    Orca,
    /// ORCA-FL as the paper reads, with the scenario's `[fuzzy]` and `[avoidance]`.
    OrcaFl,
    /// ORCA that respects the acceleration limit, the sensing uncertainty and a physical
    /// neighbour horizon (the default: in the measured runs it collided least).
    #[default]
    OrcaRobust,
    /// ORCA-FL with reciprocal shares and reachable predictions, over orca-robust.
    OrcaFlRobust,
    /// ORCA-FL with controllers `swarm tune` made: those --flc1 and --flc2 name in `swarm
    /// run` (as orca-fl), those of --tuned DIR in `swarm table` and `swarm sweep` (in the
    /// preset they were tuned in).
    OrcaFlTuned,
    /// The velocity obstacle (Fiorini and Shiller): each robot avoids alone.
    Vo,
    /// The reciprocal velocity obstacle (van den Berg et al.): each takes half.
    Rvo,
    /// The hybrid reciprocal velocity obstacle (Snape et al.).
    Hrvo,
    /// The dynamic window approach (Fox et al.), holonomic.
    Dwa,
}

impl From<AlgorithmArg> for Algorithm {
    fn from(value: AlgorithmArg) -> Self {
        match value {
            AlgorithmArg::Orca => Algorithm::Orca,
            AlgorithmArg::OrcaFl => Algorithm::OrcaFl,
            AlgorithmArg::OrcaRobust => Algorithm::OrcaRobust,
            AlgorithmArg::OrcaFlRobust => Algorithm::OrcaFlRobust,
            // Which controllers is for the command line to say (--flc1, --flc2, --tuned).
            AlgorithmArg::OrcaFlTuned => Algorithm::OrcaFl,
            AlgorithmArg::Vo => Algorithm::Vo,
            AlgorithmArg::Rvo => Algorithm::Rvo,
            AlgorithmArg::Hrvo => Algorithm::Hrvo,
            AlgorithmArg::Dwa => Algorithm::Dwa,
        }
    }
}

impl AlgorithmArg {
    /// Its name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            AlgorithmArg::OrcaFlTuned => "orca-fl-tuned",
            _ => Algorithm::from(self).name(),
        }
    }
}

/// The clock.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ValueEnum)]
pub enum ClockArg {
    /// Deterministic: every tick waits for every live robot.
    #[default]
    Lockstep,
    /// Wall-clock ticks (times --speed); robots act on the newest data.
    Realtime,
}

/// How robots sense themselves and the movers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ValueEnum)]
pub enum SensingArg {
    /// A localised pose and the movers in range, with the scenario's noise.
    #[default]
    Noisy,
    /// No noise.
    Ideal,
    /// Odometry and a LIDAR scan (the scenario's `sensing.lidar`, `sensing.odometry`): each
    /// robot localises itself against the map and makes out the movers in its scans.
    Lidar,
}

impl SensingArg {
    /// As the world's sensing mode.
    pub fn mode(self) -> world::sensing::Mode {
        match self {
            SensingArg::Noisy => world::sensing::Mode::Noisy,
            SensingArg::Ideal => world::sensing::Mode::Ideal,
            SensingArg::Lidar => world::sensing::Mode::Lidar,
        }
    }
}

/// How broadcasts travel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ValueEnum)]
pub enum MediumArg {
    /// Through the world's medium, as one Frame per tick.
    #[default]
    Relay,
    /// Every agent listens to every other agent.
    Direct,
}

/// The shortest and the longest wall-clock tick of a realtime run: below, no machine keeps
/// time; above, a run of a few ticks would take hours.
pub const REALTIME_PERIOD: std::ops::RangeInclusive<f64> = 1e-4..=60.0;

/// The wall-clock length of a realtime tick, `dt / speed` seconds, if within [`REALTIME_PERIOD`].
pub fn realtime_period(dt: f32, speed: f32) -> Result<std::time::Duration, ArgsError> {
    let period = f64::from(dt) / f64::from(speed);
    if !REALTIME_PERIOD.contains(&period) {
        return Err(ArgsError::RealtimePeriod { period, dt, speed });
    }
    Ok(std::time::Duration::from_secs_f64(period))
}

/// What the world runs: the scenario and everything that changes the simulation.
#[derive(Args, Clone, Debug)]
pub struct RunArgs {
    /// A built-in scenario name (`swarm scenarios`) or a .toml path.
    pub scenario: String,
    /// The controller every robot runs.
    #[arg(long, value_enum, default_value_t = AlgorithmArg::OrcaRobust)]
    pub algorithm: AlgorithmArg,
    /// Speed limit and preferred speed of every robot (m/s), instead of the scenario's.
    #[arg(long, allow_negative_numbers = true)]
    pub vmax: Option<f32>,
    /// Seed of the sensing noise and radio loss, instead of the scenario's.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Stop after this many steps at the latest, instead of the scenario's.
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// `lockstep` (deterministic) or `realtime`.
    #[arg(long, value_enum, default_value_t = ClockArg::Lockstep)]
    pub clock: ClockArg,
    /// Realtime: simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub speed: f32,
    /// `noisy` (the scenario's sensing noise) or `ideal`.
    #[arg(long, value_enum, default_value_t = SensingArg::Noisy)]
    pub sensing: SensingArg,
    /// `straight` at the goal (the paper's robots) or along `planned` paths, instead of the
    /// scenario's `[planner] route`.
    #[arg(long, value_enum)]
    pub route: Option<RouteArg>,
    /// Robot ID's goal instead of the scenario's, as `ID=X,Y` (m; repeat for more robots).
    #[arg(long = "goal", value_name = "ID=X,Y", allow_hyphen_values = true)]
    pub goals: Vec<String>,
    /// `relay` (the world's medium) or `direct` (agent to agent).
    #[arg(long, value_enum, default_value_t = MediumArg::Relay)]
    pub medium: MediumArg,
    /// Lockstep: how long the world waits for a live robot within a tick before it counts
    /// the tick as missed (ms); a robot that misses 3 ticks in a row is lost. A robot whose
    /// process is gone is lost at once. Long, so that a slow machine stays deterministic.
    #[arg(long, default_value_t = 30_000)]
    pub tick_timeout_ms: u64,
    /// How long the world waits for every robot to join (ms); the ones missing are lost.
    #[arg(long, default_value_t = 120_000)]
    pub join_timeout_ms: u64,
    /// FLC1 (responsibility) as a .fis file, instead of the scenario's (`swarm tune` writes
    /// them); for the orca-fl algorithms.
    #[arg(long)]
    pub flc1: Option<PathBuf>,
    /// FLC2 (predicted velocity) as a .fis file, instead of the scenario's.
    #[arg(long)]
    pub flc2: Option<PathBuf>,
}

/// How robots find their way (`--route`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum RouteArg {
    /// Straight at the goal, as the paper's robots.
    Straight,
    /// Along a path each robot plans around the static obstacles.
    Planned,
}

impl From<RouteArg> for world::scenario::Route {
    fn from(route: RouteArg) -> Self {
        match route {
            RouteArg::Straight => world::scenario::Route::Straight,
            RouteArg::Planned => world::scenario::Route::Planned,
        }
    }
}

/// `ID=X,Y` of `--goal`.
fn parse_goal(given: &str) -> Result<(usize, glam::Vec2), String> {
    let shape = || "expected ID=X,Y, such as 3=12.5,-4".to_string();
    let (id, point) = given.split_once('=').ok_or_else(shape)?;
    let (x, y) = point.split_once(',').ok_or_else(shape)?;
    let id = id
        .trim()
        .parse::<usize>()
        .map_err(|_| format!("`{id}` is not a robot number"))?;
    let coordinate = |text: &str| {
        text.trim()
            .parse::<f32>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("`{text}` is not a finite number"))
    };
    Ok((id, glam::Vec2::new(coordinate(x)?, coordinate(y)?)))
}

impl RunArgs {
    /// A run of `scenario` with every other setting at its default (as the command line has it).
    pub fn new(scenario: impl Into<String>) -> Self {
        Self {
            scenario: scenario.into(),
            algorithm: AlgorithmArg::OrcaRobust,
            vmax: None,
            seed: None,
            max_steps: None,
            clock: ClockArg::Lockstep,
            speed: 1.0,
            sensing: SensingArg::Noisy,
            route: None,
            goals: Vec::new(),
            medium: MediumArg::Relay,
            tick_timeout_ms: 30_000,
            join_timeout_ms: 120_000,
            flc1: None,
            flc2: None,
        }
    }

    /// The scenario with the overrides applied.
    pub fn scenario(&self) -> Result<Scenario, ArgsError> {
        let mut scenario = Scenario::load(&self.scenario)?;
        // The robust presets turn their parts on for this run (after --vmax, on which the
        // physical horizon depends).
        if let Some(vmax) = self.vmax {
            if !(vmax.is_finite() && vmax > 0.0) {
                return Err(ArgsError::NotPositive {
                    flag: "--vmax",
                    value: vmax,
                });
            }
            scenario = scenario.with_vmax(vmax);
        }
        if let Some(seed) = self.seed {
            scenario.seed = seed;
        }
        if let Some(max_steps) = self.max_steps {
            scenario.max_steps = max_steps;
        }
        if let Some(route) = self.route {
            scenario.planner.route = route.into();
        }
        for given in &self.goals {
            let goal = |message: String| ArgsError::Goal {
                given: given.clone(),
                message,
            };
            let (robot, point) = parse_goal(given).map_err(goal)?;
            scenario.set_goal(robot, point).map_err(goal)?;
        }
        let algorithm = Algorithm::from(self.algorithm);
        if self.algorithm == AlgorithmArg::OrcaFlTuned && (self.flc1.is_none() || self.flc2.is_none()) {
            return Err(ArgsError::TunedWithoutControllers);
        }
        for (flag, path, named) in [
            ("--flc1", &self.flc1, &mut scenario.fuzzy.flc1),
            ("--flc2", &self.flc2, &mut scenario.fuzzy.flc2),
        ] {
            if let Some(path) = path {
                if !algorithm.uses_fuzzy() {
                    return Err(ArgsError::ControllersUnused {
                        flag,
                        algorithm: algorithm.name(),
                    });
                }
                *named = Some(path.to_string_lossy().into_owned());
            }
        }
        let scenario = algorithm.configure(scenario)?;
        // A robot that plans must have a way to its goal before anything starts.
        world::planning::check_routes(&scenario).map_err(|source| ArgsError::Route {
            scenario: self.scenario.clone(),
            source,
        })?;
        // Every robot's Sense of a tick goes out in one message.
        let bytes = proto::codec::sense_batch_len(&scenario, self.sensing.mode());
        if bytes > proto::codec::DEFAULT_MAX_PAYLOAD {
            return Err(ArgsError::SensesTooLarge {
                scenario: self.scenario.clone(),
                sensing: self.sensing.mode(),
                robots: scenario.robots.len(),
                bytes,
                max: proto::codec::DEFAULT_MAX_PAYLOAD,
            });
        }
        // The controllers a scenario names are read and parsed before anything starts.
        agent::controllers::orca_fl(&scenario.fuzzy, scenario.sensing.range).map_err(|source| {
            ArgsError::Controllers {
                scenario: self.scenario.clone(),
                source,
            }
        })?;
        if !(self.speed.is_finite() && self.speed > 0.0) {
            return Err(ArgsError::NotPositive {
                flag: "--speed",
                value: self.speed,
            });
        }
        if self.clock == ClockArg::Realtime {
            realtime_period(scenario.dt, self.speed)?;
        }
        Ok(scenario)
    }

    /// The clock as the protocol says it.
    pub fn clock(&self) -> Clock {
        match self.clock {
            ClockArg::Lockstep => Clock::Lockstep,
            ClockArg::Realtime => Clock::Realtime { speed: self.speed },
        }
    }

    /// The medium mode as the protocol says it.
    pub fn medium(&self) -> MediumMode {
        match self.medium {
            MediumArg::Relay => MediumMode::Relay,
            MediumArg::Direct => MediumMode::Direct,
        }
    }

    /// The flags again, for the world child.
    pub fn to_args(&self) -> Vec<OsString> {
        let name = |value: Option<clap::builder::PossibleValue>| -> OsString {
            value.map_or_else(OsString::new, |value| value.get_name().into())
        };
        let mut args: Vec<OsString> = vec![
            self.scenario.clone().into(),
            "--algorithm".into(),
            name(self.algorithm.to_possible_value()),
            "--clock".into(),
            name(self.clock.to_possible_value()),
            "--speed".into(),
            self.speed.to_string().into(),
            "--sensing".into(),
            name(self.sensing.to_possible_value()),
            "--medium".into(),
            name(self.medium.to_possible_value()),
            "--tick-timeout-ms".into(),
            self.tick_timeout_ms.to_string().into(),
            "--join-timeout-ms".into(),
            self.join_timeout_ms.to_string().into(),
        ];
        if let Some(vmax) = self.vmax {
            args.extend(["--vmax".into(), vmax.to_string().into()]);
        }
        if let Some(seed) = self.seed {
            args.extend(["--seed".into(), seed.to_string().into()]);
        }
        if let Some(max_steps) = self.max_steps {
            args.extend(["--max-steps".into(), max_steps.to_string().into()]);
        }
        for (flag, path) in [("--flc1", &self.flc1), ("--flc2", &self.flc2)] {
            if let Some(path) = path {
                args.extend([flag.into(), path.clone().into()]);
            }
        }
        if let Some(route) = self.route {
            args.extend(["--route".into(), name(route.to_possible_value())]);
        }
        for goal in &self.goals {
            args.extend(["--goal".into(), goal.into()]);
        }
        args
    }
}

/// `--robots`: a count a run may have.
fn robot_count(text: &str) -> Result<usize, ArgsError> {
    match text.parse::<usize>() {
        Ok(count) if (1..=world::scenario::MAX_ROBOTS).contains(&count) => Ok(count),
        _ => Err(ArgsError::RobotCount(text.to_string())),
    }
}

/// The sizing every ipc peer of a run must agree on.
#[derive(Args, Clone, Copy, Debug)]
pub struct SizingArgs {
    /// Robots in the run (sizes the shared-memory services): 1 to 65536.
    #[arg(long, value_parser = robot_count)]
    pub robots: usize,
    /// Whether agents listen to each other directly (`--medium direct`).
    #[arg(long)]
    pub direct: bool,
}

impl SizingArgs {
    /// As a transport sizing.
    pub fn sizing(&self) -> Sizing {
        Sizing {
            direct: self.direct,
            ..Sizing::new(self.robots)
        }
    }

    /// The flags again, for a child.
    pub fn to_args(&self) -> Vec<OsString> {
        let mut args: Vec<OsString> = vec!["--robots".into(), self.robots.to_string().into()];
        if self.direct {
            args.push("--direct".into());
        }
        args
    }
}

/// What the observer writes at the end of a run, and how it counts collisions.
#[derive(Args, Clone, Debug, Default)]
pub struct OutputArgs {
    /// Write the JSON report here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Write the trace CSV here (`tick,time,id,x,y,vx,vy`).
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Draw the trajectories here (.svg or .png).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Overlaps shallower than this are contact, not collision (m; default 0.0001). A larger
    /// value counts only the deeper collisions (sensing noise makes many shallow grazes).
    #[arg(long, allow_negative_numbers = true)]
    pub contact_tolerance: Option<f32>,
}

impl OutputArgs {
    /// How the observer detects collisions, checked.
    pub fn settings(&self) -> Result<observer::metrics::Settings, ArgsError> {
        let mut settings = observer::metrics::Settings::default();
        if let Some(tolerance) = self.contact_tolerance {
            if !(tolerance.is_finite() && tolerance >= 0.0) {
                return Err(ArgsError::ContactTolerance(tolerance));
            }
            settings.tolerance = tolerance;
        }
        Ok(settings)
    }

    /// The flags again, for the observer child.
    pub fn to_args(&self) -> Vec<OsString> {
        let mut args = Vec::new();
        for (flag, path) in [
            ("--report", &self.report),
            ("--trace", &self.trace),
            ("--plot", &self.plot),
        ] {
            if let Some(path) = path {
                args.extend([OsString::from(flag), path.into()]);
            }
        }
        if let Some(tolerance) = self.contact_tolerance {
            args.extend(["--contact-tolerance".into(), tolerance.to_string().into()]);
        }
        args
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        run: RunArgs,
    }

    fn parse(args: &[&str]) -> RunArgs {
        Cli::try_parse_from(std::iter::once("run").chain(args.iter().copied()))
            .unwrap()
            .run
    }

    #[test]
    fn a_new_run_has_the_command_lines_defaults() {
        assert_eq!(
            format!("{:?}", RunArgs::new("circle")),
            format!("{:?}", parse(&["circle"]))
        );
    }

    /// A scenario of `robots` on a circle, its LIDAR of `beams`, written for a run to read.
    fn crowd(robots: usize, beams: u32) -> (std::path::PathBuf, RunArgs) {
        let dir = std::env::temp_dir().join(format!("orca-swarm-senses-{}-{robots}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("crowd.toml");
        std::fs::write(
            &path,
            format!(
                "name = \"crowd\"\ndt = 0.1\nmax_steps = 10\n\n[[circle]]\ncount = {robots}\nradius = {}\n\n\
                 [sensing.lidar]\nbeams = {beams}\n",
                1.5 * robots as f32
            ),
        )
        .unwrap();
        let args = RunArgs::new(path.to_str().unwrap());
        (dir, args)
    }

    /// Scans too many to carry in a tick's largest message are an error before anything
    /// starts, naming the fix; the same robots sensing poses run.
    #[test]
    fn lidar_runs_whose_scans_outgrow_a_message_are_refused() {
        let (dir, mut args) = crowd(2000, 1440);
        assert!(args.scenario().is_ok(), "poses fit");
        args.sensing = SensingArg::Lidar;
        let error = args.scenario().unwrap_err();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_senses_refused(
            &error,
            2000,
            world::sensing::Mode::Lidar,
            "fewer beams in [sensing.lidar], or fewer robots",
        );
    }

    /// That `error` refuses the Senses of `robots` robots sensing as `sensing`, naming `fix`.
    fn assert_senses_refused(error: &ArgsError, robots: usize, sensing: world::sensing::Mode, fix: &str) {
        assert!(
            matches!(error, ArgsError::SensesTooLarge { robots: r, sensing: s, .. } if *r == robots && *s == sensing),
            "{error}"
        );
        assert!(error.to_string().ends_with(&format!("({fix})")), "{error}");
    }

    /// Every Sense holds a bitmap of the roster, so a tick's Senses grow with the square of the
    /// robots: past some 8,000 they outgrow the largest message however the robots sense, and
    /// such a run is refused before it starts (the world failed on its first tick).
    #[test]
    fn runs_whose_poses_outgrow_a_message_are_refused() {
        let (dir, args) = crowd(7000, 90);
        assert!(args.scenario().is_ok(), "7000 robots' poses fit");
        std::fs::remove_dir_all(&dir).unwrap();
        let (dir, args) = crowd(9000, 90);
        let error = args.scenario().unwrap_err();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_senses_refused(&error, 9000, world::sensing::Mode::Noisy, "fewer robots");
    }

    #[test]
    fn run_arguments_survive_their_way_to_a_child_process() {
        // Every field set to other than its default.
        let mut args = RunArgs::new("pillars");
        args.algorithm = AlgorithmArg::OrcaFl;
        args.vmax = Some(-3.5);
        args.seed = Some(7);
        args.max_steps = Some(12);
        args.clock = ClockArg::Realtime;
        args.speed = 2.5;
        args.sensing = SensingArg::Lidar;
        args.medium = MediumArg::Direct;
        args.tick_timeout_ms = 9;
        args.join_timeout_ms = 8;
        // The route and the goals once stayed behind: a sweep's --route straight ran planned.
        args.route = Some(RouteArg::Straight);
        args.goals = vec!["0=-1.5,2".into(), "3=4,-5".into()];
        let text: Vec<String> = args
            .to_args()
            .iter()
            .map(|arg| arg.to_string_lossy().into_owned())
            .collect();
        let again = parse(&text.iter().map(String::as_str).collect::<Vec<_>>());
        assert_eq!(format!("{again:?}"), format!("{args:?}"));
    }
}
