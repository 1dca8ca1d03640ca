use crate::util::*;

#[test]
fn simulate_runs_a_builtin_scenario_with_both_algorithms() {
    for algorithm in ["orca", "orca-fl"] {
        let output = swarm(&["simulate", "moving-disc", "--algorithm", algorithm], "");
        assert!(output.status.success(), "{}", stderr(&output));
        assert!(
            stdout(&output).contains("arrived           10 of 10"),
            "{}",
            stdout(&output)
        );
    }
}

#[test]
fn an_unknown_scenario_is_a_clear_error() {
    let output = swarm(&["simulate", "nowhere"], "");
    assert!(!output.status.success());
    assert!(
        stderr(&output).contains("no scenario named `nowhere`"),
        "{}",
        stderr(&output)
    );
}
