//! Static obstacles as RVO2 sees them: every polygon becomes a ring of vertices, each vertex
//! starting the edge to the next one, with its direction and whether the polygon is convex there.
//! A polygon of two vertices is a wall: two edges of opposite direction, both ends convex.

use glam::Vec2;

use super::linear_program::det;

/// One vertex of an obstacle polygon and the edge that leaves it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObstacleVertex {
    /// Where the vertex is.
    pub point: Vec2,
    /// Unit direction of the edge from this vertex to `next`.
    pub direction: Vec2,
    /// Index of the next vertex of the same polygon.
    pub next: usize,
    /// Index of the previous vertex of the same polygon.
    pub previous: usize,
    /// Whether the polygon is convex at this vertex (RVO2's `isConvex_`).
    pub convex: bool,
}

/// RVO2's `leftOf`: positive when `c` is left of the line from `a` to `b`.
#[inline]
pub fn left_of(a: Vec2, b: Vec2, c: Vec2) -> f32 {
    det(a - c, b - a)
}

/// All static obstacles of a scenario, as one vertex array.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObstacleSet {
    vertices: Vec<ObstacleVertex>,
}

impl ObstacleSet {
    /// Builds the set from polygons, each counter-clockwise (walls of 2 vertices allowed).
    /// Polygons of fewer than two vertices are skipped, as RVO2 does.
    pub fn new<'a>(polygons: impl IntoIterator<Item = &'a [Vec2]>) -> Self {
        let mut set = Self::default();
        for polygon in polygons {
            set.add_polygon(polygon);
        }
        set
    }

    /// Adds one polygon (RVO2's `addObstacle`).
    pub fn add_polygon(&mut self, polygon: &[Vec2]) {
        let count = polygon.len();
        if count < 2 {
            return;
        }
        let first = self.vertices.len();
        for i in 0..count {
            let previous = if i == 0 { count - 1 } else { i - 1 };
            let next = if i + 1 == count { 0 } else { i + 1 };
            let convex = count == 2 || left_of(polygon[previous], polygon[i], polygon[next]) >= 0.0;
            self.vertices.push(ObstacleVertex {
                point: polygon[i],
                direction: (polygon[next] - polygon[i]).normalize(),
                next: first + next,
                previous: first + previous,
                convex,
            });
        }
    }

    /// The vertices; an edge is identified by the index of its first vertex.
    pub fn vertices(&self) -> &[ObstacleVertex] {
        &self.vertices
    }

    /// Whether there are no obstacles.
    pub fn is_empty(&self) -> bool {
        self.vertices.is_empty()
    }

    /// Squared distance from `position` to the edge that starts at `vertex`.
    pub fn edge_distance_squared(&self, vertex: usize, position: Vec2) -> f32 {
        let a = self.vertices[vertex].point;
        let b = self.vertices[self.vertices[vertex].next].point;
        let along = b - a;
        let r = (position - a).dot(along) / along.length_squared();
        if r < 0.0 {
            (position - a).length_squared()
        } else if r > 1.0 {
            (position - b).length_squared()
        } else {
            (position - (a + r * along)).length_squared()
        }
    }
}
