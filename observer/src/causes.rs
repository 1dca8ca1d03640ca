//! Why each collision happened: every collision event is put in one class by what preceded
//! it in the pair's last ticks, from the true states and what each robot reported of its
//! decisions (passed on by the world in Truth). Pure: plain data in, classes out.
//!
//! The classes, in the order they are tried (the first that fits is the event's):
//!
//! 1. `lost`: one of the two had been declared lost (a stopped disc that avoids no one);
//! 2. `unavoidable`: when the other robot came within the robot's neighbour range (a mover:
//!    within its sensing range), the gap between them was shorter than the distance they
//!    close in on each other while braking (a mover does not brake: it closes in for as long
//!    as the robot brakes);
//! 3. `mover`: the robot met a moving obstacle that it could have braked for;
//! 4. `infeasible`: ORCA's half-planes had no common point for one of them (3-D fallback);
//! 5. `unreached`: one of them did not reach its commanded velocity (acceleration limit);
//! 6. `sensing`: the positions they broadcast were off the true ones by more than the margin
//!    their avoidance allowed for;
//! 7. `shares`: each other's nearest, their shares of the avoidance added up to less than one;
//! 8. `unexplained`: none of these.

use std::collections::VecDeque;

use glam::Vec2;
use serde::Serialize;
use world::physics::Body;
use world::scenario::Scenario;

use crate::collide::Other;
use crate::metrics::CollisionEvent;

/// The ticks before an event (the event's own included) that are looked at.
pub const WINDOW_TICKS: usize = 5;

/// How far back a pair's entry into range is looked for (ticks).
const HISTORY_TICKS: usize = 400;

/// Why a collision happened (see the module's documentation for the order).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Cause {
    /// One of the two had been declared lost.
    Lost,
    /// Came into range closer than braking could stop them.
    Unavoidable,
    /// A moving obstacle, in range early enough to brake for.
    Mover,
    /// The linear program was infeasible for one of them (3-D fallback).
    Infeasible,
    /// One of them did not reach its commanded velocity.
    Unreached,
    /// Their broadcast positions were off by more than the margin.
    Sensing,
    /// Their shares of the avoidance added up to less than one.
    Shares,
    /// None of the above.
    Unexplained,
}

impl Cause {
    /// Every class, in the order they are tried.
    pub const ALL: [Cause; 8] = [
        Cause::Lost,
        Cause::Unavoidable,
        Cause::Mover,
        Cause::Infeasible,
        Cause::Unreached,
        Cause::Sensing,
        Cause::Shares,
        Cause::Unexplained,
    ];

    /// Its name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Cause::Lost => "lost",
            Cause::Mover => "mover",
            Cause::Unavoidable => "unavoidable",
            Cause::Infeasible => "infeasible",
            Cause::Unreached => "unreached",
            Cause::Sensing => "sensing",
            Cause::Shares => "shares",
            Cause::Unexplained => "unexplained",
        }
    }
}

/// Collision events by class.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct CauseCounts {
    /// [`Cause::Lost`].
    pub lost: u64,
    /// [`Cause::Unavoidable`].
    pub unavoidable: u64,
    /// [`Cause::Mover`].
    pub mover: u64,
    /// [`Cause::Infeasible`].
    pub infeasible: u64,
    /// [`Cause::Unreached`].
    pub unreached: u64,
    /// [`Cause::Sensing`].
    pub sensing: u64,
    /// [`Cause::Shares`].
    pub shares: u64,
    /// [`Cause::Unexplained`].
    pub unexplained: u64,
}

impl CauseCounts {
    fn slot(&mut self, cause: Cause) -> &mut u64 {
        match cause {
            Cause::Lost => &mut self.lost,
            Cause::Mover => &mut self.mover,
            Cause::Unavoidable => &mut self.unavoidable,
            Cause::Infeasible => &mut self.infeasible,
            Cause::Unreached => &mut self.unreached,
            Cause::Sensing => &mut self.sensing,
            Cause::Shares => &mut self.shares,
            Cause::Unexplained => &mut self.unexplained,
        }
    }

    /// Both counts added, class by class.
    pub fn add(&mut self, other: &CauseCounts) {
        for cause in Cause::ALL {
            *self.slot(cause) += other.get(cause);
        }
    }

    /// The count of one class.
    pub fn get(&self, cause: Cause) -> u64 {
        let mut copy = *self;
        *copy.slot(cause)
    }

    /// `infeasible 3, sensing 1`: the classes that occurred, in order; `-` for none.
    pub fn display(&self) -> String {
        let parts: Vec<String> = Cause::ALL
            .iter()
            .filter(|&&cause| self.get(cause) > 0)
            .map(|&cause| format!("{} {}", cause.name(), self.get(cause)))
            .collect();
        if parts.is_empty() {
            "-".to_string()
        } else {
            parts.join(", ")
        }
    }
}

/// What a robot reported of the decision behind one step, as the world passed it on.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reported {
    /// The velocity it commanded (m/s).
    pub commanded: Vec2,
    /// Whether ORCA's 3-D fallback chose it.
    pub fallback: bool,
    /// Its nearest robot neighbour and its share toward it.
    pub nearest: Option<(usize, f32)>,
    /// How far its broadcast position was from the truth (m), if the world saw it.
    pub localization_error: Option<f32>,
    /// Declared lost.
    pub lost: bool,
}

/// One classified event.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Diagnosis {
    /// Its class.
    pub cause: Cause,
    /// For `unavoidable`: the gap between the two discs when the other came into range (m).
    pub entry_gap: Option<f32>,
    /// For `unavoidable`: the distance both needed to brake then, closing as they were (m).
    pub braking_distance: Option<f32>,
}

#[derive(Clone, Debug)]
struct Record {
    bodies: Vec<Body>,
    reported: Vec<Reported>,
    movers: Vec<Body>,
}

/// Classifies collision events; feed it every tick's truth with [`Classifier::record`], then
/// the tick's new events to [`Classifier::classify`].
#[derive(Clone, Debug)]
pub struct Classifier {
    radius: Vec<f32>,
    params: Vec<world::scenario::RobotParams>,
    range: Vec<f32>,
    mover_radius: Vec<f32>,
    /// How far a robot senses movers (m).
    mover_range: f32,
    /// The position error a robot's avoidance allowed for (m): `margin_sigmas` times the
    /// sensing noise's deviation. The robot's own margin is at its filter's deviation, which is
    /// smaller: this errs toward not blaming sensing.
    margin: Vec<f32>,
    /// A commanded velocity missed by more than this counts as not reached (m/s).
    unreached: Vec<f32>,
    history: VecDeque<Record>,
    counts: CauseCounts,
}

impl Classifier {
    /// A classifier for `scenario` as run (its `[avoidance]` resolved by the preset).
    pub fn new(scenario: &Scenario) -> Classifier {
        let robots = &scenario.robots;
        let avoidance = &scenario.avoidance;
        let sigma = scenario.sensing.position_sigma;
        Classifier {
            radius: robots.iter().map(|robot| robot.params.radius).collect(),
            params: robots.iter().map(|robot| robot.params).collect(),
            range: scenario
                .all_neighbor_limits()
                .into_iter()
                .map(|(range, _)| range)
                .collect(),
            mover_radius: scenario
                .movers
                .iter()
                .map(|mover| mover.shape.bounding_radius())
                .collect(),
            mover_range: scenario.sensing.range,
            margin: robots
                .iter()
                .map(|_| {
                    if avoidance.uncertainty {
                        avoidance.margin_sigmas * sigma
                    } else {
                        0.0
                    }
                })
                .collect(),
            // A tenth of a step's change: what belief noise makes of a reachable command.
            unreached: robots
                .iter()
                .map(|robot| (0.1 * robot.params.max_accel * scenario.dt).max(1e-3))
                .collect(),
            history: VecDeque::with_capacity(HISTORY_TICKS),
            counts: CauseCounts::default(),
        }
    }

    /// Records one tick: the true states of the robots and movers, and what each robot
    /// reported of the step to them. Slices of the wrong length are ignored (the tally
    /// reports those).
    pub fn record(&mut self, bodies: &[Body], reported: &[Reported], movers: &[Body]) {
        if bodies.len() != self.radius.len()
            || reported.len() != self.radius.len()
            || movers.len() != self.mover_radius.len()
        {
            return;
        }
        let mut record = if self.history.len() == HISTORY_TICKS {
            self.history.pop_front().unwrap_or_else(|| Record {
                bodies: Vec::new(),
                reported: Vec::new(),
                movers: Vec::new(),
            })
        } else {
            Record {
                bodies: Vec::with_capacity(bodies.len()),
                reported: Vec::with_capacity(bodies.len()),
                movers: Vec::with_capacity(movers.len()),
            }
        };
        record.bodies.clear();
        record.bodies.extend_from_slice(bodies);
        record.reported.clear();
        record.reported.extend_from_slice(reported);
        record.movers.clear();
        record.movers.extend_from_slice(movers);
        self.history.push_back(record);
    }

    /// Events by class so far.
    pub fn counts(&self) -> CauseCounts {
        self.counts
    }

    /// Classifies `event`, which the tally found in the tick recorded last, and counts it.
    pub fn classify(&mut self, event: &CollisionEvent) -> Diagnosis {
        let diagnosis = self.diagnose(event);
        *self.counts.slot(diagnosis.cause) += 1;
        diagnosis
    }

    fn diagnose(&self, event: &CollisionEvent) -> Diagnosis {
        let plain = |cause| Diagnosis {
            cause,
            entry_gap: None,
            braking_distance: None,
        };
        let robot = event.robot;
        if robot >= self.radius.len() || self.history.is_empty() {
            return plain(Cause::Unexplained);
        }
        let other = match event.with {
            Other::Robot(other) if other < self.radius.len() => Some(other),
            Other::Mover(mover) if mover < self.mover_radius.len() => {
                return match self.mover_entry(robot, mover) {
                    Some((entry_gap, braking_distance)) if entry_gap < braking_distance => Diagnosis {
                        cause: Cause::Unavoidable,
                        entry_gap: Some(entry_gap),
                        braking_distance: Some(braking_distance),
                    },
                    _ => plain(Cause::Mover),
                };
            }
            Other::Mover(_) => return plain(Cause::Mover),
            _ => None,
        };
        let window = self.history.iter().rev().take(WINDOW_TICKS);
        let pair: Vec<usize> = std::iter::once(robot).chain(other).collect();
        if window
            .clone()
            .any(|record| pair.iter().any(|&id| record.reported[id].lost))
        {
            return plain(Cause::Lost);
        }
        if let Some(other) = other
            && let Some((entry_gap, braking_distance)) = self.entry(robot, other)
            && entry_gap < braking_distance
        {
            return Diagnosis {
                cause: Cause::Unavoidable,
                entry_gap: Some(entry_gap),
                braking_distance: Some(braking_distance),
            };
        }
        if window
            .clone()
            .any(|record| pair.iter().any(|&id| record.reported[id].fallback))
        {
            return plain(Cause::Infeasible);
        }
        let missed = |record: &Record, id: usize| {
            (record.reported[id].commanded - record.bodies[id].velocity).length() > self.unreached[id]
        };
        if window.clone().any(|record| pair.iter().any(|&id| missed(record, id))) {
            return plain(Cause::Unreached);
        }
        let off = |record: &Record| {
            let error: f32 = pair
                .iter()
                .map(|&id| record.reported[id].localization_error.unwrap_or(0.0))
                .sum();
            let margin: f32 = pair.iter().map(|&id| self.margin[id]).sum();
            error > margin
        };
        if window.clone().any(off) {
            return plain(Cause::Sensing);
        }
        if let Some(other) = other {
            let short = |record: &Record| match (record.reported[robot].nearest, record.reported[other].nearest) {
                (Some((a_nearest, a_share)), Some((b_nearest, b_share))) => {
                    a_nearest == other && b_nearest == robot && a_share + b_share < 1.0 - 1e-3
                }
                _ => false,
            };
            if window.clone().any(short) {
                return plain(Cause::Shares);
            }
        }
        plain(Cause::Unexplained)
    }

    /// When `mover` last came within the robot's sensing range (within the history): the gap
    /// then, and how far they closed in while the robot braked at its limit from its speed
    /// toward the mover, the mover going on as it went.
    fn mover_entry(&self, robot: usize, mover: usize) -> Option<(f32, f32)> {
        let reach = self.mover_range + self.mover_radius[mover];
        let record =
            self.entered(|record| record.bodies[robot].position.distance(record.movers[mover].position) <= reach)?;
        let (a, m) = (record.bodies[robot], record.movers[mover]);
        let toward = (m.position - a.position).normalize_or_zero();
        let approach = a.velocity.dot(toward).max(0.0);
        let params = &self.params[robot];
        let braking_time = if params.max_accel.is_finite() {
            approach / params.max_accel
        } else {
            0.0
        };
        let closing = params.braking_distance(approach) + (-m.velocity.dot(toward)).max(0.0) * braking_time;
        let gap = a.position.distance(m.position) - self.radius[robot] - self.mover_radius[mover];
        Some((gap, closing))
    }

    /// The first tick of the run of ticks, up to the newest, at which `within` holds: when
    /// the pair last came in range. `None` when it does not hold now, or held through the
    /// whole history (or from the start): then it came in long ago.
    fn entered(&self, within: impl Fn(&Record) -> bool) -> Option<&Record> {
        let inside = self.history.iter().rev().take_while(|record| within(record)).count();
        (inside > 0 && inside < self.history.len()).then(|| &self.history[self.history.len() - inside])
    }

    /// When `other` last came within `robot`'s neighbour range (within the history): the
    /// gap between their discs then, and the distance both needed to stop closing in, each
    /// braking at its limit from the speed at which it approached the other.
    fn entry(&self, robot: usize, other: usize) -> Option<(f32, f32)> {
        let range = self.range[robot].max(self.range[other]);
        let record =
            self.entered(|record| record.bodies[robot].position.distance(record.bodies[other].position) < range)?;
        let (a, b) = (record.bodies[robot], record.bodies[other]);
        let toward = (b.position - a.position).normalize_or_zero();
        let gap = a.position.distance(b.position) - self.radius[robot] - self.radius[other];
        // Only the speed toward the other needs braking.
        let braking = self.params[robot].braking_distance(a.velocity.dot(toward).max(0.0))
            + self.params[other].braking_distance((-b.velocity.dot(toward)).max(0.0));
        Some((gap, braking))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(text_avoidance: &str) -> Scenario {
        let text = format!(
            "name = \"t\"\ndt = 0.1\nmax_steps = 100\n{text_avoidance}\n[defaults]\nradius = 1.0\nmax_speed = 10.0\nmax_accel = 10.0\nneighbor_dist = 15.0\n\n[[agents]]\nstart = [0.0, 0.0]\ngoal = [50.0, 0.0]\n\n[[agents]]\nstart = [40.0, 0.0]\ngoal = [-10.0, 0.0]\n"
        );
        Scenario::from_toml(&text, "t.toml").unwrap()
    }

    fn body(x: f32, vx: f32) -> Body {
        Body {
            position: Vec2::new(x, 0.0),
            velocity: Vec2::new(vx, 0.0),
        }
    }

    fn event() -> CollisionEvent {
        CollisionEvent {
            tick: 9,
            time_s: 0.9,
            robot: 0,
            with: Other::Robot(1),
        }
    }

    /// Two robots closing at 10 m/s each from 40 m apart: feeds the history, with `report`
    /// saying what each robot reported at each tick.
    fn approach(
        classifier: &mut Classifier,
        ticks: usize,
        gap_at: impl Fn(usize) -> f32,
        report: impl Fn(usize) -> [Reported; 2],
    ) {
        for tick in 0..ticks {
            let half = (gap_at(tick) + 2.0) / 2.0;
            let bodies = [body(20.0 - half, 10.0), body(20.0 + half, -10.0)];
            let reported = report(tick).map(|mut reported| {
                // Commanded what they have, unless a test says otherwise.
                if reported.commanded == Vec2::ZERO {
                    reported.commanded = Vec2::new(10.0, 0.0);
                }
                reported
            });
            let reported = [
                reported[0],
                Reported {
                    commanded: -reported[1].commanded,
                    ..reported[1]
                },
            ];
            classifier.record(&bodies, &reported, &[]);
        }
    }

    #[test]
    fn a_neighbour_entering_range_inside_both_braking_distances_is_unavoidable() {
        // 15 m range; at 10 m/s and 10 m/s² each needs 5 m to stop: in range at a 9 m gap.
        let mut classifier = Classifier::new(&scenario(""));
        approach(
            &mut classifier,
            8,
            |tick| 39.0 - 5.0 * tick as f32,
            |_| [Reported::default(); 2],
        );
        let diagnosis = classifier.classify(&event());
        assert_eq!(diagnosis.cause, Cause::Unavoidable, "{diagnosis:?}");
        assert_eq!(
            (diagnosis.entry_gap, diagnosis.braking_distance),
            (Some(9.0), Some(10.0)),
            "{diagnosis:?}"
        );
        assert_eq!(classifier.counts().unavoidable, 1);
    }

    #[test]
    fn a_fallback_in_the_window_is_infeasible_when_physics_allowed_braking() {
        // A physical horizon: in range from 49 m, far enough to brake.
        let mut classifier = Classifier::new(&scenario("[avoidance]\nhorizon = \"physical\"\n"));
        let fallback_at_the_end = |tick| {
            let fallback = tick >= 8;
            [
                Reported {
                    fallback,
                    ..Reported::default()
                },
                Reported::default(),
            ]
        };
        approach(
            &mut classifier,
            14,
            |tick| 52.0 - 4.0 * tick as f32,
            fallback_at_the_end,
        );
        assert_eq!(classifier.classify(&event()).cause, Cause::Infeasible);
    }

    #[test]
    fn classes_are_tried_in_order() {
        let horizon = "[avoidance]\nhorizon = \"physical\"\n";
        let gap = |tick: usize| 52.0 - 4.0 * tick as f32;
        // A command not reached.
        let mut classifier = Classifier::new(&scenario(horizon));
        approach(&mut classifier, 14, gap, |_| {
            [
                Reported {
                    commanded: Vec2::new(4.0, 0.0),
                    ..Reported::default()
                },
                Reported::default(),
            ]
        });
        assert_eq!(classifier.classify(&event()).cause, Cause::Unreached);
        // Positions off by more than no margin.
        let mut classifier = Classifier::new(&scenario(horizon));
        approach(&mut classifier, 14, gap, |_| {
            [
                Reported {
                    localization_error: Some(0.05),
                    ..Reported::default()
                },
                Reported::default(),
            ]
        });
        assert_eq!(classifier.classify(&event()).cause, Cause::Sensing);
        // Within the margin (3 x 5 cm each), it is no sensing failure.
        let mut classifier = Classifier::new(&scenario("[avoidance]\nhorizon = \"physical\"\nuncertainty = true\n"));
        approach(&mut classifier, 14, gap, |_| {
            [
                Reported {
                    localization_error: Some(0.05),
                    ..Reported::default()
                },
                Reported::default(),
            ]
        });
        assert_eq!(classifier.classify(&event()).cause, Cause::Unexplained);
        // Each other's nearest with shares of 0.3 and 0.4.
        let mut classifier = Classifier::new(&scenario(horizon));
        approach(&mut classifier, 14, gap, |_| {
            [
                Reported {
                    nearest: Some((1, 0.3)),
                    ..Reported::default()
                },
                Reported {
                    nearest: Some((0, 0.4)),
                    ..Reported::default()
                },
            ]
        });
        assert_eq!(classifier.classify(&event()).cause, Cause::Shares);
        // A lost robot comes first of all.
        let mut classifier = Classifier::new(&scenario(""));
        approach(
            &mut classifier,
            10,
            |tick| 38.0 - 4.0 * tick as f32,
            |_| {
                [
                    Reported::default(),
                    Reported {
                        lost: true,
                        ..Reported::default()
                    },
                ]
            },
        );
        assert_eq!(classifier.classify(&event()).cause, Cause::Lost);
        let mover = CollisionEvent {
            with: Other::Mover(0),
            ..event()
        };
        // No such mover in this scenario: it is still a mover's.
        assert_eq!(classifier.classify(&mover).cause, Cause::Mover);
        assert_eq!(classifier.counts().display(), "lost 1, mover 1");
    }

    #[test]
    fn robots_in_range_from_the_start_did_not_come_in_too_close() {
        let mut classifier = Classifier::new(&scenario(""));
        approach(
            &mut classifier,
            3,
            |tick| 12.0 - 4.0 * tick as f32,
            |_| [Reported::default(); 2],
        );
        assert_eq!(classifier.classify(&event()).cause, Cause::Unexplained);
    }
}

#[cfg(test)]
mod mover_tests {
    use super::*;

    /// A robot at 30 m/s (braking 22.5 m at 20 m/s²) toward a mover coming at 8 m/s that enters
    /// the 15 m sensing range: unavoidable; the same mover sensed from 40 m away, a mover's.
    #[test]
    fn a_mover_sensed_inside_the_braking_distance_is_unavoidable() {
        let text = |range: f32| {
            format!(
                "name = \"t\"\ndt = 0.1\nmax_steps = 100\n\n[defaults]\nradius = 1.0\nmax_speed = 30.0\nmax_accel = 20.0\n\n[sensing]\nrange = {range}\n\n[[agents]]\nstart = [0.0, 0.0]\ngoal = [200.0, 0.0]\n\n[[movers]]\nradius = 2.0\nwaypoints = [[100.0, 0.0], [0.0, 0.0]]\nspeed = 8.0\n"
            )
        };
        for (range, cause) in [(15.0, Cause::Unavoidable), (60.0, Cause::Mover)] {
            let scenario = Scenario::from_toml(&text(range), "t.toml").unwrap();
            let mut classifier = Classifier::new(&scenario);
            // Closing at 38 m/s from 99 m apart, 3.8 m a tick.
            for tick in 0..26 {
                let t = tick as f32 * 0.1;
                let robot = Body {
                    position: Vec2::new(30.0 * t, 0.0),
                    velocity: Vec2::new(30.0, 0.0),
                };
                let mover = Body {
                    position: Vec2::new(100.0 - 8.0 * t, 0.0),
                    velocity: Vec2::new(-8.0, 0.0),
                };
                let reported = Reported {
                    commanded: robot.velocity,
                    ..Reported::default()
                };
                classifier.record(&[robot], &[reported], &[mover]);
            }
            let event = CollisionEvent {
                tick: 25,
                time_s: 2.5,
                robot: 0,
                with: Other::Mover(0),
            };
            let diagnosis = classifier.classify(&event);
            assert_eq!(diagnosis.cause, cause, "range {range}: {diagnosis:?}");
        }
    }
}
