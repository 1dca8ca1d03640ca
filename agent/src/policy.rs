//! Policies: what a robot makes of its neighbours before ORCA decides. `orca` takes each
//! neighbour as it is, with the reciprocal half of the avoidance; `orca-fl` (the paper's
//! Algorithm 2) asks FLC1 for the robot's share of the avoidance and FLC2 for the neighbour's
//! predicted velocity. Pure: plain values in, shaped neighbours out.

use glam::Vec2;
use world::scenario::{Fuzzy, FuzzyNeighbors, Inputs, Prediction, Scaling, Shares};

use std::cell::RefCell;

use crate::fuzzy::{CompiledFis, Fis, Resolution, Scratch};
use crate::orca::{Neighbor, Robot};

/// What the robot knows of a robot's motion beyond its state: its acceleration (from its
/// estimator, or from consecutive broadcasts), its limits, and how crowded it is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion {
    /// Its acceleration (m/s²).
    pub acceleration: Vec2,
    /// Its speed limit (m/s).
    pub max_speed: f32,
    /// Its acceleration limit (m/s²; infinite: none).
    pub max_accel: f32,
    /// Robots within its `neighbor_dist` (the reciprocal FLC2's density input).
    pub density: usize,
    /// Standard deviation of its position as known (m); 0 when sensing is ideal.
    pub position_sigma: f32,
}

impl Default for Motion {
    fn default() -> Self {
        Self::accelerating(Vec2::ZERO)
    }
}

impl Motion {
    /// A robot of unknown limits accelerating at `acceleration`.
    pub fn accelerating(acceleration: Vec2) -> Self {
        Self {
            acceleration,
            max_speed: f32::INFINITY,
            max_accel: f32::INFINITY,
            density: 0,
            position_sigma: 0.0,
        }
    }
}

/// The velocity a robot can reach toward `target` within `lead` seconds: moved by at most
/// `max_accel * lead`, no faster than `max_speed`.
pub fn reachable_velocity(velocity: Vec2, target: Vec2, max_speed: f32, max_accel: f32, lead: f32) -> Vec2 {
    let change = target - velocity;
    let most = max_accel * lead;
    let moved = if most.is_finite() && change.length() > most {
        velocity + change.normalize_or_zero() * most
    } else {
        target
    };
    moved.clamp_length_max(max_speed)
}

/// A controller that does not have 3 inputs and 1 output.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ShapeError {
    /// Which one.
    pub controller: &'static str,
    /// Its inputs.
    pub inputs: usize,
    /// Its outputs.
    pub outputs: usize,
}

impl std::fmt::Display for ShapeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} must have 3 inputs and 1 output, has {} and {}",
            self.controller, self.inputs, self.outputs
        )
    }
}

impl std::error::Error for ShapeError {}

/// ORCA-FL: ORCA with fuzzy responsibility and prediction.
#[derive(Clone, Debug)]
pub struct OrcaFl {
    flc1: CompiledFis,
    flc2: CompiledFis,
    /// The universes of FLC1's and FLC2's inputs, for clamped scaling.
    flc1_ranges: [[f64; 2]; 3],
    flc2_ranges: [[f64; 2]; 3],
    settings: Fuzzy,
    sensor_range: f32,
    /// Reused by every evaluation, so that deciding allocates nothing.
    scratch: RefCell<(Scratch, Vec<f64>)>,
    /// While learning: the firing of the decision under way (see [`OrcaFl::take_firing`]).
    firing: Option<RefCell<Recorded>>,
    /// Whether the evaluations under way are credited to the rules (see
    /// [`OrcaFl::uncredited`]).
    crediting: std::cell::Cell<bool>,
}

/// The rules' firing summed over a decision's evaluations, per controller, and how many
/// evaluations each had.
#[derive(Clone, Debug, Default)]
struct Recorded {
    shares: [Vec<f64>; 2],
    evaluations: [usize; 2],
}

/// Which of ORCA-FL's controllers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Controller {
    Flc1 = 0,
    Flc2 = 1,
}

/// The controllers' fallback when an input is unusable or no rule fires at all: ORCA's
/// half and the velocity as known.
const ORCA_DEFAULTS: (f32, f32) = (0.5, 1.0);

impl OrcaFl {
    /// ORCA-FL with these controllers (see [`crate::controllers`] to load them);
    /// `sensor_range` scales the distance input.
    pub fn new(flc1: Fis, flc2: Fis, settings: &Fuzzy, sensor_range: f32) -> Result<Self, ShapeError> {
        for (controller, fis) in [("FLC1", &flc1), ("FLC2", &flc2)] {
            if fis.inputs.len() != 3 || fis.outputs.len() != 1 {
                return Err(ShapeError {
                    controller,
                    inputs: fis.inputs.len(),
                    outputs: fis.outputs.len(),
                });
            }
        }
        let ranges = |fis: &Fis| [fis.inputs[0].range, fis.inputs[1].range, fis.inputs[2].range];
        Ok(Self {
            flc1_ranges: ranges(&flc1),
            flc2_ranges: ranges(&flc2),
            flc1: CompiledFis::new(&flc1),
            flc2: CompiledFis::new(&flc2),
            settings: settings.clone(),
            sensor_range,
            scratch: RefCell::default(),
            firing: None,
            crediting: std::cell::Cell::new(true),
        })
    }

    /// Per controller (FLC1, FLC2): its rules and its output's terms, what a learner's table
    /// must be made for.
    pub fn rule_shape(&self) -> [(usize, usize); 2] {
        [
            (self.flc1.rule_count(), self.flc1.output_terms(0)),
            (self.flc2.rule_count(), self.flc2.output_terms(0)),
        ]
    }

    /// Records from now on how the rules fire (for [`crate::learning`]).
    pub fn record_firing(&mut self) {
        let recorded = Recorded {
            shares: [vec![0.0; self.flc1.rule_count()], vec![0.0; self.flc2.rule_count()]],
            evaluations: [0; 2],
        };
        self.firing = Some(RefCell::new(recorded));
    }

    /// How the rules fired since the last call (each rule's share of each evaluation's firing,
    /// averaged over the evaluations), if recording.
    pub fn take_firing(&self) -> Option<crate::learning::Firing> {
        let mut recorded = self.firing.as_ref()?.borrow_mut();
        let Recorded { shares, evaluations } = &mut *recorded;
        let mut averaged = [Vec::new(), Vec::new()];
        for ((shares, &evaluations), averaged) in shares.iter_mut().zip(evaluations.iter()).zip(&mut averaged) {
            if evaluations > 0 {
                averaged.extend(shares.iter().map(|share| share / evaluations as f64));
            }
            shares.fill(0.0);
        }
        *evaluations = [0; 2];
        let [flc1, flc2] = averaged;
        Some(crate::learning::Firing { flc1, flc2 })
    }

    /// `evaluate` without crediting its firing to the rules: an evaluation whose output is
    /// subtracted (the neighbour's share as the robot reckons it, a prediction's steady part)
    /// acts against its rules' consequents, and a learner would credit them the wrong way.
    fn uncredited<T>(&self, evaluate: impl FnOnce() -> T) -> T {
        let was = self.crediting.replace(false);
        let value = evaluate();
        self.crediting.set(was);
        value
    }

    /// Makes each rule's consequent the one given (1-based terms, in rule order), FLC1's and
    /// FLC2's, as a learner picks them.
    pub fn set_consequents(&mut self, flc1: &[i32], flc2: &[i32]) {
        self.flc1.set_consequents(0, flc1);
        self.flc2.set_consequents(0, flc2);
    }

    /// The settings it runs with.
    pub fn settings(&self) -> &Fuzzy {
        &self.settings
    }

    /// The speed and acceleration inputs of a robot moving at `velocity` and accelerating at
    /// `acceleration`, scaled by its limits (relative inputs) or the fixed references.
    fn motion_inputs(&self, velocity: Vec2, acceleration: Vec2, max_speed: f32, max_accel: f32, dt: f32) -> (f64, f64) {
        let s = &self.settings;
        let speed_value = velocity.length();
        // Acceleration along the robot's motion: speeding up is positive.
        let along = if speed_value > 1e-6 {
            acceleration.dot(velocity / speed_value)
        } else {
            acceleration.length()
        };
        let (speed_reference, accel_reference) = match s.inputs {
            Inputs::Relative => (
                max_speed,
                if max_accel.is_finite() {
                    max_accel
                } else {
                    max_speed / dt
                },
            ),
            Inputs::Absolute => (s.absolute_speed, s.absolute_accel),
        };
        (
            f64::from(speed_value / speed_reference * s.speed_at_limit),
            f64::from(along / accel_reference * s.accel_at_limit),
        )
    }

    /// Evaluates one controller's only output; `None` when an input is unusable.
    fn run(&self, controller: Controller, mut inputs: [f64; 3]) -> Option<f32> {
        let (fis, ranges) = match controller {
            Controller::Flc1 => (&self.flc1, &self.flc1_ranges),
            Controller::Flc2 => (&self.flc2, &self.flc2_ranges),
        };
        if !inputs.iter().all(|x| x.is_finite()) {
            return None;
        }
        if self.settings.scaling == Scaling::Clamped {
            for (input, [low, high]) in inputs.iter_mut().zip(ranges) {
                *input = input.clamp(*low, *high);
            }
        }
        let mut guard = self.scratch.borrow_mut();
        let (scratch, outputs) = &mut *guard;
        fis.evaluate_with(&inputs, Resolution::Exact, scratch, outputs).ok()?;
        if let Some(firing) = self.firing.as_ref().filter(|_| self.crediting.get()) {
            let total: f64 = scratch.fired().iter().map(|&(_, strength)| strength).sum();
            if total > 0.0 {
                let mut firing = firing.borrow_mut();
                let index = controller as usize;
                firing.evaluations[index] += 1;
                for &(rule, strength) in scratch.fired() {
                    if let Some(share) = firing.shares[index].get_mut(rule) {
                        *share += strength / total;
                    }
                }
            }
        }
        Some(outputs[0] as f32)
    }

    /// FLC1: the share of the avoidance that a robot `gap` metres (between surfaces) from
    /// another one moving as given should take.
    fn flc1(&self, gap: f32, velocity: Vec2, acceleration: Vec2, max_speed: f32, max_accel: f32, dt: f32) -> f32 {
        let distance = f64::from(gap.max(0.0) / self.sensor_range * self.settings.distance_at_range);
        let (speed, accel) = self.motion_inputs(velocity, acceleration, max_speed, max_accel, dt);
        self.run(Controller::Flc1, [distance, speed, accel])
            .filter(|share| share.is_finite())
            .map_or(ORCA_DEFAULTS.0, |share| share.clamp(0.0, 1.0))
    }

    /// FLC2: the factor on the velocity of a robot moving as given, `density` robots around.
    fn flc2(&self, velocity: Vec2, acceleration: Vec2, max_speed: f32, max_accel: f32, dt: f32, density: usize) -> f32 {
        let (speed, accel) = self.motion_inputs(velocity, acceleration, max_speed, max_accel, dt);
        let density = density as f64 * f64::from(self.settings.density_per_neighbor);
        self.run(Controller::Flc2, [speed, density, accel])
            .filter(|factor| factor.is_finite())
            .map_or(ORCA_DEFAULTS.1, |factor| factor.max(0.0))
    }

    /// The velocity FLC2 says a robot moving as given will have, as far as it can reach it
    /// within `lead`: its velocity moved by what FLC2 makes of its acceleration, i.e. by the
    /// factor at that acceleration less the factor at none. Our FLC2's rules scale a slow
    /// robot down even when it holds its speed; taken as it is, that bias, applied by every
    /// robot to itself and its neighbours alike, slowed a crossing into a deadlock.
    #[allow(clippy::too_many_arguments)]
    fn predict(
        &self,
        velocity: Vec2,
        acceleration: Vec2,
        max_speed: f32,
        max_accel: f32,
        dt: f32,
        lead: f32,
        density: usize,
    ) -> Vec2 {
        let factor = self.flc2(velocity, acceleration, max_speed, max_accel, dt, density);
        let steady = self.uncredited(|| self.flc2(velocity, Vec2::ZERO, max_speed, max_accel, dt, density));
        let target = velocity * (1.0 + factor - steady);
        reachable_velocity(velocity, target, max_speed, max_accel, lead)
    }

    /// FLC1 and FLC2 for one neighbour as the paper reads them: (responsibility, factor on
    /// its velocity), the neighbour's speed and acceleration scaled by the deciding robot's
    /// limits. `max_accel` is the robot's limit (infinite: `max_speed / dt` is the scale).
    pub fn evaluate(
        &self,
        robot: &Robot,
        max_accel: f32,
        dt: f32,
        neighbor: &Neighbor,
        motion: Motion,
        density: usize,
    ) -> (f32, f32) {
        let Some(gap) = surface_gap(robot, neighbor) else {
            return ORCA_DEFAULTS;
        };
        (
            self.flc1(
                gap,
                neighbor.velocity,
                motion.acceleration,
                robot.max_speed,
                max_accel,
                dt,
            ),
            self.flc2(
                neighbor.velocity,
                motion.acceleration,
                robot.max_speed,
                max_accel,
                dt,
                density,
            ),
        )
    }

    /// Shapes the neighbours (`neighbors[..robots]` are robots, nearest first, with `motions`
    /// parallel to them; the rest are movers): each robot's share from FLC1 and its predicted
    /// velocity from FLC2, for the nearest only or for all, as the settings say; the movers
    /// too when the settings say so. `own` is the deciding robot's motion as its neighbours
    /// see it (for reciprocal shares and predictions); `lead` how far ahead a prediction
    /// reaches (s): one step plus the medium's delay.
    #[allow(clippy::too_many_arguments)]
    pub fn shape(
        &self,
        robot: &Robot,
        own: &Motion,
        dt: f32,
        lead: f32,
        neighbors: &mut [Neighbor],
        robots: usize,
        motions: &[Motion],
    ) {
        let s = &self.settings;
        let count = match s.neighbors {
            FuzzyNeighbors::Nearest => robots.min(1),
            FuzzyNeighbors::All => robots,
        };
        // The deciding robot as its neighbours predict it, the same for every pair.
        let own_predicted = (s.prediction == Prediction::Reachable).then(|| {
            self.predict(
                robot.velocity,
                own.acceleration,
                own.max_speed,
                own.max_accel,
                dt,
                lead,
                own.density,
            )
        });
        for (neighbor, motion) in neighbors[..count].iter_mut().zip(motions) {
            let Some(gap) = surface_gap(robot, neighbor) else {
                continue;
            };
            // The paper's inputs scale by the deciding robot's limits; the reciprocal ones by
            // each robot's own, so that both robots of a pair compute the same numbers.
            let (max_speed, max_accel, density) = match (s.shares, s.prediction) {
                (Shares::Paper, Prediction::Paper) => (robot.max_speed, own.max_accel, robots),
                _ => (motion.max_speed, motion.max_accel, motion.density),
            };
            neighbor.responsibility = match s.shares {
                Shares::Paper => self.flc1(
                    gap,
                    neighbor.velocity,
                    motion.acceleration,
                    robot.max_speed,
                    own.max_accel,
                    dt,
                ),
                Shares::Half => 0.5,
                Shares::Reciprocal => {
                    let mine = self.flc1(gap, neighbor.velocity, motion.acceleration, max_speed, max_accel, dt);
                    let theirs = self.uncredited(|| {
                        self.flc1(gap, robot.velocity, own.acceleration, own.max_speed, own.max_accel, dt)
                    });
                    0.5 + 0.5 * (mine - theirs)
                }
            };
            match s.prediction {
                Prediction::Paper => {
                    let factor = self.flc2(
                        neighbor.velocity,
                        motion.acceleration,
                        robot.max_speed,
                        own.max_accel,
                        dt,
                        robots,
                    );
                    neighbor.predicted_velocity = Some(neighbor.velocity * factor);
                }
                Prediction::Reachable => {
                    neighbor.predicted_velocity = Some(self.predict(
                        neighbor.velocity,
                        motion.acceleration,
                        max_speed,
                        max_accel,
                        dt,
                        lead,
                        density,
                    ));
                    neighbor.own_velocity = own_predicted;
                }
                Prediction::Off => {}
            }
        }
        if s.movers {
            // A mover does not avoid: its share as the paper's FLC1 says (no reciprocity to
            // keep), its velocity predicted with the deciding robot's limits (a mover's are
            // unknown).
            for mover in &mut neighbors[robots..] {
                let Some(gap) = surface_gap(robot, mover) else {
                    continue;
                };
                mover.responsibility = match s.shares {
                    Shares::Half => mover.responsibility,
                    _ => self.flc1(gap, mover.velocity, Vec2::ZERO, robot.max_speed, own.max_accel, dt),
                };
                mover.predicted_velocity = match s.prediction {
                    Prediction::Paper => Some(
                        mover.velocity
                            * self.flc2(mover.velocity, Vec2::ZERO, robot.max_speed, own.max_accel, dt, robots),
                    ),
                    // A mover's acceleration is not estimated: it holds its velocity.
                    Prediction::Reachable => Some(mover.velocity),
                    Prediction::Off => None,
                };
            }
        }
    }
}

/// The distance between the robot's disc and the neighbour's (m); `None` when not finite.
fn surface_gap(robot: &Robot, neighbor: &Neighbor) -> Option<f32> {
    let gap = neighbor.position.distance(robot.position) - robot.radius - neighbor.radius;
    gap.is_finite().then_some(gap)
}

/// The decision rule a robot runs.
#[derive(Clone, Debug, Default)]
#[expect(
    clippy::large_enum_variant,
    reason = "one per robot, made once: a box would buy nothing"
)]
pub enum Policy {
    /// ORCA as RVO2: reciprocal halves, velocities as known.
    #[default]
    Orca,
    /// ORCA-FL.
    OrcaFl(OrcaFl),
    /// A method ORCA is compared with (VO, RVO, HRVO, DWA).
    Baseline(crate::baselines::Baseline),
}

/// The baseline `algorithm` names, if it names one.
pub fn baseline(algorithm: world::scenario::Algorithm) -> Option<crate::baselines::Baseline> {
    use crate::baselines::Baseline;
    use world::scenario::Algorithm;
    match algorithm {
        Algorithm::Vo => Some(Baseline::Vo),
        Algorithm::Rvo => Some(Baseline::Rvo),
        Algorithm::Hrvo => Some(Baseline::Hrvo),
        Algorithm::Dwa => Some(Baseline::Dwa),
        Algorithm::Orca | Algorithm::OrcaFl | Algorithm::OrcaRobust | Algorithm::OrcaFlRobust => None,
    }
}
