//! An in-process runner: a whole scenario stepped in one process with a policy (ORCA or
//! ORCA-FL), no transport, no noise. Every robot decides from the same states, then all move
//! together, as in RVO2's `doStep` and as the lockstep swarm does. It uses the same cores as
//! the processes (`orca`, `policy`, `goal`, and the world's own state machine `world::simulation`),
//! so it is the reference the swarm is tested against, and what the benchmarks time. Its
//! robots' velocities go through the world's rules as the processes' Commands do: cut to the
//! speed limit past its rounding tolerance, and a non-finite one refused (the last holds).

use glam::Vec2;
use world::physics::Body;
use world::scenario::{Prediction, Scenario};
use world::sensing::{Mode, Reading};
use world::simulation::{Order, Sensed, Simulation};

use crate::decide::{Choice, Decider, PerceivedMover, Rules};
use crate::localize::Perception;
use crate::navigate::Navigator;
use crate::orca::{Decision, NearestNeighbors, Neighbor, NeighborGrid, ObstacleSet};
use crate::policy::{Motion, Policy};

/// Grid cells per neighbour distance, at the widest.
const CELLS_PER_RANGE: f32 = 1.0;

/// Robots per cell beyond which the grid refines its cells.
const CELL_CROWDING: f32 = 12.0;

/// What one robot knew and chose in one step: the inputs RVO2 would need to choose the same.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotStep {
    /// State the decision started from.
    pub body: Body,
    /// Preferred velocity toward the goal.
    pub preferred_velocity: Vec2,
    /// The velocity ORCA chose.
    pub chosen: Vec2,
    /// Whether the 3-D fallback chose it.
    pub used_fallback: bool,
}

/// Steps a scenario with a policy.
#[derive(Clone)]
pub struct Runner {
    scenario: Scenario,
    policy: Policy,
    /// The velocities one step ago, for the neighbours' accelerations.
    previous_velocities: Vec<Vec2>,
    obstacles: ObstacleSet,
    /// The world: the robots' true states, the movers.
    simulation: Simulation,
    /// The robots' true states, as of the last step (kept beside `simulation` so that a step reads
    /// them without a pass through it).
    bodies: Vec<Body>,
    tick: u64,
    last_step: Vec<RobotStep>,
    fallbacks: u64,
    // Scratch, kept so that a step allocates nothing.
    positions: Vec<Vec2>,
    grid: NeighborGrid,
    cell_size: f32,
    nearest: NearestNeighbors,
    neighbors: Vec<Neighbor>,
    motions: Vec<Motion>,
    /// Robots within each robot's `neighbor_dist` this step (the reciprocal FLC2's density).
    densities: Vec<usize>,
    /// Each robot's neighbour range and count ([`Scenario::neighbor_limits`]).
    limits: Vec<(f32, usize)>,
    rules: Rules,
    decider: Decider,
    navigators: Vec<Navigator>,
    /// With LIDAR and odometry instead of exact states ([`Runner::with_lidar`]).
    lidar: Option<Box<LidarPerception>>,
    /// What the robots decide from this step: the true states, or what each believes.
    view: Vec<Body>,
    perceived: Vec<PerceivedMover>,
}

/// Robots that know where they are from their odometers and LIDAR scans against the map only
/// (the world's [`Mode::Lidar`] readings), and of the movers only what their scans show
/// ([`crate::localize`]); they hear each other's beliefs as broadcasts.
#[derive(Clone)]
struct LidarPerception {
    walls: world::walls::Walls,
    perceptions: Vec<Perception>,
    believed: Vec<Body>,
    /// Scratch: where the beliefs of the step before put the robots now.
    last_beliefs: Vec<Vec2>,
    /// Scratch: the robots one robot hears from (position, radius).
    heard: Vec<(Vec2, f32)>,
    localization_squared_error: f64,
    /// The same of the odometers' readings: where odometry alone would have put the robots.
    odometer_squared_error: f64,
    samples: u64,
}

impl LidarPerception {
    /// Each robot's reading of this step (`senses`), fused into what it believes; each hears
    /// the others' beliefs of the step before, moved on by their velocities (as a robot's
    /// process hears the last tick's broadcasts).
    fn sense(&mut self, senses: &[Sensed], bodies: &[Body], scenario: &Scenario) {
        self.last_beliefs.clear();
        self.last_beliefs.extend(
            self.believed
                .iter()
                .map(|belief| belief.position + belief.velocity * scenario.dt),
        );
        for sensed in senses {
            let id = sensed.robot as usize;
            let Reading::Scan { odometer, ranges } = &sensed.own else {
                continue;
            };
            self.heard.clear();
            self.heard.extend(
                (0..bodies.len())
                    .filter(|&other| other != id)
                    .map(|other| (self.last_beliefs[other], scenario.robots[other].params.radius)),
            );
            let believed = self.perceptions[id].update(
                *odometer,
                ranges,
                &self.heard,
                scenario.dt,
                &scenario.sensing,
                &self.walls,
            );
            self.believed[id] = believed;
            self.localization_squared_error += f64::from(believed.position.distance_squared(bodies[id].position));
            self.odometer_squared_error += f64::from(odometer.distance_squared(bodies[id].position));
            self.samples += 1;
        }
    }
}

impl Runner {
    /// A runner at tick 0 with the ORCA policy: every robot at its start, at rest.
    pub fn new(scenario: &Scenario) -> Self {
        Self::with_policy(scenario, Policy::Orca)
    }

    /// A runner at tick 0 with `policy`.
    pub fn with_policy(scenario: &Scenario, policy: Policy) -> Self {
        let obstacles = ObstacleSet::new(scenario.obstacle_polygons().iter().map(Vec::as_slice));
        // No noise: every robot knows every state of this very step.
        let simulation = Simulation::new(scenario, Mode::Ideal);
        // A third of the widest neighbour distance: small enough that a crowded query skips
        // most cells once its nearest are found, large enough that a sparse one visits few.
        let limits = scenario.all_neighbor_limits();
        let cell_size = limits
            .iter()
            .map(|&(range, _)| range / CELLS_PER_RANGE)
            .fold(1.0e-3, f32::max);
        Self {
            policy,
            previous_velocities: vec![Vec2::ZERO; scenario.robots.len()],
            motions: Vec::new(),
            obstacles,
            bodies: simulation.bodies().collect(),
            simulation,
            tick: 0,
            last_step: Vec::with_capacity(scenario.robots.len()),
            fallbacks: 0,
            positions: Vec::with_capacity(scenario.robots.len()),
            grid: NeighborGrid::default(),
            cell_size,
            nearest: NearestNeighbors::default(),
            neighbors: Vec::new(),
            densities: Vec::new(),
            limits,
            // No medium here: every robot knows every state of this very step.
            rules: Rules {
                delay: 0.0,
                ..Rules::of(scenario)
            },
            decider: Decider::default(),
            navigators: crate::navigate::navigators(scenario),
            lidar: None,
            view: Vec::new(),
            perceived: Vec::new(),
            scenario: scenario.clone(),
        }
    }

    /// A runner whose robots know where they are from their odometers and LIDAR scans matched
    /// against the map (the scenario's `sensing.lidar` and `sensing.odometry`, the noise seeded
    /// by its seed), and of the movers only what their scans show.
    pub fn with_lidar(scenario: &Scenario, policy: Policy) -> Self {
        let mut runner = Self::with_policy(scenario, policy);
        runner.simulation = Simulation::new(scenario, Mode::Lidar);
        runner.lidar = Some(Box::new(LidarPerception {
            walls: world::walls::Walls::of(&scenario.obstacle_polygons()),
            perceptions: scenario
                .robots
                .iter()
                .map(|robot| Perception::new(robot.start, robot.params.max_speed))
                .collect(),
            believed: runner.bodies.clone(),
            last_beliefs: Vec::new(),
            heard: Vec::new(),
            localization_squared_error: 0.0,
            odometer_squared_error: 0.0,
            samples: 0,
        }));
        runner
    }

    /// The root mean square of the robots' own position errors over every robot-step (m):
    /// `None` without LIDAR ([`Runner::with_lidar`]), where every robot knows its position.
    pub fn localization_rms(&self) -> Option<f64> {
        let lidar = self.lidar.as_ref()?;
        Some((lidar.localization_squared_error / lidar.samples.max(1) as f64).sqrt())
    }

    /// The root mean square of the robots' odometers' errors over every robot-step (m): where
    /// odometry alone would have put them, along the same paths; `None` without LIDAR.
    pub fn odometry_rms(&self) -> Option<f64> {
        let lidar = self.lidar.as_ref()?;
        Some((lidar.odometer_squared_error / lidar.samples.max(1) as f64).sqrt())
    }

    /// Each robot's navigator: its path, how often it was stuck.
    pub fn navigators(&self) -> &[Navigator] {
        &self.navigators
    }

    /// The scenario being run.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Steps taken so far.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// The robots' true states now.
    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    /// Overrides the robots' states (for tests that start from a given state).
    pub fn set_bodies(&mut self, bodies: &[Body]) {
        self.simulation.set_bodies(bodies);
        self.bodies.clear();
        self.bodies.extend(self.simulation.bodies());
    }

    /// The movers' states now.
    pub fn movers(&self) -> &[Body] {
        self.simulation.movers()
    }

    /// What every robot knew and chose in the last step.
    pub fn last_step(&self) -> &[RobotStep] {
        &self.last_step
    }

    /// Robot-steps in which the 2-D program was infeasible.
    pub fn fallbacks(&self) -> u64 {
        self.fallbacks
    }

    /// Whether every robot has arrived (`RobotSpec::has_arrived`, as the world judges it).
    pub fn all_arrived(&self) -> bool {
        self.simulation.all_arrived()
    }

    /// How many robots are at their goals now (`RobotSpec::has_arrived`).
    pub fn arrived_count(&self) -> usize {
        self.scenario
            .robots
            .iter()
            .zip(&self.bodies)
            .filter(|(spec, body)| spec.has_arrived(**body))
            .count()
    }

    /// Whether the run is over: everyone arrived, or `max_steps` reached.
    pub fn finished(&self) -> bool {
        self.tick >= self.scenario.max_steps || self.all_arrived()
    }

    /// One step: every robot chooses from the same states, then all move.
    pub fn step(&mut self) {
        self.view.clear();
        match &mut self.lidar {
            Some(lidar) => {
                let senses = self.simulation.sense();
                lidar.sense(&senses, &self.bodies, &self.scenario);
                self.view.extend_from_slice(&lidar.believed);
            }
            None => self.view.extend_from_slice(&self.bodies),
        }
        self.positions.clear();
        self.positions.extend(self.view.iter().map(|body| body.position));
        self.grid
            .rebuild_adaptive(&self.positions, self.cell_size, CELL_CROWDING);
        self.last_step.clear();
        self.count_densities();

        for id in 0..self.bodies.len() {
            let spec = &self.scenario.robots[id];
            let body = self.view[id];

            let (range, count) = self.limits[id];
            self.nearest.reset(count, range);
            self.grid.query(body.position, id, &mut self.nearest);
            self.neighbors.clear();
            self.motions.clear();
            for other in self.nearest.ids() {
                let other_body = self.view[other];
                self.neighbors.push(Neighbor::reciprocal(
                    other_body.position,
                    other_body.velocity,
                    self.scenario.robots[other].params.radius,
                ));
                self.motions.push(self.motion_of(other));
            }
            let mut own = self.motion_of(id);
            // With LIDAR, each robot's uncertainty is its localizer's, and it broadcasts it.
            if let Some(lidar) = &self.lidar {
                own.position_sigma = lidar.perceptions[id].sigma();
                for (motion, other) in self.motions.iter_mut().zip(self.nearest.ids()) {
                    motion.position_sigma = lidar.perceptions[other].sigma();
                }
            }
            let sensing_range = self.scenario.sensing.range;
            self.perceived.clear();
            match &self.lidar {
                Some(lidar) => self.perceived.extend(lidar.perceptions[id].movers()),
                None => self
                    .perceived
                    .extend(self.scenario.movers.iter().zip(self.simulation.movers()).filter_map(
                        |(mover, mover_body)| {
                            let radius = mover.shape.bounding_radius();
                            (mover_body.position.distance(body.position) - radius <= sensing_range).then_some(
                                PerceivedMover {
                                    position: mover_body.position,
                                    velocity: mover_body.velocity,
                                    radius,
                                    position_sigma: 0.0,
                                },
                            )
                        },
                    )),
            }
            let movers = self.perceived.iter().copied();
            let heading = self.navigators[id].heading(spec, body, self.scenario.dt, &self.neighbors);
            let Choice { robot, decision } = self.decider.decide(
                spec,
                &self.rules,
                &self.obstacles,
                body,
                heading,
                &own,
                &self.neighbors,
                &self.motions,
                movers,
                &self.policy,
            );
            let Decision {
                velocity,
                used_fallback,
                ..
            } = decision;
            self.fallbacks += u64::from(used_fallback);
            self.last_step.push(RobotStep {
                body,
                preferred_velocity: robot.preferred_velocity,
                chosen: velocity,
                used_fallback,
            });
        }

        for (previous, body) in self.previous_velocities.iter_mut().zip(&self.view) {
            *previous = body.velocity;
        }
        let last_step = &self.last_step;
        self.simulation
            .apply(|id| Some(Order::velocity(last_step[id].chosen)), u32::MAX, |_| {});
        self.simulation.integrate();
        self.bodies.clear();
        self.bodies.extend(self.simulation.bodies());
        self.tick += 1;
    }

    /// What every robot knows of robot `id`'s motion: the change of its velocity as the
    /// robots know it (the true one without noise, its belief with LIDAR) over the last step is
    /// its acceleration.
    fn motion_of(&self, id: usize) -> Motion {
        let params = &self.scenario.robots[id].params;
        Motion {
            acceleration: (self.view[id].velocity - self.previous_velocities[id]) / self.scenario.dt,
            max_speed: params.max_speed,
            max_accel: params.max_accel,
            density: self.densities.get(id).copied().unwrap_or(0),
            position_sigma: 0.0,
        }
    }

    /// Counts the robots within each robot's `neighbor_dist`, when a reachable prediction
    /// needs them (as the agents count them from the broadcasts).
    fn count_densities(&mut self) {
        self.densities.clear();
        let needed =
            matches!(&self.policy, Policy::OrcaFl(orca_fl) if orca_fl.settings().prediction == Prediction::Reachable);
        if !needed {
            return;
        }
        for id in 0..self.bodies.len() {
            let params = &self.scenario.robots[id].params;
            self.nearest.reset(usize::MAX, params.neighbor_dist);
            self.grid.query(self.view[id].position, id, &mut self.nearest);
            self.densities.push(self.nearest.ids().count());
        }
    }

    /// Steps until [`Runner::finished`], calling `observe` after every step.
    pub fn run(&mut self, mut observe: impl FnMut(&Runner)) {
        while !self.finished() {
            self.step();
            observe(self);
        }
    }
}
