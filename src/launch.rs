//! `swarm run`: starts the observer, the world and one agent process per robot, shows
//! progress, waits for the end and prints the summary. A failing world or observer, or
//! Ctrl-C, stops every process it started; a dead agent does not (the world declares its
//! robot lost and the run goes on).

use std::ffi::OsString;
use std::io::{BufRead, BufReader, IsTerminal, Read};
use std::path::PathBuf;
use std::process::{Child, ChildStdout, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use proto::message::{MediumMode, Message, Peer};
use proto::{RunId, Sizing, Subscription};

use crate::link::{Link, LinkError};
use crate::options::{ArgsError, LinkArgs, OutputArgs, RunArgs, SizingArgs, TransportKind};

/// Set by SIGINT / SIGTERM.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    INTERRUPTED.store(true, Ordering::SeqCst);
}

/// Makes Ctrl-C and SIGTERM set a flag instead of killing the launcher, so that it can stop
/// its children first.
pub fn catch_interrupts() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

/// Notes a termination request that another handler took (iceoryx2's), so that
/// [`interrupted`] tells it from now on.
pub fn note_interrupt() {
    INTERRUPTED.store(true, Ordering::SeqCst);
}

/// Whether Ctrl-C or SIGTERM came.
pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}

/// A fresh run id: the launcher's pid and the time.
pub fn fresh_run_id() -> RunId {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |elapsed| elapsed.as_nanos());
    RunId::new(&format!("run-{}-{}", std::process::id(), nanos % 1_000_000_000_000)).expect("a valid run id")
}

/// The executable of a role: the binary of that name beside this one, else this binary
/// (`swarm`) with the role as its subcommand.
pub fn role_command(role: &str) -> Command {
    let me = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("swarm"));
    let sibling = me.with_file_name(role);
    let mut command = if sibling.is_file() && me.file_name().is_some_and(|name| name != role) {
        Command::new(sibling)
    } else {
        let mut command = Command::new(&me);
        command.arg(role);
        use std::os::unix::process::CommandExt;
        command.arg0(role);
        command
    };
    die_with_parent(&mut command);
    command
}

/// A child gets SIGTERM when the launcher dies, even by SIGKILL: no orphans.
pub(crate) fn die_with_parent(command: &mut Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: getpid, prctl, getppid and _exit are async-signal-safe and touch no memory of
    // the parent.
    let parent = unsafe { libc::getpid() };
    unsafe {
        command.pre_exec(move || {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            // The parent may have died between the fork and the prctl: then no signal comes.
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            Ok(())
        });
    }
}

/// How long a node directory that no listing knows must be untouched before it is taken for
/// the leftover of a process killed while creating its node.
pub const ORPHANED_NODE_AGE: Duration = Duration::from_secs(60);

/// Removes what crashed runs left in iceoryx2's directories ([`proto::ipc::clean`]), logging
/// what it removed; a failure is logged, not fatal (the run does not need it).
pub fn clean_stale_nodes() {
    match proto::ipc::clean(ORPHANED_NODE_AGE) {
        Ok(cleaned) if cleaned != proto::ipc::Cleaned::default() => tracing::info!(
            "removed what crashed runs left: {} dead nodes, {} orphaned node directories",
            cleaned.dead_nodes,
            cleaned.orphaned_directories
        ),
        Ok(_) => {}
        Err(error) => tracing::warn!("cannot remove what crashed runs left: {error}"),
    }
}

/// How long stopped agents have to end on their own before they are killed: one still
/// connecting on a loaded machine must get to the end of creating its node.
const AGENTS_GRACE: Duration = Duration::from_secs(5);

/// Why a swarm (or a host's agents) could not be run to its end.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The arguments are wrong.
    #[error(transparent)]
    Args(#[from] ArgsError),
    /// A secured run asked for the direct medium.
    #[error(
        "--secure takes the relay medium (see docs/security.md: zenoh's TLS links stalled in the direct medium's mesh)"
    )]
    SecureDirect,
    /// No free local port for zenoh.
    #[error("no free local port: {0}")]
    NoPort(std::io::Error),
    /// A role's process would not start.
    #[error("cannot start the {role}: {source}")]
    Spawn { role: Peer, source: std::io::Error },
    /// The observer did not say it was ready (what it said instead, if anything).
    #[error("the observer did not start{}", .0.as_ref().map_or(" in time".to_string(), |said| format!(": {said:?}")))]
    ObserverNotReady(Option<String>),
    /// The observer died before the world ended.
    #[error("the observer ended early ({0})")]
    ObserverEnded(ExitStatus),
    /// The world's process failed.
    #[error("the world failed ({0})")]
    WorldFailed(ExitStatus),
    /// The observer ended without a report.
    #[error("the observer failed: no report")]
    NoReport,
    /// The launcher's own link (the progress bar) failed.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// What crashed agents left in shared memory could not be removed.
    #[error("cannot remove what the agents left: {0}")]
    Cleanup(proto::transport::OpenError),
    /// Ctrl-C or SIGTERM.
    #[error("interrupted")]
    Interrupted,
    /// `--bridge` without zenoh to bridge to.
    #[error("--bridge carries robots over zenoh: give --transport zenoh")]
    BridgeNeedsZenoh,
    /// `--bridge` for robots that are not one range.
    #[error("--bridge serves one range of robots (`8-15`), not {0}")]
    BridgeRange(String),
    /// The bridge did not say it was ready (what it said instead, if anything).
    #[error("the bridge did not start{}", .0.as_ref().map_or(" in time".to_string(), |said| format!(": {said:?}")))]
    BridgeNotReady(Option<String>),
}

/// The one range `ids` make, if they make one.
pub fn one_range(ids: &[u32]) -> Option<std::ops::RangeInclusive<u32>> {
    let (&first, &last) = (ids.iter().min()?, ids.iter().max()?);
    (ids.len() as u64 == u64::from(last - first) + 1).then_some(first..=last)
}

/// A started bridge: its process, and its output (a line `ready`, then its traffic as JSON).
struct BridgeChild {
    child: Child,
    out: BufReader<ChildStdout>,
}

/// Starts the bridge of `robots` (`swarm bridge`) and waits until it says it is ready; returns
/// it and the link its robots' agents take (ipc, in its domain).
fn spawn_bridge(
    robots: &std::ops::RangeInclusive<u32>,
    link: &LinkArgs,
    run: &RunId,
    sizing: &SizingArgs,
) -> Result<(BridgeChild, LinkArgs), LaunchError> {
    if link.transport != TransportKind::Zenoh {
        return Err(LaunchError::BridgeNeedsZenoh);
    }
    let peer = Peer::Bridge {
        first: *robots.start(),
        last: *robots.end(),
    };
    // A secured run's bridge has a role of its own (`swarm secure init --bridge A-B`).
    link.check_secure([peer])?;
    let mut command = role_command("bridge");
    command
        .arg("--ids")
        .arg(format!("{}-{}", robots.start(), robots.end()))
        .args(sizing.to_args())
        .args(link_args_for(link, run, false))
        .stdin(Stdio::null())
        .stdout(Stdio::piped());
    let mut child = command
        .spawn()
        .map_err(|source| LaunchError::Spawn { role: peer, source })?;
    let Some(stdout) = child.stdout.take() else {
        return Err(LaunchError::BridgeNotReady(None));
    };
    let mut bridge = BridgeChild {
        child,
        out: BufReader::new(stdout),
    };
    if let Err(said) = read_ready(&mut bridge.out, Duration::from_secs(60)) {
        let _ = bridge.child.kill();
        let _ = bridge.child.wait();
        return Err(LaunchError::BridgeNotReady(said));
    }
    let mut agents = LinkArgs::local(run.as_str(), TransportKind::Ipc);
    agents.world_silence_s = link.world_silence_s;
    agents.ipc_domain = Some(crate::roles::bridge::default_domain(robots));
    Ok((bridge, agents))
}

/// Waits up to `timeout` for a bridge to end (then stops it: SIGTERM, SIGKILL 2 s later), and
/// reads the traffic it reports. One that failed or had to be stopped may leave its node and
/// services in shared memory: they are removed.
fn finish_bridge(bridge: &mut BridgeChild, timeout: Duration) -> Option<crate::roles::bridge::Traffic> {
    let deadline = Instant::now() + timeout;
    while matches!(bridge.child.try_wait(), Ok(None)) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    let stopped = stop_children(&mut [&mut bridge.child], Duration::from_secs(2));
    let status = bridge.child.wait().ok();
    let mut report = String::new();
    let _ = bridge.out.read_to_string(&mut report);
    if stopped.signalled || !status.is_some_and(|status| status.success()) {
        tracing::warn!("the bridge ended abnormally ({status:?})");
        if let Err(error) = proto::ipc::remove_stale_resources() {
            tracing::warn!("cannot remove what the bridge left behind: {error}");
        }
    }
    report.lines().find_map(|line| serde_json::from_str(line).ok())
}

/// Starts the agents `ids` of a run on this machine and waits for them (`swarm agents`). Ctrl-C
/// or SIGTERM, while they start or run, stops them all (and on ipc removes what they leave);
/// returns how many ended abnormally.
///
/// With `bridge`, the agents run over ipc behind one bridge process (`swarm bridge`), which
/// alone speaks zenoh for them; its traffic is printed at the end.
pub fn run_agents(
    ids: Vec<u32>,
    link: &LinkArgs,
    run: &RunId,
    sizing: &SizingArgs,
    bridge: bool,
) -> Result<usize, LaunchError> {
    catch_interrupts();
    let mut children = Children::new(if bridge { TransportKind::Ipc } else { link.transport });
    if children.ipc {
        clean_stale_nodes();
    }
    let agents_link = if bridge {
        let robots = one_range(&ids).ok_or_else(|| LaunchError::BridgeRange(format!("{ids:?}")))?;
        let (started, agents_link) = spawn_bridge(&robots, link, run, sizing)?;
        children.bridge = Some(started);
        agents_link
    } else {
        link.clone()
    };
    for id in ids {
        if interrupted() {
            children.stop_all(AGENTS_GRACE);
            return Err(LaunchError::Interrupted);
        }
        children.agents.extend(spawn_agents([id], &agents_link, run, sizing)?);
    }
    let mut failed = 0;
    let mut running: Vec<usize> = (0..children.agents.len()).collect();
    let mut bridge_ended: Option<Instant> = None;
    while !running.is_empty() {
        if interrupted() {
            children.stop_all(AGENTS_GRACE);
            return Err(LaunchError::Interrupted);
        }
        // A bridge ends well once its robots have the world's Stop: they end on their own,
        // soon. One that failed leaves them no way to the world: they are stopped at once.
        if let Some(started) = children.bridge.as_mut()
            && let Ok(Some(status)) = started.child.try_wait()
        {
            let ended = *bridge_ended.get_or_insert_with(Instant::now);
            if !status.success() || ended.elapsed() >= 2 * AGENTS_GRACE {
                eprintln!("the bridge ended ({status}) with robots still running: stopping them");
                children.stop_all(AGENTS_GRACE);
                return Ok(failed + running.len());
            }
        }
        running.retain(|&index| {
            let (id, child) = &mut children.agents[index];
            match child.try_wait() {
                Ok(None) => true,
                Ok(Some(status)) => {
                    if !status.success() {
                        failed += 1;
                        eprintln!("agent {id}: {status}");
                    }
                    false
                }
                Err(error) => {
                    failed += 1;
                    eprintln!("agent {id}: {error}");
                    false
                }
            }
        });
        std::thread::sleep(Duration::from_millis(50));
    }
    if let Some(started) = children.bridge.as_mut() {
        match finish_bridge(started, Duration::from_secs(20)) {
            Some(traffic) => println!("{}", serde_json::to_string(&traffic).unwrap_or_default()),
            None => failed += 1,
        }
    }
    Ok(failed)
}

/// What `swarm run` needs.
#[derive(Clone, Debug)]
pub struct Launch {
    /// The scenario and simulation flags.
    pub run: RunArgs,
    /// Transport flags.
    pub link: LinkArgs,
    /// What the observer writes, and how it counts.
    pub outputs: OutputArgs,
    /// No progress bar.
    pub quiet: bool,
    /// The agents over ipc behind one bridge, which speaks zenoh to the world for them.
    pub bridge: bool,
}

/// How a launched run ended.
#[derive(Debug)]
pub struct Ended {
    /// The observer's summary table.
    pub summary: String,
    /// The run's id.
    pub run: RunId,
    /// Agents whose process ended abnormally.
    pub failed_agents: Vec<u32>,
    /// The world ended the run because every robot was lost.
    pub every_robot_lost: bool,
    /// What went through the bridge, in a bridged run.
    pub bridge: Option<crate::roles::bridge::Traffic>,
}

struct Children {
    observer: Option<Child>,
    world: Option<Child>,
    agents: Vec<(u32, Child)>,
    bridge: Option<BridgeChild>,
    /// Whether the run is on ipc, where a process that had to be stopped may leave shared
    /// memory behind.
    ipc: bool,
    /// Whether some child was still running when stopped (signalled).
    signalled: bool,
}

impl Children {
    /// None yet, over `transport`.
    fn new(transport: TransportKind) -> Self {
        Children {
            observer: None,
            world: None,
            agents: Vec::new(),
            bridge: None,
            ipc: transport == TransportKind::Ipc,
            signalled: false,
        }
    }

    fn all(&mut self) -> impl Iterator<Item = &mut Child> {
        self.observer
            .iter_mut()
            .chain(self.world.iter_mut())
            .chain(self.agents.iter_mut().map(|(_, child)| child))
            .chain(self.bridge.iter_mut().map(|bridge| &mut bridge.child))
    }

    /// SIGTERM to everyone still running, SIGKILL after `grace`.
    fn stop_all(&mut self, grace: Duration) {
        let mut all: Vec<&mut Child> = self.all().collect();
        let stopped = stop_children(&mut all, grace);
        self.signalled |= stopped.signalled;
    }
}

/// What [`stop_children`] had to do.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Stopped {
    /// Some child was still running: it was sent SIGTERM.
    pub signalled: bool,
    /// Some child was still running after the grace: it was killed.
    pub killed: bool,
}

/// SIGTERM to each of `children` still running, SIGKILL to those still running after `grace`;
/// every one is waited for.
pub(crate) fn stop_children(children: &mut [&mut Child], grace: Duration) -> Stopped {
    let mut stopped = Stopped::default();
    for child in children.iter_mut() {
        if matches!(child.try_wait(), Ok(None)) {
            stopped.signalled = true;
            // SAFETY: kill only sends a signal to our own child.
            unsafe {
                libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
            }
        }
    }
    let deadline = Instant::now() + grace;
    for child in children.iter_mut() {
        while matches!(child.try_wait(), Ok(None)) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        if matches!(child.try_wait(), Ok(None)) {
            stopped.killed = true;
            let _ = child.kill();
        }
        let _ = child.wait();
    }
    stopped
}

impl Drop for Children {
    fn drop(&mut self) {
        // Whatever way the launcher leaves, it leaves no process behind, nor (on ipc) what
        // the ones it had to stop may have left in shared memory (a Ctrl-C mid-run did).
        self.stop_all(Duration::from_secs(2));
        let failed = self.agents.iter_mut().any(|(_, child)| {
            child
                .try_wait()
                .is_ok_and(|status| status.is_some_and(|status| !status.success()))
        });
        if self.ipc
            && (self.signalled || failed)
            && let Err(error) = proto::ipc::remove_stale_resources()
        {
            tracing::warn!("cannot remove what stopped processes left behind: {error}");
        }
    }
}

/// Starts `ids` agent processes of a run and returns them.
pub fn spawn_agents(
    ids: impl IntoIterator<Item = u32>,
    link: &LinkArgs,
    run: &RunId,
    sizing: &SizingArgs,
) -> Result<Vec<(u32, Child)>, LaunchError> {
    let mut agents = Vec::new();
    for id in ids {
        let mut command = role_command("agent");
        command
            .arg("--id")
            .arg(id.to_string())
            .args(sizing.to_args())
            .args(link_args_for(link, run, false))
            .stdin(Stdio::null())
            .stdout(Stdio::null());
        let child = command.spawn().map_err(|source| LaunchError::Spawn {
            role: Peer::Robot(id),
            source,
        })?;
        agents.push((id, child));
    }
    Ok(agents)
}

/// The link flags of a child: zenoh children connect to the world, which listens.
fn link_args_for(link: &LinkArgs, run: &RunId, world: bool) -> Vec<OsString> {
    let mut child = link.clone();
    if link.transport == TransportKind::Zenoh && !world {
        child.connect.extend(link.listen.iter().cloned());
        child.listen.clear();
    }
    child.to_args(run)
}

/// Runs a whole swarm on this machine.
pub fn launch(options: &Launch) -> Result<Ended, LaunchError> {
    let scenario = options.run.scenario()?;
    let robots = scenario.robots.len() as u32;
    if options.bridge {
        // The robots are behind the bridge, over ipc: the bridge's role instead of theirs.
        let roles = [Peer::World, Peer::Observer, Peer::Launcher];
        options.link.check_secure(roles.into_iter().chain([Peer::Bridge {
            first: 0,
            last: robots.saturating_sub(1),
        }]))?;
    } else {
        options.link.check_secure(proto::secure::roles(robots))?;
    }
    if options.link.secure.is_some() && options.run.medium() == MediumMode::Direct {
        return Err(LaunchError::SecureDirect);
    }
    if options.link.transport == TransportKind::Ipc {
        clean_stale_nodes();
    }
    options.outputs.settings()?;
    let run = match &options.link.run_id {
        Some(name) => RunId::new(name).map_err(ArgsError::from)?,
        None => fresh_run_id(),
    };
    let mut link_args = options.link.clone();
    link_args.run_id = Some(run.as_str().to_string());
    // zenoh on one machine: the world listens on a free local port (or the one given), and
    // the observer on another that the world connects to, so that the observer, which starts
    // first, is linked before the world publishes anything.
    let mut observer_endpoint = None;
    if link_args.transport == TransportKind::Zenoh {
        let protocol = link_args.protocol();
        if link_args.listen.is_empty() && link_args.connect.is_empty() {
            link_args.listen.push(format!("{protocol}/127.0.0.1:{}", free_port()?));
        }
        observer_endpoint = Some(format!("{protocol}/127.0.0.1:{}", free_port()?));
    }
    let sizing = SizingArgs {
        robots: scenario.robots.len(),
        direct: options.run.medium() == MediumMode::Direct,
    };
    if options.bridge && link_args.transport != TransportKind::Zenoh {
        return Err(LaunchError::BridgeNeedsZenoh);
    }
    let mut children = Children::new(if options.bridge {
        TransportKind::Ipc
    } else {
        link_args.transport
    });

    // The observer first: it must be subscribed before the world's first Truth.
    let mut observer = role_command("observer");
    let mut observer_link = link_args.clone();
    if let Some(endpoint) = &observer_endpoint {
        observer_link.listen = vec![endpoint.clone()];
        observer_link.connect.clear();
    }
    observer
        .args(sizing.to_args())
        .args(observer_link.to_args(&run))
        .stdin(Stdio::null())
        .stdout(Stdio::piped());
    observer.args(options.outputs.to_args());
    let mut observer = observer.spawn().map_err(|source| LaunchError::Spawn {
        role: Peer::Observer,
        source,
    })?;
    let Some(stdout) = observer.stdout.take() else {
        return Err(LaunchError::ObserverNotReady(None));
    };
    let mut observer_out = BufReader::new(stdout);
    children.observer = Some(observer);
    wait_ready(&mut observer_out, Duration::from_secs(60))?;

    let mut world = role_command("world");
    let mut world_link = link_args.clone();
    world_link.connect.extend(observer_endpoint.iter().cloned());
    world
        .args(options.run.to_args())
        .args(link_args_for(&world_link, &run, true))
        .stdin(Stdio::null())
        .stdout(Stdio::null());
    children.world = Some(world.spawn().map_err(|source| LaunchError::Spawn {
        role: Peer::World,
        source,
    })?);
    let robots = 0..scenario.robots.len() as u32;
    let agents_link = if options.bridge {
        let (started, agents_link) = spawn_bridge(&(0..=robots.end - 1), &link_args, &run, &sizing)?;
        children.bridge = Some(started);
        agents_link
    } else {
        link_args.clone()
    };
    children.agents = spawn_agents(robots, &agents_link, &run, &sizing)?;

    let progress = (!options.quiet && std::io::stderr().is_terminal())
        .then(|| Progress::new(&link_args, &run, sizing.sizing(), scenario.max_steps))
        .transpose()?;
    let world_status = supervise(&mut children, progress)?;
    let every_robot_lost = world_status.code() == Some(i32::from(crate::roles::world::EVERY_ROBOT_LOST_EXIT));
    if !world_status.success() && !every_robot_lost {
        return Err(LaunchError::WorldFailed(world_status));
    }
    let observer_status = wait_child(children.observer.as_mut(), Duration::from_secs(60));
    let mut summary = String::new();
    let _ = observer_out.read_to_string(&mut summary);
    if !observer_status.is_some_and(|status| status.success()) {
        return Err(LaunchError::NoReport);
    }
    let mut failed_agents = Vec::new();
    // One deadline for them all: a thousand agents stuck would otherwise cost 10 s each.
    let agents_deadline = Instant::now() + Duration::from_secs(10);
    for (id, child) in &mut children.agents {
        match wait_child(Some(child), agents_deadline.saturating_duration_since(Instant::now())) {
            Some(status) if status.success() => {}
            _ => failed_agents.push(*id),
        }
    }
    let bridge = children
        .bridge
        .as_mut()
        .and_then(|started| finish_bridge(started, Duration::from_secs(20)));
    if children.bridge.is_some() && bridge.is_none() {
        tracing::warn!("the bridge reported no traffic (it failed, or was stopped)");
    }
    let ipc = children.ipc;
    drop(children);
    if ipc && !failed_agents.is_empty() {
        // Agents that died leave shared memory behind: remove it.
        proto::ipc::remove_stale_resources().map_err(LaunchError::Cleanup)?;
    }
    Ok(Ended {
        summary,
        run,
        failed_agents,
        every_robot_lost,
        bridge,
    })
}

fn free_port() -> Result<u16, LaunchError> {
    let port = std::net::TcpListener::bind("127.0.0.1:0").and_then(|listener| listener.local_addr());
    Ok(port.map_err(LaunchError::NoPort)?.port())
}

/// Reads the observer's first line, `ready`.
fn wait_ready(out: &mut BufReader<ChildStdout>, timeout: Duration) -> Result<(), LaunchError> {
    read_ready(out, timeout).map_err(LaunchError::ObserverNotReady)
}

/// Reads a child's first line, which must be `ready`; else what it said, if anything.
fn read_ready(out: &mut BufReader<ChildStdout>, timeout: Duration) -> Result<(), Option<String>> {
    let (sender, receiver) = std::sync::mpsc::channel();
    let mut line = String::new();
    // Reading blocks; the observer writes the line at once or dies (closing the pipe).
    let result = std::thread::scope(|scope| {
        scope.spawn(|| {
            let _ = sender.send(out.read_line(&mut line).map(|_| ()));
        });
        receiver.recv_timeout(timeout)
    });
    match result {
        Ok(Ok(())) if line.trim() == "ready" => Ok(()),
        Ok(_) => Err(Some(line.trim().to_string())),
        Err(_) => Err(None),
    }
}

fn wait_child(child: Option<&mut Child>, timeout: Duration) -> Option<ExitStatus> {
    let child = child?;
    let deadline = Instant::now() + timeout;
    loop {
        match child.try_wait() {
            Ok(Some(status)) => return Some(status),
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(20)),
            _ => {
                let _ = child.kill();
                return child.wait().ok().filter(|_| false);
            }
        }
    }
}

/// Waits for the world to end, showing progress; stops everything on Ctrl-C or when the
/// observer dies.
fn supervise(children: &mut Children, mut progress: Option<Progress>) -> Result<ExitStatus, LaunchError> {
    // Agents whose abnormal end was logged already.
    let mut reported = Vec::new();
    loop {
        if interrupted() {
            children.stop_all(Duration::from_secs(2));
            return Err(LaunchError::Interrupted);
        }
        if let Some(world) = children.world.as_mut()
            && let Ok(Some(status)) = world.try_wait()
        {
            if let Some(progress) = progress.as_mut() {
                progress.finish();
            }
            return Ok(status);
        }
        if let Some(observer) = children.observer.as_mut()
            && let Ok(Some(status)) = observer.try_wait()
            && !status.success()
        {
            children.stop_all(Duration::from_secs(2));
            return Err(LaunchError::ObserverEnded(status));
        }
        for (id, child) in &mut children.agents {
            if !reported.contains(id)
                && let Ok(Some(status)) = child.try_wait()
                && !status.success()
            {
                reported.push(*id);
                tracing::warn!("agent {id} ended ({status}); the world will declare its robot lost");
            }
        }
        match progress.as_mut() {
            Some(progress) => progress.update(),
            None => std::thread::sleep(Duration::from_millis(50)),
        }
    }
}

/// A progress bar fed by the Truth the launcher listens to.
struct Progress {
    link: Link,
    truth: proto::SubscriberId,
    bar: indicatif::ProgressBar,
}

impl Progress {
    fn new(link_args: &LinkArgs, run: &RunId, sizing: Sizing, max_steps: u64) -> Result<Progress, LinkError> {
        let mut link = Link::over(
            crate::link::connect_transport(link_args, run, Peer::Launcher, sizing)?,
            run.clone(),
        );
        let truth = link.subscribe(Subscription::Truth)?;
        let bar = indicatif::ProgressBar::new(max_steps);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:40}] step {pos}/{len} {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        Ok(Progress { link, truth, bar })
    }

    fn update(&mut self) {
        let _ = self.link.wait(Duration::from_millis(100));
        let mut latest = None;
        let _ = self.link.receive(self.truth, |envelope| {
            if let Message::Truth(truth) = &envelope.message {
                let lost = truth.robots.iter().filter(|robot| robot.lost).count();
                latest = Some((envelope.header.tick, lost));
            }
        });
        if let Some((tick, lost)) = latest {
            self.bar.set_position(tick);
            if lost > 0 {
                self.bar.set_message(format!("{lost} lost"));
            }
        }
    }

    fn finish(&mut self) {
        self.bar.finish_and_clear();
    }
}
