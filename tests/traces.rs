//! Whole runs as processes: every scenario completes, and the traces agree wherever they must
//! (one seed twice, relay and direct, ipc and zenoh, the swarm and the in-process runner).

use crate::util::*;

#[test]
fn every_builtin_scenario_completes_with_both_algorithms() {
    for scenario in [
        "circle",
        "blocks",
        "moving-square",
        "moving-disc",
        "pillars",
        "rvo2-circle",
        "rvo2-blocks",
    ] {
        for algorithm in ["orca", "orca-fl"] {
            let name = format!("all-{scenario}-{algorithm}");
            // Capped: the full runs are what `swarm table` does; here every process must
            // start, tick, stop and report.
            let (_, dir) = run(&name, scenario, &["--algorithm", algorithm, "--max-steps", "40"]);
            let report = report(&dir);
            assert_eq!(report["steps"], 40, "{scenario} {algorithm}: {report}");
            assert_eq!(report["lost"], 0, "{scenario} {algorithm}: {report}");
            assert_eq!(report["algorithm"], algorithm);
        }
    }
}

#[test]
fn same_seed_gives_the_same_trace_and_relay_equals_direct() {
    let args = ["--algorithm", "orca-fl", "--max-steps", "150"];
    let first = run("same-seed-1", "circle", &args);
    let second = run("same-seed-2", "circle", &args);
    assert_same_trace("two runs of one seed", (&first.0, &first.1), (&second.0, &second.1));
    let direct: Vec<&str> = args.iter().copied().chain(["--medium", "direct"]).collect();
    let direct = run("same-seed-direct", "circle", &direct);
    assert_same_trace("relay and direct", (&first.0, &first.1), (&direct.0, &direct.1));
}

#[test]
fn zenoh_gives_the_same_trace_as_ipc() {
    let args = ["--algorithm", "orca-fl", "--max-steps", "60", "--seed", "3"];
    let ipc = run("backend-ipc", "moving-disc", &args);
    let zenoh: Vec<&str> = args.iter().copied().chain(["--transport", "zenoh"]).collect();
    let zenoh = run("backend-zenoh", "moving-disc", &zenoh);
    assert_same_trace("ipc and zenoh", (&ipc.0, &ipc.1), (&zenoh.0, &zenoh.1));
}

/// The robots over ipc behind one bridge, the world over zenoh: in lockstep the same trace as
/// a local ipc run, on both media, and the bridge refused nothing.
#[test]
fn a_bridge_gives_the_same_trace_as_ipc_on_both_media() {
    for medium in ["relay", "direct"] {
        let args = [
            "--algorithm",
            "orca-fl",
            "--max-steps",
            "60",
            "--seed",
            "3",
            "--medium",
            medium,
        ];
        let ipc = run(&format!("bridge-ipc-{medium}"), "circle", &args);
        let bridged: Vec<&str> = args
            .iter()
            .copied()
            .chain(["--transport", "zenoh", "--bridge"])
            .collect();
        let bridged = run(&format!("bridge-zenoh-{medium}"), "circle", &bridged);
        assert_same_trace(
            &format!("ipc and a bridge, {medium}"),
            (&ipc.0, &ipc.1),
            (&bridged.0, &bridged.1),
        );
        let said = stdout(&bridged.0);
        assert!(
            said.lines()
                .any(|line| line.starts_with("bridge: ") && line.ends_with(", 0 rejected")),
            "{said}"
        );
    }
}

#[test]
fn ideal_instant_orca_swarm_equals_the_in_process_runner() {
    let (_, dir) = run(
        "equals-runner",
        "rvo2-blocks",
        &["--algorithm", "orca", "--sensing", "ideal", "--max-steps", "80"],
    );
    if let Some(parted) = parting(&trace(&dir), &runner_trace(&dir, "rvo2-blocks", "orca", 80)) {
        panic!("the swarm and the runner differ at {parted}");
    }
}

/// Every preset decides alike in the robot processes and in the in-process runner: the
/// robust parts (reachable velocities, physical horizon, clearance, reciprocal shares and
/// predictions from broadcasts) have one implementation, shared by both.
#[test]
fn ideal_swarm_equals_the_in_process_runner_for_every_preset() {
    for algorithm in ["orca", "orca-fl", "orca-robust", "orca-fl-robust"] {
        let name = format!("preset-equals-runner-{algorithm}");
        let (_, dir) = run(
            &name,
            "circle",
            &["--algorithm", algorithm, "--sensing", "ideal", "--max-steps", "110"],
        );
        if let Some(parted) = parting(&trace(&dir), &runner_trace(&dir, "circle", algorithm, 110)) {
            panic!("{algorithm}: the swarm and the runner differ at {parted}");
        }
        assert_eq!(report(&dir)["algorithm"], algorithm);
    }
}

/// A robust preset asked of a scenario that must decide exactly as RVO2 is refused, by
/// the flag, before anything starts.
#[test]
fn a_robust_preset_on_an_rvo2_scenario_is_refused_by_its_flag() {
    for command in [
        &["run", "rvo2-circle", "--algorithm", "orca-robust"][..],
        &["simulate", "rvo2-blocks", "--algorithm", "orca-fl-robust"],
    ] {
        let output = swarm(command, "");
        assert!(!output.status.success(), "{command:?}");
        let message = stderr(&output);
        assert!(message.contains("--algorithm") && message.contains("rvo2"), "{message}");
    }
}

/// With a delayed medium an agent decides on older broadcasts without waiting for the
/// tick's Frame, so its Command may reach the world while it still gathers States: it
/// must count for the tick, or every robot misses its ticks and is declared lost.
#[test]
fn commands_that_come_before_the_frame_count() {
    let scenario_dir = scratch("delayed-medium-scenario");
    let scenario = scenario_dir.join("delayed.toml");
    std::fs::write(
        &scenario,
        "name = \"delayed\"\ndt = 0.1\nmax_steps = 500\nseed = 2\n\n\
         [defaults]\nradius = 1.0\nmax_speed = 5.0\n\n\
         [[circle]]\ncount = 8\nradius = 20.0\n\n\
         [medium]\ndelay_ticks = 2\n",
    )
    .unwrap();
    let (_, dir) = run(
        "delayed-medium",
        scenario.to_str().unwrap(),
        &["--algorithm", "orca", "--max-steps", "60"],
    );
    let report = report(&dir);
    assert_eq!(report["steps"], 60, "{report}");
    assert_eq!(report["lost"], 0, "{report}");
}
