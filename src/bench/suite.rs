//! `swarm bench`: one command that measures, in the same run, the swarm's lockstep ticks
//! beside the floor its transport allows (`proto::floor`: as many processes, the same hops a
//! tick, nothing else), the ORCA core on RVO2's circle benchmark, and the fuzzy controllers.
//!
//! The swarm's scenario for N robots is a circle of radius max(150, 1.5 N) m (one robot every
//! 9.4 m, as in tests/scenarios/thousand.toml), wide enough that no robot arrives within the
//! steps measured: every row runs its full step count. Ticks per second are the steps over
//! the observer's wall time (from the first Truth to the Stop), the percentiles those of the
//! time between consecutive Truths (`tick_p50_us` in the report).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use agent::bench::{rvo2_circle, rvo2_circle_crowd_step};
use agent::controllers::{FLC1, FLC2};
use agent::fuzzy::{CompiledFis, Resolution, Scratch, fis_file};
use agent::runner::Runner;
use proto::floor::{FloorError, FloorTransport, FloorWorld};
use serde::{Deserialize, Serialize};

use crate::launch::{self, Launch, LaunchError};
use crate::link::Link;
use crate::options::{AlgorithmArg, LinkArgs, OutputArgs, RunArgs, TransportKind};
use crate::roles::observer::percentiles;

/// How long the floor's world waits for its agents, or for an answer within a tick.
const FLOOR_PATIENCE: Duration = Duration::from_secs(60);

/// Robot-steps timed on the ORCA core.
const ORCA_WINDOW: u64 = 50;

/// Why a benchmark could not be measured.
#[derive(Debug, thiserror::Error)]
pub enum SuiteError {
    /// A swarm run could not be launched, or failed.
    #[error("the swarm of {agents} robots over {transport}: {source}")]
    Launch {
        /// The transport.
        transport: &'static str,
        /// How many robots.
        agents: usize,
        /// Why.
        source: LaunchError,
    },
    /// A file of the benchmark could not be written or read.
    #[error("{}: {source}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A run's report is not what the observer writes.
    #[error("{}: {source}", path.display())]
    Report {
        /// The report.
        path: PathBuf,
        /// Why.
        source: serde_json::Error,
    },
    /// A run ended before its steps were done (a robot lost, or every robot arrived).
    #[error("the swarm of {agents} robots over {transport} ran {steps} of its {wanted} steps")]
    ShortRun {
        /// The transport.
        transport: &'static str,
        /// How many robots.
        agents: usize,
        /// Steps run.
        steps: u64,
        /// Steps asked for.
        wanted: u64,
    },
    /// The floor failed.
    #[error("the floor of {agents} agents: {source}")]
    Floor {
        /// How many agents.
        agents: usize,
        /// Why.
        source: FloorError,
    },
    /// A floor agent process could not be started.
    #[error("cannot start a floor agent: {0}")]
    Spawn(std::io::Error),
    /// No free local port for the zenoh floor's world.
    #[error("no free local port: {0}")]
    NoPort(std::io::Error),
    /// A floor agent process ended with an error.
    #[error("floor agent {robot} failed ({status})")]
    FloorAgent {
        /// Its robot.
        robot: u32,
        /// How it ended.
        status: std::process::ExitStatus,
    },
    /// Ctrl-C or SIGTERM: the bench stopped (its processes stopped with it).
    #[error("interrupted")]
    Interrupted,
    /// A floor of no ticks was asked for.
    #[error("a floor of no ticks")]
    NoTicks,
    /// A fuzzy controller did not load or evaluate.
    #[error("the fuzzy controllers: {0}")]
    Fuzzy(String),
}

/// What `swarm bench` measures.
#[derive(Clone, Copy, Debug)]
pub struct Plan {
    /// Only the small swarms (ipc and zenoh at 16 and 100 robots).
    pub quick: bool,
}

/// One swarm row of the plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SwarmRow {
    /// The transport the world speaks.
    pub transport: TransportKind,
    /// zenoh: the robots over ipc behind one bridge instead of a zenoh session each.
    pub bridge: bool,
    /// Robots.
    pub agents: usize,
    /// Steps.
    pub steps: u64,
}

impl SwarmRow {
    const fn new(transport: TransportKind, agents: usize, steps: u64) -> Self {
        Self {
            transport,
            bridge: false,
            agents,
            steps,
        }
    }

    /// Its name in the table: `ipc`, `zenoh`, `zenoh+bridge`.
    pub fn name(&self) -> &'static str {
        match (self.transport, self.bridge) {
            (TransportKind::Zenoh, true) => "zenoh+bridge",
            (transport, _) => transport.name(),
        }
    }
}

impl Plan {
    /// The swarm rows.
    pub fn swarms(self) -> Vec<SwarmRow> {
        use TransportKind::{Ipc, Zenoh};
        let mut rows = vec![SwarmRow::new(Ipc, 16, 200), SwarmRow::new(Ipc, 100, 200)];
        if !self.quick {
            rows.extend([SwarmRow::new(Ipc, 500, 100), SwarmRow::new(Ipc, 1000, 100)]);
        }
        rows.extend([SwarmRow::new(Zenoh, 16, 200), SwarmRow::new(Zenoh, 100, 200)]);
        // The same 100 robots behind one bridge, just after those with a session each.
        rows.push(SwarmRow {
            bridge: true,
            ..SwarmRow::new(Zenoh, 100, 200)
        });
        rows
    }
}

/// One swarm row: the swarm, and the floor measured just before it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SwarmFigures {
    /// The transport.
    pub transport: String,
    /// Robots, one agent process each.
    pub agents: usize,
    /// Steps run.
    pub steps: u64,
    /// Lockstep ticks per second.
    pub ticks_per_s: f64,
    /// Median tick (µs).
    pub tick_p50_us: Option<f64>,
    /// 99th percentile tick (µs).
    pub tick_p99_us: Option<f64>,
    /// Robot 0's agent process's proportional set size, the largest sampled while it ran
    /// (KiB, from /proc/PID/smaps_rollup; `None` where it could not be read).
    pub agent_pss_kib: Option<u64>,
    /// From the launch to the first tick's Truth, every robot ready (s; ipc only: the bench
    /// listens to the run's Truth itself).
    pub start_s: Option<f64>,
    /// From the last tick's Truth to every process gone (s; ipc only).
    pub exit_s: Option<f64>,
    /// The floor's ticks per second, measured just before (none for a bridged row: the floor
    /// has no bridge).
    pub floor_ticks_per_s: Option<f64>,
    /// The floor's median tick (µs).
    pub floor_tick_p50_us: Option<f64>,
    /// The floor's 99th percentile tick (µs).
    pub floor_tick_p99_us: Option<f64>,
    /// A bridged row: the bridge's traffic, both ways, per tick (bytes, its own counters).
    #[serde(default)]
    pub bridge_bytes_per_tick: Option<f64>,
}

/// The ORCA core in-process.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OrcaCore {
    /// Robots of RVO2's circle benchmark.
    pub robots: usize,
    /// Time per robot-step where the robots crowd near the centre (ns): the expensive part.
    pub ns_per_robot_step: f64,
    /// Time per robot-step from rest at the start (ns).
    pub ns_per_robot_step_start: f64,
}

/// The fuzzy controllers, compiled, per evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fuzzy {
    /// FLC1, responsibility (ns).
    pub flc1_ns: f64,
    /// FLC2, prediction (ns).
    pub flc2_ns: f64,
}

/// Everything `swarm bench` measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Figures {
    /// The swarm rows.
    pub swarm: Vec<SwarmFigures>,
    /// The ORCA core.
    pub orca_core: OrcaCore,
    /// The fuzzy controllers.
    pub fuzzy: Fuzzy,
    /// Robot 0's agent's PSS over ipc (KiB), by robots in the run.
    pub agent_pss_kib: std::collections::BTreeMap<String, u64>,
    /// The largest ipc run's start, launch to every robot ready (s).
    pub start_s: Option<f64>,
    /// The largest ipc run's exit, last Truth to every process gone (s).
    pub exit_s: Option<f64>,
}

/// Measures what `plan` says, in `scratch` (a directory of its own); `progress` is told
/// what is being measured.
pub fn measure(plan: Plan, scratch: &Path, mut progress: impl FnMut(&str)) -> Result<Figures, SuiteError> {
    progress("the ORCA core, 1000 robots of RVO2's circle");
    let orca_core = orca_core(1000);
    progress("the fuzzy controllers");
    let fuzzy = fuzzy()?;
    let mut swarm = Vec::new();
    for row in plan.swarms() {
        let SwarmRow {
            transport,
            agents,
            steps,
            ..
        } = row;
        let floor = if row.bridge {
            None
        } else {
            progress(&format!("the floor of {agents} agents over {}", transport.name()));
            Some(floor(transport, agents, steps)?)
        };
        progress(&format!("the swarm of {agents} robots over {}", row.name()));
        // Ours again, whatever iceoryx2 installed meanwhile: the launch stops its children.
        launch::catch_interrupts();
        let run = swarm_run(row, scratch)?;
        if launch::interrupted() {
            return Err(SuiteError::Interrupted);
        }
        swarm.push(SwarmFigures {
            transport: row.name().to_string(),
            agents,
            steps: run.steps,
            ticks_per_s: run.steps as f64 / run.wall_time_s.max(f64::MIN_POSITIVE),
            tick_p50_us: run.tick_p50_us,
            tick_p99_us: run.tick_p99_us,
            agent_pss_kib: run.agent_pss_kib,
            start_s: run.start_s,
            exit_s: run.exit_s,
            floor_ticks_per_s: floor.as_ref().map(|floor| floor.ticks_per_s),
            floor_tick_p50_us: floor.as_ref().map(|floor| floor.p50_us),
            floor_tick_p99_us: floor.as_ref().map(|floor| floor.p99_us),
            bridge_bytes_per_tick: run.bridge_bytes_per_tick,
        });
    }
    let ipc = || swarm.iter().filter(|row| row.transport == TransportKind::Ipc.name());
    let agent_pss_kib = ipc()
        .filter_map(|row| Some((row.agents.to_string(), row.agent_pss_kib?)))
        .collect();
    let largest = ipc().max_by_key(|row| row.agents);
    let (start_s, exit_s) = (largest.and_then(|row| row.start_s), largest.and_then(|row| row.exit_s));
    Ok(Figures {
        orca_core,
        fuzzy,
        agent_pss_kib,
        start_s,
        exit_s,
        swarm,
    })
}

/// The scenario of a swarm row: `agents` robots on a circle none crosses within `steps`.
fn scenario_text(agents: usize, steps: u64) -> String {
    let radius = (1.5 * agents as f64).max(150.0);
    format!(
        "name = \"bench-{agents}\"\n\
         description = \"{agents} robots on a circle of radius {radius} m, for swarm bench\"\n\
         dt = 0.1\nmax_steps = {steps}\nseed = 5\n\n\
         [defaults]\nradius = 2.0\nmax_speed = 10.0\nmax_accel = 20.0\nneighbor_dist = 15.0\n\
         max_neighbors = 10\ntime_horizon = 2.0\ntime_horizon_obst = 2.0\ngoal_tolerance = 1.0\n\
         arrival_speed = 0.5\n\n\
         [[circle]]\ncount = {agents}\nradius = {radius}\n"
    )
}

/// What `swarm_run` reads of a report, and the agent's memory it sampled.
#[derive(Deserialize)]
struct ReportFigures {
    steps: u64,
    wall_time_s: f64,
    tick_p50_us: Option<f64>,
    tick_p99_us: Option<f64>,
    #[serde(skip)]
    agent_pss_kib: Option<u64>,
    #[serde(skip)]
    start_s: Option<f64>,
    #[serde(skip)]
    exit_s: Option<f64>,
    #[serde(skip)]
    bridge_bytes_per_tick: Option<f64>,
}

fn swarm_run(row: SwarmRow, scratch: &Path) -> Result<ReportFigures, SuiteError> {
    let SwarmRow {
        transport,
        agents,
        steps,
        bridge,
    } = row;
    let scenario = scratch.join(format!("bench-{agents}.toml"));
    let report = scratch.join(format!("bench-{agents}-{}.json", row.name()));
    std::fs::write(&scenario, scenario_text(agents, steps)).map_err(|source| SuiteError::File {
        path: scenario.clone(),
        source,
    })?;
    let run_id = launch::fresh_run_id();
    let options = Launch {
        run: RunArgs {
            algorithm: AlgorithmArg::OrcaFl,
            ..RunArgs::new(scenario.to_string_lossy().into_owned())
        },
        link: LinkArgs::local(run_id.as_str(), transport),
        outputs: OutputArgs {
            report: Some(report.clone()),
            ..OutputArgs::default()
        },
        quiet: true,
        bridge,
    };
    let launch_error = |source| SuiteError::Launch {
        transport: row.name(),
        agents,
        source,
    };
    let done = AtomicBool::new(false);
    let (subscribed, is_subscribed) = std::sync::mpsc::channel();
    let (mut began, mut gone) = (Instant::now(), Instant::now());
    let (ended, agent_pss_kib, truths) = std::thread::scope(|scope| {
        let pss = scope.spawn(|| largest_pss_of_agent_0(run_id.as_str(), &done));
        // The run's Truth, heard by the bench itself as the launcher's progress bar hears it:
        // on ipc the run's services are found by its id alone (zenoh's world listens on a port
        // the launch picks). Subscribed before the launch, so that tick 0 is not missed.
        let truths = (transport == TransportKind::Ipc).then(|| {
            let (link_args, run_id, done) = (&options.link, &run_id, &done);
            scope.spawn(move || {
                let watch = crate::link::connect_transport(
                    link_args,
                    run_id,
                    proto::Peer::Launcher,
                    proto::Sizing::new(agents),
                )
                .and_then(|transport| {
                    let mut link = Link::over(transport, run_id.clone());
                    let truth = link.subscribe(proto::Subscription::Truth)?;
                    Ok((link, truth))
                });
                let _ = subscribed.send(());
                match watch {
                    Ok((link, truth)) => first_and_last_truth(link, truth, done),
                    Err(error) => {
                        tracing::warn!("cannot listen to the run's Truth: {error}");
                        (None, None)
                    }
                }
            })
        });
        if truths.is_some() {
            let _ = is_subscribed.recv_timeout(Duration::from_secs(30));
        }
        began = Instant::now();
        let ended = launch::launch(&options);
        gone = Instant::now();
        done.store(true, Ordering::Relaxed);
        let truths = truths.and_then(|watch| watch.join().ok()).unwrap_or_default();
        (ended, pss.join().ok().flatten(), truths)
    });
    let ended = ended.map_err(launch_error)?;
    if !ended.failed_agents.is_empty() {
        tracing::warn!("agents {:?} ended abnormally", ended.failed_agents);
    }
    let text = std::fs::read_to_string(&report).map_err(|source| SuiteError::File {
        path: report.clone(),
        source,
    })?;
    let mut figures: ReportFigures = serde_json::from_str(&text).map_err(|source| SuiteError::Report {
        path: report.clone(),
        source,
    })?;
    figures.agent_pss_kib = agent_pss_kib;
    figures.start_s = truths.0.map(|first| first.duration_since(began).as_secs_f64());
    figures.exit_s = truths.1.map(|last| gone.duration_since(last).as_secs_f64());
    figures.bridge_bytes_per_tick = ended.bridge.as_ref().map(|traffic| traffic.bytes_per_tick());
    if figures.steps < steps {
        return Err(SuiteError::ShortRun {
            transport: row.name(),
            agents,
            steps: figures.steps,
            wanted: steps,
        });
    }
    Ok(figures)
}

/// When the first and the last Truth came on `truth`, until `done`.
fn first_and_last_truth(
    mut link: Link,
    truth: proto::SubscriberId,
    done: &AtomicBool,
) -> (Option<Instant>, Option<Instant>) {
    let (mut first, mut last) = (None, None);
    while !done.load(Ordering::Relaxed) {
        if link.wait(Duration::from_millis(50)).is_err() {
            break;
        }
        let mut came = false;
        let _ = link.receive(truth, |_| came = true);
        if came {
            let now = Instant::now();
            first.get_or_insert(now);
            last = Some(now);
        }
    }
    (first, last)
}

/// How often robot 0's agent's memory is sampled.
const PSS_EVERY: Duration = Duration::from_millis(50);

/// Samples the PSS of the agent process of robot 0 of run `run` until `done`; the largest.
fn largest_pss_of_agent_0(run: &str, done: &AtomicBool) -> Option<u64> {
    let mut largest = None;
    let mut pid = None;
    while !done.load(Ordering::Relaxed) {
        if pid.is_none() {
            pid = agent_process(run, 0);
        }
        if let Some(pss) = pid.and_then(pss_kib) {
            largest = largest.max(Some(pss));
        }
        std::thread::sleep(PSS_EVERY);
    }
    largest
}

/// The process whose command line is robot `robot`'s agent of run `run`.
fn agent_process(run: &str, robot: u32) -> Option<u32> {
    let robot = robot.to_string();
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|entry| {
        let pid: u32 = entry.file_name().to_str()?.parse().ok()?;
        let cmdline = std::fs::read(entry.path().join("cmdline")).ok()?;
        let args: Vec<&[u8]> = cmdline.split(|&byte| byte == 0).collect();
        let follows = |flag: &str, value: &str| {
            args.windows(2)
                .any(|pair| pair[0] == flag.as_bytes() && pair[1] == value.as_bytes())
        };
        let is_agent = args.first().is_some_and(|program| program.ends_with(b"agent"));
        (is_agent && follows("--run-id", run) && follows("--id", &robot)).then_some(pid)
    })
}

/// A process's proportional set size (KiB), from /proc/PID/smaps_rollup.
fn pss_kib(pid: u32) -> Option<u64> {
    let rollup = std::fs::read_to_string(format!("/proc/{pid}/smaps_rollup")).ok()?;
    rollup
        .lines()
        .find_map(|line| line.strip_prefix("Pss:"))?
        .trim()
        .strip_suffix("kB")?
        .trim()
        .parse()
        .ok()
}

/// A floor run's figures.
#[derive(Clone, Debug)]
pub struct FloorFigures {
    /// Ticks per second.
    pub ticks_per_s: f64,
    /// Median tick (µs).
    pub p50_us: f64,
    /// 99th percentile tick (µs).
    pub p99_us: f64,
}

/// The floor agents' processes: stopped if still running when dropped (SIGTERM, which they
/// heed, then SIGKILL), and what killed ones left in shared memory removed.
struct FloorAgents(Vec<(u32, Child)>);

impl FloorAgents {
    /// The first agent that has ended, and how.
    fn exited(&mut self) -> Option<(u32, std::process::ExitStatus)> {
        self.0
            .iter_mut()
            .find_map(|(robot, child)| Some((*robot, child.try_wait().ok()??)))
    }
}

impl Drop for FloorAgents {
    fn drop(&mut self) {
        let mut all: Vec<&mut Child> = self.0.iter_mut().map(|(_, child)| child).collect();
        if launch::stop_children(&mut all, Duration::from_secs(2)).killed {
            launch::clean_stale_nodes();
        }
    }
}

/// The floor of `agents` agent processes (`swarm bench floor-agent`) over `transport`, for
/// `ticks` ticks.
pub fn floor(transport: TransportKind, agents: usize, ticks: u64) -> Result<FloorFigures, SuiteError> {
    let floor_error = |source| match source {
        FloorError::Interrupted => {
            launch::note_interrupt();
            SuiteError::Interrupted
        }
        source => SuiteError::Floor { agents, source },
    };
    let run = launch::fresh_run_id();
    let transport = match transport {
        TransportKind::Ipc => FloorTransport::Ipc,
        TransportKind::Zenoh => {
            let port = std::net::TcpListener::bind("127.0.0.1:0")
                .and_then(|listener| listener.local_addr())
                .map_err(SuiteError::NoPort)?
                .port();
            FloorTransport::Zenoh {
                endpoint: format!("tcp/127.0.0.1:{port}"),
            }
        }
    };
    let mut world = FloorWorld::open(&transport, run.as_str(), agents).map_err(floor_error)?;
    let exe = std::env::current_exe().map_err(SuiteError::Spawn)?;
    let mut children = FloorAgents(Vec::with_capacity(agents));
    for robot in 0..agents as u32 {
        let mut command = Command::new(&exe);
        command.args(["bench", "floor-agent", "--run", run.as_str()]).args([
            "--agents",
            &agents.to_string(),
            "--robot",
            &robot.to_string(),
        ]);
        if let FloorTransport::Zenoh { endpoint } = &transport {
            command.args(["--zenoh", endpoint]);
        }
        launch::die_with_parent(&mut command);
        let child = command
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .map_err(SuiteError::Spawn)?;
        children.0.push((robot, child));
    }
    // A second at a time, so that an agent that failed to start ends the wait at once.
    let joining = Instant::now();
    loop {
        if launch::interrupted() {
            return Err(SuiteError::Interrupted);
        }
        match world.join(Duration::from_secs(1)) {
            Ok(()) => break,
            Err(FloorError::Timeout { .. }) if joining.elapsed() < FLOOR_PATIENCE => {
                if let Some((robot, status)) = children.exited() {
                    return Err(SuiteError::FloorAgent { robot, status });
                }
            }
            Err(error) => return Err(floor_error(error)),
        }
    }
    let mut ticks_us = Vec::with_capacity(ticks as usize);
    let began = Instant::now();
    for tick in 1..=ticks {
        if launch::interrupted() {
            return Err(SuiteError::Interrupted);
        }
        let start = Instant::now();
        world.tick(tick, FLOOR_PATIENCE).map_err(floor_error)?;
        ticks_us.push(start.elapsed().as_secs_f64() * 1e6);
    }
    let took = began.elapsed();
    world.stop().map_err(floor_error)?;
    for (robot, child) in &mut children.0 {
        let status = child.wait().map_err(SuiteError::Spawn)?;
        if !status.success() {
            return Err(SuiteError::FloorAgent { robot: *robot, status });
        }
    }
    let (p50_us, p99_us) = percentiles(ticks_us).ok_or(SuiteError::NoTicks)?;
    Ok(FloorFigures {
        ticks_per_s: ticks as f64 / took.as_secs_f64().max(f64::MIN_POSITIVE),
        p50_us,
        p99_us,
    })
}

/// Time per robot-step of the in-process runner on RVO2's circle of `robots`: a window from
/// rest, and one where the robots crowd near the centre.
pub fn orca_core(robots: usize) -> OrcaCore {
    let scenario = rvo2_circle(robots);
    let start = Runner::new(&scenario);
    let mut crowd = start.clone();
    for _ in 0..rvo2_circle_crowd_step(robots) {
        crowd.step();
    }
    let per_robot_step = |initial: &Runner| {
        let mut runner = initial.clone();
        let began = Instant::now();
        for _ in 0..ORCA_WINDOW {
            runner.step();
        }
        began.elapsed().as_secs_f64() * 1e9 / (robots as f64 * ORCA_WINDOW as f64)
    };
    OrcaCore {
        robots,
        ns_per_robot_step: per_robot_step(&crowd),
        ns_per_robot_step_start: per_robot_step(&start),
    }
}

/// Time per evaluation of each controller, compiled, over a spread of inputs.
pub fn fuzzy() -> Result<Fuzzy, SuiteError> {
    let load = |text: &str| {
        fis_file::parse(text)
            .map(|fis| CompiledFis::new(&fis))
            .map_err(|error| SuiteError::Fuzzy(error.to_string()))
    };
    let (flc1, flc2) = (load(FLC1)?, load(FLC2)?);
    let inputs: Vec<[f64; 3]> = (0..64)
        .map(|i| {
            let t = f64::from(i) / 63.0;
            [
                100.0 * t,
                200.0 * (1.0 - t),
                1000.0 * (t - 0.5) * f64::from(i % 3) / 2.0,
            ]
        })
        .collect();
    let mut scratch = Scratch::default();
    let mut outputs = Vec::new();
    let mut time = |fis: &CompiledFis, shape: fn([f64; 3]) -> [f64; 3]| -> Result<f64, SuiteError> {
        const ROUNDS: usize = 200;
        let began = Instant::now();
        for _ in 0..ROUNDS {
            for x in &inputs {
                fis.evaluate_with(&shape(*x), Resolution::Exact, &mut scratch, &mut outputs)
                    .map_err(|error| SuiteError::Fuzzy(error.to_string()))?;
                std::hint::black_box(&outputs);
            }
        }
        Ok(began.elapsed().as_secs_f64() * 1e9 / (ROUNDS * inputs.len()) as f64)
    };
    Ok(Fuzzy {
        flc1_ns: time(&flc1, |x| x)?,
        // FLC2's inputs: relative speed, distance (its own scale), heading.
        flc2_ns: time(&flc2, |x| [x[1], x[0] / 12.5, x[2]])?,
    })
}

impl Figures {
    /// The figures as a Markdown table.
    pub fn markdown(&self) -> String {
        let number = |value: Option<f64>| value.map_or("-".to_string(), |v| format!("{v:.0}"));
        let seconds = |value: Option<f64>| value.map_or("-".to_string(), |v| format!("{v:.2}"));
        let mut out = String::from(
            "| transport | robots | steps | ticks/s | tick p50 (us) | tick p99 (us) | floor ticks/s | floor p50 (us) | floor p99 (us) | swarm / floor | agent PSS (KiB) | start (s) | exit (s) | bridge (B/tick) |\n\
             |---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
        );
        let tenths = |value: Option<f64>| value.map_or("-".to_string(), |v| format!("{v:.1}"));
        let hundredths = |value: Option<f64>| value.map_or("-".to_string(), |v| format!("{v:.2}"));
        for row in &self.swarm {
            let ratio = row
                .floor_ticks_per_s
                .map(|floor| row.ticks_per_s / floor.max(f64::MIN_POSITIVE));
            out.push_str(&format!(
                "| {} | {} | {} | {:.1} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                row.transport,
                row.agents,
                row.steps,
                row.ticks_per_s,
                number(row.tick_p50_us),
                number(row.tick_p99_us),
                tenths(row.floor_ticks_per_s),
                number(row.floor_tick_p50_us),
                number(row.floor_tick_p99_us),
                hundredths(ratio),
                row.agent_pss_kib.map_or("-".to_string(), |pss| pss.to_string()),
                seconds(row.start_s),
                seconds(row.exit_s),
                number(row.bridge_bytes_per_tick),
            ));
        }
        let zenoh_at = |name: &str| {
            self.swarm
                .iter()
                .find(|row| row.transport == name && row.agents == 100)
                .map(|row| row.ticks_per_s)
        };
        if let (Some(bridged), Some(sessions)) = (zenoh_at("zenoh+bridge"), zenoh_at("zenoh")) {
            out.push_str(&format!(
                "\n100 robots over zenoh: one bridge {bridged:.1} ticks/s, a session each {sessions:.1}: {:.1}x.\n",
                bridged / sessions.max(f64::MIN_POSITIVE)
            ));
        }
        out.push_str(&format!(
            "\nORCA core, RVO2's circle of {} robots in-process: {:.0} ns per robot-step crowded, {:.0} from rest.\n\
             Fuzzy controllers, compiled: FLC1 {:.0} ns, FLC2 {:.0} ns per evaluation.\n",
            self.orca_core.robots,
            self.orca_core.ns_per_robot_step,
            self.orca_core.ns_per_robot_step_start,
            self.fuzzy.flc1_ns,
            self.fuzzy.flc2_ns,
        ));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_bench_scenario_reads_and_no_robot_arrives_within_its_steps() {
        for SwarmRow { agents, steps, .. } in (Plan { quick: false }).swarms() {
            let scenario = world::scenario::Scenario::from_toml(&scenario_text(agents, steps), "bench.toml").unwrap();
            assert_eq!(scenario.robots.len(), agents);
            let crossing = scenario
                .robots
                .iter()
                .map(|robot| (robot.goal - robot.start).length() / robot.params.max_speed)
                .fold(f32::INFINITY, f32::min);
            assert!(
                f64::from(crossing) > steps as f64 * f64::from(scenario.dt),
                "{agents} robots arrive within {steps} steps"
            );
        }
    }

    #[test]
    fn this_process_has_a_pss_and_no_agent_of_a_run_that_is_not() {
        assert!(pss_kib(std::process::id()).is_some_and(|pss| pss > 0));
        assert_eq!(agent_process("no-such-run", 0), None);
    }

    #[test]
    fn the_quick_plan_is_the_small_swarms_of_both_transports() {
        let quick = Plan { quick: true }.swarms();
        assert!(quick.iter().all(|row| row.agents <= 100));
        assert!(
            quick
                .iter()
                .any(|row| row.transport == TransportKind::Zenoh && !row.bridge)
        );
        assert!(quick.iter().any(|row| row.bridge));
    }
}
