//! Plane geometry the scenario checks and the collision tests share.

use glam::Vec2;

/// The signed area of a polygon, positive when counter-clockwise.
pub fn signed_area(vertices: &[Vec2]) -> f32 {
    let mut twice = 0.0_f64;
    for (i, a) in vertices.iter().enumerate() {
        let b = vertices[(i + 1) % vertices.len()];
        twice += f64::from(a.x) * f64::from(b.y) - f64::from(b.x) * f64::from(a.y);
    }
    (twice / 2.0) as f32
}

/// Squared distance from `point` to the segment from `a` to `b`.
pub fn segment_distance_squared(a: Vec2, b: Vec2, point: Vec2) -> f32 {
    let along = b - a;
    let length_sq = along.length_squared();
    let t = if length_sq > 0.0 {
        ((point - a).dot(along) / length_sq).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (point - (a + t * along)).length_squared()
}

/// Whether `point` is inside the polygon (even-odd rule; a wall of 2 vertices has no inside).
pub fn polygon_contains(vertices: &[Vec2], point: Vec2) -> bool {
    if vertices.len() < 3 {
        return false;
    }
    let mut inside = false;
    let mut j = vertices.len() - 1;
    for i in 0..vertices.len() {
        let (a, b) = (vertices[i], vertices[j]);
        if (a.y > point.y) != (b.y > point.y) && point.x < (b.x - a.x) * (point.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Distance from `point` to the polygon's boundary, negative inside.
pub fn polygon_signed_distance(vertices: &[Vec2], point: Vec2) -> f32 {
    let nearest = (0..vertices.len())
        .map(|i| segment_distance_squared(vertices[i], vertices[(i + 1) % vertices.len()], point))
        .fold(f32::INFINITY, f32::min)
        .sqrt();
    if polygon_contains(vertices, point) {
        -nearest
    } else {
        nearest
    }
}

/// The regular polygon of `sides` (counter-clockwise) whose inscribed circle is the disc: it
/// holds the whole disc, so avoiding the polygon avoids the disc.
pub fn circumscribed_polygon(center: Vec2, radius: f32, sides: u32) -> Vec<Vec2> {
    let sides = sides.max(3);
    let step = std::f64::consts::TAU / f64::from(sides);
    let corner = f64::from(radius) / (step / 2.0).cos();
    (0..sides)
        .map(|i| {
            let angle = step * f64::from(i);
            center + Vec2::new((corner * angle.cos()) as f32, (corner * angle.sin()) as f32)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Vec<Vec2> {
        vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(2.0, 2.0),
            Vec2::new(0.0, 2.0),
        ]
    }

    #[test]
    fn counter_clockwise_area_is_positive() {
        assert_eq!(signed_area(&square()), 4.0);
        let mut clockwise = square();
        clockwise.reverse();
        assert_eq!(signed_area(&clockwise), -4.0);
    }

    #[test]
    fn signed_distance_inside_and_outside() {
        assert_eq!(polygon_signed_distance(&square(), Vec2::new(1.0, 1.0)), -1.0);
        assert_eq!(polygon_signed_distance(&square(), Vec2::new(5.0, 1.0)), 3.0);
    }

    #[test]
    fn circumscribed_polygon_holds_the_disc() {
        let polygon = circumscribed_polygon(Vec2::new(3.0, -1.0), 2.0, 8);
        assert!(signed_area(&polygon) > 0.0);
        for i in 0..360 {
            let angle = (i as f32).to_radians();
            let on_circle = Vec2::new(3.0, -1.0) + 2.0 * Vec2::new(angle.cos(), angle.sin());
            assert!(polygon_signed_distance(&polygon, on_circle) <= 1e-5);
        }
    }
}
