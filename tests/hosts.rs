//! Runs over several hosts (network namespaces joined by a bridge, `util::hosts`), over zenoh
//! TCP as the README's multi-machine commands start them: the observer on one host, the world
//! and robots 0-7 on a second, robots 8-15 on a third; each host's robots with a zenoh session
//! each, or over ipc behind the host's `swarm bridge` (`swarm agents --bridge`).

use std::path::Path;
use std::process::Stdio;
use std::time::Duration;

use crate::util::hosts::Hosts;
use crate::util::impair::Impairment;
use crate::util::*;

const OBSERVER_PORT: u16 = 7448;
const WORLD_PORT: u16 = 7447;
/// How long the partition test cuts a host off.
const CUT_MS: u64 = 3000;

/// How a host's robots reach the world.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Robots {
    /// A zenoh session each.
    Sessions,
    /// Over ipc, behind the host's bridge.
    Bridged,
}

/// The roles of one run spread over three hosts, each in the background; the observer's
/// trace and report go to `dir`.
struct Spread {
    observer: Background,
    world: Background,
    agents: [Background; 2],
}

/// Starts the run `run_id` of `scenario` with `args` over `hosts`: the observer on host 0, the
/// world and robots 0-7 on host 1, robots 8-15 on host 2, each waiting for the one it
/// connects to to listen.
fn spread(hosts: &Hosts, run_id: &str, scenario: &str, args: &[&str], dir: &Path, robots: Robots) -> Spread {
    let swarm = env!("CARGO_BIN_EXE_swarm");
    let log = |name: &str| std::fs::File::create(dir.join(name)).unwrap();
    let link = |listen: Option<String>, connect: Option<String>| {
        let mut link = vec![
            "--transport".to_string(),
            "zenoh".into(),
            "--run-id".into(),
            run_id.into(),
        ];
        if let Some(listen) = listen {
            link.extend(["--listen".into(), listen]);
        }
        if let Some(connect) = connect {
            link.extend(["--connect".into(), connect]);
        }
        link
    };
    let observer_at = format!("tcp/{}:{OBSERVER_PORT}", hosts.address(0));
    let world_at = format!("tcp/{}:{WORLD_PORT}", hosts.address(1));
    let observer = Background(
        hosts
            .command(0, swarm)
            .args(["observer", "--robots", "16"])
            .args(["--trace", dir.join("trace.csv").to_str().unwrap()])
            .args(["--report", dir.join("report.json").to_str().unwrap()])
            .args(link(Some(observer_at.clone()), None))
            .stdout(Stdio::null())
            .stderr(log("observer.log"))
            .spawn()
            .expect("the observer starts"),
    );
    hosts.await_listener(0, OBSERVER_PORT, Duration::from_secs(30));
    let world = Background(
        hosts
            .command(1, swarm)
            .args(["world", scenario])
            .args(args)
            .args(link(Some(world_at.clone()), Some(observer_at.clone())))
            .stdout(Stdio::null())
            .stderr(log("world.log"))
            .spawn()
            .expect("the world starts"),
    );
    hosts.await_listener(1, WORLD_PORT, Duration::from_secs(30));
    let direct = args.windows(2).any(|pair| pair == ["--medium", "direct"]);
    let agents = [(1, "0-7"), (2, "8-15")].map(|(host, ids)| {
        let mut command = hosts.command(host, swarm);
        command.args(["agents", "--ids", ids, "--robots", "16"]);
        if robots == Robots::Bridged {
            command.arg("--bridge");
        }
        if direct {
            command.arg("--direct");
        }
        Background(
            command
                .args(link(None, Some(world_at.clone())))
                .stdout(log(&format!("agents-{ids}.out")))
                .stderr(log(&format!("agents-{ids}.log")))
                .spawn()
                .expect("the agents start"),
        )
    });
    Spread {
        observer,
        world,
        agents,
    }
}

impl Spread {
    /// Once the run ticks, cuts host `k` off for `cut`, then joins it again; panics if the
    /// run was over before the link returned. In lockstep the ticks can only have waited for
    /// the robots cut off (or lost them, which the report and the trace show).
    fn cut_off(&mut self, hosts: &Hosts, k: usize, cut: Duration, dir: &Path) {
        await_trace(&dir.join("trace.csv"));
        hosts.set_link(k, false);
        std::thread::sleep(cut);
        let running = self.world.0.try_wait().unwrap().is_none();
        hosts.set_link(k, true);
        assert!(running, "the run was over before the cut ended");
    }

    /// Waits for every role to end; panics with their logs if one failed or took too long.
    fn finish(mut self, dir: &Path, patience: Duration) {
        let deadline = std::time::Instant::now() + patience;
        let logs = || {
            ["observer.log", "world.log", "agents-0-7.log", "agents-8-15.log"]
                .map(|name| {
                    format!(
                        "--- {name}:\n{}",
                        std::fs::read_to_string(dir.join(name)).unwrap_or_default()
                    )
                })
                .join("\n")
        };
        let [first, second] = &mut self.agents;
        for (role, process) in [
            ("world", &mut self.world),
            ("agents 0-7", first),
            ("agents 8-15", second),
            ("observer", &mut self.observer),
        ] {
            let status = loop {
                if let Some(status) = process.0.try_wait().unwrap() {
                    break status;
                }
                assert!(
                    std::time::Instant::now() < deadline,
                    "the {role} did not end in time\n{}",
                    logs()
                );
                std::thread::sleep(Duration::from_millis(100));
            };
            assert!(status.success(), "the {role} failed: {status}\n{}", logs());
        }
    }
}

/// The README's multi-machine commands, on three hosts: in lockstep the trace is the local
/// ipc run's to the bit.
#[test]
fn three_hosts_in_lockstep_give_the_local_ipc_trace() {
    let Some(hosts) = Hosts::new(3) else { return };
    let args = ["--algorithm", "orca-fl", "--max-steps", "60", "--seed", "4"];
    let local = run("hosts-local", "circle", &args);
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let dir = scratch("hosts-three");
    let roles = spread(&hosts, &run_id("hosts-three"), "circle", &args, &dir, Robots::Sessions);
    roles.finish(&dir, Duration::from_secs(120));
    if let Some(parted) = parting(&trace(&local.1), &trace(&dir)) {
        panic!("three hosts and the local run differ at {parted}");
    }
    assert_eq!(report(&dir)["lost"], 0);
}

/// As above with each host's robots behind its bridge, on both media: in lockstep the trace is
/// still the local ipc run's to the bit (in the direct medium the bridges carry each other's
/// robots' States).
#[test]
fn three_hosts_with_bridges_in_lockstep_give_the_local_ipc_trace() {
    let Some(hosts) = Hosts::new(3) else { return };
    for medium in ["relay", "direct"] {
        let args = [
            "--algorithm",
            "orca-fl",
            "--max-steps",
            "60",
            "--seed",
            "4",
            "--medium",
            medium,
        ];
        let local = run(&format!("bridged-local-{medium}"), "circle", &args);
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let name = format!("bridged-three-{medium}");
        let dir = scratch(&name);
        let roles = spread(&hosts, &run_id(&name), "circle", &args, &dir, Robots::Bridged);
        roles.finish(&dir, Duration::from_secs(120));
        if let Some(parted) = parting(&trace(&local.1), &trace(&dir)) {
            panic!("{medium}: three bridged hosts and the local run differ at {parted}");
        }
        assert_eq!(report(&dir)["lost"], 0);
        assert_bridge_traffic(&dir, medium == "direct");
    }
}

/// What each host's bridge reported (its last line of output, in its agents' log): its robots'
/// traffic both ways, nothing refused; in the direct medium, the other host's States too.
fn assert_bridge_traffic(dir: &Path, direct: bool) {
    for ids in ["0-7", "8-15"] {
        let log = std::fs::read_to_string(dir.join(format!("agents-{ids}.out"))).unwrap();
        let traffic: serde_json::Value = log
            .lines()
            .rev()
            .find_map(|line| serde_json::from_str(line).ok())
            .unwrap_or_else(|| panic!("bridge {ids} reported nothing: {log}"));
        assert_eq!(traffic["rejected"], 0, "{traffic}");
        assert_eq!(traffic["ending"], "stopped", "{traffic}");
        let kinds = |way: &str| -> Vec<String> { traffic[way].as_object().unwrap().keys().cloned().collect() };
        let mut to_robots = vec!["control", "sense", "setup"];
        to_robots.push(if direct { "state" } else { "frame" });
        to_robots.sort();
        assert_eq!(kinds("to_robots"), to_robots, "{traffic}");
        assert_eq!(kinds("from_robots"), ["command", "ready", "state"], "{traffic}");
        // A Sense for each of its 8 robots a tick, and no other robot's.
        let senses = traffic["to_robots"]["sense"]["messages"].as_u64().unwrap();
        let ticks = traffic["last_tick"].as_u64().unwrap();
        assert_eq!(senses, 8 * ticks, "{traffic}");
    }
}

/// A host cut off for 3 s in lockstep: the ticks wait for its robots (the world waits up to
/// `--tick-timeout-ms` for a robot within a tick, 30 s by default), nothing is lost, and the
/// trace is still the undisturbed local run's.
#[test]
fn a_host_cut_off_for_three_seconds_in_lockstep_changes_nothing() {
    let Some(hosts) = Hosts::new(3) else { return };
    a_cut_in_lockstep_changes_nothing(&hosts, "partition", Robots::Sessions);
}

/// As above with each host's robots behind its bridge: the bridge's zenoh session rides out
/// the cut as the robots' own sessions do.
#[test]
fn a_bridged_host_cut_off_for_three_seconds_in_lockstep_changes_nothing() {
    let Some(hosts) = Hosts::new(3) else { return };
    a_cut_in_lockstep_changes_nothing(&hosts, "bridged-partition", Robots::Bridged);
}

/// Host 2 cut off for [`CUT_MS`] once a lockstep run ticks, its robots reaching the world as
/// `robots` says: nothing lost, the same steps and trace as the local ipc run.
fn a_cut_in_lockstep_changes_nothing(hosts: &Hosts, name: &str, robots: Robots) {
    let args = ["--algorithm", "orca-fl", "--max-steps", "300", "--seed", "4"];
    let local = run(&format!("{name}-local"), "circle", &args);
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let name = format!("{name}-three");
    let dir = scratch(&name);
    let mut roles = spread(hosts, &run_id(&name), "circle", &args, &dir, robots);
    roles.cut_off(hosts, 2, Duration::from_millis(CUT_MS), &dir);
    roles.finish(&dir, Duration::from_secs(120));
    let report = report(&dir);
    assert_eq!(report["lost"], 0, "{report}");
    assert_eq!(report["steps"], crate::util::report(&local.1)["steps"], "{report}");
    if let Some(parted) = parting(&trace(&local.1), &trace(&dir)) {
        panic!("{robots:?}: the cut-off run and the local run differ at {parted}");
    }
}

/// The counts of a report's `command_latency`: by ticks late, and robot-ticks without one.
fn command_latency(report: &serde_json::Value) -> (Vec<u64>, u64) {
    let latency = &report["command_latency"];
    let ticks = latency["ticks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|count| count.as_u64().unwrap())
        .collect();
    (ticks, latency["none"].as_u64().unwrap())
}

/// Realtime over three hosts, host 2 cut off for 300 ms once the run ticks, beside the same
/// run uncut: both complete, and the report's count of how late the Commands came shows the
/// cut: robots 8-15 sent nothing for those ticks (an agent decides on the newest Sense it
/// has, so the Senses that came late on TCP's resend were passed over, not answered late).
/// (A slow and lossy link is the next test's.)
#[test]
fn a_link_cut_short_in_realtime_shows_in_the_commands_count() {
    let Some(hosts) = Hosts::new(3) else { return };
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let args = [
        "--algorithm",
        "orca-fl",
        "--clock",
        "realtime",
        "--speed",
        "2",
        "--max-steps",
        "120",
    ];
    let mut counts = Vec::new();
    for cut in [false, true] {
        let name = if cut { "late-cut" } else { "late-uncut" };
        let dir = scratch(name);
        let mut roles = spread(&hosts, &run_id(name), "circle", &args, &dir, Robots::Sessions);
        if cut {
            roles.cut_off(&hosts, 2, Duration::from_millis(300), &dir);
        }
        roles.finish(&dir, Duration::from_secs(120));
        let report = report(&dir);
        assert_eq!(report["steps"], 120, "{report}");
        let (ticks, none) = command_latency(&report);
        let counted = ticks.iter().sum::<u64>() + none;
        // Once a robot and tick while it is awaited: 16 a tick, less what lost robots missed.
        assert!((8 * 120..=16 * 120).contains(&counted), "{cut}: {report}");
        assert!(ticks[0] > 0, "no Command came in its tick: {report}");
        counts.push(none);
    }
    // 300 ms are 6 ticks of 50 ms, for each of the 8 robots cut off: at least 4 of them each.
    let (uncut, cut) = (counts[0], counts[1]);
    assert!(
        cut >= uncut + 8 * 4,
        "the cut does not show: {cut} robot-ticks without a Command, {uncut} uncut"
    );
}

/// Realtime over three hosts, host 2's link as `tc netem delay 20ms 5ms loss 5%` would make it
/// (both ways; in user space, `util::impair`, as this machine's kernel has no netem), its robots
/// with a session each and then behind its bridge, beside the same run on a sound link: each
/// completes, no robot is lost, and the report's count of how late the Commands came
/// (`command_latency`, by ticks of 50 ms) shows the link: a round trip of 40 ms ± 10 ms makes
/// some of the 8 robots' Commands a tick late, and a lost frame makes TCP resend after 200 ms
/// or more, so that later Senses are answered instead (robot-ticks without a Command).
#[test]
fn a_slow_lossy_link_in_realtime_completes_and_shows_in_the_command_latency() {
    let Some(hosts) = Hosts::new(3) else { return };
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let args = [
        "--algorithm",
        "orca-fl",
        "--clock",
        "realtime",
        "--speed",
        "2",
        "--max-steps",
        "120",
    ];
    let impairment = Impairment {
        delay: Duration::from_millis(20),
        jitter: Duration::from_millis(5),
        loss: 0.05,
        seed: 7,
    };
    let mut unanswered = Vec::new();
    for (name, robots, impaired) in [
        ("sound", Robots::Sessions, false),
        ("lossy", Robots::Sessions, true),
        ("lossy-bridged", Robots::Bridged, true),
    ] {
        let link = impaired.then(|| hosts.impair(2, impairment));
        let dir = scratch(name);
        let roles = spread(&hosts, &run_id(name), "circle", &args, &dir, robots);
        roles.finish(&dir, Duration::from_secs(120));
        let report = report(&dir);
        let (ticks, none) = command_latency(&report);
        eprintln!("{name}: command latency {ticks:?}, none {none}");
        assert_eq!(report["steps"], 120, "{name}: {report}");
        assert_eq!(report["lost"], 0, "{name}: {report}");
        if let Some(link) = link {
            let [from, to] = link.tally();
            eprintln!("{name}: frames from host 2 {from:?}, to it {to:?}");
            for way in [from, to] {
                let share = way.lost as f64 / (way.lost + way.passed) as f64;
                assert!((0.02..0.09).contains(&share), "{name}: {way:?} is not 5% lost");
            }
        }
        // Robots 0-7, on the world's host, answer in time whatever host 2's link does: in all
        // but one tick in 40 (realtime on two busy cores has made 11 of their 960 late).
        assert!(ticks[0] >= 8 * 120 - 24, "{name}: {report}");
        unanswered.push(ticks[1..].iter().sum::<u64>() + none);
    }
    // What came late or not at all, over 8 robots x 120 ticks on the slow link.
    let sound = unanswered[0];
    for (name, late) in ["lossy", "lossy-bridged"].iter().zip(&unanswered[1..]) {
        assert!(
            *late >= sound + 8 * 120 / 10,
            "{name}: the slow link does not show: {late} robot-ticks late or without a Command, {sound} on a sound link"
        );
    }
}

/// Realtime over three hosts, host 2 cut off for 3 s: its robots are lost (a second without
/// a Command) and stop, the others go on around them, and when the link returns the agents
/// take their robots back and every robot ends at its goal.
#[test]
fn robots_cut_off_in_realtime_are_lost_then_rejoin_and_arrive() {
    let Some(hosts) = Hosts::new(3) else { return };
    cut_off_in_realtime_lost_then_rejoined(&hosts, "rejoin-three", Robots::Sessions);
}

/// As above with each host's robots behind its bridge: the world loses robots 8-15 by their
/// silence (their bridge's session, and its tokens for them, live on through the cut), and
/// when the link returns they rejoin through the bridge and arrive.
#[test]
fn robots_behind_a_bridge_cut_off_in_realtime_are_lost_then_rejoin_and_arrive() {
    let Some(hosts) = Hosts::new(3) else { return };
    cut_off_in_realtime_lost_then_rejoined(&hosts, "bridged-rejoin-three", Robots::Bridged);
}

/// Host 2 cut off for [`CUT_MS`] once a realtime run ticks, its robots reaching the world as
/// `robots` says: they are lost, come back as many, and every robot arrives, none hit while
/// it was lost and stopped.
fn cut_off_in_realtime_lost_then_rejoined(hosts: &Hosts, name: &str, robots: Robots) {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let dir = scratch(name);
    let args = [
        "--algorithm",
        "orca-fl",
        "--clock",
        "realtime",
        "--speed",
        "2",
        "--max-steps",
        "600",
    ];
    let mut roles = spread(hosts, &run_id(name), "circle", &args, &dir, robots);
    roles.cut_off(hosts, 2, Duration::from_millis(CUT_MS), &dir);
    roles.finish(&dir, Duration::from_secs(120));
    let report = report(&dir);
    let lost = report["lost"].as_u64().unwrap();
    assert!(lost >= 8, "{robots:?}: robots 8-15 were not lost: {report}");
    assert_eq!(
        report["rejoined"].as_u64(),
        Some(lost),
        "{robots:?}: a lost robot did not come back: {report}"
    );
    assert_eq!(report["arrived"], 16, "{robots:?}: {report}");
    assert!(
        report["steps"].as_u64().unwrap() < 600,
        "{robots:?}: the run did not end with every robot arrived: {report}"
    );
    assert_eq!(report["collision_causes"]["lost"], 0, "{robots:?}: {report}");
}
