//! A Mamdani fuzzy inference system with MATLAB's semantics.

use super::compiled::{CompiledFis, Scratch};
use super::defuzzify::{Defuzzification, Resolution};
use super::membership::Membership;

/// A named fuzzy set of a variable.
#[derive(Clone, Debug, PartialEq)]
pub struct Term {
    /// Its name, such as "VN".
    pub name: String,
    /// Its membership function.
    pub membership: Membership,
}

/// An input or output variable.
#[derive(Clone, Debug, PartialEq)]
pub struct Variable {
    /// Its name.
    pub name: String,
    /// Its range [low, high]; inputs outside it are clipped to it.
    pub range: [f64; 2],
    /// Its terms, numbered from 1 in rules.
    pub terms: Vec<Term>,
}

/// How a rule's antecedents combine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Connection {
    /// All of them (`and_method`).
    And,
    /// Any of them (`or_method`).
    Or,
}

/// IF ... THEN ...: term numbers per input and output, 1-based as in MATLAB; 0 = don't care,
/// negative = NOT that term.
#[derive(Clone, Debug, PartialEq)]
pub struct Rule {
    /// One per input.
    pub antecedent: Vec<i32>,
    /// One per output.
    pub consequent: Vec<i32>,
    /// Weight in [0, 1].
    pub weight: f64,
    /// AND or OR.
    pub connection: Connection,
}

/// `and_method`: min or prod.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AndMethod {
    /// The smallest degree.
    Min,
    /// The product of the degrees.
    Prod,
}

/// `or_method`: max or probor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OrMethod {
    /// The largest degree.
    Max,
    /// The probabilistic OR, a + b - ab.
    ProbOr,
}

/// `imp_method`: how a rule's firing strength shapes its consequent.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Implication {
    /// Clip the consequent at the strength.
    Min,
    /// Scale the consequent by the strength.
    Prod,
}

/// `agg_method`: how the rules' consequents combine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Aggregation {
    /// The largest.
    Max,
    /// The sum (may exceed 1).
    Sum,
    /// The probabilistic OR.
    ProbOr,
}

/// A Mamdani fuzzy inference system.
#[derive(Clone, Debug, PartialEq)]
pub struct Fis {
    /// Its name.
    pub name: String,
    /// AND of antecedents.
    pub and_method: AndMethod,
    /// OR of antecedents.
    pub or_method: OrMethod,
    /// Implication.
    pub implication: Implication,
    /// Aggregation.
    pub aggregation: Aggregation,
    /// Defuzzification.
    pub defuzzification: Defuzzification,
    /// The inputs.
    pub inputs: Vec<Variable>,
    /// The outputs.
    pub outputs: Vec<Variable>,
    /// The rules.
    pub rules: Vec<Rule>,
}

/// Why a system cannot be evaluated.
#[derive(Clone, Debug, PartialEq)]
pub enum EvaluateError {
    /// The number of inputs given differs from the system's.
    InputCount {
        /// The system's.
        expected: usize,
        /// Given.
        found: usize,
    },
    /// An input is NaN or infinite.
    NotFinite {
        /// Which input (0-based).
        input: usize,
    },
}

impl std::fmt::Display for EvaluateError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EvaluateError::InputCount { expected, found } => {
                write!(f, "the system takes {expected} inputs, {found} given")
            }
            EvaluateError::NotFinite { input } => write!(f, "input {} is not a finite number", input + 1),
        }
    }
}

impl std::error::Error for EvaluateError {}

impl Fis {
    /// How strongly each rule fires for `inputs` (already clipped to the ranges).
    pub fn firing_strengths(&self, inputs: &[f64], strengths: &mut Vec<f64>) {
        CompiledFis::new(self).firing_strengths(inputs, &mut Scratch::default(), strengths);
    }

    /// The crisp outputs for `inputs`, with the system's defuzzification at `resolution`.
    /// Inputs outside their range are clipped to it (as MATLAB does). An output that no rule
    /// fires for is the middle of its range (MATLAB's choice).
    pub fn evaluate(&self, inputs: &[f64], resolution: Resolution) -> Result<Vec<f64>, EvaluateError> {
        let mut outputs = Vec::with_capacity(self.outputs.len());
        self.evaluate_with(inputs, resolution, &mut Scratch::default(), &mut outputs)?;
        Ok(outputs)
    }

    /// [`Fis::evaluate`] into `outputs`, using `scratch`. It compiles the system on every
    /// call; to evaluate it many times, compile it once with [`CompiledFis::new`] and call
    /// [`CompiledFis::evaluate_with`], which allocates nothing.
    pub fn evaluate_with(
        &self,
        inputs: &[f64],
        resolution: Resolution,
        scratch: &mut Scratch,
        outputs: &mut Vec<f64>,
    ) -> Result<(), EvaluateError> {
        CompiledFis::new(self).evaluate_with(inputs, resolution, scratch, outputs)
    }
}
