//! The observer process: tallies the true states the world publishes (continuous collision
//! detection and the run's metrics, `observer::metrics`), and writes the report, the trace
//! and the plot at the end. A thin shell.

use std::fs::File;
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use observer::causes::{Classifier, Diagnosis, Reported};
use observer::metrics::Tally;
use observer::plot::{Paths, PlotOptions};
use observer::report::{Report, RunInfo};
use observer::trace::TraceWriter;
use proto::message::{Message, Peer, Setup};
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

    let mut setup: Option<Setup> = None;
    let mut tally: Option<Tally> = None;
    let mut classifier: Option<Classifier> = None;
    let mut diagnoses: Vec<Diagnosis> = Vec::new();
    let mut reported = Vec::new();
    let mut trace = None;
    let mut paths: Option<Paths> = None;
    let mut next_tick = 0u64;
    let mut missed_truths = 0u64;
    let mut world_rejected = 0u64;
    let mut world_commands = (0u64, 0u64);
    let mut world_claims = (0u64, 0u64);
    let mut started: Option<Instant> = None;
    let mut stop: Option<(u64, Instant)> = None;
    let mut bodies = Vec::new();
    let mut movers = Vec::new();
    let mut lost = Vec::new();
    let mut pending_truths = Vec::new();
    // When the world last spoke: from the start, so that an observer with no world does not
    // wait forever (before the Setup and the first tick, with five times the patience).
    let mut world_watch = WorldWatch::new(world_silence);
    let mut world_gone = None;
    loop {
        if let Err(error) = link.wait(Duration::from_millis(200)) {
            return Err(ObserverError::Wait(error));
        }
        if setup.is_none() {
            link.receive(setup_subscriber, |envelope| {
                if let Message::Setup(received) = envelope.message {
                    setup = Some(*received);
                }
            })?;
            if let Some(setup) = &setup {
                world_watch = WorldWatch::new(world_silence);
                link.set_roster(&setup.scenario);
                tally = Some(Tally::with_settings(&setup.scenario, settings));
                classifier = Some(Classifier::new(&setup.scenario));
                paths = Some(Paths::new(&setup.scenario));
                if let Some(path) = &outputs.trace {
                    let cannot_write = |source| ObserverError::Write {
                        path: path.clone(),
                        source,
                    };
                    let file = File::create(path).map_err(cannot_write)?;
                    trace = Some(TraceWriter::new(file, setup.scenario.dt).map_err(cannot_write)?);
                }
            }
        }
        let mut world_spoke = false;
        link.receive(control, |envelope| {
            world_spoke |= envelope.header.sender == Peer::World;
            if let Message::Control(control) = &envelope.message
                && control.kind.ends_run()
                && stop.is_none()
            {
                stop = Some((envelope.header.tick, Instant::now()));
            }
        })?;
        // Truth before Setup cannot be tallied yet: keep it.
        link.receive(truth_subscriber, |envelope| {
            if let Message::Truth(truth) = envelope.message {
                world_spoke = true;
                pending_truths.push((envelope.header.tick, truth));
            }
        })?;
        if stop.is_none()
            && let Some(gone) = world_watch.silent_too_long(world_spoke, started.is_some())
        {
            if setup.is_none() {
                return Err(ObserverError::NoWorld(gone));
            }
            // What came is still reported; the exit says it is not the whole run.
            world_gone = Some(ObserverError::WorldGone { gone, ticks: next_tick });
            break;
        }
        if let (Some(tally), Some(classifier)) = (tally.as_mut(), classifier.as_mut()) {
            for (tick, truth) in pending_truths.drain(..) {
                if tick < next_tick {
                    continue;
                }
                if tick > next_tick {
                    missed_truths += tick - next_tick;
                    tracing::warn!("observer missed Truth of ticks {next_tick}..{tick}");
                }
                started.get_or_insert_with(Instant::now);
                bodies.clear();
                lost.clear();
                bodies.extend(truth.robots.iter().map(|robot| Body {
                    position: robot.position,
                    velocity: robot.velocity,
                }));
                lost.extend(truth.robots.iter().map(|robot| robot.lost));
                movers.clear();
                movers.extend(truth.movers.iter().map(|mover| Body {
                    position: mover.position,
                    velocity: mover.velocity,
                }));
                reported.clear();
                reported.extend(truth.robots.iter().map(|robot| Reported {
                    commanded: robot.commanded,
                    fallback: robot.fallback,
                    nearest: robot.nearest.map(|share| (share.neighbor as usize, share.share)),
                    belief_error: robot.belief_error,
                    lost: robot.lost,
                }));
                classifier.record(&bodies, &reported, &movers);
                if let Err(error) = tally.observe(tick, &bodies, &lost, &movers) {
                    tracing::warn!("observer: tick {tick}: {error}");
                }
                // The tick's new events, classified while their ticks are in the history.
                let events = tally.events();
                diagnoses.extend(
                    events[diagnoses.len().min(events.len())..]
                        .iter()
                        .map(|event| classifier.classify(event)),
                );
                if let Some(trace) = trace.as_mut() {
                    trace.write_tick(tick, &bodies).map_err(|source| ObserverError::Write {
                        path: outputs.trace.clone().unwrap_or_default(),
                        source,
                    })?;
                }
                if let Some(paths) = paths.as_mut() {
                    paths.record(&bodies, &movers);
                }
                world_rejected = truth.rejected_messages;
                world_commands = (truth.clamped_commands, truth.ignored_commands);
                world_claims = (truth.rejoined, truth.refused_claimants);
                next_tick = tick.saturating_add(1);
            }
        }
        if let Some((last_tick, since)) = stop {
            let complete = next_tick > last_tick;
            if complete || since.elapsed() >= STRAGGLER_PATIENCE || setup.is_none() {
                if !complete {
                    missed_truths += last_tick.saturating_add(1).saturating_sub(next_tick);
                }
                break;
            }
        }
    }
    let (Some(setup), Some(tally)) = (setup, tally) else {
        return Err(ObserverError::StoppedBeforeSetup);
    };
    if missed_truths > 0 {
        tracing::warn!("observer missed {missed_truths} ticks of Truth: the counts cover the rest");
    }
    let info = RunInfo {
        algorithm: setup.algorithm.name().to_string(),
        wall_time_s: started.map_or(0.0, |at| at.elapsed().as_secs_f64()),
        lost: tally.lost_count(),
        rejected_messages: world_rejected + link.rejected(),
        clamped_commands: world_commands.0,
        ignored_commands: world_commands.1,
        rejoined: world_claims.0,
        refused_claimants: world_claims.1,
        causes: classifier.as_ref().map(Classifier::counts).unwrap_or_default(),
        diagnoses,
    };
    let report = Report::new(&tally, info);
    if let Some(trace) = trace {
        let cannot_write = |source| ObserverError::Write {
            path: outputs.trace.clone().unwrap_or_default(),
            source,
        };
        trace.finish().map_err(cannot_write)?.flush().map_err(cannot_write)?;
    }
    if let Some(path) = &outputs.report {
        std::fs::write(path, report.to_json()).map_err(|source| ObserverError::Write {
            path: path.clone(),
            source,
        })?;
    }
    if let (Some(path), Some(paths)) = (&outputs.plot, &paths) {
        observer::plot::register_font()?;
        observer::plot::draw(&setup.scenario, paths, path, &PlotOptions::default())?;
    }
    match world_gone {
        Some(error) => Err(error),
        None => Ok(report),
    }
}
