//! Integration tests of the TOML scenario loader: the built-in scenarios load, and every
//! mistake in a scenario text is reported at the right line, with the right key and a message
//! that says what is wrong.
//!
//! The scenario texts are written inline, starting on the raw string's first line, so that
//! line N of the text is the N-th line of the literal.

use glam::Vec2;
use world::scenario::{BUILTIN, Motion, MoverShape, Obstacle, OrcaVariant, Scenario, ScenarioError};

/// Loads a text that must be valid.
fn load(text: &str) -> Scenario {
    match Scenario::from_toml(text, "test.toml") {
        Ok(scenario) => scenario,
        Err(error) => panic!("expected the scenario to load, got: {error}"),
    }
}

/// Loads a text that must be invalid, and returns the error.
fn error(text: &str) -> ScenarioError {
    match Scenario::from_toml(text, "test.toml") {
        Ok(scenario) => panic!("expected an error, got a scenario: {scenario:?}"),
        Err(error) => error,
    }
}

/// Checks the error's line, key and that its message contains `word`.
#[track_caller]
fn assert_error(error: &ScenarioError, line: usize, key: &str, word: &str) {
    assert_eq!(error.file, "test.toml", "file of {error}");
    assert_eq!(error.line, line, "line of {error}");
    assert_eq!(error.key, key, "key of {error}");
    assert!(
        error.message.contains(word),
        "message of {error} should contain {word:?}"
    );
}

/// The minimal valid scenario; every test below is a variation of it.
const MINIMAL: &str = r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#;

#[test]
fn minimal_scenario_loads_with_default_parameters() {
    let scenario = load(MINIMAL);
    assert_eq!(scenario.name, "t");
    assert_eq!(scenario.dt, 0.1);
    assert_eq!(scenario.max_steps, 10);
    assert_eq!(scenario.orca, OrcaVariant::Corrected);
    assert_eq!(scenario.robots.len(), 1);
    assert_eq!(scenario.robots[0].start, Vec2::new(0.0, 0.0));
    assert_eq!(scenario.robots[0].goal, Vec2::new(5.0, 0.0));
    assert_eq!(scenario.robots[0].params, world::scenario::RobotParams::DEFAULT);
    assert!(scenario.obstacles.is_empty());
    assert!(scenario.movers.is_empty());
}

#[test]
fn error_display_is_file_line_key_message() {
    let error = ScenarioError {
        file: "f.toml".into(),
        line: 7,
        key: "agents[1].radius".into(),
        message: "must be positive".into(),
    };
    assert_eq!(error.to_string(), "f.toml:7: `agents[1].radius`: must be positive");
    let syntax = ScenarioError {
        key: String::new(),
        ..error
    };
    assert_eq!(syntax.to_string(), "f.toml:7: must be positive");
}

// 1. Built-in scenarios.

#[test]
fn every_builtin_scenario_loads_has_robots_and_is_named_after_itself() {
    assert!(!BUILTIN.is_empty());
    for (name, _) in BUILTIN {
        let scenario = match Scenario::load(name) {
            Ok(scenario) => scenario,
            Err(error) => panic!("built-in scenario `{name}` does not load: {error}"),
        };
        assert!(!scenario.robots.is_empty(), "built-in scenario `{name}` has no robots");
        assert_eq!(scenario.name, *name, "name field of built-in scenario `{name}`");
        assert!(scenario.dt > 0.0, "dt of `{name}`");
        assert!(scenario.max_steps > 0, "max_steps of `{name}`");
    }
}

#[test]
fn builtin_names_are_unique() {
    let mut names: Vec<&str> = BUILTIN.iter().map(|(name, _)| *name).collect();
    names.sort_unstable();
    names.dedup();
    assert_eq!(names.len(), BUILTIN.len());
}

#[test]
fn unknown_scenario_name_is_a_load_error() {
    let error = Scenario::load("no-such-scenario-or-file").unwrap_err();
    assert!(matches!(error, world::scenario::LoadError::Unknown(_)), "{error}");
    assert!(error.to_string().contains("circle"), "lists the built-ins: {error}");
}

// 2. Unknown keys.

#[test]
fn unknown_top_level_key_is_an_error_at_its_line() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10
colour = "red"

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 4, "colour", "unknown key");
}

#[test]
fn unknown_key_in_defaults_is_an_error_at_its_line() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[defaults]
radius = 1.0
raduis = 1.0

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 7, "defaults.raduis", "unknown key");
}

#[test]
fn unknown_key_in_second_agent_names_its_index_and_line() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[agents]]
start = [0.0, 10.0]
goal = [5.0, 10.0]
raduis = 1.0
"#,
    );
    assert_error(&e, 12, "agents[1].raduis", "unknown key");
}

#[test]
fn unknown_key_in_obstacle_and_sensing_are_errors() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[obstacles]]
center = [20.0, 0.0]
radius = 2.0
colour = "grey"
"#,
    );
    assert_error(&e, 12, "obstacles[0].colour", "unknown key");

    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[sensing]
range = 10.0
rnage = 10.0
"#,
    );
    assert_error(&e, 11, "sensing.rnage", "unknown key");
}

// 3. Negative radius.

#[test]
fn negative_radius_in_defaults_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[defaults]
radius = -1.0

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 6, "defaults.radius", "positive");
}

#[test]
fn negative_radius_in_agent_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
radius = -1.0
"#,
    );
    assert_error(&e, 8, "agents[0].radius", "positive");
}

#[test]
fn zero_radius_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
radius = 0.0
"#,
    );
    assert_error(&e, 8, "agents[0].radius", "positive");
}

// 4. Time step.

#[test]
fn zero_dt_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 2, "dt", "positive");
}

#[test]
fn negative_dt_is_an_error() {
    let e = error(
        r#"name = "t"
dt = -0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 2, "dt", "positive");
}

// 5. Non-finite numbers.

#[test]
fn nan_radius_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
radius = nan
"#,
    );
    assert_error(&e, 8, "agents[0].radius", "finite");
}

#[test]
fn infinite_start_coordinate_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [inf, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 6, "agents[0].start", "finite");
}

#[test]
fn infinite_dt_is_an_error() {
    let e = error(
        r#"name = "t"
dt = inf
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 2, "dt", "finite");
}

#[test]
fn number_too_large_for_f32_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [1e300, 0.0]
"#,
    );
    assert_error(&e, 7, "agents[0].goal", "too large");
}

// 6. Polygon orientation.

#[test]
fn clockwise_polygon_obstacle_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[obstacles]]
vertices = [[10.0, 10.0], [10.0, 20.0], [20.0, 20.0], [20.0, 10.0]]
"#,
    );
    assert_error(&e, 10, "obstacles[0].vertices", "clockwise");
}

#[test]
fn counter_clockwise_polygon_obstacle_loads() {
    let scenario = load(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[obstacles]]
vertices = [[10.0, 10.0], [20.0, 10.0], [20.0, 20.0], [10.0, 20.0]]

[[obstacles]]
vertices = [[-10.0, 5.0], [10.0, 5.0]]
"#,
    );
    assert_eq!(scenario.obstacles.len(), 2);
    assert_eq!(
        scenario.obstacles[0],
        Obstacle::Polygon(vec![
            Vec2::new(10.0, 10.0),
            Vec2::new(20.0, 10.0),
            Vec2::new(20.0, 20.0),
            Vec2::new(10.0, 20.0),
        ])
    );
    assert_eq!(
        scenario.obstacles[1],
        Obstacle::Polygon(vec![Vec2::new(-10.0, 5.0), Vec2::new(10.0, 5.0)])
    );
}

#[test]
fn degenerate_polygons_are_errors() {
    // One vertex.
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[obstacles]]
vertices = [[10.0, 10.0]]
"#,
    );
    assert_error(&e, 10, "obstacles[0].vertices", "at least 2");

    // Three vertices on a line.
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[obstacles]]
vertices = [[10.0, 10.0], [20.0, 10.0], [30.0, 10.0]]
"#,
    );
    assert_error(&e, 10, "obstacles[0].vertices", "no area");

    // A repeated vertex.
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[obstacles]]
vertices = [[10.0, 10.0], [20.0, 10.0], [20.0, 10.0], [10.0, 20.0]]
"#,
    );
    assert_error(&e, 10, "obstacles[0].vertices", "same point");
}

// 7. Robots starting inside obstacles.

#[test]
fn robot_starting_inside_polygon_obstacle_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[obstacles]]
vertices = [[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]]
"#,
    );
    assert_error(&e, 6, "agents[0].start", "inside");
    assert!(e.message.contains("obstacles[0]"), "{e}");
}

#[test]
fn robot_starting_inside_disc_obstacle_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[obstacles]]
center = [20.0, 20.0]
radius = 1.0

[[obstacles]]
center = [1.0, 0.0]
radius = 3.0
"#,
    );
    assert_error(&e, 6, "agents[0].start", "inside");
    assert!(e.message.contains("obstacles[1]"), "{e}");
}

#[test]
fn robot_whose_disc_reaches_into_an_obstacle_is_an_error() {
    // The centre is outside the square, 1 m from its edge, but the robot's radius is 1.5.
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [-6.0, 0.0]
goal = [-10.0, 0.0]

[[obstacles]]
vertices = [[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]]
"#,
    );
    assert_error(&e, 6, "agents[0].start", "inside");
}

#[test]
fn robot_clear_of_obstacles_loads() {
    let scenario = load(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [-7.0, 0.0]
goal = [-10.0, 0.0]

[[obstacles]]
vertices = [[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]]

[[obstacles]]
center = [-7.0, 10.0]
radius = 2.0
sides = 8
"#,
    );
    assert_eq!(
        scenario.obstacles[1],
        Obstacle::Disc {
            center: Vec2::new(-7.0, 10.0),
            radius: 2.0,
            sides: 8
        }
    );
}

#[test]
fn obstacle_without_shape_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[obstacles]]
center = [20.0, 20.0]
"#,
    );
    assert_error(&e, 9, "obstacles[0]", "radius");
}

// 8. Robots starting overlapping.

#[test]
fn overlapping_robots_are_an_error_at_the_second_start() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[agents]]
start = [2.0, 0.0]
goal = [5.0, 5.0]
"#,
    );
    assert_error(&e, 10, "agents[1].start", "overlapping");
    assert!(e.message.contains("robots 0 and 1"), "{e}");
}

#[test]
fn overlapping_robots_are_reported_at_the_later_entry_whatever_their_x_order() {
    // The second entry lies left of the first: still the second is named.
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [2.0, 0.0]
goal = [5.0, 0.0]

[[agents]]
start = [0.0, 1.0]
goal = [5.0, 5.0]
"#,
    );
    assert_error(&e, 10, "agents[1].start", "overlapping");
}

#[test]
fn overlap_uses_each_robots_own_radius() {
    // 3 m apart: radii 1.5 + 1.5 just touch (allowed), 1.5 + 2.0 overlap.
    load(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [0.0, -5.0]

[[agents]]
start = [3.0, 0.0]
goal = [3.0, -5.0]
"#,
    );
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [0.0, -5.0]

[[agents]]
start = [10.0, 0.0]
goal = [10.0, -5.0]

[[agents]]
start = [3.0, 0.0]
goal = [3.0, -5.0]
radius = 2.0
"#,
    );
    assert_error(&e, 14, "agents[2].start", "overlapping");
}

// 9. Syntax errors.

#[test]
fn toml_syntax_error_has_line_and_no_key() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_eq!(e.line, 3, "{e}");
    assert_eq!(e.key, "", "{e}");
    assert!(!e.message.is_empty());
    assert_eq!(e.to_string(), format!("test.toml:3: {}", e.message));
}

#[test]
fn duplicate_key_is_a_syntax_error_at_the_second_one() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10
dt = 0.2

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_eq!(e.line, 4, "{e}");
    assert_eq!(e.key, "", "{e}");
}

// 10. Missing keys.

#[test]
fn missing_dt_is_an_error() {
    let e = error(
        r#"name = "t"
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 1, "dt", "missing");
}

#[test]
fn missing_name_is_an_error() {
    let e = error(
        r#"dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 1, "name", "missing");
}

#[test]
fn missing_max_steps_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 1, "max_steps", "missing");
}

#[test]
fn agent_without_goal_is_an_error_at_its_table() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[agents]]
start = [0.0, 10.0]
"#,
    );
    assert_error(&e, 9, "agents[1].goal", "missing");
}

#[test]
fn scenario_without_robots_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10
"#,
    );
    assert_eq!(e.key, "", "{e}");
    assert!(e.message.contains("no robots"), "{e}");
}

// 11. "inf" and the ORCA variant.

#[test]
fn max_accel_inf_string_is_infinity() {
    let scenario = load(
        r#"name = "t"
dt = 0.1
max_steps = 10

[defaults]
max_accel = 20.0

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
max_accel = "inf"

[[agents]]
start = [0.0, 10.0]
goal = [5.0, 10.0]
"#,
    );
    assert_eq!(scenario.robots[0].params.max_accel, f32::INFINITY);
    assert_eq!(scenario.robots[1].params.max_accel, 20.0);
}

#[test]
fn max_accel_toml_inf_float_is_infinity() {
    let scenario = load(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
max_accel = inf
"#,
    );
    assert_eq!(scenario.robots[0].params.max_accel, f32::INFINITY);
}

#[test]
fn max_accel_other_string_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[defaults]
max_accel = "fast"

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 6, "defaults.max_accel", "\"inf\"");
}

#[test]
fn orca_rvo2_parses() {
    let scenario = load(
        r#"name = "t"
dt = 0.1
max_steps = 10
orca = "rvo2"

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_eq!(scenario.orca, OrcaVariant::Rvo2);
}

#[test]
fn orca_corrected_parses() {
    let scenario = load(
        r#"name = "t"
dt = 0.1
max_steps = 10
orca = "corrected"

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_eq!(scenario.orca, OrcaVariant::Corrected);
}

#[test]
fn unknown_orca_variant_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10
orca = "x"

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 4, "orca", "rvo2");
}

// 12. Generators.

#[test]
fn circle_generator_gives_count_robots_with_antipodal_goals() {
    let scenario = load(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[circle]]
count = 8
radius = 10.0
"#,
    );
    assert_eq!(scenario.robots.len(), 8);
    for (i, robot) in scenario.robots.iter().enumerate() {
        assert!(
            (robot.goal + robot.start).length() < 1e-4,
            "robot {i}: goal {} is not -start {}",
            robot.goal,
            robot.start
        );
        assert!(
            (robot.start.length() - 10.0).abs() < 1e-4,
            "robot {i} at {}",
            robot.start
        );
        assert_eq!(robot.params, world::scenario::RobotParams::DEFAULT);
    }
    // Evenly spaced, starting at angle 0.
    assert!((scenario.robots[0].start - Vec2::new(10.0, 0.0)).length() < 1e-4);
    assert!((scenario.robots[2].start - Vec2::new(0.0, 10.0)).length() < 1e-4);
}

/// `[[random]]` with `extra` lines after its keys.
fn random_block(extra: &str) -> String {
    format!(
        "name = \"t\"\ndt = 0.1\nmax_steps = 10\nseed = 3\n\n[[random]]\ncount = 12\nsize = [40.0, 20.0]\ncenter = [5.0, 5.0]\n{extra}"
    )
}

#[test]
fn random_generator_places_robots_apart_inside_its_rectangle_the_same_each_time() {
    let scenario = load(&random_block("radius = 1.0\n"));
    assert_eq!(scenario.robots.len(), 12);
    let inside = |p: Vec2| (p.x - 5.0).abs() <= 20.0 && (p.y - 5.0).abs() <= 10.0;
    for (i, robot) in scenario.robots.iter().enumerate() {
        assert!(inside(robot.start) && inside(robot.goal), "robot {i}: {robot:?}");
        assert_eq!(robot.params.radius, 1.0);
        for other in &scenario.robots[..i] {
            // A diameter and a metre apart by default.
            assert!(
                robot.start.distance(other.start) >= 3.0,
                "starts too close: {robot:?} {other:?}"
            );
            assert!(
                robot.goal.distance(other.goal) >= 3.0,
                "goals too close: {robot:?} {other:?}"
            );
        }
    }
    assert_eq!(
        scenario.robots,
        load(&random_block("radius = 1.0\n")).robots,
        "another layout from the same text"
    );
    // The scenario's seed draws the layout unless `layout_seed` does.
    let reseeded = load(&random_block("radius = 1.0\n").replace("seed = 3", "seed = 4"));
    assert_ne!(scenario.robots, reseeded.robots);
    let pinned = |seed: u32| {
        load(&random_block("radius = 1.0\nlayout_seed = 9\n").replace("seed = 3", &format!("seed = {seed}")))
    };
    assert_eq!(pinned(3).robots, pinned(4).robots, "layout_seed did not pin the layout");
}

#[test]
fn random_generator_that_cannot_fit_its_robots_says_so() {
    let e = error(&random_block("spacing = 30.0\n"));
    assert_error(&e, 7, "random[0].count", "do not fit 40 x 20 m, 30 m apart");
    let e = error(&random_block("").replace("size = [40.0, 20.0]", "size = [40.0, 0.0]"));
    assert_error(&e, 8, "random[0].size", "must be positive");
}

#[test]
fn circle_generator_with_center_and_robot_radius() {
    let scenario = load(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[circle]]
count = 4
radius = 10.0
center = [5.0, -5.0]
robot_radius = 0.5
max_speed = 3.0
"#,
    );
    assert_eq!(scenario.robots.len(), 4);
    let center = Vec2::new(5.0, -5.0);
    for robot in &scenario.robots {
        assert!((robot.goal - center + (robot.start - center)).length() < 1e-4);
        assert_eq!(robot.params.radius, 0.5);
        assert_eq!(robot.params.max_speed, 3.0);
    }
}

#[test]
fn grid_generator_places_rows_and_columns() {
    let scenario = load(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[grid]]
origin = [0.0, 0.0]
rows = 2
columns = 3
spacing = [2.0, 3.0]
goal_offset = [10.0, 0.0]
radius = 0.5
"#,
    );
    assert_eq!(scenario.robots.len(), 6);
    let mut starts: Vec<(f32, f32)> = Vec::new();
    for robot in &scenario.robots {
        assert_eq!(robot.goal, robot.start + Vec2::new(10.0, 0.0));
        assert_eq!(robot.params.radius, 0.5);
        starts.push((robot.start.x, robot.start.y));
    }
    starts.sort_by(|a, b| a.partial_cmp(b).unwrap());
    assert_eq!(
        starts,
        vec![(0.0, 0.0), (0.0, 3.0), (2.0, 0.0), (2.0, 3.0), (4.0, 0.0), (4.0, 3.0)]
    );
}

#[test]
fn grid_generator_with_common_goal_and_scalar_spacing() {
    let scenario = load(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[grid]]
origin = [1.0, 1.0]
rows = 2
columns = 2
spacing = 4
goal = [50.0, 50.0]
"#,
    );
    assert_eq!(scenario.robots.len(), 4);
    let mut starts: Vec<(f32, f32)> = Vec::new();
    for robot in &scenario.robots {
        assert_eq!(robot.goal, Vec2::new(50.0, 50.0));
        starts.push((robot.start.x, robot.start.y));
    }
    starts.sort_by(|a, b| a.partial_cmp(b).unwrap());
    assert_eq!(starts, vec![(1.0, 1.0), (1.0, 5.0), (5.0, 1.0), (5.0, 5.0)]);
}

#[test]
fn grid_with_both_goal_and_goal_offset_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[grid]]
origin = [0.0, 0.0]
rows = 2
columns = 3
spacing = [2.0, 3.0]
goal = [10.0, 0.0]
goal_offset = [10.0, 0.0]
radius = 0.5
"#,
    );
    assert_error(&e, 5, "grid[0]", "not both");
}

#[test]
fn grid_without_goal_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[grid]]
origin = [0.0, 0.0]
rows = 2
columns = 3
spacing = [2.0, 3.0]
radius = 0.5
"#,
    );
    assert_error(&e, 5, "grid[0]", "goal_offset");
}

#[test]
fn overlapping_grid_robots_are_an_error() {
    // Default radius 1.5, 2 m apart.
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[grid]]
origin = [0.0, 0.0]
rows = 1
columns = 2
spacing = 2.0
goal_offset = [10.0, 0.0]
"#,
    );
    assert_eq!(e.line, 5, "{e}");
    assert!(e.key.starts_with("grid[0]"), "{e}");
    assert!(e.message.contains("overlapping"), "{e}");
}

// 13. Integers and floats.

#[test]
fn integer_is_accepted_where_a_float_is_expected() {
    let scenario = load(
        r#"name = "t"
dt = 1
max_steps = 10

[[agents]]
start = [0, 0]
goal = [5, 0]
radius = 2
"#,
    );
    assert_eq!(scenario.dt, 1.0);
    assert_eq!(scenario.robots[0].start, Vec2::new(0.0, 0.0));
    assert_eq!(scenario.robots[0].goal, Vec2::new(5.0, 0.0));
    assert_eq!(scenario.robots[0].params.radius, 2.0);
}

#[test]
fn float_where_an_integer_is_expected_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
max_neighbors = 2.5
"#,
    );
    assert_error(&e, 8, "agents[0].max_neighbors", "integer");
}

#[test]
fn negative_integer_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = -10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 3, "max_steps", "non-negative");
}

#[test]
fn string_where_a_number_is_expected_is_an_error() {
    let e = error(
        r#"name = "t"
dt = "0.1"
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 2, "dt", "string");
}

#[test]
fn point_with_three_numbers_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 6, "agents[0].start", "3 numbers");
}

#[test]
fn toml_number_forms_are_read() {
    // Underscores, exponents, hexadecimal integers.
    let scenario = load(
        r#"name = "t"
dt = 1e-1
max_steps = 1_000
seed = 0xff

[[agents]]
start = [0.0, 0.0]
goal = [1_000.5, 0.0]
"#,
    );
    assert_eq!(scenario.dt, 0.1);
    assert_eq!(scenario.max_steps, 1000);
    assert_eq!(scenario.seed, 255);
    assert_eq!(scenario.robots[0].goal, Vec2::new(1000.5, 0.0));
}

// 14. Movers.

#[test]
fn mover_loads() {
    let scenario = load(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[movers]]
radius = 2.0
waypoints = [[20.0, 0.0], [20.0, 10.0]]
speed = 1.0
motion = "loop"

[[movers]]
vertices = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]
waypoints = [[-20.0, 0.0]]
speed = 0
"#,
    );
    assert_eq!(scenario.movers.len(), 2);
    assert_eq!(scenario.movers[0].shape, MoverShape::Disc(2.0));
    assert_eq!(
        scenario.movers[0].waypoints,
        vec![Vec2::new(20.0, 0.0), Vec2::new(20.0, 10.0)]
    );
    assert_eq!(scenario.movers[0].speed, 1.0);
    assert_eq!(scenario.movers[0].motion, Motion::Loop);
    assert!(matches!(scenario.movers[1].shape, MoverShape::Polygon(ref v) if v.len() == 4));
    assert_eq!(scenario.movers[1].motion, Motion::BackAndForth);
}

#[test]
fn mover_with_unknown_motion_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[movers]]
radius = 2.0
waypoints = [[20.0, 0.0], [20.0, 10.0]]
speed = 1.0
motion = "sideways"
"#,
    );
    assert_error(&e, 13, "movers[0].motion", "back-and-forth");
}

#[test]
fn mover_without_waypoints_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[movers]]
radius = 2.0
speed = 1.0
"#,
    );
    assert_error(&e, 9, "movers[0].waypoints", "missing");
}

#[test]
fn mover_with_empty_waypoints_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[movers]]
radius = 2.0
waypoints = []
speed = 1.0
"#,
    );
    assert_error(&e, 11, "movers[0].waypoints", "at least one");
}

#[test]
fn mover_with_bad_waypoint_names_its_index() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[movers]]
radius = 2.0
waypoints = [[20.0, 0.0], [20.0, nan]]
speed = 1.0
"#,
    );
    assert_error(&e, 11, "movers[0].waypoints[1]", "finite");
}

// Sensing and medium.

#[test]
fn sensing_and_medium_are_read() {
    let scenario = load(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[sensing]
position_sigma = 0.1
velocity_sigma = 0.2
range = "inf"
dropout = 0.5

[medium]
range = 30.0
loss = 0.25
delay_ticks = 3
"#,
    );
    assert_eq!(scenario.sensing.position_sigma, 0.1);
    assert_eq!(scenario.sensing.velocity_sigma, 0.2);
    assert_eq!(scenario.sensing.range, f32::INFINITY);
    assert_eq!(scenario.sensing.dropout, 0.5);
    assert_eq!(scenario.medium.range, 30.0);
    assert_eq!(scenario.medium.loss, 0.25);
    assert_eq!(scenario.medium.delay_ticks, 3);
}

#[test]
fn the_lidar_and_odometry_are_read_and_bounded() {
    let head = "name = \"t\"\ndt = 0.1\nmax_steps = 10\n\n[[agents]]\nstart = [0.0, 0.0]\ngoal = [5.0, 0.0]\n\n";
    let scenario = load(&format!(
        "{head}[sensing.lidar]\nbeams = 360\nrange = 8.0\nrange_sigma = 0.01\ndropout = 0.1\n\n\
         [sensing.odometry]\nscale_sigma = 0.02\nstep_sigma = 0.0\nbias_walk = 0.001\n"
    ));
    let (lidar, odometry) = (scenario.sensing.lidar, scenario.sensing.odometry);
    assert_eq!(
        (lidar.beams, lidar.range, lidar.range_sigma, lidar.dropout),
        (360, 8.0, 0.01, 0.1)
    );
    assert_eq!(
        (odometry.scale_sigma, odometry.step_sigma, odometry.bias_walk),
        (0.02, 0.0, 0.001)
    );
    // Unset, the defaults: a TurtleBot's order of LIDAR.
    let plain = load(head);
    assert_eq!(plain.sensing.lidar, world::lidar::Lidar::default());
    for (line, key, word) in [
        ("beams = 0", "sensing.lidar.beams", "not 1 to 1440"),
        ("beams = 5000", "sensing.lidar.beams", "not 1 to 1440"),
        ("range = 0.0", "sensing.lidar.range", "positive"),
        ("range = \"inf\"", "sensing.lidar.range", "expected a number"),
        ("dropout = 2.0", "sensing.lidar.dropout", "between 0 and 1"),
        ("mirrors = 2", "sensing.lidar.mirrors", "unknown"),
    ] {
        let e = error(&format!("{head}[sensing.lidar]\n{line}\n"));
        assert_error(&e, 10, key, word);
    }
    let e = error(&format!("{head}[sensing.odometry]\nscale_sigma = -0.1\n"));
    assert_error(&e, 10, "sensing.odometry.scale_sigma", "negative");
}

#[test]
fn probability_above_one_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[medium]
loss = 1.5
"#,
    );
    assert_error(&e, 10, "medium.loss", "between 0 and 1");
}

/// Too large for a u32, or fitting one but overflowing `delay_ticks + 2` in the agent (once
/// accepted): the delay is bounded where it is read.
#[test]
fn medium_delay_ticks_too_large_names_its_key_and_line() {
    for ticks in ["5000000000", "4294967295", "36001"] {
        let e = error(&format!(
            "name = \"t\"\ndt = 0.1\nmax_steps = 10\n\n[[agents]]\nstart = [0.0, 0.0]\ngoal = [5.0, 0.0]\n\n[medium]\ndelay_ticks = {ticks}\n"
        ));
        assert_error(&e, 10, "medium.delay_ticks", "more than 36000");
    }
}

// Narrowing to f32.

#[test]

fn dt_that_rounds_to_zero_in_f32_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 1e-50
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 2, "dt", "positive");
}

#[test]

fn radius_that_rounds_to_zero_in_f32_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
radius = 1e-50
"#,
    );
    assert_error(&e, 8, "agents[0].radius", "positive");
}

#[test]
fn robot_starting_inside_a_mover_is_an_error() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.5, 0.0]
goal = [5.0, 0.0]

[[movers]]
radius = 1.0
waypoints = [[0.0, 0.0], [0.0, 10.0]]
speed = 1.0
"#,
    );
    assert_eq!((e.line, e.key.as_str()), (6, "agents[0].start"));
    assert!(e.message.contains("movers[0]"), "{e}");
}

#[test]
fn pref_speed_given_in_defaults_survives_a_max_speed_override() {
    let scenario = Scenario::from_toml(
        r#"name = "t"
dt = 0.1
max_steps = 10

[defaults]
pref_speed = 1.0

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
max_speed = 3.0
"#,
        "t.toml",
    )
    .unwrap();
    assert_eq!(scenario.robots[0].params.max_speed, 3.0);
    assert_eq!(scenario.robots[0].params.pref_speed, 1.0);
}

#[test]
fn grid_without_goal_is_an_error_even_when_empty() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]

[[grid]]
origin = [10.0, 10.0]
rows = 0
columns = 3
spacing = 2.0
"#,
    );
    assert_eq!((e.line, e.key.as_str()), (9, "grid[0]"));
    assert!(e.message.contains("goal"), "{e}");
}

#[test]
fn a_word_outside_its_choices_is_an_error_naming_them_at_its_line() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[defaults]
approach = "glide"

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(
        &e,
        6,
        "defaults.approach",
        r#"expected "brake" or "rvo2", found "glide""#,
    );
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10
orca = "fixed"

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 4, "orca", r#"expected "rvo2" or "corrected", found "fixed""#);
}

#[test]
fn avoidance_and_fuzzy_knobs_load_and_are_off_by_default() {
    let plain = load(MINIMAL);
    assert_eq!(plain.avoidance, world::scenario::Avoidance::default());
    assert!(!plain.avoidance.any());
    assert!(!plain.fuzzy.departs_from_paper());
    let tuned = load(
        r#"name = "t"
dt = 0.1
max_steps = 10

[avoidance]
acceleration = true
uncertainty = true
margin_sigmas = 2.5
clearance = 0.2
clearance_steps = 0.5
horizon = "physical"

[fuzzy]
shares = "reciprocal"
prediction = "off"
scaling = "clamped"
inputs = "absolute"
absolute_speed = 25.0
movers = true

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    let a = tuned.avoidance;
    assert!(a.acceleration && a.uncertainty);
    assert_eq!((a.margin_sigmas, a.clearance, a.clearance_steps), (2.5, 0.2, 0.5));
    assert_eq!(a.horizon, world::scenario::Horizon::Physical);
    assert_eq!(tuned.fuzzy.shares, world::scenario::Shares::Reciprocal);
    assert_eq!(tuned.fuzzy.prediction, world::scenario::Prediction::Off);
    assert_eq!(tuned.fuzzy.inputs, world::scenario::Inputs::Absolute);
    assert_eq!(tuned.fuzzy.absolute_speed, 25.0);
    assert!(tuned.fuzzy.movers && tuned.fuzzy.departs_from_paper());
}

#[test]
fn a_robust_knob_in_an_rvo2_scenario_is_an_error_at_its_line() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10
orca = "rvo2"

[avoidance]
margin_sigmas = 2.0
acceleration = true

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 8, "avoidance.acceleration", "rvo2");
    // Turning a knob off stays allowed.
    load(
        r#"name = "t"
dt = 0.1
max_steps = 10
orca = "rvo2"

[avoidance]
horizon = "fixed"
acceleration = false

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
}

#[test]
fn a_negative_margin_or_unknown_knob_is_an_error_at_its_line() {
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[avoidance]
margin_sigmas = -1.0

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 6, "avoidance.margin_sigmas", "negative");
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[avoidance]
acceleration = "yes"

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(&e, 6, "avoidance.acceleration", "true or false");
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[fuzzy]
shares = "fair"

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_error(
        &e,
        6,
        "fuzzy.shares",
        r#"expected "paper", "reciprocal" or "half", found "fair""#,
    );
    let e = error(
        r#"name = "t"
dt = 0.1
max_steps = 10

[avoidance]
brakes = true

[[agents]]
start = [0.0, 0.0]
goal = [5.0, 0.0]
"#,
    );
    assert_eq!((e.line, e.key.as_str()), (6, "avoidance.brakes"), "{e}");
}

#[test]
fn robust_presets_turn_their_parts_on_and_refuse_rvo2_scenarios() {
    use world::scenario::{Algorithm, Avoidance, Prediction, PresetError, Shares};
    let circle = Scenario::load("circle").unwrap();
    assert_eq!(Algorithm::Orca.configure(circle.clone()).unwrap(), circle);
    assert_eq!(Algorithm::OrcaFl.configure(circle.clone()).unwrap(), circle);
    let robust = Algorithm::OrcaRobust.configure(circle.clone()).unwrap();
    assert_eq!(robust.avoidance, Avoidance::robust());
    assert_eq!(robust.fuzzy, circle.fuzzy);
    let fl = Algorithm::OrcaFlRobust.configure(circle.clone()).unwrap();
    assert_eq!(
        (fl.fuzzy.shares, fl.fuzzy.prediction),
        (Shares::Reciprocal, Prediction::Reachable)
    );
    let rvo2 = Scenario::load("rvo2-circle").unwrap();
    let refused = Algorithm::OrcaRobust.configure(rvo2).unwrap_err();
    assert!(matches!(refused, PresetError::Rvo2Scenario { .. }));
    assert!(refused.to_string().contains("--algorithm orca-robust"), "{refused}");
    for algorithm in Algorithm::ALL {
        assert_eq!(Algorithm::from_name(algorithm.name()), Some(algorithm));
    }
}

#[test]
fn the_physical_horizon_covers_both_robots_closing_and_braking() {
    let mut circle = Scenario::load("circle").unwrap();
    assert_eq!(circle.neighbor_limits(0), (15.0, 10));
    circle.avoidance.horizon = world::scenario::Horizon::Physical;
    // 2 + 2 m of radii, 2 s at 10 + 10 m/s, 2.5 m of braking each (10²/(2 x 20)): the same
    // for every robot.
    let (range, count) = circle.neighbor_limits(0);
    assert!((range - 49.0).abs() < 1e-4, "{range}");
    assert_eq!(count, circle.robots.len() - 1);
    assert_eq!(circle.neighbor_limits(7), (range, count));
    // Never beyond what the medium carries.
    circle.medium.range = 30.0;
    assert_eq!(circle.neighbor_limits(0).0, 30.0);
}

#[test]
fn a_mover_share_must_be_above_zero_and_at_most_one() {
    for (value, word) in [("0.0", "more than 0"), ("1.5", "between 0 and 1")] {
        let e = error(&format!(
            "name = \"t\"\ndt = 0.1\nmax_steps = 10\n\n[avoidance]\nmover_share = {value}\n\n[[agents]]\nstart = [0.0, 0.0]\ngoal = [5.0, 0.0]\n"
        ));
        assert_error(&e, 6, "avoidance.mover_share", word);
    }
    let half = load(
        "name = \"t\"\ndt = 0.1\nmax_steps = 10\n\n[avoidance]\nmover_share = 0.5\n\n[[agents]]\nstart = [0.0, 0.0]\ngoal = [5.0, 0.0]\n",
    );
    assert_eq!(half.avoidance.mover_share, 0.5);
}
