//! Scenarios and states built by hand for the observer's tests.
#![allow(dead_code)]

use glam::Vec2;
use world::physics::Body;
use world::scenario::{
    Fuzzy, Medium, Motion, Mover, MoverShape, Obstacle, OrcaVariant, RobotParams, RobotSpec, Scenario, Sensing,
};

/// A scenario with robots of the given radii (starts and goals far apart, unused by the
/// collision tests), obstacles and movers.
pub fn scenario(radii: &[f32], obstacles: Vec<Obstacle>, movers: Vec<Mover>) -> Scenario {
    let robots = radii
        .iter()
        .enumerate()
        .map(|(i, &radius)| RobotSpec {
            start: Vec2::new(1000.0 + 10.0 * i as f32, 1000.0),
            goal: Vec2::new(-1000.0, -1000.0 - 10.0 * i as f32),
            params: RobotParams {
                radius,
                ..RobotParams::DEFAULT
            },
        })
        .collect();
    Scenario {
        name: "test".into(),
        description: String::new(),
        dt: 0.1,
        max_steps: 1000,
        seed: 1,
        orca: OrcaVariant::default(),
        robots,
        obstacles,
        movers,
        sensing: Sensing::default(),
        medium: Medium::default(),
        fuzzy: Fuzzy::default(),
        avoidance: Default::default(),
        map: None,
        planner: Default::default(),
    }
}

/// A robot scenario with given starts and goals, all of one radius and goal tolerance.
pub fn with_goals(goals: &[Vec2], radius: f32, goal_tolerance: f32, arrival_speed: f32) -> Scenario {
    let mut s = scenario(&vec![radius; goals.len()], Vec::new(), Vec::new());
    for (robot, &goal) in s.robots.iter_mut().zip(goals) {
        robot.goal = goal;
        robot.params.goal_tolerance = goal_tolerance;
        robot.params.arrival_speed = arrival_speed;
    }
    s
}

pub fn at(x: f32, y: f32) -> Body {
    Body {
        position: Vec2::new(x, y),
        velocity: Vec2::ZERO,
    }
}

pub fn moving(x: f32, y: f32, vx: f32, vy: f32) -> Body {
    Body {
        position: Vec2::new(x, y),
        velocity: Vec2::new(vx, vy),
    }
}

pub fn polygon(points: &[(f32, f32)]) -> Vec<Vec2> {
    points.iter().map(|&(x, y)| Vec2::new(x, y)).collect()
}

pub fn disc_mover(radius: f32, waypoints: &[(f32, f32)], speed: f32) -> Mover {
    Mover {
        shape: MoverShape::Disc(radius),
        waypoints: polygon(waypoints),
        speed,
        motion: Motion::BackAndForth,
    }
}

pub fn polygon_mover(vertices: &[(f32, f32)], waypoints: &[(f32, f32)], speed: f32) -> Mover {
    Mover {
        shape: MoverShape::Polygon(polygon(vertices)),
        waypoints: polygon(waypoints),
        speed,
        motion: Motion::BackAndForth,
    }
}

/// A small deterministic generator (splitmix64) for random crowds.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [low, high).
    pub fn range(&mut self, low: f32, high: f32) -> f32 {
        let unit = (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        low + (high - low) * unit
    }
}
