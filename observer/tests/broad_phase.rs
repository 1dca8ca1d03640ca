//! The grid broad phase finds the same collisions, overlaps and closest approach as comparing
//! every pair, on random crowds among obstacles and movers.

mod common;

use common::*;
use glam::Vec2;
use observer::collide::{BroadPhase, CONTACT_TOLERANCE, Segment, closest_approach};
use observer::metrics::{Settings, Tally};
use proptest::prelude::*;
use world::physics::{Body, mover_pose};
use world::scenario::{Obstacle, Scenario};

fn crowd(seed: u64, robots: usize, size: f32) -> (Scenario, Vec<Vec<Body>>) {
    let mut rng = Rng(seed);
    let radii: Vec<f32> = (0..robots).map(|_| rng.range(0.2, 1.5)).collect();
    let obstacles = vec![
        Obstacle::Polygon(polygon(&[
            (-5.0, -5.0),
            (5.0, -5.0),
            (5.0, 0.0),
            (0.0, 0.0),
            (0.0, 5.0),
            (-5.0, 5.0),
        ])),
        Obstacle::Polygon(polygon(&[(-size, size * 0.5), (size, size * 0.5)])),
        Obstacle::Disc {
            center: Vec2::new(size * 0.5, -size * 0.5),
            radius: 3.0,
            sides: 16,
        },
    ];
    let movers = vec![
        disc_mover(2.0, &[(-size, 0.0), (size, 0.0)], 40.0),
        polygon_mover(
            &[(-2.0, -1.0), (2.0, -1.0), (0.0, 2.0)],
            &[(0.0, -size), (0.0, size)],
            60.0,
        ),
    ];
    let scenario = scenario(&radii, obstacles, movers);
    let mut ticks = Vec::new();
    let mut bodies: Vec<Body> = (0..robots)
        .map(|_| at(rng.range(-size, size), rng.range(-size, size)))
        .collect();
    for _ in 0..6 {
        ticks.push(bodies.clone());
        for body in &mut bodies {
            // Mostly walking pace, sometimes a jump across several robots.
            let step = if rng.range(0.0, 1.0) < 0.1 { 8.0 } else { 1.5 };
            let v = Vec2::new(rng.range(-step, step), rng.range(-step, step));
            body.position += v;
            body.velocity = v / scenario.dt;
        }
    }
    (scenario, ticks)
}

fn tally(scenario: &Scenario, ticks: &[Vec<Body>], broad_phase: BroadPhase) -> Tally {
    let mut tally = Tally::with_settings(
        scenario,
        Settings {
            tolerance: CONTACT_TOLERANCE,
            broad_phase,
        },
    );
    for (tick, robots) in ticks.iter().enumerate() {
        let movers: Vec<Body> = scenario
            .movers
            .iter()
            .map(|m| mover_pose(m, tick as f64 * f64::from(m.speed) * f64::from(scenario.dt)))
            .collect();
        tally.observe(tick as u64, robots, &[], &movers).unwrap();
    }
    tally
}

/// The closest approach of every pair over every tick, by brute force.
fn brute_min_separation(scenario: &Scenario, ticks: &[Vec<Body>]) -> f64 {
    let radius = |i: usize| f64::from(scenario.robots[i].params.radius);
    let mut best = f64::INFINITY;
    for k in 0..ticks.len() {
        let before = if k == 0 { &ticks[0] } else { &ticks[k - 1] };
        let path = |i: usize| Segment {
            from: before[i].position.as_dvec2(),
            to: ticks[k][i].position.as_dvec2(),
        };
        for i in 0..ticks[k].len() {
            for j in i + 1..ticks[k].len() {
                best = best.min(closest_approach(path(i), path(j), radius(i) + radius(j)).0);
            }
        }
    }
    best
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    #[test]
    fn grid_finds_what_all_pairs_find(seed in any::<u64>(), robots in 2usize..250, size in 10.0f32..80.0) {
        let (scenario, ticks) = crowd(seed, robots, size);
        let grid = tally(&scenario, &ticks, BroadPhase::Grid);
        let all = tally(&scenario, &ticks, BroadPhase::AllPairs);
        prop_assert_eq!(grid.events(), all.events());
        prop_assert_eq!(grid.collisions(), all.collisions());
        prop_assert_eq!(grid.overlap_ticks(), all.overlap_ticks());
        prop_assert_eq!(grid.min_separation(), all.min_separation());
        let brute = brute_min_separation(&scenario, &ticks);
        prop_assert_eq!(grid.min_separation().map(|s| s.gap), Some(brute));
    }
}

#[test]
fn sparse_robots_far_apart_have_their_true_separation() {
    // Two robots a kilometre apart: the closest pair is found by widening the reach.
    let s = scenario(&[0.5, 1.0], vec![], vec![]);
    let mut tally = Tally::new(&s);
    tally.observe(0, &[at(0.0, 0.0), at(1000.0, 0.0)], &[], &[]).unwrap();
    tally.observe(1, &[at(0.0, 0.0), at(900.0, 0.0)], &[], &[]).unwrap();
    assert_eq!(tally.min_separation().unwrap().gap, 898.5);
}

#[test]
fn a_thousand_robots_in_a_dense_crowd() {
    // A 1000-robot crowd for a few ticks: a guard that the grid is used (all pairs would be
    // half a million narrow tests a tick) and that it agrees with brute force.
    let (scenario, ticks) = crowd(7, 1000, 100.0);
    let grid = tally(&scenario, &ticks, BroadPhase::Grid);
    assert!(grid.collisions().total > 0);
    assert_eq!(
        grid.min_separation().map(|s| s.gap),
        Some(brute_min_separation(&scenario, &ticks))
    );
}
