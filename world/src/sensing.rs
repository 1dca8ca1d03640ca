//! What robots sense, with seeded noise: their own pose, and the moving obstacles and lost
//! robots within sensor range. Pure: the random generator is passed in, and the world draws
//! in a fixed order (robot by robot, tick by tick), so a seed gives the same noise whatever
//! the scheduling of the processes.

use glam::Vec2;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::physics::Body;
use crate::scenario::{Mover, Sensing};

/// How robots sense themselves and the movers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Mode {
    /// A pose from a localisation the world simulates, and the movers in range, with the
    /// scenario's noise.
    #[default]
    Noisy,
    /// The same without noise: every reading is the truth.
    Ideal,
    /// Odometry and a LIDAR scan ([`crate::lidar`]): each robot localises itself against the
    /// map and makes out the movers in its scan; nobody tells it where it is.
    Lidar,
}

impl Mode {
    /// Its name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Noisy => "noisy",
            Mode::Ideal => "ideal",
            Mode::Lidar => "lidar",
        }
    }
}

/// What a robot reads of itself in a tick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Reading {
    /// Its position and velocity as localised ([`Mode::Noisy`], [`Mode::Ideal`]).
    Pose {
        /// Position (m).
        position: Vec2,
        /// Velocity (m/s).
        velocity: Vec2,
    },
    /// Its odometer (where its wheels say it is: its start plus every displacement they
    /// measured, drifting) and a scan, one range per beam from +x counter-clockwise, infinite
    /// for no return ([`Mode::Lidar`]).
    Scan {
        /// The odometer's reading (m).
        odometer: Vec2,
        /// Each beam's range (m).
        ranges: Vec<f32>,
    },
}

/// One draw of a standard normal (Box-Muller; one value per call keeps the order of draws
/// simple to reason about).
pub fn standard_normal(rng: &mut impl Rng) -> f32 {
    // 1 - u is in (0, 1], so the logarithm is finite.
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random::<f64>();
    ((-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()) as f32
}

/// `value` plus independent normal noise of `sigma` on each axis (`sigma` 0: unchanged,
/// and nothing is drawn).
pub fn perturb(value: Vec2, sigma: f32, rng: &mut impl Rng) -> Vec2 {
    if sigma > 0.0 {
        value + sigma * Vec2::new(standard_normal(rng), standard_normal(rng))
    } else {
        value
    }
}

/// A robot's own pose as its localisation reports it.
pub fn own_pose(truth: Body, sensing: &Sensing, ideal: bool, rng: &mut impl Rng) -> Body {
    if ideal {
        return truth;
    }
    Body {
        position: perturb(truth.position, sensing.position_sigma, rng),
        velocity: perturb(truth.velocity, sensing.velocity_sigma, rng),
    }
}

/// Whether a disc of `radius` at `center` is within sensor range of `position`.
pub fn in_range(position: Vec2, center: Vec2, radius: f32, range: f32) -> bool {
    position.distance(center) - radius <= range
}

/// A mover as sensed by a robot at `position`, or `None` when out of range or the reading
/// dropped out.
pub fn sense_mover(
    position: Vec2,
    mover: &Mover,
    truth: Body,
    sensing: &Sensing,
    ideal: bool,
    rng: &mut impl Rng,
) -> Option<Body> {
    if !in_range(position, truth.position, mover.shape.bounding_radius(), sensing.range) {
        return None;
    }
    if ideal {
        return Some(truth);
    }
    if sensing.dropout > 0.0 && rng.random::<f32>() < sensing.dropout {
        return None;
    }
    Some(Body {
        position: perturb(truth.position, sensing.position_sigma, rng),
        velocity: perturb(truth.velocity, sensing.velocity_sigma, rng),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn same_seed_same_noise() {
        let sensing = Sensing::default();
        let truth = Body {
            position: Vec2::new(1.0, 2.0),
            velocity: Vec2::new(0.5, 0.0),
        };
        let mut a = ChaCha8Rng::seed_from_u64(7);
        let mut b = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..100 {
            assert_eq!(
                own_pose(truth, &sensing, false, &mut a),
                own_pose(truth, &sensing, false, &mut b)
            );
        }
    }

    #[test]
    fn ideal_sensing_is_the_truth() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let truth = Body {
            position: Vec2::new(1.0, 2.0),
            velocity: Vec2::new(0.5, 0.0),
        };
        assert_eq!(own_pose(truth, &Sensing::default(), true, &mut rng), truth);
    }

    #[test]
    fn noise_has_the_sigma_asked() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 20_000;
        let samples: Vec<f32> = (0..n).map(|_| standard_normal(&mut rng)).collect();
        let mean = samples.iter().sum::<f32>() / n as f32;
        let variance = samples.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / n as f32;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((variance - 1.0).abs() < 0.05, "variance {variance}");
    }
}
