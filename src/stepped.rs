//! The whole swarm stepped in one thread: the roles' pure state machines (the world's
//! [`Referee`], each robot's [`Brain`], the observer's tally) handed each other's messages in
//! the order a lockstep relay run sends them, with no transport between them. It decides as
//! the process swarm does in lockstep (sensing noise, estimators and all; a test compares the
//! reports), at the cost of the arithmetic alone, and it lets a caller reach into the robots:
//! `swarm tune --method fql` hands each one a learner and takes it back after the run.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Instant;

use agent::learning::{Learner, Reward};
use observer::report::Report;
use proto::medium::Simulated;
use proto::message::{Broadcast, Clock, MediumMode, Message};

use crate::brain::{Brain, CannotLearn, SetupError};
use crate::options::{ArgsError, OutputArgs, RunArgs};
use crate::referee::Referee;
use crate::roles::observer::Observation;
use crate::roles::world::WorldError;

/// Why a stepped run cannot run.
#[derive(Debug, thiserror::Error)]
pub enum SteppedError {
    /// The run's arguments are wrong.
    #[error(transparent)]
    Args(#[from] ArgsError),
    /// The run's Setup cannot be made (its controllers do not load).
    #[error(transparent)]
    World(#[from] WorldError),
    /// A robot cannot take part.
    #[error(transparent)]
    Robot(#[from] SetupError),
    /// Only lockstep relay runs are stepped (realtime needs a clock; direct, a medium per
    /// pair of robots).
    #[error("a stepped run is lockstep with the relay medium")]
    NotLockstepRelay,
    /// Learners were given for a run without fuzzy controllers, or not one per robot.
    #[error("{0}")]
    Learners(String),
}

impl From<CannotLearn> for SteppedError {
    fn from(error: CannotLearn) -> Self {
        SteppedError::Learners(error.to_string())
    }
}

/// What a stepped run came to.
#[derive(Debug)]
pub struct Stepped {
    /// The observer's report.
    pub report: Report,
    /// The learners handed in, by robot, done learning.
    pub learners: Vec<Learner>,
}

/// Runs the swarm `args` describe, every robot learning with its learner of `learners` (one
/// per robot, or none at all), rewarded as `reward` says.
pub fn run(args: &RunArgs, learners: Vec<Learner>, reward: Reward) -> Result<Stepped, SteppedError> {
    let setup = crate::roles::world::setup(args)?;
    if setup.clock != Clock::Lockstep || setup.medium != MediumMode::Relay {
        return Err(SteppedError::NotLockstepRelay);
    }
    let scenario = setup.scenario.clone();
    let robots = scenario.robots.len();
    if !learners.is_empty() && learners.len() != robots {
        return Err(SteppedError::Learners(format!(
            "{} learners for {robots} robots",
            learners.len()
        )));
    }
    let mut brains = Vec::with_capacity(robots);
    for id in 0..robots as u32 {
        let radio = Simulated {
            medium: scenario.medium,
            seed: scenario.seed,
        };
        brains.push(Brain::new(id, setup.clone(), Box::new(radio))?);
    }
    let learning = !learners.is_empty();
    for (brain, learner) in brains.iter_mut().zip(learners) {
        brain.learn(learner, reward)?;
    }
    let mut observation = Observation::new(setup, OutputArgs::default().settings()?);
    let mut referee = Referee::new(&scenario, args.sensing.mode());
    referee.start(&(0..robots as u32).collect::<BTreeSet<_>>());
    let now = Instant::now();
    observation.take(0, &referee.truth(0), now);
    let mut tick = 0;
    let mut commands = BTreeMap::new();
    while referee.ending(tick).is_none() {
        tick += 1;
        let mut broadcasts = Vec::with_capacity(robots);
        let mut states = BTreeMap::new();
        for (id, message) in referee.senses() {
            let (Message::Sense(sensed), Some(brain)) = (message, brains.get_mut(id as usize)) else {
                continue;
            };
            if brain.wants_sense(tick) {
                let state = brain.sense(tick, sensed, now);
                states.insert(state.robot, state);
                broadcasts.push(Broadcast { sent: tick, state });
            }
        }
        referee.note_localization_errors(&states);
        // The world relays the States in robot order, as its map of them gives.
        broadcasts.sort_by_key(|broadcast| broadcast.state.robot);
        commands.clear();
        for brain in &mut brains {
            brain.hear_broadcasts(tick, &broadcasts);
            if let Some(command) = brain.decide(now) {
                commands.insert(command.robot, (tick, command));
            }
        }
        referee.act_on(
            tick,
            &commands,
            world::simulation::lost_after_missed(None),
            "it missed its commands",
        );
        referee.integrate();
        observation.take(tick, &referee.truth(0), now);
    }
    let (_, _, report) = observation.report(0);
    let learners = if learning {
        brains.into_iter().filter_map(Brain::into_learner).collect()
    } else {
        Vec::new()
    };
    Ok(Stepped { report, learners })
}
