//! `swarm clean`: what crashed runs left in iceoryx2's shared memory, removed.

use clap::Args;

use crate::output::{Outcome, print};

/// `swarm clean`.
#[derive(Args)]
pub struct CleanArgs {}

impl CleanArgs {
    /// Runs it.
    pub fn execute(&self) -> Outcome {
        let cleaned = proto::ipc::clean(orca_swarm::launch::ORPHANED_NODE_AGE)?;
        print(&format!(
            "removed {} dead nodes and {} orphaned node directories\n",
            cleaned.dead_nodes, cleaned.orphaned_directories
        ))
    }
}
