//! Secured zenoh runs against a real zenoh client (eclipse-zenoh for Python, which
//! .ci/run installs): tests/attack/zenoh_attacker.py.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::util::*;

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

/// A run's key directory, inside a test's scratch directory (removed with it).
struct Keys {
    dir: PathBuf,
    _scratch: Scratch,
}

impl std::ops::Deref for Keys {
    type Target = Path;

    fn deref(&self) -> &Path {
        &self.dir
    }
}

/// `swarm secure init` into a new directory (which init makes, private).
fn keys(name: &str, robots: u32) -> Keys {
    keys_with(name, robots, &[])
}

/// As [`keys`], with more flags (`--bridge A-B`).
fn keys_with(name: &str, robots: u32, flags: &[&str]) -> Keys {
    let scratch = scratch(name);
    let dir = scratch.join("keys");
    let robots = robots.to_string();
    let mut args = vec!["secure", "init", dir.to_str().unwrap(), "--robots", &robots];
    args.extend_from_slice(flags);
    let output = swarm(&args, "");
    assert!(output.status.success(), "{}", stderr(&output));
    Keys { dir, _scratch: scratch }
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
    let mode = std::fs::metadata(&*dir).unwrap().permissions().mode();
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
        serde_json::json!(["command/3", "ready/3", "state/3"]),
        "{outcome}"
    );
}

/// A bridge's identity speaks for its own robots, one by one and in batches, and for no others.
#[test]
fn a_bridge_may_put_for_its_own_robots_only() {
    let dir = keys_with("acl-bridge", 16, &["--bridge", "0-7", "--bridge", "8-15"]);
    let outcome = attacker(&["acl", dir.to_str().unwrap(), &free_port().to_string(), "bridge-8-15"]);
    assert_eq!(
        outcome["received"],
        serde_json::json!([
            "batch/command/8-15",
            "batch/ready/8-15",
            "batch/state/8-15",
            "command/9",
            "state/15"
        ]),
        "{outcome}"
    );
}

/// A secured run with its robots behind a bridge: the bridge's role (`--bridge` at `secure
/// init`) carries them, the trace is the unsecured ipc run's; keys made without that role
/// refuse the bridge before anything starts.
#[test]
fn a_secured_bridge_gives_the_ipc_trace_and_needs_its_role() {
    let args = ["--algorithm", "orca-fl", "--max-steps", "60", "--seed", "2"];
    let ipc = run("secured-bridge-ipc", "circle", &args);
    let dir = keys_with("secured-bridge", 16, &["--bridge", "0-15"]);
    let secured: Vec<&str> = args
        .iter()
        .copied()
        .chain(["--transport", "zenoh", "--bridge", "--secure", dir.to_str().unwrap()])
        .collect();
    let secured = run("secured-bridge-zenoh", "circle", &secured);
    assert_same_trace("ipc and a secured bridge", (&ipc.0, &ipc.1), (&secured.0, &secured.1));
    let without = keys("secured-bridge-without", 16);
    let refused = swarm(
        &[
            "run",
            "circle",
            "--quiet",
            "--transport",
            "zenoh",
            "--bridge",
            "--secure",
            without.to_str().unwrap(),
        ],
        "",
    );
    assert!(!refused.status.success());
    assert!(stderr(&refused).contains("bridge-0-15.json5"), "{}", stderr(&refused));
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
        Command as RobotCommand, Control, ControlKind, Header, Message, PROTOCOL_VERSION, Peer, State, TrueRobot, Truth,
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
    // A run whose observer missed a tick's Truth (two busy cores, a flood of refused puts)
    // lacks that tick's rows: it is run again, as `swarm table` does.
    let missed = |dir: &Path| {
        report(dir)["missed_truths"]
            .as_u64()
            .expect("a report counts the ticks its observer missed")
    };
    let mut quiet = run("forgeries-quiet-1", "circle", &common);
    for attempt in 2..=3 {
        if missed(&quiet.1) == 0 {
            break;
        }
        quiet = run(&format!("forgeries-quiet-{attempt}"), "circle", &common);
    }
    assert_eq!(
        missed(&quiet.1),
        0,
        "the run without the attacker missed ticks three times"
    );

    let attack_once = |name: &str| {
        let scratch_dir = scratch(name);
        // Before the port is chosen: another run starting meanwhile could take it (the launcher
        // picks free ports for zenoh runs too).
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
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
            localization_error: None,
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
                    command_latency: Default::default(),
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
        (seen, scratch_dir)
    };
    let (mut seen, mut scratch_dir) = attack_once("forgeries-attacked-1");
    for attempt in 2..=3 {
        if missed(&scratch_dir) == 0 {
            break;
        }
        (seen, scratch_dir) = attack_once(&format!("forgeries-attacked-{attempt}"));
    }
    assert_eq!(missed(&scratch_dir), 0, "the attacked run missed ticks three times");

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
    // All but the timings and the rejections (which the attack made).
    let comparable = |dir: &Path| {
        let mut report = report(dir);
        for field in ["wall_time_s", "tick_p50_us", "tick_p99_us", "rejected_messages"] {
            report.as_object_mut().unwrap().remove(field);
        }
        report
    };
    assert_eq!(comparable(&quiet.1), comparable(&scratch_dir));
}
