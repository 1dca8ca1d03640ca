//! The process roles: thin shells that receive, call the pure cores, and send.

pub mod agent;
pub mod observer;
pub mod world;
