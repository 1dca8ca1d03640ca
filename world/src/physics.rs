//! How bodies move: a commanded velocity becomes an acceleration-limited one, positions
//! integrate, movers follow their waypoints. Pure functions of plain data.

use glam::Vec2;

use crate::scenario::{Motion, Mover};

/// The velocity a robot reaches in one step of `dt` toward `commanded`, changing by at most
/// `max_accel * dt`; an infinite `max_accel` reaches it at once (RVO2's update).
pub fn limit_acceleration(current: Vec2, commanded: Vec2, max_accel: f32, dt: f32) -> Vec2 {
    if max_accel == f32::INFINITY {
        return commanded;
    }
    let change = commanded - current;
    let max_change = max_accel * dt;
    let length_sq = change.length_squared();
    if length_sq <= max_change * max_change {
        commanded
    } else {
        current + change * (max_change / length_sq.sqrt())
    }
}

/// How far past its speed limit a commanded velocity may be and still be taken as it is, as a
/// fraction of the limit: ORCA's projections onto the speed circle round by a few ulps.
pub const SPEED_LIMIT_TOLERANCE: f32 = 1e-4;

/// What the world makes of a commanded velocity: whatever it is told, a robot stays within its
/// physics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Admitted {
    /// Within the speed limit (or past it by rounding only): acted on as it is.
    AsCommanded(Vec2),
    /// Past the speed limit: cut to it, in the same direction.
    Clamped(Vec2),
    /// Not a finite vector: not acted on at all.
    Refused,
}

/// Admits `commanded` for a robot whose speed limit is `max_speed`.
pub fn admit_velocity(commanded: Vec2, max_speed: f32) -> Admitted {
    if !commanded.is_finite() {
        return Admitted::Refused;
    }
    // Clearly within the limit, as nearly every command is: f32 suffices (its length squared
    // errs by a few ulps, far less than the margin). Borderline and larger ones are judged below.
    let limit = max_speed * (1.0 + SPEED_LIMIT_TOLERANCE);
    if commanded.length_squared() <= limit * limit * (1.0 - 1e-5) {
        return Admitted::AsCommanded(commanded);
    }
    // In f64: the length of a finite f32 vector may overflow f32.
    let speed = f64::from(commanded.x).hypot(f64::from(commanded.y));
    if speed <= f64::from(max_speed) * f64::from(1.0 + SPEED_LIMIT_TOLERANCE) {
        Admitted::AsCommanded(commanded)
    } else {
        let scale = f64::from(max_speed) / speed;
        Admitted::Clamped(Vec2::new(
            (f64::from(commanded.x) * scale) as f32,
            (f64::from(commanded.y) * scale) as f32,
        ))
    }
}

/// A robot's position and velocity.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Body {
    /// Position (m).
    pub position: Vec2,
    /// Velocity (m/s).
    pub velocity: Vec2,
}

/// One step of a robot: limit the change of velocity, then move with the new velocity.
pub fn step_body(body: Body, commanded: Vec2, max_accel: f32, dt: f32) -> Body {
    let velocity = limit_acceleration(body.velocity, commanded, max_accel, dt);
    Body {
        position: body.position + velocity * dt,
        velocity,
    }
}

/// Where a mover is after travelling `distance` along its path, and its velocity there.
/// The path is the waypoints in order, closed for [`Motion::Loop`], and walked back for
/// [`Motion::BackAndForth`] and [`Motion::Walk`] (whose waypoints are its planned route). Distance is kept in f64 so that long runs do not drift.
pub fn mover_pose(mover: &Mover, distance: f64) -> Body {
    let points = &mover.waypoints;
    let segments = || {
        let count = points.len();
        let forward = (0..count.saturating_sub(1)).map(move |i| (points[i], points[i + 1]));
        let closing = (mover.motion == Motion::Loop && count > 1).then(|| (points[count - 1], points[0]));
        let back = matches!(mover.motion, Motion::BackAndForth | Motion::Walk)
            .then(|| {
                (0..count.saturating_sub(1))
                    .rev()
                    .map(move |i| (points[i + 1], points[i]))
            })
            .into_iter()
            .flatten();
        forward.chain(closing).chain(back)
    };
    let total: f64 = segments().map(|(a, b)| f64::from(a.distance(b))).sum();
    if points.len() < 2 || total <= 0.0 || !distance.is_finite() {
        return Body {
            position: points[0],
            velocity: Vec2::ZERO,
        };
    }
    let mut remaining = distance.rem_euclid(total);
    for (a, b) in segments() {
        let length = f64::from(a.distance(b));
        if length <= 0.0 {
            continue;
        }
        if remaining < length {
            let direction = (b - a) / length as f32;
            return Body {
                position: a + direction * remaining as f32,
                velocity: direction * mover.speed,
            };
        }
        remaining -= length;
    }
    // Rounding left us at the very end of the path: that is its start.
    let (a, b) = segments().next().unwrap_or((points[0], points[0]));
    Body {
        position: a,
        velocity: (b - a).normalize_or_zero() * mover.speed,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::MoverShape;

    #[test]
    fn acceleration_is_limited() {
        let v = limit_acceleration(Vec2::ZERO, Vec2::new(10.0, 0.0), 20.0, 0.1);
        assert_eq!(v, Vec2::new(2.0, 0.0));
    }

    #[test]
    fn small_change_is_reached() {
        let v = limit_acceleration(Vec2::new(1.0, 0.0), Vec2::new(1.5, 0.0), 20.0, 0.1);
        assert_eq!(v, Vec2::new(1.5, 0.0));
    }

    #[test]
    fn infinite_acceleration_is_instant() {
        let body = step_body(Body::default(), Vec2::new(3.0, 4.0), f32::INFINITY, 0.25);
        assert_eq!(body.velocity, Vec2::new(3.0, 4.0));
        assert_eq!(body.position, Vec2::new(0.75, 1.0));
    }

    fn mover(motion: Motion) -> Mover {
        Mover {
            shape: MoverShape::Disc(1.0),
            waypoints: vec![Vec2::ZERO, Vec2::new(10.0, 0.0), Vec2::new(10.0, 10.0)],
            speed: 2.0,
            motion,
        }
    }

    #[test]
    fn back_and_forth_turns_at_the_end() {
        let m = mover(Motion::BackAndForth);
        assert_eq!(mover_pose(&m, 15.0).position, Vec2::new(10.0, 5.0));
        let back = mover_pose(&m, 25.0);
        assert_eq!(back.position, Vec2::new(10.0, 5.0));
        assert_eq!(back.velocity, Vec2::new(0.0, -2.0));
        assert_eq!(mover_pose(&m, 40.0).position, Vec2::ZERO);
    }

    #[test]
    fn loop_closes_the_path() {
        let m = mover(Motion::Loop);
        let closing = mover_pose(&m, 25.0);
        assert!((closing.velocity - Vec2::new(-2.0, -2.0) / 2f32.sqrt()).length() < 1e-6);
    }

    #[test]
    fn single_waypoint_stands_still() {
        let mut m = mover(Motion::Loop);
        m.waypoints.truncate(1);
        assert_eq!(
            mover_pose(&m, 7.0),
            Body {
                position: Vec2::ZERO,
                velocity: Vec2::ZERO
            }
        );
    }

    #[test]
    fn a_command_past_the_speed_limit_is_clamped_to_it() {
        let Admitted::Clamped(velocity) = admit_velocity(Vec2::new(1000.0, 0.0), 10.0) else {
            panic!("not clamped");
        };
        assert_eq!(velocity, Vec2::new(10.0, 0.0));
        // Rounding past the limit is taken as it is, so that ORCA's own choices pass unchanged.
        let rounded = Vec2::new(10.0 * (1.0 + 1e-6), 0.0);
        assert_eq!(admit_velocity(rounded, 10.0), Admitted::AsCommanded(rounded));
        assert_eq!(
            admit_velocity(Vec2::new(3.0, 4.0), 5.0),
            Admitted::AsCommanded(Vec2::new(3.0, 4.0))
        );
        // Its length overflows f32: still cut to the limit, in its direction.
        assert_eq!(
            admit_velocity(Vec2::new(3e38, 0.0), 10.0),
            Admitted::Clamped(Vec2::new(10.0, 0.0))
        );
    }

    #[test]
    fn the_quick_test_agrees_with_the_exact_one_at_the_limit() {
        // Sweep lengths across the limit (and its tolerance): the f32 shortcut never admits
        // what the exact f64 judgement would cut.
        for max_speed in [0.5_f32, 2.0, 10.0, 30.0, 1e6] {
            for step in -2000..=2000 {
                let length = max_speed * (1.0 + step as f32 * 1e-7);
                for angle in [0.0_f32, 0.3, 1.1, 2.9] {
                    let commanded = Vec2::from_angle(angle) * length;
                    let exact = f64::from(commanded.x).hypot(f64::from(commanded.y))
                        <= f64::from(max_speed) * f64::from(1.0 + SPEED_LIMIT_TOLERANCE);
                    let admitted = matches!(admit_velocity(commanded, max_speed), Admitted::AsCommanded(_));
                    assert_eq!(admitted, exact, "{commanded} against {max_speed}");
                }
            }
        }
    }

    #[test]
    fn a_non_finite_command_is_refused() {
        for bad in [
            Vec2::new(f32::NAN, 0.0),
            Vec2::new(0.0, f32::INFINITY),
            Vec2::new(f32::NEG_INFINITY, 1.0),
        ] {
            assert_eq!(admit_velocity(bad, 10.0), Admitted::Refused);
        }
    }
}
