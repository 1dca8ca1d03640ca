//! A mutation fuzzer for every decoder of hostile input: wire messages, Sense batches, MATLAB
//! .fis files and scenario TOML. Each input is a seed of the corpus (`fuzz/corpus/TARGET/`,
//! valid inputs, so that mutations reach past the first check) changed by a few random edits,
//! or random bytes; the decoder must return, Ok or Err, never panic, and never take long.
//!
//! Coverage-guided fuzzing (cargo-fuzz, libFuzzer) needs a nightly toolchain this project does
//! not build with; the mutations here are blind, seeded and repeatable instead.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use glam::Vec2;
use proto::RunId;
use proto::batch::{Batch, BatchBuilder};
use proto::codec::{self, Acceptance};
use proto::message::{
    Algorithm, Broadcast, Clock, Command, CommandLatency, Control, ControlKind, Frame, Header, LostSet, MediumMode,
    Message, PROTOCOL_VERSION, Peer, Reading, Ready, Sense, SensedMover, Setup, State, TrueMover, TrueRobot, Truth,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use world::scenario::Scenario;

/// A decoder under test.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    /// `proto::codec::decode`, with and without a roster.
    Message,
    /// `proto::batch::Batch::open` and every record of it.
    Batch,
    /// `agent::fuzzy::fis_file::parse`.
    Fis,
    /// `world::scenario::Scenario::from_toml`.
    Scenario,
}

impl Target {
    /// Every target.
    pub const ALL: [Target; 4] = [Target::Message, Target::Batch, Target::Fis, Target::Scenario];

    /// Its name (and its corpus directory's).
    pub fn name(self) -> &'static str {
        match self {
            Target::Message => "message",
            Target::Batch => "batch",
            Target::Fis => "fis",
            Target::Scenario => "scenario",
        }
    }

    /// The target of a name.
    pub fn from_name(name: &str) -> Option<Target> {
        Target::ALL.into_iter().find(|target| target.name() == name)
    }
}

/// The run every message of the corpus belongs to.
const RUN: &str = "fuzz";

/// The scenario the corpus's messages describe (and whose roster the decoder checks against).
fn scenario() -> Scenario {
    Scenario::load("moving-disc").expect("the built-in scenario loads")
}

/// Valid inputs of `target`, made from the built-in scenarios and controllers.
pub fn seeds(target: Target) -> Vec<Vec<u8>> {
    match target {
        Target::Message => messages()
            .into_iter()
            .map(|(sender, message)| {
                let header = Header {
                    version: PROTOCOL_VERSION,
                    run: RunId::new(RUN).expect("a valid run id").token(),
                    tick: 7,
                    sender,
                    incarnation: 0x5eed,
                };
                codec::encode(header, &message).expect("the corpus encodes")
            })
            .collect(),
        Target::Batch => {
            let mut batch = BatchBuilder::new(10);
            for robot in [0u32, 3, 9] {
                batch.push(robot, format!("record of robot {robot}").as_bytes());
            }
            let mut empty = BatchBuilder::new(4);
            empty.push(2, b"");
            vec![batch.to_bytes(), empty.to_bytes(), BatchBuilder::new(0).to_bytes()]
        }
        Target::Fis => vec![
            agent::controllers::FLC1.as_bytes().to_vec(),
            agent::controllers::FLC2.as_bytes().to_vec(),
        ],
        Target::Scenario => world::scenario::BUILTIN
            .iter()
            .map(|(_, text)| text.as_bytes().to_vec())
            .collect(),
    }
}

/// One message of every kind, as its sender would send it.
fn messages() -> Vec<(Peer, Message)> {
    let scenario = scenario();
    let robots = scenario.robots.len();
    let state = State {
        robot: 3,
        position: Vec2::new(1.5, -2.0),
        velocity: Vec2::new(0.5, 0.25),
        radius: 2.0,
    };
    let mut lost = LostSet::new(robots);
    lost.insert(5);
    let true_robot = TrueRobot {
        position: Vec2::new(1.0, 2.0),
        velocity: Vec2::new(-1.0, 0.0),
        lost: false,
        commanded: Vec2::new(-1.0, 0.5),
        fallback: true,
        nearest: Some(proto::message::Share {
            neighbor: 2,
            share: 0.5,
        }),
        localization_error: Some(0.03),
    };
    vec![
        (
            Peer::World,
            Message::Setup(Box::new(Setup {
                scenario: scenario.clone(),
                algorithm: Algorithm::OrcaFlRobust,
                flc1: agent::controllers::FLC1.to_string(),
                flc2: agent::controllers::FLC2.to_string(),
                clock: Clock::Realtime { speed: 2.0 },
                medium: MediumMode::Relay,
                sensing: world::sensing::Mode::Lidar,
            })),
        ),
        (Peer::Robot(3), Message::State(state)),
        (
            Peer::Robot(3),
            Message::Command(Command {
                robot: 3,
                velocity: Vec2::new(2.0, -1.0),
                fallback: false,
                nearest: Some(proto::message::Share {
                    neighbor: 4,
                    share: 0.25,
                }),
            }),
        ),
        (
            Peer::World,
            Message::Sense(Sense {
                robot: 3,
                own: Reading::Pose {
                    position: Vec2::new(1.5, -2.0),
                    velocity: Vec2::new(0.5, 0.25),
                },
                movers: vec![SensedMover {
                    index: 0,
                    position: Vec2::new(0.0, 10.0),
                    velocity: Vec2::new(0.0, 8.0),
                }],
                lost,
                lost_in_range: vec![proto::message::LostRobot {
                    robot: 5,
                    position: Vec2::new(3.0, 3.0),
                }],
            }),
        ),
        (
            Peer::World,
            Message::Sense(Sense {
                robot: 3,
                own: Reading::Scan {
                    odometer: Vec2::new(1.25, -2.0),
                    ranges: (0..scenario.sensing.lidar.beams)
                        .map(|beam| {
                            if beam % 7 == 0 {
                                f32::INFINITY
                            } else {
                                2.0 + beam as f32 * 0.01
                            }
                        })
                        .collect(),
                },
                movers: Vec::new(),
                lost: LostSet::new(robots),
                lost_in_range: Vec::new(),
            }),
        ),
        (
            Peer::World,
            Message::Frame(Frame {
                broadcasts: (0..robots as u32)
                    .map(|robot| Broadcast {
                        sent: 6,
                        state: State { robot, ..state },
                    })
                    .collect(),
            }),
        ),
        (
            Peer::World,
            Message::Truth(Truth {
                robots: vec![true_robot; robots],
                movers: vec![TrueMover {
                    position: Vec2::new(0.0, 5.0),
                    velocity: Vec2::new(0.0, -8.0),
                }],
                rejected_messages: 2,
                rejoined: 1,
                refused_claimants: 1,
                clamped_commands: 1,
                ignored_commands: 3,
                command_latency: CommandLatency {
                    ticks: [40, 3, 1, 0, 0, 0, 0, 1],
                    none: 2,
                },
            }),
        ),
        (
            Peer::Launcher,
            Message::Control(Control {
                kind: ControlKind::Stop,
                reason: "every robot arrived".into(),
            }),
        ),
        (Peer::Robot(3), Message::Ready(Ready { robot: 3 })),
    ]
}

/// Why a corpus could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum CorpusError {
    /// A directory or file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// The directory has no corpus files.
    #[error("{}: no corpus files", .0.display())]
    Empty(PathBuf),
}

/// The seeds of `target`: those of `dir` (one file each), else the built-in ones.
pub fn corpus(target: Target, dir: Option<&Path>) -> Result<Vec<Vec<u8>>, CorpusError> {
    let Some(dir) = dir else {
        return Ok(seeds(target));
    };
    let dir = dir.join(target.name());
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(|source| CorpusError::Io {
            path: dir.clone(),
            source,
        })?
        .filter_map(Result::ok)
        .map(|entry| entry.path())
        .filter(|path| path.is_file())
        .collect();
    files.sort();
    let corpus: Vec<Vec<u8>> = files.iter().filter_map(|path| std::fs::read(path).ok()).collect();
    if corpus.is_empty() {
        return Err(CorpusError::Empty(dir));
    }
    Ok(corpus)
}

/// Writes the built-in seeds of every target under `dir`.
pub fn write_corpus(dir: &Path) -> Result<usize, CorpusError> {
    let mut written = 0;
    for target in Target::ALL {
        let target_dir = dir.join(target.name());
        std::fs::create_dir_all(&target_dir).map_err(|source| CorpusError::Io {
            path: target_dir.clone(),
            source,
        })?;
        for (index, seed) in seeds(target).iter().enumerate() {
            let path = target_dir.join(format!("seed-{index:02}"));
            std::fs::write(&path, seed).map_err(|source| CorpusError::Io {
                path: path.clone(),
                source,
            })?;
            written += 1;
        }
    }
    Ok(written)
}

/// One input: a corpus entry with a few edits, two spliced, or random bytes.
pub fn mutate(rng: &mut ChaCha8Rng, corpus: &[Vec<u8>]) -> Vec<u8> {
    if corpus.is_empty() || rng.random_ratio(1, 20) {
        let len = rng.random_range(0..256);
        return (0..len).map(|_| rng.random()).collect();
    }
    let mut bytes = corpus[rng.random_range(0..corpus.len())].clone();
    let edits = 1 + rng.random_range(0..4) * rng.random_range(0..4);
    for _ in 0..edits {
        let len = bytes.len();
        match rng.random_range(0..9) {
            // A bit flipped.
            0 | 1 if len > 0 => {
                let at = rng.random_range(0..len);
                bytes[at] ^= 1 << rng.random_range(0..8);
            }
            // A byte set to an edge value or anything.
            2 if len > 0 => {
                let at = rng.random_range(0..len);
                bytes[at] = [0, 1, 0x7f, 0x80, 0xff, rng.random()][rng.random_range(0..6)];
            }
            // Bytes inserted.
            3 => {
                let at = rng.random_range(0..=len);
                let count = rng.random_range(1..16);
                let insert: Vec<u8> = (0..count).map(|_| rng.random()).collect();
                bytes.splice(at..at, insert);
            }
            // Bytes removed.
            4 if len > 0 => {
                let at = rng.random_range(0..len);
                let end = (at + rng.random_range(1..32)).min(len);
                bytes.drain(at..end);
            }
            // Cut short.
            5 => bytes.truncate(rng.random_range(0..=len)),
            // A piece of itself copied elsewhere (repeated structure: lengths, sections).
            6 if len > 1 => {
                let from = rng.random_range(0..len);
                let end = (from + rng.random_range(1..64)).min(len);
                let piece = bytes[from..end].to_vec();
                let at = rng.random_range(0..=len);
                bytes.splice(at..at, piece);
            }
            // Spliced with another entry.
            7 => {
                let other = &corpus[rng.random_range(0..corpus.len())];
                let cut = rng.random_range(0..=len);
                let from = rng.random_range(0..=other.len());
                bytes.truncate(cut);
                bytes.extend_from_slice(&other[from..]);
            }
            // A 32- or 64-bit word set to an extreme (lengths, counts, ids).
            _ if len >= 8 => {
                let at = rng.random_range(0..=len - 8);
                let value: u64 = [u64::MAX, u64::from(u32::MAX), 1 << 31, 0, 65_536, 65_537][rng.random_range(0..6)];
                let width = if rng.random() { 4 } else { 8 };
                bytes[at..at + width].copy_from_slice(&value.to_le_bytes()[..width]);
            }
            _ => {}
        }
    }
    bytes
}

/// Runs `target`'s decoder on `input`: whether it accepted it.
pub fn decode(target: Target, input: &[u8], context: &Context) -> bool {
    match target {
        Target::Message => {
            let plain = codec::decode(input, &context.acceptance).is_ok();
            let rostered = codec::decode(input, &context.with_roster).is_ok();
            // A Frame read in place, as an agent reads it: near a point, and all of it.
            let viewed = codec::view_frame(input, &context.with_roster).is_ok_and(|view| {
                let tick = view.header.tick;
                let read = |at: glam::Vec2, reach: f32| {
                    view.frame.near(at, reach, |broadcast| {
                        codec::check_broadcast(&broadcast, tick, &context.with_roster)
                    })
                };
                read(glam::Vec2::new(1.0, -2.0), 40.0).is_ok() && read(glam::Vec2::ZERO, f32::INFINITY).is_ok()
            });
            plain || rostered || viewed
        }
        Target::Batch => match Batch::open(input) {
            Ok(batch) => {
                let robots = batch.robots() as u32;
                (0..robots.saturating_add(2)).all(|robot| batch.record(robot).is_ok())
            }
            Err(_) => false,
        },
        Target::Fis => agent::fuzzy::fis_file::parse(&String::from_utf8_lossy(input)).is_ok(),
        Target::Scenario => Scenario::from_toml(&String::from_utf8_lossy(input), "fuzz.toml").is_ok(),
    }
}

/// What the decoders check against.
pub struct Context {
    acceptance: Acceptance,
    with_roster: Acceptance,
}

impl Default for Context {
    fn default() -> Self {
        let run = RunId::new(RUN).expect("a valid run id");
        Context {
            acceptance: Acceptance::new(&run),
            with_roster: Acceptance::new(&run).with_roster(&scenario()),
        }
    }
}

/// What a fuzzing run found.
#[derive(Debug, Default)]
pub struct Outcome {
    /// Inputs tried.
    pub cases: u64,
    /// Of them, accepted by the decoder.
    pub accepted: u64,
    /// Inputs on which the decoder panicked.
    pub panics: Vec<Vec<u8>>,
    /// The longest one decode took, and the input.
    pub slowest: (Duration, Vec<u8>),
    /// Wall-clock time of the run.
    pub elapsed: Duration,
}

/// Tries `cases` inputs of `target` made from `corpus` with the seed `seed`; `progress` is
/// called every 100,000 cases.
pub fn fuzz(target: Target, corpus: &[Vec<u8>], cases: u64, seed: u64, mut progress: impl FnMut(u64)) -> Outcome {
    let context = Context::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut outcome = Outcome::default();
    let started = Instant::now();
    // The decoders' panics are what is looked for: counted, not printed.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    for case in 0..cases {
        let input = mutate(&mut rng, corpus);
        let began = Instant::now();
        match catch_unwind(AssertUnwindSafe(|| decode(target, &input, &context))) {
            Ok(accepted) => outcome.accepted += u64::from(accepted),
            Err(_) => outcome.panics.push(input.clone()),
        }
        let took = began.elapsed();
        if took > outcome.slowest.0 {
            outcome.slowest = (took, input);
        }
        outcome.cases += 1;
        if (case + 1) % 100_000 == 0 {
            progress(case + 1);
        }
    }
    std::panic::set_hook(hook);
    outcome.elapsed = started.elapsed();
    outcome
}
