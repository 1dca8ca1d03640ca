//! Test hosts: Linux network namespaces, each with one link to a bridge that sits in a
//! namespace of its own, so that nothing a test does touches the machine's own network
//! (every address is inside the namespaces). Made by the test, which needs root; removed when
//! dropped, whether the test passed or panicked.

use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// Hosts made so far by this test process: part of every namespace's name.
static MADE: AtomicU32 = AtomicU32::new(0);

/// The start of every test namespace's name; the test process's id follows.
const PREFIX: &str = "osw";

/// Removes the test namespaces of test processes that are gone (killed before their guards
/// could run), and whatever still runs in them.
fn remove_orphans() {
    let Ok(listed) = Command::new("ip").args(["netns", "list"]).output() else {
        return;
    };
    for name in String::from_utf8_lossy(&listed.stdout)
        .lines()
        .filter_map(|line| line.split_whitespace().next())
    {
        let Some(pid) = name
            .strip_prefix(PREFIX)
            .and_then(|rest| rest.split('-').next())
            .and_then(|pid| pid.parse::<u32>().ok())
        else {
            continue;
        };
        if std::path::Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        if let Ok(pids) = Command::new("ip").args(["netns", "pids", name]).output() {
            for pid in String::from_utf8_lossy(&pids.stdout).split_whitespace() {
                let _ = Command::new("kill").args(["-9", pid]).status();
            }
        }
        let _ = Command::new("ip").args(["netns", "del", name]).status();
    }
}

/// Hosts `0..count` on one switch, host `k` at 10.77.0.(k+1)/24 on its `eth0`.
pub struct Hosts {
    switch: String,
    hosts: Vec<String>,
}

/// Runs `ip ARGS`, panicking with what it said if it fails.
fn ip(args: &[&str]) {
    let output = Command::new("ip").args(args).output().expect("`ip` runs");
    assert!(
        output.status.success(),
        "ip {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&output.stderr)
    );
}

impl Hosts {
    /// `count` hosts, or `None` (saying why) where network namespaces cannot be made: only
    /// root may (CI runs as root).
    pub fn new(count: usize) -> Option<Hosts> {
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            eprintln!("skipped: test hosts are network namespaces, and only root may make them");
            return None;
        }
        remove_orphans();
        let tag = format!(
            "{PREFIX}{}-{}",
            std::process::id(),
            MADE.fetch_add(1, Ordering::Relaxed)
        );
        let switch = format!("{tag}-sw");
        ip(&["netns", "add", &switch]);
        // Named as they are made, so that a failure halfway removes what was made.
        let mut hosts = Hosts {
            switch,
            hosts: Vec::new(),
        };
        ip(&["-n", &hosts.switch, "link", "add", "bridge", "type", "bridge"]);
        ip(&["-n", &hosts.switch, "link", "set", "bridge", "up"]);
        for k in 0..count {
            let host = format!("{tag}-h{k}");
            ip(&["netns", "add", &host]);
            hosts.hosts.push(host.clone());
            let port = format!("port{k}");
            // Made straight in the two namespaces: the machine's own never sees it.
            ip(&[
                "link",
                "add",
                "eth0",
                "netns",
                &host,
                "type",
                "veth",
                "peer",
                "name",
                &port,
                "netns",
                &hosts.switch,
            ]);
            ip(&["-n", &hosts.switch, "link", "set", &port, "master", "bridge"]);
            ip(&["-n", &hosts.switch, "link", "set", &port, "up"]);
            ip(&[
                "-n",
                &host,
                "addr",
                "add",
                &format!("{}/24", hosts.address(k)),
                "dev",
                "eth0",
            ]);
            ip(&["-n", &host, "link", "set", "eth0", "up"]);
            ip(&["-n", &host, "link", "set", "lo", "up"]);
        }
        Some(hosts)
    }

    /// Host `k`'s address.
    pub fn address(&self, k: usize) -> String {
        format!("10.77.0.{}", k + 1)
    }

    /// `program` to be run on host `k`; it gets SIGTERM if the test process dies (`ip netns
    /// exec` becomes the program), so that a killed test leaves nothing running.
    pub fn command(&self, k: usize, program: &str) -> Command {
        let mut command = Command::new("ip");
        command.args(["netns", "exec", &self.hosts[k], program]);
        // SAFETY: prctl is async-signal-safe, as the child of a fork requires.
        unsafe {
            command.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        command
    }

    /// Cuts host `k` off the switch (`up: false`), or joins it again.
    pub fn set_link(&self, k: usize, up: bool) {
        ip(&[
            "-n",
            &self.hosts[k],
            "link",
            "set",
            "eth0",
            if up { "up" } else { "down" },
        ]);
    }

    /// Waits until something on host `k` listens on TCP `port`.
    pub fn await_listener(&self, k: usize, port: u16, patience: Duration) {
        let deadline = Instant::now() + patience;
        loop {
            let output = self
                .command(k, "ss")
                .args(["-Hltn", &format!("sport = :{port}")])
                .stderr(Stdio::null())
                .output()
                .expect("`ss` runs");
            if !String::from_utf8_lossy(&output.stdout).trim().is_empty() {
                return;
            }
            assert!(Instant::now() < deadline, "nothing listens on port {port} of host {k}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        // A namespace's links and bridge go with it.
        for namespace in self.hosts.iter().chain([&self.switch]) {
            let _ = Command::new("ip")
                .args(["netns", "del", namespace])
                .stderr(Stdio::null())
                .status();
        }
    }
}

/// The hosts go with their guard, links and all, and the machine's network never saw them.
#[test]
fn test_hosts_reach_each_other_and_leave_nothing() {
    let Some(hosts) = Hosts::new(2) else { return };
    // A refused connection is an answer from the host (nothing listens on port 9): only
    // what is on every machine the tests run on.
    let ping = |from: usize, to: usize| {
        let probe = "import socket, sys\n\
                     try:\n    socket.create_connection((sys.argv[1], 9), timeout=2)\n\
                     except ConnectionRefusedError:\n    sys.exit(0)\n\
                     except OSError:\n    sys.exit(1)\n";
        hosts
            .command(from, "python3")
            .args(["-c", probe, &hosts.address(to)])
            .status()
            .unwrap()
            .success()
    };
    assert!(ping(0, 1), "host 0 cannot reach host 1");
    hosts.set_link(1, false);
    assert!(!ping(0, 1), "host 1 is cut off, yet answers");
    hosts.set_link(1, true);
    assert!(ping(0, 1), "host 1 joined again, yet does not answer");
    let names: Vec<String> = hosts.hosts.iter().chain([&hosts.switch]).cloned().collect();
    drop(hosts);
    let listed = Command::new("ip").args(["netns", "list"]).output().unwrap();
    let listed = String::from_utf8_lossy(&listed.stdout).into_owned();
    for name in names {
        assert!(
            !listed
                .lines()
                .any(|line| line.split_whitespace().next() == Some(name.as_str())),
            "{name} is left: {listed}"
        );
    }
    let links = Command::new("ip").args(["-o", "link"]).output().unwrap();
    assert!(
        !String::from_utf8_lossy(&links.stdout).contains("port0"),
        "a switch port is in the machine's namespace"
    );
}
