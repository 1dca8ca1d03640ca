//! `swarm bench`: the floor as processes.

use crate::util::*;

#[test]
fn the_floor_runs_its_agent_processes_over_both_transports() {
    for transport in ["ipc", "zenoh"] {
        let output = swarm(
            &[
                "bench",
                "floor",
                "--transport",
                transport,
                "--agents",
                "3",
                "--ticks",
                "20",
            ],
            "",
        );
        assert!(output.status.success(), "{transport}: {}", stderr(&output));
        assert!(
            stdout(&output).starts_with(&format!("3 agents over {transport}: ")),
            "{}",
            stdout(&output)
        );
    }
}

#[test]
fn a_floor_agent_for_a_robot_beyond_the_run_is_refused() {
    let output = swarm(
        &[
            "bench",
            "floor-agent",
            "--run",
            "nobody",
            "--agents",
            "2",
            "--robot",
            "5",
        ],
        "",
    );
    assert!(!output.status.success());
    assert!(
        stderr(&output).contains("robot 5 is not one of the 2 agents"),
        "{}",
        stderr(&output)
    );
}
