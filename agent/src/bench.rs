//! Benchmark scenarios, built in code so that any size can be made.

use glam::Vec2;
use world::scenario::{Medium, OrcaVariant, RobotParams, RobotSpec, Scenario, Sensing};

/// RVO2's circle benchmark: `robots` robots evenly on a circle of radius 200 * robots / 250,
/// each heading for the antipodal point; dt 0.25, neighbor_dist 15, max_neighbors 10,
/// time_horizon 10, time_horizon_obst 10, radius 1.5, max_speed 2 (RVO2's `Circle` example,
/// scaled so that the spacing on the circle stays the same).
pub fn rvo2_circle(robots: usize) -> Scenario {
    let circle_radius = 200.0 * robots as f64 / 250.0;
    // RVO2's example agent, preferring unit speed, done by position alone.
    let params = RobotParams {
        pref_speed: 1.0,
        arrival_speed: f32::INFINITY,
        ..RobotParams::DEFAULT
    };
    let robots = (0..robots)
        .map(|i| {
            let angle = i as f64 * std::f64::consts::TAU / robots as f64;
            let start = Vec2::new(
                (circle_radius * angle.cos()) as f32,
                (circle_radius * angle.sin()) as f32,
            );
            RobotSpec {
                start,
                goal: -start,
                params,
            }
        })
        .collect();
    Scenario {
        name: "rvo2-circle-benchmark".into(),
        description: "RVO2's circle benchmark".into(),
        dt: 0.25,
        max_steps: u64::MAX,
        seed: 0,
        orca: OrcaVariant::Rvo2,
        robots,
        obstacles: Vec::new(),
        movers: Vec::new(),
        sensing: Sensing::default(),
        medium: Medium::default(),
        fuzzy: Default::default(),
        avoidance: Default::default(),
        map: None,
        planner: Default::default(),
    }
}

/// The step at which the robots of [`rvo2_circle`] first crowd together: when, at their
/// preferred speed of 1 m/s, they are 20 m from the centre.
pub fn rvo2_circle_crowd_step(robots: usize) -> u64 {
    let circle_radius = 200.0 * robots as f64 / 250.0;
    ((circle_radius - 20.0).max(0.0) / 0.25) as u64
}
