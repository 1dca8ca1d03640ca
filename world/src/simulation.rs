//! The world's state machine: the robots' true states and the orders they act on, who is lost,
//! the movers, and what each robot senses. Pure, as `physics` and `sensing` are: the sensing
//! noise comes from its own generator seeded by the scenario, time is the tick it is stepped
//! through, and what happens is reported to the caller, never logged here. The world process
//! drives it over a transport; the in-process runner drives it directly.

use glam::Vec2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::lidar::{self, Odometry};
use crate::physics::{self, Admitted, Body};
use crate::scenario::Scenario;
use crate::sensing::{self, Mode, Reading};
use crate::walls::Walls;

/// Mixed into the scenario's seed for the LIDAR's and odometry's draws: a stream of their
/// own, so that they leave the other sensing noise as it was.
const LIDAR_STREAM: u64 = 0x6c69_6461_7221;

/// Ticks in a row a robot may miss in lockstep before it is declared lost.
pub const LOST_AFTER_MISSED_TICKS: u32 = 3;

/// Ticks in a row a robot may miss before it is declared lost: [`LOST_AFTER_MISSED_TICKS`] in
/// lockstep; in realtime, with ticks of `period_s` seconds, a whole second of silence (and at
/// least as many ticks as in lockstep).
pub fn lost_after_missed(period_s: Option<f64>) -> u32 {
    match period_s {
        Some(period) if period > 0.0 => (1.0 / period).ceil().max(f64::from(LOST_AFTER_MISSED_TICKS)) as u32,
        _ => LOST_AFTER_MISSED_TICKS,
    }
}

/// A robot's share of the avoidance toward one neighbour.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Share {
    /// The neighbour.
    pub neighbor: u32,
    /// The robot's share, 0 to 1 (ORCA's is 1/2).
    pub share: f32,
}

/// What a robot is told to do: a velocity, and what its agent reported of the decision (passed
/// on to the observer, never acted on).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Order {
    /// The commanded velocity (m/s).
    pub velocity: Vec2,
    /// Whether ORCA's 3-D fallback chose it.
    pub fallback: bool,
    /// The robot's share toward its nearest neighbour, when it has one.
    pub nearest: Option<Share>,
}

impl Order {
    /// A bare velocity, with nothing to report.
    pub fn velocity(velocity: Vec2) -> Self {
        Self {
            velocity,
            fallback: false,
            nearest: None,
        }
    }

    /// The order kept for a tick without a new one: the velocity holds, as a motor controller
    /// would keep it, but no decision was made to report on.
    pub fn held(self) -> Self {
        Self::velocity(self.velocity)
    }
}

/// One robot as the world moves it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Driven {
    /// Its true position and velocity.
    pub body: Body,
    /// The order it acts on (a bare zero once lost).
    pub order: Order,
    /// How far its broadcast position of this tick was from the truth, when known.
    pub localization_error: Option<f32>,
    /// Ticks in a row without an order.
    pub missed: u32,
    /// Declared lost: stopped, and no longer commanded.
    pub lost: bool,
    /// Taken back since the tick's Senses went out: nothing is asked of it until its next.
    pub awaiting_sense: bool,
}

/// What one robot senses at the start of a tick.
#[derive(Clone, Debug, PartialEq)]
pub struct Sensed {
    /// The robot.
    pub robot: u32,
    /// What it reads of itself.
    pub own: Reading,
    /// The movers within range, by index, as read.
    pub movers: Vec<(u32, Body)>,
    /// The lost robots within range, ascending, and where they are read to be.
    pub lost_in_range: Vec<(u32, Vec2)>,
}

/// What happened to a robot while orders were applied.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Event {
    /// Its order was past its speed limit (`speed` m/s, limit `limit`): cut to the limit.
    Clamped { robot: usize, speed: f32, limit: f32 },
    /// Its order was not a finite velocity: not acted on, the last one holds.
    Refused { robot: usize },
    /// It had no order this tick (`in_a_row` ticks now): the last one holds.
    Missed { robot: usize, in_a_row: u32 },
    /// It missed too many ticks in a row and is lost.
    Lost { robot: usize },
}

/// The world's state.
#[derive(Clone, Debug)]
pub struct Simulation {
    scenario: Scenario,
    mode: Mode,
    /// With [`Mode::Lidar`]: the walls, each robot's odometer, and their generator.
    lidar: Option<Box<LidarSensing>>,
    robots: Vec<Driven>,
    movers: Vec<Body>,
    mover_distance: Vec<f64>,
    rng: ChaCha8Rng,
    clamped_orders: u64,
    ignored_orders: u64,
}

/// The world's side of [`Mode::Lidar`]: what each robot's wheels and LIDAR read.
#[derive(Clone, Debug)]
struct LidarSensing {
    walls: Walls,
    odometers: Vec<Odometer>,
    /// Senses so far: the clock of the odometers' readings.
    senses: u64,
    rng: ChaCha8Rng,
    /// Scratch: the discs one robot's scan may hit.
    discs: Vec<(Vec2, f32)>,
}

/// One robot's wheel odometry.
#[derive(Clone, Copy, Debug)]
struct Odometer {
    odometry: Odometry,
    /// Where the wheels say the robot is: its start plus every displacement measured.
    reading: Vec2,
    /// Where it truly was at its last reading.
    last_true: Vec2,
    /// The sense of its last reading (a robot lost and taken back skips some).
    read_at: u64,
}

impl LidarSensing {
    fn new(scenario: &Scenario) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(scenario.seed ^ LIDAR_STREAM);
        let noise = scenario.sensing.odometry;
        let odometers = scenario
            .robots
            .iter()
            .map(|robot| Odometer {
                odometry: Odometry::new(&noise, &mut rng),
                reading: robot.start,
                last_true: robot.start,
                read_at: 0,
            })
            .collect();
        LidarSensing {
            walls: Walls::of(&scenario.obstacle_polygons()),
            odometers,
            senses: 0,
            rng,
            discs: Vec::new(),
        }
    }

    /// Robot `id`'s odometer, moved on by what its wheels measured since its last reading,
    /// and its scan of the walls, the other robots (lost ones too) and the movers in range.
    fn read(&mut self, id: usize, robots: &[Driven], scenario: &Scenario, movers: &[Body]) -> Reading {
        let sensing = &scenario.sensing;
        let truth = robots[id].body.position;
        let odometer = &mut self.odometers[id];
        let moved = truth - odometer.last_true;
        let elapsed = scenario.dt * self.senses.saturating_sub(odometer.read_at).max(1) as f32;
        odometer.last_true = truth;
        odometer.read_at = self.senses;
        odometer.reading += odometer
            .odometry
            .measure(moved, elapsed, &sensing.odometry, &mut self.rng);
        let reach = sensing.lidar.range;
        let near = |centre: Vec2, radius: f32| centre.distance(truth) - radius <= reach;
        self.discs.clear();
        for (other, robot) in robots.iter().enumerate() {
            let radius = scenario.robots[other].params.radius;
            if other != id && near(robot.body.position, radius) {
                self.discs.push((robot.body.position, radius));
            }
        }
        for (mover, body) in scenario.movers.iter().zip(movers) {
            // A mover is seen as its bounding disc.
            let radius = mover.shape.bounding_radius();
            if near(body.position, radius) {
                self.discs.push((body.position, radius));
            }
        }
        let ranges = lidar::scan(truth, &sensing.lidar, &self.walls, &self.discs, &mut self.rng);
        Reading::Scan {
            odometer: odometer.reading,
            ranges,
        }
    }
}

impl Simulation {
    /// Tick 0: every robot at its start, at rest, none lost, sensing as `mode` says.
    pub fn new(scenario: &Scenario, mode: Mode) -> Self {
        let lidar = (mode == Mode::Lidar).then(|| Box::new(LidarSensing::new(scenario)));
        Self {
            robots: scenario
                .robots
                .iter()
                .map(|spec| Driven {
                    body: Body {
                        position: spec.start,
                        velocity: Vec2::ZERO,
                    },
                    order: Order::velocity(Vec2::ZERO),
                    localization_error: None,
                    missed: 0,
                    lost: false,
                    awaiting_sense: false,
                })
                .collect(),
            movers: scenario
                .movers
                .iter()
                .map(|mover| physics::mover_pose(mover, 0.0))
                .collect(),
            mover_distance: vec![0.0; scenario.movers.len()],
            rng: ChaCha8Rng::seed_from_u64(scenario.seed),
            mode,
            lidar,
            scenario: scenario.clone(),
            clamped_orders: 0,
            ignored_orders: 0,
        }
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Every robot, by id.
    pub fn robots(&self) -> &[Driven] {
        &self.robots
    }

    /// Every robot's true state, by id.
    pub fn bodies(&self) -> impl ExactSizeIterator<Item = Body> + '_ {
        self.robots.iter().map(|robot| robot.body)
    }

    /// Puts the robots in these states (tests that start from a given state).
    pub fn set_bodies(&mut self, bodies: &[Body]) {
        for (robot, &body) in self.robots.iter_mut().zip(bodies) {
            robot.body = body;
        }
    }

    /// The movers' true states, by index.
    pub fn movers(&self) -> &[Body] {
        &self.movers
    }

    /// The robots not lost.
    pub fn live(&self) -> impl Iterator<Item = usize> + '_ {
        self.robots
            .iter()
            .enumerate()
            .filter(|(_, robot)| !robot.lost)
            .map(|(id, _)| id)
    }

    /// The robots lost, ascending.
    pub fn lost(&self) -> impl Iterator<Item = usize> + '_ {
        self.robots
            .iter()
            .enumerate()
            .filter(|(_, robot)| robot.lost)
            .map(|(id, _)| id)
    }

    /// The live robots that got this tick's Sense: those whose orders a tick waits for.
    pub fn expected(&self) -> impl Iterator<Item = usize> + '_ {
        self.live().filter(|&id| !self.robots[id].awaiting_sense)
    }

    /// Whether every live robot has arrived (see [`RobotSpec::has_arrived`]).
    ///
    /// [`RobotSpec::has_arrived`]: crate::scenario::RobotSpec::has_arrived
    pub fn all_arrived(&self) -> bool {
        self.live()
            .all(|id| self.scenario.robots[id].has_arrived(self.robots[id].body))
    }

    /// Orders past a robot's speed limit, acted on cut to it.
    pub fn clamped_orders(&self) -> u64 {
        self.clamped_orders
    }

    /// Orders not acted on: not finite, or (counted by the caller) for another tick.
    pub fn ignored_orders(&self) -> u64 {
        self.ignored_orders
    }

    /// Counts `count` orders the caller did not act on.
    pub fn count_ignored(&mut self, count: u64) {
        self.ignored_orders += count;
    }

    /// What every live robot senses now, robot by robot. The noise is drawn in a fixed order
    /// (robot by robot, then its movers, then the lost robots near it), so that a seed gives
    /// the same readings whoever asks and however the processes are scheduled.
    pub fn sense(&mut self) -> Vec<Sensed> {
        let lost: Vec<(u32, Vec2)> = self
            .lost()
            .map(|id| (id as u32, self.robots[id].body.position))
            .collect();
        let sensing = self.scenario.sensing;
        let mut senses = Vec::with_capacity(self.robots.len() - lost.len());
        if let Some(lidar) = &mut self.lidar {
            lidar.senses += 1;
        }
        for id in 0..self.robots.len() {
            if self.robots[id].lost {
                continue;
            }
            self.robots[id].awaiting_sense = false;
            let truth = self.robots[id].body;
            let ideal = self.mode == Mode::Ideal;
            let mut movers = Vec::new();
            let own = match &mut self.lidar {
                // The movers are in the scan, for the robot to make out.
                Some(lidar) => lidar.read(id, &self.robots, &self.scenario, &self.movers),
                None => {
                    let pose = sensing::own_pose(truth, &sensing, ideal, &mut self.rng);
                    let own = Reading::Pose {
                        position: pose.position,
                        velocity: pose.velocity,
                    };
                    for (index, (mover, &mover_truth)) in self.scenario.movers.iter().zip(&self.movers).enumerate() {
                        if let Some(seen) =
                            sensing::sense_mover(truth.position, mover, mover_truth, &sensing, ideal, &mut self.rng)
                        {
                            movers.push((index as u32, seen));
                        }
                    }
                    own
                }
            };
            let radius = self.scenario.robots[id].params.radius;
            let mut lost_in_range = Vec::new();
            for &(other, position) in &lost {
                if sensing::in_range(truth.position, position, radius, sensing.range) {
                    let position = if ideal {
                        position
                    } else {
                        sensing::perturb(position, sensing.position_sigma, &mut self.rng)
                    };
                    lost_in_range.push((other, position));
                }
            }
            senses.push(Sensed {
                robot: id as u32,
                own,
                movers,
                lost_in_range,
            });
        }
        senses
    }

    /// Notes how far each robot's broadcast `position` of this tick is from its true one (the
    /// bodies are still those of the tick's start, which the broadcasts describe); robots not
    /// among `broadcasts` have no error this tick.
    pub fn note_localization_errors(&mut self, broadcasts: impl IntoIterator<Item = (u32, Vec2)>) {
        for robot in &mut self.robots {
            robot.localization_error = None;
        }
        for (id, position) in broadcasts {
            if let Some(robot) = self.robots.get_mut(id as usize) {
                robot.localization_error = Some(position.distance(robot.body.position));
            }
        }
    }

    /// Makes each expected robot's order of the tick (`order_of`) the one it acts on, within
    /// its speed limit; a robot without one holds its last, and is lost after `lost_after`
    /// ticks in a row.
    pub fn apply(&mut self, order_of: impl Fn(usize) -> Option<Order>, lost_after: u32, mut report: impl FnMut(Event)) {
        for id in 0..self.robots.len() {
            let robot = &self.robots[id];
            if robot.lost || robot.awaiting_sense {
                continue;
            }
            let Some(mut order) = order_of(id) else {
                let robot = &mut self.robots[id];
                robot.order = robot.order.held();
                robot.missed += 1;
                report(Event::Missed {
                    robot: id,
                    in_a_row: robot.missed,
                });
                if robot.missed >= lost_after {
                    self.declare_lost(id);
                    report(Event::Lost { robot: id });
                }
                continue;
            };
            let limit = self.scenario.robots[id].params.max_speed;
            match physics::admit_velocity(order.velocity, limit) {
                Admitted::AsCommanded(_) => {}
                Admitted::Clamped(velocity) => {
                    report(Event::Clamped {
                        robot: id,
                        speed: order.velocity.length(),
                        limit,
                    });
                    self.clamped_orders += 1;
                    order.velocity = velocity;
                }
                Admitted::Refused => {
                    report(Event::Refused { robot: id });
                    self.ignored_orders += 1;
                    order = self.robots[id].order.held();
                }
            }
            let robot = &mut self.robots[id];
            robot.order = order;
            robot.missed = 0;
        }
    }

    /// Declares robot `id` lost: it stops where it is and stays as an obstacle. Whether it was
    /// live until now.
    pub fn declare_lost(&mut self, id: usize) -> bool {
        match self.robots.get_mut(id) {
            Some(robot) if !robot.lost => {
                robot.lost = true;
                robot.order = Order::velocity(Vec2::ZERO);
                true
            }
            _ => false,
        }
    }

    /// A lost robot taken back by an agent: it goes on from where it stopped, and is asked
    /// for nothing until it has had its next Sense.
    pub fn reclaim(&mut self, id: usize) {
        if let Some(robot) = self.robots.get_mut(id) {
            robot.lost = false;
            robot.missed = 0;
            robot.order = Order::velocity(Vec2::ZERO);
            robot.awaiting_sense = true;
        }
    }

    /// One step of `dt`: every robot moves toward its order within its acceleration limit (a
    /// lost one brakes to rest), every mover along its path.
    pub fn integrate(&mut self) {
        let dt = self.scenario.dt;
        for (robot, spec) in self.robots.iter_mut().zip(&self.scenario.robots) {
            let commanded = if robot.lost { Vec2::ZERO } else { robot.order.velocity };
            robot.body = physics::step_body(robot.body, commanded, spec.params.max_accel, dt);
        }
        for (index, mover) in self.scenario.movers.iter().enumerate() {
            self.mover_distance[index] += f64::from(mover.speed) * f64::from(dt);
            self.movers[index] = physics::mover_pose(mover, self.mover_distance[index]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Robot 0 10 m from its goal, robot 1 at its own; 1 m/s, instant acceleration, dt 0.5.
    fn two_robots() -> Scenario {
        let text = "name = \"two\"\ndt = 0.5\nmax_steps = 10\n\
                    [defaults]\nmax_speed = 1.0\nmax_accel = \"inf\"\n\
                    [[agents]]\nstart = [0.0, 0.0]\ngoal = [10.0, 0.0]\n\
                    [[agents]]\nstart = [0.0, 5.0]\ngoal = [0.0, 5.0]\n";
        Scenario::from_toml(text, "two.toml").unwrap()
    }

    fn events(sim: &mut Simulation, orders: &[Option<Order>], lost_after: u32) -> Vec<Event> {
        let mut seen = Vec::new();
        sim.apply(|id| orders[id], lost_after, |event| seen.push(event));
        seen
    }

    #[test]
    fn an_order_moves_its_robot_and_a_missing_one_holds_the_last() {
        let mut sim = Simulation::new(&two_robots(), Mode::Ideal);
        let forward = Order::velocity(Vec2::new(1.0, 0.0));
        assert!(events(&mut sim, &[Some(forward), Some(Order::velocity(Vec2::ZERO))], 3).is_empty());
        sim.integrate();
        assert_eq!(sim.robots()[0].body.position, Vec2::new(0.5, 0.0));
        assert_eq!(
            events(&mut sim, &[None, None], 3)[0],
            Event::Missed { robot: 0, in_a_row: 1 }
        );
        sim.integrate();
        assert_eq!(
            sim.robots()[0].body.position,
            Vec2::new(1.0, 0.0),
            "the last order held"
        );
    }

    #[test]
    fn a_robot_missing_its_orders_is_lost_and_stops() {
        let mut sim = Simulation::new(&two_robots(), Mode::Ideal);
        events(&mut sim, &[Some(Order::velocity(Vec2::new(1.0, 0.0))), None], 2);
        let seen = events(&mut sim, &[None, None], 2);
        assert!(seen.contains(&Event::Lost { robot: 1 }), "{seen:?}");
        assert!(!seen.contains(&Event::Lost { robot: 0 }), "{seen:?}");
        assert_eq!(sim.lost().collect::<Vec<_>>(), [1]);
        assert_eq!(sim.robots()[1].order, Order::velocity(Vec2::ZERO));
        // A lost robot is asked for nothing, and a reclaimed one only after its next Sense.
        assert_eq!(sim.expected().collect::<Vec<_>>(), [0]);
        sim.reclaim(1);
        assert_eq!(sim.expected().collect::<Vec<_>>(), [0]);
        assert_eq!(sim.sense().len(), 2);
        assert_eq!(sim.expected().collect::<Vec<_>>(), [0, 1]);
    }

    #[test]
    fn orders_past_the_limit_are_cut_and_non_finite_ones_refused() {
        let mut sim = Simulation::new(&two_robots(), Mode::Ideal);
        let seen = events(
            &mut sim,
            &[
                Some(Order::velocity(Vec2::new(5.0, 0.0))),
                Some(Order::velocity(Vec2::new(f32::NAN, 0.0))),
            ],
            3,
        );
        assert_eq!(
            seen,
            [
                Event::Clamped {
                    robot: 0,
                    speed: 5.0,
                    limit: 1.0
                },
                Event::Refused { robot: 1 }
            ]
        );
        assert_eq!(sim.robots()[0].order.velocity, Vec2::new(1.0, 0.0));
        assert_eq!(sim.robots()[1].order.velocity, Vec2::ZERO);
        assert_eq!((sim.clamped_orders(), sim.ignored_orders()), (1, 1));
    }

    #[test]
    fn arrival_needs_the_goal_and_a_slow_speed() {
        let mut sim = Simulation::new(&two_robots(), Mode::Ideal);
        assert!(!sim.all_arrived(), "robot 0 is 10 m from its goal");
        sim.set_bodies(&[
            Body {
                position: Vec2::new(10.0, 0.0),
                velocity: Vec2::new(1.0, 0.0),
            },
            Body {
                position: Vec2::new(0.0, 5.0),
                velocity: Vec2::ZERO,
            },
        ]);
        assert!(!sim.all_arrived(), "at the goal but too fast");
        sim.set_bodies(&[Body {
            position: Vec2::new(10.0, 0.0),
            velocity: Vec2::ZERO,
        }]);
        assert!(sim.all_arrived());
        // A lost robot far from its goal does not hold the run up.
        sim.set_bodies(&[Body::default()]);
        sim.declare_lost(0);
        assert!(sim.all_arrived());
    }

    #[test]
    fn the_same_seed_senses_the_same_noise() {
        let mut scenario = two_robots();
        scenario.sensing.position_sigma = 0.1;
        let (mut a, mut b) = (
            Simulation::new(&scenario, Mode::Noisy),
            Simulation::new(&scenario, Mode::Noisy),
        );
        assert_eq!(a.sense(), b.sense());
        let position = |sensed: &Sensed| match &sensed.own {
            Reading::Pose { position, .. } => *position,
            Reading::Scan { .. } => panic!("a pose was asked for"),
        };
        assert_ne!(position(&a.sense()[0]), Vec2::ZERO, "noise was drawn");
        assert_eq!(
            position(&Simulation::new(&scenario, Mode::Ideal).sense()[0]),
            Vec2::ZERO
        );
    }

    #[test]
    fn lidar_sensing_reads_the_odometer_and_a_scan_of_the_other_robot() {
        let scenario = two_robots();
        let (mut a, mut b) = (
            Simulation::new(&scenario, Mode::Lidar),
            Simulation::new(&scenario, Mode::Lidar),
        );
        let sensed = a.sense();
        assert_eq!(sensed, b.sense(), "a seed gives one scan");
        let Reading::Scan { odometer, ranges } = &sensed[0].own else {
            panic!("no scan: {:?}", sensed[0].own);
        };
        // Not moved yet: only the bias has drifted it, by a millimetre or so.
        let start = scenario.robots[0].start;
        assert!(odometer.distance(start) < 0.01, "odometer {odometer} at rest");
        assert_eq!(ranges.len(), scenario.sensing.lidar.beams as usize);
        // Robot 1 stands 5 m up the y axis; beam a quarter turn round looks at it.
        let up = ranges[ranges.len() / 4];
        let radius = scenario.robots[1].params.radius;
        assert!((up - (5.0 - radius)).abs() < 0.1, "{up} m to the robot 5 m away");
        assert!(sensed[0].movers.is_empty(), "movers are only in the scan");
        // The wheels count what the robot moved, with an error.
        let moved = Vec2::new(0.3, 0.0);
        a.set_bodies(&[
            Body {
                position: moved,
                velocity: Vec2::ZERO,
            },
            Body {
                position: Vec2::new(0.0, 5.0),
                velocity: Vec2::ZERO,
            },
        ]);
        let Reading::Scan { odometer, .. } = a.sense()[0].own.clone() else {
            panic!("no scan");
        };
        assert!(
            odometer != moved && odometer.distance(moved) < 0.05,
            "odometer {odometer}"
        );
    }

    #[test]
    fn realtime_allows_a_second_of_silence() {
        assert_eq!(lost_after_missed(None), LOST_AFTER_MISSED_TICKS);
        assert_eq!(lost_after_missed(Some(0.1)), 10);
        assert_eq!(lost_after_missed(Some(1.0)), LOST_AFTER_MISSED_TICKS);
    }
}
