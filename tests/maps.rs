//! The mapped scenarios as the swarm runs them: a world, an observer and an agent process per
//! robot, each robot planning its own path on the map it was sent.

use crate::util::*;

/// Every robot of the maze reaches its goal through the maze's corridors, with robust ORCA-FL
/// and the scenario's sensing noise, touching no wall and no robot; the report counts
/// deadlocks.
#[test]
fn maze_robots_find_their_way_to_their_goals() {
    let (_, dir) = run("maze", "maze", &["--algorithm", "orca-fl-robust"]);
    let report = report(&dir);
    assert_eq!(report["arrived"], 8, "{report}");
    assert!(report["all_arrived_step"].is_u64(), "{report}");
    assert_eq!(report["collisions"]["total"], 0, "{report}");
    assert!(
        report["deadlocks"].is_u64() && report["per_robot"][0]["deadlocks"].is_u64(),
        "{report}"
    );
    // Through the maze, not across it: longer than the straight lines.
    let scenario = world::scenario::Scenario::load("maze").unwrap();
    let straight: f32 = scenario.robots.iter().map(|r| r.start.distance(r.goal)).sum::<f32>() / 8.0;
    let travelled = report["mean_path_length"].as_f64().unwrap();
    assert!(
        travelled > 1.1 * f64::from(straight),
        "{travelled} m against {straight} m straight"
    );
}

/// The gate in the wall, straight at the goals (the paper's robots) and on planned paths:
/// straight, the robots off the gate's line stay at the wall; planned, all get through.
#[test]
fn gate_robots_get_through_on_planned_paths_only() {
    let (_, dir) = run("gate-planned", "gate", &["--algorithm", "orca-robust"]);
    let planned = report(&dir);
    assert_eq!(planned["arrived"], 12, "{planned}");
    assert_eq!(planned["collisions"]["total"], 0, "{planned}");
    let (_, dir) = run(
        "gate-straight",
        "gate",
        &[
            "--algorithm",
            "orca-robust",
            "--route",
            "straight",
            "--max-steps",
            "600",
        ],
    );
    let straight = report(&dir);
    assert!(straight["arrived"].as_u64().unwrap() < 12, "{straight}");
    assert!(straight["deadlocks"].as_u64().unwrap() > 0, "{straight}");
    // Each listed with its robot and its first and last slow ticks: at least the 2 s of the
    // rule, each tick a step of 0.1 s.
    let first = &straight["deadlock_events"][0];
    let lasted = first["to_s"].as_f64().unwrap() - first["from_s"].as_f64().unwrap() + 0.1;
    assert!(first["robot"].is_u64() && lasted >= 2.0 - 1e-3, "{first}");
}

/// Robots that localise themselves by odometry and LIDAR in their own processes (the world
/// casts the scans, each agent fuses them against the map it was sent): all reach their
/// goals in the office, and the report has how far their beliefs were from the truth.
#[test]
fn office_robots_that_localize_by_lidar_find_their_way() {
    let (_, dir) = run(
        "office-lidar",
        "office",
        &["--algorithm", "orca-robust", "--sensing", "lidar"],
    );
    let report = report(&dir);
    assert_eq!(report["arrived"], 8, "{report}");
    assert_eq!(report["collisions"]["total"], 0, "{report}");
    assert_eq!(report["sensing"], "lidar", "{report}");
    let rms = report["localization_rms"].as_f64().unwrap();
    let max = report["localization_max"].as_f64().unwrap();
    assert!(
        rms > 0.0 && rms < 0.1 && max < 0.5,
        "position error {rms} m RMS, {max} m at most"
    );
}
