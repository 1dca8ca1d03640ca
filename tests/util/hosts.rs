//! Test hosts: Linux network namespaces, each with one link to a bridge that sits in a
//! namespace of its own, so that nothing a test does touches the machine's own network
//! (every address is inside the namespaces). Made by the test, which needs root; removed when
//! dropped, whether the test passed or panicked.

use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use super::impair::{ImpairedLink, Impairment, Tally, open_tap};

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

    /// Impairs host `k`'s link (delay, jitter and loss, both ways) while the guard lives: its
    /// switch port leaves the switch for a bridge of its own (`wire<k>`), from which the frames
    /// go through this process (`util::impair`) to the switch and back.
    pub fn impair(&self, k: usize, impairment: Impairment) -> Impaired<'_> {
        let (port, wire) = (format!("port{k}"), format!("wire{k}"));
        let (host_end, switch_end) = (format!("tap{k}h"), format!("tap{k}s"));
        let switch = &self.switch;
        ip(&["-n", switch, "link", "add", &wire, "type", "bridge"]);
        ip(&["-n", switch, "link", "set", &wire, "up"]);
        ip(&["-n", switch, "link", "set", &port, "master", &wire]);
        let open = |name: &str| {
            let tap = open_tap(switch, name).unwrap_or_else(|error| panic!("TAP device {name}: {error}"));
            ip(&["-n", switch, "link", "set", name, "up"]);
            tap
        };
        let (host_tap, switch_tap) = (open(&host_end), open(&switch_end));
        ip(&["-n", switch, "link", "set", &host_end, "master", &wire]);
        ip(&["-n", switch, "link", "set", &switch_end, "master", "bridge"]);
        Impaired {
            hosts: self,
            k,
            link: Some(ImpairedLink::start(host_tap, switch_tap, impairment)),
        }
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

/// Host `k`'s link impaired ([`Hosts::impair`]); dropped, the link is as it was.
pub struct Impaired<'a> {
    hosts: &'a Hosts,
    k: usize,
    link: Option<ImpairedLink>,
}

impl Impaired<'_> {
    /// Frames from the host (`[0]`) and to it (`[1]`) so far.
    pub fn tally(&self) -> [Tally; 2] {
        self.link.as_ref().expect("the link is impaired until dropped").tally()
    }
}

impl Drop for Impaired<'_> {
    fn drop(&mut self) {
        // Its threads end and close the TAP devices, which go with them.
        drop(self.link.take());
        let switch = &self.hosts.switch;
        let (port, wire) = (format!("port{}", self.k), format!("wire{}", self.k));
        for args in [
            ["-n", switch, "link", "set", &port, "master", "bridge"].as_slice(),
            &["-n", switch, "link", "del", &wire],
        ] {
            let _ = Command::new("ip").args(args).stderr(Stdio::null()).status();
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

/// Seconds a TCP connection from host `from` to port 9 of host `to` takes to be refused (a
/// round trip: nothing listens there), or `None` if no answer comes within 2 s.
fn refusal_time(hosts: &Hosts, from: usize, to: usize) -> Option<f64> {
    let probe = "import socket, sys, time\n\
                 start = time.monotonic()\n\
                 try:\n    socket.create_connection((sys.argv[1], 9), timeout=2)\n\
                 except ConnectionRefusedError:\n    print(time.monotonic() - start)\n\
                 except OSError:\n    pass\n";
    let output = hosts
        .command(from, "python3")
        .args(["-c", probe, &hosts.address(to)])
        .output()
        .unwrap();
    String::from_utf8_lossy(&output.stdout).trim().parse().ok()
}

/// An impaired link delays each frame both ways and loses what its chance says; dropped, the
/// link is as fast as before.
#[test]
fn an_impaired_link_delays_and_loses_frames_and_heals() {
    let Some(hosts) = Hosts::new(2) else { return };
    let before = refusal_time(&hosts, 0, 1).expect("host 1 answers");
    let delayed = Impairment {
        delay: Duration::from_millis(40),
        jitter: Duration::ZERO,
        loss: 0.0,
        seed: 1,
    };
    {
        let link = hosts.impair(1, delayed);
        let slow = refusal_time(&hosts, 0, 1).expect("host 1 answers, late");
        // The SYN and the refusal each wait 40 ms (ARP's exchange, if any, 80 ms more).
        assert!(slow >= 0.08, "a round trip took {slow} s through 2 x 40 ms");
        let [from, to] = link.tally();
        assert!(
            from.passed >= 1 && to.passed >= 1 && from.lost + to.lost == 0,
            "{from:?} {to:?}"
        );
    }
    {
        let link = hosts.impair(1, Impairment { loss: 1.0, ..delayed });
        assert_eq!(
            refusal_time(&hosts, 0, 1),
            None,
            "host 1 answers through a link that loses all"
        );
        let [_, to] = link.tally();
        assert!(to.lost >= 1 && to.passed == 0, "{to:?}");
    }
    let after = refusal_time(&hosts, 0, 1).expect("host 1 answers once the link is healed");
    assert!(
        after < 0.05,
        "healed, a round trip takes {after} s (before: {before} s)"
    );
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
