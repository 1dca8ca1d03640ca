//! A Mamdani fuzzy inference engine with MATLAB's defaults, for ORCA-FL's two controllers.
//!
//! Pure: a [`Fis`] maps crisp inputs to crisp outputs; a [`CompiledFis`] is one prepared for
//! repeated evaluation without allocating (ORCA-FL's policy uses it). Semantics follow MATLAB's
//! Fuzzy Logic Toolbox: AND min (or prod), OR max (or probor), implication min (or prod),
//! aggregation max (or sum, probor), defuzzification centroid (or bisector, mom, som, lom); rule
//! weights, NOT (a negative term number), don't care (0), OR rules. Inputs outside their range
//! are clipped to it; an output that no rule fires for is the middle of its range. The centroid
//! is exact for piecewise-linear aggregates; [`Resolution::Samples`]`(101)` reproduces MATLAB's
//! sampling.

pub mod compiled;
pub mod defuzzify;
pub mod fis_file;
pub mod membership;
pub mod system;

pub use compiled::{CompiledFis, Scratch};
pub use defuzzify::{Defuzzification, Resolution};
pub use membership::{Membership, MembershipError};
pub use system::{Aggregation, AndMethod, Connection, EvaluateError, Fis, Implication, OrMethod, Rule, Term, Variable};

#[cfg(test)]
mod reference;
#[cfg(test)]
mod tests;
