//! Encoding and checked decoding. A received payload is untrusted: decoding checks size,
//! version, run, that every number is finite where it must be, that lengths and robot ids fit
//! the run's roster, and that a robot speaks only for itself. Every failure is a
//! [`DecodeError`]; [`Rejections`] counts them and logs now and then.

use std::fmt;

use glam::Vec2;
use serde::Serialize;
use world::scenario::{MAX_BEAMS, MoverShape, Obstacle, Scenario};
use world::sensing::Mode;

use crate::frame::{FrameView, LayoutError};
use crate::message::{Broadcast, Envelope, Header, Message, MessageKind, PROTOCOL_VERSION, Peer, Reading};
use crate::route::route;

/// Payloads larger than this are rejected before decoding (bytes).
pub const DEFAULT_MAX_PAYLOAD: usize = 8 << 20;

/// At most this many robots in a run: the scenario's limit, one for the whole project.
pub const MAX_ROBOTS: usize = world::scenario::MAX_ROBOTS;

/// At most this many movers, obstacles, or vertices per polygon.
pub const MAX_SHAPES: usize = 1 << 16;

/// Longest text in a message (a .fis file, a reason) in bytes.
pub const MAX_TEXT: usize = 1 << 20;

/// A run's name: 1 to 64 of `A-Z a-z 0-9 _ -`, so that it is safe inside service names, key
/// expressions and file names.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct RunId(String);

/// Why a run id was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RunIdError {
    /// Empty or longer than 64 bytes.
    #[error("a run id has 1 to 64 characters, not {0}")]
    Length(usize),
    /// A character outside `A-Z a-z 0-9 _ -`.
    #[error("a run id has only letters, digits, `_` and `-`, not {0:?}")]
    Character(char),
}

impl RunId {
    /// Checks `name`.
    pub fn new(name: &str) -> Result<Self, RunIdError> {
        if name.is_empty() || name.len() > 64 {
            return Err(RunIdError::Length(name.len()));
        }
        if let Some(bad) = name
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
        {
            return Err(RunIdError::Character(bad));
        }
        Ok(Self(name.to_string()))
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The 64-bit token in every header (FNV-1a of the name).
    pub fn token(&self) -> u64 {
        self.0.bytes().fold(0xcbf2_9ce4_8422_2325, |hash, byte| {
            (hash ^ u64::from(byte)).wrapping_mul(0x0000_0100_0000_01b3)
        })
    }
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// Why an envelope could not be encoded.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    /// postcard refused (cannot happen for these types; kept rather than a panic).
    #[error("cannot encode: {0}")]
    Postcard(#[from] postcard::Error),
    /// The encoding is larger than receivers accept.
    #[error("the encoding is {len} bytes, more than the {max} receivers accept")]
    Oversized {
        /// Encoded length.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// A Control's reason is longer than receivers accept (`Control::new` cuts it).
    #[error("a Control reason of {len} bytes, more than the {max} receivers accept")]
    ReasonTooLong {
        /// Its length.
        len: usize,
        /// [`crate::message::MAX_REASON`].
        max: usize,
    },
}

/// Encodes a message with its header.
pub fn encode(header: Header, message: &Message) -> Result<Vec<u8>, EncodeError> {
    let mut bytes = Vec::new();
    encode_into(header, message, &mut bytes)?;
    Ok(bytes)
}

/// Encodes a message with its header into `bytes`, replacing what was there (after an error
/// `bytes` holds nothing of use): a sender that keeps one buffer allocates nothing per
/// message.
pub fn encode_into(header: Header, message: &Message, bytes: &mut Vec<u8>) -> Result<(), EncodeError> {
    #[derive(Serialize)]
    struct EnvelopeRef<'a> {
        header: Header,
        message: &'a Message,
    }
    if let Message::Control(control) = message
        && control.reason.len() > crate::message::MAX_REASON
    {
        // Every receiver would reject it: a Stop that cannot go out must say so here.
        return Err(EncodeError::ReasonTooLong {
            len: control.reason.len(),
            max: crate::message::MAX_REASON,
        });
    }
    let mut buffer = std::mem::take(bytes);
    buffer.clear();
    *bytes = postcard::to_extend(&EnvelopeRef { header, message }, buffer)?;
    if bytes.len() > DEFAULT_MAX_PAYLOAD {
        return Err(EncodeError::Oversized {
            len: bytes.len(),
            max: DEFAULT_MAX_PAYLOAD,
        });
    }
    Ok(())
}

/// What a receiver accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Acceptance {
    /// The run's token.
    pub run: u64,
    /// Robots in the run, once Setup has told; until then any count up to [`MAX_ROBOTS`].
    pub robots: Option<u32>,
    /// Movers in the run, once known.
    pub movers: Option<u32>,
    /// Beams of the run's LIDAR (a scan has one range each), once known.
    pub beams: Option<u32>,
    /// Largest payload accepted (bytes).
    pub max_payload: usize,
}

impl Acceptance {
    /// Accepts messages of `run` from a roster not yet known.
    pub fn new(run: &crate::RunId) -> Self {
        Self {
            run: run.token(),
            robots: None,
            movers: None,
            beams: None,
            max_payload: DEFAULT_MAX_PAYLOAD,
        }
    }

    /// Narrowed to the roster of `scenario` (its robots and movers) and its LIDAR's beams.
    pub fn with_roster(self, scenario: &Scenario) -> Self {
        Self {
            robots: Some(scenario.robots.len() as u32),
            movers: Some(scenario.movers.len() as u32),
            beams: Some(scenario.sensing.lidar.beams),
            ..self
        }
    }
}

/// Why a payload was rejected.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// Larger than [`Acceptance::max_payload`].
    #[error("payload of {len} bytes exceeds the {max}-byte limit")]
    Oversized {
        /// Its length.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// Not a valid encoding (garbage, truncated, trailing bytes).
    #[error("malformed payload: {0}")]
    Malformed(String),
    /// Another protocol version.
    #[error("protocol version {found}, expected {PROTOCOL_VERSION}")]
    WrongVersion {
        /// The sender's version.
        found: u16,
    },
    /// Belongs to another run.
    #[error("message of another run (token {found:#x})")]
    WrongRun {
        /// The token found.
        found: u64,
    },
    /// A number that must be finite is not (or a radius, dt... out of its range).
    #[error("{field} is {value}: out of range")]
    OutOfRange {
        /// Which field.
        field: &'static str,
        /// What it was.
        value: f64,
    },
    /// A list longer than the run allows.
    #[error("{what}: {count} entries, at most {max}")]
    TooMany {
        /// Which list.
        what: &'static str,
        /// Its length.
        count: usize,
        /// The limit.
        max: usize,
    },
    /// A robot or mover id outside the roster.
    #[error("{what} id {id} outside the roster of {roster}")]
    UnknownId {
        /// Robot or mover.
        what: &'static str,
        /// The id.
        id: u32,
        /// Roster size.
        roster: u32,
    },
    /// A list that must be ascending is not.
    #[error("{0} not in ascending order")]
    Unordered(&'static str),
    /// The sender is not allowed to send this message, or not for this robot.
    #[error("{kind:?} from {sender} is not allowed")]
    WrongSender {
        /// The message kind.
        kind: MessageKind,
        /// The claimed sender.
        sender: Peer,
    },
    /// It names another sender than the one its transport vouches for (zenoh: the key it
    /// came on, which the run's access control grants to that sender alone).
    #[error("{kind:?} claiming to be from {claimed} came as {vouched}'s")]
    Impostor {
        /// The message kind.
        kind: MessageKind,
        /// The sender it names.
        claimed: Peer,
        /// The sender the transport vouches for.
        vouched: Peer,
    },
    /// A Sense places a robot in range as lost that its lost set does not hold.
    #[error("robot {0} sensed as lost but not in the lost set")]
    NotLost(u32),
    /// A Sense's scan has not one range per beam of the run's LIDAR.
    #[error("a scan of {ranges} ranges from a LIDAR of {beams} beams")]
    ScanLength {
        /// The ranges it has.
        ranges: usize,
        /// The beams the run's LIDAR has.
        beams: u32,
    },
    /// Another kind of message than the channel carries.
    #[error("expected {expected:?}, got {found:?}")]
    WrongKind {
        /// What the channel carries.
        expected: MessageKind,
        /// What came.
        found: MessageKind,
    },
}

impl DecodeError {
    /// A short stable name, for counters.
    pub fn label(&self) -> &'static str {
        match self {
            DecodeError::Oversized { .. } => "oversized",
            DecodeError::Malformed(_) => "malformed",
            DecodeError::WrongVersion { .. } => "wrong-version",
            DecodeError::WrongRun { .. } => "wrong-run",
            DecodeError::OutOfRange { .. } => "out-of-range",
            DecodeError::TooMany { .. } => "too-many",
            DecodeError::UnknownId { .. } => "unknown-id",
            DecodeError::Unordered(_) => "unordered",
            DecodeError::WrongSender { .. } => "wrong-sender",
            DecodeError::Impostor { .. } => "impostor",
            DecodeError::WrongKind { .. } => "wrong-kind",
            DecodeError::NotLost(_) => "not-lost",
            DecodeError::ScanLength { .. } => "scan-length",
        }
    }
}

/// The payload's size, and its header's version and run; returns the header and what follows.
fn checked_header<'a>(payload: &'a [u8], accept: &Acceptance) -> Result<(Header, &'a [u8]), DecodeError> {
    if payload.len() > accept.max_payload {
        return Err(DecodeError::Oversized {
            len: payload.len(),
            max: accept.max_payload,
        });
    }
    // The header first: a message of another version may not even parse as ours.
    let (header, rest) =
        postcard::take_from_bytes::<Header>(payload).map_err(|error| DecodeError::Malformed(error.to_string()))?;
    if header.version != PROTOCOL_VERSION {
        return Err(DecodeError::WrongVersion { found: header.version });
    }
    if header.run != accept.run {
        return Err(DecodeError::WrongRun { found: header.run });
    }
    Ok((header, rest))
}

/// A payload's header, checked as every decode checks it first (its size, version and run),
/// without reading the message: for a bridge, which forwards what it need not read (its
/// receivers decode and check the whole).
pub fn read_header(payload: &[u8], accept: &Acceptance) -> Result<Header, DecodeError> {
    checked_header(payload, accept).map(|(header, _)| header)
}

/// Decodes and checks a payload.
pub fn decode(payload: &[u8], accept: &Acceptance) -> Result<Envelope, DecodeError> {
    checked_header(payload, accept)?;
    let (envelope, rest) =
        postcard::take_from_bytes::<Envelope>(payload).map_err(|error| DecodeError::Malformed(error.to_string()))?;
    if !rest.is_empty() {
        return Err(DecodeError::Malformed(format!(
            "{} bytes after the message",
            rest.len()
        )));
    }
    check(&envelope, accept)?;
    Ok(envelope)
}

/// Decodes a payload that must be of `kind`.
pub fn decode_kind(payload: &[u8], accept: &Acceptance, kind: MessageKind) -> Result<Envelope, DecodeError> {
    let envelope = decode(payload, accept)?;
    let found = envelope.message.kind();
    if found != kind {
        return Err(DecodeError::WrongKind { expected: kind, found });
    }
    Ok(envelope)
}

fn finite(field: &'static str, value: f32) -> Result<(), DecodeError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(DecodeError::OutOfRange {
            field,
            value: f64::from(value),
        })
    }
}

fn finite_vec(field: &'static str, value: Vec2) -> Result<(), DecodeError> {
    finite(field, value.x)?;
    finite(field, value.y)
}

/// Finite and above zero.
fn positive(field: &'static str, value: f32) -> Result<(), DecodeError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(DecodeError::OutOfRange {
            field,
            value: f64::from(value),
        })
    }
}

/// Not NaN and not negative (infinity allowed).
fn not_negative(field: &'static str, value: f32) -> Result<(), DecodeError> {
    if value >= 0.0 {
        Ok(())
    } else {
        Err(DecodeError::OutOfRange {
            field,
            value: f64::from(value),
        })
    }
}

fn probability(field: &'static str, value: f32) -> Result<(), DecodeError> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(DecodeError::OutOfRange {
            field,
            value: f64::from(value),
        })
    }
}

fn at_most(what: &'static str, count: usize, max: usize) -> Result<(), DecodeError> {
    if count <= max {
        Ok(())
    } else {
        Err(DecodeError::TooMany { what, count, max })
    }
}

fn known(what: &'static str, id: u32, roster: Option<u32>) -> Result<(), DecodeError> {
    match roster {
        Some(roster) if id >= roster => Err(DecodeError::UnknownId { what, id, roster }),
        None if id as usize >= MAX_ROBOTS => Err(DecodeError::UnknownId {
            what,
            id,
            roster: MAX_ROBOTS as u32,
        }),
        _ => Ok(()),
    }
}

fn ascending(what: &'static str, ids: impl IntoIterator<Item = u32>) -> Result<(), DecodeError> {
    let mut previous = None;
    for id in ids {
        if previous.is_some_and(|previous| previous >= id) {
            return Err(DecodeError::Unordered(what));
        }
        previous = Some(id);
    }
    Ok(())
}

/// Whether `sender` is a peer of the run that may send `kind` (about `own_robot`).
fn check_sender(
    sender: Peer,
    kind: MessageKind,
    own_robot: Option<u32>,
    accept: &Acceptance,
) -> Result<(), DecodeError> {
    if let Peer::Robot(id) = sender {
        known("sender", id, accept.robots)?;
    }
    if !route(kind).senders.allow(sender, own_robot) {
        return Err(DecodeError::WrongSender { kind, sender });
    }
    Ok(())
}

/// A broadcast of a Frame of `tick`: its state, and sent no later than the Frame.
pub fn check_broadcast(broadcast: &Broadcast, tick: u64, accept: &Acceptance) -> Result<(), DecodeError> {
    check_state(&broadcast.state, accept)?;
    if broadcast.sent > tick {
        return Err(DecodeError::OutOfRange {
            field: "broadcast tick",
            value: broadcast.sent as f64,
        });
    }
    Ok(())
}

impl From<LayoutError> for DecodeError {
    fn from(error: LayoutError) -> Self {
        DecodeError::Malformed(error.to_string())
    }
}

/// A Frame read in place ([`view_frame`]).
#[derive(Debug)]
pub struct FrameEnvelope<'a> {
    /// Its header.
    pub header: Header,
    /// Its broadcasts, to be read near a point ([`FrameView::near`]).
    pub frame: FrameView<'a>,
}

/// Postcard's index of [`Message::Frame`] (a test pins it).
const FRAME_VARIANT: u32 = 3;

/// Reads a Frame in place: the size, header and sender are checked as [`decode_kind`] checks
/// them, and the layout's index; each broadcast read from the view must then pass
/// [`check_broadcast`]. Looser than `decode` by design: records of cells the reader does not
/// read are not looked at (a bad state there, a record in the wrong cell, a robot twice
/// across cells). A payload of another kind gets the error `decode_kind` gives it.
pub fn view_frame<'a>(payload: &'a [u8], accept: &Acceptance) -> Result<FrameEnvelope<'a>, DecodeError> {
    let (header, rest) = checked_header(payload, accept)?;
    let (variant, rest) =
        postcard::take_from_bytes::<u32>(rest).map_err(|error| DecodeError::Malformed(error.to_string()))?;
    if variant != FRAME_VARIANT {
        return Err(decode_kind(payload, accept, MessageKind::Frame)
            .err()
            .unwrap_or(DecodeError::WrongKind {
                expected: MessageKind::Frame,
                found: MessageKind::Frame,
            }));
    }
    check_sender(header.sender, MessageKind::Frame, None, accept)?;
    let (frame, rest) = FrameView::parse(rest)?;
    if !rest.is_empty() {
        return Err(DecodeError::Malformed(format!(
            "{} bytes after the message",
            rest.len()
        )));
    }
    let roster = accept.robots.map_or(MAX_ROBOTS, |robots| robots as usize);
    at_most("broadcasts", frame.len(), roster)?;
    Ok(FrameEnvelope { header, frame })
}

/// The bytes of a tick's Sense batch when every robot of `scenario` senses as `sensing` says
/// (a scan with [`Mode::Lidar`], else a pose), none is lost and no mover is in range, in the
/// shortest header: the least a run asks of the largest message. Each mover and lost robot
/// in range adds to the Senses of the robots near it, which cannot be foreseen; every Sense
/// holds a bitmap of the roster.
pub fn sense_batch_len(scenario: &Scenario, sensing: Mode) -> usize {
    let robots = scenario.robots.len();
    // The shortest header (its integers are varints) and robot 0's id, a byte; the ids of
    // the others are counted below.
    let header = Header {
        version: PROTOCOL_VERSION,
        run: 0,
        tick: 0,
        sender: Peer::World,
        incarnation: 0,
    };
    let own = match sensing {
        Mode::Lidar => Reading::Scan {
            odometer: Vec2::ZERO,
            ranges: vec![0.0; scenario.sensing.lidar.beams as usize],
        },
        Mode::Noisy | Mode::Ideal => Reading::Pose {
            position: Vec2::ZERO,
            velocity: Vec2::ZERO,
        },
    };
    let sense = crate::message::Sense {
        robot: 0,
        own,
        movers: Vec::new(),
        lost: crate::message::LostSet::new(robots),
        lost_in_range: Vec::new(),
    };
    let record = encode(header, &Message::Sense(sense)).map_or(usize::MAX, |bytes| bytes.len());
    // An id of 128 and more takes a second byte, of 16384 and more a third.
    let wider_ids = robots.saturating_sub(128) + robots.saturating_sub(16384);
    crate::batch::batch_len(robots, record).saturating_add(wider_ids)
}

/// A scan's ranges: as many as the run's LIDAR has beams (at most [`MAX_BEAMS`] before the
/// Setup told), each a distance or infinity (no return); never NaN or negative.
fn check_scan(ranges: &[f32], accept: &Acceptance) -> Result<(), DecodeError> {
    match accept.beams {
        Some(beams) if ranges.len() != beams as usize => {
            return Err(DecodeError::ScanLength {
                ranges: ranges.len(),
                beams,
            });
        }
        _ => at_most("scan ranges", ranges.len(), MAX_BEAMS as usize)?,
    }
    for &range in ranges {
        if range.is_nan() || range < 0.0 {
            return Err(DecodeError::OutOfRange {
                field: "scan range",
                value: f64::from(range),
            });
        }
    }
    Ok(())
}

fn check(envelope: &Envelope, accept: &Acceptance) -> Result<(), DecodeError> {
    let kind = envelope.message.kind();
    check_sender(envelope.header.sender, kind, envelope.message.own_robot(), accept)?;
    let roster = accept.robots.map_or(MAX_ROBOTS, |robots| robots as usize);
    match &envelope.message {
        Message::Setup(setup) => {
            check_scenario(&setup.scenario)?;
            at_most("flc1 text", setup.flc1.len(), MAX_TEXT)?;
            at_most("flc2 text", setup.flc2.len(), MAX_TEXT)?;
            if let crate::message::Clock::Realtime { speed } = setup.clock {
                positive("clock speed", speed)?;
            }
        }
        Message::Sense(sense) => {
            known("robot", sense.robot, accept.robots)?;
            match &sense.own {
                Reading::Pose { position, velocity } => {
                    finite_vec("sensed position", *position)?;
                    finite_vec("sensed velocity", *velocity)?;
                }
                Reading::Scan { odometer, ranges } => {
                    finite_vec("odometer", *odometer)?;
                    check_scan(ranges, accept)?;
                }
            }
            at_most(
                "sensed movers",
                sense.movers.len(),
                accept.movers.map_or(MAX_SHAPES, |m| m as usize),
            )?;
            for mover in &sense.movers {
                known("mover", mover.index, Some(accept.movers.unwrap_or(MAX_SHAPES as u32)))?;
                finite_vec("mover position", mover.position)?;
                finite_vec("mover velocity", mover.velocity)?;
            }
            ascending("sensed movers", sense.movers.iter().map(|mover| mover.index))?;
            at_most("lost robot bitmap bytes", sense.lost.byte_len(), roster.div_ceil(8))?;
            for robot in sense.lost.iter() {
                known("lost robot", robot, accept.robots)?;
            }
            at_most("lost robots in range", sense.lost_in_range.len(), roster)?;
            for lost in &sense.lost_in_range {
                known("lost robot in range", lost.robot, accept.robots)?;
                if !sense.lost.contains(lost.robot) {
                    return Err(DecodeError::NotLost(lost.robot));
                }
                finite_vec("lost robot position", lost.position)?;
            }
            ascending(
                "lost robots in range",
                sense.lost_in_range.iter().map(|lost| lost.robot),
            )?;
        }
        Message::State(state) => {
            check_state(state, accept)?;
        }
        Message::Frame(frame) => {
            at_most("broadcasts", frame.broadcasts.len(), roster)?;
            for broadcast in &frame.broadcasts {
                check_broadcast(broadcast, envelope.header.tick, accept)?;
            }
            ascending("broadcasts", frame.broadcasts.iter().map(|b| b.state.robot))?;
        }
        Message::Command(command) => {
            known("robot", command.robot, accept.robots)?;
            finite_vec("commanded velocity", command.velocity)?;
            check_share(command.nearest, accept)?;
        }
        Message::Truth(truth) => {
            at_most("robots", truth.robots.len(), roster)?;
            if let Some(robots) = accept.robots
                && truth.robots.len() != robots as usize
            {
                return Err(DecodeError::TooMany {
                    what: "true robots (must be the roster)",
                    count: truth.robots.len(),
                    max: robots as usize,
                });
            }
            at_most(
                "movers",
                truth.movers.len(),
                accept.movers.map_or(MAX_SHAPES, |m| m as usize),
            )?;
            for robot in &truth.robots {
                finite_vec("true position", robot.position)?;
                finite_vec("true velocity", robot.velocity)?;
                finite_vec("commanded velocity", robot.commanded)?;
                check_share(robot.nearest, accept)?;
                if let Some(error) = robot.localization_error {
                    finite("localization error", error)?;
                    not_negative("localization error", error)?;
                }
            }
            for mover in &truth.movers {
                finite_vec("mover position", mover.position)?;
                finite_vec("mover velocity", mover.velocity)?;
            }
        }
        Message::Control(control) => at_most("reason", control.reason.len(), crate::message::MAX_REASON)?,
        Message::Ready(ready) => known("robot", ready.robot, accept.robots)?,
    }
    Ok(())
}

fn check_share(share: Option<crate::message::Share>, accept: &Acceptance) -> Result<(), DecodeError> {
    let Some(share) = share else {
        return Ok(());
    };
    known("neighbour of a share", share.neighbor, accept.robots)?;
    probability("share", share.share)
}

fn check_state(state: &crate::message::State, accept: &Acceptance) -> Result<(), DecodeError> {
    known("robot", state.robot, accept.robots)?;
    finite_vec("position", state.position)?;
    finite_vec("velocity", state.velocity)?;
    positive("radius", state.radius)
}

/// The checks the scenario reader makes on numbers, repeated for a scenario that arrived
/// over the wire (and so never went through the reader).
fn check_scenario(scenario: &Scenario) -> Result<(), DecodeError> {
    positive("dt", scenario.dt)?;
    at_most("robots", scenario.robots.len(), MAX_ROBOTS)?;
    at_most("obstacles", scenario.obstacles.len(), MAX_SHAPES)?;
    at_most("movers", scenario.movers.len(), MAX_SHAPES)?;
    at_most("name", scenario.name.len() + scenario.description.len(), MAX_TEXT)?;
    for robot in &scenario.robots {
        finite_vec("start", robot.start)?;
        finite_vec("goal", robot.goal)?;
        let params = &robot.params;
        positive("radius", params.radius)?;
        positive("max_speed", params.max_speed)?;
        finite("pref_speed", params.pref_speed)?;
        not_negative("pref_speed", params.pref_speed)?;
        if !(params.max_accel > 0.0) {
            return Err(DecodeError::OutOfRange {
                field: "max_accel",
                value: f64::from(params.max_accel),
            });
        }
        finite("neighbor_dist", params.neighbor_dist)?;
        not_negative("neighbor_dist", params.neighbor_dist)?;
        at_most("max_neighbors", params.max_neighbors, MAX_ROBOTS)?;
        positive("time_horizon", params.time_horizon)?;
        positive("time_horizon_obst", params.time_horizon_obst)?;
        // Infinite tolerances are allowed (RVO2's examples count any speed as arrived).
        not_negative("goal_tolerance", params.goal_tolerance)?;
        not_negative("arrival_speed", params.arrival_speed)?;
    }
    for obstacle in &scenario.obstacles {
        match obstacle {
            Obstacle::Polygon(vertices) => {
                at_most("obstacle vertices", vertices.len(), MAX_SHAPES)?;
                for &vertex in vertices {
                    finite_vec("obstacle vertex", vertex)?;
                }
            }
            Obstacle::Disc { center, radius, sides } => {
                finite_vec("obstacle centre", *center)?;
                positive("obstacle radius", *radius)?;
                at_most("obstacle sides", *sides as usize, MAX_SHAPES)?;
            }
        }
    }
    for mover in &scenario.movers {
        match &mover.shape {
            MoverShape::Disc(radius) => positive("mover radius", *radius)?,
            MoverShape::Polygon(vertices) => {
                at_most("mover vertices", vertices.len(), MAX_SHAPES)?;
                for &vertex in vertices {
                    finite_vec("mover vertex", vertex)?;
                }
            }
        }
        at_most("waypoints", mover.waypoints.len(), MAX_SHAPES)?;
        for &waypoint in &mover.waypoints {
            finite_vec("waypoint", waypoint)?;
        }
        finite("mover speed", mover.speed)?;
        not_negative("mover speed", mover.speed)?;
    }
    let sensing = &scenario.sensing;
    finite("position_sigma", sensing.position_sigma)?;
    not_negative("position_sigma", sensing.position_sigma)?;
    finite("velocity_sigma", sensing.velocity_sigma)?;
    not_negative("velocity_sigma", sensing.velocity_sigma)?;
    not_negative("sensing range", sensing.range)?;
    probability("dropout", sensing.dropout)?;
    let lidar = &sensing.lidar;
    if !(1..=MAX_BEAMS).contains(&lidar.beams) {
        return Err(DecodeError::OutOfRange {
            field: "lidar beams",
            value: f64::from(lidar.beams),
        });
    }
    positive("lidar range", lidar.range)?;
    finite("lidar range_sigma", lidar.range_sigma)?;
    not_negative("lidar range_sigma", lidar.range_sigma)?;
    probability("lidar dropout", lidar.dropout)?;
    let odometry = &sensing.odometry;
    for (field, value) in [
        ("odometry scale_sigma", odometry.scale_sigma),
        ("odometry step_sigma", odometry.step_sigma),
        ("odometry bias_walk", odometry.bias_walk),
    ] {
        finite(field, value)?;
        not_negative(field, value)?;
    }
    not_negative("medium range", scenario.medium.range)?;
    probability("loss", scenario.medium.loss)?;
    at_most(
        "delay_ticks",
        scenario.medium.delay_ticks as usize,
        world::scenario::MAX_DELAY_TICKS as usize,
    )?;
    let fuzzy = &scenario.fuzzy;
    for (field, value) in [
        ("distance_at_range", fuzzy.distance_at_range),
        ("speed_at_limit", fuzzy.speed_at_limit),
        ("accel_at_limit", fuzzy.accel_at_limit),
        ("density_per_neighbor", fuzzy.density_per_neighbor),
    ] {
        finite(field, value)?;
    }
    positive("absolute_speed", fuzzy.absolute_speed)?;
    positive("absolute_accel", fuzzy.absolute_accel)?;
    finite("margin_sigmas", scenario.avoidance.margin_sigmas)?;
    not_negative("margin_sigmas", scenario.avoidance.margin_sigmas)?;
    finite("clearance", scenario.avoidance.clearance)?;
    not_negative("clearance", scenario.avoidance.clearance)?;
    finite("clearance_steps", scenario.avoidance.clearance_steps)?;
    if !(scenario.avoidance.mover_share > 0.0 && scenario.avoidance.mover_share <= 1.0) {
        return Err(DecodeError::OutOfRange {
            field: "mover_share",
            value: f64::from(scenario.avoidance.mover_share),
        });
    }
    not_negative("clearance_steps", scenario.avoidance.clearance_steps)?;
    Ok(())
}

/// Counts rejected payloads by reason and logs the first of each reason, then every 10th,
/// 100th, ... so that a flood cannot flood the log.
#[derive(Clone, Debug, Default)]
pub struct Rejections {
    total: u64,
    by_reason: Vec<(&'static str, u64)>,
}

impl Rejections {
    /// Counts `error`, seen on `channel`; logs it if its count is a power of ten.
    pub fn count(&mut self, channel: &str, error: &DecodeError) {
        self.total += 1;
        let label = error.label();
        let count = match self.by_reason.iter_mut().find(|(reason, _)| *reason == label) {
            Some((_, count)) => {
                *count += 1;
                *count
            }
            None => {
                self.by_reason.push((label, 1));
                1
            }
        };
        if is_power_of_ten(count) {
            tracing::warn!("rejected a message on {channel} ({count} so far of this kind): {error}");
        }
    }

    /// Rejected so far.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// Rejected so far, by reason label.
    pub fn by_reason(&self) -> &[(&'static str, u64)] {
        &self.by_reason
    }
}

pub(crate) fn is_power_of_ten(mut count: u64) -> bool {
    while count >= 10 && count.is_multiple_of(10) {
        count /= 10;
    }
    count == 1
}
