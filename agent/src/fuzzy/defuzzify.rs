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

/// The consequents of the rules that fired for one output.
pub struct Aggregate<'a> {
    range: [f64; 2],
    implication: Implication,
    aggregation: Aggregation,
    /// (membership, negated, strength).
    parts: Vec<(&'a Membership, bool, f64)>,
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
    /// An empty aggregate over `range`.
    pub fn new(range: [f64; 2], implication: Implication, aggregation: Aggregation) -> Self {
        Self {
            range,
            implication,
            aggregation,
            parts: Vec::new(),
        }
    }

    /// Adds a rule's consequent (`negated` for NOT) fired at `strength`.
    pub fn add(&mut self, membership: &'a Membership, negated: bool, strength: f64) {
        if self.aggregation == Aggregation::Max {
            // Under max, one consequent fired twice counts once, at the larger strength.
            if let Some(part) = self
                .parts
                .iter_mut()
                .find(|(m, n, _)| std::ptr::eq(*m, membership) && *n == negated)
            {
                part.2 = part.2.max(strength);
                return;
            }
        }
        self.parts.push((membership, negated, strength));
    }

    fn implied(&self, part: &(&Membership, bool, f64), x: f64) -> f64 {
        let (membership, negated, strength) = *part;
        let mut degree = membership.degree(x);
        if negated {
            degree = 1.0 - degree;
        }
        match self.implication {
            Implication::Min => degree.min(strength),
            Implication::Prod => degree * strength,
        }
    }

    /// The aggregate's value at `x`.
    pub fn value(&self, x: f64) -> f64 {
        let mut total: f64 = 0.0;
        for part in &self.parts {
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
    pub fn defuzzify(&self, method: Defuzzification, resolution: Resolution) -> Option<f64> {
        if self.parts.is_empty() {
            return None;
        }
        let piecewise_linear = self.aggregation != Aggregation::ProbOr
            && self.parts.iter().all(|(m, _, _)| m.corners().is_some());
        match resolution {
            Resolution::Samples(n) => self.sampled(method, n.max(2)),
            Resolution::Exact if piecewise_linear => exact(&self.pieces(), method),
            Resolution::Exact => {
                // Curved: integrate the fine grid as piecewise linear.
                let [lo, hi] = self.range;
                let step = (hi - lo) / (CURVED_SAMPLES - 1) as f64;
                let pieces: Vec<Piece> = (0..CURVED_SAMPLES - 1)
                    .map(|i| {
                        let x0 = lo + step * i as f64;
                        let x1 = if i + 2 == CURVED_SAMPLES { hi } else { x0 + step };
                        Piece {
                            x0,
                            x1,
                            y0: self.value(x0),
                            y1: self.value(x1),
                        }
                    })
                    .collect();
                exact(&pieces, method)
            }
        }
    }

    /// Cuts the range where the aggregate may bend, so that it is linear on every piece.
    fn pieces(&self) -> Vec<Piece> {
        let [lo, hi] = self.range;
        let mut cuts = vec![lo, hi];
        for (membership, _, _) in &self.parts {
            cuts.extend(membership.corners().unwrap_or_default().into_iter().filter(|&x| x > lo && x < hi));
        }
        sort_dedup(&mut cuts);

        // Where a clipped function meets its clip level.
        if self.implication == Implication::Min {
            let mut extra = Vec::new();
            for window in cuts.windows(2) {
                for (membership, negated, strength) in &self.parts {
                    let line = linear_on(window[0], window[1], |x| {
                        let d = membership.degree(x);
                        if *negated { 1.0 - d } else { d }
                    });
                    if let Some(x) = line.crossing(*strength, window[0], window[1]) {
                        extra.push(x);
                    }
                }
            }
            cuts.extend(extra);
            sort_dedup(&mut cuts);
        }

        // Where two consequents cross, the max changes hands.
        if self.aggregation == Aggregation::Max && self.parts.len() > 1 {
            let mut extra = Vec::new();
            for window in cuts.windows(2) {
                let lines: Vec<Line> = self
                    .parts
                    .iter()
                    .map(|part| linear_on(window[0], window[1], |x| self.implied(part, x)))
                    .collect();
                for (i, a) in lines.iter().enumerate() {
                    for b in &lines[i + 1..] {
                        let difference = Line {
                            at_start: a.at_start - b.at_start,
                            slope: a.slope - b.slope,
                            start: a.start,
                        };
                        if let Some(x) = difference.crossing(0.0, window[0], window[1]) {
                            extra.push(x);
                        }
                    }
                }
            }
            cuts.extend(extra);
            sort_dedup(&mut cuts);
        }

        cuts.windows(2)
            .filter(|w| w[1] > w[0])
            .map(|w| {
                let line = linear_on(w[0], w[1], |x| self.value(x));
                Piece {
                    x0: w[0],
                    x1: w[1],
                    y0: line.at(w[0]),
                    y1: line.at(w[1]),
                }
            })
            .collect()
    }

    fn sampled(&self, method: Defuzzification, n: usize) -> Option<f64> {
        let [lo, hi] = self.range;
        let xs: Vec<f64> = (0..n)
            .map(|i| if i + 1 == n { hi } else { lo + (hi - lo) * i as f64 / (n - 1) as f64 })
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

/// A linear function: `at_start + slope * (x - start)`.
#[derive(Clone, Copy, Debug)]
struct Line {
    start: f64,
    at_start: f64,
    slope: f64,
}

impl Line {
    fn at(&self, x: f64) -> f64 {
        self.at_start + self.slope * (x - self.start)
    }

    /// Where the line takes `level` strictly inside (x0, x1).
    fn crossing(&self, level: f64, x0: f64, x1: f64) -> Option<f64> {
        if self.slope == 0.0 {
            return None;
        }
        let x = self.start + (level - self.at_start) / self.slope;
        (x > x0 && x < x1).then_some(x)
    }
}

/// The line through a function that is linear on the open interval (x0, x1), read at two
/// inner points so that jumps at the ends (a triangle's peak at its end) do not disturb it.
fn linear_on(x0: f64, x1: f64, f: impl Fn(f64) -> f64) -> Line {
    let width = x1 - x0;
    let (t1, t2) = (x0 + width / 3.0, x0 + 2.0 * width / 3.0);
    let (y1, y2) = (f(t1), f(t2));
    let slope = (y2 - y1) / (t2 - t1);
    Line {
        start: t1,
        at_start: y1,
        slope,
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
                // Solve y0 u + m u² / 2 = remaining for u in [0, x1 - x0].
                let m = (p.y1 - p.y0) / (p.x1 - p.x0);
                let u = if m.abs() < 1e-300 {
                    remaining / p.y0
                } else {
                    let discriminant = (p.y0 * p.y0 + 2.0 * m * remaining).max(0.0);
                    (-p.y0 + discriminant.sqrt()) / m
                };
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
