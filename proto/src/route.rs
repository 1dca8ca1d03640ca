//! The dataflow in one place: for every kind of message, who may send it, its name in keys and
//! services, the iceoryx2 channel it travels on and the tag that tells it apart there. The
//! codec, the transports' sender checks, zenoh's keys and ipc's channels all read this table;
//! a new kind of message is a new row (and its [`Topic`](crate::Topic) and
//! [`Subscription`](crate::Subscription)).

use crate::message::{MessageKind, Peer};

/// Who may send a kind of message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Senders {
    /// The world alone.
    World,
    /// The robot the message is of, alone (its topic and the message both name it).
    OwnRobot,
    /// The world, or the launcher.
    WorldOrLauncher,
}

impl Senders {
    /// Whether `sender` may send a message of robot `robot` (`None`: of no robot in
    /// particular).
    pub fn allow(self, sender: Peer, robot: Option<u32>) -> bool {
        match self {
            Senders::World => sender == Peer::World,
            Senders::OwnRobot => robot.is_some_and(|robot| sender == Peer::Robot(robot)),
            Senders::WorldOrLauncher => matches!(sender, Peer::World | Peer::Launcher),
        }
    }
}

/// What the second chunk of a zenoh key names: `<kind>/<robot>` or `<kind>/<sender>`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KeyedBy {
    /// The robot the message is for or of (`sense/3`, `state/3`).
    Robot,
    /// The peer that publishes it (`setup/world`, `control/launcher`).
    Sender,
}

/// The iceoryx2 services of a run: topics that go the same way between the same peers share
/// one, the sample's tag telling them apart (see `ipc`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    /// Setup, world to all, retained for late joiners.
    Setup,
    /// Run control, world and launcher to all.
    Control,
    /// World to agents: Sense batches and Frames.
    Downlink,
    /// Agents to the world (and to each other, with the direct medium): States, and
    /// Commands and Readys unless the medium is direct.
    Uplink,
    /// Agents to the world alone, with the direct medium: Commands and Readys (every agent
    /// listens to the uplink then, and would wake for every other robot's).
    Commands,
    /// World to observer.
    Truth,
}

impl Channel {
    /// Its name in service names.
    pub fn name(self) -> &'static str {
        match self {
            Channel::Setup => "setup",
            Channel::Control => "control",
            Channel::Downlink => "downlink",
            Channel::Uplink => "uplink",
            Channel::Commands => "commands",
            Channel::Truth => "truth",
        }
    }
}

/// How one kind of message travels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Route {
    /// The kind.
    pub kind: MessageKind,
    /// Its lower-case name: the first chunk of its zenoh keys, and in logs.
    pub name: &'static str,
    /// Who may send it.
    pub senders: Senders,
    /// What its zenoh keys name after the kind.
    pub keyed_by: KeyedBy,
    /// The iceoryx2 channel it travels on with the relay medium.
    pub channel: Channel,
    /// The iceoryx2 channel it travels on with the direct medium.
    pub direct_channel: Channel,
    /// The iceoryx2 sample's user header: written out, so that it stays put whatever the
    /// order of the rows.
    pub tag: u8,
}

/// Every kind of message, in the order of [`MessageKind`].
pub const ROUTES: [Route; 8] = [
    Route {
        kind: MessageKind::Setup,
        name: "setup",
        senders: Senders::World,
        keyed_by: KeyedBy::Sender,
        channel: Channel::Setup,
        direct_channel: Channel::Setup,
        tag: 0,
    },
    Route {
        kind: MessageKind::Sense,
        name: "sense",
        senders: Senders::World,
        keyed_by: KeyedBy::Robot,
        channel: Channel::Downlink,
        direct_channel: Channel::Downlink,
        tag: 1,
    },
    Route {
        kind: MessageKind::State,
        name: "state",
        senders: Senders::OwnRobot,
        keyed_by: KeyedBy::Robot,
        channel: Channel::Uplink,
        direct_channel: Channel::Uplink,
        tag: 2,
    },
    Route {
        kind: MessageKind::Frame,
        name: "frame",
        senders: Senders::World,
        keyed_by: KeyedBy::Sender,
        channel: Channel::Downlink,
        direct_channel: Channel::Downlink,
        tag: 3,
    },
    Route {
        kind: MessageKind::Command,
        name: "command",
        senders: Senders::OwnRobot,
        keyed_by: KeyedBy::Robot,
        channel: Channel::Uplink,
        direct_channel: Channel::Commands,
        tag: 4,
    },
    Route {
        kind: MessageKind::Truth,
        name: "truth",
        senders: Senders::World,
        keyed_by: KeyedBy::Sender,
        channel: Channel::Truth,
        direct_channel: Channel::Truth,
        tag: 5,
    },
    Route {
        kind: MessageKind::Control,
        name: "control",
        senders: Senders::WorldOrLauncher,
        keyed_by: KeyedBy::Sender,
        channel: Channel::Control,
        direct_channel: Channel::Control,
        tag: 6,
    },
    Route {
        kind: MessageKind::Ready,
        name: "ready",
        senders: Senders::OwnRobot,
        keyed_by: KeyedBy::Robot,
        channel: Channel::Uplink,
        direct_channel: Channel::Commands,
        tag: 7,
    },
];

/// How `kind` travels.
pub fn route(kind: MessageKind) -> &'static Route {
    &ROUTES[kind as usize]
}

/// The kind a zenoh key's first chunk names.
pub fn kind_named(name: &str) -> Option<MessageKind> {
    ROUTES.iter().find(|route| route.name == name).map(|route| route.kind)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_has_its_row_in_order_with_its_own_name_and_tag() {
        for (index, route) in ROUTES.iter().enumerate() {
            assert_eq!(route.kind as usize, index, "{route:?} is out of order");
            assert_eq!(route.kind.name(), route.name);
            assert_eq!(kind_named(route.name), Some(route.kind));
            let same_tag = ROUTES.iter().filter(|other| other.tag == route.tag).count();
            assert_eq!(same_tag, 1, "{route:?} shares its tag");
        }
    }

    #[test]
    fn robots_send_only_their_own_and_the_launcher_only_control() {
        for route in &ROUTES {
            let launcher = route.senders.allow(Peer::Launcher, None);
            assert_eq!(launcher, route.kind == MessageKind::Control, "{route:?}");
            if route.senders == Senders::OwnRobot {
                assert!(route.senders.allow(Peer::Robot(3), Some(3)));
                assert!(!route.senders.allow(Peer::Robot(3), Some(4)));
                assert!(!route.senders.allow(Peer::World, Some(3)));
                assert!(!route.senders.allow(Peer::Robot(3), None));
            } else {
                assert!(route.senders.allow(Peer::World, None));
                assert!(!route.senders.allow(Peer::Robot(3), Some(3)));
            }
        }
    }
}
