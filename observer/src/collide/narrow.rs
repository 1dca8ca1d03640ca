//! The narrow phase: one pair over one tick, all motion linear within the tick. Times are
//! shares of the tick, 0 at its start and 1 at its end. A pair overlaps while its centres are
//! closer than its *reach*: the combined radius less the contact tolerance, so that bodies
//! touching within the tolerance do not overlap.
//!
//! Everything is computed in f64 from the f32 states: the differences of f32 positions are
//! exact there, and the roots are far finer than the tolerance.

use glam::DVec2;

/// Roots this close to an end of the tick are at that end: what rounding can move them by.
const END_SNAP: f64 = 1.0e-9;

/// The smallest reach a disc has against a polygon: a robot whose radius is not above the
/// tolerance still collides once its centre is inside (and the boundary crossings of its
/// centre must lie within the pieces, see [`sweep_disc_polygon`]).
const MIN_POLYGON_REACH: f64 = 1.0e-9;

/// A straight path over one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Where it is at the start of the tick.
    pub from: DVec2,
    /// Where it is at the end.
    pub to: DVec2,
}

impl Segment {
    /// Standing still at `at`.
    pub fn still(at: DVec2) -> Segment {
        Segment { from: at, to: at }
    }

    /// The point at share `t` of the tick.
    pub fn at(&self, t: f64) -> DVec2 {
        self.from + (self.to - self.from) * t
    }

    /// The same path seen from a frame that moves along `frame` (a mover's centre).
    pub fn relative_to(&self, frame: Segment) -> Segment {
        Segment {
            from: self.from - frame.from,
            to: self.to - frame.to,
        }
    }
}

/// What one pair did within one tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairSweep {
    /// Overlapping at the start of the tick.
    pub overlapping_before: bool,
    /// Overlapping at its end.
    pub overlapping_after: bool,
    /// Overlaps that begin within the tick; one already under way at its start is not counted.
    pub entries: u32,
    /// When the first of those begins.
    pub first_entry: Option<f64>,
}

/// A span of times, open.
type Span = (f64, f64);

/// The times `t` (any real) at which `|offset + t * drift| < radius`: between the roots.
fn within_radius(offset: DVec2, drift: DVec2, radius: f64) -> Option<Span> {
    let a = drift.length_squared();
    let half_b = offset.dot(drift);
    let c = offset.length_squared() - radius * radius;
    if a == 0.0 {
        return (c < 0.0).then_some((f64::NEG_INFINITY, f64::INFINITY));
    }
    let discriminant = half_b * half_b - a * c;
    if discriminant.is_nan() || discriminant <= 0.0 {
        return None;
    }
    // The stable form, without cancellation between -b and the root. With c < 0 (overlapping
    // at t = 0) the roots' product c / a is negative whatever the rounding, so the span
    // holds 0 exactly when the direct test at t = 0 says so.
    let q = -(half_b + half_b.signum() * discriminant.sqrt());
    let (t1, t2) = (q / a, c / q);
    Some((t1.min(t2), t1.max(t2)))
}

/// The times at which `start + t * rate` is strictly between `low` and `high`.
fn linear_between(start: f64, rate: f64, low: f64, high: f64) -> Option<Span> {
    if rate == 0.0 {
        return (start > low && start < high).then_some((f64::NEG_INFINITY, f64::INFINITY));
    }
    let (a, b) = ((low - start) / rate, (high - start) / rate);
    Some((a.min(b), a.max(b)))
}

fn intersect(a: Span, b: Span) -> Option<Span> {
    let (low, high) = (a.0.max(b.0), a.1.min(b.1));
    (low < high).then_some((low, high))
}

/// The part of a span within the tick.
fn within_tick(span: Span) -> Option<Span> {
    intersect(span, (0.0, 1.0))
}

/// Counts the overlaps that begin in the tick from the merged spans of overlap. The ends of
/// the tick are judged by `before` and `after`, tested on the positions themselves: the same
/// test at the end of one tick and at the start of the next, so that an overlap lasting over
/// a tick is counted once. Spans only decide what happens between the ticks.
fn count_entries(merged: &[Span], before: bool, after: bool) -> PairSweep {
    let starts_at_zero = merged.first().is_some_and(|span| span.0 <= END_SNAP);
    let ends_at_one = merged.last().is_some_and(|span| span.1 >= 1.0 - END_SNAP);
    // An overlap at an end that rounding left out of the spans.
    let missing_front = (before && !starts_at_zero).then_some(0.0);
    let missing_back = (after && !ends_at_one).then_some(1.0);
    let total = merged.len() + usize::from(missing_front.is_some()) + usize::from(missing_back.is_some());
    let mut starts = missing_front
        .into_iter()
        .chain(merged.iter().map(|span| span.0.max(0.0)))
        .chain(missing_back)
        .skip(usize::from(before));
    let entries = total - usize::from(before);
    PairSweep {
        overlapping_before: before,
        overlapping_after: after,
        entries: u32::try_from(entries).unwrap_or(u32::MAX),
        first_entry: starts.next(),
    }
}

/// Two discs moving linearly, whose centres overlap while closer than `reach` (the combined
/// radius less the tolerance). Their relative motion is linear, so the squared distance is a
/// quadratic in time and overlap is one span at most.
pub fn sweep_discs(a: Segment, b: Segment, reach: f64) -> PairSweep {
    if reach.is_nan() || reach <= 0.0 {
        return PairSweep::default();
    }
    let offset = a.from - b.from;
    let end = a.to - b.to;
    let reach_sq = reach * reach;
    let before = offset.length_squared() < reach_sq;
    let after = end.length_squared() < reach_sq;
    let span = within_radius(offset, end - offset, reach).and_then(within_tick);
    count_entries(span.as_slice(), before, after)
}

/// The smallest surface distance of two discs moving linearly within the tick (negative when
/// they overlap), and when.
pub fn closest_approach(a: Segment, b: Segment, combined_radius: f64) -> (f64, f64) {
    let offset = a.from - b.from;
    let drift = (a.to - b.to) - offset;
    let drift_sq = drift.length_squared();
    let t = if drift_sq > 0.0 {
        (-offset.dot(drift) / drift_sq).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((offset + drift * t).length() - combined_radius, t)
}

/// The edges of a polygon as vertex index pairs: a wall of two vertices is one edge, not two.
fn edges(count: usize) -> impl Iterator<Item = (usize, usize)> {
    let closing = count >= 3;
    (0..count.saturating_sub(1))
        .map(|i| (i, i + 1))
        .chain(closing.then(|| (count - 1, 0)))
}

fn segment_distance_squared(a: DVec2, b: DVec2, point: DVec2) -> f64 {
    let along = b - a;
    let length_sq = along.length_squared();
    let t = if length_sq > 0.0 {
        ((point - a).dot(along) / length_sq).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (point - (a + along * t)).length_squared()
}

/// Whether `point` is inside the polygon (even-odd rule); a wall of two vertices has no inside.
pub fn polygon_contains(polygon: &[DVec2], point: DVec2) -> bool {
    if polygon.len() < 3 {
        return false;
    }
    let mut inside = false;
    let mut j = polygon.len() - 1;
    for i in 0..polygon.len() {
        let (a, b) = (polygon[i], polygon[j]);
        if (a.y > point.y) != (b.y > point.y) && point.x < (b.x - a.x) * (point.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Distance from `point` to the polygon's boundary, negative inside.
pub fn polygon_signed_distance(polygon: &[DVec2], point: DVec2) -> f64 {
    let nearest = edges(polygon.len())
        .map(|(i, j)| segment_distance_squared(polygon[i], polygon[j], point))
        .fold(f64::INFINITY, f64::min)
        .sqrt();
    if polygon_contains(polygon, point) {
        -nearest
    } else {
        nearest
    }
}

fn polygon_overlaps(polygon: &[DVec2], point: DVec2, reach: f64) -> bool {
    polygon_contains(polygon, point)
        || edges(polygon.len()).any(|(i, j)| segment_distance_squared(polygon[i], polygon[j], point) < reach * reach)
}

/// A disc whose centre moves along `centre` against a polygon that stands still in the same
/// frame (a static obstacle in the world's frame, or a mover's shape in the mover's). The
/// disc overlaps while its centre is inside the polygon or closer than `reach` (its radius
/// less the tolerance) to the boundary. The polygon may be non-convex, so overlap may come
/// and go within a tick: the spans near the boundary are the union of the vertices' discs and
/// the edges' slabs; between two of them the centre crosses no edge, so it is inside or
/// outside all along, and one test at the middle says which.
pub fn sweep_disc_polygon(centre: Segment, reach: f64, polygon: &[DVec2], spans: &mut Vec<(f64, f64)>) -> PairSweep {
    if polygon.is_empty() {
        return PairSweep::default();
    }
    let reach = reach.max(MIN_POLYGON_REACH);
    let drift = centre.to - centre.from;
    spans.clear();
    for &vertex in polygon {
        if let Some(span) = within_radius(centre.from - vertex, drift, reach).and_then(within_tick) {
            spans.push(span);
        }
    }
    for (i, j) in edges(polygon.len()) {
        let (a, b) = (polygon[i], polygon[j]);
        let length = a.distance(b);
        if length.is_nan() || length <= 0.0 {
            continue;
        }
        let along = (b - a) / length;
        let across = along.perp();
        let offset = centre.from - a;
        let slab = linear_between(offset.dot(along), drift.dot(along), 0.0, length)
            .and_then(|s| intersect(s, linear_between(offset.dot(across), drift.dot(across), -reach, reach)?))
            .and_then(within_tick);
        spans.extend(slab);
    }
    merge(spans);
    if polygon.len() >= 3 {
        // Bridge the gaps in which the centre is inside.
        let count = spans.len();
        let mut previous_end = 0.0;
        for k in 0..=count {
            let next_start = if k < count { spans[k].0 } else { 1.0 };
            if next_start > previous_end && polygon_contains(polygon, centre.at(0.5 * (previous_end + next_start))) {
                spans.push((previous_end, next_start));
            }
            if k < count {
                previous_end = spans[k].1;
            }
        }
        merge(spans);
    }
    let before = polygon_overlaps(polygon, centre.from, reach);
    let after = polygon_overlaps(polygon, centre.to, reach);
    count_entries(spans, before, after)
}

/// Sorts spans and joins those that overlap or touch.
fn merge(spans: &mut Vec<(f64, f64)>) {
    spans.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut kept = 0;
    for k in 0..spans.len() {
        if kept > 0 && spans[k].0 <= spans[kept - 1].1 {
            spans[kept - 1].1 = spans[kept - 1].1.max(spans[k].1);
        } else {
            spans[kept] = spans[k];
            kept += 1;
        }
    }
    spans.truncate(kept);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn moving(from: (f64, f64), to: (f64, f64)) -> Segment {
        Segment {
            from: DVec2::new(from.0, from.1),
            to: DVec2::new(to.0, to.1),
        }
    }

    #[test]
    fn discs_passing_through_each_other_enter_once() {
        let sweep = sweep_discs(moving((-10.0, 0.0), (10.0, 0.0)), Segment::still(DVec2::ZERO), 1.0);
        assert_eq!(sweep.entries, 1);
        assert!(!sweep.overlapping_before && !sweep.overlapping_after);
        assert!((sweep.first_entry.unwrap() - 0.45).abs() < 1e-12);
    }

    #[test]
    fn an_overlap_under_way_is_not_an_entry() {
        let sweep = sweep_discs(moving((0.5, 0.0), (0.6, 0.0)), Segment::still(DVec2::ZERO), 1.0);
        assert_eq!(sweep.entries, 0);
        assert!(sweep.overlapping_before && sweep.overlapping_after);
    }

    #[test]
    fn no_reach_never_overlaps() {
        let sweep = sweep_discs(Segment::still(DVec2::ZERO), Segment::still(DVec2::ZERO), -1.0);
        assert_eq!(sweep, PairSweep::default());
    }

    #[test]
    fn closest_approach_is_within_the_tick() {
        let (gap, t) = closest_approach(moving((-1.0, 3.0), (1.0, 3.0)), Segment::still(DVec2::ZERO), 1.0);
        assert!((gap - 2.0).abs() < 1e-12 && (t - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_centre_passing_deep_through_a_square_is_one_entry() {
        let square = [
            DVec2::new(-5.0, -5.0),
            DVec2::new(5.0, -5.0),
            DVec2::new(5.0, 5.0),
            DVec2::new(-5.0, 5.0),
        ];
        let mut spans = Vec::new();
        let sweep = sweep_disc_polygon(moving((-20.0, 0.0), (20.0, 0.0)), 0.5, &square, &mut spans);
        assert_eq!(sweep.entries, 1);
        assert_eq!(spans.len(), 1);
        assert!((spans[0].0 - 14.5 / 40.0).abs() < 1e-12 && (spans[0].1 - 25.5 / 40.0).abs() < 1e-12);
    }

    #[test]
    fn crossing_both_arms_of_a_u_is_two_entries() {
        // A U open at the top: arms at x in [0, 1] and [3, 4], joined below y = 1.
        let u = [
            DVec2::new(0.0, 0.0),
            DVec2::new(4.0, 0.0),
            DVec2::new(4.0, 5.0),
            DVec2::new(3.0, 5.0),
            DVec2::new(3.0, 1.0),
            DVec2::new(1.0, 1.0),
            DVec2::new(1.0, 5.0),
            DVec2::new(0.0, 5.0),
        ];
        let mut spans = Vec::new();
        let sweep = sweep_disc_polygon(moving((-2.0, 3.0), (6.0, 3.0)), 0.2, &u, &mut spans);
        assert_eq!(sweep.entries, 2);
    }

    #[test]
    fn merge_joins_touching_spans() {
        let mut spans = vec![(0.5, 0.7), (0.0, 0.2), (0.2, 0.3), (0.6, 0.9)];
        merge(&mut spans);
        assert_eq!(spans, vec![(0.0, 0.3), (0.5, 0.9)]);
    }
}
