//! orca-swarm's processes: the roles (`world`, `agent`, `observer`) as thin shells over the
//! pure cores of the `agent`, `world` and `observer` crates, the launcher that starts a whole
//! swarm, and the command-line options they share.
//!
//! The shells live here rather than in the cores' crates because `proto` carries the
//! scenario (a `world` type) in its Setup message: `world` cannot depend on `proto`.

pub mod bench;
pub mod brain;
pub mod commands;
pub mod experiments;
pub mod launch;
pub mod link;
pub mod options;
pub mod roles;
pub mod threads;
pub mod zenoh_link;
