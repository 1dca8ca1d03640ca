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

/// The floor agents of the bench process `bench`, by their command lines (the floor's run id
/// begins with the launcher's pid).
fn floor_agents_of(bench: u32) -> usize {
    let run = format!("run-{bench}-");
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter(|entry| {
            std::fs::read(entry.path().join("cmdline")).is_ok_and(|cmdline| {
                let cmdline = String::from_utf8_lossy(&cmdline).replace('\0', " ");
                cmdline.contains("floor-agent") && cmdline.contains(&run)
            })
        })
        .count()
}

/// iceoryx2 takes SIGINT and SIGTERM over once it runs and only notes them: the floor must ask,
/// or Ctrl-C never stops it (it did not).
#[test]
fn ctrl_c_stops_the_floor_and_its_agents() {
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_swarm"))
        .args(["bench", "floor", "--agents", "3", "--ticks", "100000000"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let mut bench = Background(child);
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    while floor_agents_of(pid) < 3 {
        assert!(std::time::Instant::now() < deadline, "the floor's agents did not start");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // Ticking now: the world opened before it started its agents.
    std::thread::sleep(std::time::Duration::from_millis(300));
    // SAFETY: kill only sends a signal to our own child.
    unsafe {
        libc::kill(pid as libc::pid_t, libc::SIGINT);
    }
    let stopped = std::time::Instant::now() + std::time::Duration::from_secs(15);
    while bench.0.try_wait().unwrap().is_none() {
        assert!(std::time::Instant::now() < stopped, "Ctrl-C did not stop the floor");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let mut stderr = String::new();
    std::io::Read::read_to_string(bench.0.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    assert!(stderr.contains("interrupted"), "{stderr}");
    assert_eq!(floor_agents_of(pid), 0, "floor agents outlived the bench");
}
