//! What needs real processes: a thousand of them, one killed, restarted or doubled, a world
//! that dies, a stranger on the link, and nothing left behind.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::util::*;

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

/// The files in /dev/shm of run `run` (iceoryx2's, whose names hold the run's id).
fn shared_memory_of(run: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|entries| {
            entries
                .filter_map(Result::ok)
                .map(|entry| entry.file_name().to_string_lossy().into_owned())
                .filter(|name| !name.ends_with(".global_mgmt") && name.contains(run))
                .collect()
        })
        .unwrap_or_default()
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
    let leftovers = shared_memory_of(&run);
    assert!(leftovers.is_empty(), "shared memory left behind: {leftovers:?}");
}

/// Behind a bridge the world cannot see an agent's process end: the bridge watches its
/// domain's nodes and withdraws the robot's liveliness token, so that a killed agent's robot
/// is lost at once in lockstep too (else the world would wait out three tick timeouts, 90 s),
/// and the bridge leaves nothing of the run in shared memory.
#[test]
fn an_agent_killed_behind_a_bridge_is_lost_and_the_run_finishes() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let dir = scratch("killed-bridged");
    let trace = dir.join("trace.csv");
    let args = [
        "--algorithm",
        "orca",
        "--max-steps",
        "200",
        "--transport",
        "zenoh",
        "--bridge",
        "--trace",
        trace.to_str().unwrap(),
    ];
    let background = start("killed-bridged", "circle", &args, &dir);
    let run = run_id("killed-bridged");
    let agents = agents_up(&run, 16, Duration::ZERO);
    // Only once it ticks: an agent killed before it joined is waited for at the start.
    await_trace(&trace);
    let victim = agents
        .into_iter()
        .find(|(_, line)| line.contains("--id 3 "))
        .expect("agent 3")
        .0;
    let killed = Command::new("kill").args(["-9", &victim.to_string()]).status().unwrap();
    assert!(killed.success());
    let (status, errors) = finish(background, &dir, Duration::from_secs(60));
    assert!(status.success(), "{errors}");
    let report = report(&dir);
    assert_eq!(report["lost"], 1, "{report}");
    assert_eq!(report["steps"], 200, "{report}");
    let leftovers = shared_memory_of(&run);
    assert!(leftovers.is_empty(), "shared memory left behind: {leftovers:?}");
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
        let trace = dir.join("trace.csv");
        args.extend(["--trace", trace.to_str().unwrap()]);
        let background = start(&name, "circle", &args, &dir);
        let agents = agents_up(&run, 16, Duration::from_millis(1000));
        // Only once the run ticks has every agent joined: an agent killed before its Ready
        // reached the world leaves its robot to the next one without a claim to take back
        // (on a loaded machine robot 5's was, once).
        await_trace(&trace);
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
        // The second agent 7 is refused (its own log says so, above). The new agent 5 is too
        // if it says hello before the world has learned that its predecessor died (a loaded
        // machine: zenoh's liveliness, iceoryx2's node listing): it bears that and is taken
        // in once the world knows.
        let refused_claimants = report["refused_claimants"].as_u64().unwrap();
        assert!(refused_claimants == 1 || refused_claimants == 2, "{backend}: {report}");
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
            let nodes = proto::ipc::node_dir(&proto::ipc::run_config().unwrap());
            let named: Vec<_> = std::fs::read_dir(&nodes)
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
        ipc_domain: None,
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
    // robot back over unsecured zenoh (a Ready, then a Command each tick).
    let truth = attacker.subscribe(Subscription::Truth).unwrap();
    let command = attacker.advertise(Topic::Command(3)).unwrap();
    let ready_topic = attacker.advertise(Topic::Ready(3)).unwrap();
    let ready = Message::Ready(proto::message::Ready { robot: 3 });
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
            attacker.send(ready_topic, 0, &ready).unwrap();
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
