//! ORCA, optimal reciprocal collision avoidance (van den Berg, Guy, Lin, Manocha), as the
//! reference library RVO2 2.0.3 computes it: one half-plane of permitted velocities per
//! neighbouring robot and per nearby obstacle edge, then the permitted velocity closest to the
//! preferred one.
//!
//! Pure: state comes in as arguments, the decision goes out as a value; no IO, no clock.
//! Two knobs that RVO2 fixes are open here, because ORCA-FL turns them: each neighbour's share of
//! the avoidance ([`Neighbor::responsibility`], RVO2's 1/2) and the velocity assumed for it
//! ([`Neighbor::predicted_velocity`], RVO2 uses the one it has).

pub mod linear_program;
pub mod neighbors;
pub mod obstacles;

use glam::Vec2;

pub use linear_program::{Line, det};
pub use neighbors::{NearestNeighbors, NeighborGrid, select_obstacle_neighbors};
pub use obstacles::{ObstacleSet, ObstacleVertex};

use linear_program::EPSILON;

/// Which ORCA rules decide (see [`world::scenario::OrcaVariant`]).
pub use world::scenario::OrcaVariant as Variant;

/// The robot that decides: its state and RVO2's per-agent parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Robot {
    /// Position (m).
    pub position: Vec2,
    /// Current velocity (m/s).
    pub velocity: Vec2,
    /// The velocity it would take with nobody around (m/s).
    pub preferred_velocity: Vec2,
    /// Radius of its disc (m).
    pub radius: f32,
    /// Speed limit (m/s).
    pub max_speed: f32,
    /// How far ahead collisions with robots are avoided (s).
    pub time_horizon: f32,
    /// How far ahead collisions with static obstacles are avoided (s).
    pub time_horizon_obst: f32,
    /// RVO2's corner-case rules or the corrected ones.
    pub variant: Variant,
    /// How far its velocity can change before it decides again (m/s): the acceleration
    /// limit times the step. `None` chooses as RVO2 does, as if any velocity in the speed
    /// disc could be taken at once.
    pub velocity_reach: Option<f32>,
}

/// A neighbouring robot (or a moving obstacle), as the deciding robot knows it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Neighbor {
    /// Position (m).
    pub position: Vec2,
    /// Velocity as known (m/s).
    pub velocity: Vec2,
    /// Radius (m).
    pub radius: f32,
    /// The deciding robot's share of the avoidance: 0.5 is ORCA's reciprocal half, 1 takes it
    /// all (right for an obstacle that does not avoid), 0 leaves it all to the neighbour.
    pub responsibility: f32,
    /// A velocity to assume for the neighbour instead of `velocity` (ORCA-FL's prediction).
    pub predicted_velocity: Option<Vec2>,
    /// A velocity to assume for the deciding robot itself in this pair instead of its current
    /// one: the prediction its neighbour makes of it, so that both robots of a pair build the
    /// same velocity obstacle from the same two velocities (reciprocal ORCA-FL).
    pub own_velocity: Option<Vec2>,
}

impl Neighbor {
    /// A robot that takes its reciprocal half, as in RVO2.
    pub fn reciprocal(position: Vec2, velocity: Vec2, radius: f32) -> Self {
        Self {
            position,
            velocity,
            radius,
            responsibility: 0.5,
            predicted_velocity: None,
            own_velocity: None,
        }
    }

    /// The velocity the ORCA line assumes for this neighbour.
    #[inline]
    pub fn assumed_velocity(&self) -> Vec2 {
        self.predicted_velocity.unwrap_or(self.velocity)
    }
}

/// Scratch buffers, reused from tick to tick so that deciding allocates nothing.
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    /// The ORCA lines of the last decision: obstacle lines first, then robot lines.
    pub lines: Vec<Line>,
    projected: Vec<Line>,
}

/// What [`compute_new_velocity`] decided.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// The new velocity.
    pub velocity: Vec2,
    /// Whether the half-planes had no common point, so the 3-D fallback chose.
    pub used_fallback: bool,
    /// Lines dropped because their geometry was degenerate (two robots at one point with no
    /// relative velocity): RVO2 would produce NaN there.
    pub degenerate_lines: u32,
}

/// The robot's ORCA half-plane for one neighbour; `None` when the geometry gives no direction.
pub fn robot_line(robot: &Robot, other: &Neighbor, time_step: f32) -> Option<Line> {
    let relative_position = other.position - robot.position;
    let own_velocity = other.own_velocity.unwrap_or(robot.velocity);
    let relative_velocity = own_velocity - other.assumed_velocity();
    let dist_sq = relative_position.length_squared();
    let combined_radius = robot.radius + other.radius;
    let combined_radius_sq = combined_radius * combined_radius;

    // RVO2 treats robots as colliding as soon as dist² <= (r_a + r_b)², so robots that merely
    // touch, overlapping by rounding only (f32 positions 100 m out are 8 µm apart), take the
    // recovery branch; see [`Variant::Corrected`].
    let touching_sq = match robot.variant {
        Variant::Rvo2 => combined_radius_sq,
        Variant::Corrected => (combined_radius * (1.0 - 1.0e-4)).powi(2),
    };
    let (direction, u) = if dist_sq > touching_sq {
        let inv_time_horizon = 1.0 / robot.time_horizon;
        // From the centre of the cut-off circle to the relative velocity.
        let w = relative_velocity - inv_time_horizon * relative_position;
        let w_length_sq = w.length_squared();
        let dot = w.dot(relative_position);
        if dot < 0.0 && dot * dot > combined_radius_sq * w_length_sq {
            // Nearest boundary point is on the cut-off circle.
            let w_length = w_length_sq.sqrt();
            let unit_w = w * (1.0 / w_length);
            (
                Vec2::new(unit_w.y, -unit_w.x),
                (combined_radius * inv_time_horizon - w_length) * unit_w,
            )
        } else {
            // Nearest boundary point is on a leg of the cone.
            let leg = (dist_sq - combined_radius_sq).max(0.0).sqrt();
            let p = relative_position;
            let inv_dist_sq = 1.0 / dist_sq;
            let direction = if det(p, w) > 0.0 {
                Vec2::new(p.x * leg - p.y * combined_radius, p.x * combined_radius + p.y * leg) * inv_dist_sq
            } else {
                -(Vec2::new(p.x * leg + p.y * combined_radius, -p.x * combined_radius + p.y * leg) * inv_dist_sq)
            };
            let u = relative_velocity.dot(direction) * direction - relative_velocity;
            (direction, u)
        }
    } else {
        // Already overlapping: get apart within one time step.
        let inv_time_step = 1.0 / time_step;
        let w = relative_velocity - inv_time_step * relative_position;
        let w_length = w.length();
        let unit_w = w * (1.0 / w_length);
        (
            Vec2::new(unit_w.y, -unit_w.x),
            (combined_radius * inv_time_step - w_length) * unit_w,
        )
    };
    let line = Line {
        point: own_velocity + other.responsibility * u,
        direction,
    };
    (line.point.is_finite() && line.direction.is_finite()).then_some(line)
}

/// A line through the origin along `direction`; the robot may only move away from the obstacle.
fn through_origin(direction: Vec2) -> Line {
    Line {
        point: Vec2::ZERO,
        direction,
    }
}

/// The left (`sign` = 1) or right (`sign` = -1) tangent direction from the robot to a disc of
/// `radius` around the obstacle vertex at `relative`, `dist_sq` = |relative|².
#[inline]
fn tangent(relative: Vec2, dist_sq: f32, radius: f32, sign: f32) -> Vec2 {
    // RVO2 takes the square root as it is. A robot that touches a vertex while its distance to
    // the edge rounds to just outside lands here with dist_sq a hair below radius², and RVO2's
    // NaN leg then silently drops the obstacle's constraint (the robot drives into the corner).
    // Clamped, the leg of a touching robot is zero: the tangent is perpendicular, as it should be.
    let leg = (dist_sq - radius * radius).max(0.0).sqrt();
    let inv = 1.0 / dist_sq;
    if sign > 0.0 {
        Vec2::new(
            relative.x * leg - relative.y * radius,
            relative.x * radius + relative.y * leg,
        ) * inv
    } else {
        Vec2::new(
            relative.x * leg + relative.y * radius,
            -relative.x * radius + relative.y * leg,
        ) * inv
    }
}

/// Appends the robot's ORCA lines for the obstacle edges `edges` (vertex indices, nearest
/// first), skipping edges whose velocity obstacle earlier lines already cover.
pub fn obstacle_lines(robot: &Robot, obstacles: &ObstacleSet, edges: &[usize], lines: &mut Vec<Line>) {
    let vertices = obstacles.vertices();
    let inv_horizon = 1.0 / robot.time_horizon_obst;
    let radius = robot.radius;
    let radius_sq = radius * radius;
    let velocity = robot.velocity;

    for &edge in edges {
        let mut first = edge;
        let mut second = vertices[edge].next;
        let relative1 = vertices[first].point - robot.position;
        let relative2 = vertices[second].point - robot.position;

        let covered = lines.iter().any(|line| {
            det(inv_horizon * relative1 - line.point, line.direction) - inv_horizon * radius >= -EPSILON
                && det(inv_horizon * relative2 - line.point, line.direction) - inv_horizon * radius >= -EPSILON
        });
        if covered {
            continue;
        }

        let dist_sq1 = relative1.length_squared();
        let dist_sq2 = relative2.length_squared();
        let edge_vector = vertices[second].point - vertices[first].point;
        let s = (-relative1).dot(edge_vector) / edge_vector.length_squared();
        let dist_sq_line = (-relative1 - s * edge_vector).length_squared();

        // Already touching the obstacle: only moving away is allowed.
        if s < 0.0 && dist_sq1 <= radius_sq {
            if vertices[first].convex {
                lines.push(through_origin(Vec2::new(-relative1.y, relative1.x).normalize()));
            }
            continue;
        }
        if s > 1.0 && dist_sq2 <= radius_sq {
            // The next edge handles a right vertex that it can see better.
            if vertices[second].convex && det(relative2, vertices[second].direction) >= 0.0 {
                lines.push(through_origin(Vec2::new(-relative2.y, relative2.x).normalize()));
            }
            continue;
        }
        if (0.0..=1.0).contains(&s) && dist_sq_line <= radius_sq {
            lines.push(through_origin(-vertices[first].direction));
            continue;
        }

        // No collision: the legs of the truncated cone. Seen obliquely, one vertex gives both.
        let (mut left_leg, mut right_leg);
        if s < 0.0 && dist_sq_line <= radius_sq {
            if !vertices[first].convex {
                continue;
            }
            second = first;
            left_leg = tangent(relative1, dist_sq1, radius, 1.0);
            right_leg = tangent(relative1, dist_sq1, radius, -1.0);
        } else if s > 1.0 && dist_sq_line <= radius_sq {
            if !vertices[second].convex {
                continue;
            }
            first = second;
            left_leg = tangent(relative2, dist_sq2, radius, 1.0);
            right_leg = tangent(relative2, dist_sq2, radius, -1.0);
        } else {
            // A non-convex vertex extends the cut-off line instead of bending a leg.
            left_leg = if vertices[first].convex {
                tangent(relative1, dist_sq1, radius, 1.0)
            } else {
                -vertices[first].direction
            };
            right_leg = if vertices[second].convex {
                tangent(relative2, dist_sq2, radius, -1.0)
            } else {
                vertices[first].direction
            };
        }

        // A leg may not point into the neighbouring edge; then that edge's cut-off bounds it,
        // and a velocity projected on such a "foreign" leg adds no line: the neighbouring edge
        // adds it. Not so when the edge is seen obliquely (one vertex makes the whole velocity
        // obstacle): both edges at that vertex then see the same single-vertex obstacle and
        // each leaves the foreign leg to the other. [`Variant::Corrected`] keeps the leg then;
        // it is the neighbouring edge's cut-off line, which is what RVO2 meant to rely on.
        let left_neighbor = vertices[first].previous;
        let mut left_foreign = false;
        let mut right_foreign = false;
        if vertices[first].convex && det(left_leg, -vertices[left_neighbor].direction) >= 0.0 {
            left_leg = -vertices[left_neighbor].direction;
            left_foreign = true;
        }
        if vertices[second].convex && det(right_leg, vertices[second].direction) <= 0.0 {
            right_leg = vertices[second].direction;
            right_foreign = true;
        }

        let left_cutoff = inv_horizon * (vertices[first].point - robot.position);
        let right_cutoff = inv_horizon * (vertices[second].point - robot.position);
        let cutoff_vector = right_cutoff - left_cutoff;
        let single_vertex = first == second;
        let keep_foreign = single_vertex && robot.variant == Variant::Corrected;

        let t = if single_vertex {
            0.5
        } else {
            (velocity - left_cutoff).dot(cutoff_vector) / cutoff_vector.length_squared()
        };
        let t_left = (velocity - left_cutoff).dot(left_leg);
        let t_right = (velocity - right_cutoff).dot(right_leg);

        if (t < 0.0 && t_left < 0.0) || (single_vertex && t_left < 0.0 && t_right < 0.0) {
            // Nearest is the left cut-off circle.
            let unit_w = (velocity - left_cutoff).normalize();
            lines.push(Line {
                direction: Vec2::new(unit_w.y, -unit_w.x),
                point: left_cutoff + radius * inv_horizon * unit_w,
            });
            continue;
        }
        if t > 1.0 && t_right < 0.0 {
            let unit_w = (velocity - right_cutoff).normalize();
            lines.push(Line {
                direction: Vec2::new(unit_w.y, -unit_w.x),
                point: right_cutoff + radius * inv_horizon * unit_w,
            });
            continue;
        }

        let dist_sq_cutoff = if t < 0.0 || t > 1.0 || single_vertex {
            f32::INFINITY
        } else {
            (velocity - (left_cutoff + t * cutoff_vector)).length_squared()
        };
        let dist_sq_left = if t_left < 0.0 {
            f32::INFINITY
        } else {
            (velocity - (left_cutoff + t_left * left_leg)).length_squared()
        };
        let dist_sq_right = if t_right < 0.0 {
            f32::INFINITY
        } else {
            (velocity - (right_cutoff + t_right * right_leg)).length_squared()
        };

        let offset = |direction: Vec2| radius * inv_horizon * Vec2::new(-direction.y, direction.x);
        if dist_sq_cutoff <= dist_sq_left && dist_sq_cutoff <= dist_sq_right {
            let direction = -vertices[first].direction;
            lines.push(Line {
                direction,
                point: left_cutoff + offset(direction),
            });
        } else if dist_sq_left <= dist_sq_right {
            if !left_foreign || keep_foreign {
                lines.push(Line {
                    direction: left_leg,
                    point: left_cutoff + offset(left_leg),
                });
            }
        } else if !right_foreign || keep_foreign {
            let direction = -right_leg;
            lines.push(Line {
                direction,
                point: right_cutoff + offset(direction),
            });
        }
    }
}

/// RVO2's `Agent::computeNewVelocity`: obstacle lines (hard constraints) for `obstacle_edges`,
/// robot lines for `neighbors`, then the linear programs. `neighbors` should be nearest first,
/// as RVO2 orders them; the result only depends on the order when the program is infeasible.
pub fn compute_new_velocity(
    robot: &Robot,
    obstacles: &ObstacleSet,
    obstacle_edges: &[usize],
    neighbors: &[Neighbor],
    time_step: f32,
    workspace: &mut Workspace,
) -> Decision {
    let lines = &mut workspace.lines;
    lines.clear();
    obstacle_lines(robot, obstacles, obstacle_edges, lines);
    let hard_lines = lines.len();
    let mut degenerate_lines = 0;
    for neighbor in neighbors {
        match robot_line(robot, neighbor, time_step) {
            Some(line) => lines.push(line),
            None => degenerate_lines += 1,
        }
    }
    let reachable = robot.velocity_reach.map(|radius| linear_program::Disc {
        center: robot.velocity,
        radius,
    });
    let (velocity, used_fallback) = linear_program::solve(
        lines,
        hard_lines,
        linear_program::Region::new(robot.max_speed, reachable),
        robot.preferred_velocity,
        &mut workspace.projected,
    );
    Decision {
        velocity: if velocity.is_finite() { velocity } else { Vec2::ZERO },
        used_fallback,
        degenerate_lines,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot(
        position: Vec2,
        velocity: Vec2,
        preferred: Vec2,
        radius: f32,
        max_speed: f32,
        horizon: f32,
        variant: Variant,
    ) -> Robot {
        Robot {
            position,
            velocity,
            preferred_velocity: preferred,
            radius,
            max_speed,
            time_horizon: horizon,
            time_horizon_obst: horizon,
            variant,
            velocity_reach: None,
        }
    }

    fn decide(robot: &Robot, polygon: &[Vec2]) -> (Decision, Vec<Line>) {
        let obstacles = ObstacleSet::new([polygon]);
        let mut near = Vec::new();
        select_obstacle_neighbors(
            &obstacles,
            robot.position,
            robot.time_horizon_obst * robot.max_speed + robot.radius,
            &mut near,
        );
        let edges: Vec<usize> = near.iter().map(|&(_, edge)| edge).collect();
        let mut workspace = Workspace::default();
        let decision = compute_new_velocity(robot, &obstacles, &edges, &[], 0.1, &mut workspace);
        (decision, workspace.lines)
    }

    /// A robot touching a corner whose edge distance rounds to just outside its radius: RVO2
    /// takes the square root of a negative number there and loses the obstacle (NaN line).
    #[test]
    // The recorded case, with the digits it was printed with.
    #[allow(clippy::excessive_precision)]
    fn touching_a_corner_gives_no_nan_line() {
        let triangle = [
            Vec2::new(-0.40543997, 3.132277),
            Vec2::new(-2.5099113, -1.9172603),
            Vec2::new(2.9153516, -1.2150165),
        ];
        for variant in [Variant::Rvo2, Variant::Corrected] {
            let r = robot(
                Vec2::new(-3.268925905227661, -1.6007579565048218),
                Vec2::new(-0.002637503668665886, -0.0063285124488174915),
                Vec2::new(0.5093084573745728, -0.21965555846691132),
                0.8223606,
                0.5546563,
                4.5117245,
                variant,
            );
            let (decision, lines) = decide(&r, &triangle);
            assert_eq!(lines.len(), 1, "{variant:?}");
            assert!(
                lines.iter().all(|l| l.point.is_finite() && l.direction.is_finite()),
                "{lines:?}"
            );
            // The corner is straight ahead: the robot may not drive into it.
            let toward_corner = (triangle[1] - r.position).normalize();
            assert!(
                decision.velocity.dot(toward_corner) <= 1e-4,
                "{variant:?}: {decision:?}"
            );
        }
    }

    /// A robot grazing a convex corner seen obliquely from both of its edges: RVO2 leaves the
    /// foreign leg to the other edge on both, so no line stops it; the corrected rules keep it.
    #[test]
    #[allow(clippy::excessive_precision)]
    fn oblique_corner_keeps_its_foreign_leg() {
        let hexagon = [
            [4.104968, 4.3058696],
            [-1.6765087, 5.707941],
            [-5.7814765, 1.4020714],
            [-4.1049676, -4.30587],
            [1.6765078, -5.7079415],
            [5.7814765, -1.4020709],
        ]
        .map(|p: [f32; 2]| Vec2::from(p));
        let state = |variant| {
            robot(
                Vec2::new(-6.157070159912109, 1.7030820846557617),
                Vec2::new(0.2969891130924225, 0.4438490867614746),
                Vec2::new(0.6618537902832031, 0.19807571172714233),
                0.4795544,
                0.69085777,
                1.5310596,
                variant,
            )
        };
        let (rvo2, rvo2_lines) = decide(&state(Variant::Rvo2), &hexagon);
        assert!(rvo2_lines.is_empty(), "RVO2's rule drops both legs: {rvo2_lines:?}");
        assert_eq!(rvo2.velocity, state(Variant::Rvo2).preferred_velocity);

        let corrected = state(Variant::Corrected);
        let (decision, lines) = decide(&corrected, &hexagon);
        assert!(!lines.is_empty());
        // Within one step the robot stays clear of the corner.
        let corner = hexagon[2];
        let after = corrected.position + decision.velocity * 0.1451063;
        assert!(after.distance(corner) >= corrected.radius - 1e-4, "{decision:?}");
    }

    /// Two robots that overlap by rounding only are touching, not colliding, under the
    /// corrected rules: they may slide past but not approach.
    #[test]
    fn rounding_overlap_is_contact_not_collision() {
        let me = robot(
            Vec2::ZERO,
            Vec2::new(1.0, 0.0),
            Vec2::new(1.0, 0.0),
            1.0,
            2.0,
            5.0,
            Variant::Corrected,
        );
        let other = Neighbor::reciprocal(Vec2::new(0.0, 2.0 - 1e-6), Vec2::ZERO, 1.0);
        let line = robot_line(&me, &other, 0.5).unwrap();
        // Sliding sideways is allowed, approaching is not.
        assert!(line.violation(Vec2::new(1.0, 0.0)) <= 1e-6, "{line:?}");
        assert!(line.violation(Vec2::new(0.0, 0.5)) > 0.0, "{line:?}");
        // RVO2 treats it as a collision and wants them apart within the step instead.
        let rvo2 = robot_line(
            &Robot {
                variant: Variant::Rvo2,
                ..me
            },
            &other,
            0.5,
        )
        .unwrap();
        assert_ne!(rvo2, line);
    }

    #[test]
    fn responsibility_scales_the_share_of_avoidance() {
        let me = robot(
            Vec2::ZERO,
            Vec2::new(1.0, 0.0),
            Vec2::new(1.0, 0.0),
            0.5,
            2.0,
            5.0,
            Variant::Corrected,
        );
        let head_on = |responsibility| Neighbor {
            responsibility,
            ..Neighbor::reciprocal(Vec2::new(4.0, 0.1), Vec2::new(-1.0, 0.0), 0.5)
        };
        let half = robot_line(&me, &head_on(0.5), 0.1).unwrap();
        let all = robot_line(&me, &head_on(1.0), 0.1).unwrap();
        let none = robot_line(&me, &head_on(0.0), 0.1).unwrap();
        // The line moves from the current velocity (none) by u/2 (half) to u (all).
        assert!((none.point - me.velocity).length() < 1e-6);
        assert!(((half.point - none.point) * 2.0 - (all.point - none.point)).length() < 1e-5);
        assert_eq!(half.direction, all.direction);
    }

    #[test]
    fn predicted_velocity_replaces_the_known_one() {
        let me = robot(
            Vec2::ZERO,
            Vec2::new(1.0, 0.0),
            Vec2::new(1.0, 0.0),
            0.5,
            2.0,
            5.0,
            Variant::Corrected,
        );
        let known = Neighbor::reciprocal(Vec2::new(4.0, 0.1), Vec2::new(-1.0, 0.0), 0.5);
        let predicted = Neighbor {
            predicted_velocity: Some(Vec2::new(-2.0, 0.0)),
            ..known
        };
        let faster = Neighbor::reciprocal(Vec2::new(4.0, 0.1), Vec2::new(-2.0, 0.0), 0.5);
        assert_eq!(robot_line(&me, &predicted, 0.1), robot_line(&me, &faster, 0.1));
        assert_ne!(robot_line(&me, &predicted, 0.1), robot_line(&me, &known, 0.1));
    }

    /// With a velocity reach, the robot is only offered what it can take in one step, even
    /// when avoiding would want more: head-on at 10 m/s, at most 2 m/s of change.
    #[test]
    fn a_velocity_reach_keeps_the_choice_within_one_steps_acceleration() {
        let me = Robot {
            velocity_reach: Some(2.0),
            ..robot(
                Vec2::ZERO,
                Vec2::new(10.0, 0.0),
                Vec2::new(10.0, 0.0),
                2.0,
                10.0,
                2.0,
                Variant::Corrected,
            )
        };
        let oncoming = Neighbor::reciprocal(Vec2::new(12.0, 0.5), Vec2::new(-10.0, 0.0), 2.0);
        let mut workspace = Workspace::default();
        let free = compute_new_velocity(
            &Robot {
                velocity_reach: None,
                ..me
            },
            &ObstacleSet::default(),
            &[],
            &[oncoming],
            0.1,
            &mut workspace,
        );
        assert!(
            (free.velocity - me.velocity).length() > 2.5,
            "RVO2 asks for more than a step: {free:?}"
        );
        let reachable = compute_new_velocity(&me, &ObstacleSet::default(), &[], &[oncoming], 0.1, &mut workspace);
        assert!(
            (reachable.velocity - me.velocity).length() <= 2.0 + 1e-4,
            "{reachable:?}"
        );
        assert!(reachable.velocity.length() <= 10.0 + 1e-4, "{reachable:?}");
    }

    #[test]
    fn coincident_robots_give_a_degenerate_line_not_nan() {
        let me = robot(Vec2::ONE, Vec2::ZERO, Vec2::new(1.0, 0.0), 0.5, 2.0, 5.0, Variant::Rvo2);
        let twin = Neighbor::reciprocal(Vec2::ONE, Vec2::ZERO, 0.5);
        let mut workspace = Workspace::default();
        let decision = compute_new_velocity(&me, &ObstacleSet::default(), &[], &[twin], 0.1, &mut workspace);
        assert_eq!(decision.degenerate_lines, 1);
        assert!(decision.velocity.is_finite());
    }
}
