//! The preferred velocity: straight at the goal, as fast as allowed, slowing down in time for
//! the acceleration limit to stop the robot there, and never overshooting it within one step.

use glam::Vec2;
use world::scenario::GoalApproach;

/// The highest speed from which a robot that loses at most `max_accel * dt` of speed per step,
/// and moves each step with its new velocity, stops within `distance`, give or take
/// `max_accel dt² / 8` (the last step's share of a whole `max_accel dt`). Driven by
/// [`preferred_velocity`], which also caps the speed at `distance / dt`, it stops on the goal.
///
/// Braking from `v` covers about `v² / (2 a)` plus half a step at `v` (the step is taken at
/// the speed already reached): solving `distance = v² / (2 a) + v dt / 2` for `v`.
pub fn stopping_speed(distance: f32, max_accel: f32, dt: f32) -> f32 {
    if max_accel == f32::INFINITY {
        return f32::INFINITY;
    }
    let half_step = 0.5 * max_accel * dt;
    ((half_step * half_step + 2.0 * max_accel * distance).sqrt() - half_step).max(0.0)
}

/// Direction `goal - position`; speed `pref_speed`, at most `|goal - position| / dt` and, when
/// braking, at most the [`stopping_speed`].
pub fn preferred_velocity(
    position: Vec2,
    goal: Vec2,
    pref_speed: f32,
    max_accel: f32,
    approach: GoalApproach,
    dt: f32,
) -> Vec2 {
    let to_goal = goal - position;
    let distance = to_goal.length();
    if distance <= 0.0 || !distance.is_finite() {
        return Vec2::ZERO;
    }
    let mut speed = pref_speed.min(distance / dt);
    if approach == GoalApproach::Brake {
        speed = speed.min(stopping_speed(distance, max_accel, dt));
    }
    to_goal * (speed / distance)
}

#[cfg(test)]
mod tests {
    use super::*;
    use world::physics::{Body, step_body};

    const INSTANT: f32 = f32::INFINITY;

    #[test]
    fn full_speed_when_far() {
        let v = preferred_velocity(
            Vec2::ZERO,
            Vec2::new(30.0, 40.0),
            2.0,
            INSTANT,
            GoalApproach::Brake,
            0.25,
        );
        assert!((v - Vec2::new(1.2, 1.6)).length() < 1e-6);
    }

    #[test]
    fn does_not_overshoot_when_near() {
        let v = preferred_velocity(Vec2::ZERO, Vec2::new(0.1, 0.0), 2.0, INSTANT, GoalApproach::Rvo2, 0.25);
        assert!((v - Vec2::new(0.4, 0.0)).length() < 1e-6);
    }

    #[test]
    fn zero_at_goal() {
        assert_eq!(
            preferred_velocity(Vec2::ONE, Vec2::ONE, 2.0, 20.0, GoalApproach::Brake, 0.25),
            Vec2::ZERO
        );
    }

    /// The farthest a robot driven by its preferred velocity gets past its goal, and where it
    /// ends after `steps`.
    fn approach_goal(approach: GoalApproach, speed: f32, steps: usize) -> (f32, f32) {
        let (max_accel, dt, goal) = (20.0, 0.1, Vec2::new(100.0, 0.0));
        let mut body = Body::default();
        let mut overshoot: f32 = 0.0;
        for _ in 0..steps {
            let preferred = preferred_velocity(body.position, goal, speed, max_accel, approach, dt);
            body = step_body(body, preferred, max_accel, dt);
            overshoot = overshoot.max(body.position.x - goal.x);
        }
        (overshoot, body.position.distance(goal))
    }

    #[test]
    fn braking_stops_at_the_goal_at_every_paper_speed() {
        for speed in [10.0, 20.0, 30.0] {
            let (overshoot, left) = approach_goal(GoalApproach::Brake, speed, 400);
            // Within the a dt² / 8 that whole steps of speed change leave (2.5 cm here).
            assert!(overshoot < 0.026, "{speed} m/s: {overshoot} m past the goal");
            assert!(left < 1e-3, "{speed} m/s: ended {left} m from the goal");
        }
    }

    #[test]
    fn rvo2_approach_overshoots_with_an_acceleration_limit() {
        // Stopping from 30 m/s at 20 m/s² takes 22.5 m: RVO2's rule leaves that too late.
        let (overshoot, _) = approach_goal(GoalApproach::Rvo2, 30.0, 400);
        assert!(overshoot > 10.0, "only {overshoot} m past the goal");
    }

    #[test]
    fn stopping_speed_matches_the_stop_it_promises() {
        let (max_accel, dt) = (20.0, 0.1);
        for distance in [0.5_f32, 2.0, 10.0, 50.0] {
            let mut speed = stopping_speed(distance, max_accel, dt);
            let mut travelled = speed * dt;
            while speed > 0.0 {
                speed = (speed - max_accel * dt).max(0.0);
                travelled += speed * dt;
            }
            assert!(
                travelled <= distance + max_accel * dt * dt / 8.0 + 1e-4,
                "{distance} m: stopped after {travelled} m"
            );
        }
        assert_eq!(stopping_speed(3.0, f32::INFINITY, dt), f32::INFINITY);
    }
}
