//! Plots of trajectories. They need DejaVu Sans (Debian's fonts-dejavu-core, which .ci/run
//! installs where it is missing) or a font named by ORCA_SWARM_FONT.

use std::path::PathBuf;

use glam::Vec2;
use observer::plot::{Paths, PlotError, PlotOptions, draw, register_font};
use observer::trace::{TraceWriter, read_trace};
use world::physics::{Body, mover_pose};
use world::scenario::Scenario;

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("observer-plot");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Every robot walks straight to its goal in 50 ticks; movers follow their paths.
fn straight_run(scenario: &Scenario) -> (Paths, Vec<Vec<Body>>) {
    let mut paths = Paths::new(scenario);
    let mut ticks = Vec::new();
    for tick in 0..=50 {
        let share = tick as f32 / 50.0;
        let robots: Vec<Body> = scenario
            .robots
            .iter()
            .map(|r| Body {
                position: r.start.lerp(r.goal, share),
                velocity: (r.goal - r.start) / (50.0 * scenario.dt),
            })
            .collect();
        let movers: Vec<Body> = scenario
            .movers
            .iter()
            .map(|m| mover_pose(m, tick as f64 * f64::from(m.speed) * f64::from(scenario.dt)))
            .collect();
        paths.record(tick, &robots, &movers);
        ticks.push(robots);
    }
    (paths, ticks)
}

#[test]
fn the_plot_writes_a_non_empty_svg() {
    register_font().expect("a font for the plots");
    for name in ["moving-square", "blocks", "pillars", "moving-disc"] {
        let scenario = Scenario::load(name).unwrap();
        let (paths, _) = straight_run(&scenario);
        let out = scratch(&format!("{name}.svg"));
        draw(&scenario, &paths, &out, &PlotOptions::default()).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"), "{name}");
        assert!(
            svg.contains("<polygon"),
            "{name}: obstacles or robots are filled polygons"
        );
        assert!(svg.contains(&scenario.name), "{name}: titled");
    }
}

#[test]
fn the_plot_writes_a_png_and_refuses_other_formats() {
    let scenario = Scenario::load("moving-disc").unwrap();
    let (paths, _) = straight_run(&scenario);
    let out = scratch("moving-disc.png");
    draw(
        &scenario,
        &paths,
        &out,
        &PlotOptions {
            title: Some("a title".into()),
            width: 500,
        },
    )
    .unwrap();
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    let refused = draw(&scenario, &paths, &scratch("x.bmp"), &PlotOptions::default());
    assert!(matches!(refused, Err(PlotError::Format(_))), "{refused:?}");
}

#[test]
fn paths_from_a_trace_are_the_paths_recorded() {
    let scenario = Scenario::load("moving-square").unwrap();
    let (paths, ticks) = straight_run(&scenario);
    let mut writer = TraceWriter::new(Vec::new(), scenario.dt).unwrap();
    for (tick, robots) in ticks.iter().enumerate() {
        writer.write_tick(tick as u64, robots).unwrap();
    }
    let rows = read_trace(writer.finish().unwrap().as_slice()).unwrap();
    let from_trace = Paths::from_trace(&scenario, &rows);
    assert_eq!(from_trace.robots(), paths.robots());
    assert_eq!(from_trace.movers()[0].len(), ticks.len());
}

#[test]
fn collisions_are_marked_with_their_cause_and_the_map_drawn() {
    register_font().expect("a font for the plots");
    let scenario = Scenario::load("maze").unwrap();
    let (mut paths, _) = straight_run(&scenario);
    let plain = scratch("maze-plain.svg");
    draw(&scenario, &paths, &plain, &PlotOptions::default()).unwrap();
    paths.mark_collision(2, 10, "infeasible");
    paths.mark_collision(99, 10, "never drawn: no such robot");
    let marked = scratch("maze-marked.svg");
    draw(&scenario, &paths, &marked, &PlotOptions::default()).unwrap();
    let (plain, marked) = (
        std::fs::read_to_string(&plain).unwrap(),
        std::fs::read_to_string(&marked).unwrap(),
    );
    assert!(marked.contains("infeasible\n</text>") && !plain.contains("infeasible"));
    assert!(!marked.contains("never drawn"));
    // The map's walls: a filled polygon each.
    let walls = scenario.obstacles.len();
    assert!(
        plain.matches("<polygon").count() >= walls,
        "fewer polygons than the {walls} walls"
    );
}

/// Ticks the observer missed leave gaps in the paths: a collision is marked where its robot
/// was at its tick, not at the position that many records along (once off by the gap).
#[test]
fn a_collision_after_missed_ticks_is_marked_where_its_robot_was() {
    let scenario = Scenario::load("moving-square").unwrap();
    let mut paths = Paths::new(&scenario);
    let at = |tick: u64| Vec2::new(tick as f32, 0.0);
    for tick in (0..=10).chain(20..=30) {
        let robots = vec![
            Body {
                position: at(tick),
                velocity: Vec2::ZERO,
            };
            scenario.robots.len()
        ];
        paths.record(tick, &robots, &[]);
    }
    paths.mark_collision(0, 25, "infeasible");
    // A tick missed itself: the last position before it.
    paths.mark_collision(0, 15, "unreached");
    assert_eq!(paths.collisions(), [(at(25), "infeasible"), (at(10), "unreached")]);
}
