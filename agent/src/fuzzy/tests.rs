//! Hand-computed cases.

use super::*;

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
            terms: vec![term("Low", triangle(0.0, 0.0, 10.0)), term("High", triangle(0.0, 10.0, 10.0))],
        }],
        outputs: vec![Variable {
            name: "y".into(),
            range: [0.0, 10.0],
            terms: vec![term("Small", triangle(0.0, 0.0, 10.0)), term("Big", triangle(0.0, 10.0, 10.0))],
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
    fis.rules = vec![rule(&[1, 2], 1, 1.0, Connection::And), rule(&[1, 2], 1, 1.0, Connection::Or)];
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
    assert!(matches!(simple().evaluate(&[], Resolution::Exact), Err(EvaluateError::InputCount { .. })));
    assert!(matches!(simple().evaluate(&[f64::NAN], Resolution::Exact), Err(EvaluateError::NotFinite { .. })));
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
