//! orca-swarm's processes: the roles (`world`, `agent`, `observer`) as loops of receive, step,
//! send over a [`link::Link`], beside the pure state machines they step (the world's
//! [`referee::Referee`] over `world::simulation` and `world::presence`, the agent's
//! [`brain::Brain`], the observer's tally); the whole swarm as threads ([`threads`]); the
//! launcher that starts it as processes; and the command-line options.
//!
//! The roles, `Referee` and `Brain` live here rather than in the cores' crates because they speak
//! `proto`'s messages, and `proto` carries the scenario (a `world` type) in its Setup message:
//! `world` cannot depend on `proto`, and `agent` does not. docs/architecture.md is the map.

pub mod bench;
pub mod brain;
pub mod commands;
pub mod experiments;
pub mod launch;
pub mod link;
pub mod options;
pub mod referee;
pub mod roles;
pub mod stepped;
pub mod threads;
pub mod tune;
pub mod zenoh_link;
