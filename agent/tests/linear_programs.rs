//! Properties of the linear programs, checked against brute force.

use agent::orca::linear_program::{Disc, Line, Region, linear_program_2, linear_program_2_in, solve};
use glam::Vec2;
use proptest::prelude::*;

const FEASIBILITY: f32 = 1e-4;

fn line_strategy() -> impl Strategy<Value = Line> {
    // Boundaries passing near the speed disc, in every direction.
    (-3.0f32..3.0, -3.0f32..3.0, 0.0f32..std::f32::consts::TAU).prop_map(|(x, y, angle)| Line {
        point: Vec2::new(x, y),
        direction: Vec2::new(angle.cos(), angle.sin()),
    })
}

fn feasible(lines: &[Line], max_speed: f32, v: Vec2, tolerance: f32) -> bool {
    v.length() <= max_speed + tolerance && lines.iter().all(|l| l.violation(v) <= tolerance)
}

/// Every point where the closest feasible point to `target` can lie: the target, its
/// projection on each line and on the circle, the crossings of two lines and of a line with
/// the circle. The best feasible candidate is the true optimum.
fn brute_force_closest(lines: &[Line], max_speed: f32, target: Vec2) -> Option<Vec2> {
    let mut candidates = vec![target];
    if target.length() > 0.0 {
        candidates.push(target.normalize() * max_speed);
    }
    for (i, a) in lines.iter().enumerate() {
        candidates.push(a.point + a.direction * a.direction.dot(target - a.point));
        // Line-circle crossings.
        let b = a.point.dot(a.direction);
        let discriminant = b * b - (a.point.length_squared() - max_speed * max_speed);
        if discriminant >= 0.0 {
            for t in [-b - discriminant.sqrt(), -b + discriminant.sqrt()] {
                candidates.push(a.point + t * a.direction);
            }
        }
        for c in &lines[i + 1..] {
            let denominator = a.direction.perp_dot(c.direction);
            if denominator.abs() > 1e-6 {
                let t = c.direction.perp_dot(a.point - c.point) / denominator;
                candidates.push(a.point + t * a.direction);
            }
        }
    }
    candidates
        .into_iter()
        .filter(|&v| feasible(lines, max_speed, v, 1e-5))
        .min_by(|a, b| a.distance(target).total_cmp(&b.distance(target)))
}

/// Largest violation of the soft lines at `v`, where the hard lines hold within `tolerance`.
fn worst_violation(lines: &[Line], hard: usize, v: Vec2, tolerance: f32) -> Option<f32> {
    if lines[..hard].iter().any(|l| l.violation(v) > tolerance) {
        return None;
    }
    Some(
        lines[hard..]
            .iter()
            .map(|l| l.violation(v))
            .fold(f32::NEG_INFINITY, f32::max),
    )
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 1000,
        max_global_rejects: 100_000,
        ..ProptestConfig::default()
    })]

    /// Where the 2-D program is feasible, its result meets every half-plane and the speed
    /// limit, and no feasible point is closer to the preferred velocity.
    #[test]
    fn feasible_program_finds_the_closest_feasible_point(
        lines in prop::collection::vec(line_strategy(), 0..8),
        target in (-4.0f32..4.0, -4.0f32..4.0),
        max_speed in 0.5f32..3.0,
    ) {
        let target = Vec2::new(target.0, target.1);
        let program = linear_program_2(&lines, max_speed, target);
        let best = brute_force_closest(&lines, max_speed, target);
        if program.failed_line.is_none() {
            let v = program.velocity;
            prop_assert!(feasible(&lines, max_speed, v, FEASIBILITY), "infeasible result {v:?}");
            let best = best.expect("a feasible program has a feasible point");
            prop_assert!(
                v.distance(target) <= best.distance(target) + 1e-4,
                "{v:?} is {} from the target, but {best:?} is {}",
                v.distance(target),
                best.distance(target)
            );
        } else {
            // Reported infeasible: brute force finds no point either, beyond rounding.
            if let Some(point) = best {
                let slack = lines.iter().map(|l| l.violation(point)).fold(f32::NEG_INFINITY, f32::max);
                prop_assert!(slack > -1e-3, "infeasible reported, but {point:?} is feasible with slack {slack}");
            }
        }
    }

    /// Where the 2-D program is infeasible, the fallback keeps the hard lines and minimises the
    /// largest violation of the others (compared with a dense search of the speed disc).
    #[test]
    fn fallback_minimises_the_largest_violation(
        soft in prop::collection::vec(line_strategy(), 2..7),
        hard in prop::collection::vec(line_strategy(), 0..2),
        max_speed in 0.5f32..3.0,
    ) {
        let mut lines = hard.clone();
        lines.extend_from_slice(&soft);
        // Hard lines must leave room inside the disc, as obstacle lines do in practice.
        let hard_room = (0..=200).flat_map(|i| (0..=200).map(move |j| (i, j))).any(|(i, j)| {
            let v = Vec2::new(i as f32 / 100.0 - 1.0, j as f32 / 100.0 - 1.0) * max_speed;
            v.length() <= max_speed && hard.iter().all(|l| l.violation(v) < -1e-3)
        });
        prop_assume!(hard_room);
        let program = linear_program_2(&lines, max_speed, Vec2::ZERO);
        prop_assume!(program.failed_line.is_some());

        let mut projected = Vec::new();
        let (v, used_fallback) = solve(&lines, hard.len(), Region::speed(max_speed), Vec2::ZERO, &mut projected);
        prop_assert!(used_fallback);
        // Nearly opposite soft lines meet thousands of m/s away, where f32 keeps only ~1e-4
        // m/s; hence looser tolerances than for the 2-D program.
        prop_assert!(v.length() <= max_speed * (1.0 + 1e-4), "{v:?} is faster than {max_speed}");
        let ours = worst_violation(&lines, hard.len(), v, 5e-4);
        prop_assert!(ours.is_some(), "the fallback broke a hard line: {v:?}");
        let ours = ours.unwrap();

        let steps = 200;
        let spacing = 2.0 * max_speed / steps as f32;
        let mut best = f32::INFINITY;
        for i in 0..=steps {
            for j in 0..=steps {
                let sample = Vec2::new(i as f32 * spacing - max_speed, j as f32 * spacing - max_speed);
                if sample.length() <= max_speed
                    && let Some(w) = worst_violation(&lines, hard.len(), sample, 1e-5)
                {
                    best = best.min(w);
                }
            }
        }
        // The violation is 1-Lipschitz, so the grid is within spacing/sqrt(2) of the optimum.
        // (Ours is feasible, so it cannot beat the true optimum; it may beat the samples, which
        // miss thin corners between a hard line and the disc.)
        prop_assert!(ours <= best + 1e-3, "largest violation {ours}, a sample reaches {best}");
    }
}

/// Whether `v` lies in the speed disc and the reachable disc, within `tolerance`.
fn in_region(max_speed: f32, disc: Disc, v: Vec2, tolerance: f32) -> bool {
    v.length() <= max_speed + tolerance && v.distance(disc.center) <= disc.radius + tolerance
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 1000,
        max_global_rejects: 100_000,
        ..ProptestConfig::default()
    })]

    /// With a reachable disc, the 2-D program's result lies in both discs and every
    /// half-plane, and a dense search of the region finds no feasible point nearer the target.
    #[test]
    fn program_in_a_reachable_disc_finds_the_closest_reachable_point(
        lines in prop::collection::vec(line_strategy(), 0..5),
        target in (-4.0f32..4.0, -4.0f32..4.0),
        max_speed in 0.5f32..3.0,
        center in (-3.0f32..3.0, -3.0f32..3.0),
        reach in 0.1f32..2.0,
    ) {
        let target = Vec2::new(target.0, target.1);
        let disc = Disc { center: Vec2::new(center.0, center.1), radius: reach };
        let region = Region::new(max_speed, Some(disc));
        prop_assume!(region.reachable().is_some());
        let program = linear_program_2_in(&lines, region, target);
        let steps = 240;
        let spacing = 2.0 * max_speed / steps as f32;
        let mut best: Option<Vec2> = None;
        for i in 0..=steps {
            for j in 0..=steps {
                let sample = Vec2::new(i as f32 * spacing - max_speed, j as f32 * spacing - max_speed);
                if in_region(max_speed, disc, sample, 0.0) && lines.iter().all(|l| l.violation(sample) <= 0.0)
                    && best.is_none_or(|b| sample.distance(target) < b.distance(target))
                {
                    best = Some(sample);
                }
            }
        }
        if program.failed_line.is_none() {
            let v = program.velocity;
            prop_assert!(in_region(max_speed, disc, v, 1e-4), "{v:?} leaves the region");
            prop_assert!(lines.iter().all(|l| l.violation(v) <= FEASIBILITY), "{v:?} breaks a line");
            if let Some(best) = best {
                // The grid is within one spacing of any point of the region.
                prop_assert!(v.distance(target) <= best.distance(target) + 1e-4,
                    "{v:?} is {} from the target, the sample {best:?} {}", v.distance(target), best.distance(target));
            }
        } else {
            prop_assert!(best.is_none(), "reported infeasible, but {best:?} is feasible");
        }
    }

    /// The fallback, given a reachable disc, stays inside it: the least bad velocity the robot
    /// can actually take.
    #[test]
    fn fallback_stays_reachable(
        lines in prop::collection::vec(line_strategy(), 2..7),
        max_speed in 0.5f32..3.0,
        center in (-1.0f32..1.0, -1.0f32..1.0),
        reach in 0.1f32..1.0,
    ) {
        let disc = Disc { center: Vec2::new(center.0, center.1), radius: reach };
        let region = Region::new(max_speed, Some(disc));
        prop_assume!(region.reachable().is_some());
        prop_assume!(linear_program_2_in(&lines, region, Vec2::ZERO).failed_line.is_some());
        let mut projected = Vec::new();
        let (v, used_fallback) = solve(&lines, 0, region, Vec2::ZERO, &mut projected);
        prop_assert!(used_fallback);
        prop_assert!(in_region(max_speed, disc, v, 1e-3), "{v:?} leaves the region");
    }
}

/// Without a reachable disc the region is RVO2's speed disc, to the bit.
#[test]
fn region_without_a_reachable_disc_is_the_speed_disc() {
    let lines = [
        Line {
            point: Vec2::new(0.2, 0.1),
            direction: Vec2::new(0.6, 0.8),
        },
        Line {
            point: Vec2::new(-0.3, 0.4),
            direction: Vec2::new(-1.0, 0.0),
        },
    ];
    for target in [Vec2::new(3.0, 1.0), Vec2::new(-0.2, 0.1), Vec2::new(0.0, -5.0)] {
        assert_eq!(
            linear_program_2(&lines, 2.0, target),
            linear_program_2_in(&lines, Region::speed(2.0), target)
        );
        // A reachable disc that holds the whole speed disc changes nothing either.
        let huge = Region::new(
            2.0,
            Some(Disc {
                center: Vec2::new(0.1, 0.0),
                radius: 10.0,
            }),
        );
        assert!(huge.reachable().is_none());
        assert_eq!(
            linear_program_2(&lines, 2.0, target),
            linear_program_2_in(&lines, huge, target)
        );
    }
}

/// Obstacle lines can leave no room at all (a fast robot pushed into a corner): the 2-D
/// program then fails on a hard line, before any robot line. The fallback must still answer,
/// as RVO2 does, with a velocity inside the speed disc. It panicked at 40 m/s in `pillars`.
#[test]
fn fallback_answers_when_the_obstacle_lines_themselves_conflict() {
    let line = |x: f32, y: f32, dx: f32, dy: f32| Line {
        point: Vec2::new(x, y),
        direction: Vec2::new(dx, dy),
    };
    let lines = [
        // Hard: y > 1 and y < -1 at once.
        line(0.0, 1.0, 1.0, 0.0),
        line(0.0, -1.0, -1.0, 0.0),
        // Soft: robots on either side.
        line(0.5, 0.0, 0.0, 1.0),
        line(-0.5, 0.0, 0.0, -1.0),
        line(0.0, 0.3, 0.6, 0.8),
    ];
    let max_speed = 2.0;
    assert_eq!(
        linear_program_2(&lines, max_speed, Vec2::new(1.0, 0.5)).failed_line,
        Some(1)
    );
    let mut projected = Vec::new();
    let (v, used_fallback) = solve(&lines, 2, Region::speed(max_speed), Vec2::new(1.0, 0.5), &mut projected);
    assert!(used_fallback);
    assert!(v.is_finite() && v.length() <= max_speed * (1.0 + 1e-4), "{v:?}");
}

/// A fast robot that cannot turn away from an obstacle in one step: the obstacle line fails
/// within the reachable disc. The fallback then takes the least bad reachable velocity (the
/// hardest braking away from the wall), not the 2-D program's partial result, which ignored the
/// obstacle and drove on toward the goal.
#[test]
fn an_obstacle_no_reachable_velocity_meets_is_braked_for_not_ignored() {
    // Wall ahead: only velocities with x <= -1 are allowed (the left of a line through
    // (-1, 0) pointing up).
    let wall = Line {
        point: Vec2::new(-1.0, 0.0),
        direction: Vec2::new(0.0, 1.0),
    };
    let current = Vec2::new(10.0, 0.0);
    let region = Region::new(
        10.0,
        Some(Disc {
            center: current,
            radius: 2.0,
        }),
    );
    let mut projected = Vec::new();
    let (v, used_fallback) = solve(&[wall], 1, region, Vec2::new(10.0, 0.0), &mut projected);
    assert!(used_fallback);
    assert!((v - current).length() <= 2.0 + 1e-4, "{v:?} is out of reach");
    assert!(
        (v - Vec2::new(8.0, 0.0)).length() < 1e-3,
        "not braking as hard as it can: {v:?}"
    );
}
