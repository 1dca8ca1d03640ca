//! The aggregate of the rules' consequents and its defuzzification.
//!
//! With triangles and trapezoids, min or prod implication and max or sum aggregation, the
//! aggregate is piecewise linear. It is then cut at every corner, every point where a clipped
//! function meets its clip level and every crossing of two consequents, so that it is linear
//! between cuts, and integrated exactly: the centroid is exact, not sampled. MATLAB instead
//! samples the output range at 101 points; [`Resolution::Samples`] does the same, for
//! comparisons with MATLAB. Curved functions (and probor aggregation) are integrated on a
//! 10001-point grid.

use super::membership::Membership;
use super::system::{Aggregation, Implication};

/// Defuzzification methods (MATLAB's names).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Defuzzification {
    /// The centre of the area.
    Centroid,
    /// The point that halves the area.
    Bisector,
    /// The mean of the points where the aggregate is largest.
    MeanOfMaximum,
    /// Of the points where it is largest, the one of smallest magnitude (MATLAB's `som`).
    SmallestOfMaximum,
    /// Of the points where it is largest, the one of largest magnitude (MATLAB's `lom`).
    LargestOfMaximum,
}

impl Defuzzification {
    /// MATLAB's name.
    pub fn matlab_name(self) -> &'static str {
        match self {
            Defuzzification::Centroid => "centroid",
            Defuzzification::Bisector => "bisector",
            Defuzzification::MeanOfMaximum => "mom",
            Defuzzification::SmallestOfMaximum => "som",
            Defuzzification::LargestOfMaximum => "lom",
        }
    }

    /// From MATLAB's name.
    pub fn from_matlab(name: &str) -> Option<Self> {
        Some(match name {
            "centroid" => Defuzzification::Centroid,
            "bisector" => Defuzzification::Bisector,
            "mom" => Defuzzification::MeanOfMaximum,
            "som" => Defuzzification::SmallestOfMaximum,
            "lom" => Defuzzification::LargestOfMaximum,
            _ => return None,
        })
    }
}

/// How the aggregate is integrated.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Resolution {
    /// Exactly where it is piecewise linear (the default).
    #[default]
    Exact,
    /// On this many evenly spaced points of the output range, as MATLAB does with 101.
    Samples(usize),
}

/// Points of the fine grid used for curved aggregates.
const CURVED_SAMPLES: usize = 10_001;

/// Space reused from one evaluation to the next, so that evaluating allocates nothing once
/// it has grown.
#[derive(Clone, Debug, Default)]
pub struct Buffers {
    /// The implied consequents, when none is negated.
    bumps: Vec<Bump>,
    /// The implied consequents as polylines, one after another.
    vertices: Vec<(f64, f64)>,
    polylines: Vec<Polyline>,
    cuts: Vec<f64>,
    /// The values at the ends of the current interval of the consequents not zero on it.
    lines: Vec<(f64, f64)>,
    splits: Vec<f64>,
    pieces: Vec<Piece>,
    /// The aggregate at the sample points.
    samples: Vec<f64>,
}

/// A rule's consequent for one output: term `term` (0-based), NOT when `negated`, fired at
/// `strength` (positive).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Part {
    pub term: usize,
    pub negated: bool,
    pub strength: f64,
}

/// The consequents that fired for one output.
pub(crate) struct Aggregate<'a> {
    /// The output's range.
    pub range: [f64; 2],
    pub implication: Implication,
    pub aggregation: Aggregation,
    /// The output's terms.
    pub terms: &'a [Membership],
    /// Under max aggregation, at most one per term and negation.
    pub parts: &'a [Part],
}

/// An implied consequent without NOT: zero outside (a, d), rising linearly from a to
/// `height` at b, flat to c, falling linearly to zero at d.
#[derive(Clone, Copy, Debug)]
struct Bump {
    a: f64,
    b: f64,
    c: f64,
    d: f64,
    height: f64,
    /// Slopes of the sides, divided once rather than per interval (infinite for a vertical
    /// side, which no interval lies on).
    rise: f64,
    fall: f64,
}

impl Bump {
    /// A triangle or trapezoid after implication at `strength`.
    fn new(membership: &Membership, strength: f64, implication: Implication) -> Self {
        let (a, b, c, d) = match *membership {
            Membership::Triangle { a, b, c } => (a, b, b, c),
            Membership::Trapezoid { a, b, c, d } => (a, b, c, d),
            // Only piecewise-linear functions come here.
            _ => (0.0, 0.0, 0.0, 0.0),
        };
        let (b, c, height) = match implication {
            Implication::Prod => (b, c, strength),
            // Clipped below 1: the corners move to where the sides cross the clip level.
            Implication::Min if strength < 1.0 => (a + (b - a) * strength, c + (d - c) * (1.0 - strength), strength),
            Implication::Min => (b, c, 1.0),
        };
        Bump {
            a,
            b,
            c,
            d,
            height,
            rise: height / (b - a),
            fall: height / (d - c),
        }
    }

    /// Its values at the ends of (x0, x1), which lies within (a, d) and has no corner inside.
    fn on(&self, x0: f64, x1: f64) -> (f64, f64) {
        if x1 <= self.b {
            ((x0 - self.a) * self.rise, (x1 - self.a) * self.rise)
        } else if x0 >= self.c {
            ((self.d - x0) * self.fall, (self.d - x1) * self.fall)
        } else {
            (self.height, self.height)
        }
    }
}

/// An implied consequent's polyline in [`Buffers::vertices`], as the sweep reads it.
#[derive(Clone, Copy, Debug)]
struct Polyline {
    /// Where its vertices end.
    end: usize,
    /// The segment the sweep has reached.
    segment: usize,
    /// It is zero up to here...
    zero_until: f64,
    /// ... and from here on.
    zero_from: f64,
}

/// A linear piece of the aggregate: from (x0, y0) to (x1, y1).
#[derive(Clone, Copy, Debug)]
struct Piece {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl Aggregate<'_> {
    fn implied(&self, part: Part, x: f64) -> f64 {
        let mut degree = self.terms[part.term].degree(x);
        if part.negated {
            degree = 1.0 - degree;
        }
        match self.implication {
            Implication::Min => degree.min(part.strength),
            Implication::Prod => degree * part.strength,
        }
    }

    /// The aggregate's value at `x`.
    pub fn value(&self, x: f64) -> f64 {
        let mut total: f64 = 0.0;
        for &part in self.parts {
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
    pub fn defuzzify(&self, method: Defuzzification, resolution: Resolution, buffers: &mut Buffers) -> Option<f64> {
        if self.parts.is_empty() {
            return None;
        }
        let piecewise_linear = self.aggregation != Aggregation::ProbOr
            && self
                .parts
                .iter()
                .all(|part| self.terms[part.term].is_piecewise_linear());
        match resolution {
            Resolution::Samples(n) => self.sampled(method, n.max(2), &mut buffers.samples),
            Resolution::Exact if piecewise_linear => {
                if self.parts.iter().any(|part| part.negated) {
                    self.polyline_pieces(buffers);
                } else {
                    self.bump_pieces(buffers);
                }
                exact(&buffers.pieces, method)
            }
            Resolution::Exact => {
                // Curved: integrate the fine grid as piecewise linear.
                let [lo, hi] = self.range;
                let step = (hi - lo) / (CURVED_SAMPLES - 1) as f64;
                let pieces = &mut buffers.pieces;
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
                exact(pieces, method)
            }
        }
    }

    /// Fills `buffers.pieces` with the aggregate as linear pieces over the range, when no
    /// consequent is negated: each is then a trapezoid from zero to its height and back,
    /// whose values on an interval between corners are read off directly. See
    /// [`Self::polyline_pieces`] for the sweep.
    fn bump_pieces(&self, buffers: &mut Buffers) {
        let [lo, hi] = self.range;
        let Buffers {
            bumps,
            cuts,
            lines,
            splits,
            pieces,
            ..
        } = buffers;
        bumps.clear();
        bumps.extend(
            self.parts
                .iter()
                .map(|part| Bump::new(&self.terms[part.term], part.strength, self.implication)),
        );
        cuts.clear();
        cuts.push(lo);
        for bump in bumps.iter() {
            // Corners beyond the range fall on its ends, where they are repeats.
            cuts.extend([bump.a, bump.b, bump.c, bump.d].map(|x| x.clamp(lo, hi)));
        }
        cuts.push(hi);
        sort_dedup(cuts);
        pieces.clear();
        for window in cuts.windows(2) {
            let (x0, x1) = (window[0], window[1]);
            lines.clear();
            for bump in bumps.iter() {
                if bump.a < x1 && bump.d > x0 {
                    lines.push(bump.on(x0, x1));
                }
            }
            add_interval(self.aggregation, lines, x0, x1, splits, pieces);
        }
    }

    /// Fills `buffers.pieces` with the aggregate as linear pieces over the range: each
    /// consequent as the polyline it is after NOT and implication, then, sweeping the
    /// intervals between consecutive vertices, their upper envelope (max: split where two
    /// cross) or their sum. On each interval only the consequents not zero there count, which
    /// for a partition of the output is one or two; where none does there is no piece.
    fn polyline_pieces(&self, buffers: &mut Buffers) {
        let [lo, hi] = self.range;
        let Buffers {
            vertices,
            polylines,
            cuts,
            lines,
            splits,
            pieces,
            ..
        } = buffers;
        vertices.clear();
        polylines.clear();
        for part in self.parts {
            let start = vertices.len();
            implied_polyline(
                &self.terms[part.term],
                part.negated,
                part.strength,
                self.implication,
                vertices,
            );
            let points = &vertices[start..];
            let zero = |p: &&(f64, f64)| p.1 == 0.0;
            polylines.push(Polyline {
                end: vertices.len(),
                segment: 0,
                zero_until: points.iter().take_while(zero).last().map_or(f64::NEG_INFINITY, |p| p.0),
                zero_from: points
                    .iter()
                    .rev()
                    .take_while(zero)
                    .last()
                    .map_or(f64::INFINITY, |p| p.0),
            });
        }
        cuts.clear();
        cuts.push(lo);
        cuts.extend(vertices.iter().map(|p| p.0).filter(|&x| x > lo && x < hi));
        cuts.push(hi);
        sort_dedup(cuts);

        pieces.clear();
        for window in cuts.windows(2) {
            let (x0, x1) = (window[0], window[1]);
            // Every polyline is linear on (x0, x1): its one-sided values at the ends.
            lines.clear();
            let mut start = 0;
            for polyline in polylines.iter_mut() {
                let points = &vertices[start..polyline.end];
                start = polyline.end;
                // Consequents are never negative: one at zero adds nothing to a max or a sum.
                if x1 <= polyline.zero_until || x0 >= polyline.zero_from {
                    continue;
                }
                lines.push(on(points, &mut polyline.segment, x0, x1));
            }
            add_interval(self.aggregation, lines, x0, x1, splits, pieces);
        }
    }

    /// MATLAB's defuzzification of `n` samples, `samples` holding the aggregate's values.
    fn sampled(&self, method: Defuzzification, n: usize, samples: &mut Vec<f64>) -> Option<f64> {
        let [lo, hi] = self.range;
        let x_at = |i: usize| {
            if i + 1 == n {
                hi
            } else {
                lo + (hi - lo) * i as f64 / (n - 1) as f64
            }
        };
        samples.clear();
        samples.extend((0..n).map(|i| self.value(x_at(i))));
        let ys = &*samples;
        let total: f64 = ys.iter().sum();
        if total <= 0.0 {
            return None;
        }
        let peak = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let at_peak = || ys.iter().enumerate().filter(|(_, y)| **y == peak).map(|(i, _)| x_at(i));
        Some(match method {
            Defuzzification::Centroid => ys.iter().enumerate().map(|(i, y)| x_at(i) * y).sum::<f64>() / total,
            Defuzzification::Bisector => {
                let mut running = 0.0;
                let mut chosen = hi;
                for (i, y) in ys.iter().enumerate() {
                    running += y;
                    if running >= total / 2.0 {
                        chosen = x_at(i);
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

/// Appends to `pieces` the aggregate on (x0, x1) of `lines`, the values at its ends of the
/// consequents not zero there (each linear there).
fn add_interval(
    aggregation: Aggregation,
    lines: &[(f64, f64)],
    x0: f64,
    x1: f64,
    splits: &mut Vec<f64>,
    pieces: &mut Vec<Piece>,
) {
    let (y0, y1) = match lines {
        [] => return,
        &[(y0, y1)] => (y0, y1),
        _ if aggregation == Aggregation::Sum => lines.iter().fold((0.0, 0.0), |(s0, s1), &(y0, y1)| (s0 + y0, s1 + y1)),
        // The common overlap of two neighbouring terms: they cross at most once.
        &[p, q] => {
            let (d0, d1) = (p.0 - q.0, p.1 - q.1);
            if d0 * d1 >= 0.0 {
                (p.0.max(q.0), p.1.max(q.1))
            } else {
                let u = d0 / (d0 - d1);
                let (x, y) = (x0 + (x1 - x0) * u, p.0 + (p.1 - p.0) * u);
                if x > x0 {
                    pieces.push(Piece {
                        x0,
                        x1: x,
                        y0: p.0.max(q.0),
                        y1: y,
                    });
                }
                if x1 > x {
                    pieces.push(Piece {
                        x0: x,
                        x1,
                        y0: y,
                        y1: p.1.max(q.1),
                    });
                }
                return;
            }
        }
        _ => return envelope(lines, x0, x1, splits, pieces),
    };
    pieces.push(Piece { x0, x1, y0, y1 });
}

/// Appends to `pieces` the upper envelope on (x0, x1) of `lines`, given by their values at
/// the ends: one piece between consecutive crossings.
fn envelope(lines: &[(f64, f64)], x0: f64, x1: f64, splits: &mut Vec<f64>, pieces: &mut Vec<Piece>) {
    splits.clear();
    splits.push(x0);
    for (i, a) in lines.iter().enumerate() {
        for b in &lines[i + 1..] {
            let (d0, d1) = (a.0 - b.0, a.1 - b.1);
            if d0 * d1 < 0.0 {
                splits.push(x0 + (x1 - x0) * d0 / (d0 - d1));
            }
        }
    }
    splits.sort_unstable_by(f64::total_cmp);
    splits.push(x1);
    let highest = |t: f64| {
        let u = (t - x0) / (x1 - x0);
        lines.iter().map(|&(y0, y1)| y0 + (y1 - y0) * u).fold(0.0, f64::max)
    };
    for pair in splits.windows(2) {
        if pair[1] > pair[0] {
            // Between splits the envelope is one line; `lines` are one-sided limits, so
            // reading the lines at the ends is exact even where a polyline jumps.
            pieces.push(Piece {
                x0: pair[0],
                x1: pair[1],
                y0: highest(pair[0]),
                y1: highest(pair[1]),
            });
        }
    }
}

/// Sorts and removes repeats (of finite values: the cuts). They come nearly sorted (a term's
/// corners in order, terms mostly in order), where an insertion sort does little more than
/// one pass.
fn sort_dedup(values: &mut Vec<f64>) {
    if values.len() <= 64 {
        for i in 1..values.len() {
            let value = values[i];
            let mut j = i;
            while j > 0 && values[j - 1] > value {
                values[j] = values[j - 1];
                j -= 1;
            }
            values[j] = value;
        }
    } else {
        values.sort_unstable_by(f64::total_cmp);
    }
    values.dedup();
}

/// Appends to `points` the vertices (in order of x; two may share an x, for a jump) of a
/// triangle or trapezoid after NOT (`negated`) and implication at `strength`. The polyline is
/// constant beyond its first and last vertex.
fn implied_polyline(
    membership: &Membership,
    negated: bool,
    strength: f64,
    implication: Implication,
    points: &mut Vec<(f64, f64)>,
) {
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
            // A vertex above the clip level lies inside a flat stretch: it would only cut it.
            if y <= strength {
                points.push((x, y));
            }
        } else {
            points.push((x, y));
        }
    }
}

/// The values of a polyline at the ends of (x0, x1), on which it is linear (its vertices are
/// among the cuts): one-sided, so a jump at an end does not leak in. `segment` indexes the
/// vertex the search starts from; intervals come in increasing order, so it only advances.
fn on(points: &[(f64, f64)], segment: &mut usize, x0: f64, x1: f64) -> (f64, f64) {
    let first = points[0];
    let last = points[points.len() - 1];
    if x1 <= first.0 {
        return (first.1, first.1);
    }
    if x0 >= last.0 {
        return (last.1, last.1);
    }
    // The segment that spans the interval: the first that ends beyond x0 (it starts at or
    // before x0 and, no vertex lying inside the interval, ends at or beyond x1).
    while points[*segment + 1].0 <= x0 {
        *segment += 1;
    }
    let ((xa, ya), (xb, yb)) = (points[*segment], points[*segment + 1]);
    let at = |x: f64| ya + (yb - ya) * (x - xa) / (xb - xa);
    (at(x0), at(x1))
}

/// Defuzzifies a piecewise-linear aggregate exactly.
fn exact(pieces: &[Piece], method: Defuzzification) -> Option<f64> {
    // Area and moment in one pass (the moment is for the centroid only, and cheap).
    let (area, moment) = pieces.iter().fold((0.0, 0.0), |(area, moment), p| {
        let piece_area = (p.x1 - p.x0) * (p.y0 + p.y1) / 2.0;
        let piece_moment = (p.x1 - p.x0) / 6.0 * (p.x0 * (2.0 * p.y0 + p.y1) + p.x1 * (p.y0 + 2.0 * p.y1));
        (area + piece_area, moment + piece_moment)
    });
    if !(area > 0.0) {
        return None;
    }
    match method {
        Defuzzification::Centroid => Some(moment / area),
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A piece whose ends differ by rounding: its slope is ~1e-17, and the textbook root
    /// (-y0 + sqrt(y0² + 2 m A)) / m lost every digit to cancellation.
    #[test]
    fn bisector_of_a_nearly_flat_piece() {
        let y = 0.4931377458591272;
        let pieces = [Piece {
            x0: 0.0,
            x1: 2.0,
            y0: y,
            y1: f64::from_bits(y.to_bits() + 1),
        }];
        let bisector = exact(&pieces, Defuzzification::Bisector).unwrap();
        assert!((bisector - 1.0).abs() < 1e-12, "{bisector}");
    }
}
