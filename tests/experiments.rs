//! `swarm table` and `swarm sweep`: every cell filled, interrupted runs keep what ran, bad
//! arguments refused first.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::util::*;

#[test]
fn table_quick_fills_all_thirty_cells_with_the_papers_numbers_beside() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let dir = scratch("table");
    let (json, markdown) = (dir.join("table.json"), dir.join("table.md"));
    // Capped runs: every cell must run as a swarm and be filled; the real table is long.
    let output = swarm(
        &[
            "table",
            "--quick",
            "--max-steps",
            "12",
            "--json",
            json.to_str().unwrap(),
            "--out",
            markdown.to_str().unwrap(),
        ],
        "",
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let rows: Vec<serde_json::Value> = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(rows.len(), 30);
    for experiment in 1..=5 {
        for vmax in [10.0, 20.0, 30.0] {
            for algorithm in ["orca", "orca-fl"] {
                let cell: Vec<_> = rows
                    .iter()
                    .filter(|row| {
                        row["experiment"] == experiment && row["vmax"] == vmax && row["algorithm"] == algorithm
                    })
                    .collect();
                assert_eq!(cell.len(), 1, "experiment {experiment} {vmax} {algorithm}");
                let row = cell[0];
                assert_eq!(row["outcome"]["runs"], 1, "{row}");
                assert_eq!(row["outcome"]["per_seed"][0]["steps"], 12, "{row}");
                assert!(
                    row["collisions"].is_number() && row["paper_collisions"].is_number(),
                    "{row}"
                );
                // Nobody arrives within 12 steps: the paper's "-".
                assert!(row["steps"].is_null(), "{row}");
            }
        }
    }
    let blocks = rows
        .iter()
        .find(|row| row["experiment"] == 2 && row["vmax"] == 10.0 && row["algorithm"] == "orca-fl")
        .unwrap();
    assert_eq!(
        (blocks["paper_collisions"].as_u64(), blocks["paper_steps"].as_u64()),
        (Some(104), Some(408))
    );
    let printed = stdout(&output);
    assert_eq!(printed, std::fs::read_to_string(&markdown).unwrap());
    // The main table, then the paired differences (orca-fl - orca, one per cell).
    let main = printed.lines().take_while(|line| !line.starts_with("| scenario"));
    assert_eq!(
        main.filter(|line| line.starts_with("| ") && !line.starts_with("| exp"))
            .count(),
        30,
        "{printed}"
    );
    let paired = printed
        .lines()
        .skip_while(|line| !line.starts_with("| scenario"))
        .skip(2);
    assert_eq!(
        paired
            .filter(|line| line.starts_with("| ") && line.contains("orca-fl - orca"))
            .count(),
        15,
        "{printed}"
    );
}

#[test]
fn sweep_runs_every_speed_and_algorithm_over_its_seeds_and_plots() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let dir = scratch("sweep");
    let (json, plot) = (dir.join("sweep.json"), dir.join("sweep.svg"));
    let output = swarm(
        &[
            "sweep",
            "moving-disc",
            "--vmax",
            "10,30",
            "--seeds",
            "2",
            "--max-steps",
            "12",
            "--json",
            json.to_str().unwrap(),
            "--plot",
            plot.to_str().unwrap(),
        ],
        "",
    );
    assert!(output.status.success(), "{}", stderr(&output));
    let points: Vec<serde_json::Value> = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let seen: Vec<(f64, &str)> = points
        .iter()
        .map(|point| (point["vmax"].as_f64().unwrap(), point["algorithm"].as_str().unwrap()))
        .collect();
    assert_eq!(
        seen,
        [(10.0, "orca"), (10.0, "orca-fl"), (30.0, "orca"), (30.0, "orca-fl")]
    );
    for point in &points {
        let seeds: Vec<u64> = point["outcome"]["per_seed"]
            .as_array()
            .unwrap()
            .iter()
            .map(|run| run["seed"].as_u64().unwrap())
            .collect();
        assert_eq!(seeds, [1, 2], "{point}");
        assert!(point["outcome"]["collisions"]["ci95"].is_number(), "{point}");
    }
    assert!(std::fs::read_to_string(&plot).unwrap().contains("<svg"));
}

/// Guards lost work: Ctrl-C during `swarm table` threw away the cells that had run.
#[test]
fn an_interrupted_table_still_writes_the_cells_that_ran() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let dir = scratch("table-interrupted");
    let (json, markdown, errors) = (dir.join("table.json"), dir.join("table.md"), dir.join("stderr"));
    let child = Command::new(env!("CARGO_BIN_EXE_swarm"))
        .args([
            "table",
            "--quick",
            "--max-steps",
            "12",
            "--json",
            json.to_str().unwrap(),
            "--out",
            markdown.to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&errors).unwrap())
        .spawn()
        .expect("swarm starts");
    let mut table = Background(child);
    // Without a terminal, each cell says when it is done: interrupt after the second.
    let deadline = Instant::now() + Duration::from_secs(300);
    let cells_done = || {
        std::fs::read_to_string(&errors)
            .unwrap_or_default()
            .matches("collisions")
            .count()
    };
    while cells_done() < 2 {
        assert!(Instant::now() < deadline, "no two cells in 300 s");
        assert!(table.0.try_wait().unwrap().is_none(), "the table ended early");
        std::thread::sleep(Duration::from_millis(100));
    }
    let signal = Command::new("kill")
        .args(["-INT", &table.0.id().to_string()])
        .status()
        .unwrap();
    assert!(signal.success());
    let deadline = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(status) = table.0.try_wait().unwrap() {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "the table did not stop within 60 s of Ctrl-C"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let errors = std::fs::read_to_string(&errors).unwrap();
    assert!(!status.success(), "{errors}");
    assert!(errors.contains("interrupted after"), "{errors}");
    let rows: Vec<serde_json::Value> = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!((2..30).contains(&rows.len()), "{} rows", rows.len());
    assert!(rows.iter().all(|row| row["outcome"]["runs"] == 1), "{rows:?}");
    let written = std::fs::read_to_string(&markdown).unwrap();
    assert!(
        written.contains(&format!("Interrupted: {} of 30 configurations ran", rows.len())),
        "{written}"
    );
}

#[test]
fn table_and_sweep_refuse_bad_arguments_before_running() {
    for args in [
        &["table", "--seeds", "0"][..],
        &["sweep", "circle", "--vmax", "40:5:5"],
        &["sweep", "circle", "--vmax", "5:40:0"],
        &["sweep", "no-such-scenario"],
    ] {
        let output = swarm(args, "");
        assert!(!output.status.success(), "{args:?} succeeded");
        let errors = stderr(&output);
        assert!(
            errors.contains("swarm table:") || errors.contains("swarm sweep:"),
            "{args:?}: {errors}"
        );
        assert!(!errors.contains("panicked"), "{args:?}: {errors}");
    }
}

#[test]
fn contact_tolerance_reaches_the_observer_and_a_bad_one_is_refused() {
    let args = ["--algorithm", "orca", "--max-steps", "130"];
    let (_, default) = run("tolerance-default", "circle", &args);
    let deep_only: Vec<&str> = args.iter().copied().chain(["--contact-tolerance", "0.5"]).collect();
    let (_, deep) = run("tolerance-deep", "circle", &deep_only);
    let (default, deep) = (report(&default), report(&deep));
    assert_eq!(deep["contact_tolerance"], 0.5);
    let count = |report: &serde_json::Value| report["collisions"]["total"].as_u64().unwrap();
    // The crossing at the centre overlaps robots, by less than 0.5 m mostly.
    assert!(
        count(&default) > count(&deep),
        "{} vs {}",
        count(&default),
        count(&deep)
    );
    let refused = swarm(&["run", "circle", "--quiet", "--contact-tolerance=-1"], "");
    assert!(!refused.status.success());
    assert!(stderr(&refused).contains("--contact-tolerance"), "{}", stderr(&refused));
}
