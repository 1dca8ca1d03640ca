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

/// What to optimise: the point closest to a target, or the farthest point in a unit direction.
#[derive(Clone, Copy, Debug)]
enum Objective {
    ClosestTo(Vec2),
    Direction(Vec2),
}

/// Optimises on the boundary of `lines[line_index]`, subject to the lines before it and the
/// speed disc. `None` when that segment is empty.
fn linear_program_1(
    lines: &[Line],
    line_index: usize,
    max_speed: f32,
    objective: Objective,
) -> Option<Vec2> {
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
        Objective::ClosestTo(target) => {
            line.direction.dot(target - line.point).clamp_rvo(t_left, t_right)
        }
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

fn linear_program_2_with(lines: &[Line], max_speed: f32, objective: Objective) -> Program2 {
    let mut velocity = match objective {
        // The direction is a unit vector here.
        Objective::Direction(direction) => direction * max_speed,
        Objective::ClosestTo(target) => {
            if target.length_squared() > max_speed * max_speed {
                target.normalize() * max_speed
            } else {
                target
            }
        }
    };
    for (index, line) in lines.iter().enumerate() {
        if line.violation(velocity) > 0.0 {
            match linear_program_1(lines, index, max_speed, objective) {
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
    linear_program_2_with(lines, max_speed, Objective::ClosestTo(preferred))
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
    max_speed: f32,
    mut velocity: Vec2,
    projected: &mut Vec<Line>,
) -> Vec2 {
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
            let crossing = (determinant.abs() > EPSILON).then(|| {
                line.point
                    + (det(other.direction, line.point - other.point) / determinant) * line.direction
            });
            let point = match crossing {
                Some(point) if point.length_squared() <= far_sq => point,
                _ => {
                    let c = det(other.direction, other.point) - det(line.direction, line.point);
                    (c / (other.direction - line.direction).length())
                        * Vec2::new(-direction.y, direction.x)
                }
            };
            projected.push(Line { point, direction });
        }
        let before = velocity;
        let inward = Vec2::new(-line.direction.y, line.direction.x);
        let result = linear_program_2_with(projected, max_speed, Objective::Direction(inward));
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

/// The velocity ORCA takes: the 2-D program, and the 3-D fallback when it is infeasible.
/// Returns the velocity and whether the fallback was needed.
pub fn solve(
    lines: &[Line],
    hard_lines: usize,
    max_speed: f32,
    preferred: Vec2,
    projected: &mut Vec<Line>,
) -> (Vec2, bool) {
    let program = linear_program_2(lines, max_speed, preferred);
    match program.failed_line {
        None => (program.velocity, false),
        Some(failed) => (
            linear_program_3(lines, hard_lines, failed, max_speed, program.velocity, projected),
            true,
        ),
    }
}
