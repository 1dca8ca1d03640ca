//! The linear programs that pick a velocity from the intersection of ORCA half-planes.
//!
//! A [`Line`] is the boundary of a half-plane of permitted velocities: the velocities on the
//! left of `direction`, seen from `point`. The programs follow RVO2 2.0.3 step for step (the same
//! order of constraints, the same tolerances, the same f32 arithmetic) so that results agree with
//! it closely. Their shape is Seidel's incremental algorithm: add constraints one at a time and,
//! when the current optimum violates the new one, re-optimise on that constraint's boundary.

use glam::Vec2;

/// Two directions closer to parallel than this are treated as parallel (RVO2's `RVO_EPSILON`).
pub const EPSILON: f32 = 0.00001;

/// In the 3-D fallback, a line anchored farther than this many times the speed limit from the
/// origin is re-anchored at its nearest point (see [`linear_program_3`]).
const FAR_ANCHOR: f32 = 1000.0;

/// A directed line; the permitted half-plane lies on its left.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Line {
    /// A point on the boundary.
    pub point: Vec2,
    /// Unit direction of the boundary.
    pub direction: Vec2,
}

impl Line {
    /// How far `velocity` lies on the forbidden (right) side of the boundary; negative inside.
    #[inline]
    pub fn violation(&self, velocity: Vec2) -> f32 {
        det(self.direction, self.point - velocity)
    }
}

/// The 2-D cross product (RVO2's `det`).
#[inline]
pub fn det(a: Vec2, b: Vec2) -> f32 {
    a.x * b.y - a.y * b.x
}

/// A disc of velocities.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Disc {
    /// Its centre (m/s).
    pub center: Vec2,
    /// Its radius (m/s).
    pub radius: f32,
}

impl Disc {
    #[inline]
    fn contains(&self, velocity: Vec2) -> bool {
        (velocity - self.center).length_squared() <= self.radius * self.radius
    }
}

/// Where the chosen velocity may lie besides the half-planes: the speed disc around the
/// origin (RVO2's), and, when ORCA honours the acceleration limit, the disc of velocities the
/// robot can reach before it decides again. Convex, so the incremental programs stay exact:
/// the optimum of a convex region cut by a new half-plane, when the old optimum violates it,
/// lies on that half-plane's boundary.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Region {
    /// The speed limit (m/s).
    pub max_speed: f32,
    /// The reachable disc, when it cuts the speed disc.
    reachable: Option<Disc>,
}

impl Region {
    /// The speed disc alone, as in RVO2.
    pub fn speed(max_speed: f32) -> Self {
        Self {
            max_speed,
            reachable: None,
        }
    }

    /// The speed disc cut by `reachable`. A reachable disc that holds the whole speed disc
    /// adds nothing; one that misses it (a robot already faster than its limit by more than
    /// it can brake in a step) is dropped too: no velocity obeys both, and the speed limit
    /// is the one the robot can be asked to head for.
    pub fn new(max_speed: f32, reachable: Option<Disc>) -> Self {
        let reachable = reachable.filter(|disc| {
            let distance = disc.center.length();
            disc.radius.is_finite()
                && disc.center.is_finite()
                && distance + max_speed > disc.radius
                && distance - disc.radius <= max_speed
        });
        Self { max_speed, reachable }
    }

    /// The reachable disc, if it constrains.
    pub fn reachable(&self) -> Option<Disc> {
        self.reachable
    }

    #[inline]
    fn in_speed_disc(&self, velocity: Vec2) -> bool {
        velocity.length_squared() <= self.max_speed * self.max_speed
    }

    /// The two points where the speed circle and the reachable circle cross.
    fn corners(&self, disc: Disc) -> [Vec2; 2] {
        // Concentric circles have no corners; only rounding gets here then (`new` drops a disc
        // that holds or misses the speed disc): its nearest point on the speed circle will do.
        let distance = disc.center.length().max(f32::MIN_POSITIVE);
        let along =
            (self.max_speed * self.max_speed - disc.radius * disc.radius + distance * distance) / (2.0 * distance);
        let across = (self.max_speed * self.max_speed - along * along).max(0.0).sqrt();
        let unit = disc.center / distance;
        let base = unit * along;
        let normal = Vec2::new(-unit.y, unit.x) * across;
        [base + normal, base - normal]
    }

    /// The point of the region nearest `target`.
    fn closest_to(&self, target: Vec2) -> Vec2 {
        let on_speed_disc = if self.in_speed_disc(target) {
            target
        } else {
            target.normalize() * self.max_speed
        };
        let Some(disc) = self.reachable else {
            return on_speed_disc;
        };
        if disc.contains(on_speed_disc) {
            return on_speed_disc;
        }
        let offset = target - disc.center;
        let on_reachable = if disc.contains(target) {
            target
        } else {
            disc.center + offset.normalize_or_zero() * disc.radius
        };
        if self.in_speed_disc(on_reachable) {
            return on_reachable;
        }
        let [a, b] = self.corners(disc);
        if a.distance_squared(target) <= b.distance_squared(target) {
            a
        } else {
            b
        }
    }

    /// The point of the region farthest along the unit vector `direction`.
    fn farthest(&self, direction: Vec2) -> Vec2 {
        let on_speed_disc = direction * self.max_speed;
        let Some(disc) = self.reachable else {
            return on_speed_disc;
        };
        if disc.contains(on_speed_disc) {
            return on_speed_disc;
        }
        let on_reachable = disc.center + direction * disc.radius;
        if self.in_speed_disc(on_reachable) {
            return on_reachable;
        }
        let [a, b] = self.corners(disc);
        if a.dot(direction) >= b.dot(direction) { a } else { b }
    }
}

/// What to optimise: the point closest to a target, or the farthest point in a unit direction.
#[derive(Clone, Copy, Debug)]
enum Objective {
    ClosestTo(Vec2),
    Direction(Vec2),
}

/// Optimises on the boundary of `lines[line_index]`, subject to the lines before it and the
/// region. `None` when that segment is empty.
fn linear_program_1(lines: &[Line], line_index: usize, region: Region, objective: Objective) -> Option<Vec2> {
    let max_speed = region.max_speed;
    let line = lines[line_index];
    let dot = line.point.dot(line.direction);
    // RVO2 computes dot² + r² - |p|², which cancels catastrophically when the point is far
    // away (the 3-D fallback meets nearly opposite lines hundreds of m/s out) and then lets the
    // result leave the speed disc by 10%. |p|² - dot² is the squared distance of the line from
    // the origin, det(d, p)², so this is the same quantity without the cancellation.
    let offset = det(line.direction, line.point);
    let discriminant = max_speed * max_speed - offset * offset;
    if discriminant < 0.0 {
        // The speed disc lies wholly on the forbidden side of this line.
        return None;
    }
    let root = discriminant.sqrt();
    let mut t_left = -dot - root;
    let mut t_right = -dot + root;
    if let Some(disc) = region.reachable {
        // The same chord for the reachable disc, about its own centre.
        let from_center = line.point - disc.center;
        let offset = det(line.direction, from_center);
        let discriminant = disc.radius * disc.radius - offset * offset;
        if discriminant < 0.0 {
            return None;
        }
        let root = discriminant.sqrt();
        let dot = from_center.dot(line.direction);
        t_left = t_left.max(-dot - root);
        t_right = t_right.min(-dot + root);
        if t_left > t_right {
            return None;
        }
    }

    for earlier in &lines[..line_index] {
        let denominator = det(line.direction, earlier.direction);
        let numerator = det(earlier.direction, line.point - earlier.point);
        if denominator.abs() <= EPSILON {
            // Parallel: either the earlier line forbids all of this one, or none of it.
            if numerator < 0.0 {
                return None;
            }
            continue;
        }
        let t = numerator / denominator;
        if denominator >= 0.0 {
            t_right = t_right.min(t);
        } else {
            t_left = t_left.max(t);
        }
        if t_left > t_right {
            return None;
        }
    }

    let t = match objective {
        Objective::Direction(direction) => {
            if direction.dot(line.direction) > 0.0 {
                t_right
            } else {
                t_left
            }
        }
        Objective::ClosestTo(target) => line.direction.dot(target - line.point).clamp_rvo(t_left, t_right),
    };
    Some(line.point + t * line.direction)
}

/// RVO2 clamps with `<` and `>` tests in that order; `f32::clamp` would panic on a NaN bound.
trait ClampRvo {
    fn clamp_rvo(self, low: f32, high: f32) -> f32;
}

impl ClampRvo for f32 {
    #[inline]
    fn clamp_rvo(self, low: f32, high: f32) -> f32 {
        if self < low {
            low
        } else if self > high {
            high
        } else {
            self
        }
    }
}

/// The result of [`linear_program_2`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Program2 {
    /// The optimum of the constraints that could be met: all of them when `failed_line` is
    /// `None`, else those before `failed_line`.
    pub velocity: Vec2,
    /// The first line that made the program infeasible.
    pub failed_line: Option<usize>,
}

fn linear_program_2_with(lines: &[Line], region: Region, objective: Objective) -> Program2 {
    let mut velocity = match objective {
        // The direction is a unit vector here.
        Objective::Direction(direction) => region.farthest(direction),
        Objective::ClosestTo(target) => region.closest_to(target),
    };
    for (index, line) in lines.iter().enumerate() {
        if line.violation(velocity) > 0.0 {
            match linear_program_1(lines, index, region, objective) {
                Some(better) => velocity = better,
                None => {
                    return Program2 {
                        velocity,
                        failed_line: Some(index),
                    };
                }
            }
        }
    }
    Program2 {
        velocity,
        failed_line: None,
    }
}

/// The velocity inside every half-plane and the speed disc closest to `preferred`, or, when
/// that set is empty, the partial result and the first line that could not be met.
pub fn linear_program_2(lines: &[Line], max_speed: f32, preferred: Vec2) -> Program2 {
    linear_program_2_in(lines, Region::speed(max_speed), preferred)
}

/// [`linear_program_2`] within a region (the speed disc, cut by what the robot can reach).
pub fn linear_program_2_in(lines: &[Line], region: Region, preferred: Vec2) -> Program2 {
    linear_program_2_with(lines, region, Objective::ClosestTo(preferred))
}

/// The fallback when the 2-D program is infeasible: keeps the first `hard_lines` lines (the
/// obstacles') strict and minimises the largest violation of the others, by a 2-D program in
/// the space of the violation depth for each line that is violated more than the current depth.
/// `velocity` is the partial result of [`linear_program_2`], `first_failed` its failed line.
/// `projected` is scratch space, kept by the caller so that no tick allocates.
pub fn linear_program_3(
    lines: &[Line],
    hard_lines: usize,
    first_failed: usize,
    region: Region,
    mut velocity: Vec2,
    projected: &mut Vec<Line>,
) -> Vec2 {
    let max_speed = region.max_speed;
    let far_sq = (FAR_ANCHOR * max_speed).powi(2);
    let mut depth = 0.0_f32;
    for index in first_failed..lines.len() {
        let line = lines[index];
        if line.violation(velocity) <= depth {
            continue;
        }
        projected.clear();
        projected.extend_from_slice(&lines[..hard_lines]);
        // A failed hard line (obstacles leaving no room) projects no soft line, as in RVO2.
        for other in &lines[hard_lines.min(index)..index] {
            let determinant = det(line.direction, other.direction);
            if determinant.abs() <= EPSILON && line.direction.dot(other.direction) > 0.0 {
                // Same direction: the other line adds nothing at equal depth.
                continue;
            }
            let direction = (other.direction - line.direction).normalize();
            // The points that violate both lines equally. RVO2 anchors this line where the two
            // lines cross; for nearly opposite lines that is thousands of m/s out, where f32
            // keeps only ~1e-3 and the result can leave the speed disc by 10%. There the same
            // line is anchored at its point nearest the origin instead, which is well
            // conditioned; elsewhere RVO2's anchor is kept, so results agree with it closely.
            let crossing = (determinant.abs() > EPSILON)
                .then(|| line.point + (det(other.direction, line.point - other.point) / determinant) * line.direction);
            let point = match crossing {
                Some(point) if point.length_squared() <= far_sq => point,
                _ => {
                    let c = det(other.direction, other.point) - det(line.direction, line.point);
                    (c / (other.direction - line.direction).length()) * Vec2::new(-direction.y, direction.x)
                }
            };
            projected.push(Line { point, direction });
        }
        let before = velocity;
        let inward = Vec2::new(-line.direction.y, line.direction.x);
        let result = linear_program_2_with(projected, region, Objective::Direction(inward));
        // By construction the current velocity is feasible here, so a failure can only be
        // rounding; keep the current velocity then, as RVO2 does.
        velocity = if result.failed_line.is_some() {
            before
        } else {
            result.velocity
        };
        depth = line.violation(velocity);
    }
    velocity
}

/// The velocity ORCA takes: the 2-D program, and the 3-D fallback when it is infeasible,
/// both within `region` (with a reachable disc, the fallback minimises the largest violation
/// among the velocities the robot can reach: the least bad it can actually do).
/// Returns the velocity and whether the fallback was needed.
pub fn solve(
    lines: &[Line],
    hard_lines: usize,
    region: Region,
    preferred: Vec2,
    projected: &mut Vec<Line>,
) -> (Vec2, bool) {
    let program = linear_program_2_in(lines, region, preferred);
    match program.failed_line {
        None => (program.velocity, false),
        // An obstacle line that no reachable velocity meets (a fast robot that cannot turn in
        // one step): the hard lines would fail every projected program too and leave the
        // partial result, heading for the goal past the obstacle. Within a reachable disc the
        // obstacle lines become soft then: the least bad reachable velocity for all lines.
        // Without one RVO2's rule stands (its speed disc always holds a velocity for them).
        Some(failed) if failed < hard_lines && region.reachable.is_some() => (
            linear_program_3(lines, 0, failed, region, program.velocity, projected),
            true,
        ),
        Some(failed) => (
            linear_program_3(lines, hard_lines, failed, region, program.velocity, projected),
            true,
        ),
    }
}
