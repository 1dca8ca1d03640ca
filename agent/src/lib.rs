//! The robot's side of orca-swarm: the ORCA core ([`orca`]), the preferred velocity toward the
//! goal ([`goal`]), and an in-process runner ([`runner`]) that steps a whole scenario with the
//! same cores the robot processes use.

pub mod baselines;
pub mod bench;
pub mod controllers;
pub mod decide;
pub mod encounters;
pub mod estimator;
pub mod fuzzy;
pub mod goal;
pub mod learning;
pub mod localize;
pub mod navigate;
pub mod orca;
pub mod policy;
pub mod runner;
pub mod tuning;
