//! Tuning ORCA-FL's controllers by a genetic algorithm, the paper's proposal ("a population
//! size (i.e. 200) and a maximum generation size (i.e. 25)"): the genes of a controller are its
//! membership functions' parameters (inputs and output) and its rules' consequents. Pure: the
//! caller runs the swarm to give each genome its cost; this module only makes genomes, turns
//! them into [`Fis`]es and breeds the next generation from the costs, deterministically for a
//! random number generator.
//!
//! Scaling an input is moving all its membership functions together, so the genes cover the
//! input scalings too (within the input's range, to which inputs are clipped).

use rand::Rng;
use rand::seq::IndexedRandom;
use serde::{Deserialize, Serialize};

use crate::fuzzy::{Fis, Membership};

/// The genes of one controller: every tunable membership parameter, as a share of its
/// variable's range (0 at the low end, 1 at the high one), and every rule's consequent term.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Genes {
    /// Triangle and trapezoid corners and Gaussian centres and widths, variable by variable
    /// (inputs, then the output), term by term.
    pub parameters: Vec<f64>,
    /// Each rule's output term, 1-based.
    pub consequents: Vec<i32>,
}

/// FLC1's and FLC2's genes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Genome {
    /// FLC1 (responsibility).
    pub flc1: Genes,
    /// FLC2 (predicted velocity).
    pub flc2: Genes,
}

/// Why a controller cannot be tuned.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum TemplateError {
    /// A membership function is of a kind the genes do not cover.
    #[error("{controller}: term '{term}' of '{variable}' is {kind}; only trimf, trapmf and gaussmf are tuned")]
    Kind {
        /// Which controller.
        controller: String,
        /// Its variable.
        variable: String,
        /// The term.
        term: String,
        /// Its MATLAB type.
        kind: &'static str,
    },
    /// A controller has no rules, or one with another number of outputs than one.
    #[error("{controller}: tuning needs rules with one output each")]
    Rules {
        /// Which controller.
        controller: String,
    },
    /// Genes do not fit the controller they are applied to (another template), or hold a
    /// value out of bounds.
    #[error(
        "{controller}: genes of {found} parameters and {found_rules} rules for {expected} and {expected_rules}, or out of bounds"
    )]
    Mismatch {
        /// Which controller.
        controller: String,
        /// The controller's parameters.
        expected: usize,
        /// The genes'.
        found: usize,
        /// The controller's rules.
        expected_rules: usize,
        /// The genes'.
        found_rules: usize,
    },
}

/// The smallest Gaussian width and the smallest gap kept between corners, as shares of a range.
const NARROWEST: f64 = 1e-3;

/// The bounds of a parameter, as a share of its range: a whole range beyond either end, room
/// for a shoulder term's outer corner, which only shapes the slope inside the range (the
/// built-in FLC2's last output term reaches 1.83 of its range).
pub const LOWEST: f64 = -1.0;
/// See [`LOWEST`].
pub const HIGHEST: f64 = 2.0;

impl Genes {
    /// The genes of `fis` as it is.
    pub fn of(fis: &Fis) -> Result<Genes, TemplateError> {
        let mut parameters = Vec::new();
        for variable in fis.inputs.iter().chain(&fis.outputs) {
            let [low, high] = variable.range;
            let width = high - low;
            for term in &variable.terms {
                match term.membership {
                    Membership::Triangle { .. } | Membership::Trapezoid { .. } => {
                        parameters.extend(term.membership.params().iter().map(|p| (p - low) / width));
                    }
                    Membership::Gaussian { sigma, c } => parameters.extend([sigma / width, (c - low) / width]),
                    _ => {
                        return Err(TemplateError::Kind {
                            controller: fis.name.clone(),
                            variable: variable.name.clone(),
                            term: term.name.clone(),
                            kind: term.membership.matlab_name(),
                        });
                    }
                }
            }
        }
        if fis.rules.is_empty() || fis.rules.iter().any(|rule| rule.consequent.len() != 1) || fis.outputs.len() != 1 {
            return Err(TemplateError::Rules {
                controller: fis.name.clone(),
            });
        }
        let consequents = fis.rules.iter().map(|rule| rule.consequent[0]).collect();
        Ok(Genes {
            parameters,
            consequents,
        })
    }

    /// Whether these genes fit `template` and are all usable: as many as it has, every
    /// parameter a number within [`LOWEST`, `HIGHEST`], every consequent one of its output
    /// terms. Genes read from a file are checked so before they breed.
    pub fn check(&self, template: &Fis) -> Result<(), TemplateError> {
        let shape = Genes::of(template)?;
        let output_terms = template.outputs[0].terms.len() as i32;
        let fits = shape.parameters.len() == self.parameters.len() && shape.consequents.len() == self.consequents.len();
        let usable = self.parameters.iter().all(|p| (LOWEST..=HIGHEST).contains(p))
            && self.consequents.iter().all(|c| (1..=output_terms).contains(c));
        if fits && usable {
            return Ok(());
        }
        Err(TemplateError::Mismatch {
            controller: template.name.clone(),
            expected: shape.parameters.len(),
            found: self.parameters.len(),
            expected_rules: shape.consequents.len(),
            found_rules: self.consequents.len(),
        })
    }

    /// `template` with these genes: its membership functions moved (corners kept in order,
    /// widths positive) and its rules' consequents replaced.
    pub fn apply(&self, template: &Fis) -> Result<Fis, TemplateError> {
        let shape = Genes::of(template)?;
        if shape.parameters.len() != self.parameters.len() || shape.consequents.len() != self.consequents.len() {
            return Err(TemplateError::Mismatch {
                controller: template.name.clone(),
                expected: shape.parameters.len(),
                found: self.parameters.len(),
                expected_rules: shape.consequents.len(),
                found_rules: self.consequents.len(),
            });
        }
        let mut fis = template.clone();
        let mut genes = self.parameters.iter().copied();
        let output_terms = fis.outputs[0].terms.len() as i32;
        for variable in fis.inputs.iter_mut().chain(fis.outputs.iter_mut()) {
            let [low, high] = variable.range;
            let width = high - low;
            let position = |share: f64| low + share * width;
            for term in &mut variable.terms {
                let count = term.membership.params().len();
                let mut shares: Vec<f64> = genes.by_ref().take(count).collect();
                term.membership = match &term.membership {
                    Membership::Gaussian { .. } => Membership::Gaussian {
                        sigma: shares[0].abs().max(NARROWEST) * width,
                        c: position(shares[1]),
                    },
                    _ => {
                        shares.sort_by(f64::total_cmp);
                        // A triangle needs a < c and a trapezoid a < d: the outer corners apart.
                        let last = shares.len() - 1;
                        if shares[last] - shares[0] < NARROWEST {
                            shares[last] = shares[0] + NARROWEST;
                        }
                        let points: Vec<f64> = shares.into_iter().map(position).collect();
                        let kind = term.membership.matlab_name();
                        Membership::from_matlab(kind, &points).unwrap_or_else(|_| term.membership.clone())
                    }
                };
            }
        }
        for (rule, &consequent) in fis.rules.iter_mut().zip(&self.consequents) {
            rule.consequent[0] = consequent.clamp(1, output_terms);
        }
        Ok(fis)
    }
}

impl Genome {
    /// The genes of both controllers as they are.
    pub fn of(flc1: &Fis, flc2: &Fis) -> Result<Genome, TemplateError> {
        Ok(Genome {
            flc1: Genes::of(flc1)?,
            flc2: Genes::of(flc2)?,
        })
    }

    /// [`Genes::check`] of both.
    pub fn check(&self, flc1: &Fis, flc2: &Fis) -> Result<(), TemplateError> {
        self.flc1.check(flc1)?;
        self.flc2.check(flc2)
    }

    /// Both controllers with these genes.
    pub fn apply(&self, flc1: &Fis, flc2: &Fis) -> Result<(Fis, Fis), TemplateError> {
        Ok((self.flc1.apply(flc1)?, self.flc2.apply(flc2)?))
    }
}

/// How the genetic algorithm breeds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Breeding {
    /// Genomes per generation.
    pub population: usize,
    /// The best of a generation, carried into the next unchanged.
    pub elite: usize,
    /// Genomes drawn for each tournament; the cheapest is a parent.
    pub tournament: usize,
    /// The chance that two parents' genes are crossed rather than the first's copied.
    pub crossover: f64,
    /// The chance that a parameter moves.
    pub mutation: f64,
    /// How far (standard deviation, a share of the range).
    pub step: f64,
    /// The chance that a rule's consequent moves one term up or down.
    pub consequent_mutation: f64,
}

impl Default for Breeding {
    /// The paper's population (200); the rest a common real-coded GA's choices.
    fn default() -> Self {
        Self {
            population: 200,
            elite: 2,
            tournament: 3,
            crossover: 0.9,
            mutation: 0.1,
            step: 0.05,
            consequent_mutation: 0.05,
        }
    }
}

/// `genes` with each parameter moved with chance `mutation` by a normal step of `step`, and
/// each consequent moved by one term with chance `consequent_mutation`, kept in `1..=terms`.
fn mutate(genes: &mut Genes, breeding: &Breeding, output_terms: i32, rng: &mut impl Rng) {
    for parameter in &mut genes.parameters {
        if rng.random_bool(breeding.mutation) {
            *parameter = (*parameter + breeding.step * standard_normal(rng)).clamp(LOWEST, HIGHEST);
        }
    }
    for consequent in &mut genes.consequents {
        if rng.random_bool(breeding.consequent_mutation) {
            let moved = *consequent + if rng.random_bool(0.5) { 1 } else { -1 };
            *consequent = moved.clamp(1, output_terms);
        }
    }
}

/// A draw of the standard normal distribution (Box-Muller).
fn standard_normal(rng: &mut impl Rng) -> f64 {
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// Blend crossover (BLX-0.5) of the parameters, uniform crossover of the consequents.
fn cross(first: &Genes, second: &Genes, rng: &mut impl Rng) -> Genes {
    let parameters = first
        .parameters
        .iter()
        .zip(&second.parameters)
        .map(|(&a, &b)| {
            let (low, high) = (a.min(b), a.max(b));
            let spread = 0.5 * (high - low);
            rng.random_range(low - spread..=high + spread).clamp(LOWEST, HIGHEST)
        })
        .collect();
    let consequents = first
        .consequents
        .iter()
        .zip(&second.consequents)
        .map(|(&a, &b)| if rng.random_bool(0.5) { a } else { b })
        .collect();
    Genes {
        parameters,
        consequents,
    }
}

/// The output terms of each controller, which bound the consequents.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OutputTerms {
    /// FLC1's.
    pub flc1: i32,
    /// FLC2's.
    pub flc2: i32,
}

impl OutputTerms {
    /// Those of `flc1` and `flc2`.
    pub fn of(flc1: &Fis, flc2: &Fis) -> OutputTerms {
        let terms = |fis: &Fis| fis.outputs.first().map_or(1, |output| output.terms.len() as i32);
        OutputTerms {
            flc1: terms(flc1),
            flc2: terms(flc2),
        }
    }
}

/// Generation 0: `seed` itself (the hand-made controllers, so that the tuning can only keep or
/// better them) and `breeding.population - 1` mutants of it.
pub fn first_generation(seed: &Genome, breeding: &Breeding, terms: OutputTerms, rng: &mut impl Rng) -> Vec<Genome> {
    let wide = Breeding {
        mutation: 0.5,
        consequent_mutation: 0.2,
        ..*breeding
    };
    let mut population = vec![seed.clone()];
    while population.len() < breeding.population {
        let mut mutant = seed.clone();
        mutate(&mut mutant.flc1, &wide, terms.flc1, rng);
        mutate(&mut mutant.flc2, &wide, terms.flc2, rng);
        population.push(mutant);
    }
    population
}

/// The indices of `costs` from the cheapest; ties in order, NaN last.
pub fn ranking(costs: &[f64]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..costs.len()).collect();
    order.sort_by(|&a, &b| {
        let key = |i: usize| if costs[i].is_nan() { f64::INFINITY } else { costs[i] };
        key(a).total_cmp(&key(b)).then(a.cmp(&b))
    });
    order
}

/// The next generation from `population` and its `costs` (lower is better): the elite, then
/// children of tournament winners, crossed and mutated.
pub fn next_generation(
    population: &[Genome],
    costs: &[f64],
    breeding: &Breeding,
    terms: OutputTerms,
    rng: &mut impl Rng,
) -> Vec<Genome> {
    assert_eq!(population.len(), costs.len(), "a cost for every genome");
    let order = ranking(costs);
    let mut next: Vec<Genome> = order
        .iter()
        .take(breeding.elite.min(breeding.population))
        .map(|&i| population[i].clone())
        .collect();
    let indices: Vec<usize> = (0..population.len()).collect();
    let pick = |rng: &mut _| -> usize {
        let drawn: Vec<usize> = indices
            .choose_multiple(rng, breeding.tournament.clamp(1, population.len()))
            .copied()
            .collect();
        // The best-ranked of those drawn.
        *order
            .iter()
            .find(|i| drawn.contains(i))
            .expect("a drawn genome is ranked")
    };
    while next.len() < breeding.population {
        let (first, second) = (pick(rng), pick(rng));
        let mut child = if rng.random_bool(breeding.crossover) {
            Genome {
                flc1: cross(&population[first].flc1, &population[second].flc1, rng),
                flc2: cross(&population[first].flc2, &population[second].flc2, rng),
            }
        } else {
            population[first].clone()
        };
        mutate(&mut child.flc1, breeding, terms.flc1, rng);
        mutate(&mut child.flc2, breeding, terms.flc2, rng);
        next.push(child);
    }
    next
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controllers::{FLC1, FLC2};
    use crate::fuzzy::{Resolution, fis_file};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn controllers() -> (Fis, Fis) {
        (fis_file::parse(FLC1).unwrap(), fis_file::parse(FLC2).unwrap())
    }

    #[test]
    fn the_genes_of_a_controller_give_it_back() {
        let (flc1, flc2) = controllers();
        let genome = Genome::of(&flc1, &flc2).unwrap();
        // 4 + 4 input terms and 8 output terms of three corners, 3 terms of three: 19 x 3.
        assert_eq!(genome.flc1.parameters.len(), 19 * 3);
        assert_eq!(genome.flc1.consequents.len(), 48);
        let (back1, back2) = genome.apply(&flc1, &flc2).unwrap();
        for (back, original) in [(&back1, &flc1), (&back2, &flc2)] {
            for x in [0.0, 10.0, 50.0, 99.0] {
                let inputs = [x, x, x - 50.0];
                let a = back.evaluate(&inputs, Resolution::Exact).unwrap()[0];
                let b = original.evaluate(&inputs, Resolution::Exact).unwrap()[0];
                assert!((a - b).abs() < 1e-9, "{} at {inputs:?}: {a} against {b}", original.name);
            }
        }
    }

    #[test]
    fn any_genes_make_a_valid_controller() {
        let (flc1, flc2) = controllers();
        let seed = Genome::of(&flc1, &flc2).unwrap();
        let terms = OutputTerms::of(&flc1, &flc2);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let wild = Breeding {
            mutation: 1.0,
            step: 2.0,
            consequent_mutation: 1.0,
            population: 20,
            ..Breeding::default()
        };
        let population = first_generation(&seed, &wild, terms, &mut rng);
        let costs: Vec<f64> = (0..population.len()).map(|i| i as f64).collect();
        let children = next_generation(&population, &costs, &wild, terms, &mut rng);
        for genome in population.iter().chain(&children) {
            genome.check(&flc1, &flc2).unwrap();
            let (tuned1, tuned2) = genome.apply(&flc1, &flc2).unwrap();
            for tuned in [tuned1, tuned2] {
                // Written and read back as a .fis file, as the tuning hands it out.
                let text = fis_file::write(&tuned);
                let reread = fis_file::parse(&text).unwrap_or_else(|error| panic!("{error}\n{text}"));
                let output = reread.evaluate(&[20.0, 100.0, 0.0], Resolution::Exact).unwrap()[0];
                let [low, high] = reread.outputs[0].range;
                assert!(output >= low && output <= high, "{}: {output}", tuned.name);
            }
        }
    }

    #[test]
    fn genes_of_another_controller_or_out_of_bounds_are_refused() {
        let (flc1, flc2) = controllers();
        let genes = Genes::of(&flc2).unwrap();
        assert!(matches!(genes.apply(&flc1), Err(TemplateError::Mismatch { .. })));
        assert!(genes.check(&flc1).is_err());
        let mut genes = Genes::of(&flc1).unwrap();
        genes.check(&flc1).unwrap();
        for (index, bad) in [(0, f64::NAN), (3, 1e308), (5, -1.1)] {
            let mut wrong = genes.clone();
            wrong.parameters[index] = bad;
            assert!(wrong.check(&flc1).is_err(), "{bad} taken");
        }
        genes.consequents[7] = i32::MAX;
        assert!(genes.check(&flc1).is_err(), "a consequent past the terms taken");
    }

    #[test]
    fn breeding_is_deterministic_keeps_the_elite_and_improves_a_simple_cost() {
        let (flc1, flc2) = controllers();
        let seed = Genome::of(&flc1, &flc2).unwrap();
        let terms = OutputTerms::of(&flc1, &flc2);
        let breeding = Breeding {
            population: 30,
            ..Breeding::default()
        };
        // A cost the GA can see: the consequents' distance from all 1s.
        let cost = |genome: &Genome| genome.flc1.consequents.iter().map(|&c| f64::from(c - 1)).sum::<f64>();
        let evolve = |seed_value: u64| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed_value);
            let mut population = first_generation(&seed, &breeding, terms, &mut rng);
            let mut best = Vec::new();
            for _ in 0..15 {
                let costs: Vec<f64> = population.iter().map(cost).collect();
                best.push(costs.iter().copied().fold(f64::INFINITY, f64::min));
                population = next_generation(&population, &costs, &breeding, terms, &mut rng);
            }
            (population, best)
        };
        let (first, best) = evolve(9);
        assert_eq!(first, evolve(9).0, "the same seed bred another population");
        assert!(
            best.windows(2).all(|pair| pair[1] <= pair[0]),
            "the elite was lost: {best:?}"
        );
        assert!(best.last().unwrap() < &(best[0] * 0.8), "no progress: {best:?}");
    }

    #[test]
    fn ranking_puts_nan_last() {
        assert_eq!(ranking(&[2.0, f64::NAN, 1.0, 2.0]), [2, 0, 3, 1]);
    }
}
