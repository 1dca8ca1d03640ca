//! The process roles, each a function over a link: receive, step its state machine, send.

pub mod agent;
pub mod bridge;
pub mod observer;
pub mod world;
