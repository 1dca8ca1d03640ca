//! Policies: what a robot makes of its neighbours before ORCA decides. `orca` takes each
//! neighbour as it is, with the reciprocal half of the avoidance; `orca-fl` (the paper's
//! Algorithm 2) asks FLC1 for the robot's share of the avoidance and FLC2 for the neighbour's
//! predicted velocity. Pure: plain values in, shaped neighbours out.

use glam::Vec2;
use world::scenario::{Fuzzy, FuzzyNeighbors};

use std::cell::RefCell;

use crate::fuzzy::{CompiledFis, Fis, Resolution, Scratch};
use crate::orca::{Neighbor, Robot};

/// What the robot knows of a neighbour's motion beyond its state (from its estimator).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Motion {
    /// Its acceleration (m/s²).
    pub acceleration: Vec2,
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
    settings: Fuzzy,
    sensor_range: f32,
    /// Reused by every evaluation, so that deciding allocates nothing.
    scratch: RefCell<(Scratch, Vec<f64>)>,
}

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
        Ok(Self {
            flc1: CompiledFis::new(&flc1),
            flc2: CompiledFis::new(&flc2),
            settings: settings.clone(),
            sensor_range,
            scratch: RefCell::default(),
        })
    }

    /// FLC1 and FLC2 for one neighbour: (responsibility, factor on its velocity).
    /// `max_accel` is the robot's limit (infinite: `max_speed / dt` is used as the scale).
    pub fn evaluate(
        &self,
        robot: &Robot,
        max_accel: f32,
        dt: f32,
        neighbor: &Neighbor,
        motion: Motion,
        density: usize,
    ) -> (f32, f32) {
        let s = &self.settings;
        let gap = (neighbor.position.distance(robot.position) - robot.radius - neighbor.radius).max(0.0);
        let distance = f64::from(gap / self.sensor_range * s.distance_at_range);
        let speed_value = neighbor.velocity.length();
        let speed = f64::from(speed_value / robot.max_speed * s.speed_at_limit);
        // Acceleration along the neighbour's motion: speeding up is positive.
        let along = if speed_value > 1e-6 {
            motion.acceleration.dot(neighbor.velocity / speed_value)
        } else {
            motion.acceleration.length()
        };
        let accel_limit = if max_accel.is_finite() { max_accel } else { robot.max_speed / dt };
        let acceleration = f64::from(along / accel_limit * s.accel_at_limit);
        let density = density as f64 * f64::from(s.density_per_neighbor);
        let inputs_ok = [distance, speed, acceleration, density].iter().all(|x| x.is_finite());
        if !inputs_ok {
            // Unusable inputs: ORCA's defaults.
            return (0.5, 1.0);
        }
        let mut guard = self.scratch.borrow_mut();
        let (scratch, outputs) = &mut *guard;
        let Ok(()) = self.flc1.evaluate_with(&[distance, speed, acceleration], Resolution::Exact, scratch, outputs) else {
            return (0.5, 1.0);
        };
        let responsibility = (outputs[0] as f32).clamp(0.0, 1.0);
        let Ok(()) = self.flc2.evaluate_with(&[speed, density, acceleration], Resolution::Exact, scratch, outputs) else {
            return (0.5, 1.0);
        };
        (responsibility, (outputs[0] as f32).max(0.0))
    }

    /// Shapes the robot neighbours (`neighbors[..robots]`, nearest first; the rest, movers,
    /// keep taking the whole avoidance on the robot): responsibility from FLC1, predicted
    /// velocity from FLC2, for the nearest only or for all, as the settings say. `motions`
    /// is parallel to the robot neighbours.
    #[allow(clippy::too_many_arguments)]
    pub fn shape(
        &self,
        robot: &Robot,
        max_accel: f32,
        dt: f32,
        neighbors: &mut [Neighbor],
        robots: usize,
        motions: &[Motion],
    ) {
        let density = robots;
        let count = match self.settings.neighbors {
            FuzzyNeighbors::Nearest => robots.min(1),
            FuzzyNeighbors::All => robots,
        };
        for (neighbor, &motion) in neighbors[..count].iter_mut().zip(motions) {
            let (responsibility, factor) = self.evaluate(robot, max_accel, dt, neighbor, motion, density);
            neighbor.responsibility = responsibility;
            neighbor.predicted_velocity = Some(neighbor.velocity * factor);
        }
    }
}

/// The decision rule a robot runs.
#[derive(Clone, Debug, Default)]
pub enum Policy {
    /// ORCA as RVO2: reciprocal halves, velocities as known.
    #[default]
    Orca,
    /// ORCA-FL.
    OrcaFl(OrcaFl),
}
