//! The world's rulings over its simulation, pure (the time and the transport's departures are
//! handed in): whose messages are acted on (one agent process per robot, see
//! `world::presence`), which of a tick's messages are news, when a tick has heard every robot,
//! who is lost, when the run ends, and what the tick's Senses and Truth say. The world process
//! (`roles::world`) reads the link, hands in what it read, and sends what it is given back.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Instant;

use proto::message::{Command, CommandLatency, LostSet, Message, Sense, State, TrueMover, TrueRobot, Truth};
use world::presence::{Presence, Verdict};
use world::scenario::Scenario;
use world::sensing::Mode;
use world::simulation::{Event, Simulation};

/// Why a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ending {
    /// Every live robot was at its goal (and at least one robot was live).
    AllArrived,
    /// `max_steps` was reached.
    MaxSteps,
    /// Every robot was declared lost.
    AllLost,
}

impl Ending {
    /// The reason the Stop gives.
    pub fn reason(self) -> &'static str {
        match self {
            Ending::AllArrived => "every robot arrived",
            Ending::MaxSteps => "max_steps reached",
            Ending::AllLost => "every robot was lost",
        }
    }
}

/// What came up from the robots, as read off the link and not yet judged: each with the
/// incarnation of the process that sent it and, but for Readys, the tick it is of.
#[derive(Debug, Default)]
pub struct Heard {
    /// Readys: (incarnation, robot).
    pub readys: Vec<(u32, u32)>,
    /// States: (incarnation, tick, state).
    pub states: Vec<(u32, u64, State)>,
    /// Commands: (incarnation, tick, command).
    pub commands: Vec<(u32, u64, Command)>,
}

/// What came up from the robots during one tick and is acted on, by robot.
#[derive(Debug, Default)]
pub struct Uplink {
    /// The robots' States of the tick.
    pub states: BTreeMap<u32, State>,
    /// The robots' Commands of the tick, each with the tick it was decided for.
    pub commands: BTreeMap<u32, (u64, Command)>,
    /// The robots whose agent said it is Ready.
    pub ready: BTreeSet<u32>,
}

/// Which of the uplink's kinds a tick waits for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wanted {
    /// Every expected robot's State.
    States,
    /// Every expected robot's Command.
    Commands,
}

impl Uplink {
    /// Whether `robot`'s message of the `wanted` kind came.
    pub fn has(&self, wanted: Wanted, robot: u32) -> bool {
        match wanted {
            Wanted::States => self.states.contains_key(&robot),
            Wanted::Commands => self.commands.contains_key(&robot),
        }
    }
}

/// An agent process to tell that it is refused: another one drives its robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Refusal {
    /// The robot it claims.
    pub robot: u32,
    /// Its incarnation.
    pub incarnation: u32,
}

/// The world's state: the simulation and who drives each of its robots.
pub struct Referee {
    simulation: Simulation,
    presence: Presence,
    /// How late the Commands acted on came.
    command_latency: CommandLatency,
}

impl Referee {
    /// A run of `scenario`, sensed as `mode` says, no robot driven yet.
    pub fn new(scenario: &Scenario, mode: Mode) -> Self {
        Self {
            simulation: Simulation::new(scenario, mode),
            presence: Presence::new(scenario.robots.len()),
            command_latency: CommandLatency::default(),
        }
    }

    /// The simulation.
    pub fn simulation(&self) -> &Simulation {
        &self.simulation
    }

    /// The run is over: every message from now on is ignored, and claims nothing.
    pub fn close(&mut self) {
        self.presence.close();
    }

    /// Whether the run ends before tick `tick + 1`, and why.
    pub fn ending(&self, tick: u64) -> Option<Ending> {
        if self.simulation.live().next().is_none() {
            Some(Ending::AllLost)
        } else if self.simulation.all_arrived() {
            Some(Ending::AllArrived)
        } else if tick >= self.simulation.scenario().max_steps {
            Some(Ending::MaxSteps)
        } else {
            None
        }
    }

    /// Declares lost the robots not in `joined` (they did not join in time); whether any
    /// robot is left.
    pub fn start(&mut self, joined: &BTreeSet<u32>) -> bool {
        for id in 0..self.simulation.robots().len() {
            if !joined.contains(&(id as u32)) {
                tracing::warn!("robot {id} did not join in time: lost");
                self.simulation.declare_lost(id);
            }
        }
        self.simulation.live().next().is_some()
    }

    /// Judges what was heard during `tick` into `uplink`, and returns the processes to tell
    /// they are refused. Only what is news claims a robot: a Ready (before the start, and again
    /// from an agent that hears no Sense), or a message of the tick under way (`exact`,
    /// lockstep: of `tick` itself; else, realtime, where late is still news: of any tick up to
    /// it). A robot's stale messages do not take it back; a Command for another tick is
    /// ignored and counted. `departures` gives the robots the transport reports gone, asked
    /// only when a new process speaks for a live robot: restarted at once after a crash, its
    /// predecessor may be gone already though not yet seen to be.
    pub fn judge(
        &mut self,
        (tick, exact): (u64, bool),
        heard: Heard,
        now: Instant,
        departures: &mut dyn FnMut() -> Vec<u32>,
        uplink: &mut Uplink,
    ) -> Vec<Refusal> {
        // Ticks begin at 1: nothing is of tick 0.
        let wanted = |of: u64| of != 0 && if exact { of == tick } else { of <= tick };
        let mut refusals = Vec::new();
        for (incarnation, robot) in heard.readys {
            if self.admit(robot, incarnation, now, departures, &mut refusals) {
                uplink.ready.insert(robot);
            }
        }
        for (incarnation, of, state) in heard.states {
            if wanted(of) && self.admit(state.robot, incarnation, now, departures, &mut refusals) {
                uplink.states.insert(state.robot, state);
            }
        }
        let mut ignored = 0;
        for (incarnation, of, command) in heard.commands {
            if !wanted(of) {
                ignored += 1;
                tracing::debug!(
                    "ignored a Command of robot {} for tick {of} at tick {tick}",
                    command.robot
                );
                continue;
            }
            if self.admit(command.robot, incarnation, now, departures, &mut refusals) {
                uplink.commands.insert(command.robot, (of, command));
            }
        }
        if ignored > 0 && self.simulation.ignored_orders() == 0 {
            tracing::warn!("ignored a Command for another tick than {tick} (counted in the report)");
        }
        self.simulation.count_ignored(ignored);
        refusals
    }

    /// Whether a message of `robot` from the agent process `incarnation` is acted on: a lost
    /// robot is taken back by whoever comes for it, and a second process claiming a driven
    /// robot is refused (and told, now and then, in `refusals`).
    fn admit(
        &mut self,
        robot: u32,
        incarnation: u32,
        now: Instant,
        departures: &mut dyn FnMut() -> Vec<u32>,
        refusals: &mut Vec<Refusal>,
    ) -> bool {
        let id = robot as usize;
        let Some(lost) = self.simulation.robots().get(id).map(|robot| robot.lost) else {
            return false;
        };
        if self.presence.should_look(id, incarnation, lost) {
            self.reported_gone(departures(), now);
        }
        let tell = match self.presence.admit(id, incarnation, lost, now) {
            Verdict::Act => return true,
            Verdict::Reclaimed => {
                self.simulation.reclaim(id);
                tracing::warn!(
                    "robot {id} is taken back by an agent (process {incarnation:08x}): it goes on from where it stopped"
                );
                return true;
            }
            Verdict::Refused { tell } => {
                let driver = self.presence.driver(id).unwrap_or_default();
                tracing::warn!(
                    "refused a second agent process for robot {id} ({incarnation:08x}): process {driver:08x} drives it"
                );
                tell
            }
            Verdict::Ignored { tell } => tell,
        };
        if tell {
            refusals.push(Refusal { robot, incarnation });
        }
        false
    }

    /// Notes the robots the transport reports gone at `now`.
    pub fn reported_gone(&mut self, robots: Vec<u32>, now: Instant) {
        for robot in robots {
            self.presence.reported_gone(robot as usize, now);
        }
    }

    /// Whether every expected robot's message of the `wanted` kind is in `uplink`. A robot
    /// reported gone that spoke was not gone (a transport's report can flap).
    pub fn heard_all(&mut self, uplink: &Uplink, wanted: Wanted) -> bool {
        self.presence.spoke_where(|id| uplink.has(wanted, id as u32));
        self.simulation.expected().all(|id| uplink.has(wanted, id as u32))
    }

    /// Declares lost the robots reported gone a while ago that have not spoken since
    /// (`spoke`): silence confirms the report.
    pub fn confirm_departures(&mut self, now: Instant, spoke: impl Fn(u32) -> bool) {
        self.presence.spoke_where(|id| spoke(id as u32));
        for id in self.presence.confirmed_gone(now, |id| spoke(id as u32)) {
            if self.simulation.declare_lost(id) {
                tracing::warn!("robot {id} is lost: its process is gone; it stops and stays as an obstacle");
            }
        }
    }

    /// Every live robot's Sense of the coming tick, by robot.
    pub fn senses(&mut self) -> Vec<(u32, Message)> {
        let mut lost = LostSet::new(self.simulation.robots().len());
        for id in self.simulation.lost() {
            lost.insert(id as u32);
        }
        self.simulation
            .sense()
            .into_iter()
            .map(|sensed| (sensed.robot, Message::Sense(Sense::of(sensed, lost.clone()))))
            .collect()
    }

    /// Notes how far each robot's broadcast position was from its true one (lockstep only: in
    /// realtime a State may be of an older tick, and the error would count its age).
    pub fn note_localization_errors(&mut self, states: &BTreeMap<u32, State>) {
        self.simulation
            .note_localization_errors(states.values().map(|state| (state.robot, state.position)));
    }

    /// Makes each expected robot's Command the one it acts on at the end of `tick` (and
    /// counts how late it came); a robot that missed `lost_after` in a row is lost because
    /// `why`.
    pub fn act_on(&mut self, tick: u64, commands: &BTreeMap<u32, (u64, Command)>, lost_after: u32, why: &str) {
        for id in self.simulation.expected() {
            match commands.get(&(id as u32)) {
                Some(&(of, _)) => self.command_latency.count(of, tick),
                None => self.command_latency.none += 1,
            }
        }
        let mut lost = Vec::new();
        let mut clamped = self.simulation.clamped_orders();
        let order_of = |id: usize| commands.get(&(id as u32)).map(|(_, command)| command.order());
        self.simulation.apply(order_of, lost_after, |event| match event {
            Event::Clamped { robot, speed, limit } => {
                if clamped == 0 {
                    tracing::warn!(
                        "robot {robot} was commanded {speed:.2} m/s, past its limit of {limit} m/s: cut to it (counted in the report)"
                    );
                }
                clamped += 1;
            }
            Event::Refused { robot } => tracing::debug!("robot {robot} was commanded a velocity that is not finite"),
            Event::Missed { robot, in_a_row } => tracing::debug!("robot {robot} missed a tick ({in_a_row} in a row)"),
            Event::Lost { robot } => lost.push(robot),
        });
        for robot in lost {
            tracing::warn!("robot {robot} is lost: {why}; it stops and stays as an obstacle");
        }
    }

    /// The step: every body moves on by the orders it acts on.
    pub fn integrate(&mut self) {
        self.simulation.integrate();
    }

    /// The true state now, for the observer; `rejected` is how many messages the link has
    /// rejected so far.
    pub fn truth(&self, rejected: u64) -> Truth {
        Truth {
            robots: self.simulation.robots().iter().map(TrueRobot::of).collect(),
            movers: self
                .simulation
                .movers()
                .iter()
                .map(|body| TrueMover {
                    position: body.position,
                    velocity: body.velocity,
                })
                .collect(),
            rejected_messages: rejected,
            rejoined: self.presence.rejoined(),
            refused_claimants: self.presence.refused(),
            clamped_commands: self.simulation.clamped_orders(),
            ignored_commands: self.simulation.ignored_orders(),
            command_latency: self.command_latency,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec2;

    fn referee() -> Referee {
        let scenario = Scenario::load("circle").unwrap();
        Referee::new(&scenario, Mode::Ideal)
    }

    fn command(robot: u32) -> Command {
        Command::velocity(robot, Vec2::X)
    }

    fn nobody_gone() -> Vec<u32> {
        Vec::new()
    }

    #[test]
    fn readys_join_and_the_silent_start_lost() {
        let mut referee = referee();
        let robots = referee.simulation().robots().len() as u32;
        let heard = Heard {
            readys: (1..robots).map(|robot| (7, robot)).collect(),
            ..Heard::default()
        };
        let mut uplink = Uplink::default();
        let refusals = referee.judge((0, true), heard, Instant::now(), &mut nobody_gone, &mut uplink);
        assert!(refusals.is_empty());
        assert_eq!(uplink.ready.len(), robots as usize - 1);
        assert!(referee.start(&uplink.ready));
        assert_eq!(referee.simulation().lost().collect::<Vec<_>>(), [0]);
        assert_eq!(referee.ending(0), None);
    }

    #[test]
    fn a_command_of_another_tick_is_ignored_and_one_of_tick_0_too() {
        let mut referee = referee();
        let now = Instant::now();
        let heard = Heard {
            commands: vec![(1, 3, command(0)), (1, 0, command(0)), (2, 4, command(1))],
            ..Heard::default()
        };
        let mut uplink = Uplink::default();
        referee.judge((4, true), heard, now, &mut nobody_gone, &mut uplink);
        assert_eq!(uplink.commands.keys().copied().collect::<Vec<_>>(), [1]);
        assert_eq!(referee.simulation().ignored_orders(), 2);
        // Realtime: an older tick's command is still news.
        let heard = Heard {
            commands: vec![(1, 3, command(0))],
            ..Heard::default()
        };
        referee.judge((4, false), heard, now, &mut nobody_gone, &mut uplink);
        assert!(uplink.commands.contains_key(&0));
    }

    #[test]
    fn each_awaited_robot_and_tick_counts_how_late_its_command_came() {
        let mut referee = referee();
        let robots = referee.simulation().robots().len() as u64;
        let mut uplink = Uplink::default();
        let heard = Heard {
            readys: (0..robots as u32).map(|robot| (1, robot)).collect(),
            ..Heard::default()
        };
        referee.judge((0, true), heard, Instant::now(), &mut nobody_gone, &mut uplink);
        assert!(referee.start(&uplink.ready));
        // Tick 20: robot 0 on time, robot 1 three ticks late, robot 2 seventeen, the rest
        // silent; tick 21: robot 0 alone, on time.
        let tick_20 = BTreeMap::from([(0, (20, command(0))), (1, (17, command(1))), (2, (3, command(2)))]);
        referee.act_on(20, &tick_20, 5, "test");
        referee.act_on(21, &BTreeMap::from([(0, (21, command(0)))]), 5, "test");
        let latency = referee.truth(0).command_latency;
        assert_eq!(latency.ticks[0], 2);
        assert_eq!(latency.ticks[3], 1);
        assert_eq!(latency.ticks[7], 1, "7 ticks late or more share the last bucket");
        assert_eq!(latency.none, (robots - 3) + (robots - 1));
        assert_eq!(latency.total(), 2 * robots);
    }

    #[test]
    fn a_second_process_is_refused_after_the_departures_are_looked_at() {
        let mut referee = referee();
        let now = Instant::now();
        let mut uplink = Uplink::default();
        let ready = |incarnation| Heard {
            readys: vec![(incarnation, 2)],
            ..Heard::default()
        };
        referee.judge((0, true), ready(1), now, &mut nobody_gone, &mut uplink);
        let mut looked = 0;
        let mut looking = || {
            looked += 1;
            Vec::new()
        };
        let refusals = referee.judge((0, true), ready(9), now, &mut looking, &mut Uplink::default());
        assert_eq!(looked, 1, "a new process for a driven robot makes the referee look");
        assert_eq!(
            refusals,
            [Refusal {
                robot: 2,
                incarnation: 9
            }]
        );
        // Another new process, when the transport reports the driver gone: it takes the robot.
        let mut gone = || vec![2];
        let mut uplink = Uplink::default();
        assert!(
            referee
                .judge((0, true), ready(11), now, &mut gone, &mut uplink)
                .is_empty()
        );
        assert!(uplink.ready.contains(&2));
        assert_eq!(referee.truth(0).rejoined, 1);
    }

    #[test]
    fn a_robot_reported_gone_and_silent_is_lost_but_one_that_speaks_is_not() {
        let mut referee = referee();
        let now = Instant::now();
        let mut uplink = Uplink::default();
        let heard = Heard {
            readys: vec![(1, 0), (2, 1)],
            ..Heard::default()
        };
        referee.judge((0, true), heard, now, &mut nobody_gone, &mut uplink);
        referee.reported_gone(vec![0, 1], now);
        let later = now + world::presence::DEPARTURE_GRACE * 2;
        referee.confirm_departures(later, |robot| robot == 1);
        assert!(referee.simulation().robots()[0].lost);
        assert!(!referee.simulation().robots()[1].lost);
    }
}
