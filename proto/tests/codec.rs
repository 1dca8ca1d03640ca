//! The decoder against hostile input: random bytes, mutated valid messages, and values out
//! of range. It must return an error, never panic, and accept what was encoded.

use glam::Vec2;
use proptest::prelude::*;
use proto::RunId;
use proto::codec::{self, Acceptance, DecodeError};
use proto::message::{self as msg, Header, Message, PROTOCOL_VERSION, Peer};

fn run() -> RunId {
    RunId::new("codec-test").unwrap()
}

fn accept() -> Acceptance {
    Acceptance {
        robots: Some(8),
        movers: Some(2),
        ..Acceptance::new(&run())
    }
}

fn header(tick: u64, sender: Peer) -> Header {
    Header {
        version: PROTOCOL_VERSION,
        run: run().token(),
        tick,
        sender,
        incarnation: 1,
    }
}

fn frame(count: u32) -> Message {
    Message::Frame(msg::Frame {
        broadcasts: (0..count)
            .map(|robot| msg::Broadcast {
                sent: 3,
                state: msg::State {
                    robot,
                    position: Vec2::new(robot as f32, 1.0),
                    velocity: Vec2::new(0.5, -0.5),
                    radius: 2.0,
                },
            })
            .collect(),
    })
}

fn lost(robot: u32) -> msg::LostRobot {
    msg::LostRobot {
        robot,
        position: Vec2::new(robot as f32, 0.0),
    }
}

fn lost_set(robots: &[u32]) -> msg::LostSet {
    let mut set = msg::LostSet::new(8);
    for &robot in robots {
        set.insert(robot);
    }
    set
}

fn sense() -> Message {
    Message::Sense(msg::Sense {
        robot: 3,
        own: msg::Reading::Pose {
            position: Vec2::new(1.0, 2.0),
            velocity: Vec2::new(3.0, 4.0),
        },
        movers: vec![msg::SensedMover {
            index: 1,
            position: Vec2::ZERO,
            velocity: Vec2::X,
        }],
        lost: lost_set(&[0, 2, 5]),
        lost_in_range: vec![lost(0), lost(5)],
    })
}

#[test]
fn valid_messages_round_trip() {
    for (sender, message) in [
        (Peer::World, frame(8)),
        (Peer::World, sense()),
        (
            Peer::Robot(4),
            Message::Command(msg::Command {
                robot: 4,
                velocity: Vec2::new(1.0, 0.0),
                fallback: true,
                nearest: Some(msg::Share {
                    neighbor: 2,
                    share: 0.25,
                }),
            }),
        ),
        (
            Peer::Launcher,
            Message::Control(msg::Control {
                kind: msg::ControlKind::Stop,
                reason: "done".into(),
            }),
        ),
        (Peer::Robot(4), Message::Ready(msg::Ready { robot: 4 })),
    ] {
        let bytes = codec::encode(header(3, sender), &message).unwrap();
        let envelope = codec::decode(&bytes, &accept()).unwrap();
        assert_eq!(envelope.message, message);
    }
}

#[test]
fn frame_larger_than_the_roster_is_rejected() {
    let bytes = codec::encode(header(3, Peer::World), &frame(9)).unwrap();
    assert!(matches!(
        codec::decode(&bytes, &accept()),
        Err(DecodeError::TooMany { .. })
    ));
}

#[test]
fn frame_from_a_robot_is_rejected() {
    let bytes = codec::encode(header(3, Peer::Robot(1)), &frame(2)).unwrap();
    assert!(matches!(
        codec::decode(&bytes, &accept()),
        Err(DecodeError::WrongSender { .. })
    ));
}

#[test]
fn a_ready_only_its_own_robot_may_send() {
    let ready = Message::Ready(msg::Ready { robot: 4 });
    for sender in [Peer::Robot(3), Peer::World, Peer::Launcher] {
        let bytes = codec::encode(header(0, sender), &ready).unwrap();
        assert!(
            matches!(codec::decode(&bytes, &accept()), Err(DecodeError::WrongSender { .. })),
            "{sender:?}"
        );
    }
    let beyond = Message::Ready(msg::Ready { robot: 99 });
    let bytes = codec::encode(header(0, Peer::Robot(99)), &beyond).unwrap();
    assert!(codec::decode(&bytes, &accept()).is_err(), "a robot beyond the roster");
}

#[test]
fn broadcast_from_the_future_is_rejected() {
    let bytes = codec::encode(header(2, Peer::World), &frame(2)).unwrap();
    assert!(matches!(
        codec::decode(&bytes, &accept()),
        Err(DecodeError::OutOfRange { .. })
    ));
}

#[test]
fn unordered_lost_list_is_rejected() {
    let Message::Sense(mut sensed) = sense() else {
        unreachable!()
    };
    sensed.lost_in_range = vec![lost(5), lost(0)];
    let bytes = codec::encode(header(1, Peer::World), &Message::Sense(sensed)).unwrap();
    assert_eq!(
        codec::decode(&bytes, &accept()),
        Err(DecodeError::Unordered("lost robots in range"))
    );
}

#[test]
fn a_lost_set_beyond_the_roster_or_a_lost_robot_outside_it_is_rejected() {
    let Message::Sense(mut sensed) = sense() else {
        unreachable!()
    };
    // The roster has 8 robots: one byte; a second byte is too long, bit 8 unknown.
    sensed.lost.insert(8);
    let bytes = codec::encode(header(1, Peer::World), &Message::Sense(sensed)).unwrap();
    assert!(matches!(
        codec::decode(&bytes, &accept()),
        Err(DecodeError::TooMany { .. })
    ));

    let Message::Sense(mut sensed) = sense() else {
        unreachable!()
    };
    sensed.lost_in_range.push(lost(6));
    let bytes = codec::encode(header(1, Peer::World), &Message::Sense(sensed)).unwrap();
    assert_eq!(codec::decode(&bytes, &accept()), Err(DecodeError::NotLost(6)));
}

#[test]
fn lost_set_holds_and_lists_its_robots() {
    let set = lost_set(&[0, 2, 5, 7]);
    assert_eq!(set.byte_len(), 1);
    assert_eq!(set.iter().collect::<Vec<_>>(), [0, 2, 5, 7]);
    assert!(set.contains(5) && !set.contains(4) && !set.contains(1000));
    let mut grown = msg::LostSet::new(0);
    grown.insert(1000);
    assert_eq!((grown.byte_len(), grown.iter().collect::<Vec<_>>()), (126, vec![1000]));
}

fn scan(ranges: Vec<f32>) -> Message {
    Message::Sense(msg::Sense {
        robot: 3,
        own: msg::Reading::Scan {
            odometer: Vec2::new(1.0, 2.0),
            ranges,
        },
        movers: Vec::new(),
        lost: lost_set(&[]),
        lost_in_range: Vec::new(),
    })
}

#[test]
fn a_scan_of_the_runs_beams_round_trips_with_its_missing_returns() {
    let accept = Acceptance {
        beams: Some(4),
        ..accept()
    };
    let message = scan(vec![1.5, f32::INFINITY, 0.0, 11.99]);
    let bytes = codec::encode(header(2, Peer::World), &message).unwrap();
    assert_eq!(codec::decode(&bytes, &accept).unwrap().message, message);
}

#[test]
fn a_scan_of_another_length_or_with_nan_or_negative_ranges_is_rejected() {
    let accept = Acceptance {
        beams: Some(4),
        ..accept()
    };
    let decode = |message: Message| codec::decode(&codec::encode(header(2, Peer::World), &message).unwrap(), &accept);
    assert!(matches!(
        decode(scan(vec![1.0; 5])),
        Err(DecodeError::ScanLength { ranges: 5, beams: 4 })
    ));
    for bad in [f32::NAN, -0.5, f32::NEG_INFINITY] {
        assert!(
            matches!(
                decode(scan(vec![1.0, bad, 1.0, 1.0])),
                Err(DecodeError::OutOfRange { .. })
            ),
            "{bad}"
        );
    }
    // Before the Setup told the beams, any count up to the most a LIDAR may have.
    let unknown = Acceptance { beams: None, ..accept };
    let too_many = scan(vec![1.0; world::scenario::MAX_BEAMS as usize + 1]);
    let bytes = codec::encode(header(2, Peer::World), &too_many).unwrap();
    assert!(matches!(
        codec::decode(&bytes, &unknown),
        Err(DecodeError::TooMany { .. })
    ));
    let Message::Sense(mut odd) = scan(vec![1.0; 4]) else {
        unreachable!()
    };
    odd.own = msg::Reading::Scan {
        odometer: Vec2::new(f32::NAN, 0.0),
        ranges: vec![1.0; 4],
    };
    assert!(matches!(
        decode(Message::Sense(odd)),
        Err(DecodeError::OutOfRange { .. })
    ));
}

#[test]
fn non_finite_state_is_rejected() {
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let message = Message::State(msg::State {
            robot: 1,
            position: Vec2::new(0.0, bad),
            velocity: Vec2::ZERO,
            radius: 1.0,
        });
        let bytes = codec::encode(header(1, Peer::Robot(1)), &message).unwrap();
        assert!(matches!(
            codec::decode(&bytes, &accept()),
            Err(DecodeError::OutOfRange { .. })
        ));
    }
}

/// Everything a Frame read in place hands out near a point, checked as the decoder checks it.
fn viewed(bytes: &[u8], at: Vec2, reach: f32) -> Result<Vec<msg::Broadcast>, DecodeError> {
    let view = codec::view_frame(bytes, &accept())?;
    let mut got = Vec::new();
    view.frame.near(at, reach, |broadcast| {
        codec::check_broadcast(&broadcast, view.header.tick, &accept())?;
        got.push(broadcast);
        Ok::<(), DecodeError>(())
    })?;
    got.sort_by_key(|broadcast| broadcast.state.robot);
    Ok(got)
}

#[test]
fn a_frame_read_in_place_agrees_with_the_decoder() {
    for count in [0, 1, 8] {
        let bytes = codec::encode(header(3, Peer::World), &frame(count)).unwrap();
        let Message::Frame(decoded) = codec::decode(&bytes, &accept()).unwrap().message else {
            panic!("not a Frame")
        };
        assert_eq!(viewed(&bytes, Vec2::ZERO, 1.0e6).unwrap(), decoded.broadcasts);
    }
    // What the decoder refuses for the header, the sender or the layout, or for a broadcast
    // the view reads, the view refuses too: a robot sender, a roster overrun, a broadcast
    // from the future, trailing bytes, another kind.
    let refused =
        |bytes: Vec<u8>| viewed(&bytes, Vec2::ZERO, 1.0e6).is_err() && codec::decode(&bytes, &accept()).is_err();
    assert!(refused(codec::encode(header(3, Peer::Robot(1)), &frame(2)).unwrap()));
    assert!(refused(codec::encode(header(3, Peer::World), &frame(9)).unwrap()));
    assert!(refused(codec::encode(header(2, Peer::World), &frame(2)).unwrap()));
    let mut trailing = codec::encode(header(3, Peer::World), &frame(2)).unwrap();
    trailing.push(0);
    assert!(refused(trailing));
    let sense = codec::encode(header(3, Peer::World), &sense()).unwrap();
    assert!(matches!(
        codec::view_frame(&sense, &accept()),
        Err(DecodeError::WrongKind { .. })
    ));
}

/// A Control whose reason every receiver would reject does not encode: the sender hears of it.
#[test]
fn a_control_reason_beyond_the_limit_does_not_encode_and_one_cut_to_it_does() {
    let long = "x".repeat(msg::MAX_REASON + 1);
    let control = |reason: String| {
        Message::Control(msg::Control {
            kind: msg::ControlKind::Stop,
            reason,
        })
    };
    assert!(matches!(
        codec::encode(header(3, Peer::World), &control(long.clone())),
        Err(codec::EncodeError::ReasonTooLong { .. })
    ));
    let cut = msg::Control::new(msg::ControlKind::Stop, long);
    let bytes = codec::encode(header(3, Peer::World), &Message::Control(cut)).unwrap();
    assert!(codec::decode(&bytes, &accept()).is_ok());
}

#[test]
fn trailing_bytes_are_rejected() {
    let mut bytes = codec::encode(header(3, Peer::World), &sense()).unwrap();
    bytes.push(0);
    assert!(matches!(
        codec::decode(&bytes, &accept()),
        Err(DecodeError::Malformed(_))
    ));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4000, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let _ = codec::decode(&bytes, &accept());
        let _ = codec::decode(&bytes, &Acceptance::new(&run()));
    }

    #[test]
    fn mutated_messages_never_panic(
        which in 0usize..3,
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6),
        cut in any::<usize>(),
    ) {
        let message = [frame(4), sense(), frame(0)][which].clone();
        let mut bytes = codec::encode(header(3, Peer::World), &message).unwrap();
        for (at, value) in flips {
            let at = at % bytes.len();
            bytes[at] = value;
        }
        bytes.truncate(cut % (bytes.len() + 1));
        let _ = codec::decode(&bytes, &accept());
        let _ = viewed(&bytes, Vec2::new(2.0, 1.0), 3.0);
    }
}

/// A Command's report is checked as its velocity is: a share outside 0..1, a NaN one, or one
/// toward a robot outside the roster is a counted rejection, never passed on to the Truth.
#[test]
fn a_command_with_a_hostile_share_is_rejected() {
    let command = |neighbor: u32, share: f32| {
        Message::Command(msg::Command {
            robot: 4,
            velocity: Vec2::ZERO,
            fallback: false,
            nearest: Some(msg::Share { neighbor, share }),
        })
    };
    for (neighbor, share) in [(2, 1.5), (2, -0.1), (2, f32::NAN), (9, 0.5)] {
        let bytes = codec::encode(header(3, Peer::Robot(4)), &command(neighbor, share)).unwrap();
        assert!(codec::decode(&bytes, &accept()).is_err(), "{neighbor} {share}");
    }
}

/// A Truth whose diagnosis is not a number (or a negative distance) is rejected whole.
#[test]
fn a_truth_with_a_bad_localization_error_is_rejected() {
    let truth = |localization_error: Option<f32>| {
        let robot = msg::TrueRobot {
            position: Vec2::ZERO,
            velocity: Vec2::ZERO,
            lost: false,
            commanded: Vec2::ZERO,
            fallback: false,
            nearest: None,
            localization_error,
        };
        Message::Truth(msg::Truth {
            robots: vec![robot; 8],
            movers: vec![
                msg::TrueMover {
                    position: Vec2::ZERO,
                    velocity: Vec2::ZERO
                };
                2
            ],
            rejected_messages: 0,
            rejoined: 0,
            refused_claimants: 0,
            clamped_commands: 2,
            ignored_commands: 1,
            command_latency: msg::CommandLatency::default(),
        })
    };
    let ok = codec::encode(header(3, Peer::World), &truth(Some(0.02))).unwrap();
    assert!(codec::decode(&ok, &accept()).is_ok());
    for bad in [Some(-1.0), Some(f32::NAN), Some(f32::INFINITY)] {
        let bytes = codec::encode(header(3, Peer::World), &truth(bad)).unwrap();
        assert!(codec::decode(&bytes, &accept()).is_err(), "{bad:?}");
    }
}

/// What a run asks of the largest message at the least is what its batch of Senses takes
/// with scans or poses and no mover in range: at most the batch a world builds so, and within
/// a few bytes a record of it; movers in range add to it.
#[test]
fn the_length_of_a_batch_of_senses_is_foreseen() {
    use world::sensing::Mode;
    let office = world::scenario::Scenario::load("office").unwrap();
    // Eight robots, and three hundred (ids of two bytes among them).
    let mut crowd = office.clone();
    crowd.robots = (0..300).map(|k| office.robots[k % office.robots.len()]).collect();
    let shortest = Header {
        run: 0,
        tick: 0,
        incarnation: 0,
        ..header(0, Peer::World)
    };
    for (scenario, sensing) in [(&office, Mode::Lidar), (&office, Mode::Noisy), (&crowd, Mode::Noisy)] {
        let robots = scenario.robots.len();
        let built = |header: Header| {
            let mut batch = proto::batch::BatchBuilder::new(robots);
            for robot in 0..robots as u32 {
                let own = match sensing {
                    Mode::Lidar => msg::Reading::Scan {
                        odometer: Vec2::new(3.0, -4.0),
                        ranges: vec![f32::INFINITY; scenario.sensing.lidar.beams as usize],
                    },
                    _ => msg::Reading::Pose {
                        position: Vec2::new(3.0, -4.0),
                        velocity: Vec2::new(0.5, 0.25),
                    },
                };
                let message = Message::Sense(msg::Sense {
                    robot,
                    own,
                    movers: Vec::new(),
                    lost: msg::LostSet::new(robots),
                    lost_in_range: Vec::new(),
                });
                assert!(batch.push(robot, &codec::encode(header, &message).unwrap()));
            }
            batch.to_bytes().len()
        };
        let foreseen = codec::sense_batch_len(scenario, sensing);
        assert_eq!(foreseen, built(shortest), "{sensing:?}, {robots} robots");
        let real = built(header(1234, Peer::World));
        assert!(
            foreseen <= real && real - foreseen <= 24 * robots,
            "{sensing:?}: foreseen {foreseen} bytes, built {real}"
        );
    }
}
