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
pub fn select_obstacle_neighbors(obstacles: &ObstacleSet, position: Vec2, range: f32, out: &mut Vec<(f32, usize)>) {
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
/// O(neighbours) instead of O(robots). Cells hash into a table twice the number of robots,
/// and an entry keeps its cell so that hash collisions never give duplicates.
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

    /// Rebuilds with cells at most `max_cell` wide, halving them (down to a quarter) while a
    /// robot shares its cell with more than `crowding` others on average: sparse swarms keep
    /// few, wide cells, crowds get fine ones that the query can skip.
    pub fn rebuild_adaptive(&mut self, positions: &[Vec2], max_cell: f32, crowding: f32) {
        let mut cell_size = max_cell;
        for _ in 0..3 {
            self.rebuild(positions, cell_size);
            if self.mean_cell_company() <= crowding {
                return;
            }
            cell_size *= 0.5;
        }
        self.rebuild(positions, cell_size);
    }

    /// The width of the cells.
    pub fn cell_size(&self) -> f32 {
        self.cell_size
    }

    /// How many robots a robot's bucket holds on average (its cell and any that hash with it).
    fn mean_cell_company(&self) -> f32 {
        if self.entries.is_empty() {
            return 0.0;
        }
        let squares: u64 = self.starts.windows(2).map(|w| u64::from(w[1] - w[0]).pow(2)).sum();
        squares as f32 / self.entries.len() as f32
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

    /// Offers every robot other than `exclude` that could be among the nearest of `position`
    /// to `nearest`. Cells are visited ring by ring outward from the robot's own, and a cell
    /// that lies wholly beyond the current reach (which shrinks once `nearest` is full) is
    /// skipped, so a crowded query looks at few more robots than it keeps.
    pub fn query(&self, position: Vec2, exclude: usize, nearest: &mut NearestNeighbors) {
        if self.entries.is_empty() {
            return;
        }
        let (cx, cy) = self.cell_of(position);
        let rings = (nearest.reach_sq().sqrt() * self.inv_cell_size).ceil().min(1.0e6) as i32 + 1;
        for ring in 0..=rings {
            // Every cell of this ring is at least (ring - 1) cells away.
            let gap = (ring - 1).max(0) as f32 * self.cell_size;
            if gap * gap >= nearest.reach_sq() {
                break;
            }
            for y in cy.saturating_sub(ring)..=cy.saturating_add(ring) {
                let on_edge = y == cy.saturating_sub(ring) || y == cy.saturating_add(ring);
                let mut x = cx.saturating_sub(ring);
                let last = cx.saturating_add(ring);
                loop {
                    self.offer_cell((x, y), position, exclude, nearest);
                    if x >= last {
                        break;
                    }
                    // Inside the ring only its two ends belong to it.
                    x = if on_edge || x != cx.saturating_sub(ring) {
                        x + 1
                    } else {
                        last
                    };
                }
            }
        }
    }

    #[inline]
    fn offer_cell(&self, cell: (i32, i32), position: Vec2, exclude: usize, nearest: &mut NearestNeighbors) {
        // Squared distance from the position to the cell's square.
        let low = Vec2::new(cell.0 as f32, cell.1 as f32) * self.cell_size;
        let outside = (low - position)
            .max(position - (low + Vec2::splat(self.cell_size)))
            .max(Vec2::ZERO);
        if outside.length_squared() >= nearest.reach_sq() {
            return;
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The grid finds exactly the neighbours a scan of every robot finds.
        #[test]
        fn grid_query_equals_a_full_scan(
            points in prop::collection::vec((-50.0f32..50.0, -50.0f32..50.0), 1..200),
            cell_size in 0.5f32..20.0,
            range in 0.0f32..40.0,
            capacity in 0usize..12,
        ) {
            let positions: Vec<Vec2> = points.iter().map(|&(x, y)| Vec2::new(x, y)).collect();
            let mut grid = NeighborGrid::default();
            grid.rebuild(&positions, cell_size);
            let (mut from_grid, mut from_scan) = (NearestNeighbors::default(), NearestNeighbors::default());
            for (id, &position) in positions.iter().enumerate() {
                from_grid.reset(capacity, range);
                grid.query(position, id, &mut from_grid);
                from_scan.reset(capacity, range);
                for (other, &p) in positions.iter().enumerate() {
                    if other != id {
                        from_scan.offer((position - p).length_squared(), other);
                    }
                }
                prop_assert_eq!(from_grid.entries(), from_scan.entries());
            }
        }
    }

    #[test]
    fn keeps_the_nearest_and_breaks_ties_by_id() {
        let mut nearest = NearestNeighbors::default();
        nearest.reset(2, 10.0);
        for (dist_sq, id) in [(9.0, 5), (4.0, 7), (4.0, 3), (99.0, 1), (100.0, 2)] {
            nearest.offer(dist_sq, id);
        }
        assert_eq!(nearest.entries(), &[(4.0, 3), (4.0, 7)]);
    }
}
