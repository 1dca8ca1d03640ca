//! Arrival, oscillation, path length, speed and acceleration on hand-built paths.

mod common;

use common::*;
use glam::Vec2;
use observer::metrics::{OSCILLATION_EXITS, Tally};
use world::physics::Body;

/// One robot going to (10, 0), tolerance 1 m, arrival speed 0.5 m/s, along `xs` with
/// velocities `vxs` (dt = 0.1).
fn one_robot(xs: &[f32], vxs: &[f32]) -> Tally {
    let s = with_goals(&[Vec2::new(10.0, 0.0)], 0.5, 1.0, 0.5);
    let mut tally = Tally::new(&s);
    for (tick, (&x, &vx)) in xs.iter().zip(vxs).enumerate() {
        tally
            .observe(tick as u64, &[moving(x, 0.0, vx, 0.0)], &[], &[])
            .unwrap();
    }
    tally
}

#[test]
fn arrival_is_the_first_tick_near_the_goal_and_slow() {
    let tally = one_robot(&[0.0, 3.0, 6.0, 9.5, 9.8, 9.8], &[0.0, 30.0, 30.0, 35.0, 0.3, 0.0]);
    // At tick 3 it is within 1 m but fast; at tick 4 within and slow.
    assert_eq!(tally.arrival_ticks(), &[Some(4)]);
    assert_eq!(tally.all_arrived_tick(), Some(4));
    assert_eq!((tally.arrived_count(), tally.at_goal_count()), (1, 1));
    assert_eq!(tally.goal_exits(), &[0]);
    assert_eq!(tally.oscillating_count(), 0);
}

#[test]
fn an_infinite_arrival_speed_is_position_only() {
    let s = with_goals(&[Vec2::new(10.0, 0.0)], 0.5, 1.0, f32::INFINITY);
    let mut tally = Tally::new(&s);
    tally.observe(0, &[moving(0.0, 0.0, 0.0, 0.0)], &[], &[]).unwrap();
    tally.observe(1, &[moving(9.5, 0.0, 95.0, 0.0)], &[], &[]).unwrap();
    assert_eq!(tally.arrival_ticks(), &[Some(1)]);
}

#[test]
fn leaving_the_goal_twice_is_oscillating() {
    assert_eq!(OSCILLATION_EXITS, 2);
    // In at 10, out to 12, in, out to 8, in.
    let xs = [6.0, 10.0, 12.0, 10.2, 8.0, 9.9];
    let tally = one_robot(&xs, &[0.0; 6]);
    assert_eq!(tally.goal_exits(), &[2]);
    assert!(tally.is_oscillating(0));
    assert_eq!(tally.oscillating_count(), 1);
    assert_eq!(tally.arrival_ticks(), &[Some(1)]);
}

#[test]
fn stepping_aside_once_is_not_oscillating() {
    let tally = one_robot(&[6.0, 10.0, 12.0, 10.0, 10.0], &[0.0; 5]);
    assert_eq!(tally.goal_exits(), &[1]);
    assert!(!tally.is_oscillating(0));
}

#[test]
fn hovering_on_the_edge_of_the_goal_region_is_not_leaving_it() {
    // Just outside the 1 m tolerance and back, again and again, within the exit margin.
    let xs = [6.0, 9.0, 8.95, 9.0, 8.95, 9.0, 8.95, 9.0];
    let tally = one_robot(&xs, &[0.0; 8]);
    assert_eq!(tally.goal_exits(), &[0]);
}

#[test]
fn passing_by_without_reaching_the_goal_is_not_oscillating() {
    let tally = one_robot(&[6.0, 8.0, 12.0, 8.0, 12.0], &[0.0; 5]);
    assert_eq!(tally.goal_exits(), &[0]);
    assert_eq!(tally.arrival_ticks(), &[None]);
}

#[test]
fn all_arrived_needs_every_live_robot_at_once() {
    let goals = [Vec2::new(0.0, 0.0), Vec2::new(10.0, 0.0)];
    let s = with_goals(&goals, 0.5, 1.0, 0.5);
    let mut tally = Tally::new(&s);
    // Robot 0 arrives at tick 1 and is pushed off at 2; robot 1 arrives at tick 2.
    let ticks = [
        [at(-5.0, 0.0), at(5.0, 0.0)],
        [at(0.0, 0.0), at(7.0, 0.0)],
        [at(3.0, 0.0), at(10.0, 0.0)],
        [at(0.0, 0.0), at(10.0, 0.0)],
    ];
    let mut all = Vec::new();
    for (tick, robots) in ticks.iter().enumerate() {
        all.push(tally.observe(tick as u64, robots, &[], &[]).unwrap().all_arrived);
    }
    assert_eq!(all, [false, false, false, true]);
    assert_eq!(tally.arrival_ticks(), &[Some(1), Some(2)]);
    assert_eq!(tally.all_arrived_tick(), Some(3));
}

#[test]
fn lost_robots_do_not_hold_up_all_arrived_but_all_lost_is_not_arrival() {
    let goals = [Vec2::new(0.0, 0.0), Vec2::new(10.0, 0.0)];
    let s = with_goals(&goals, 0.5, 1.0, 0.5);
    let mut tally = Tally::new(&s);
    let robots = [at(0.0, 0.0), at(50.0, 0.0)];
    assert!(tally.observe(0, &robots, &[false, true], &[]).unwrap().all_arrived);
    let mut tally = Tally::new(&s);
    assert!(!tally.observe(0, &robots, &[true, true], &[]).unwrap().all_arrived);
}

#[test]
fn path_length_speed_and_acceleration() {
    let s = with_goals(&[Vec2::new(100.0, 0.0)], 0.5, 1.0, 0.5);
    let mut tally = Tally::new(&s);
    // 3-4-5 steps; velocity from 0 to (30, 40) in one tick: 500 m/s².
    tally.observe(0, &[moving(0.0, 0.0, 0.0, 0.0)], &[], &[]).unwrap();
    tally.observe(1, &[moving(3.0, 4.0, 30.0, 40.0)], &[], &[]).unwrap();
    tally.observe(2, &[moving(6.0, 8.0, 30.0, 40.0)], &[], &[]).unwrap();
    assert!((tally.path_lengths()[0] - 10.0).abs() < 1e-6);
    assert_eq!(tally.max_speed(), 50.0);
    assert!((tally.max_accel() - 500.0).abs() < 1e-2, "{}", tally.max_accel());
    // A skipped tick spreads the change of velocity over both.
    tally.observe(4, &[moving(6.0, 8.0, 0.0, 0.0)], &[], &[]).unwrap();
    assert!((tally.max_accel() - 500.0).abs() < 1e-2);
    assert_eq!(tally.steps(), 4);
    assert!((tally.sim_time_s() - 0.4).abs() < 1e-6);
}

#[test]
fn the_stop_of_a_lost_robot_is_not_its_acceleration() {
    let s = with_goals(&[Vec2::new(100.0, 0.0)], 0.5, 1.0, 0.5);
    let mut tally = Tally::new(&s);
    tally.observe(0, &[moving(0.0, 0.0, 10.0, 0.0)], &[false], &[]).unwrap();
    tally.observe(1, &[moving(1.0, 0.0, 10.0, 0.0)], &[false], &[]).unwrap();
    tally
        .observe(
            2,
            &[Body {
                position: Vec2::new(1.0, 0.0),
                velocity: Vec2::ZERO,
            }],
            &[true],
            &[],
        )
        .unwrap();
    assert_eq!(tally.max_accel(), 0.0);
    assert_eq!(tally.lost_count(), 1);
}

/// One robot going to (10, 0) (preferred speed 2 m/s: stuck below 0.2 m/s, after 2 s by the
/// default `[planner]` rule), with speed `vx` at each tick and standing at x = 0.
fn speeds(vxs: &[f32]) -> Tally {
    let mut s = with_goals(&[Vec2::new(10.0, 0.0)], 0.5, 1.0, 0.5);
    s.robots[0].params.pref_speed = 2.0;
    let mut tally = Tally::new(&s);
    for (tick, &vx) in vxs.iter().enumerate() {
        tally
            .observe(tick as u64, &[moving(0.0, 0.0, vx, 0.0)], &[], &[])
            .unwrap();
    }
    tally
}

#[test]
fn a_robot_slow_away_from_its_goal_for_long_enough_is_a_deadlock() {
    // Slow for 2.5 s (ticks 0 to 25), moving, slow for 1.5 s (too short), slow again 3 s.
    let mut vxs = vec![0.1; 26];
    vxs.extend([1.0; 5]);
    vxs.extend([0.0; 15]);
    vxs.extend([1.0; 5]);
    vxs.extend([0.19; 31]);
    let tally = speeds(&vxs);
    let deadlocks = tally.deadlocks();
    assert_eq!(deadlocks.len(), 2, "{deadlocks:?}");
    assert_eq!((deadlocks[0].from_tick, deadlocks[0].to_tick), (0, 25));
    assert_eq!((deadlocks[1].from_tick, deadlocks[1].to_tick), (51, 81));
    // At its goal it may stand still for good.
    let s = with_goals(&[Vec2::new(0.0, 0.0)], 0.5, 1.0, 0.5);
    let mut resting = Tally::new(&s);
    for tick in 0..100 {
        resting.observe(tick, &[moving(0.0, 0.0, 0.0, 0.0)], &[], &[]).unwrap();
    }
    assert!(resting.deadlocks().is_empty());
}
