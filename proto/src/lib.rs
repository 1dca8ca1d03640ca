//! `proto`: what the swarm's processes say to each other, and how it travels.
//!
//! - [`message`]: the messages (Setup, Sense, State, Frame, Command, Truth, Control, Ready), each in
//!   an [`Envelope`](message::Envelope) with a header.
//! - [`codec`]: postcard encoding and checked decoding; a bad payload is a counted
//!   [`DecodeError`](codec::DecodeError), never a panic.
//! - [`transport`]: the [`Transport`] trait, and its backends [`inproc`] (channels, for
//!   tests), [`ipc`] (iceoryx2 shared memory, one machine) and [`zenoh`] (across machines).
//! - [`batch`]: one payload per robot carried as one (the world's Sense of a tick).
//! - [`medium`]: the simulated radio (range, loss, delay), on top of any backend.
//! - [`floor`]: the swarm's pattern of messages over bare iceoryx2, a benchmark's floor.
//! - [`route`]: the dataflow in one table: who sends each kind of message, and how it travels.

pub mod batch;
pub mod codec;
pub mod floor;
pub mod frame;
pub mod inproc;
pub mod ipc;
pub mod medium;
pub mod message;
mod queue;
pub mod route;
pub mod secure;
pub mod transport;
pub mod zenoh;

pub use codec::{Acceptance, DecodeError, Rejections, RunId};
pub use message::{Envelope, Header, Message, MessageKind, Peer};
pub use transport::{PublisherId, Sizing, SubscriberId, Subscription, Topic, Transport};
