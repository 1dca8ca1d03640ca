//! The whole swarm in one process (`orca_swarm::threads`): the roles' own functions, each on a
//! thread, over the `inproc` transport. Fast enough to run a swarm in any test, and equal to
//! the process swarm.

use std::path::Path;
use std::time::Instant;

use orca_swarm::options::{AlgorithmArg, OutputArgs, RunArgs, SensingArg};
use orca_swarm::threads::{self, Finished};

use crate::util::*;

/// Runs `args` as threads, with the trace and report written into `dir`.
fn in_threads(args: &RunArgs, dir: &Path) -> Finished {
    let outputs = OutputArgs {
        trace: Some(dir.join("trace.csv")),
        report: Some(dir.join("report.json")),
        ..OutputArgs::default()
    };
    let began = Instant::now();
    let finished = threads::run(args, &outputs).expect("the swarm of threads runs");
    eprintln!(
        "{} robots, {} steps as threads: {:.0} ms",
        finished.report.robots,
        finished.world.steps,
        began.elapsed().as_secs_f64() * 1e3
    );
    for (id, agent) in finished.agents.iter().enumerate() {
        assert!(agent.is_ok(), "robot {id}'s agent failed: {agent:?}");
    }
    finished
}

#[test]
fn a_swarm_of_threads_gives_the_process_swarms_trace() {
    let dir = scratch("threads-equal-processes");
    let mut args = RunArgs::new("circle");
    args.algorithm = AlgorithmArg::OrcaFl;
    args.max_steps = Some(150);
    let finished = in_threads(&args, &dir);
    assert_eq!(finished.world.steps, 150);
    assert!(finished.world.lost.is_empty(), "{:?}", finished.world.lost);
    let (_, processes) = run(
        "processes-equal-threads",
        "circle",
        &["--algorithm", "orca-fl", "--max-steps", "150"],
    );
    let (threads_trace, processes_trace) = (trace(&dir), trace(&processes));
    if let Some(parted) = parting(&threads_trace, &processes_trace) {
        panic!("threads and processes differ at {parted}");
    }
    // The report counts alike too.
    let (threads_report, processes_report) = (report(&dir), report(&processes));
    for key in ["steps", "collisions", "arrived", "lost", "rejected_messages"] {
        assert_eq!(threads_report[key], processes_report[key], "{key}");
    }
}

#[test]
fn a_swarm_of_threads_with_ideal_sensing_equals_the_in_process_runner_for_every_preset() {
    for algorithm in [
        AlgorithmArg::Orca,
        AlgorithmArg::OrcaFl,
        AlgorithmArg::OrcaRobust,
        AlgorithmArg::OrcaFlRobust,
    ] {
        let name = algorithm.name();
        let dir = scratch(&format!("threads-equal-runner-{name}"));
        let mut args = RunArgs::new("circle");
        args.algorithm = algorithm;
        args.sensing = SensingArg::Ideal;
        args.max_steps = Some(110);
        in_threads(&args, &dir);
        if let Some(parted) = parting(&trace(&dir), &runner_trace(&dir, "circle", name, 110)) {
            panic!("{name}: threads and the runner differ at {parted}");
        }
    }
}

/// The report without what the clock decides.
fn untimed(report: &observer::report::Report) -> serde_json::Value {
    let mut value = serde_json::to_value(report).unwrap();
    for field in ["wall_time_s", "tick_p50_us", "tick_p99_us"] {
        value.as_object_mut().unwrap().remove(field);
    }
    value
}

#[test]
fn a_stepped_swarm_gives_the_threads_report_for_every_preset() {
    // And a radio that delays, loses and reaches only so far: the robots decide on broadcasts
    // of two ticks ago, before the tick's Frame has come.
    let dir = scratch("stepped-delayed");
    let delayed = dir.join("delayed.toml");
    let text = std::fs::read_to_string(format!("{}/tests/scenarios/tune-1.toml", env!("CARGO_MANIFEST_DIR"))).unwrap();
    std::fs::write(
        &delayed,
        text + "\n[medium]\ndelay_ticks = 2\nloss = 0.2\nrange = 12.0\n",
    )
    .unwrap();
    let delayed = delayed.to_str().unwrap().to_string();
    for (scenario, algorithm) in [
        ("circle".to_string(), AlgorithmArg::Orca),
        ("circle".to_string(), AlgorithmArg::OrcaFl),
        ("moving-disc".to_string(), AlgorithmArg::OrcaFlRobust),
        ("blocks".to_string(), AlgorithmArg::OrcaRobust),
        (delayed.clone(), AlgorithmArg::OrcaFl),
        (delayed, AlgorithmArg::OrcaFlRobust),
    ] {
        let mut args = RunArgs::new(scenario.clone());
        args.algorithm = algorithm;
        args.max_steps = Some(120);
        let threads = threads::run(&args, &OutputArgs::default()).expect("the swarm of threads runs");
        let stepped = orca_swarm::stepped::run(&args, Vec::new(), Default::default()).expect("the stepped swarm runs");
        assert_eq!(
            untimed(&stepped.report),
            untimed(&threads.report),
            "{scenario}, {}",
            algorithm.name()
        );
    }
}
