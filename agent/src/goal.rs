//! The preferred velocity: straight at the goal, as fast as allowed, without overshooting it
//! within one time step.

use glam::Vec2;

/// Direction `goal - position`, speed `min(pref_speed, |goal - position| / dt)`.
pub fn preferred_velocity(position: Vec2, goal: Vec2, pref_speed: f32, dt: f32) -> Vec2 {
    let to_goal = goal - position;
    let distance = to_goal.length();
    if distance <= 0.0 || !distance.is_finite() {
        return Vec2::ZERO;
    }
    let speed = pref_speed.min(distance / dt);
    to_goal * (speed / distance)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_speed_when_far() {
        let v = preferred_velocity(Vec2::ZERO, Vec2::new(30.0, 40.0), 2.0, 0.25);
        assert!((v - Vec2::new(1.2, 1.6)).length() < 1e-6);
    }

    #[test]
    fn does_not_overshoot_when_near() {
        let v = preferred_velocity(Vec2::ZERO, Vec2::new(0.1, 0.0), 2.0, 0.25);
        assert!((v - Vec2::new(0.4, 0.0)).length() < 1e-6);
    }

    #[test]
    fn zero_at_goal() {
        assert_eq!(preferred_velocity(Vec2::ONE, Vec2::ONE, 2.0, 0.25), Vec2::ZERO);
    }
}
