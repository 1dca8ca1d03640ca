//! The report: the JSON fields the command line promises, the summary table, Markdown.

mod common;

use common::*;
use glam::Vec2;
use observer::metrics::Tally;
use observer::report::{CommandLatency, MARKDOWN_COLUMNS, Report, RunInfo, markdown_table};

fn report() -> Report {
    let goals = [Vec2::new(10.0, 0.0), Vec2::new(-10.0, 0.0)];
    let s = with_goals(&goals, 0.5, 1.0, 0.5);
    let mut tally = Tally::new(&s);
    // They swap places, passing through each other on the way.
    for tick in 0..=4 {
        let x = -10.0 + 5.0 * tick as f32;
        let v = if tick < 4 { 50.0 } else { 0.0 };
        tally
            .observe(tick, &[moving(x, 0.0, v, 0.0), moving(-x, 0.0, -v, 0.0)], &[], &[])
            .unwrap();
    }
    Report::new(
        &tally,
        RunInfo {
            algorithm: "orca-fl".into(),
            wall_time_s: 1.25,
            lost: 0,
            rejected_messages: 3,
            clamped_commands: 5,
            ignored_commands: 2,
            rejoined: 1,
            refused_claimants: 4,
            command_latency: CommandLatency {
                ticks: vec![6, 0, 1, 0, 0, 0, 0, 2],
                none: 3,
            },
            ..RunInfo::default()
        },
    )
}

#[test]
fn json_has_the_promised_fields() {
    let json: serde_json::Value = serde_json::from_str(&report().to_json()).unwrap();
    for key in [
        "scenario",
        "algorithm",
        "robots",
        "steps",
        "sim_time_s",
        "wall_time_s",
        "collisions",
        "arrived",
        "lost",
        "oscillating",
        "min_separation",
        "missed_truths",
        "max_speed_seen",
        "max_accel_seen",
        "rejected_messages",
        "clamped_commands",
        "ignored_commands",
        "rejoined",
        "refused_claimants",
        "command_latency",
    ] {
        assert!(json.get(key).is_some(), "no `{key}` in {json}");
    }
    for key in ["robot_robot", "robot_obstacle", "total"] {
        assert!(json["collisions"].get(key).is_some(), "no collisions.{key}");
    }
    assert_eq!(json["collisions"]["robot_robot"], 1);
    assert_eq!(json["steps"], 4);
    assert_eq!(json["sim_time_s"].as_f64().unwrap() as f32, 0.4);
    assert_eq!(json["all_arrived_step"], 4);
    assert_eq!(json["min_separation"], -1.0);
    assert_eq!(json["rejected_messages"], 3);
    assert_eq!(
        (json["clamped_commands"].as_u64(), json["ignored_commands"].as_u64()),
        (Some(5), Some(2))
    );
    assert_eq!(
        (json["rejoined"].as_u64(), json["refused_claimants"].as_u64()),
        (Some(1), Some(4))
    );
    assert_eq!(
        json["command_latency"]["ticks"],
        serde_json::json!([6, 0, 1, 0, 0, 0, 0, 2])
    );
    assert_eq!(json["command_latency"]["none"], 3);
    let summary = report().summary_table();
    assert!(
        summary.contains("0 ticks: 6, 2 ticks: 1, 7+ ticks: 2, no new Command: 3"),
        "{summary}"
    );
    assert_eq!(json["collision_events"][0]["with"]["robot"], 1);
    assert_eq!(json["per_robot"].as_array().unwrap().len(), 2);
}

#[test]
fn summary_table_is_aligned() {
    let text = report().summary_table();
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines.len() >= 10);
    let column = |line: &str| {
        line.find("  ")
            .map(|i| i + line[i..].len() - line[i..].trim_start().len())
    };
    let first = column(lines[0]);
    for line in &lines {
        assert_eq!(column(line), first, "misaligned: {line:?}\n{text}");
    }
    assert!(text.contains("collisions"));
    assert!(text.contains("1 (1 robot-robot, 0 robot-obstacle)"), "{text}");
}

#[test]
fn markdown_rows_fit_the_header() {
    let table = markdown_table(&[report(), report()]);
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 4);
    for line in &lines {
        assert_eq!(line.matches('|').count(), MARKDOWN_COLUMNS.len() + 1, "{line}");
    }
    assert!(lines[2].starts_with("| test | orca-fl | 2 | 4 |"), "{}", lines[2]);
}
