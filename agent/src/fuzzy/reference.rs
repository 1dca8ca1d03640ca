//! The engine as it was before [`super::CompiledFis`]: every rule fired from its vector of
//! term numbers, the aggregate built as a generic polyline union. Kept, for tests only, as
//! the reference the compiled engine must agree with.

use super::defuzzify::{Defuzzification, Resolution};
use super::membership::Membership;
use super::system::{Aggregation, AndMethod, Connection, EvaluateError, Fis, Implication, OrMethod, Term};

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

/// How strongly each rule fires for `inputs` (already clipped to the ranges).
pub fn firing_strengths(fis: &Fis, inputs: &[f64]) -> Vec<f64> {
    let mut scratch = Scratch::default();
    fire(fis, inputs, &mut scratch);
    scratch.strengths
}

/// The crisp outputs for `inputs`, as `Fis::evaluate` gave them.
pub fn evaluate(fis: &Fis, inputs: &[f64], resolution: Resolution) -> Result<Vec<f64>, EvaluateError> {
    if inputs.len() != fis.inputs.len() {
        return Err(EvaluateError::InputCount {
            expected: fis.inputs.len(),
            found: inputs.len(),
        });
    }
    if let Some(input) = inputs.iter().position(|x| !x.is_finite()) {
        return Err(EvaluateError::NotFinite { input });
    }
    let clipped: Vec<f64> = inputs
        .iter()
        .zip(&fis.inputs)
        .map(|(&x, variable)| x.clamp(variable.range[0], variable.range[1]))
        .collect();
    let mut scratch = Scratch::default();
    fire(fis, &clipped, &mut scratch);
    Ok((0..fis.outputs.len())
        .map(|output| defuzzify_output(fis, output, &mut scratch, resolution))
        .collect())
}

#[derive(Default)]
struct Scratch {
    offsets: Vec<usize>,
    degrees: Vec<f64>,
    strengths: Vec<f64>,
    buffers: Buffers,
}

fn fire(fis: &Fis, inputs: &[f64], scratch: &mut Scratch) {
    // Every term's degree once, then the rules only look them up.
    let Scratch {
        offsets,
        degrees,
        strengths,
        ..
    } = scratch;
    offsets.clear();
    degrees.clear();
    for (variable, &x) in fis.inputs.iter().zip(inputs) {
        offsets.push(degrees.len());
        degrees.extend(variable.terms.iter().map(|term| term.membership.degree(x)));
    }
    strengths.clear();
    for rule in &fis.rules {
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
                (Some(c), Connection::And) => and(fis.and_method, c, degree),
                (Some(c), Connection::Or) => or(fis.or_method, c, degree),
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

fn defuzzify_output(fis: &Fis, output: usize, scratch: &mut Scratch, resolution: Resolution) -> f64 {
    let variable = &fis.outputs[output];
    let Scratch { strengths, buffers, .. } = scratch;
    let mut aggregate = Aggregate::new(
        variable.range,
        fis.implication,
        fis.aggregation,
        &variable.terms,
        buffers,
    );
    for (rule, &strength) in fis.rules.iter().zip(strengths.iter()) {
        let term = rule.consequent[output];
        if term == 0 || strength <= 0.0 {
            continue;
        }
        aggregate.add(term.unsigned_abs() as usize - 1, term < 0, strength);
    }
    aggregate
        .defuzzify(fis.defuzzification, resolution)
        .unwrap_or(0.5 * (variable.range[0] + variable.range[1]))
}

/// Points of the fine grid used for curved aggregates.
const CURVED_SAMPLES: usize = 10_001;

/// Space reused from one evaluation to the next, so that evaluating allocates nothing once
/// it has grown.
#[derive(Clone, Debug, Default)]
struct Buffers {
    /// (term index, negated, strength).
    parts: Vec<(usize, bool, f64)>,
    polylines: Vec<Vec<(f64, f64)>>,
    cuts: Vec<f64>,
    pieces: Vec<Piece>,
    ends: Vec<(f64, f64)>,
    splits: Vec<f64>,
}

/// The consequents of the rules that fired for one output.
struct Aggregate<'a> {
    range: [f64; 2],
    implication: Implication,
    aggregation: Aggregation,
    terms: &'a [Term],
    buffers: &'a mut Buffers,
}

/// A linear piece of the aggregate: from (x0, y0) to (x1, y1).
#[derive(Clone, Copy, Debug)]
struct Piece {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl<'a> Aggregate<'a> {
    /// An empty aggregate over `range` of the output whose terms are `terms`.
    fn new(
        range: [f64; 2],
        implication: Implication,
        aggregation: Aggregation,
        terms: &'a [Term],
        buffers: &'a mut Buffers,
    ) -> Self {
        buffers.parts.clear();
        Self {
            range,
            implication,
            aggregation,
            terms,
            buffers,
        }
    }

    /// Adds a rule's consequent, term `term` (0-based; `negated` for NOT), fired at `strength`.
    fn add(&mut self, term: usize, negated: bool, strength: f64) {
        if self.aggregation == Aggregation::Max {
            // Under max, one consequent fired twice counts once, at the larger strength.
            if let Some(part) = self
                .buffers
                .parts
                .iter_mut()
                .find(|(t, n, _)| *t == term && *n == negated)
            {
                part.2 = part.2.max(strength);
                return;
            }
        }
        self.buffers.parts.push((term, negated, strength));
    }

    fn implied(&self, part: (usize, bool, f64), x: f64) -> f64 {
        let (term, negated, strength) = part;
        let mut degree = self.terms[term].membership.degree(x);
        if negated {
            degree = 1.0 - degree;
        }
        match self.implication {
            Implication::Min => degree.min(strength),
            Implication::Prod => degree * strength,
        }
    }

    /// The aggregate's value at `x`.
    fn value(&self, x: f64) -> f64 {
        let mut total: f64 = 0.0;
        for &part in &self.buffers.parts {
            let y = self.implied(part, x);
            total = match self.aggregation {
                Aggregation::Max => total.max(y),
                Aggregation::Sum => total + y,
                Aggregation::ProbOr => total + y - total * y,
            };
        }
        total
    }

    /// The crisp value, or `None` when the aggregate has no area (no rule fired).
    fn defuzzify(&mut self, method: Defuzzification, resolution: Resolution) -> Option<f64> {
        if self.buffers.parts.is_empty() {
            return None;
        }
        let piecewise_linear = self.aggregation != Aggregation::ProbOr
            && self
                .buffers
                .parts
                .iter()
                .all(|&(t, _, _)| self.terms[t].membership.corners().is_some());
        match resolution {
            Resolution::Samples(n) => self.sampled(method, n.max(2)),
            Resolution::Exact if piecewise_linear => {
                self.pieces();
                exact(&self.buffers.pieces, method)
            }
            Resolution::Exact => {
                // Curved: integrate the fine grid as piecewise linear.
                let [lo, hi] = self.range;
                let step = (hi - lo) / (CURVED_SAMPLES - 1) as f64;
                let mut pieces = std::mem::take(&mut self.buffers.pieces);
                pieces.clear();
                pieces.extend((0..CURVED_SAMPLES - 1).map(|i| {
                    let x0 = lo + step * i as f64;
                    let x1 = if i + 2 == CURVED_SAMPLES { hi } else { x0 + step };
                    Piece {
                        x0,
                        x1,
                        y0: self.value(x0),
                        y1: self.value(x1),
                    }
                }));
                let result = exact(&pieces, method);
                self.buffers.pieces = pieces;
                result
            }
        }
    }

    /// Fills `buffers.pieces` with the aggregate as linear pieces over the range: each
    /// consequent as the polyline it is after NOT and implication, then their upper envelope
    /// (max: split where two cross) or their sum.
    fn pieces(&mut self) {
        let [lo, hi] = self.range;
        let Buffers {
            parts,
            polylines,
            cuts,
            pieces,
            ends,
            splits,
        } = &mut *self.buffers;
        if polylines.len() < parts.len() {
            polylines.resize_with(parts.len(), Vec::new);
        }
        for (&(term, negated, strength), points) in parts.iter().zip(polylines.iter_mut()) {
            implied_polyline(
                &self.terms[term].membership,
                negated,
                strength,
                self.implication,
                points,
            );
        }
        let polylines = &polylines[..parts.len()];
        cuts.clear();
        cuts.extend([lo, hi]);
        for points in polylines {
            cuts.extend(points.iter().map(|p| p.0).filter(|&x| x > lo && x < hi));
        }
        sort_dedup(cuts);

        pieces.clear();
        for window in cuts.windows(2) {
            let (x0, x1) = (window[0], window[1]);
            if !(x1 > x0) {
                continue;
            }
            // Every polyline is linear on (x0, x1): its one-sided values at the ends.
            ends.clear();
            ends.extend(polylines.iter().map(|points| on(points, x0, x1)));
            let aggregation = self.aggregation;
            let ends = &*ends;
            let combine = |t: f64| {
                let u = (t - x0) / (x1 - x0);
                let values = ends.iter().map(|&(y0, y1)| y0 + (y1 - y0) * u);
                match aggregation {
                    Aggregation::Sum => values.sum(),
                    _ => values.fold(0.0, f64::max),
                }
            };
            splits.clear();
            splits.push(x0);
            if aggregation == Aggregation::Max {
                for (i, a) in ends.iter().enumerate() {
                    for b in &ends[i + 1..] {
                        let (d0, d1) = (a.0 - b.0, a.1 - b.1);
                        if d0 * d1 < 0.0 {
                            splits.push(x0 + (x1 - x0) * d0 / (d0 - d1));
                        }
                    }
                }
                splits.sort_by(f64::total_cmp);
            }
            splits.push(x1);
            for pair in splits.windows(2) {
                if pair[1] > pair[0] {
                    // Between splits the envelope is one line; `ends` are one-sided limits, so
                    // reading the lines at the ends is exact even where a polyline jumps.
                    pieces.push(Piece {
                        x0: pair[0],
                        x1: pair[1],
                        y0: combine(pair[0]),
                        y1: combine(pair[1]),
                    });
                }
            }
        }
    }

    fn sampled(&self, method: Defuzzification, n: usize) -> Option<f64> {
        let [lo, hi] = self.range;
        let xs: Vec<f64> = (0..n)
            .map(|i| {
                if i + 1 == n {
                    hi
                } else {
                    lo + (hi - lo) * i as f64 / (n - 1) as f64
                }
            })
            .collect();
        let ys: Vec<f64> = xs.iter().map(|&x| self.value(x)).collect();
        let total: f64 = ys.iter().sum();
        if total <= 0.0 {
            return None;
        }
        let peak = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let at_peak = || xs.iter().zip(&ys).filter(|(_, y)| **y == peak).map(|(x, _)| *x);
        Some(match method {
            Defuzzification::Centroid => xs.iter().zip(&ys).map(|(x, y)| x * y).sum::<f64>() / total,
            Defuzzification::Bisector => {
                let mut running = 0.0;
                let mut chosen = hi;
                for (x, y) in xs.iter().zip(&ys) {
                    running += y;
                    if running >= total / 2.0 {
                        chosen = *x;
                        break;
                    }
                }
                chosen
            }
            Defuzzification::MeanOfMaximum => {
                let (sum, count) = at_peak().fold((0.0, 0usize), |(s, c), x| (s + x, c + 1));
                sum / count as f64
            }
            Defuzzification::SmallestOfMaximum => at_peak().min_by(|a, b| a.abs().total_cmp(&b.abs()))?,
            Defuzzification::LargestOfMaximum => at_peak().max_by(|a, b| a.abs().total_cmp(&b.abs()))?,
        })
    }
}

fn sort_dedup(values: &mut Vec<f64>) {
    values.sort_by(f64::total_cmp);
    values.dedup();
}

/// Writes into `points` the vertices (in order of x; two may share an x, for a jump) of a
/// triangle or trapezoid after NOT (`negated`) and implication at `strength`. The polyline is
/// constant beyond its first and last vertex.
fn implied_polyline(
    membership: &Membership,
    negated: bool,
    strength: f64,
    implication: Implication,
    points: &mut Vec<(f64, f64)>,
) {
    points.clear();
    let corners: [(f64, f64); 4];
    let base: &[(f64, f64)] = match *membership {
        Membership::Triangle { a, b, c } => {
            corners = [(a, 0.0), (b, 1.0), (c, 0.0), (0.0, 0.0)];
            &corners[..3]
        }
        Membership::Trapezoid { a, b, c, d } => {
            corners = [(a, 0.0), (b, 1.0), (c, 1.0), (d, 0.0)];
            &corners[..]
        }
        // Only piecewise-linear functions come here.
        _ => {
            corners = [(0.0, 0.0); 4];
            &corners[..1]
        }
    };
    let value = |y: f64| {
        let y = if negated { 1.0 - y } else { y };
        match implication {
            Implication::Prod => y * strength,
            Implication::Min => y,
        }
    };
    for (i, &(x, y)) in base.iter().enumerate() {
        let y = value(y);
        if implication == Implication::Min {
            // The point where the function crosses the clip level, then the clipped vertex.
            if i > 0 {
                let (px, py) = (base[i - 1].0, value(base[i - 1].1));
                if (py - strength) * (y - strength) < 0.0 {
                    points.push((px + (x - px) * (strength - py) / (y - py), strength));
                }
            }
            points.push((x, y.min(strength)));
        } else {
            points.push((x, y));
        }
    }
}

/// The values of a polyline at the ends of (x0, x1), on which it is linear (its vertices are
/// among the cuts): one-sided, so a jump at an end does not leak in.
fn on(points: &[(f64, f64)], x0: f64, x1: f64) -> (f64, f64) {
    let first = points[0];
    let last = points[points.len() - 1];
    if x1 <= first.0 {
        return (first.1, first.1);
    }
    if x0 >= last.0 {
        return (last.1, last.1);
    }
    // The segment that spans the interval.
    match points
        .windows(2)
        .find(|w| w[0].0 <= x0 && w[1].0 >= x1 && w[1].0 > w[0].0)
    {
        Some(w) => {
            let ((xa, ya), (xb, yb)) = (w[0], w[1]);
            let at = |x: f64| ya + (yb - ya) * (x - xa) / (xb - xa);
            (at(x0), at(x1))
        }
        // Cannot happen when the cuts hold every vertex; stay finite anyway.
        None => (first.1, last.1),
    }
}

/// Defuzzifies a piecewise-linear aggregate exactly.
fn exact(pieces: &[Piece], method: Defuzzification) -> Option<f64> {
    let area: f64 = pieces.iter().map(|p| (p.x1 - p.x0) * (p.y0 + p.y1) / 2.0).sum();
    if !(area > 0.0) {
        return None;
    }
    match method {
        Defuzzification::Centroid => {
            let moment: f64 = pieces
                .iter()
                .map(|p| (p.x1 - p.x0) / 6.0 * (p.x0 * (2.0 * p.y0 + p.y1) + p.x1 * (p.y0 + 2.0 * p.y1)))
                .sum();
            Some(moment / area)
        }
        Defuzzification::Bisector => {
            let mut remaining = area / 2.0;
            for p in pieces {
                let piece_area = (p.x1 - p.x0) * (p.y0 + p.y1) / 2.0;
                if piece_area < remaining {
                    remaining -= piece_area;
                    continue;
                }
                // Solve y0 u + m u² / 2 = remaining for u in [0, x1 - x0], in the form that
                // stays accurate as m goes to 0 ((-y0 + sqrt(...)) / m cancels there).
                let m = (p.y1 - p.y0) / (p.x1 - p.x0);
                let discriminant = (p.y0 * p.y0 + 2.0 * m * remaining).max(0.0);
                let u = 2.0 * remaining / (p.y0 + discriminant.sqrt());
                return Some((p.x0 + u).clamp(p.x0, p.x1));
            }
            pieces.last().map(|p| p.x1)
        }
        _ => {
            let peak = pieces.iter().map(|p| p.y0.max(p.y1)).fold(f64::NEG_INFINITY, f64::max);
            let tolerance = peak * 1e-12;
            let is_peak = |y: f64| (y - peak).abs() <= tolerance;
            // The set where the peak is reached: plateaus and single points.
            let plateaus: Vec<(f64, f64)> = pieces
                .iter()
                .filter(|p| is_peak(p.y0) && is_peak(p.y1))
                .map(|p| (p.x0, p.x1))
                .collect();
            let mut points: Vec<f64> = pieces
                .iter()
                .flat_map(|p| [(p.x0, p.y0), (p.x1, p.y1)])
                .filter(|&(_, y)| is_peak(y))
                .map(|(x, _)| x)
                .collect();
            sort_dedup(&mut points);
            Some(match method {
                Defuzzification::MeanOfMaximum => {
                    let length: f64 = plateaus.iter().map(|(a, b)| b - a).sum();
                    if length > 0.0 {
                        plateaus.iter().map(|(a, b)| (b - a) * (a + b) / 2.0).sum::<f64>() / length
                    } else {
                        points.iter().sum::<f64>() / points.len() as f64
                    }
                }
                Defuzzification::SmallestOfMaximum => {
                    if plateaus.iter().any(|&(a, b)| a <= 0.0 && 0.0 <= b) {
                        0.0
                    } else {
                        points.iter().copied().min_by(|a, b| a.abs().total_cmp(&b.abs()))?
                    }
                }
                _ => points.iter().copied().max_by(|a, b| a.abs().total_cmp(&b.abs()))?,
            })
        }
    }
}
