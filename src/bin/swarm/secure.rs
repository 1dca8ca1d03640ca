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
                bridges,
                days,
            } => {
                let bridges = bridges
                    .iter()
                    .map(|text| {
                        let ids = orca_swarm::commands::parse_ids(text)?;
                        orca_swarm::launch::one_range(&ids)
                            .ok_or_else(|| orca_swarm::launch::LaunchError::BridgeRange(text.clone()).into())
                    })
                    .collect::<Result<Vec<_>, Box<dyn std::error::Error>>>()?;
                let directory = proto::secure::init(directory, *robots, &bridges, *days)?;
                let bridges: Vec<String> = bridges
                    .iter()
                    .map(|range| format!(", bridge-{}-{}", range.start(), range.end()))
                    .collect();
                print(&format!(
                    "wrote a certificate authority and the keys and zenoh configurations of the world, observer, \
                     launcher and robots 0..{robots}{} to {}\n",
                    bridges.concat(),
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
        /// A bridge (`swarm agents --bridge`) for robots A-B gets an identity that may speak
        /// for them (`bridge-A-B`); once per host's range.
        #[arg(long = "bridge", value_name = "A-B")]
        bridges: Vec<String>,
        /// How long the certificates stay valid (days).
        #[arg(long, default_value_t = 365)]
        days: u32,
    },
}
