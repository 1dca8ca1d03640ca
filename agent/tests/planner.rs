//! Robots that plan: through the in-process runner, the gate scenario completes with planned
//! paths where straight routes leave robots against the wall, and the built-in maps' robots
//! all reach their goals without touching a wall.

use agent::policy::Policy;
use agent::runner::Runner;
use world::scenario::{Algorithm, Route, Scenario};

/// Runs `scenario` under `algorithm` to its end; the robots arrived and the deepest a robot
/// ever got into an obstacle (m, 0 when none touched).
fn run(scenario: Scenario, algorithm: Algorithm) -> (usize, f32) {
    let scenario = algorithm.configure(scenario).unwrap();
    let policy = if algorithm.uses_fuzzy() {
        Policy::OrcaFl(agent::controllers::orca_fl(&scenario.fuzzy, scenario.sensing.range).unwrap())
    } else {
        Policy::Orca
    };
    let polygons = scenario.obstacle_polygons();
    let radii: Vec<f32> = scenario.robots.iter().map(|r| r.params.radius).collect();
    let mut runner = Runner::with_policy(&scenario, policy);
    let mut deepest: f32 = 0.0;
    runner.run(|runner| {
        for (body, radius) in runner.bodies().iter().zip(&radii) {
            for polygon in &polygons {
                let gap = world::geometry::polygon_signed_distance(polygon, body.position) - radius;
                deepest = deepest.max(-gap);
            }
        }
    });
    let arrived = runner.arrived_count();
    (arrived, deepest)
}

#[test]
fn the_gate_completes_on_planned_paths_and_not_straight() {
    let planned = Scenario::load("gate").unwrap();
    let mut straight = planned.clone();
    straight.planner.route = Route::Straight;
    let robots = planned.robots.len();
    let (arrived, deepest) = run(planned, Algorithm::OrcaRobust);
    assert_eq!(arrived, robots, "planned: {arrived} of {robots} arrived");
    assert!(deepest <= 0.0, "planned: {deepest} m into the wall");
    let (arrived, _) = run(straight, Algorithm::OrcaRobust);
    assert!(
        arrived < robots,
        "straight: all {arrived} arrived, the wall stopped none"
    );
}

#[test]
fn every_robot_of_the_builtin_maps_reaches_its_goal_clear_of_the_walls() {
    for name in ["maze", "office"] {
        let scenario = Scenario::load(name).unwrap();
        let robots = scenario.robots.len();
        for algorithm in [Algorithm::OrcaRobust, Algorithm::OrcaFlRobust] {
            let (arrived, deepest) = run(scenario.clone(), algorithm);
            assert_eq!(arrived, robots, "{name}, {algorithm}: {arrived} of {robots} arrived");
            assert!(deepest <= 0.0, "{name}, {algorithm}: {deepest} m into a wall");
        }
    }
}

#[test]
fn robots_that_localize_by_lidar_and_odometry_find_their_way_too() {
    let scenario = Algorithm::OrcaRobust
        .configure(Scenario::load("office").unwrap())
        .unwrap();
    let mut runner = Runner::with_lidar(&scenario, Policy::Orca);
    runner.run(|_| {});
    let arrived = runner.arrived_count();
    assert_eq!(arrived, scenario.robots.len());
    let rms = runner.localization_rms().unwrap();
    assert!(rms > 0.0 && rms < 0.1, "RMS position error {rms} m");
    // The scans are what hold it: the odometers alone drift farther.
    let odometry = runner.odometry_rms().unwrap();
    assert!(odometry > rms, "odometers {odometry} m RMS, fused {rms} m");
    assert_eq!(Runner::new(&scenario).localization_rms(), None);
}
