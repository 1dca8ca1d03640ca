//! The multi-process swarm: `swarm run` starting a world, an observer and one agent process
//! per robot. Each test has its own run id; runs are serialised (two cores).

use std::process::Command;

use crate::util::*;

/// `--speed 1e-30` once panicked in the world ("cannot convert float seconds to
/// Duration"); it must be refused before anything starts.
#[test]
fn a_realtime_tick_out_of_bounds_is_refused_not_a_panic() {
    for speed in ["1e-30", "1e30"] {
        let output = swarm(
            &["run", "circle", "--quiet", "--clock", "realtime", "--speed", speed],
            "",
        );
        assert!(!output.status.success());
        let message = stderr(&output);
        assert!(
            message.contains("realtime tick") && !message.contains("panicked"),
            "{message}"
        );
    }
}

/// The .fis files a scenario names were not read by `check`: a missing file, /etc/passwd
/// or /dev/zero passed, and `swarm run` then waited out the join for agents that had
/// died (reading /dev/zero until memory ran out).
#[test]
fn controllers_a_scenario_names_are_read_by_check_and_run_first() {
    let dir = scratch("fis-paths");
    let missing = dir.join("missing.fis");
    let too_large = dir.join("large.fis");
    std::fs::write(&too_large, vec![b'%'; 2 << 20]).unwrap();
    // Opening a FIFO blocks until someone writes to it.
    let fifo = dir.join("fifo.fis");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let cases = [
        (missing.to_str().unwrap().to_string(), "cannot read"),
        ("/etc/passwd".to_string(), "expected a section header"),
        ("/dev/zero".to_string(), "not a regular file"),
        (too_large.to_str().unwrap().to_string(), "larger than"),
        (fifo.to_str().unwrap().to_string(), "not a regular file"),
    ];
    for (path, expected) in cases {
        let scenario = dir.join("scenario.toml");
        std::fs::write(
            &scenario,
            format!(
                "name = \"f\"\ndt = 0.1\nmax_steps = 10\n[defaults]\nradius = 1.0\nmax_speed = 1.0\n\
                 [[agents]]\nstart = [0.0, 0.0]\ngoal = [5.0, 0.0]\n[fuzzy]\nflc2 = \"{path}\"\n"
            ),
        )
        .unwrap();
        for command in ["check", "run"] {
            let started = std::time::Instant::now();
            let output = swarm(
                &[command, scenario.to_str().unwrap(), "--quiet"][..if command == "run" { 3 } else { 2 }],
                "",
            );
            assert!(!output.status.success(), "{command} {path} passed");
            assert!(
                stderr(&output).contains(expected),
                "{command} {path}: {}",
                stderr(&output)
            );
            assert!(
                started.elapsed() < std::time::Duration::from_secs(10),
                "{command} {path} took {:?}",
                started.elapsed()
            );
        }
    }
}

/// `--ids 0-4294967295` once tried to allocate 17 GB, `--ids 0-99999 --robots 4` spawned
/// agents beyond the roster, and a circle of 100000 robots passed `check` though the
/// protocol caps a run at 65536: one limit, checked before anything is allocated.
#[test]
fn robot_ids_and_counts_beyond_the_roster_are_refused_first() {
    let cases: [(&[&str], &str); 5] = [
        (
            &["agents", "--ids", "0-4294967295", "--robots", "4", "--run-id", "limits"],
            "beyond the largest",
        ),
        (
            &["agents", "--ids", "0-9", "--robots", "4", "--run-id", "limits"],
            "not in a run of 4 robots",
        ),
        (
            &["agents", "--ids", "3,3", "--robots", "4", "--run-id", "limits"],
            "given twice",
        ),
        (
            &[
                "agents",
                "--ids",
                "0-65535,0-65535,0-65535",
                "--robots",
                "4",
                "--run-id",
                "limits",
            ],
            "more than 65536 robot ids",
        ),
        (
            &["observer", "--robots", "0", "--run-id", "limits"],
            "a run has 1 to 65536 robots",
        ),
    ];
    for (args, expected) in cases {
        let started = std::time::Instant::now();
        let output = swarm(args, "");
        assert!(!output.status.success(), "{args:?} passed");
        assert!(stderr(&output).contains(expected), "{args:?}: {}", stderr(&output));
        assert!(
            started.elapsed() < std::time::Duration::from_secs(5),
            "{args:?} took {:?}",
            started.elapsed()
        );
    }
    let dir = scratch("roster-limit");
    let scenario = dir.join("big.toml");
    std::fs::write(
        &scenario,
        "name = \"big\"\ndt = 0.1\nmax_steps = 10\n[[circle]]\ncount = 100000\nradius = 10.0\n",
    )
    .unwrap();
    let output = swarm(&["check", scenario.to_str().unwrap()], "");
    assert!(!output.status.success());
    assert!(stderr(&output).contains("more than the 65536"), "{}", stderr(&output));
}

/// An observer with no world once waited forever: before the Setup it now gives up after
/// five times `--world-silence-s`.
#[test]
fn an_observer_with_no_world_gives_up() {
    let output = swarm(
        &[
            "observer",
            "--robots",
            "4",
            "--run-id",
            &format!("no-world-{}", std::process::id()),
            "--world-silence-s",
            "3",
        ],
        "",
    );
    assert!(!output.status.success());
    assert!(stderr(&output).contains("no Setup came"), "{}", stderr(&output));
}

/// clap took `-1` for a flag ("unexpected argument '-1'"); our own check must answer.
#[test]
fn negative_numbers_reach_our_own_messages() {
    for (flag, name) in [
        ("--speed", "--speed must be a positive number"),
        ("--vmax", "--vmax must be a positive number"),
    ] {
        let output = swarm(&["run", "circle", "--quiet", flag, "-1"], "");
        assert!(!output.status.success());
        assert!(stderr(&output).contains(name), "{flag}: {}", stderr(&output));
    }
}

/// A goal no path reaches, a goal in a wall, and a `--goal` that is no goal: refused by
/// `check` and `run` with the scenario and what is wrong, before any process starts.
#[test]
fn goals_no_robot_can_reach_are_refused_before_anything_starts() {
    let dir = scratch("goals");
    // The goal is in a closed room: walls all round (x = 20..30, y = -5..5).
    let boxed = dir.join("boxed.toml");
    std::fs::write(
        &boxed,
        "name = \"boxed\"\ndt = 0.1\nmax_steps = 10\n[defaults]\nradius = 1.0\nmax_speed = 1.0\n\
         [planner]\nroute = \"planned\"\n\
         [[obstacles]]\nvertices = [[19.0, -6.0], [31.0, -6.0], [31.0, -5.0], [19.0, -5.0]]\n\
         [[obstacles]]\nvertices = [[19.0, 5.0], [31.0, 5.0], [31.0, 6.0], [19.0, 6.0]]\n\
         [[obstacles]]\nvertices = [[19.0, -5.0], [20.0, -5.0], [20.0, 5.0], [19.0, 5.0]]\n\
         [[obstacles]]\nvertices = [[30.0, -5.0], [31.0, -5.0], [31.0, 5.0], [30.0, 5.0]]\n\
         [[agents]]\nstart = [0.0, 0.0]\ngoal = [25.0, 0.0]\n",
    )
    .unwrap();
    let boxed = boxed.to_str().unwrap();
    let cases: [(&[&str], &str); 6] = [
        (&["check", boxed], "no path from (0, 0) to its goal (25, 0)"),
        (&["run", boxed, "--quiet"], "no path from (0, 0) to its goal (25, 0)"),
        (&["run", "gate", "--quiet", "--goal", "0=0,30"], "inside obstacles[0]"),
        (
            &["run", "maze", "--quiet", "--goal", "3=0.1,10"],
            "inside a wall of map maze.yaml",
        ),
        (
            &["run", "gate", "--quiet", "--goal", "0=a,1"],
            "`a` is not a finite number",
        ),
        (&["run", "gate", "--quiet", "--goal", "99=1,1"], "no robot 99"),
    ];
    for (args, expected) in cases {
        let started = std::time::Instant::now();
        let output = swarm(args, "");
        assert!(!output.status.success(), "{args:?} passed");
        let said = stderr(&output);
        assert!(said.contains(expected), "{args:?}: {said}");
        if args[1] == boxed {
            assert!(said.contains(boxed), "{args:?} does not name the file: {said}");
        }
        assert!(
            started.elapsed() < std::time::Duration::from_secs(10),
            "{args:?} took {:?}",
            started.elapsed()
        );
    }
}
