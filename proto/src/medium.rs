//! The simulated radio: which broadcasts reach which robot. A deterministic rule of the
//! scenario's seed, the tick and the two robots, applied where a robot takes its neighbours'
//! broadcasts in (from a Frame or, with `--medium direct`, from the States it hears), so that
//! relay and direct give the same result on every backend.

use glam::Vec2;
use world::scenario::Medium;

/// Which broadcasts reach a robot: handed to the robot's decision (`Brain`), which asks it of
/// every broadcast it heard. The simulated medium today; a real radio, whose reception is what
/// came, later.
pub trait Radio: Send {
    /// Whether robot `to` at `to_position` receives the broadcast robot `from` sent from
    /// `from_position` at tick `sent`.
    fn receives(&self, sent: u64, from: u32, to: u32, from_position: Vec2, to_position: Vec2) -> bool;
}

/// The scenario's simulated medium (range and loss, see [`receives`]).
#[derive(Clone, Copy, Debug)]
pub struct Simulated {
    /// The medium.
    pub medium: Medium,
    /// The run's seed.
    pub seed: u64,
}

impl Radio for Simulated {
    fn receives(&self, sent: u64, from: u32, to: u32, from_position: Vec2, to_position: Vec2) -> bool {
        receives(&self.medium, self.seed, sent, from, to, from_position, to_position)
    }
}

/// Whether robot `to` at `to_position` receives the broadcast robot `from` sent from
/// `from_position` at tick `sent`: within the medium's range, and not lost (probability
/// `loss`, drawn from a hash of the seed, tick and pair).
pub fn receives(
    medium: &Medium,
    seed: u64,
    sent: u64,
    from: u32,
    to: u32,
    from_position: Vec2,
    to_position: Vec2,
) -> bool {
    if medium.range.is_finite() && from_position.distance_squared(to_position) > medium.range * medium.range {
        return false;
    }
    if medium.loss <= 0.0 {
        return true;
    }
    let draw = mix(seed ^ mix(sent ^ mix((u64::from(from) << 32) | u64::from(to))));
    // The top 24 bits as a uniform number in [0, 1).
    let uniform = (draw >> 40) as f32 / (1u64 << 24) as f32;
    uniform >= medium.loss
}

/// SplitMix64's finaliser: a cheap, well-spread 64-bit hash.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loss_rate_is_the_one_asked() {
        let medium = Medium {
            loss: 0.3,
            ..Medium::default()
        };
        let received = (0..20_000u64)
            .filter(|&tick| receives(&medium, 9, tick, 1, 2, Vec2::ZERO, Vec2::X))
            .count();
        let rate = 1.0 - received as f32 / 20_000.0;
        assert!((rate - 0.3).abs() < 0.02, "loss rate {rate}");
    }

    #[test]
    fn out_of_range_is_not_received() {
        let medium = Medium {
            range: 10.0,
            ..Medium::default()
        };
        assert!(receives(&medium, 1, 1, 0, 1, Vec2::ZERO, Vec2::new(9.0, 0.0)));
        assert!(!receives(&medium, 1, 1, 0, 1, Vec2::ZERO, Vec2::new(11.0, 0.0)));
    }
}
