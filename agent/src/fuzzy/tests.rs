//! Hand-computed cases.

use super::*;
use super::{fis_file, reference};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn triangle(a: f64, b: f64, c: f64) -> Membership {
    Membership::Triangle { a, b, c }
}

fn term(name: &str, membership: Membership) -> Term {
    Term {
        name: name.into(),
        membership,
    }
}

fn rule(antecedent: &[i32], consequent: i32, weight: f64, connection: Connection) -> Rule {
    Rule {
        antecedent: antecedent.to_vec(),
        consequent: vec![consequent],
        weight,
        connection,
    }
}

/// One input "x" on [0, 10] with Low [0 0 10] and High [0 10 10]; one output "y" on [0, 10]
/// with Small [0 0 10] and Big [0 10 10]; Low -> Small, High -> Big.
fn simple() -> Fis {
    Fis {
        name: "simple".into(),
        and_method: AndMethod::Min,
        or_method: OrMethod::Max,
        implication: Implication::Min,
        aggregation: Aggregation::Max,
        defuzzification: Defuzzification::Centroid,
        inputs: vec![Variable {
            name: "x".into(),
            range: [0.0, 10.0],
            terms: vec![
                term("Low", triangle(0.0, 0.0, 10.0)),
                term("High", triangle(0.0, 10.0, 10.0)),
            ],
        }],
        outputs: vec![Variable {
            name: "y".into(),
            range: [0.0, 10.0],
            terms: vec![
                term("Small", triangle(0.0, 0.0, 10.0)),
                term("Big", triangle(0.0, 10.0, 10.0)),
            ],
        }],
        rules: vec![rule(&[1], 1, 1.0, Connection::And), rule(&[2], 2, 1.0, Connection::And)],
    }
}

fn evaluate(fis: &Fis, inputs: &[f64]) -> f64 {
    fis.evaluate(inputs, Resolution::Exact).unwrap()[0]
}

#[test]
fn single_rule_centroid_by_hand() {
    // x = 10: only High fires, fully: the aggregate is the triangle [0 10 10], centroid 20/3.
    assert!((evaluate(&simple(), &[10.0]) - 20.0 / 3.0).abs() < 1e-12);
    // x = 0: only Low, triangle [0 0 10], centroid 10/3.
    assert!((evaluate(&simple(), &[0.0]) - 10.0 / 3.0).abs() < 1e-12);
}

#[test]
fn symmetric_mix_is_the_middle() {
    assert!((evaluate(&simple(), &[5.0]) - 5.0).abs() < 1e-12);
}

#[test]
fn clipped_triangle_centroid_by_hand() {
    // x = 7.5: Low fires 0.25, High 0.75. Aggregate: max(min(0.25, 1 - y/10), min(0.75, y/10)).
    // Pieces: 0.25 flat on [0, 2.5], rising y/10 on [2.5, 7.5], 0.75 flat on [7.5, 10].
    let area = 2.5 * 0.25 + 5.0 * (0.25 + 0.75) / 2.0 + 2.5 * 0.75;
    let moment = 0.25 * 2.5 * 1.25 + (7.5f64.powi(3) - 2.5f64.powi(3)) / 30.0 + 0.75 * 2.5 * 8.75;
    assert!((evaluate(&simple(), &[7.5]) - moment / area).abs() < 1e-12);
}

#[test]
fn matlab_sampling_matches_a_hand_sum() {
    let fis = simple();
    let sampled = fis.evaluate(&[7.5], Resolution::Samples(101)).unwrap()[0];
    let (mut sum, mut moment) = (0.0, 0.0);
    for i in 0..101 {
        let y = i as f64 / 10.0;
        let mu: f64 = (0.25f64.min(1.0 - y / 10.0)).max(0.75f64.min(y / 10.0));
        sum += mu;
        moment += y * mu;
    }
    assert!((sampled - moment / sum).abs() < 1e-12);
    // ... and the exact centroid is close to it, not equal.
    let exact = evaluate(&fis, &[7.5]);
    assert!((sampled - exact).abs() < 0.05 && sampled != exact);
}

#[test]
fn inputs_are_clipped_to_their_range() {
    assert_eq!(evaluate(&simple(), &[42.0]), evaluate(&simple(), &[10.0]));
    assert_eq!(evaluate(&simple(), &[-3.0]), evaluate(&simple(), &[0.0]));
}

#[test]
fn no_rule_fired_gives_the_middle_of_the_range() {
    let mut fis = simple();
    fis.outputs[0].range = [0.0, 4.0];
    // Only one rule, for a term that is zero at this input.
    fis.rules = vec![rule(&[2], 2, 1.0, Connection::And)];
    assert_eq!(evaluate(&fis, &[0.0]), 2.0);
}

#[test]
fn weights_not_and_dont_care() {
    let mut fis = simple();
    // NOT Low -> Big, weight 0.5; a rule with only don't-cares fires fully.
    fis.rules = vec![rule(&[-1], 2, 0.5, Connection::And)];
    let mut strengths = Vec::new();
    fis.firing_strengths(&[2.0], &mut strengths);
    assert!((strengths[0] - 0.5 * 0.2).abs() < 1e-15);
    fis.rules = vec![rule(&[0], 1, 0.3, Connection::And)];
    fis.firing_strengths(&[2.0], &mut strengths);
    assert_eq!(strengths, vec![0.3]);
}

#[test]
fn and_or_rules() {
    let mut fis = simple();
    fis.inputs.push(fis.inputs[0].clone());
    fis.rules = vec![
        rule(&[1, 2], 1, 1.0, Connection::And),
        rule(&[1, 2], 1, 1.0, Connection::Or),
    ];
    let mut strengths = Vec::new();
    fis.firing_strengths(&[2.0, 3.0], &mut strengths);
    // Low(2) = 0.8, High(3) = 0.3.
    assert!((strengths[0] - 0.3).abs() < 1e-15 && (strengths[1] - 0.8).abs() < 1e-15);
}

#[test]
fn other_defuzzifications_by_hand() {
    let mut fis = simple();
    // x = 10: the aggregate is y/10 on [0, 10], peak at 10.
    for (method, expected) in [
        (Defuzzification::Bisector, 50f64.sqrt()),
        (Defuzzification::MeanOfMaximum, 10.0),
        (Defuzzification::SmallestOfMaximum, 10.0),
        (Defuzzification::LargestOfMaximum, 10.0),
    ] {
        fis.defuzzification = method;
        assert!((evaluate(&fis, &[10.0]) - expected).abs() < 1e-9, "{method:?}");
    }
    // x = 7.5: plateau 0.75 on [7.5, 10].
    fis.defuzzification = Defuzzification::MeanOfMaximum;
    assert!((evaluate(&fis, &[7.5]) - 8.75).abs() < 1e-9);
    fis.defuzzification = Defuzzification::SmallestOfMaximum;
    assert!((evaluate(&fis, &[7.5]) - 7.5).abs() < 1e-9);
}

#[test]
fn exact_centroid_agrees_with_a_fine_grid() {
    let fis = simple();
    for x in [0.3, 1.7, 4.2, 6.6, 9.1] {
        let exact = evaluate(&fis, &[x]);
        let fine = fis.evaluate(&[x], Resolution::Samples(200_001)).unwrap()[0];
        // A plain sum over samples is biased by O(step) at the ends of the range.
        assert!((exact - fine).abs() < 1e-4, "{x}: {exact} vs {fine}");
    }
}

#[test]
fn bad_inputs_are_errors() {
    assert!(matches!(
        simple().evaluate(&[], Resolution::Exact),
        Err(EvaluateError::InputCount { .. })
    ));
    assert!(matches!(
        simple().evaluate(&[f64::NAN], Resolution::Exact),
        Err(EvaluateError::NotFinite { .. })
    ));
}

/// Cut points that differ only by rounding made a sliver piece whose slope was 0/0.
#[test]
fn rounding_slivers_give_no_nan() {
    let fis = simple();
    for i in 0..=1000 {
        let x = i as f64 / 100.0;
        let y = evaluate(&fis, &[x]);
        assert!(y.is_finite() && (0.0..=10.0).contains(&y), "{x}: {y}");
        assert_ne!(y, 5.0 * f64::from(u8::from(x != 5.0)), "{x}: fell back to the middle");
    }
}

/// Whether `a` and `b` agree to 1e-9 of their size or of `scale`, whichever is larger.
fn agree(a: f64, b: f64, scale: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(scale)
}

/// The compiled engine against the one it replaced ([`super::reference`]), at 10,000 random
/// inputs per controller (some outside the ranges), exact and with MATLAB's 101 samples.
#[test]
fn compiled_controllers_agree_with_the_reference() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for text in [crate::controllers::FLC1, crate::controllers::FLC2] {
        let fis = fis_file::parse(text).unwrap();
        let compiled = CompiledFis::new(&fis);
        let (mut scratch, mut outputs, mut strengths) = (Scratch::default(), Vec::new(), Vec::new());
        let mut largest_difference: f64 = 0.0;
        for _ in 0..10_000 {
            let inputs: Vec<f64> = fis
                .inputs
                .iter()
                .map(|v| {
                    let [lo, hi] = v.range;
                    let widen = 0.1 * (hi - lo);
                    rng.random_range(lo - widen..hi + widen)
                })
                .collect();
            for resolution in [Resolution::Exact, Resolution::Samples(101)] {
                let expected = reference::evaluate(&fis, &inputs, resolution).unwrap();
                compiled
                    .evaluate_with(&inputs, resolution, &mut scratch, &mut outputs)
                    .unwrap();
                assert_eq!(outputs.len(), expected.len());
                for (&got, &want) in outputs.iter().zip(&expected) {
                    assert!(
                        agree(got, want, 1.0),
                        "{} {inputs:?} {resolution:?}: {got} vs {want}",
                        fis.name
                    );
                    largest_difference = largest_difference.max((got - want).abs());
                }
            }
            compiled.firing_strengths(&inputs, &mut scratch, &mut strengths);
            assert_eq!(strengths, reference::firing_strengths(&fis, &inputs), "{inputs:?}");
        }
        println!("{}: largest difference {largest_difference:e}", fis.name);
    }
}

/// A random variable of 1 to 4 terms of every kind, some triangles degenerate, some terms
/// reaching beyond the range.
fn random_variable(rng: &mut ChaCha8Rng) -> Variable {
    let lo = rng.random_range(-10.0..10.0);
    let span = rng.random_range(0.5..20.0);
    let terms = (0..rng.random_range(1..=4))
        .map(|k| {
            let mut p: Vec<f64> = (0..4)
                .map(|_| rng.random_range(lo - 0.3 * span..lo + 1.3 * span))
                .collect();
            p.sort_by(f64::total_cmp);
            if rng.random_bool(0.2) {
                p[1] = p[0];
            }
            if rng.random_bool(0.2) {
                p[2] = p[1];
            }
            let width = 0.05 * span + 0.3 * span * rng.random::<f64>();
            let membership = match rng.random_range(0..16) {
                0..=9 => Membership::Triangle {
                    a: p[0],
                    b: p[1],
                    c: p[2],
                },
                10..=12 => Membership::Trapezoid {
                    a: p[0],
                    b: p[1],
                    c: p[2],
                    d: p[3],
                },
                13 => Membership::Gaussian { sigma: width, c: p[1] },
                14 => Membership::Bell {
                    a: width,
                    b: rng.random_range(0.5..3.0),
                    c: p[1],
                },
                _ => Membership::Sigmoid {
                    a: rng.random_range(-5.0..5.0) / span,
                    c: p[1],
                },
            };
            term(&format!("t{k}"), membership)
        })
        .collect();
    Variable {
        name: "v".into(),
        range: [lo, lo + span],
        terms,
    }
}

/// A random term number of `variable` for a rule: mostly plain, some NOT, some don't care.
fn random_term(rng: &mut ChaCha8Rng, variable: &Variable) -> i32 {
    let n = variable.terms.len() as i32;
    match rng.random_range(0..6) {
        0 => 0,
        1 => -rng.random_range(1..=n),
        _ => rng.random_range(1..=n),
    }
}

/// A random system: 1 to 3 inputs, 1 or 2 outputs, 1 to 12 rules with NOT, don't cares, OR
/// and weights, random methods.
fn random_fis(rng: &mut ChaCha8Rng) -> Fis {
    let inputs: Vec<Variable> = (0..rng.random_range(1..=3)).map(|_| random_variable(rng)).collect();
    let outputs: Vec<Variable> = (0..rng.random_range(1..=2)).map(|_| random_variable(rng)).collect();
    let rules = (0..rng.random_range(1..=12))
        .map(|_| Rule {
            antecedent: inputs.iter().map(|v| random_term(rng, v)).collect(),
            consequent: outputs.iter().map(|v| random_term(rng, v)).collect(),
            weight: if rng.random_bool(0.5) { 1.0 } else { rng.random() },
            connection: if rng.random_bool(0.7) {
                Connection::And
            } else {
                Connection::Or
            },
        })
        .collect();
    Fis {
        name: "random".into(),
        and_method: [AndMethod::Min, AndMethod::Prod][rng.random_range(0..2)],
        or_method: [OrMethod::Max, OrMethod::ProbOr][rng.random_range(0..2)],
        implication: [Implication::Min, Implication::Prod][rng.random_range(0..2)],
        // ProbOr, like curved terms, takes the slow fine grid: fewer of them.
        aggregation: [
            Aggregation::Max,
            Aggregation::Max,
            Aggregation::Sum,
            Aggregation::Sum,
            Aggregation::ProbOr,
        ][rng.random_range(0..5)],
        defuzzification: [
            Defuzzification::Centroid,
            Defuzzification::Bisector,
            Defuzzification::MeanOfMaximum,
            Defuzzification::SmallestOfMaximum,
            Defuzzification::LargestOfMaximum,
        ][rng.random_range(0..5)],
        inputs,
        outputs,
        rules,
    }
}

/// The compiled engine against the reference on random systems of every kind.
#[test]
fn compiled_random_systems_agree_with_the_reference() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut compared = 0;
    for _ in 0..150 {
        let fis = random_fis(&mut rng);
        let compiled = CompiledFis::new(&fis);
        let (mut scratch, mut outputs, mut strengths) = (Scratch::default(), Vec::new(), Vec::new());
        for _ in 0..6 {
            let inputs: Vec<f64> = fis
                .inputs
                .iter()
                .map(|v| rng.random_range(v.range[0] - 1.0..v.range[1] + 1.0))
                .collect();
            for resolution in [Resolution::Exact, Resolution::Samples(101), Resolution::Samples(7)] {
                let expected = reference::evaluate(&fis, &inputs, resolution).unwrap();
                compiled
                    .evaluate_with(&inputs, resolution, &mut scratch, &mut outputs)
                    .unwrap();
                for ((&got, &want), variable) in outputs.iter().zip(&expected).zip(&fis.outputs) {
                    let scale = variable.range[1] - variable.range[0];
                    assert!(
                        agree(got, want, scale),
                        "{fis:?}\n{inputs:?} {resolution:?}: {got} vs {want}"
                    );
                    compared += 1;
                }
            }
            compiled.firing_strengths(&inputs, &mut scratch, &mut strengths);
            assert_eq!(
                strengths,
                reference::firing_strengths(&fis, &inputs),
                "{fis:?}\n{inputs:?}"
            );
        }
    }
    assert!(compared > 3000, "{compared}");
}
