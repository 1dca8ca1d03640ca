//! The observer of orca-swarm: continuous collision detection ([`collide`]), the metrics of
//! a run ([`metrics`]), why each collision happened ([`causes`]), its report ([`report`]), the CSV trace ([`trace`]) and plots of the
//! trajectories ([`plot`]).
//!
//! Pure library code: no transport, no clock, no process loop. The observer process feeds a
//! [`metrics::Tally`] the true states once per tick and makes a [`report::Report`] at the end.

pub mod causes;
pub mod collide;
pub mod metrics;
pub mod plot;
pub mod report;
pub mod trace;
