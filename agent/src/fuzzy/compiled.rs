//! A [`Fis`] compiled for repeated evaluation.
//!
//! Compiling flattens the rules into tables of indices, so that an evaluation computes every
//! input term's degree once, discards with a bit mask each AND rule that has an antecedent at
//! zero (of FLC1's 48 rules at most 8 remain: two terms per input overlap at any point), and
//! aggregates only the rules that fired, one part per output term under max. The results are
//! those of [`Fis::evaluate`], which compiles and calls this.

use std::ops::Range;

use super::defuzzify::{Aggregate, Buffers, Defuzzification, Part, Resolution};
use super::membership::Membership;
use super::system::{Aggregation, AndMethod, Connection, EvaluateError, Fis, Implication, OrMethod};

/// Rules per word of a rule set.
const WORD_BITS: usize = u64::BITS as usize;

/// An input variable: its range and its terms in [`CompiledFis::input_terms`].
#[derive(Clone, Debug)]
struct Input {
    range: [f64; 2],
    terms: Range<usize>,
}

/// A rule's antecedents as indices into the degree table, which holds every input term's
/// degree and, after them, their complements (for NOT).
#[derive(Clone, Debug)]
struct CompiledRule {
    antecedents: Range<usize>,
    connection: Connection,
    weight: f64,
}

/// An output variable.
#[derive(Clone, Debug)]
struct Output {
    range: [f64; 2],
    terms: Vec<Membership>,
}

/// A [`Fis`] prepared to be evaluated many times: build it once with [`CompiledFis::new`],
/// then [`CompiledFis::evaluate_with`] allocates nothing once its [`Scratch`] has grown.
#[derive(Clone, Debug)]
pub struct CompiledFis {
    and_method: AndMethod,
    or_method: OrMethod,
    implication: Implication,
    aggregation: Aggregation,
    defuzzification: Defuzzification,
    inputs: Vec<Input>,
    input_terms: Vec<Membership>,
    /// Whether some rule negates an antecedent, so that the degree table needs complements.
    complements: bool,
    rules: Vec<CompiledRule>,
    /// The rules' antecedents, one rule after another.
    antecedent_degrees: Vec<usize>,
    /// Words of a rule set.
    words: usize,
    /// Every rule, as a set.
    all_rules: Vec<u64>,
    /// Per entry of the degree table, the set of AND rules it is an antecedent of: when it is
    /// zero, so are they.
    and_rules_of_degree: Vec<u64>,
    /// Per rule, its consequent term numbers (as in [`super::Rule`]), one per output.
    consequents: Vec<i32>,
    /// Whether some rule has a NOT consequent.
    negated_consequents: bool,
    outputs: Vec<Output>,
}

/// Space an evaluation needs, kept between evaluations (see [`CompiledFis::evaluate_with`]).
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    degrees: Vec<f64>,
    candidates: Vec<u64>,
    /// (rule, strength) of the rules that may have fired, in rule order.
    fired: Vec<(usize, f64)>,
    /// Under max aggregation, the strongest firing per output term and negation.
    strongest: Vec<f64>,
    parts: Vec<Part>,
    buffers: Buffers,
}

impl Scratch {
    /// The rules that fired in the last evaluation, as (rule, strength), in rule order (rules
    /// left out did not fire).
    pub fn fired(&self) -> &[(usize, f64)] {
        &self.fired
    }
}

impl CompiledFis {
    /// Compiles `fis`.
    ///
    /// # Panics
    ///
    /// If a rule has more antecedents than the system has inputs, fewer consequents than it
    /// has outputs, or names a term its variable lacks (the .fis reader refuses all of these).
    pub fn new(fis: &Fis) -> Self {
        let mut input_terms = Vec::new();
        let inputs: Vec<Input> = fis
            .inputs
            .iter()
            .map(|variable| {
                let start = input_terms.len();
                input_terms.extend(variable.terms.iter().map(|term| term.membership.clone()));
                Input {
                    range: variable.range,
                    terms: start..input_terms.len(),
                }
            })
            .collect();
        let term_count = input_terms.len();
        let complements = fis.rules.iter().any(|rule| rule.antecedent.iter().any(|&t| t < 0));
        let degree_count = term_count * if complements { 2 } else { 1 };
        let words = fis.rules.len().div_ceil(WORD_BITS).max(1);
        let mut all_rules = vec![0u64; words];
        let mut and_rules_of_degree = vec![0u64; degree_count * words];
        let mut antecedent_degrees = Vec::new();
        let mut rules = Vec::with_capacity(fis.rules.len());
        for (r, rule) in fis.rules.iter().enumerate() {
            let (word, bit) = (r / WORD_BITS, 1u64 << (r % WORD_BITS));
            all_rules[word] |= bit;
            let start = antecedent_degrees.len();
            for (input, &term) in rule.antecedent.iter().enumerate() {
                if term == 0 {
                    continue;
                }
                let terms = &inputs[input].terms;
                let index = term.unsigned_abs() as usize - 1;
                assert!(
                    index < terms.len(),
                    "rule {} names term {term} of input {}",
                    r + 1,
                    input + 1
                );
                let degree = terms.start + index + if term < 0 { term_count } else { 0 };
                antecedent_degrees.push(degree);
                if rule.connection == Connection::And {
                    and_rules_of_degree[degree * words + word] |= bit;
                }
            }
            rules.push(CompiledRule {
                antecedents: start..antecedent_degrees.len(),
                connection: rule.connection,
                weight: rule.weight,
            });
        }
        let outputs: Vec<Output> = fis
            .outputs
            .iter()
            .map(|variable| Output {
                range: variable.range,
                terms: variable.terms.iter().map(|term| term.membership.clone()).collect(),
            })
            .collect();
        let mut consequents = Vec::with_capacity(fis.rules.len() * outputs.len());
        for (r, rule) in fis.rules.iter().enumerate() {
            for (output, &term) in rule.consequent[..outputs.len()].iter().enumerate() {
                assert!(
                    term.unsigned_abs() as usize <= outputs[output].terms.len(),
                    "rule {} names term {term} of output {}",
                    r + 1,
                    output + 1
                );
                consequents.push(term);
            }
        }
        Self {
            and_method: fis.and_method,
            or_method: fis.or_method,
            implication: fis.implication,
            aggregation: fis.aggregation,
            defuzzification: fis.defuzzification,
            inputs,
            input_terms,
            complements,
            rules,
            antecedent_degrees,
            words,
            all_rules,
            and_rules_of_degree,
            negated_consequents: consequents.iter().any(|&t| t < 0),
            consequents,
            outputs,
        }
    }

    /// The number of inputs.
    pub fn input_count(&self) -> usize {
        self.inputs.len()
    }

    /// The number of outputs.
    pub fn output_count(&self) -> usize {
        self.outputs.len()
    }

    /// The number of rules.
    pub fn rule_count(&self) -> usize {
        self.rules.len()
    }

    /// The number of terms of output `output` (0 if there is no such output).
    pub fn output_terms(&self, output: usize) -> usize {
        self.outputs.get(output).map_or(0, |variable| variable.terms.len())
    }

    /// Makes output `output`'s consequent of each rule the term (1-based, as in
    /// [`super::Rule`]) `terms` gives, in rule order; a term the output lacks, or a rule
    /// beyond `terms`, keeps its own.
    pub fn set_consequents(&mut self, output: usize, terms: &[i32]) {
        let outputs = self.outputs.len();
        let Some(variable) = self.outputs.get(output) else {
            return;
        };
        let count = variable.terms.len() as i32;
        for (rule, &term) in terms.iter().enumerate().take(self.rules.len()) {
            if (1..=count).contains(&term) {
                self.consequents[rule * outputs + output] = term;
            }
        }
        self.negated_consequents = self.consequents.iter().any(|&t| t < 0);
    }

    /// How strongly each rule fires for `inputs` (already clipped to the ranges), into
    /// `strengths`, one per rule.
    pub fn firing_strengths(&self, inputs: &[f64], scratch: &mut Scratch, strengths: &mut Vec<f64>) {
        self.fire(inputs, false, scratch);
        strengths.clear();
        strengths.resize(self.rules.len(), 0.0);
        for &(rule, strength) in &scratch.fired {
            strengths[rule] = strength;
        }
    }

    /// The crisp outputs for `inputs`, as [`Fis::evaluate`] gives them, into `outputs`,
    /// using `scratch` so that repeated evaluations allocate nothing.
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
        self.fire(inputs, true, scratch);
        outputs.clear();
        for output in 0..self.outputs.len() {
            outputs.push(self.defuzzify_output(output, scratch, resolution));
        }
        Ok(())
    }

    /// Fills the degree table for `inputs`, clipped to their ranges when `clip`, then fires
    /// the rules.
    fn fire(&self, inputs: &[f64], clip: bool, scratch: &mut Scratch) {
        let degrees = &mut scratch.degrees;
        degrees.clear();
        for (input, &x) in self.inputs.iter().zip(inputs) {
            let x = if clip {
                x.clamp(input.range[0], input.range[1])
            } else {
                x
            };
            degrees.extend(self.input_terms[input.terms.clone()].iter().map(|m| m.degree(x)));
        }
        self.fire_rules(scratch);
    }

    /// From the input terms' degrees in `scratch.degrees`, the rules' strengths into
    /// `scratch.fired`, for every rule but the AND rules with an antecedent at zero (under
    /// min or product, that decides them: 0).
    fn fire_rules(&self, scratch: &mut Scratch) {
        let Scratch {
            degrees,
            candidates,
            fired,
            ..
        } = scratch;
        if self.complements {
            let terms = degrees.len();
            for k in 0..terms {
                degrees.push(1.0 - degrees[k]);
            }
        }
        candidates.clear();
        candidates.extend_from_slice(&self.all_rules);
        for (&degree, rules) in degrees.iter().zip(self.and_rules_of_degree.chunks_exact(self.words)) {
            if degree == 0.0 {
                for (candidate, &rule) in candidates.iter_mut().zip(rules) {
                    *candidate &= !rule;
                }
            }
        }
        fired.clear();
        for (word, &set) in candidates.iter().enumerate() {
            let mut set = set;
            while set != 0 {
                let r = word * WORD_BITS + set.trailing_zeros() as usize;
                set &= set - 1;
                let rule = &self.rules[r];
                let combined = match &self.antecedent_degrees[rule.antecedents.clone()] {
                    // A rule of only don't-cares has no antecedent to fail.
                    [] => 1.0,
                    [first, rest @ ..] => {
                        let mut combined = degrees[*first];
                        let rest = rest.iter().map(|&d| degrees[d]);
                        match (rule.connection, self.and_method, self.or_method) {
                            (Connection::And, AndMethod::Min, _) => rest.for_each(|d| combined = combined.min(d)),
                            (Connection::And, AndMethod::Prod, _) => rest.for_each(|d| combined *= d),
                            (Connection::Or, _, OrMethod::Max) => rest.for_each(|d| combined = combined.max(d)),
                            (Connection::Or, _, OrMethod::ProbOr) => {
                                rest.for_each(|d| combined = combined + d - combined * d)
                            }
                        }
                        combined
                    }
                };
                fired.push((r, combined * rule.weight));
            }
        }
    }

    fn defuzzify_output(&self, output: usize, scratch: &mut Scratch, resolution: Resolution) -> f64 {
        let variable = &self.outputs[output];
        let Scratch {
            fired,
            strongest,
            parts,
            buffers,
            ..
        } = scratch;
        let outputs = self.outputs.len();
        let consequents = fired.iter().filter_map(|&(rule, strength)| {
            let term = self.consequents[rule * outputs + output];
            (term != 0 && strength > 0.0).then_some((term, strength))
        });
        parts.clear();
        if self.aggregation == Aggregation::Max {
            // Under max, one consequent fired twice counts once, at the larger strength.
            let terms = variable.terms.len();
            strongest.clear();
            strongest.resize(if self.negated_consequents { 2 * terms } else { terms }, 0.0);
            for (term, strength) in consequents {
                let slot = term.unsigned_abs() as usize - 1 + if term < 0 { terms } else { 0 };
                strongest[slot] = strongest[slot].max(strength);
            }
            let (plain, negated) = strongest.split_at(terms);
            for (negated, strongest) in [(false, plain), (true, negated)] {
                parts.extend(
                    strongest
                        .iter()
                        .enumerate()
                        .filter(|(_, s)| **s > 0.0)
                        .map(|(term, &strength)| Part {
                            term,
                            negated,
                            strength,
                        }),
                );
            }
        } else {
            parts.extend(consequents.map(|(term, strength)| Part {
                term: term.unsigned_abs() as usize - 1,
                negated: term < 0,
                strength,
            }));
        }
        let aggregate = Aggregate {
            range: variable.range,
            implication: self.implication,
            aggregation: self.aggregation,
            terms: &variable.terms,
            parts,
        };
        aggregate
            .defuzzify(self.defuzzification, resolution, buffers)
            .unwrap_or(0.5 * (variable.range[0] + variable.range[1]))
    }
}
