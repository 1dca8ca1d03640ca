//! The observer process: tallies the true states the world publishes (continuous collision
//! detection and the run's metrics, `observer::metrics`), and writes the report, the trace
//! and the plot at the end. A thin shell.

use std::fs::File;
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use observer::causes::{Classifier, Diagnosis, Reported};
use observer::metrics::{Settings, Tally};
use observer::plot::{Paths, PlotOptions};
use observer::report::{LocalizationErrors, Report, RunInfo};
use observer::trace::TraceWriter;
use proto::message::{ControlKind, Message, Peer, Setup, Truth};
use proto::transport::WaitError;
use proto::{Sizing, Subscription};
use world::physics::Body;

use crate::link::{Link, LinkError, WorldGone, WorldWatch};
use crate::options::{ArgsError, LinkArgs, OutputArgs};

/// After the world's Stop, how long to wait for Truth still under way.
const STRAGGLER_PATIENCE: Duration = Duration::from_secs(5);

/// Why the observer could not report a run, or reported only part of it.
#[derive(Debug, thiserror::Error)]
pub enum ObserverError {
    /// Its arguments are wrong.
    #[error(transparent)]
    Args(#[from] ArgsError),
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// Waiting on the link failed, or was interrupted.
    #[error("observer interrupted: {0}")]
    Wait(WaitError),
    /// An output file could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Write { path: PathBuf, source: std::io::Error },
    /// No world was heard at all.
    #[error("{0}; no Setup came")]
    NoWorld(WorldGone),
    /// The world went silent during the run: the report covers the ticks before.
    #[error("{gone}: the report covers ticks 0..{ticks} only")]
    WorldGone { gone: WorldGone, ticks: u64 },
    /// The Stop came before any Setup.
    #[error("the run stopped before its Setup reached the observer")]
    StoppedBeforeSetup,
    /// The plot has no font.
    #[error(transparent)]
    Font(#[from] observer::plot::FontError),
    /// The plot could not be drawn.
    #[error(transparent)]
    Plot(#[from] observer::plot::PlotError),
}

/// Observes one run; `ready` is called once subscribed (the launcher starts the world only
/// then, so that no Truth is missed).
pub fn run(
    link_args: &LinkArgs,
    sizing: Sizing,
    outputs: &OutputArgs,
    ready: impl FnOnce(),
) -> Result<Report, ObserverError> {
    // Bad settings are an error before connecting, not after.
    outputs.settings()?;
    let link = Link::connect(link_args, Peer::Observer, sizing)?;
    observe(link, outputs, link_args.world_silence(), ready)
}

/// Observes the run over `link` until the world's Stop (and the Truth still under way), or
/// until the world has been silent for longer than `world_silence` allows (see
/// [`WorldWatch`]); `ready` is called once subscribed.
pub fn observe(
    mut link: Link,
    outputs: &OutputArgs,
    world_silence: Duration,
    ready: impl FnOnce(),
) -> Result<Report, ObserverError> {
    let settings = outputs.settings()?;
    let setup_subscriber = link.subscribe(Subscription::Setup)?;
    let truth_subscriber = link.subscribe(Subscription::Truth)?;
    let control = link.subscribe(Subscription::Control)?;
    ready();

    let mut observation: Option<Observation> = None;
    let mut trace: Option<TraceWriter<File>> = None;
    let mut stop: Option<(u64, Instant)> = None;
    // Truth before Setup cannot be tallied yet: it waits here.
    let mut pending_truths = Vec::new();
    // When the world last spoke: from the start, so that an observer with no world does not
    // wait forever (before the Setup and the first tick, with five times the patience).
    let mut world_watch = WorldWatch::new(world_silence);
    let mut world_gone = None;
    let cannot_write_trace = |source| ObserverError::Write {
        path: outputs.trace.clone().unwrap_or_default(),
        source,
    };
    loop {
        link.wait(Duration::from_millis(200)).map_err(ObserverError::Wait)?;
        if observation.is_none()
            && let Some(setup) = receive_setup(&mut link, setup_subscriber)?
        {
            world_watch = WorldWatch::new(world_silence);
            link.set_roster(&setup.scenario);
            if let Some(path) = &outputs.trace {
                let file = File::create(path).map_err(cannot_write_trace)?;
                trace = Some(TraceWriter::new(file, setup.scenario.dt).map_err(cannot_write_trace)?);
            }
            observation = Some(Observation::new(setup, settings));
        }
        let mut world_spoke = false;
        link.receive(control, |envelope| {
            world_spoke |= envelope.header.sender == Peer::World;
            if let Message::Control(control) = &envelope.message
                && control.kind == ControlKind::Stop
                && stop.is_none()
            {
                stop = Some((envelope.header.tick, Instant::now()));
            }
        })?;
        link.receive(truth_subscriber, |envelope| {
            if let Message::Truth(truth) = envelope.message {
                world_spoke = true;
                // Timed as it is read, not as it is tallied (a tally can lag behind).
                pending_truths.push((envelope.header.tick, truth, Instant::now()));
            }
        })?;
        let ticking = observation.as_ref().is_some_and(Observation::ticking);
        if stop.is_none()
            && let Some(gone) = world_watch.silent_too_long(world_spoke, ticking)
        {
            let Some(observation) = &observation else {
                return Err(ObserverError::NoWorld(gone));
            };
            // What came is still reported; the exit says it is not the whole run.
            world_gone = Some(ObserverError::WorldGone {
                gone,
                ticks: observation.next_tick,
            });
            break;
        }
        let Some(observation) = observation.as_mut() else {
            if stop.is_some() {
                break;
            }
            continue;
        };
        for (tick, truth, came) in pending_truths.drain(..) {
            if let Some(bodies) = observation.take(tick, &truth, came)
                && let Some(trace) = trace.as_mut()
            {
                trace.write_tick(tick, bodies).map_err(cannot_write_trace)?;
            }
        }
        if let Some((last_tick, since)) = stop
            && observation.complete(last_tick, since.elapsed() >= STRAGGLER_PATIENCE)
        {
            break;
        }
    }
    let Some(observation) = observation else {
        return Err(ObserverError::StoppedBeforeSetup);
    };
    let (setup, paths, report) = observation.report(link.rejected());
    if let Some(trace) = trace {
        trace
            .finish()
            .map_err(cannot_write_trace)?
            .flush()
            .map_err(cannot_write_trace)?;
    }
    write_outputs(outputs, &setup, &paths, &report)?;
    match world_gone {
        Some(error) => Err(error),
        None => Ok(report),
    }
}

/// The Setup, if it has come.
fn receive_setup(link: &mut Link, subscriber: proto::SubscriberId) -> Result<Option<Setup>, ObserverError> {
    let mut setup = None;
    link.receive(subscriber, |envelope| {
        if let Message::Setup(received) = envelope.message {
            setup = Some(*received);
        }
    })?;
    Ok(setup)
}

/// Writes the report and the plot, where asked.
fn write_outputs(outputs: &OutputArgs, setup: &Setup, paths: &Paths, report: &Report) -> Result<(), ObserverError> {
    if let Some(path) = &outputs.report {
        std::fs::write(path, report.to_json()).map_err(|source| ObserverError::Write {
            path: path.clone(),
            source,
        })?;
    }
    if let Some(path) = &outputs.plot {
        observer::plot::register_font()?;
        let mut paths = paths.clone();
        for listed in &report.collision_events {
            let cause = listed.diagnosis.map_or("collision", |diagnosis| diagnosis.cause.name());
            paths.mark_collision(listed.event.robot, listed.event.tick, cause);
        }
        observer::plot::draw(&setup.scenario, &paths, path, &PlotOptions::default())?;
    }
    Ok(())
}

/// The median and 99th percentile (nearest rank) of `values`; `None` if there are none.
pub(crate) fn percentiles(mut values: Vec<f64>) -> Option<(f64, f64)> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let rank = |share: f64| values[((share * values.len() as f64).ceil() as usize).clamp(1, values.len()) - 1];
    Some((rank(0.5), rank(0.99)))
}

/// What the world counted, as its Truth says.
#[derive(Clone, Copy, Debug, Default)]
struct WorldCounts {
    rejected: u64,
    clamped: u64,
    ignored: u64,
    rejoined: u64,
    refused: u64,
    command_latency: proto::message::CommandLatency,
}

/// The tally of one run as its Truth comes, tick by tick: collisions and metrics
/// (`observer::metrics`), their causes (`observer::causes`), the paths for the plot, and
/// what the world counted. Pure: no IO, the time handed in.
pub(crate) struct Observation {
    setup: Setup,
    tally: Tally,
    classifier: Classifier,
    diagnoses: Vec<Diagnosis>,
    paths: Paths,
    /// The tick whose Truth is due next.
    next_tick: u64,
    /// Ticks whose Truth never came.
    missed_truths: u64,
    localization_errors: LocalizationErrors,
    /// When the first Truth came.
    started: Option<Instant>,
    /// When the last Truth came, and the time since the one before for each tick after the
    /// first (µs).
    last_truth: Option<Instant>,
    tick_intervals_us: Vec<f64>,
    /// The world's counts, as of its last Truth.
    counts: WorldCounts,
    // Scratch, kept so that a tick allocates nothing.
    bodies: Vec<Body>,
    movers: Vec<Body>,
    lost: Vec<bool>,
    reported: Vec<Reported>,
}

impl Observation {
    pub(crate) fn new(setup: Setup, settings: Settings) -> Self {
        Self {
            tally: Tally::with_settings(&setup.scenario, settings),
            classifier: Classifier::new(&setup.scenario),
            paths: Paths::new(&setup.scenario),
            setup,
            diagnoses: Vec::new(),
            next_tick: 0,
            missed_truths: 0,
            localization_errors: LocalizationErrors::default(),
            started: None,
            last_truth: None,
            tick_intervals_us: Vec::new(),
            counts: WorldCounts::default(),
            bodies: Vec::new(),
            movers: Vec::new(),
            lost: Vec::new(),
            reported: Vec::new(),
        }
    }

    /// Whether a Truth has come.
    fn ticking(&self) -> bool {
        self.started.is_some()
    }

    /// After the world's Stop at `last_tick`: whether the observation is over, because every
    /// Truth up to it came or `patience_over` (the ticks still missing are counted missed).
    fn complete(&mut self, last_tick: u64, patience_over: bool) -> bool {
        let complete = self.next_tick > last_tick;
        if !complete && patience_over {
            self.missed_truths += last_tick.saturating_add(1).saturating_sub(self.next_tick);
        }
        complete || patience_over
    }

    /// Tallies the Truth of `tick`, come at `now`: the robots' bodies of that tick, or `None`
    /// for a tick tallied already (ticks skipped are counted missed).
    pub(crate) fn take(&mut self, tick: u64, truth: &Truth, now: Instant) -> Option<&[Body]> {
        if tick < self.next_tick {
            return None;
        }
        if tick > self.next_tick {
            self.missed_truths += tick - self.next_tick;
            tracing::warn!("observer missed Truth of ticks {}..{tick}", self.next_tick);
        }
        self.started.get_or_insert(now);
        if let Some(last) = self.last_truth
            && tick == self.next_tick
        {
            self.tick_intervals_us
                .push(now.saturating_duration_since(last).as_secs_f64() * 1e6);
        }
        self.last_truth = Some(now);
        self.bodies.clear();
        self.bodies.extend(truth.robots.iter().map(|robot| Body {
            position: robot.position,
            velocity: robot.velocity,
        }));
        self.lost.clear();
        self.lost.extend(truth.robots.iter().map(|robot| robot.lost));
        self.movers.clear();
        self.movers.extend(truth.movers.iter().map(|mover| Body {
            position: mover.position,
            velocity: mover.velocity,
        }));
        for error in truth.robots.iter().filter_map(|robot| robot.localization_error) {
            self.localization_errors.add(error);
        }
        self.reported.clear();
        self.reported.extend(truth.robots.iter().map(|robot| Reported {
            commanded: robot.commanded,
            fallback: robot.fallback,
            nearest: robot.nearest.map(|share| (share.neighbor as usize, share.share)),
            localization_error: robot.localization_error,
            lost: robot.lost,
        }));
        self.classifier.record(&self.bodies, &self.reported, &self.movers);
        if let Err(error) = self.tally.observe(tick, &self.bodies, &self.lost, &self.movers) {
            tracing::warn!("observer: tick {tick}: {error}");
        }
        // The tick's new events, classified while their ticks are in the history.
        let events = self.tally.events();
        let classifier = &mut self.classifier;
        self.diagnoses.extend(
            events[self.diagnoses.len().min(events.len())..]
                .iter()
                .map(|event| classifier.classify(event)),
        );
        self.paths.record(tick, &self.bodies, &self.movers);
        self.counts = WorldCounts {
            rejected: truth.rejected_messages,
            clamped: truth.clamped_commands,
            ignored: truth.ignored_commands,
            rejoined: truth.rejoined,
            refused: truth.refused_claimants,
            command_latency: truth.command_latency,
        };
        self.next_tick = tick.saturating_add(1);
        Some(&self.bodies)
    }

    /// The run's report (with `rejected` messages of the observer's own), and what the plot
    /// needs.
    pub(crate) fn report(self, rejected: u64) -> (Setup, Paths, Report) {
        if self.missed_truths > 0 {
            tracing::warn!(
                "observer missed {} ticks of Truth: the counts cover the rest",
                self.missed_truths
            );
        }
        let counts = self.counts;
        let info = RunInfo {
            algorithm: self.setup.algorithm.name().to_string(),
            wall_time_s: self.started.map_or(0.0, |at| at.elapsed().as_secs_f64()),
            tick_interval_us: percentiles(self.tick_intervals_us),
            lost: self.tally.lost_count(),
            rejected_messages: counts.rejected + rejected,
            clamped_commands: counts.clamped,
            ignored_commands: counts.ignored,
            rejoined: counts.rejoined,
            refused_claimants: counts.refused,
            command_latency: observer::report::CommandLatency {
                ticks: counts.command_latency.ticks.to_vec(),
                none: counts.command_latency.none,
            },
            causes: self.classifier.counts(),
            diagnoses: self.diagnoses,
            missed_truths: self.missed_truths,
            sensing: self.setup.sensing.name().to_string(),
            localization_errors: self.localization_errors,
        };
        let report = Report::new(&self.tally, info);
        (self.setup, self.paths, report)
    }
}

#[cfg(test)]
mod tests {
    use glam::Vec2;
    use proto::message::{Algorithm, Clock, MediumMode, TrueRobot};
    use world::scenario::Scenario;

    use super::*;

    fn setup() -> Setup {
        let text = "name = \"pair\"\ndt = 0.5\nmax_steps = 10\n\
                    [[agents]]\nstart = [0.0, 0.0]\ngoal = [10.0, 0.0]\n\
                    [[agents]]\nstart = [0.0, 5.0]\ngoal = [10.0, 5.0]\n";
        Setup {
            scenario: Scenario::from_toml(text, "pair.toml").unwrap(),
            algorithm: Algorithm::Orca,
            flc1: String::new(),
            flc2: String::new(),
            clock: Clock::Lockstep,
            medium: MediumMode::Relay,
            sensing: world::sensing::Mode::Ideal,
        }
    }

    fn truth(x: f32, rejected: u64) -> Truth {
        let robot = |y: f32| TrueRobot {
            position: Vec2::new(x, y),
            velocity: Vec2::new(1.0, 0.0),
            lost: false,
            commanded: Vec2::new(1.0, 0.0),
            fallback: false,
            nearest: None,
            localization_error: None,
        };
        Truth {
            robots: vec![robot(0.0), robot(5.0)],
            movers: Vec::new(),
            rejected_messages: rejected,
            rejoined: 0,
            refused_claimants: 0,
            clamped_commands: 0,
            ignored_commands: 0,
            command_latency: Default::default(),
        }
    }

    #[test]
    fn ticks_are_tallied_once_in_order_and_gaps_are_counted_missed() {
        let mut observation = Observation::new(setup(), Settings::default());
        let now = Instant::now();
        let bodies = observation
            .take(0, &truth(0.0, 0), now)
            .expect("tick 0 is news")
            .to_vec();
        assert_eq!(bodies[1].position, Vec2::new(0.0, 5.0));
        assert!(observation.take(0, &truth(0.0, 0), now).is_none(), "tallied already");
        // Ticks 1 and 2 never came.
        assert!(observation.take(3, &truth(1.5, 7), now).is_some());
        assert_eq!((observation.next_tick, observation.missed_truths), (4, 2));
        let (_, _, report) = observation.report(1);
        let json: serde_json::Value = serde_json::from_str(&report.to_json()).unwrap();
        // The world's count as of its last Truth, plus the observer's own.
        assert_eq!(json["rejected_messages"], 8);
        assert_eq!(json["collisions"]["total"], 0);
    }

    #[test]
    fn tick_intervals_are_timed_between_consecutive_ticks_only() {
        let mut observation = Observation::new(setup(), Settings::default());
        let start = Instant::now();
        let ms = Duration::from_millis;
        observation.take(0, &truth(0.0, 0), start);
        observation.take(1, &truth(0.0, 0), start + ms(10));
        observation.take(2, &truth(0.0, 0), start + ms(30));
        // Tick 3 missed: the gap is no tick's time.
        observation.take(4, &truth(0.0, 0), start + ms(500));
        observation.take(5, &truth(0.0, 0), start + ms(510));
        let (_, _, report) = observation.report(0);
        assert_eq!(report.tick_p50_us, Some(10_000.0));
        assert_eq!(report.tick_p99_us, Some(20_000.0));
    }

    #[test]
    fn percentiles_take_the_nearest_rank() {
        assert_eq!(percentiles(Vec::new()), None);
        assert_eq!(percentiles(vec![5.0]), Some((5.0, 5.0)));
        let hundred: Vec<f64> = (1..=100).rev().map(f64::from).collect();
        assert_eq!(percentiles(hundred), Some((50.0, 99.0)));
    }
}
