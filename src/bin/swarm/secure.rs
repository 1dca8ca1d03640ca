//! `swarm secure`: keys and zenoh configurations for secured runs (`--secure DIR`).

use clap::{Args, Subcommand};

use crate::output::{Outcome, print};

/// `swarm secure`.
#[derive(Args)]
pub struct SecureArgs {
    #[command(subcommand)]
    command: SecureCommand,
}

impl SecureArgs {
    /// Runs it.
    pub fn execute(&self) -> Outcome {
        match &self.command {
            SecureCommand::Init {
                directory,
                robots,
                days,
            } => {
                let directory = proto::secure::init(directory, *robots, *days)?;
                print(&format!(
                    "wrote a certificate authority and the keys and zenoh configurations of the world, observer, \
                     launcher and robots 0..{robots} to {}\n",
                    directory.display()
                ))
            }
        }
    }
}

#[derive(Subcommand)]
enum SecureCommand {
    /// Make a certificate authority and, for each role (world, observer, launcher, robot-K
    /// for K in 0..N), a certificate, a private key and a complete zenoh configuration
    /// (DIR/ROLE.json5: mutual TLS and the run's access-control list) that any zenoh client
    /// opens with `Config::from_file`. Copy each machine only the files of its roles, and
    /// keep ca-key.pem off the robots.
    Init {
        /// A new (or empty) directory.
        directory: std::path::PathBuf,
        /// The roster: robots 0..N get an identity.
        #[arg(long)]
        robots: u64,
        /// How long the certificates stay valid (days).
        #[arg(long, default_value_t = 365)]
        days: u32,
    },
}
