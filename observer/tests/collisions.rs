//! Collision events counted by the tally: tunnelling, lasting and repeated overlaps, thin
//! walls, touching, movers, lost robots, invalid states.

mod common;

use common::*;
use observer::collide::Other;
use observer::metrics::{Collisions, Tally};
use world::physics::{Body, mover_pose};
use world::scenario::{Obstacle, Scenario};

/// Feeds the robots' states tick by tick (ticks 0, 1, 2, ...), with movers where they are
/// after `tick * speed * dt` along their paths.
fn run(scenario: &Scenario, ticks: &[Vec<Body>]) -> Tally {
    let mut tally = Tally::new(scenario);
    for (tick, robots) in ticks.iter().enumerate() {
        let movers: Vec<Body> = scenario
            .movers
            .iter()
            .map(|m| mover_pose(m, tick as f64 * f64::from(m.speed) * f64::from(scenario.dt)))
            .collect();
        tally.observe(tick as u64, robots, &[], &movers).expect("valid tick");
    }
    tally
}

fn robot_robot(count: u64) -> Collisions {
    Collisions {
        robot_robot: count,
        robot_obstacle: 0,
        total: count,
    }
}

fn robot_obstacle(count: u64) -> Collisions {
    Collisions {
        robot_robot: 0,
        robot_obstacle: count,
        total: count,
    }
}

#[test]
fn robots_tunnelling_through_each_other_count_one_collision() {
    let s = scenario(&[0.5, 0.5], vec![], vec![]);
    let tally = run(
        &s,
        &[
            vec![at(-5.0, 0.0), at(5.0, 0.0)],
            vec![at(5.0, 0.0), at(-5.0, 0.0)],
            vec![at(5.0, 0.0), at(-5.0, 0.0)],
        ],
    );
    assert_eq!(tally.collisions(), robot_robot(1));
    assert_eq!(tally.overlap_ticks().robot_robot, 0, "never overlapping at a tick");
    let event = tally.events()[0];
    assert_eq!((event.tick, event.robot, event.with), (1, 0, Other::Robot(1)));
    // They meet when 1 m apart (less the tolerance): 4.5 m of the 10 m each way, 0.45 of the tick.
    assert!((event.time_s - 0.045).abs() < 1e-5, "{event:?}");
    let separation = tally.min_separation().unwrap();
    assert!(
        (separation.gap + 1.0).abs() < 1e-9,
        "centres meet: gap -1, got {separation:?}"
    );
}

#[test]
fn a_pair_overlapping_for_many_ticks_counts_one_collision() {
    let s = scenario(&[0.5, 0.5], vec![], vec![]);
    let mut ticks = vec![vec![at(0.0, 0.0), at(3.0, 0.0)]];
    for k in 1..=10 {
        let x = k as f32;
        ticks.push(vec![at(x, 0.0), at(x + 0.5, 0.0)]);
    }
    ticks.push(vec![at(11.0, 0.0), at(14.0, 0.0)]);
    let tally = run(&s, &ticks);
    assert_eq!(tally.collisions(), robot_robot(1));
    assert_eq!(tally.overlap_ticks().robot_robot, 10);
}

#[test]
fn separating_and_overlapping_again_counts_two() {
    let s = scenario(&[0.5, 0.5], vec![], vec![]);
    let apart = vec![at(0.0, 0.0), at(3.0, 0.0)];
    let overlapping = vec![at(0.0, 0.0), at(0.8, 0.0)];
    let tally = run(
        &s,
        &[
            apart.clone(),
            overlapping.clone(),
            overlapping.clone(),
            apart,
            overlapping,
        ],
    );
    assert_eq!(tally.collisions(), robot_robot(2));
    assert_eq!(tally.overlap_ticks().robot_robot, 3);
}

#[test]
fn a_fast_robot_crossing_a_thin_wall_counts_one_obstacle_collision() {
    let slab = Obstacle::Polygon(polygon(&[(0.0, -5.0), (0.05, -5.0), (0.05, 5.0), (0.0, 5.0)]));
    let wall = Obstacle::Polygon(polygon(&[(0.0, -5.0), (0.0, 5.0)]));
    for obstacle in [slab, wall] {
        let s = scenario(&[0.2], vec![obstacle.clone()], vec![]);
        let tally = run(&s, &[vec![at(-3.0, 0.0)], vec![at(3.0, 0.0)], vec![at(9.0, 0.0)]]);
        assert_eq!(tally.collisions(), robot_obstacle(1), "{obstacle:?}");
        assert_eq!(tally.events()[0].with, Other::Obstacle(0));
        assert_eq!(tally.overlap_ticks().robot_obstacle, 0);
    }
}

#[test]
fn a_robot_inside_an_obstacle_for_many_ticks_counts_one_collision() {
    let block = Obstacle::Polygon(polygon(&[(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)]));
    let s = scenario(&[0.5], vec![block], vec![]);
    let ticks: Vec<Vec<Body>> = (0..8).map(|k| vec![at(-2.0 + 2.0 * k as f32, 5.0)]).collect();
    let tally = run(&s, &ticks);
    assert_eq!(tally.collisions(), robot_obstacle(1));
    // Overlapping from x = 0 (the centre 0.5 from the face is inside reach) to x = 10.
    assert_eq!(tally.overlap_ticks().robot_obstacle, 6);
}

#[test]
fn touching_within_the_tolerance_counts_zero() {
    // Exactly touching, then touching within the tolerance while sliding along each other.
    let s = scenario(&[0.5, 0.5], vec![], vec![]);
    let ticks: Vec<Vec<Body>> = (0..5)
        .map(|k| {
            let y = k as f32;
            vec![at(0.0, y), at(if k % 2 == 0 { 1.0 } else { 1.0 - 0.5e-4 }, y)]
        })
        .collect();
    let tally = run(&s, &ticks);
    assert_eq!(tally.collisions(), robot_robot(0));
    assert!(tally.min_separation().unwrap().gap > -1e-4);

    // Sliding along a square's face, then coming straight at its corner and at a disc
    // obstacle until they touch, and back. (A straight move from touching one side to
    // touching another cuts the corner: that is a collision.)
    let square = Obstacle::Polygon(polygon(&[(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)]));
    let disc = Obstacle::Disc {
        center: glam::Vec2::new(10.0, 0.0),
        radius: 1.0,
        sides: 8,
    };
    let s = scenario(&[0.5], vec![square, disc], vec![]);
    let corner = 0.5 / 2f32.sqrt();
    let tally = run(
        &s,
        &[
            vec![at(-0.5, -1.0)],
            vec![at(-0.5, 1.0)],
            vec![at(-0.5, 3.0)],
            vec![at(-3.0, 5.0)],
            vec![at(-corner, 2.0 + corner)],
            vec![at(-3.0, 5.0)],
            vec![at(10.0, 5.0)],
            vec![at(10.0, 1.5)],
            vec![at(10.0, 5.0)],
        ],
    );
    assert_eq!(tally.collisions(), robot_obstacle(0));
}

#[test]
fn overlapping_beyond_the_tolerance_counts() {
    let s = scenario(&[0.5, 0.5], vec![], vec![]);
    let tally = run(
        &s,
        &[
            vec![at(0.0, 0.0), at(2.0, 0.0)],
            vec![at(0.0, 0.0), at(1.0 - 2e-4, 0.0)],
        ],
    );
    assert_eq!(tally.collisions(), robot_robot(1));
}

#[test]
fn a_moving_disc_running_over_a_robot_between_ticks_counts_one() {
    // 10 m per tick: at y = -10 at tick 1 and y = 0 at tick 2, past the robot at y = -5.
    let mover = disc_mover(1.0, &[(0.0, -20.0), (0.0, 20.0)], 100.0);
    let s = scenario(&[0.5], vec![], vec![mover]);
    let tally = run(&s, &[vec![at(0.0, -5.0)], vec![at(0.0, -5.0)], vec![at(0.0, -5.0)]]);
    assert_eq!(tally.collisions(), robot_obstacle(1));
    assert_eq!(tally.events()[0].with, Other::Mover(0));
    assert_eq!(tally.events()[0].tick, 2);
    assert_eq!(tally.overlap_ticks().robot_obstacle, 0);
}

#[test]
fn a_robot_keeping_pace_beside_a_moving_disc_counts_zero() {
    // Their swept boxes overlap every tick; in the mover's frame the robot stands still.
    let mover = disc_mover(1.0, &[(0.0, -20.0), (0.0, 20.0)], 10.0);
    let s = scenario(&[0.5], vec![], vec![mover]);
    let ticks: Vec<Vec<Body>> = (0..10)
        .map(|k| vec![moving(1.5, -20.0 + k as f32, 0.0, 10.0)])
        .collect();
    let tally = run(&s, &ticks);
    assert_eq!(tally.collisions(), robot_obstacle(0));
}

#[test]
fn a_moving_square_sweeping_over_a_robot_counts_one() {
    let square = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
    let mover = polygon_mover(&square, &[(-20.0, 0.0), (20.0, 0.0)], 80.0);
    let s = scenario(&[0.3], vec![], vec![mover]);
    // 8 m per tick: x = -12 at tick 1, -4 at tick 2, 4 at tick 3; the robot stands at 0.
    let tally = run(&s, &vec![vec![at(0.0, 0.5)]; 5]);
    assert_eq!(tally.collisions(), robot_obstacle(1));
    assert_eq!(tally.events()[0].tick, 3);
}

#[test]
fn a_robot_riding_on_a_moving_square_counts_zero_until_it_drops_in() {
    let square = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
    let mover = polygon_mover(&square, &[(0.0, 0.0), (100.0, 0.0)], 10.0);
    let s = scenario(&[0.5], vec![], vec![mover.clone()]);
    // The robot moves with the square, touching its top face.
    let touching: Vec<Vec<Body>> = (0..6).map(|k| vec![at(k as f32, 1.5)]).collect();
    assert_eq!(run(&s, &touching).collisions(), robot_obstacle(0));
    // The same, but it drops onto the square's top.
    let mut dropping = touching.clone();
    dropping[5] = vec![at(4.3, 1.0)];
    assert_eq!(run(&s, &dropping).collisions(), robot_obstacle(1));
}

#[test]
fn lost_robots_stand_still_and_still_collide() {
    let s = scenario(&[0.5, 0.5], vec![], vec![]);
    let mut tally = Tally::new(&s);
    let lost = [true, false];
    tally.observe(0, &[at(0.0, 0.0), at(-5.0, 0.0)], &lost, &[]).unwrap();
    tally.observe(1, &[at(0.0, 0.0), at(5.0, 0.0)], &lost, &[]).unwrap();
    assert_eq!(tally.collisions(), robot_robot(1));
    assert_eq!(tally.lost_count(), 1);
}

#[test]
fn invalid_states_are_counted_and_left_out() {
    let s = scenario(&[0.5, 0.5], vec![], vec![]);
    let mut tally = Tally::new(&s);
    let nan = Body {
        position: glam::Vec2::new(f32::NAN, 0.0),
        velocity: glam::Vec2::ZERO,
    };
    tally.observe(0, &[at(0.0, 0.0), at(5.0, 0.0)], &[], &[]).unwrap();
    tally.observe(1, &[at(0.0, 0.0), nan], &[], &[]).unwrap();
    // Back, and overlapping: seen for the first time again, so it is a collision.
    tally.observe(2, &[at(0.0, 0.0), at(0.5, 0.0)], &[], &[]).unwrap();
    tally
        .observe(3, &[at(0.0, 0.0), at(0.5, f32::INFINITY)], &[], &[])
        .unwrap();
    assert_eq!(tally.invalid_states(), 2);
    assert_eq!(tally.collisions(), robot_robot(1));
    assert_eq!(tally.path_lengths()[1], 0.0, "no path is made up across the gap");
    assert!(tally.max_speed().is_finite() && tally.max_accel().is_finite());
}

#[test]
fn a_robot_starting_in_an_overlap_counts_it_at_tick_zero() {
    let s = scenario(&[0.5, 0.5], vec![], vec![]);
    let tally = run(
        &s,
        &[vec![at(0.0, 0.0), at(0.5, 0.0)], vec![at(0.0, 0.0), at(0.5, 0.0)]],
    );
    assert_eq!(tally.collisions(), robot_robot(1));
    assert_eq!(tally.events()[0].tick, 0);
    assert_eq!(tally.overlap_ticks().robot_robot, 2);
}

#[test]
fn bad_input_is_an_error_and_changes_nothing() {
    use observer::metrics::ObserveError;
    let s = scenario(&[0.5, 0.5], vec![], vec![]);
    let mut tally = Tally::new(&s);
    assert_eq!(
        tally.observe(0, &[at(0.0, 0.0)], &[], &[]),
        Err(ObserveError::RobotCount { expected: 2, got: 1 })
    );
    assert_eq!(
        tally.observe(0, &[at(0.0, 0.0), at(5.0, 0.0)], &[true], &[]),
        Err(ObserveError::LostCount { expected: 2, got: 1 })
    );
    assert_eq!(
        tally.observe(0, &[at(0.0, 0.0), at(5.0, 0.0)], &[], &[at(0.0, 0.0)]),
        Err(ObserveError::MoverCount { expected: 0, got: 1 })
    );
    assert_eq!(tally.last_tick(), None);
    tally.observe(4, &[at(0.0, 0.0), at(5.0, 0.0)], &[], &[]).unwrap();
    assert_eq!(
        tally.observe(4, &[at(0.0, 0.0), at(5.0, 0.0)], &[], &[]),
        Err(ObserveError::TickNotAfter { last: 4, got: 4 })
    );
}
