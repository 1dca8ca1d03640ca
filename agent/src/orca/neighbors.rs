//! Which robots and obstacle edges a robot takes into account, chosen as RVO2 chooses them:
//! up to `max_neighbors` nearest robots strictly within `neighbor_dist`, and every obstacle edge
//! that faces the robot within `time_horizon_obst * max_speed + radius`, nearest first.

use glam::Vec2;

use super::obstacles::{ObstacleSet, left_of};

/// The nearest candidates seen so far, at most `capacity` of them, strictly within the range,
/// sorted by squared distance and then by id. RVO2 keeps the nearest the same way (its
/// `insertAgentNeighbor`); breaking ties by id makes the result independent of the order in
/// which candidates are offered, so a grid search and a plain scan choose alike.
#[derive(Clone, Debug, Default)]
pub struct NearestNeighbors {
    entries: Vec<(f32, usize)>,
    capacity: usize,
    range_sq: f32,
}

impl NearestNeighbors {
    /// Starts a search for up to `capacity` neighbours strictly closer than `range`.
    pub fn reset(&mut self, capacity: usize, range: f32) {
        self.entries.clear();
        self.capacity = capacity;
        self.range_sq = range * range;
    }

    /// Offers candidate `id` at squared distance `dist_sq`.
    #[inline]
    pub fn offer(&mut self, dist_sq: f32, id: usize) {
        if !(dist_sq < self.range_sq) || self.capacity == 0 {
            return;
        }
        let key = (dist_sq, id);
        let before = |a: (f32, usize), b: (f32, usize)| a.0 < b.0 || (a.0 == b.0 && a.1 < b.1);
        if self.entries.len() == self.capacity {
            let last = self.entries[self.entries.len() - 1];
            if !before(key, last) {
                return;
            }
            self.entries.pop();
        }
        self.entries.push(key);
        let mut i = self.entries.len() - 1;
        while i != 0 && before(key, self.entries[i - 1]) {
            self.entries[i] = self.entries[i - 1];
            i -= 1;
        }
        self.entries[i] = key;
    }

    /// The squared distance beyond which no candidate can enter any more.
    #[inline]
    pub fn reach_sq(&self) -> f32 {
        if self.entries.len() == self.capacity && self.capacity > 0 {
            self.entries[self.entries.len() - 1].0
        } else {
            self.range_sq
        }
    }

    /// The neighbours found, nearest first, as (squared distance, id).
    pub fn entries(&self) -> &[(f32, usize)] {
        &self.entries
    }

    /// The ids found, nearest first.
    pub fn ids(&self) -> impl ExactSizeIterator<Item = usize> + '_ {
        self.entries.iter().map(|&(_, id)| id)
    }
}

/// Fills `out` with the obstacle edges (by first vertex) that a robot at `position` must
/// consider within `range`, nearest first. Only edges the robot is strictly on the outer side
/// of count, as in RVO2's obstacle tree query.
pub fn select_obstacle_neighbors(
    obstacles: &ObstacleSet,
    position: Vec2,
    range: f32,
    out: &mut Vec<(f32, usize)>,
) {
    out.clear();
    let range_sq = range * range;
    let vertices = obstacles.vertices();
    for (index, vertex) in vertices.iter().enumerate() {
        let next = vertices[vertex.next].point;
        if left_of(vertex.point, next, position) >= 0.0 {
            continue;
        }
        let dist_sq = obstacles.edge_distance_squared(index, position);
        if dist_sq < range_sq {
            out.push((dist_sq, index));
            let mut i = out.len() - 1;
            while i != 0 && dist_sq < out[i - 1].0 {
                out[i] = out[i - 1];
                i -= 1;
            }
            out[i] = (dist_sq, index);
        }
    }
}

/// A uniform hash grid over robot positions, rebuilt every tick, for neighbour queries in
/// O(neighbours) instead of O(robots). Cells are `cell_size` wide (the largest neighbour
/// distance, so a query touches at most 3 x 3 cells); cells hash into a table twice the number
/// of robots, and an entry keeps its cell so that hash collisions never give duplicates.
#[derive(Clone, Debug, Default)]
pub struct NeighborGrid {
    cell_size: f32,
    inv_cell_size: f32,
    mask: usize,
    /// bucket b holds entries[starts[b]..starts[b + 1]].
    starts: Vec<u32>,
    entries: Vec<GridEntry>,
}

#[derive(Clone, Copy, Debug, Default)]
struct GridEntry {
    cell: (i32, i32),
    position: Vec2,
    id: u32,
}

impl NeighborGrid {
    /// Rebuilds the grid for `positions` with cells `cell_size` wide (must be > 0 and finite).
    pub fn rebuild(&mut self, positions: &[Vec2], cell_size: f32) {
        self.cell_size = cell_size;
        self.inv_cell_size = 1.0 / cell_size;
        let buckets = (positions.len() * 2).next_power_of_two().max(16);
        self.mask = buckets - 1;
        self.starts.clear();
        self.starts.resize(buckets + 1, 0);
        for &position in positions {
            let bucket = self.bucket(self.cell_of(position));
            self.starts[bucket + 1] += 1;
        }
        for b in 0..buckets {
            self.starts[b + 1] += self.starts[b];
        }
        self.entries.clear();
        self.entries.resize(positions.len(), GridEntry::default());
        // Counting sort; `fill` is where the next entry of each bucket goes.
        let mut fill: Vec<u32> = self.starts[..buckets].to_vec();
        for (id, &position) in positions.iter().enumerate() {
            let cell = self.cell_of(position);
            let bucket = self.bucket(cell);
            self.entries[fill[bucket] as usize] = GridEntry {
                cell,
                position,
                id: id as u32,
            };
            fill[bucket] += 1;
        }
    }

    #[inline]
    fn cell_of(&self, position: Vec2) -> (i32, i32) {
        // Saturating casts: far-away positions share the edge cells, which stays correct.
        (
            (position.x * self.inv_cell_size).floor() as i32,
            (position.y * self.inv_cell_size).floor() as i32,
        )
    }

    #[inline]
    fn bucket(&self, cell: (i32, i32)) -> usize {
        let h = (cell.0 as u32 as u64).wrapping_mul(0x9E37_79B1_85EB_CA87)
            ^ (cell.1 as u32 as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
        ((h >> 32) as usize) & self.mask
    }

    /// Offers every robot other than `exclude` near `position` to `nearest`, whose range must
    /// not exceed the cell size.
    pub fn query(&self, position: Vec2, exclude: usize, nearest: &mut NearestNeighbors) {
        let (cx, cy) = self.cell_of(position);
        // Ranges, not offsets, so that saturated edge cells are never visited twice.
        for y in cy.saturating_sub(1)..=cy.saturating_add(1) {
            for x in cx.saturating_sub(1)..=cx.saturating_add(1) {
                let cell = (x, y);
                let bucket = self.bucket(cell);
                let range = self.starts[bucket] as usize..self.starts[bucket + 1] as usize;
                for entry in &self.entries[range] {
                    if entry.cell != cell || entry.id as usize == exclude {
                        continue;
                    }
                    nearest.offer((position - entry.position).length_squared(), entry.id as usize);
                }
            }
        }
    }
}
