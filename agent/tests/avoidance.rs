//! Whole-run properties of ORCA through the in-process runner: robots that should never touch,
//! don't, checked continuously (the closest approach along each step, not only at ticks).

use agent::runner::Runner;
use glam::Vec2;
use proptest::prelude::*;
use world::geometry::polygon_signed_distance;
use world::scenario::{Medium, Obstacle, OrcaVariant, RobotParams, RobotSpec, Scenario, Sensing};

fn scenario(dt: f32, robots: Vec<RobotSpec>, obstacles: Vec<Obstacle>, max_steps: u64) -> Scenario {
    Scenario {
        name: "property".into(),
        description: String::new(),
        dt,
        max_steps,
        seed: 0,
        orca: OrcaVariant::Corrected,
        robots,
        obstacles,
        movers: Vec::new(),
        sensing: Sensing::default(),
        medium: Medium::default(),
        fuzzy: Default::default(),
        avoidance: Default::default(),
        map: None,
        planner: Default::default(),
    }
}

/// Closest distance between two points moving linearly from `a0`, `b0` to `a1`, `b1`.
fn closest_approach(a0: Vec2, a1: Vec2, b0: Vec2, b1: Vec2) -> f32 {
    let start = b0 - a0;
    let motion = (b1 - a1) - start;
    let t = if motion.length_squared() > 0.0 {
        (-start.dot(motion) / motion.length_squared()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (start + t * motion).length()
}

/// Distance between segments p0-p1 and q0-q1 (zero when they cross).
fn segment_distance(p0: Vec2, p1: Vec2, q0: Vec2, q1: Vec2) -> f32 {
    let cross = |o: Vec2, a: Vec2, b: Vec2| (a - o).perp_dot(b - o);
    let d1 = cross(q0, q1, p0);
    let d2 = cross(q0, q1, p1);
    let d3 = cross(p0, p1, q0);
    let d4 = cross(p0, p1, q1);
    if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
        return 0.0;
    }
    let to_segment = |a: Vec2, b: Vec2, p: Vec2| world::geometry::segment_distance_squared(a, b, p).sqrt();
    to_segment(q0, q1, p0)
        .min(to_segment(q0, q1, p1))
        .min(to_segment(p0, p1, q0))
        .min(to_segment(p0, p1, q1))
}

fn params(radius: f32, max_speed: f32, time_horizon: f32) -> RobotParams {
    RobotParams {
        radius,
        max_speed,
        pref_speed: max_speed,
        max_accel: f32::INFINITY,
        neighbor_dist: 1000.0,
        max_neighbors: 10,
        time_horizon,
        time_horizon_obst: time_horizon,
        goal_tolerance: 0.05,
        arrival_speed: f32::INFINITY,
        approach: world::scenario::GoalApproach::Brake,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Two robots heading through the same point from any two directions (head-on included)
    /// never overlap, with instant acceleration. Both have the same speed limit: ORCA's
    /// guarantee assumes each can take its half of the avoidance, and a robot pushed from
    /// behind by a faster one cannot (RVO2 lets such pairs touch too).
    #[test]
    fn two_robots_never_overlap(
        angle_a in 0.0f32..std::f32::consts::TAU,
        angle_between in 0.0f32..std::f32::consts::PI,
        head_on in any::<bool>(),
        distance in 5.0f32..40.0,
        radius_a in 0.2f32..2.0,
        radius_b in 0.2f32..2.0,
        speed in 0.5f32..3.0,
        time_horizon in 0.5f32..10.0,
        dt in 0.02f32..0.5,
    ) {
        let angle_b = angle_a + if head_on { std::f32::consts::PI } else { angle_between };
        let unit = |angle: f32| Vec2::new(angle.cos(), angle.sin());
        let spacing = radius_a + radius_b + 0.5;
        let (ra, rb) = (distance.max(spacing), distance.max(spacing) * 1.1);
        let robots = vec![
            RobotSpec { start: -ra * unit(angle_a), goal: ra * unit(angle_a), params: params(radius_a, speed, time_horizon) },
            RobotSpec { start: -rb * unit(angle_b), goal: rb * unit(angle_b), params: params(radius_b, speed, time_horizon) },
        ];
        let combined = radius_a + radius_b;
        prop_assume!(robots[0].start.distance(robots[1].start) > combined);
        // Three times the time of the longer trip alone is plenty to get around each other.
        let max_steps = (3.0 * 2.0 * rb / speed / dt) as u64 + 100;
        let setup = scenario(dt, robots, Vec::new(), max_steps);
        let mut runner = Runner::new(&setup);
        let mut before = runner.bodies().to_vec();
        let mut closest = f32::INFINITY;
        runner.run(|r| {
            let after = r.bodies();
            closest = closest.min(closest_approach(before[0].position, after[0].position, before[1].position, after[1].position));
            before = after.to_vec();
        });
        // Grazing passes slide along the velocity obstacle's edge, where f32 rounding (RVO2's
        // arithmetic, which this core follows step for step) can cost a few parts in 10^4.
        prop_assert!(closest >= combined * (1.0 - 1e-3), "closest approach {closest} < {combined}\n{}", as_toml(&setup));
        // Exactly collinear head-on pairs can stall face to face (RVO2 does the same). Goals
        // less than a step's travel clear of each other can't be settled into either: the
        // robot whose goal is beside the other's overshoots into the velocity obstacle and
        // orbits the parked robot for good (RVO2 too, on every such case replayed), or creeps
        // in at the clearance over the time horizon. Any other pair gets past each other.
        let collinear = (angle_b - angle_a).sin().abs() < 1e-3;
        let goal_clearance = setup.robots[0].goal.distance(setup.robots[1].goal) - combined;
        let settles = goal_clearance >= speed * dt;
        prop_assert!(
            collinear || !settles || runner.all_arrived(),
            "not arrived after {} steps\n{}", runner.tick(), as_toml(&setup)
        );
    }

    /// A slow robot that must go around a convex polygon never enters it.
    #[test]
    fn slow_robot_never_enters_a_convex_polygon(
        sides in 3u32..9,
        size in 1.0f32..6.0,
        rotation in 0.0f32..std::f32::consts::TAU,
        approach in 0.0f32..std::f32::consts::TAU,
        offset in -1.5f32..1.5,
        radius in 0.1f32..1.0,
        max_speed in 0.2f32..1.0,
        time_horizon in 0.5f32..5.0,
        dt in 0.05f32..0.25,
    ) {
        let (closest, replay) = closest_to_polygon(sides, size, rotation, approach, offset, radius, max_speed, time_horizon, dt);
        prop_assert!(closest >= radius - 1e-3, "came within {closest} of the polygon, radius {radius}\n{replay}");
    }
}

/// The closest a robot of `radius` comes to a regular polygon it must get around.
#[allow(clippy::too_many_arguments)]
fn closest_to_polygon(
    sides: u32,
    size: f32,
    rotation: f32,
    approach: f32,
    offset: f32,
    radius: f32,
    max_speed: f32,
    time_horizon: f32,
    dt: f32,
) -> (f32, String) {
    let polygon: Vec<Vec2> = (0..sides)
        .map(|i| {
            let angle = rotation + i as f32 * std::f32::consts::TAU / sides as f32;
            size * Vec2::new(angle.cos(), angle.sin())
        })
        .collect();
    let unit = Vec2::new(approach.cos(), approach.sin());
    let across = Vec2::new(-unit.y, unit.x) * offset * size;
    let start = -unit * (size + radius + 3.0) + across;
    let goal = unit * (size + radius + 3.0) - across;
    let robots = vec![RobotSpec {
        start,
        goal,
        params: params(radius, max_speed, time_horizon),
    }];
    let setup = scenario(dt, robots, vec![Obstacle::Polygon(polygon.clone())], 3000);
    let mut runner = Runner::new(&setup);
    let mut before = runner.bodies()[0].position;
    let mut closest = f32::INFINITY;
    runner.run(|r| {
        let after = r.bodies()[0].position;
        for i in 0..polygon.len() {
            let edge = (polygon[i], polygon[(i + 1) % polygon.len()]);
            closest = closest.min(segment_distance(before, after, edge.0, edge.1));
        }
        closest = closest.min(polygon_signed_distance(&polygon, after));
        before = after;
    });
    (closest, as_toml(&setup))
}

/// The scenario as TOML, exact to the bit, so that a failing case can be replayed with
/// `swarm step-log` and compared with RVO2.
fn as_toml(scenario: &Scenario) -> String {
    let mut text = format!(
        "name = \"replay\"\ndt = {:?}\nmax_steps = {}\n",
        scenario.dt, scenario.max_steps
    );
    for robot in &scenario.robots {
        let p = robot.params;
        text += &format!(
            "[[agents]]\nstart = [{:?}, {:?}]\ngoal = [{:?}, {:?}]\nradius = {:?}\nmax_speed = {:?}\n\
             time_horizon = {:?}\ntime_horizon_obst = {:?}\nneighbor_dist = {:?}\n\
             max_accel = \"inf\"\ngoal_tolerance = {:?}\narrival_speed = \"inf\"\n",
            robot.start.x,
            robot.start.y,
            robot.goal.x,
            robot.goal.y,
            p.radius,
            p.max_speed,
            p.time_horizon,
            p.time_horizon_obst,
            p.neighbor_dist,
            p.goal_tolerance
        );
    }
    for obstacle in scenario.obstacle_polygons() {
        let vertices: Vec<String> = obstacle.iter().map(|v| format!("[{:?}, {:?}]", v.x, v.y)).collect();
        text += &format!("[[obstacles]]\nvertices = [{}]\n", vertices.join(", "));
    }
    text
}
