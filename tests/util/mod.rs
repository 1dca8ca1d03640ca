//! What the integration tests share: running `swarm`, scratch directories, whole runs and
//! background processes.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

pub mod hosts;
pub mod impair;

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

/// A test's own directory, removed with everything in it when dropped, whether the test
/// passed or panicked (set `ORCA_SWARM_KEEP_TEST_FILES` to keep them for a look).
pub struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;

    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if std::env::var_os("ORCA_SWARM_KEEP_TEST_FILES").is_none() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// The guard itself: a test's files go with it (they were left behind, about a hundred a run).
#[test]
fn a_scratch_directory_goes_when_its_guard_does() {
    let dir = scratch("scratch-guard");
    std::fs::write(dir.join("file"), "x").unwrap();
    let path = dir.to_path_buf();
    drop(dir);
    assert!(!path.exists() || std::env::var_os("ORCA_SWARM_KEEP_TEST_FILES").is_some());
}

/// A fresh directory for one test's files.
pub fn scratch(name: &str) -> Scratch {
    let dir = std::env::temp_dir().join(format!("orca-swarm-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    Scratch(dir)
}

/// One swarm at a time: they are dozens of processes each.
pub static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

pub fn run_id(name: &str) -> String {
    format!("test-{name}-{}", std::process::id())
}

/// `swarm run SCENARIO --quiet --run-id ... ARGS`, writing the trace and report into `dir`.
pub fn run(name: &str, scenario: &str, args: &[&str]) -> (Output, Scratch) {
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

pub fn trace(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("trace.csv")).unwrap()
}

/// Asserts that two runs gave the same trace; if not, shows where they part and what
/// both runs logged (a robot declared lost shows there), not just two long strings.
pub fn assert_same_trace(
    what: &str,
    (first_output, first): (&Output, &Path),
    (second_output, second): (&Output, &Path),
) {
    let Some(parted) = parting(&trace(first), &trace(second)) else {
        return;
    };
    panic!(
        "{what} differ at {parted}\nlost: {} and {}\n--- first run's log:\n{}\n--- second run's log:\n{}",
        report(first)["lost"],
        report(second)["lost"],
        stderr(first_output),
        stderr(second_output)
    );
}

/// Where two traces part, if they do: the first line that differs, or that one is a prefix.
pub fn parting(first: &str, second: &str) -> Option<String> {
    if first == second {
        return None;
    }
    Some(
        first
            .lines()
            .zip(second.lines())
            .enumerate()
            .find(|(_, (a, b))| a != b)
            .map_or_else(
                || {
                    format!(
                        "one trace is a prefix of the other ({} and {} lines)",
                        first.lines().count(),
                        second.lines().count()
                    )
                },
                |(line, (a, b))| format!("line {}: {a}\n     vs: {b}", line + 1),
            ),
    )
}

/// The in-process runner's trace of `scenario` with `algorithm` for `steps` steps (`swarm
/// simulate`), written into `dir`.
pub fn runner_trace(dir: &Path, scenario: &str, algorithm: &str, steps: u64) -> String {
    let reference = dir.join("runner.csv");
    let steps = steps.to_string();
    let output = swarm(
        &[
            "simulate",
            scenario,
            "--algorithm",
            algorithm,
            "--max-steps",
            &steps,
            "--trace",
            reference.to_str().unwrap(),
        ],
        "",
    );
    assert!(output.status.success(), "{}", stderr(&output));
    std::fs::read_to_string(reference).unwrap()
}

pub fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

/// The pids of the agent processes of a run (their command lines carry its id).
pub fn agents_of(run_id: &str) -> Vec<(u32, String)> {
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
pub fn agents_up(run_id: &str, count: usize, settle: Duration) -> Vec<(u32, String)> {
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
pub struct Background(pub Child);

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
pub fn start(name: &str, scenario: &str, args: &[&str], dir: &Path) -> Background {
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
pub fn finish(mut background: Background, dir: &Path, timeout: Duration) -> (std::process::ExitStatus, String) {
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

/// Waits until the observer's trace at `path` has something: it fills in 8 KiB steps, and the
/// first tick comes only once every robot is ready, so the run is then a few ticks in.
pub fn await_trace(path: &Path) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while std::fs::metadata(path).map_or(0, |metadata| metadata.len()) == 0 {
        assert!(Instant::now() < deadline, "the run did not start ticking");
        std::thread::sleep(Duration::from_millis(20));
    }
}
