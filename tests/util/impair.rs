//! A test host's link made slow and lossy, as `tc qdisc add dev eth0 root netem delay 20ms 5ms
//! loss 5%` would make it, in user space: the kernels the tests run on need not have netem (this
//! one has none, nor any tc action that drops). Between the host's port and the switch the
//! frames go through two TAP devices whose other ends this process holds: each frame, either
//! way, is lost with the given chance, or else sent on after the delay plus a jitter drawn
//! uniformly within ± the given jitter (netem's default), in the order it came (netem reorders
//! what its jitter would overtake; TCP, which zenoh runs on, recovers from both the same way).

use std::fs::File;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};

/// What a link does to each frame: delay (plus or minus the jitter) and the chance it is lost.
#[derive(Clone, Copy, Debug)]
pub struct Impairment {
    pub delay: Duration,
    pub jitter: Duration,
    /// The chance, in [0, 1], that a frame is lost.
    pub loss: f64,
    /// Seeds the draws, each direction its own stream.
    pub seed: u64,
}

/// Frames counted on one direction of an impaired link.
#[derive(Default)]
struct Counts {
    passed: AtomicU64,
    lost: AtomicU64,
}

/// Frames passed and lost, each way, since the link was impaired.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tally {
    pub passed: u64,
    pub lost: u64,
}

/// Opens TAP device `name` in network namespace `namespace` (made by `ip netns add`); the
/// device lives as long as the returned descriptor. A thread of its own joins the namespace,
/// so that the test process stays where it is.
pub fn open_tap(namespace: &str, name: &str) -> std::io::Result<OwnedFd> {
    if name.is_empty() || name.len() >= libc::IFNAMSIZ {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("a link name has 1 to 15 bytes: {name}"),
        ));
    }
    let namespace = format!("/run/netns/{namespace}");
    let name = name.to_string();
    std::thread::spawn(move || -> std::io::Result<OwnedFd> {
        let space = File::open(&namespace)?;
        // SAFETY: setns on a descriptor we own; it moves only this thread, which ends here.
        if unsafe { libc::setns(space.as_raw_fd(), libc::CLONE_NEWNET) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: open with a NUL-terminated path; the descriptor is owned at once.
        let raw = unsafe { libc::open(c"/dev/net/tun".as_ptr(), libc::O_RDWR | libc::O_CLOEXEC) };
        if raw < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: `raw` is a fresh descriptor no one else holds.
        let tap = unsafe { OwnedFd::from_raw_fd(raw) };
        // SAFETY: ifreq is plain data, all zeros a valid value.
        let mut request: libc::ifreq = unsafe { std::mem::zeroed() };
        for (slot, byte) in request.ifr_name.iter_mut().zip(name.bytes()) {
            *slot = byte as libc::c_char;
        }
        request.ifr_ifru.ifru_flags = (libc::IFF_TAP | libc::IFF_NO_PI) as libc::c_short;
        // SAFETY: TUNSETIFF reads and writes the ifreq it is given.
        if unsafe { libc::ioctl(tap.as_raw_fd(), libc::TUNSETIFF, &mut request) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(tap)
    })
    .join()
    .expect("the thread that opens a TAP device does not panic")
}

/// One direction of an impaired link: frames read from `from`, written to `to`.
struct Direction {
    reader: JoinHandle<()>,
    writer: JoinHandle<()>,
}

/// How long a forwarding thread waits before it looks at the stop flag again.
const PATIENCE_MS: i32 = 50;

/// What waiting up to [`PATIENCE_MS`] on a descriptor found.
#[derive(PartialEq)]
enum Ready {
    Readable,
    Nothing,
    /// The device is gone or failed: nothing more will come.
    Broken,
}

/// Waits up to [`PATIENCE_MS`] for `fd` to be readable.
fn readable(fd: RawFd) -> Ready {
    let mut poll = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one pollfd, ours.
    let ready = unsafe { libc::poll(&mut poll, 1, PATIENCE_MS) };
    if ready > 0 && poll.revents & (libc::POLLERR | libc::POLLHUP | libc::POLLNVAL) != 0 {
        Ready::Broken
    } else if ready > 0 && poll.revents & libc::POLLIN != 0 {
        Ready::Readable
    } else {
        Ready::Nothing
    }
}

impl Direction {
    fn start(
        from: Arc<OwnedFd>,
        to: Arc<OwnedFd>,
        impairment: Impairment,
        stream: u64,
        counts: Arc<Counts>,
        stop: Arc<AtomicBool>,
    ) -> Direction {
        let (queue, queued) = mpsc::channel::<(Instant, Vec<u8>)>();
        let reader_stop = stop.clone();
        let reader = std::thread::spawn(move || {
            let mut draws = rand_chacha::ChaCha8Rng::seed_from_u64(impairment.seed);
            draws.set_stream(stream);
            let mut frame = vec![0u8; 65536];
            let mut last_due = Instant::now();
            while !reader_stop.load(Ordering::Relaxed) {
                match readable(from.as_raw_fd()) {
                    Ready::Readable => {}
                    Ready::Nothing => continue,
                    Ready::Broken => return,
                }
                // SAFETY: reads into a buffer of the length given.
                let read = unsafe { libc::read(from.as_raw_fd(), frame.as_mut_ptr().cast(), frame.len()) };
                if read <= 0 {
                    continue;
                }
                let now = Instant::now();
                if draws.random::<f64>() < impairment.loss {
                    counts.lost.fetch_add(1, Ordering::Relaxed);
                    continue;
                }
                let jitter = impairment.jitter.as_secs_f64() * draws.random_range(-1.0..=1.0);
                let wait = (impairment.delay.as_secs_f64() + jitter).max(0.0);
                last_due = last_due.max(now + Duration::from_secs_f64(wait));
                counts.passed.fetch_add(1, Ordering::Relaxed);
                if queue.send((last_due, frame[..read as usize].to_vec())).is_err() {
                    return;
                }
            }
        });
        let writer = std::thread::spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                let Ok((due, frame)) = queued.recv_timeout(Duration::from_millis(PATIENCE_MS as u64)) else {
                    continue;
                };
                std::thread::sleep(due.saturating_duration_since(Instant::now()));
                // SAFETY: writes the frame's bytes; a TAP takes a whole frame a write or none.
                unsafe { libc::write(to.as_raw_fd(), frame.as_ptr().cast(), frame.len()) };
            }
        });
        Direction { reader, writer }
    }
}

/// A link impaired while this guard lives: the frames between the host's end (`host`) and the
/// switch's (`switch`), forwarded both ways by four threads of this process.
pub struct ImpairedLink {
    stop: Arc<AtomicBool>,
    directions: Vec<Direction>,
    counts: [Arc<Counts>; 2],
}

impl ImpairedLink {
    /// Forwards between TAP devices `host` and `switch` as `impairment` says.
    pub fn start(host: OwnedFd, switch: OwnedFd, impairment: Impairment) -> ImpairedLink {
        let stop = Arc::new(AtomicBool::new(false));
        let (host, switch) = (Arc::new(host), Arc::new(switch));
        let counts = [Arc::new(Counts::default()), Arc::new(Counts::default())];
        let directions = vec![
            Direction::start(
                host.clone(),
                switch.clone(),
                impairment,
                0,
                counts[0].clone(),
                stop.clone(),
            ),
            Direction::start(switch, host, impairment, 1, counts[1].clone(), stop.clone()),
        ];
        ImpairedLink {
            stop,
            directions,
            counts,
        }
    }

    /// Frames from the host (`[0]`) and to it (`[1]`) so far.
    pub fn tally(&self) -> [Tally; 2] {
        self.counts.clone().map(|counts| Tally {
            passed: counts.passed.load(Ordering::Relaxed),
            lost: counts.lost.load(Ordering::Relaxed),
        })
    }
}

impl Drop for ImpairedLink {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for direction in self.directions.drain(..) {
            let _ = direction.reader.join();
            let _ = direction.writer.join();
        }
        // The TAP devices go with the last of their descriptors, held by the threads.
    }
}
