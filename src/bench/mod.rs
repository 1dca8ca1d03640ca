//! `swarm bench`: what the system costs, measured.
//!
//! - [`suite`]: `swarm bench` itself: the swarm's ticks beside the floor of its transport in
//!   the same run, the ORCA core and the fuzzy controllers in-process.
//! - [`transport`]: `swarm bench transport`, each backend's one-way latency and message rate.

pub mod suite;
pub mod transport;
