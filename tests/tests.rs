//! Integration tests of the `swarm` binary.

mod util {
    use std::io::Write;
    use std::process::{Command, Output, Stdio};

    /// Runs `swarm` with `args`, feeding `stdin`.
    pub fn swarm(args: &[&str], stdin: &str) -> Output {
        let mut child = Command::new(env!("CARGO_BIN_EXE_swarm"))
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("swarm starts");
        child.stdin.take().unwrap().write_all(stdin.as_bytes()).unwrap();
        child.wait_with_output().unwrap()
    }

    pub fn stdout(output: &Output) -> String {
        String::from_utf8_lossy(&output.stdout).into_owned()
    }

    pub fn stderr(output: &Output) -> String {
        String::from_utf8_lossy(&output.stderr).into_owned()
    }

    /// A fresh directory for one test's files.
    pub fn scratch(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("orca-swarm-test-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }
}

/// The plot tests need DejaVu Sans (Debian's fonts-dejavu-core, which .ci/run installs where it
/// is missing) or a font named by ORCA_SWARM_FONT.
mod fis {
    use super::util::*;

    #[test]
    fn eval_takes_arguments_or_csv_rows_alike() {
        let one = swarm(&["fis", "eval", "flc1", "10", "180", "300"], "");
        assert!(one.status.success(), "{}", stderr(&one));
        let rows = swarm(&["fis", "eval", "flc1"], "10,180,300\n90,10,-300\n");
        assert!(rows.status.success(), "{}", stderr(&rows));
        let lines: Vec<f64> = stdout(&rows).lines().map(|l| l.parse().unwrap()).collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(stdout(&one).trim().parse::<f64>().unwrap(), lines[0]);
        // Near, fast, accelerating: more than half; far, slow, slowing: less.
        assert!(lines[0] > 0.5 && lines[1] < 0.5, "{lines:?}");
    }

    #[test]
    fn eval_rejects_a_bad_row_by_its_line() {
        let output = swarm(&["fis", "eval", "flc2"], "10,2,0\n10,x,0\n");
        assert!(!output.status.success());
        assert!(stderr(&output).contains("stdin line 2"), "{}", stderr(&output));
    }

    #[test]
    fn a_malformed_fis_file_names_its_line() {
        let dir = scratch("bad-fis");
        let path = dir.join("bad.fis");
        let text = agent::controllers::FLC1.replace("NumMFs=4", "NumMFs=five");
        std::fs::write(&path, text).unwrap();
        let output = swarm(&["fis", "show", path.to_str().unwrap()], "");
        assert!(!output.status.success());
        assert!(stderr(&output).contains("line 17"), "{}", stderr(&output));
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn show_prints_every_rule_in_words() {
        let output = swarm(&["fis", "show", "flc2"], "");
        assert!(output.status.success(), "{}", stderr(&output));
        let text = stdout(&output);
        assert_eq!(text.lines().filter(|l| l.contains(". if ")).count(), 36);
        assert!(
            text.contains("if velocity is VF and density is Low and acceleration is Acc then expected_velocity is g")
        );
    }

    #[test]
    fn surface_writes_an_svg() {
        let dir = scratch("surface");
        let path = dir.join("flc1.svg");
        let output = swarm(
            &[
                "fis",
                "surface",
                "flc1",
                "--out",
                path.to_str().unwrap(),
                "--points",
                "11",
            ],
            "",
        );
        assert!(output.status.success(), "{}", stderr(&output));
        let svg = std::fs::read_to_string(&path).unwrap();
        assert!(svg.starts_with("<svg") && svg.matches("<polygon").count() >= 100);
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn surface_writes_a_png() {
        let dir = scratch("surface-png");
        let path = dir.join("flc2.png");
        let output = swarm(
            &[
                "fis",
                "surface",
                "flc2",
                "--out",
                path.to_str().unwrap(),
                "--x",
                "1",
                "--y",
                "3",
            ],
            "",
        );
        assert!(output.status.success(), "{}", stderr(&output));
        let png = std::fs::read(&path).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn surface_refuses_an_unknown_picture_format() {
        let output = swarm(&["fis", "surface", "flc1", "--out", "surface.bmp"], "");
        assert!(!output.status.success());
        assert!(stderr(&output).contains(".svg or .png"), "{}", stderr(&output));
    }
}

mod simulate {
    use super::util::*;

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
}

/// The multi-process swarm: `swarm run` starting a world, an observer and one agent process
/// per robot. Each test has its own run id; runs are serialised (two cores).
mod run_flags {
    use std::process::Command;

    use super::util::*;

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
        let scenario = scratch("roster-limit").join("big.toml");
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
}

mod swarm_run {
    use std::path::{Path, PathBuf};
    use std::process::{Child, Command, Output, Stdio};
    use std::sync::Mutex;
    use std::time::{Duration, Instant};

    use super::util::*;

    /// One swarm at a time: they are dozens of processes each.
    static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

    fn run_id(name: &str) -> String {
        format!("test-{name}-{}", std::process::id())
    }

    /// `swarm run SCENARIO --quiet --run-id ... ARGS`, writing the trace and report into `dir`.
    fn run(name: &str, scenario: &str, args: &[&str]) -> (Output, PathBuf) {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let dir = scratch(name);
        let run_id = run_id(name);
        let trace = dir.join("trace.csv");
        let report = dir.join("report.json");
        let mut all = vec![
            "run",
            scenario,
            "--quiet",
            "--run-id",
            &run_id,
            "--trace",
            trace.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
        ];
        all.extend_from_slice(args);
        let output = swarm(&all, "");
        assert!(output.status.success(), "swarm {all:?} failed:\n{}", stderr(&output));
        (output, dir)
    }

    fn trace(dir: &Path) -> String {
        std::fs::read_to_string(dir.join("trace.csv")).unwrap()
    }

    /// Asserts that two runs gave the same trace; if not, shows where they part and what
    /// both runs logged (a robot declared lost shows there), not just two long strings.
    fn assert_same_trace(
        what: &str,
        (first_output, first): (&Output, &Path),
        (second_output, second): (&Output, &Path),
    ) {
        let (first_trace, second_trace) = (trace(first), trace(second));
        if first_trace == second_trace {
            return;
        }
        let parted = first_trace
            .lines()
            .zip(second_trace.lines())
            .enumerate()
            .find(|(_, (a, b))| a != b)
            .map_or_else(
                || {
                    format!(
                        "one trace is a prefix of the other ({} and {} lines)",
                        first_trace.lines().count(),
                        second_trace.lines().count()
                    )
                },
                |(line, (a, b))| format!("line {}: {a}\n     vs: {b}", line + 1),
            );
        panic!(
            "{what} differ at {parted}\nlost: {} and {}\n--- first run's log:\n{}\n--- second run's log:\n{}",
            report(first)["lost"],
            report(second)["lost"],
            stderr(first_output),
            stderr(second_output)
        );
    }

    fn report(dir: &Path) -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
    }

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

    #[test]
    fn ideal_instant_orca_swarm_equals_the_in_process_runner() {
        let (_, dir) = run(
            "equals-runner",
            "rvo2-blocks",
            &["--algorithm", "orca", "--sensing", "ideal", "--max-steps", "80"],
        );
        let reference = dir.join("runner.csv");
        let output = swarm(
            &[
                "simulate",
                "rvo2-blocks",
                "--algorithm",
                "orca",
                "--max-steps",
                "80",
                "--trace",
                reference.to_str().unwrap(),
            ],
            "",
        );
        assert!(output.status.success(), "{}", stderr(&output));
        assert_eq!(trace(&dir), std::fs::read_to_string(reference).unwrap());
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
            let reference = dir.join("runner.csv");
            let output = swarm(
                &[
                    "simulate",
                    "circle",
                    "--algorithm",
                    algorithm,
                    "--max-steps",
                    "110",
                    "--trace",
                    reference.to_str().unwrap(),
                ],
                "",
            );
            assert!(output.status.success(), "{}", stderr(&output));
            assert_eq!(trace(&dir), std::fs::read_to_string(reference).unwrap(), "{algorithm}");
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

    /// The pids of the agent processes of a run (their command lines carry its id).
    fn agents_of(run_id: &str) -> Vec<(u32, String)> {
        let output = Command::new("ps")
            .args(["-eo", "pid=,args="])
            .output()
            .expect("ps runs");
        String::from_utf8_lossy(&output.stdout)
            .lines()
            .filter(|line| {
                line.contains(run_id) && line.split_whitespace().nth(1).is_some_and(|exe| exe.ends_with("agent"))
            })
            .filter_map(|line| {
                let mut words = line.split_whitespace();
                Some((words.next()?.parse().ok()?, line.to_string()))
            })
            .collect()
    }

    /// Waits (at most a minute) until the run's `count` agent processes are up, then `settle`
    /// longer; their pids and command lines.
    fn agents_up(run_id: &str, count: usize, settle: Duration) -> Vec<(u32, String)> {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let agents = agents_of(run_id);
            if agents.len() == count {
                std::thread::sleep(settle);
                return agents;
            }
            assert!(
                Instant::now() < deadline,
                "the agents did not start ({} of {count})",
                agents.len()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// A process in the background (`swarm run`, or one role); killed on drop, and what a
    /// killed process leaves in shared memory removed.
    struct Background(Child);

    impl Drop for Background {
        fn drop(&mut self) {
            if matches!(self.0.try_wait(), Ok(None)) {
                let _ = self.0.kill();
            }
            let _ = self.0.wait();
            let _ = proto::ipc::remove_stale_resources();
        }
    }

    /// Output goes to files in `dir` (a pipe nobody reads would fill and stall the run).
    fn start(name: &str, scenario: &str, args: &[&str], dir: &Path) -> Background {
        let run_id = run_id(name);
        let report = dir.join("report.json");
        let child = Command::new(env!("CARGO_BIN_EXE_swarm"))
            .args([
                "run",
                scenario,
                "--quiet",
                "--run-id",
                &run_id,
                "--report",
                report.to_str().unwrap(),
            ])
            .args(args)
            .stdout(std::fs::File::create(dir.join("stdout")).unwrap())
            .stderr(std::fs::File::create(dir.join("stderr")).unwrap())
            .spawn()
            .expect("swarm starts");
        Background(child)
    }

    /// Waits for the run to end; its exit status and stderr.
    fn finish(mut background: Background, dir: &Path, timeout: Duration) -> (std::process::ExitStatus, String) {
        let deadline = Instant::now() + timeout;
        let status = loop {
            if let Some(status) = background.0.try_wait().unwrap() {
                break status;
            }
            assert!(Instant::now() < deadline, "the run did not finish in {timeout:?}");
            std::thread::sleep(Duration::from_millis(100));
        };
        (status, std::fs::read_to_string(dir.join("stderr")).unwrap_or_default())
    }

    /// Runs `scenario` (a file in tests/scenarios/ of `robots` robots) for `steps` steps and
    /// checks that every agent process was up at once, that the run ticked with none lost,
    /// and that no agent outlived it.
    fn robot_processes_run(name: &str, file: &str, robots: usize, steps: u64, start_patience: Duration) {
        // The world waits as long for the agents to join (a debug build on two cores).
        let join_timeout = start_patience.as_millis().to_string();
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let dir = scratch(name);
        let scenario = format!("{}/tests/scenarios/{file}", env!("CARGO_MANIFEST_DIR"));
        let steps_arg = steps.to_string();
        let args = [
            "--algorithm",
            "orca-fl",
            "--max-steps",
            &steps_arg,
            "--join-timeout-ms",
            &join_timeout,
        ];
        let background = start(name, &scenario, &args, &dir);
        let deadline = Instant::now() + start_patience;
        let mut most = 0;
        while most < robots && Instant::now() < deadline {
            most = most.max(agents_of(&run_id(name)).len());
            std::thread::sleep(Duration::from_millis(500));
        }
        assert_eq!(most, robots, "ps showed at most {most} agent processes");
        let (status, errors) = finish(background, &dir, Duration::from_secs(600));
        assert!(status.success(), "{errors}");
        let report = report(&dir);
        assert_eq!(report["robots"], robots);
        assert_eq!(report["steps"], steps);
        assert_eq!(report["lost"], 0, "{errors}");
        assert_eq!(report["rejected_messages"], 0, "{errors}");
        assert!(agents_of(&run_id(name)).is_empty(), "agent processes outlived the run");
    }

    #[test]
    fn a_hundred_robot_processes_run() {
        robot_processes_run("hundred", "hundred.toml", 100, 30, Duration::from_secs(120));
    }

    /// Guards what a service per topic and robot broke: the world held about 20 descriptors
    /// per agent and ran out at 20,000, and iceoryx2's default pools took gigabytes.
    #[test]
    fn a_thousand_robot_processes_run() {
        robot_processes_run("thousand", "thousand.toml", 1000, 10, Duration::from_secs(400));
    }

    /// Guards a silent hang: with ipc, an agent started without `--direct` in a direct run
    /// would publish its Commands where the world never listens.
    #[test]
    fn an_agent_started_for_the_wrong_medium_says_so() {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let run_id = run_id("wrong-medium");
        let world = Command::new(env!("CARGO_BIN_EXE_swarm"))
            .args([
                "world",
                "circle",
                "--medium",
                "direct",
                "--run-id",
                &run_id,
                "--join-timeout-ms",
                "20000",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("swarm world starts");
        let _world = Background(world);
        let output = swarm(&["agents", "--ids", "0", "--robots", "16", "--run-id", &run_id], "");
        assert!(!output.status.success(), "the agent ran: {}", stderr(&output));
        assert!(
            stderr(&output).contains("start the agent with --direct"),
            "{}",
            stderr(&output)
        );
    }

    /// Guards a hang: agents and observer started on their own (as on other machines) waited
    /// forever for a world that had died. They hear its heartbeat while it waits for everyone
    /// to join, and while it ticks without them (their robot lost), and end with an error once
    /// it has been silent for long.
    #[test]
    fn a_world_that_dies_is_noticed_by_its_agents_and_observer() {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let dir = scratch("world-dies");
        let run_id = run_id("world-dies");
        let role = |args: &[&str], name: &str| {
            let child = Command::new(env!("CARGO_BIN_EXE_swarm"))
                .args(args)
                .args(["--run-id", &run_id, "--world-silence-s", "3"])
                .stdout(Stdio::null())
                .stderr(std::fs::File::create(dir.join(name)).unwrap())
                .spawn()
                .expect("swarm starts");
            Background(child)
        };
        let log = |name: &str| std::fs::read_to_string(dir.join(name)).unwrap_or_default();
        let running = |child: &mut Background, name: &str| {
            assert!(child.0.try_wait().unwrap().is_none(), "{name} ended: {}", log(name));
        };
        let report = dir.join("report.json");
        let mut observer = role(
            &["observer", "--robots", "16", "--report", report.to_str().unwrap()],
            "observer.log",
        );
        std::thread::sleep(Duration::from_secs(1));
        // Sixteen robots, two agents: the world waits 20 s for the others (longer than the 15 s
        // of silence allowed before the first tick), then ticks in real time without them.
        let world_args = [
            "world",
            "circle",
            "--clock",
            "realtime",
            "--join-timeout-ms",
            "20000",
            "--max-steps",
            "100000",
        ];
        let mut world = role(&world_args, "world.log");
        let mut agents = role(&["agents", "--ids", "0-1", "--robots", "16"], "agents.log");
        std::thread::sleep(Duration::from_secs(24));
        running(&mut agents, "agents.log");
        running(&mut observer, "observer.log");
        // Robot 1's agent stops answering: lost, it gets no Sense, yet must not think the
        // world gone.
        let pids = agents_of(&run_id);
        let (robot_1, _) = pids
            .iter()
            .find(|(_, line)| line.contains("--id 1 "))
            .expect("agent 1 runs");
        assert!(
            Command::new("kill")
                .args(["-STOP", &robot_1.to_string()])
                .status()
                .unwrap()
                .success()
        );
        std::thread::sleep(Duration::from_millis(2500));
        assert!(
            Command::new("kill")
                .args(["-CONT", &robot_1.to_string()])
                .status()
                .unwrap()
                .success()
        );
        std::thread::sleep(Duration::from_secs(6));
        assert_eq!(agents_of(&run_id).len(), 2, "an agent ended: {}", log("agents.log"));
        running(&mut observer, "observer.log");
        assert!(log("world.log").contains("robot 1 is lost"), "{}", log("world.log"));
        world.0.kill().unwrap();
        world.0.wait().unwrap();
        let deadline = Instant::now() + Duration::from_secs(30);
        for (child, name) in [(&mut agents, "agents.log"), (&mut observer, "observer.log")] {
            let status = loop {
                if let Some(status) = child.0.try_wait().unwrap() {
                    break status;
                }
                assert!(Instant::now() < deadline, "{name}: still running: {}", log(name));
                std::thread::sleep(Duration::from_millis(200));
            };
            assert!(!status.success(), "{name}: {}", log(name));
            assert!(
                log(name).contains("heard nothing from the world"),
                "{name}: {}",
                log(name)
            );
        }
        assert_eq!(
            log("agents.log").matches("heard nothing from the world").count(),
            2,
            "{}",
            log("agents.log")
        );
        assert!(report.exists(), "the observer reported nothing of what it saw");
    }

    #[test]
    fn a_killed_agent_is_reported_lost_and_the_run_finishes() {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let dir = scratch("killed");
        let background = start("killed", "circle", &["--algorithm", "orca", "--max-steps", "200"], &dir);
        let run = run_id("killed");
        // Let it run a little first.
        let agents = agents_up(&run, 16, Duration::from_millis(500));
        let victim = agents
            .into_iter()
            .find(|(_, line)| line.contains("--id 3 "))
            .expect("agent 3")
            .0;
        let killed = Command::new("kill").args(["-9", &victim.to_string()]).status().unwrap();
        assert!(killed.success());
        let (status, errors) = finish(background, &dir, Duration::from_secs(300));
        assert!(status.success(), "{errors}");
        let report = report(&dir);
        assert_eq!(report["lost"], 1, "{report}");
        assert_eq!(report["steps"], 200, "{report}");
        let leftovers: Vec<_> = std::fs::read_dir("/dev/shm")
            .map(|entries| {
                entries
                    .filter_map(Result::ok)
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .collect()
            })
            .unwrap_or_default();
        assert!(
            !leftovers
                .iter()
                .any(|name| name.starts_with("orca_swarm_") && !name.ends_with(".global_mgmt") && name.contains(&run)),
            "shared memory left behind: {leftovers:?}"
        );
    }

    /// One agent process per robot, and a robot outlives its agent: in one run (realtime, so
    /// that it lasts), on each backend, agent 3 is killed and a new one started 3 s later,
    /// after robot 3 was declared lost; agent 5 is killed and a new one started at once; and
    /// a second agent is started for robot 7, whose own agent lives. Robots 3 and 5 must be
    /// taken back (a new agent 3 was once ignored, exiting 0), the second agent 7 refused with
    /// an error naming the robot (two agents 7 once both drove it on zenoh, and on ipc a
    /// second agent could take the uplink place of a robot's own), and the first agent 7 kept.
    #[test]
    fn a_restarted_agent_takes_its_robot_back_and_a_second_one_is_refused() {
        for backend in ["ipc", "zenoh"] {
            let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
            let name = format!("claims-{backend}");
            let dir = scratch(&name);
            let run = run_id(&name);
            let port = std::net::TcpListener::bind("127.0.0.1:0")
                .unwrap()
                .local_addr()
                .unwrap()
                .port();
            let (listen, connect) = (format!("tcp/127.0.0.1:{port}"), format!("tcp/127.0.0.1:{port}"));
            let mut args = vec![
                "--algorithm",
                "orca",
                "--clock",
                "realtime",
                "--speed",
                "1",
                "--max-steps",
                "100",
            ];
            let mut agent_link = vec!["--run-id", run.as_str(), "--robots", "16"];
            if backend == "zenoh" {
                args.extend(["--transport", "zenoh", "--listen", &listen]);
                agent_link.extend(["--transport", "zenoh", "--connect", &connect]);
            }
            let background = start(&name, "circle", &args, &dir);
            let agents = agents_up(&run, 16, Duration::from_millis(1000));
            let pid_of = |id: u32| {
                agents
                    .iter()
                    .find(|(_, line)| line.contains(&format!("--id {id} ")))
                    .unwrap_or_else(|| panic!("agent {id}"))
                    .0
            };
            let agent = |id: &str, log: &str| {
                let mut command = Command::new(env!("CARGO_BIN_EXE_swarm"));
                command.args(["agent", "--id", id]).args(&agent_link);
                command
                    .stdout(Stdio::null())
                    .stderr(std::fs::File::create(dir.join(log)).unwrap());
                Background(command.spawn().expect("an agent starts"))
            };
            let kill = |pid: u32| {
                assert!(
                    Command::new("kill")
                        .args(["-9", &pid.to_string()])
                        .status()
                        .unwrap()
                        .success()
                )
            };

            kill(pid_of(5));
            std::thread::sleep(Duration::from_millis(100));
            let mut new_5 = agent("5", "agent-5.log");
            kill(pid_of(3));
            let mut second_7 = agent("7", "agent-7.log");
            std::thread::sleep(Duration::from_millis(3000));
            let mut new_3 = agent("3", "agent-3.log");

            let (status, log) = finish(background, &dir, Duration::from_secs(120));
            assert!(status.success(), "{backend}: {log}");
            let refused = second_7.0.wait().unwrap();
            let refusal = std::fs::read_to_string(dir.join("agent-7.log")).unwrap();
            assert!(
                !refused.success(),
                "{backend}: the second agent 7 was not refused: {refusal}"
            );
            assert!(
                refusal.contains("refused this process as robot 7"),
                "{backend}: {refusal}"
            );
            for (id, process) in [(3, &mut new_3), (5, &mut new_5)] {
                let ended = process.0.wait().unwrap();
                let own_log = std::fs::read_to_string(dir.join(format!("agent-{id}.log"))).unwrap();
                assert!(ended.success(), "{backend}: the new agent {id} failed: {own_log}");
            }
            let report = report(&dir);
            assert_eq!(report["rejoined"], 2, "{backend}: {report}\n{log}");
            assert_eq!(report["refused_claimants"], 1, "{backend}: {report}");
            // Robot 3 was declared lost before its new agent came; robot 5 is too if its new
            // agent took more than a second to start and say hello (a loaded machine).
            let lost = report["lost"].as_u64().unwrap();
            assert!(lost == 1 || lost == 2, "{backend}: {report}");
            assert_eq!(report["steps"], 100, "{backend}: {report}");
            let robot_3 = &report["per_robot"][3];
            assert!(
                robot_3["path_length"].as_f64().unwrap() > 20.0,
                "{backend}: robot 3 did not go on: {robot_3}"
            );
        }
    }

    /// On ipc a second agent for a taken id once took one of the uplink's places, one per
    /// robot, so that the last of the real agents to connect failed
    /// (`ExceedsMaxSupportedPublishers`) and the world waited out its 120 s join for that
    /// robot. Started before the run, the second agent 3 must cost no robot: one of the two
    /// agents 3 is refused, and the run goes through at once with none lost.
    #[test]
    fn a_second_agent_started_first_takes_no_robots_place() {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let name = "claims-first";
        let dir = scratch(name);
        let run = run_id(name);
        let mut early = Command::new(env!("CARGO_BIN_EXE_swarm"));
        early.args(["agent", "--id", "3", "--robots", "16", "--run-id", &run]);
        early
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(dir.join("early-3.log")).unwrap());
        let _early = Background(early.spawn().expect("an agent starts"));
        std::thread::sleep(Duration::from_millis(500));
        let background = start(
            name,
            "circle",
            &["--algorithm", "orca", "--max-steps", "60", "--join-timeout-ms", "30000"],
            &dir,
        );
        let (status, log) = finish(background, &dir, Duration::from_secs(25));
        assert!(status.success(), "{log}");
        let report = report(&dir);
        assert_eq!(report["lost"], 0, "{report}\n{log}");
        assert_eq!(report["refused_claimants"], 1, "{report}");
        assert_eq!(report["steps"], 60, "{report}");
    }

    /// With every agent killed the run must end saying so, with a failure: it once ended at
    /// once as "every robot arrived" (no live robot, so all of them at their goals) and exit 0.
    #[test]
    fn a_run_whose_robots_are_all_lost_fails_and_says_so() {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let dir = scratch("all-lost");
        // Realtime, where a robot silent for a second is lost whatever the transport reports
        // of its process; a robot whose agent dies before it joins is lost when the join
        // times out, short here.
        let args = [
            "--algorithm",
            "orca",
            "--max-steps",
            "2000",
            "--clock",
            "realtime",
            "--speed",
            "0.2",
            "--join-timeout-ms",
            "15000",
        ];
        let background = start("all-lost", "moving-disc", &args, &dir);
        let run = run_id("all-lost");
        // Time to join: a run that never started ends otherwise ("no robot joined").
        let victims = agents_up(&run, 10, Duration::from_millis(3000));
        for (pid, _) in victims {
            let _ = Command::new("kill").args(["-9", &pid.to_string()]).status();
        }
        let (status, errors) = finish(background, &dir, Duration::from_secs(120));
        assert!(!status.success(), "exit 0 although every robot was lost:\n{errors}");
        assert!(errors.contains("every robot was lost"), "{errors}");
        let report = report(&dir);
        assert_eq!(report["lost"], 10, "{report}");
        assert!(report["steps"].as_u64().unwrap() < 2000, "{report}");
    }

    /// SIGTERM to `swarm agents` sometimes left an agent running (orphaned) for up to 120 s,
    /// and killing it while it spawned left node directories no later run removed. Stopped
    /// either way, mid-start, it must leave no agent behind; stopped by SIGTERM, no node
    /// state of the run either.
    #[test]
    fn stopping_swarm_agents_leaves_no_agent_behind() {
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        for signal in ["-TERM", "-KILL"] {
            let run = run_id(&format!("orphans{signal}"));
            let mut agents = Command::new(env!("CARGO_BIN_EXE_swarm"))
                .args(["agents", "--ids", "0-39", "--robots", "40", "--run-id", &run])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap();
            let deadline = Instant::now() + Duration::from_secs(60);
            while agents_of(&run).len() < 5 {
                assert!(Instant::now() < deadline, "the agents did not start");
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = Command::new("kill").args([signal, &agents.id().to_string()]).status();
            let _ = agents.wait();
            let deadline = Instant::now() + Duration::from_secs(10);
            while !agents_of(&run).is_empty() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(100));
            }
            let left = agents_of(&run);
            for (pid, _) in &left {
                let _ = Command::new("kill").args(["-9", &pid.to_string()]).status();
            }
            assert!(left.is_empty(), "{signal}: agents left running: {left:?}");
            if signal == "-TERM" {
                let nodes = std::path::Path::new("/tmp/iceoryx2/nodes");
                let named: Vec<_> = std::fs::read_dir(nodes)
                    .map(|entries| entries.filter_map(Result::ok).map(|entry| entry.path()).collect())
                    .unwrap_or_default();
                let of_run = named
                    .iter()
                    .filter(|dir| {
                        std::fs::read(dir.join("orca_swarm_node.details"))
                            .is_ok_and(|details| String::from_utf8_lossy(&details).contains(&run))
                    })
                    .count();
                assert_eq!(of_run, 0, "node state of {run} left behind");
            }
        }
    }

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

    /// With a delayed medium an agent decides on older broadcasts without waiting for the
    /// tick's Frame, so its Command may reach the world while it still gathers States: it
    /// must count for the tick, or every robot misses its ticks and is declared lost.
    #[test]
    fn commands_that_come_before_the_frame_count() {
        let scenario = scratch("delayed-medium-scenario").join("delayed.toml");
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

    /// A stranger on an unsecured zenoh endpoint takes robot 3 once its agent is killed (as
    /// anyone may take a lost robot back there) and commands it to 1000 m/s, for the tick
    /// under way and for one far ahead: the world must keep the robot within its speed limit
    /// and count what it did not act on. (Before the world enforced the limit, robot 3 reached
    /// 96 m/s.)
    #[test]
    fn a_forged_command_cannot_drive_a_robot_past_its_limit() {
        use glam::Vec2;
        use orca_swarm::link::Link;
        use orca_swarm::options::{LinkArgs, TransportKind};
        use proto::message::{Command as RobotCommand, Message, Peer};
        use proto::{Sizing, Subscription, Topic};

        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let dir = scratch("forged-command");
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let name = "forged-command";
        let args = [
            "--transport",
            "zenoh",
            "--listen",
            &endpoint,
            "--algorithm",
            "orca",
            "--max-steps",
            "400",
        ];
        let swarm = start(name, "circle", &args, &dir);
        let agents = agents_up(&run_id(name), 16, Duration::ZERO);
        let victim = agents
            .iter()
            .find(|(_, line)| line.contains("--id 3 "))
            .expect("agent 3")
            .0;
        let link_args = LinkArgs {
            run_id: Some(run_id(name)),
            transport: TransportKind::Zenoh,
            listen: Vec::new(),
            connect: vec![endpoint.clone()],
            multicast_scouting: false,
            secure: None,
            world_silence_s: 60,
        };
        // The world listens once the launcher has started it.
        let deadline = Instant::now() + Duration::from_secs(60);
        let mut attacker = loop {
            match Link::connect(&link_args, Peer::Robot(3), Sizing::new(16)) {
                Ok(link) => break link,
                Err(error) => {
                    assert!(Instant::now() < deadline, "cannot reach the world: {error}");
                    std::thread::sleep(Duration::from_millis(200));
                }
            }
        };
        // Over and over through every tick, so that the last Command of robot 3 the world
        // reads for a tick is often the forged one.
        assert!(
            Command::new("kill")
                .args(["-9", &victim.to_string()])
                .status()
                .unwrap()
                .success()
        );
        // Robot 3's own agent is gone: the stranger takes the robot, as anyone may take a lost
        // robot back over unsecured zenoh (a ready signal, then a Command each tick).
        let truth = attacker.subscribe(Subscription::Truth).unwrap();
        let command = attacker.advertise(Topic::Command(3)).unwrap();
        let ready = Message::Command(RobotCommand::velocity(3, Vec2::ZERO));
        // A State each tick too: the relay waits for every live robot's.
        let state_topic = attacker.advertise(Topic::State(3)).unwrap();
        let state = Message::State(proto::message::State {
            robot: 3,
            position: Vec2::ZERO,
            velocity: Vec2::ZERO,
            radius: 1.0,
        });
        let forged = Message::Command(RobotCommand::velocity(3, Vec2::new(1000.0, 0.0)));
        let mut swarm = swarm;
        let mut current = None;
        let mut ticks_heard = 0;
        let mut last_ready = None::<Instant>;
        while swarm.0.try_wait().unwrap().is_none() {
            assert!(
                Instant::now() < deadline + Duration::from_secs(60),
                "the run did not finish"
            );
            let mut fresh = false;
            attacker
                .receive(truth, |envelope| {
                    current = Some(envelope.header.tick + 1);
                    ticks_heard += 1;
                    fresh = true;
                })
                .unwrap();
            // Paced, a tick at a time: a flood would overrun the world's queue for robot 3,
            // and lockstep would wait out its tick timeout for the Command lost in it.
            if last_ready.is_none_or(|at| at.elapsed() >= Duration::from_millis(200)) {
                attacker.send(command, 0, &ready).unwrap();
                last_ready = Some(Instant::now());
            }
            if let (Some(tick), true) = (current, fresh) {
                attacker.send(state_topic, tick, &state).unwrap();
                attacker.send(command, tick, &forged).unwrap();
                attacker.send(command, tick + 1000, &forged).unwrap();
            }
            let _ = attacker.wait(Duration::from_millis(5));
        }
        drop(attacker);
        let (status, log) = finish(swarm, &dir, Duration::from_secs(10));
        assert!(status.success(), "{log}");
        assert!(ticks_heard > 10, "the attacker heard too few ticks ({ticks_heard})");
        let report = report(&dir);
        let fastest = report["max_speed_seen"].as_f64().unwrap();
        assert!(fastest <= 10.0 * 1.0001, "a robot reached {fastest} m/s: {report}");
        assert!(report["ignored_commands"].as_u64().unwrap() >= 1, "{report}");
        // And the forged Command of the tick under way was acted on, cut to the limit.
        assert!(report["clamped_commands"].as_u64().unwrap() >= 1, "{report}");
    }

    /// Secured zenoh runs against a real zenoh client (eclipse-zenoh for Python, which
    /// .ci/run installs): tests/attack/zenoh_attacker.py.
    mod secured {
        use super::*;

        fn attacker(args: &[&str]) -> serde_json::Value {
            let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/attack/zenoh_attacker.py");
            let output = Command::new("python3")
                .arg(script)
                .args(args)
                .output()
                .expect("python3 runs");
            assert!(
                output.status.success(),
                "the attacker failed (is eclipse-zenoh installed? `pip install eclipse-zenoh==1.10.2`):\n{}",
                String::from_utf8_lossy(&output.stderr)
            );
            serde_json::from_slice(&output.stdout).expect("the attacker prints JSON")
        }

        /// `swarm secure init` into a fresh directory.
        fn keys(name: &str, robots: u32) -> PathBuf {
            let dir = scratch(name).join("keys");
            let output = swarm(
                &["secure", "init", dir.to_str().unwrap(), "--robots", &robots.to_string()],
                "",
            );
            assert!(output.status.success(), "{}", stderr(&output));
            dir
        }

        fn free_port() -> u16 {
            std::net::TcpListener::bind("127.0.0.1:0")
                .unwrap()
                .local_addr()
                .unwrap()
                .port()
        }

        #[test]
        fn secure_init_writes_every_role_and_keeps_keys_private() {
            let dir = keys("secure-init", 4);
            for role in ["world", "observer", "launcher", "robot-0", "robot-3"] {
                for file in [
                    format!("{role}.pem"),
                    format!("{role}-key.pem"),
                    format!("{role}.json5"),
                ] {
                    assert!(dir.join(&file).is_file(), "no {file}");
                }
                let config = std::fs::read_to_string(dir.join(format!("{role}.json5"))).unwrap();
                // Absolute paths inside: a client anywhere on this machine opens it.
                assert!(config.contains(&format!(
                    "\"{}",
                    dir.canonicalize().unwrap().join(format!("{role}-key.pem")).display()
                )));
            }
            assert!(!dir.join("robot-4.json5").exists());
            use std::os::unix::fs::PermissionsExt;
            for secret in ["robot-3-key.pem", "ca-key.pem"] {
                let mode = std::fs::metadata(dir.join(secret)).unwrap().permissions().mode();
                assert_eq!(mode & 0o077, 0, "{secret} is readable by others: {mode:o}");
            }
            let mode = std::fs::metadata(&dir).unwrap().permissions().mode();
            assert_eq!(mode & 0o077, 0, "the key directory is open to others: {mode:o}");
            // Never over old keys.
            let again = swarm(&["secure", "init", dir.to_str().unwrap(), "--robots", "4"], "");
            assert!(!again.status.success());
            assert!(stderr(&again).contains("not empty"), "{}", stderr(&again));
        }

        #[test]
        fn a_session_without_this_runs_certificate_cannot_open() {
            let dir = keys("strangers", 4);
            let foreign = keys("strangers-foreign", 4);
            let port = free_port().to_string();
            let outcome = attacker(&["strangers", dir.to_str().unwrap(), foreign.to_str().unwrap(), &port]);
            assert_eq!(outcome["plain_tcp"], false, "{outcome}");
            assert_eq!(outcome["tls_without_certificate"], false, "{outcome}");
            assert_eq!(outcome["tls_foreign_authority"], false, "{outcome}");
            assert_eq!(
                outcome["robot_3"], true,
                "the run's own robot could not open: {outcome}"
            );
        }

        #[test]
        fn robot_3_may_put_on_its_own_keys_only() {
            let dir = keys("acl", 8);
            let outcome = attacker(&["acl", dir.to_str().unwrap(), &free_port().to_string()]);
            assert_eq!(
                outcome["received"],
                serde_json::json!(["command/3", "state/3"]),
                "{outcome}"
            );
        }

        #[test]
        fn unsecured_endpoints_and_ipc_are_refused_in_a_secured_run() {
            let dir = keys("refused", 16);
            let ipc = swarm(&["run", "circle", "--quiet", "--secure", dir.to_str().unwrap()], "");
            assert!(!ipc.status.success());
            assert!(
                stderr(&ipc).contains("--secure is for --transport zenoh"),
                "{}",
                stderr(&ipc)
            );
            let tcp = swarm(
                &[
                    "world",
                    "circle",
                    "--run-id",
                    "refused",
                    "--transport",
                    "zenoh",
                    "--secure",
                    dir.to_str().unwrap(),
                    "--listen",
                    "tcp/127.0.0.1:7447",
                ],
                "",
            );
            assert!(!tcp.status.success());
            assert!(stderr(&tcp).contains("only tls/ endpoints"), "{}", stderr(&tcp));
            let direct = swarm(
                &[
                    "run",
                    "circle",
                    "--quiet",
                    "--transport",
                    "zenoh",
                    "--medium",
                    "direct",
                    "--secure",
                    dir.to_str().unwrap(),
                ],
                "",
            );
            assert!(!direct.status.success());
            assert!(stderr(&direct).contains("relay medium"), "{}", stderr(&direct));
            let few = keys("refused-few", 4);
            let short = swarm(
                &[
                    "run",
                    "circle",
                    "--quiet",
                    "--transport",
                    "zenoh",
                    "--secure",
                    few.to_str().unwrap(),
                ],
                "",
            );
            assert!(!short.status.success());
            assert!(stderr(&short).contains("robot-4.json5"), "{}", stderr(&short));
        }

        /// The hostile tester's attacks, as robot 3 with its own valid configuration: forged
        /// Commands (ready signals too) and States of robot 5, on robot 5's keys and on robot
        /// 3's own, a Stop as the world and as the launcher, a Truth of 16 robots on one spot,
        /// on every tick of the run; and eavesdropping on robot 5's Senses, on the Truth and on
        /// everything. zenoh must refuse them all, or the world reject them (robot 5's on robot
        /// 3's keys), so the run's trace and report equal those of the same run without the
        /// attacker, but for the rejections counted.
        #[test]
        fn robot_3s_forgeries_change_nothing_in_a_secured_run() {
            use glam::Vec2;
            use proto::codec::encode;
            use proto::message::{
                Command as RobotCommand, Control, ControlKind, Header, Message, PROTOCOL_VERSION, Peer, State,
                TrueRobot, Truth,
            };

            let dir = keys("forgeries", 16);
            let common = [
                "--transport",
                "zenoh",
                "--secure",
                dir.to_str().unwrap(),
                "--algorithm",
                "orca",
                "--seed",
                "3",
            ];
            let quiet = run("forgeries-quiet", "circle", &common);

            let name = "forgeries-attacked";
            let scratch_dir = scratch(name);
            let port = free_port();
            let endpoint = format!("tls/127.0.0.1:{port}");
            let trace_path = scratch_dir.join("trace.csv");
            let mut args: Vec<&str> = common.to_vec();
            args.extend(["--listen", &endpoint, "--trace", trace_path.to_str().unwrap()]);

            let run = proto::RunId::new(&run_id(name)).unwrap();
            let header = |tick, sender| Header {
                version: PROTOCOL_VERSION,
                run: run.token(),
                tick,
                sender,
                incarnation: 7,
            };
            let robot = TrueRobot {
                position: Vec2::ZERO,
                velocity: Vec2::ZERO,
                lost: false,
                commanded: Vec2::ZERO,
                fallback: false,
                nearest: None,
                belief_error: None,
            };
            let forgeries: Vec<(&str, Peer, Message)> = vec![
                (
                    "command5",
                    Peer::Robot(5),
                    Message::Command(RobotCommand::velocity(5, Vec2::new(1000.0, 0.0))),
                ),
                (
                    "state5",
                    Peer::Robot(5),
                    Message::State(State {
                        robot: 5,
                        position: Vec2::ZERO,
                        velocity: Vec2::ZERO,
                        radius: 1.0,
                    }),
                ),
                (
                    "stop",
                    Peer::World,
                    Message::Control(Control {
                        kind: ControlKind::Stop,
                        reason: "forged".into(),
                    }),
                ),
                (
                    "launcher_stop",
                    Peer::Launcher,
                    Message::Control(Control {
                        kind: ControlKind::Stop,
                        reason: "forged".into(),
                    }),
                ),
                (
                    "truth",
                    Peer::World,
                    Message::Truth(Truth {
                        robots: vec![robot; 16],
                        movers: Vec::new(),
                        rejected_messages: 0,
                        rejoined: 0,
                        refused_claimants: 0,
                        clamped_commands: 0,
                        ignored_commands: 0,
                    }),
                ),
            ];
            let mut payloads = serde_json::Map::new();
            for (kind, sender, message) in &forgeries {
                let by_tick: serde_json::Map<String, serde_json::Value> = (0..400u64)
                    .map(|tick| {
                        let bytes = encode(header(tick, *sender), message).unwrap();
                        let hex: String = bytes.iter().map(|byte| format!("{byte:02x}")).collect();
                        (tick.to_string(), serde_json::Value::String(hex))
                    })
                    .collect();
                payloads.insert(kind.to_string(), serde_json::Value::Object(by_tick));
            }
            let payload_file = scratch_dir.join("payloads.json");
            std::fs::write(&payload_file, serde_json::Value::Object(payloads).to_string()).unwrap();

            let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
            // The attacker first: it keeps trying until the world listens, and is in before
            // the agents have all joined.
            let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/attack/zenoh_attacker.py");
            let attack = Command::new("python3")
                .arg(script)
                .args([
                    "attack",
                    dir.to_str().unwrap(),
                    &endpoint,
                    run.as_str(),
                    payload_file.to_str().unwrap(),
                ])
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .expect("python3 starts");
            std::thread::sleep(Duration::from_millis(500));
            let swarm = start(name, "circle", &args, &scratch_dir);
            let (status, log) = finish(swarm, &scratch_dir, Duration::from_secs(180));
            let attack = attack.wait_with_output().unwrap();
            assert!(status.success(), "{log}");
            assert!(
                attack.status.success(),
                "the attacker failed: {}",
                String::from_utf8_lossy(&attack.stderr)
            );
            let seen: serde_json::Value = serde_json::from_slice(&attack.stdout).unwrap();
            eprintln!("the attacker: {seen}");

            // The attacker was in the run for most of its ticks, as robot 3 may be...
            assert!(seen["frames"].as_u64().unwrap() > 100, "{seen}");
            assert!(seen["sense3"].as_u64().unwrap() > 100, "{seen}");
            assert!(seen["puts"].as_u64().unwrap() > 500, "{seen}");
            // ...heard nothing robot 3 may not...
            assert_eq!(seen["sense5"], 0, "{seen}");
            assert_eq!(seen["truth"], 0, "{seen}");
            assert_eq!(seen["everything"], 0, "{seen}");
            // ...and changed nothing.
            let attacked = Command::new("true").output().unwrap();
            assert_same_trace(
                "the runs with and without the attacker",
                (&quiet.0, &quiet.1),
                (&attacked, &scratch_dir),
            );
            // Robot 5's messages on robot 3's own keys reached the world, which rejected them.
            let attacked_report = report(&scratch_dir);
            assert!(
                attacked_report["rejected_messages"].as_u64().unwrap() > 100,
                "{attacked_report}"
            );
            assert_eq!(attacked_report["refused_claimants"], 0, "{attacked_report}");
            let without_wall_time = |dir: &Path| {
                let mut report = report(dir);
                report.as_object_mut().unwrap().remove("wall_time_s");
                report.as_object_mut().unwrap().remove("rejected_messages");
                report
            };
            assert_eq!(without_wall_time(&quiet.1), without_wall_time(&scratch_dir));
        }
    }
}
