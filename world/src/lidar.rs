//! Sensing as a robot has it: a planar LIDAR (rays against the walls, the movers and the other
//! robots, with a range, an angular resolution, noise and dropout) and wheel odometry that
//! drifts. Pure: the random numbers come from the caller's generator.
//!
//! Beams are laid out in the world's frame (beam `k` at `k / beams` of a turn from +x): the
//! robots are discs without a heading, as they are everywhere else here, so a scan needs no
//! compass error; odometry's error is a scale and a slowly wandering bias.

use glam::Vec2;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::sensing::standard_normal;
use crate::walls::Walls;

/// A LIDAR's make.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lidar {
    /// Beams per turn.
    pub beams: u32,
    /// The farthest return (m).
    pub range: f32,
    /// Standard deviation of a return's range (m).
    pub range_sigma: f32,
    /// Probability that a beam returns nothing.
    pub dropout: f32,
}

impl Default for Lidar {
    /// A TurtleBot's order of LIDAR, coarser in angle: 90 beams (4°), 12 m, 2 cm, 2% dropout.
    fn default() -> Self {
        Lidar {
            beams: 90,
            range: 12.0,
            range_sigma: 0.02,
            dropout: 0.02,
        }
    }
}

/// Odometry's error model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OdometryNoise {
    /// Standard deviation of the scale error of every robot's wheels (fixed per robot).
    pub scale_sigma: f32,
    /// Standard deviation of the displacement's white noise in a step, per metre moved in it
    /// (m/m).
    pub step_sigma: f32,
    /// How fast the bias wanders: its standard deviation after one second (m/s).
    pub bias_walk: f32,
}

impl Default for OdometryNoise {
    /// 1% scale, 1 cm per m of travel, a bias wandering 2 mm/s per square-root second: about
    /// 1 to 2 m of drift over 100 m.
    fn default() -> Self {
        OdometryNoise {
            scale_sigma: 0.01,
            step_sigma: 0.01,
            bias_walk: 0.002,
        }
    }
}

/// The unit direction of beam `k` of `beams`.
pub fn beam_direction(k: usize, beams: usize) -> Vec2 {
    Vec2::from_angle(k as f32 * std::f32::consts::TAU / beams as f32)
}

/// The distance along the ray from `origin` in unit `direction` to the nearest of the
/// `walls` and `discs` (centre, radius), if within `range`.
pub fn cast(origin: Vec2, direction: Vec2, range: f32, walls: &Walls, discs: &[(Vec2, f32)]) -> Option<f32> {
    let wall = walls.cast(origin, direction, range);
    let mut nearest = wall.unwrap_or(range);
    let mut hit = wall.is_some();
    for &(centre, radius) in discs {
        let to_centre = centre - origin;
        let along = to_centre.dot(direction);
        let off_sq = to_centre.length_squared() - along * along;
        let inside_sq = radius * radius - off_sq;
        if inside_sq < 0.0 {
            continue;
        }
        let t = along - inside_sq.sqrt();
        if t >= 0.0 && t <= nearest {
            nearest = t;
            hit = true;
        }
    }
    hit.then_some(nearest)
}

/// A scan from `origin`: each beam's range with noise, or infinity for no return (nothing
/// within range, or a dropout).
pub fn scan(origin: Vec2, lidar: &Lidar, walls: &Walls, discs: &[(Vec2, f32)], rng: &mut impl Rng) -> Vec<f32> {
    let beams = lidar.beams as usize;
    (0..beams)
        .map(|k| {
            // Drawn for every beam, in order, so that a seed gives one scan.
            let dropped = rng.random::<f32>() < lidar.dropout;
            let error = lidar.range_sigma * standard_normal(rng);
            match cast(origin, beam_direction(k, beams), lidar.range, walls, discs) {
                Some(distance) if !dropped => (distance + error).max(0.0),
                _ => f32::INFINITY,
            }
        })
        .collect()
}

/// One robot's odometry: its wheels' scale error and the bias that wanders.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Odometry {
    scale: f32,
    bias: Vec2,
}

impl Odometry {
    /// A robot's odometry, its scale error drawn from `rng`.
    pub fn new(noise: &OdometryNoise, rng: &mut impl Rng) -> Odometry {
        let scale = noise.scale_sigma * standard_normal(rng);
        Odometry {
            scale,
            bias: Vec2::ZERO,
        }
    }

    /// What the wheels say the robot moved in a step of `dt` in which it truly moved
    /// `displacement`.
    pub fn measure(&mut self, displacement: Vec2, dt: f32, noise: &OdometryNoise, rng: &mut impl Rng) -> Vec2 {
        let mut normal = |sigma: f32| sigma * standard_normal(rng);
        let walk = noise.bias_walk * dt.sqrt();
        self.bias += Vec2::new(normal(walk), normal(walk));
        let white = noise.step_sigma * displacement.length();
        displacement * (1.0 + self.scale) + self.bias * dt + Vec2::new(normal(white), normal(white))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn rays_stop_at_the_nearest_wall_or_disc() {
        let walls = Walls::new(vec![(Vec2::new(5.0, -1.0), Vec2::new(5.0, 1.0))]);
        let discs = [(Vec2::new(3.0, 0.0), 0.5)];
        assert_eq!(cast(Vec2::ZERO, Vec2::X, 10.0, &walls, &[]), Some(5.0));
        assert_eq!(cast(Vec2::ZERO, Vec2::X, 10.0, &walls, &discs), Some(2.5));
        assert_eq!(cast(Vec2::ZERO, Vec2::X, 4.0, &walls, &[]), None, "beyond range");
        assert_eq!(cast(Vec2::ZERO, -Vec2::X, 10.0, &walls, &discs), None, "behind");
        assert_eq!(
            cast(Vec2::ZERO, Vec2::Y, 10.0, &walls, &discs),
            None,
            "past the wall's end"
        );
    }

    #[test]
    fn a_scan_has_noise_and_dropouts_and_a_seed_repeats_it() {
        let walls = Walls::of(&[vec![
            Vec2::new(-5.0, -5.0),
            Vec2::new(5.0, -5.0),
            Vec2::new(5.0, 5.0),
            Vec2::new(-5.0, 5.0),
        ]]);
        let lidar = Lidar {
            dropout: 0.1,
            ..Lidar::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let first = scan(Vec2::ZERO, &lidar, &walls, &[], &mut rng);
        let mut again = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        assert_eq!(first, scan(Vec2::ZERO, &lidar, &walls, &[], &mut again));
        let dropped = first.iter().filter(|r| r.is_infinite()).count();
        assert!((1..30).contains(&dropped), "{dropped} of 90 dropped");
        // Beam 0 looks along +x at the wall 5 m away.
        let errors: Vec<f32> = first
            .iter()
            .enumerate()
            .filter(|(_, r)| r.is_finite())
            .map(|(k, r)| {
                let d = beam_direction(k, 90);
                let exact = 5.0 / d.x.abs().max(d.y.abs());
                r - exact
            })
            .collect();
        let rms = (errors.iter().map(|e| e * e).sum::<f32>() / errors.len() as f32).sqrt();
        assert!(rms > 0.005 && rms < 0.04, "range noise {rms} m for a sigma of 0.02");
    }

    #[test]
    fn odometry_drifts_but_a_still_robot_barely_moves() {
        let noise = OdometryNoise::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut odometry = Odometry::new(&noise, &mut rng);
        let (mut believed, mut truth) = (Vec2::ZERO, Vec2::ZERO);
        for _ in 0..600 {
            let step = Vec2::new(0.2, 0.0);
            truth += step;
            believed += odometry.measure(step, 0.1, &noise, &mut rng);
        }
        let drift = believed.distance(truth);
        // 120 m in 60 s: drift of tens of centimetres to metres, never zero.
        assert!(drift > 0.05 && drift < 5.0, "{drift} m after 120 m");
    }
}
