//! A Mamdani fuzzy inference system with MATLAB's semantics.

use super::defuzzify::{Aggregate, Buffers, Defuzzification, Resolution};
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

fn and(method: AndMethod, a: f64, b: f64) -> f64 {
    match method {
        AndMethod::Min => a.min(b),
        AndMethod::Prod => a * b,
    }
}

fn or(method: OrMethod, a: f64, b: f64) -> f64 {
    match method {
        OrMethod::Max => a.max(b),
        OrMethod::ProbOr => a + b - a * b,
    }
}

impl Fis {
    /// How strongly each rule fires for `inputs` (already clipped to the ranges).
    pub fn firing_strengths(&self, inputs: &[f64], strengths: &mut Vec<f64>) {
        let mut scratch = Scratch::default();
        self.fire(inputs, &mut scratch);
        strengths.clear();
        strengths.extend_from_slice(&scratch.strengths);
    }

    fn fire(&self, inputs: &[f64], scratch: &mut Scratch) {
        // Every term's degree once, then the rules only look them up.
        let Scratch {
            offsets,
            degrees,
            strengths,
            ..
        } = scratch;
        offsets.clear();
        degrees.clear();
        for (variable, &x) in self.inputs.iter().zip(inputs) {
            offsets.push(degrees.len());
            degrees.extend(variable.terms.iter().map(|term| term.membership.degree(x)));
        }
        strengths.clear();
        for rule in &self.rules {
            let mut combined: Option<f64> = None;
            for (input, &term) in rule.antecedent.iter().enumerate() {
                if term == 0 {
                    continue;
                }
                let mut degree = degrees[offsets[input] + term.unsigned_abs() as usize - 1];
                if term < 0 {
                    degree = 1.0 - degree;
                }
                combined = Some(match (combined, rule.connection) {
                    (None, _) => degree,
                    (Some(c), Connection::And) => and(self.and_method, c, degree),
                    (Some(c), Connection::Or) => or(self.or_method, c, degree),
                });
                // Under AND (min or product) one antecedent at 0 decides the rule.
                if degree == 0.0 && rule.connection == Connection::And {
                    combined = Some(0.0);
                    break;
                }
            }
            // A rule of only don't-cares has no antecedent to fail.
            strengths.push(combined.unwrap_or(1.0) * rule.weight);
        }
    }

    /// The crisp outputs for `inputs`, with the system's defuzzification at `resolution`.
    /// Inputs outside their range are clipped to it (as MATLAB does). An output that no rule
    /// fires for is the middle of its range (MATLAB's choice).
    pub fn evaluate(&self, inputs: &[f64], resolution: Resolution) -> Result<Vec<f64>, EvaluateError> {
        let mut outputs = Vec::with_capacity(self.outputs.len());
        self.evaluate_with(inputs, resolution, &mut Scratch::default(), &mut outputs)?;
        Ok(outputs)
    }

    /// [`Fis::evaluate`] into `outputs`, using `scratch` so that repeated evaluations allocate
    /// nothing.
    pub fn evaluate_with(
        &self,
        inputs: &[f64],
        resolution: Resolution,
        scratch: &mut Scratch,
        outputs: &mut Vec<f64>,
    ) -> Result<(), EvaluateError> {
        if inputs.len() != self.inputs.len() {
            return Err(EvaluateError::InputCount {
                expected: self.inputs.len(),
                found: inputs.len(),
            });
        }
        if let Some(input) = inputs.iter().position(|x| !x.is_finite()) {
            return Err(EvaluateError::NotFinite { input });
        }
        let mut clipped = std::mem::take(&mut scratch.clipped);
        clipped.clear();
        clipped.extend(
            inputs
                .iter()
                .zip(&self.inputs)
                .map(|(&x, variable)| x.clamp(variable.range[0], variable.range[1])),
        );
        self.fire(&clipped, scratch);
        scratch.clipped = clipped;
        outputs.clear();
        for output in 0..self.outputs.len() {
            let value = self.defuzzify_output(output, scratch, resolution);
            outputs.push(value);
        }
        Ok(())
    }

    fn defuzzify_output(&self, output: usize, scratch: &mut Scratch, resolution: Resolution) -> f64 {
        let variable = &self.outputs[output];
        let Scratch {
            strengths, buffers, ..
        } = scratch;
        let mut aggregate = Aggregate::new(variable.range, self.implication, self.aggregation, &variable.terms, buffers);
        for (rule, &strength) in self.rules.iter().zip(strengths.iter()) {
            let term = rule.consequent[output];
            if term == 0 || strength <= 0.0 {
                continue;
            }
            aggregate.add(term.unsigned_abs() as usize - 1, term < 0, strength);
        }
        aggregate
            .defuzzify(self.defuzzification, resolution)
            .unwrap_or(0.5 * (variable.range[0] + variable.range[1]))
    }
}

/// Space an evaluation needs, kept between evaluations (see [`Fis::evaluate_with`]).
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    clipped: Vec<f64>,
    offsets: Vec<usize>,
    degrees: Vec<f64>,
    strengths: Vec<f64>,
    buffers: Buffers,
}
