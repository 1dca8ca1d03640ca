//! The report of a run: what the tally found plus what only the caller knows (algorithm,
//! wall time, lost robots, rejected messages), as JSON, a summary table and Markdown.

use std::fmt::Write as _;

use serde::Serialize;

use crate::causes::{CauseCounts, Diagnosis};
use crate::metrics::{CollisionEvent, Collisions, OverlapTicks, Separation, Tally, tick_time};

/// The report lists at most this many collision events; the rest are counted.
pub const MAX_REPORTED_EVENTS: usize = 100;

/// How late the Commands the world acted on came, once a robot and tick (as the world counts
/// them: a Command decided on the Sense of tick t and acted on at the end of tick T is T - t
/// ticks late).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct CommandLatency {
    /// `ticks[k]`: Commands k ticks late; the last entry, that many or more.
    pub ticks: Vec<u64>,
    /// Ticks of a robot awaited for which no new Command came.
    pub none: u64,
}

impl CommandLatency {
    /// In words: the buckets that are not empty.
    fn words(&self) -> String {
        let last = self.ticks.len().saturating_sub(1);
        let mut parts: Vec<String> = self
            .ticks
            .iter()
            .enumerate()
            .filter(|(_, count)| **count > 0)
            .map(|(late, count)| {
                let or_more = if late == last { "+" } else { "" };
                let ticks = if late == 1 { "tick" } else { "ticks" };
                format!("{late}{or_more} {ticks}: {count}")
            })
            .collect();
        if self.none > 0 {
            parts.push(format!("no new Command: {}", self.none));
        }
        if parts.is_empty() {
            "none".to_string()
        } else {
            parts.join(", ")
        }
    }
}

/// What the caller of the tally knows about the run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunInfo {
    /// `orca` or `orca-fl`.
    pub algorithm: String,
    /// Wall-clock time of the run (s).
    pub wall_time_s: f64,
    /// The time between consecutive ticks' Truth as it came (µs): median and 99th percentile
    /// (`None` before two ticks).
    pub tick_interval_us: Option<(f64, f64)>,
    /// Robots declared lost (for example [`Tally::lost_count`]).
    pub lost: usize,
    /// Messages refused: undecodable, from another run or protocol version.
    pub rejected_messages: u64,
    /// Commands past their robot's speed limit, cut to it by the world.
    pub clamped_commands: u64,
    /// Commands the world did not act on: for another tick than the current one, or not finite.
    pub ignored_commands: u64,
    /// Lost robots taken back by an agent process for them.
    pub rejoined: u64,
    /// Agent processes refused because another one drove their robot.
    pub refused_claimants: u64,
    /// How late the Commands the world acted on came.
    pub command_latency: CommandLatency,
    /// Collision events by cause ([`crate::causes::Classifier::counts`]).
    pub causes: CauseCounts,
    /// The cause of each of the tally's events, in its order (as many as were classified).
    pub diagnoses: Vec<Diagnosis>,
    /// Ticks whose Truth the observer never received (its counts cover the rest).
    pub missed_truths: u64,
    /// How the robots sensed: `noisy`, `ideal` or `lidar`.
    pub sensing: String,
    /// How far the robots' broadcast positions were from the truth, over every robot-tick the
    /// world saw one.
    pub localization_errors: LocalizationErrors,
}

/// How far robots believed themselves from where they were: a running sum.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LocalizationErrors {
    /// Robot-ticks with an error known.
    pub count: u64,
    /// The sum of their squares (m²).
    pub sum_squares: f64,
    /// The largest (m).
    pub max: f32,
}

impl LocalizationErrors {
    /// Adds one robot-tick's error (m); a non-finite one is left out.
    pub fn add(&mut self, error: f32) {
        if error.is_finite() {
            self.count += 1;
            self.sum_squares += f64::from(error) * f64::from(error);
            self.max = self.max.max(error);
        }
    }

    /// Their root mean square (m), if any.
    pub fn rms(&self) -> Option<f64> {
        (self.count > 0).then(|| (self.sum_squares / self.count as f64).sqrt())
    }
}

/// A collision event as the report lists it: what happened, and why.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ListedEvent {
    /// The event.
    #[serde(flatten)]
    pub event: CollisionEvent,
    /// Its cause, where it was classified.
    #[serde(flatten)]
    pub diagnosis: Option<Diagnosis>,
}

/// A deadlock as the report lists it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ListedDeadlock {
    /// The robot.
    pub robot: usize,
    /// The time of its first slow tick (s).
    pub from_s: f32,
    /// The time of its last (s): it lasted `to_s - from_s` and a step.
    pub to_s: f32,
}

/// One robot's outcome.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RobotOutcome {
    /// Its index in the scenario.
    pub id: usize,
    /// The first step at which it had arrived.
    pub arrival_step: Option<u64>,
    /// Arrived at the last step.
    pub at_goal: bool,
    /// Times it left its goal region after reaching it.
    pub goal_exits: u32,
    /// Left it often enough to count as oscillating.
    pub oscillating: bool,
    /// Distance travelled (m).
    pub path_length: f64,
    /// Ever flagged lost.
    pub lost: bool,
    /// Times it was stuck (see [`crate::metrics::Deadlock`]).
    pub deadlocks: u32,
}

/// The report of a run (the JSON of `--report`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    /// The scenario's name.
    pub scenario: String,
    /// The algorithm the robots ran.
    pub algorithm: String,
    /// Robots in the scenario.
    pub robots: usize,
    /// Steps taken (the last tick observed).
    pub steps: u64,
    /// Simulated time (s).
    pub sim_time_s: f32,
    /// Wall-clock time (s).
    pub wall_time_s: f64,
    /// The median time between the Truths of consecutive ticks, as the observer received them
    /// (µs): in lockstep, a tick's cost.
    pub tick_p50_us: Option<f64>,
    /// Their 99th percentile (µs).
    pub tick_p99_us: Option<f64>,
    /// Collision events.
    pub collisions: Collisions,
    /// Pairs overlapping at a tick, summed over the ticks.
    pub overlap_ticks: OverlapTicks,
    /// Robots that arrived at some step.
    pub arrived: usize,
    /// Robots arrived at the last step.
    pub at_goal: usize,
    /// Share of the robots arrived at the last step and never lost.
    pub success_rate: f64,
    /// The first step at which every live robot had arrived at once.
    pub all_arrived_step: Option<u64>,
    /// Its simulated time (s).
    pub all_arrived_time_s: Option<f32>,
    /// CrowdNav's time to goal: the mean over the robots that arrived of when each first did
    /// (s); `null` when none did.
    pub mean_time_to_goal_s: Option<f64>,
    /// Robots lost.
    pub lost: usize,
    /// Robots oscillating at their goals.
    pub oscillating: usize,
    /// Deadlocks: stretches of a robot slower than the scenario's stuck speed, away from its
    /// goal, for at least its `stuck_after` (see [`crate::metrics::Deadlock`]).
    pub deadlocks: usize,
    /// Their summed length (s), each from the tick its robot became slow to the last it was.
    pub deadlock_time_s: f64,
    /// The longest (s).
    pub longest_deadlock_s: Option<f64>,
    /// The first deadlocks (at most [`MAX_REPORTED_EVENTS`]): which robot, from when to when.
    pub deadlock_events: Vec<ListedDeadlock>,
    /// Robot-seconds closer than [`crate::metrics::COMFORT_DISTANCE`] to a mover (a person),
    /// surface to surface: CrowdNav's discomfort.
    pub discomfort_s: f64,
    /// The smallest robot-mover gap at a tick (m); `null` without movers.
    pub min_mover_separation: Option<f32>,
    /// Smallest surface distance of two robots (m), continuous within ticks; negative when
    /// they overlapped; `null` with fewer than two robots.
    pub min_separation: Option<f64>,
    /// Which robots, and when.
    pub closest_pair: Option<Separation>,
    /// Highest robot speed at a tick (m/s).
    pub max_speed_seen: f32,
    /// Highest |dv|/dt between ticks (m/s²).
    pub max_accel_seen: f32,
    /// Mean distance travelled per robot (m).
    pub mean_path_length: f64,
    /// Messages refused.
    pub rejected_messages: u64,
    /// Robot and mover states left out as not finite.
    pub invalid_states: u64,
    /// Commands past their robot's speed limit, cut to it by the world.
    pub clamped_commands: u64,
    /// Commands the world did not act on: for another tick than the current one, or not finite.
    pub ignored_commands: u64,
    /// Lost robots taken back by an agent process for them (a restarted agent, or one whose
    /// link came back).
    pub rejoined: u64,
    /// Agent processes refused because another one drove their robot.
    pub refused_claimants: u64,
    /// How late the Commands the world acted on came.
    pub command_latency: CommandLatency,
    /// Overlaps shallower than this were contact, not collision (m).
    pub contact_tolerance: f32,
    /// Collision events by cause (see [`crate::causes`]).
    pub collision_causes: CauseCounts,
    /// The first collision events, each with its cause.
    pub collision_events: Vec<ListedEvent>,
    /// Events beyond [`MAX_REPORTED_EVENTS`], not listed.
    pub collision_events_not_listed: usize,
    /// Ticks whose Truth the observer never received: the counts above leave them out, so a
    /// run with any is not a complete measurement.
    pub missed_truths: u64,
    /// How the robots sensed: `noisy` (a pose with the scenario's noise), `ideal`, or `lidar`
    /// (odometry and a scan, each robot localising itself).
    pub sensing: String,
    /// The root mean square of the robots' position errors (m): each broadcast position
    /// against the truth of its tick, over every robot-tick the world saw one (lockstep with
    /// the relay medium, where the world hears every State); `null` when none was seen.
    pub localization_rms: Option<f64>,
    /// The largest of those errors (m); `null` when none was seen.
    pub localization_max: Option<f32>,
    /// Each robot.
    pub per_robot: Vec<RobotOutcome>,
}

impl Report {
    /// The report of what `tally` saw, with what the caller knows.
    pub fn new(tally: &Tally, run: RunInfo) -> Report {
        let robots = tally.robot_count();
        let arrivals = tally.arrival_ticks();
        let per_robot: Vec<RobotOutcome> = (0..robots)
            .map(|id| RobotOutcome {
                id,
                arrival_step: arrivals[id],
                at_goal: tally.at_goal()[id],
                goal_exits: tally.goal_exits()[id],
                oscillating: tally.is_oscillating(id),
                path_length: tally.path_lengths()[id],
                lost: tally.ever_lost()[id],
                deadlocks: tally.deadlocks().iter().filter(|d| d.robot == id).count() as u32,
            })
            .collect();
        // Each slow tick a step of time.
        let lasted = |deadlock: &crate::metrics::Deadlock| {
            f64::from(tick_time(deadlock.to_tick - deadlock.from_tick + 1, tally.dt()))
        };
        let succeeded = per_robot.iter().filter(|r| r.at_goal && !r.lost).count();
        let share = |count: usize| {
            if robots == 0 { 0.0 } else { count as f64 / robots as f64 }
        };
        let events = tally.events();
        Report {
            scenario: tally.scenario_name().to_string(),
            algorithm: run.algorithm,
            robots,
            steps: tally.steps(),
            sim_time_s: tally.sim_time_s(),
            wall_time_s: run.wall_time_s,
            tick_p50_us: run.tick_interval_us.map(|(p50, _)| p50),
            tick_p99_us: run.tick_interval_us.map(|(_, p99)| p99),
            collisions: tally.collisions(),
            overlap_ticks: tally.overlap_ticks(),
            arrived: tally.arrived_count(),
            at_goal: tally.at_goal_count(),
            success_rate: share(succeeded),
            all_arrived_step: tally.all_arrived_tick(),
            all_arrived_time_s: tally.all_arrived_tick().map(|t| tick_time(t, tally.dt())),
            mean_time_to_goal_s: {
                let times: Vec<f64> = arrivals
                    .iter()
                    .flatten()
                    .map(|&tick| f64::from(tick_time(tick, tally.dt())))
                    .collect();
                (!times.is_empty()).then(|| times.iter().sum::<f64>() / times.len() as f64)
            },
            lost: run.lost,
            oscillating: tally.oscillating_count(),
            deadlocks: tally.deadlocks().len(),
            deadlock_time_s: tally.deadlocks().iter().map(lasted).sum(),
            longest_deadlock_s: tally.deadlocks().iter().map(lasted).reduce(f64::max),
            deadlock_events: tally
                .deadlocks()
                .iter()
                .take(MAX_REPORTED_EVENTS)
                .map(|deadlock| ListedDeadlock {
                    robot: deadlock.robot,
                    from_s: tick_time(deadlock.from_tick, tally.dt()),
                    to_s: tick_time(deadlock.to_tick, tally.dt()),
                })
                .collect(),
            discomfort_s: tally.discomfort_s(),
            min_mover_separation: tally.closest_mover(),
            min_separation: tally.min_separation().map(|s| s.gap),
            closest_pair: tally.min_separation(),
            max_speed_seen: tally.max_speed(),
            max_accel_seen: tally.max_accel(),
            mean_path_length: if robots == 0 {
                0.0
            } else {
                tally.path_lengths().iter().sum::<f64>() / robots as f64
            },
            rejected_messages: run.rejected_messages,
            invalid_states: tally.invalid_states(),
            clamped_commands: run.clamped_commands,
            ignored_commands: run.ignored_commands,
            rejoined: run.rejoined,
            refused_claimants: run.refused_claimants,
            command_latency: run.command_latency.clone(),
            contact_tolerance: tally.tolerance(),
            collision_causes: run.causes,
            collision_events: events
                .iter()
                .take(MAX_REPORTED_EVENTS)
                .enumerate()
                .map(|(index, &event)| ListedEvent {
                    event,
                    diagnosis: run.diagnoses.get(index).copied(),
                })
                .collect(),
            collision_events_not_listed: events.len().saturating_sub(MAX_REPORTED_EVENTS),
            missed_truths: run.missed_truths,
            sensing: run.sensing,
            localization_rms: run.localization_errors.rms(),
            localization_max: (run.localization_errors.count > 0).then_some(run.localization_errors.max),
            per_robot,
        }
    }

    /// The report as pretty JSON.
    pub fn to_json(&self) -> String {
        // A struct of numbers, strings and options: serialising it cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_else(|error| format!("{{\"error\": \"{error}\"}}"))
    }

    /// The summary table printed on stdout: one quantity a line, names aligned.
    pub fn summary_table(&self) -> String {
        let all_arrived = match (self.all_arrived_step, self.all_arrived_time_s) {
            (Some(step), Some(time)) => {
                format!("all at step {step} ({} s)", human(f64::from(time)))
            }
            _ => "not all".to_string(),
        };
        let separation = match self.closest_pair {
            Some(pair) => format!(
                "{} m (robots {} and {}, at {} s)",
                human(pair.gap),
                pair.robots.0,
                pair.robots.1,
                human(f64::from(pair.time_s))
            ),
            None => "-".to_string(),
        };
        let deadlocks = match self.longest_deadlock_s {
            Some(longest) => format!(
                "{} ({} s in all, the longest {} s)",
                self.deadlocks,
                human(self.deadlock_time_s),
                human(longest)
            ),
            None => "0".to_string(),
        };
        let movers = match self.min_mover_separation {
            Some(gap) => format!(
                "closest {} m; {} robot-s within {} m",
                human(f64::from(gap)),
                human(self.discomfort_s),
                crate::metrics::COMFORT_DISTANCE
            ),
            None => "-".to_string(),
        };
        let sensing = match (self.localization_rms, self.localization_max) {
            (Some(rms), Some(max)) => format!(
                "{}; position error {} m RMS, {} m at most",
                self.sensing,
                human(rms),
                human(f64::from(max))
            ),
            _ => self.sensing.clone(),
        };
        let rows: [(&str, String); 22] = [
            ("scenario", self.scenario.clone()),
            ("algorithm", self.algorithm.clone()),
            ("robots", self.robots.to_string()),
            (
                "steps",
                format!(
                    "{} ({} s simulated, {} s wall)",
                    self.steps,
                    human(f64::from(self.sim_time_s)),
                    human(self.wall_time_s)
                ),
            ),
            (
                "collisions",
                format!(
                    "{} ({} robot-robot, {} robot-obstacle)",
                    self.collisions.total, self.collisions.robot_robot, self.collisions.robot_obstacle
                ),
            ),
            ("collision causes", self.collision_causes.display()),
            (
                "overlap pair-ticks",
                format!(
                    "{} robot-robot, {} robot-obstacle",
                    self.overlap_ticks.robot_robot, self.overlap_ticks.robot_obstacle
                ),
            ),
            (
                "arrived",
                format!(
                    "{} of {}, {} at goal at the end; {all_arrived}",
                    self.arrived, self.robots, self.at_goal
                ),
            ),
            ("success rate", format!("{}%", human(100.0 * self.success_rate))),
            ("lost", self.lost.to_string()),
            ("oscillating", self.oscillating.to_string()),
            ("deadlocks", deadlocks),
            ("min separation", separation),
            ("movers", movers),
            ("sensing", sensing),
            (
                "max speed seen",
                format!("{} m/s", human(f64::from(self.max_speed_seen))),
            ),
            (
                "max accel seen",
                format!("{} m/s²", human(f64::from(self.max_accel_seen))),
            ),
            ("mean path length", format!("{} m", human(self.mean_path_length))),
            (
                "rejected messages",
                format!("{} (invalid states: {})", self.rejected_messages, self.invalid_states),
            ),
            (
                "commands refused",
                format!(
                    "{} cut to the speed limit, {} ignored (for another tick)",
                    self.clamped_commands, self.ignored_commands
                ),
            ),
            ("command latency", self.command_latency.words()),
            (
                "agents",
                format!(
                    "{} robots taken back by a new or returning agent, {} second agents for a robot refused",
                    self.rejoined, self.refused_claimants
                ),
            ),
        ];
        let width = rows.iter().map(|(name, _)| name.len()).max().unwrap_or(0);
        let mut text = String::new();
        for (name, value) in rows {
            let _ = writeln!(text, "{name:<width$}  {value}");
        }
        text
    }

    /// The header and separator lines of a Markdown table of reports.
    pub fn markdown_header() -> String {
        let header = MARKDOWN_COLUMNS.join(" | ");
        let rule = MARKDOWN_COLUMNS.iter().map(|_| "---").collect::<Vec<_>>().join(" | ");
        format!("| {header} |\n| {rule} |\n")
    }

    /// This report as one row of that table.
    pub fn markdown_row(&self) -> String {
        let or_dash = |value: Option<String>| value.unwrap_or_else(|| "-".to_string());
        let cells = [
            self.scenario.replace('|', "\\|"),
            self.algorithm.replace('|', "\\|"),
            self.robots.to_string(),
            or_dash(self.all_arrived_step.map(|s| s.to_string())),
            self.steps.to_string(),
            self.collisions.robot_robot.to_string(),
            self.collisions.robot_obstacle.to_string(),
            format!("{}/{}", self.arrived, self.robots),
            self.lost.to_string(),
            self.oscillating.to_string(),
            or_dash(self.min_separation.map(human)),
            human(f64::from(self.max_speed_seen)),
            human(f64::from(self.max_accel_seen)),
            human(self.wall_time_s),
        ];
        format!("| {} |\n", cells.join(" | "))
    }
}

/// The columns of [`Report::markdown_row`].
pub const MARKDOWN_COLUMNS: [&str; 14] = [
    "scenario",
    "algorithm",
    "robots",
    "all arrived (step)",
    "steps",
    "robot-robot collisions",
    "robot-obstacle collisions",
    "arrived",
    "lost",
    "oscillating",
    "min separation (m)",
    "max speed (m/s)",
    "max accel (m/s²)",
    "wall time (s)",
];

/// A Markdown table of several reports.
pub fn markdown_table(reports: &[Report]) -> String {
    let mut text = Report::markdown_header();
    for report in reports {
        text += &report.markdown_row();
    }
    text
}

/// A number for people to read: four significant digits, no exponent for everyday sizes.
/// (The trace and the JSON keep full precision.)
fn human(value: f64) -> String {
    if !value.is_finite() {
        return value.to_string();
    }
    if value == value.trunc() && value.abs() < 1e15 {
        return format!("{value}");
    }
    let magnitude = value.abs().log10().floor() as i32;
    if !(-4..15).contains(&magnitude) {
        return format!("{value:.3e}");
    }
    let decimals = (3 - magnitude).max(0) as usize;
    let text = format!("{value:.decimals$}");
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    }
}

#[cfg(test)]
mod tests {
    use super::human;

    #[test]
    fn human_numbers() {
        assert_eq!(human(42.0), "42");
        assert_eq!(human(0.30000001192092896), "0.3");
        assert_eq!(human(-0.012345), "-0.01235");
        assert_eq!(human(1234.5678), "1235");
        assert_eq!(human(3.0e-7), "3.000e-7");
        assert_eq!(human(f64::INFINITY), "inf");
    }
}
