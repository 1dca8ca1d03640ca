//! Shortest paths among the static obstacles: a grid of them, each free cell knowing how far
//! the nearest wall is, and A* over the cells a disc fits in, its path then pulled straight
//! wherever the disc can see along it. Every robot plans for itself from the scenario it was
//! given (the walls are known to all, as a map is: `agent::navigate`); a walking person's
//! route is planned here when the scenario is read. Pure, no IO.
//!
//! A cell is a wall if an obstacle edge crosses it (sampled at a quarter cell) or its centre
//! is inside an obstacle, and a free cell's clearance is the distance from its centre to the
//! nearest wall cell's centre less half a cell's diagonal: no more than the true distance from
//! its centre, though a point elsewhere in the cell may be up to that much closer to a wall.
//! A cell is open to a robot whose radius its clearance holds; cells with less than `radius +
//! clearance` cost more, so paths keep the planner's clearance from walls where there is room.
//! The path is a guide: ORCA keeps the robot off the walls.

use crate::map::MAX_CELLS;
use crate::scenario::Scenario;
use glam::Vec2;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Cells of less than the wanted clearance cost this many times their length.
const TIGHT_COST: f32 = 3.0;

/// Why a robot has no path.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The grid over the scenario would have too many cells.
    #[error(
        "a planning grid of {columns} x {rows} cells of {resolution} m is more than the {MAX_CELLS} allowed: set a coarser [planner] resolution"
    )]
    GridTooLarge {
        /// Cells per row.
        columns: usize,
        /// Rows.
        rows: usize,
        /// The cell (m).
        resolution: f32,
    },
    /// No cell near the start or the goal has room for the robot.
    #[error("robot {robot}: no room for a robot of radius {radius} m near ({}, {})", at.x, at.y)]
    NoRoom {
        /// The robot.
        robot: usize,
        /// Its radius (m).
        radius: f32,
        /// The start or goal.
        at: Vec2,
    },
    /// Start and goal are not connected by cells the robot fits through.
    #[error(
        "robot {robot}: no path from ({}, {}) to its goal ({}, {}) wide enough for its radius {radius} m",
        start.x, start.y, goal.x, goal.y
    )]
    NoPath {
        /// The robot.
        robot: usize,
        /// Its radius (m).
        radius: f32,
        /// Where it starts.
        start: Vec2,
        /// Where it is going.
        goal: Vec2,
    },
}

/// The static obstacles of a scenario as cells, with each cell's clearance.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanningGrid {
    columns: usize,
    rows: usize,
    resolution: f32,
    origin: Vec2,
    /// Distance from the cell's centre to the nearest wall (m), at most the true one; negative
    /// in walls.
    clearance: Vec<f32>,
}

/// A cell index and its A* priority, ordered so that the heap pops the lowest first.
#[derive(Clone, Copy, PartialEq)]
struct Open {
    estimate: f32,
    /// The cost to the cell when it was pushed: a popped entry whose cost is above the cell's
    /// best is stale.
    cost: f32,
    cell: usize,
}

impl Eq for Open {}

impl Ord for Open {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .estimate
            .total_cmp(&self.estimate)
            .then(other.cell.cmp(&self.cell))
    }
}

impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The lower-left and upper-right corners of the box around `points`.
fn bounding_box(points: impl IntoIterator<Item = Vec2>) -> (Vec2, Vec2) {
    points
        .into_iter()
        .fold((Vec2::INFINITY, Vec2::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p), hi.max(p))
        })
}

/// A path's length (m).
pub fn path_length(path: &[Vec2]) -> f32 {
    path.windows(2).map(|pair| pair[0].distance(pair[1])).sum()
}

impl PlanningGrid {
    /// The grid of `scenario`'s static obstacles: over its map, or else over everything it
    /// holds (obstacles, starts, goals) and a margin; cells of the scenario's `[planner]
    /// resolution`, else the map's, else half the smallest robot radius.
    pub fn of(scenario: &Scenario) -> Result<PlanningGrid, PlanError> {
        let smallest = scenario
            .robots
            .iter()
            .map(|r| r.params.radius)
            .fold(f32::INFINITY, f32::min);
        let resolution = scenario
            .planner
            .resolution
            .or(scenario.map.as_ref().map(|map| map.resolution))
            .unwrap_or(0.5 * smallest);
        let polygons = scenario.obstacle_polygons();
        let (lower, upper) = match &scenario.map {
            Some(map) => (map.lower, map.upper),
            None => {
                let widest = scenario.robots.iter().map(|r| r.params.radius).fold(0.0, f32::max);
                let points = polygons
                    .iter()
                    .flatten()
                    .copied()
                    .chain(scenario.robots.iter().flat_map(|r| [r.start, r.goal]));
                let (lower, upper) = bounding_box(points);
                let margin = Vec2::splat(4.0 * widest + 2.0 * resolution);
                (lower - margin, upper + margin)
            }
        };
        let size = (upper - lower) / resolution;
        let (columns, rows) = (size.x.ceil().max(1.0) as usize, size.y.ceil().max(1.0) as usize);
        if !(size.x.is_finite() && size.y.is_finite()) || columns.saturating_mul(rows) > MAX_CELLS {
            return Err(PlanError::GridTooLarge {
                columns,
                rows,
                resolution,
            });
        }
        let mut grid = PlanningGrid {
            columns,
            rows,
            resolution,
            origin: lower,
            clearance: Vec::new(),
        };
        let mut walls = vec![false; columns * rows];
        for polygon in &polygons {
            grid.rasterize(polygon, &mut walls);
        }
        // Less half a cell's diagonal: the wall cell's nearest point may be its corner.
        grid.clearance = distances(&walls, columns, rows)
            .into_iter()
            .map(|cells| (cells - std::f64::consts::FRAC_1_SQRT_2) as f32 * resolution)
            .collect();
        Ok(grid)
    }

    /// The cell's side (m).
    pub fn resolution(&self) -> f32 {
        self.resolution
    }

    fn cell_of(&self, point: Vec2) -> Option<usize> {
        let at = (point - self.origin) / self.resolution;
        (at.x >= 0.0 && at.y >= 0.0 && (at.x as usize) < self.columns && (at.y as usize) < self.rows)
            .then(|| at.y as usize * self.columns + at.x as usize)
    }

    fn centre(&self, cell: usize) -> Vec2 {
        let (column, row) = (cell % self.columns, cell / self.columns);
        self.origin + (Vec2::new(column as f32, row as f32) + 0.5) * self.resolution
    }

    /// The clearance at `point` (m): that of the centre of its cell; negative in a wall, and
    /// outside the grid.
    pub fn clearance_at(&self, point: Vec2) -> f32 {
        self.cell_of(point).map_or(-1.0, |cell| self.clearance[cell])
    }

    /// Marks the cells `polygon` covers: each its centre inside, and each an edge crosses
    /// (the edges sampled at a quarter cell, nudged into the polygon so that an edge on a cell
    /// boundary marks the cell inside only).
    fn rasterize(&self, polygon: &[Vec2], walls: &mut [bool]) {
        if polygon.len() >= 3 {
            let (lo, hi) = bounding_box(polygon.iter().copied());
            let first = ((lo - self.origin) / self.resolution).floor().max(Vec2::ZERO);
            let last = ((hi - self.origin) / self.resolution).ceil();
            for row in first.y as usize..(last.y as usize).min(self.rows) {
                for column in first.x as usize..(last.x as usize).min(self.columns) {
                    let cell = row * self.columns + column;
                    if crate::geometry::polygon_contains(polygon, self.centre(cell)) {
                        walls[cell] = true;
                    }
                }
            }
        }
        let step = 0.25 * self.resolution;
        for (i, &a) in polygon.iter().enumerate() {
            let b = polygon[(i + 1) % polygon.len()];
            let along = b - a;
            let length = along.length();
            if length == 0.0 {
                continue;
            }
            let inward = if polygon.len() >= 3 {
                along.perp() / length * (1e-3 * self.resolution)
            } else {
                Vec2::ZERO
            };
            // Only the part over the grid (an edge may reach far past a map).
            let Some((from, to)) = self.clip(a, b) else {
                continue;
            };
            let samples = ((to - from) * length / step).ceil() as usize;
            for k in 0..=samples {
                let share = from + (to - from) * (k as f32 / samples.max(1) as f32);
                let point = a + along * share + inward;
                if let Some(cell) = self.cell_of(point) {
                    walls[cell] = true;
                }
            }
            if polygon.len() == 2 {
                break;
            }
        }
    }

    /// The shares of the segment from `a` to `b` between which it lies over the grid (and a
    /// cell around it): Liang and Barsky's clipping; `None` if it misses the grid.
    fn clip(&self, a: Vec2, b: Vec2) -> Option<(f32, f32)> {
        let lower = self.origin - self.resolution;
        let upper = self.origin + Vec2::new(self.columns as f32 + 1.0, self.rows as f32 + 1.0) * self.resolution;
        let along = b - a;
        let (mut from, mut to) = (0.0_f32, 1.0_f32);
        for (delta, start, low, high) in [(along.x, a.x, lower.x, upper.x), (along.y, a.y, lower.y, upper.y)] {
            if delta == 0.0 {
                if start < low || start > high {
                    return None;
                }
                continue;
            }
            let (t0, t1) = ((low - start) / delta, (high - start) / delta);
            from = from.max(t0.min(t1));
            to = to.min(t0.max(t1));
        }
        (from <= to).then_some((from, to))
    }

    /// The cells whose centres lie within `reach` of `point`.
    fn cells_within(&self, point: Vec2, reach: f32) -> impl Iterator<Item = usize> + '_ {
        let lower = ((point - reach - self.origin) / self.resolution)
            .floor()
            .max(Vec2::ZERO);
        let upper = ((point + reach - self.origin) / self.resolution).ceil();
        let columns = lower.x as usize..(upper.x.max(0.0) as usize).min(self.columns);
        let rows = lower.y as usize..(upper.y.max(0.0) as usize).min(self.rows);
        rows.flat_map(move |row| columns.clone().map(move |column| row * self.columns + column))
            .filter(move |&cell| self.centre(cell).distance(point) <= reach)
    }

    /// The nearest cell to `point` (within `reach` m) whose clearance holds `radius`.
    fn nearest_open(&self, point: Vec2, radius: f32, reach: f32, blocked: &[bool]) -> Option<usize> {
        self.cells_within(point, reach)
            .filter(|&cell| self.clearance[cell] >= radius && !blocked.get(cell).copied().unwrap_or(false))
            .min_by(|&a, &b| {
                let (da, db) = (self.centre(a).distance(point), self.centre(b).distance(point));
                da.total_cmp(&db).then(a.cmp(&b))
            })
    }

    /// Whether a robot of `radius` can go straight from `a` to `b`: every cell along the way
    /// has a clearance of at least `radius` (sampled at a quarter cell), or, within `radius`
    /// of `a`, at least the clearance at `a` (a robot pressed to a wall still sees the way
    /// out along it).
    pub fn sees(&self, a: Vec2, b: Vec2, radius: f32) -> bool {
        let near = radius.min(self.clearance_at(a));
        let samples = (a.distance(b) / (0.25 * self.resolution)).ceil().max(1.0) as usize;
        (0..=samples).all(|k| {
            let point = a.lerp(b, k as f32 / samples as f32);
            let keep = if point.distance(a) <= radius { near } else { radius };
            self.clearance_at(point) >= keep
        })
    }

    /// A path of waypoints from `start` to `goal` (both included) for robot `robot` of
    /// `radius`, keeping `radius + clearance` from walls where it can; `blockers` are discs
    /// (centre, radius) the path must also stay `radius` clear of (robots in the way).
    pub fn plan(
        &self,
        robot: usize,
        start: Vec2,
        goal: Vec2,
        radius: f32,
        clearance: f32,
        blockers: &[(Vec2, f32)],
    ) -> Result<Vec<Vec2>, PlanError> {
        let cells = self.columns * self.rows;
        let mut blocked = Vec::new();
        if !blockers.is_empty() {
            blocked = vec![false; cells];
            for &(centre, other) in blockers {
                for cell in self.cells_within(centre, other + radius) {
                    blocked[cell] = true;
                }
            }
        }
        // The start and goal are where the robot is and must be; their cells may lie a little
        // closer to walls than the grid's conservative clearance allows: the nearest open cell
        // within a robot's radius and two cells stands in for each.
        let reach = radius + 2.0 * self.resolution;
        let no_room = |at: Vec2| PlanError::NoRoom { robot, radius, at };
        let from = self
            .nearest_open(start, radius, reach, &blocked)
            .ok_or_else(|| no_room(start))?;
        let to = self
            .nearest_open(goal, radius, reach, &[])
            .ok_or_else(|| no_room(goal))?;
        let open = |cell: usize| self.clearance[cell] >= radius && !blocked.get(cell).copied().unwrap_or(false);
        let wanted = radius + clearance;
        let goal_centre = self.centre(to);
        let heuristic = |cell: usize| {
            let d = (self.centre(cell) - goal_centre).abs();
            d.max_element() + (std::f32::consts::SQRT_2 - 1.0) * d.min_element()
        };
        let mut cost = vec![f32::INFINITY; cells];
        let mut came_from = vec![usize::MAX; cells];
        let mut heap = BinaryHeap::new();
        cost[from] = 0.0;
        heap.push(Open {
            estimate: heuristic(from),
            cost: 0.0,
            cell: from,
        });
        let (columns, rows) = (self.columns as i64, self.rows as i64);
        while let Some(Open { cost: pushed, cell, .. }) = heap.pop() {
            if cell == to {
                break;
            }
            if pushed > cost[cell] {
                continue;
            }
            let (column, row) = ((cell % self.columns) as i64, (cell / self.columns) as i64);
            for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)] {
                let (c, r) = (column + dx, row + dy);
                if c < 0 || r < 0 || c >= columns || r >= rows {
                    continue;
                }
                let next = (r * columns + c) as usize;
                if !open(next) {
                    continue;
                }
                // No corner cutting: a diagonal step needs both cells beside it open.
                if dx != 0 && dy != 0 && !(open((row * columns + c) as usize) && open((r * columns + column) as usize))
                {
                    continue;
                }
                let length = if dx != 0 && dy != 0 {
                    std::f32::consts::SQRT_2
                } else {
                    1.0
                } * self.resolution;
                let weight = if self.clearance[next] < wanted { TIGHT_COST } else { 1.0 };
                let through = cost[cell] + length * weight;
                if through < cost[next] {
                    cost[next] = through;
                    came_from[next] = cell;
                    heap.push(Open {
                        estimate: through + heuristic(next),
                        cost: through,
                        cell: next,
                    });
                }
            }
        }
        if cost[to].is_infinite() {
            return Err(PlanError::NoPath {
                robot,
                radius,
                start,
                goal,
            });
        }
        let mut cells_back = vec![to];
        while let Some(&cell) = cells_back.last()
            && cell != from
        {
            cells_back.push(came_from[cell]);
        }
        let mut path: Vec<Vec2> = Vec::with_capacity(cells_back.len() + 2);
        path.push(start);
        path.extend(cells_back.iter().rev().map(|&cell| self.centre(cell)));
        path.push(goal);
        Ok(self.pull_straight(&path, radius, wanted))
    }

    /// Drops the waypoints a robot can do without: from each kept one, on to the farthest it
    /// sees keeping the clearance the path had on the way there (at most `wanted`, less a
    /// cell).
    fn pull_straight(&self, path: &[Vec2], radius: f32, wanted: f32) -> Vec<Vec2> {
        let mut kept = vec![path[0]];
        let mut anchor = 0;
        while anchor + 1 < path.len() {
            let mut tightest = wanted;
            let mut reach = anchor + 1;
            for next in anchor + 1..path.len() {
                tightest = tightest.min(self.clearance_at(path[next]).max(radius));
                // A straight line crosses other cells than the path's, so it may come a cell
                // closer to a wall than the path did; never closer than the radius.
                let keep = (tightest - self.resolution).max(radius);
                if next > anchor + 1 && !self.sees(path[anchor], path[next], keep) {
                    break;
                }
                reach = next;
            }
            kept.push(path[reach]);
            anchor = reach;
        }
        kept
    }
}

/// Legs at most in a walker's route.
const MOST_LEGS: usize = 1000;

/// Draws before a walker gives up finding its next place.
const PLACE_ATTEMPTS: usize = 200;

impl PlanningGrid {
    /// A walker's route from `start`: shortest paths (for a disc of `radius`) to one random
    /// free place after another, drawn from `seed`, until it is `length` m long (or has
    /// [`MOST_LEGS`] legs). An error says why there is none.
    pub fn walk(&self, start: Vec2, radius: f32, length: f32, seed: u64) -> Result<Vec<Vec2>, String> {
        use rand::{Rng, SeedableRng};
        if self.cell_of(start).is_none() {
            return Err(format!(
                "a walker starts at ({}, {}), off the planning grid (the map, or the box around the scenario)",
                start.x, start.y
            ));
        }
        if self.clearance_at(start) < radius {
            return Err(format!(
                "a walker of radius {radius} m starts at ({}, {}), in or against a wall",
                start.x, start.y
            ));
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let size = Vec2::new(self.columns as f32, self.rows as f32) * self.resolution;
        let mut route = vec![start];
        let mut walked = 0.0;
        for _ in 0..MOST_LEGS {
            if walked >= length {
                break;
            }
            let from = *route.last().unwrap_or(&start);
            let leg = (0..PLACE_ATTEMPTS).find_map(|_| {
                let place = self.origin + Vec2::new(rng.random::<f32>(), rng.random::<f32>()) * size;
                if self.clearance_at(place) < radius + self.resolution || place.distance(from) < 4.0 * radius {
                    return None;
                }
                self.plan(0, from, place, radius, 0.5 * radius, &[]).ok()
            });
            let Some(leg) = leg else {
                if route.len() == 1 {
                    return Err(format!(
                        "a walker of radius {radius} m at ({}, {}) has nowhere to go",
                        start.x, start.y
                    ));
                }
                break;
            };
            walked += path_length(&leg);
            route.extend_from_slice(&leg[1..]);
        }
        Ok(route)
    }
}

/// For every cell, the distance (in cells) from its centre to the nearest wall cell's centre:
/// the exact Euclidean distance transform of Felzenszwalb and Huttenlocher, a column pass then
/// a row pass of lower envelopes of parabolas, in double precision (squared distances of a
/// 4096-cell line are past single precision's integers). Infinite without walls.
fn distances(walls: &[bool], columns: usize, rows: usize) -> Vec<f64> {
    const FAR: f64 = 1e20;
    let mut squared: Vec<f64> = walls.iter().map(|&wall| if wall { 0.0 } else { FAR }).collect();
    let longest = columns.max(rows);
    let mut line = vec![0.0; longest];
    let mut out = vec![0.0; longest];
    let mut hull = vec![0usize; longest];
    let mut bounds = vec![0.0f64; longest + 1];
    for column in 0..columns {
        for row in 0..rows {
            line[row] = squared[row * columns + column];
        }
        envelope(&line[..rows], &mut out[..rows], &mut hull, &mut bounds);
        for row in 0..rows {
            squared[row * columns + column] = out[row];
        }
    }
    for row in 0..rows {
        line[..columns].copy_from_slice(&squared[row * columns..(row + 1) * columns]);
        envelope(&line[..columns], &mut out[..columns], &mut hull, &mut bounds);
        squared[row * columns..(row + 1) * columns].copy_from_slice(&out[..columns]);
    }
    squared
        .into_iter()
        .map(|d| if d >= FAR * 0.5 { f64::INFINITY } else { d.sqrt() })
        .collect()
}

/// One dimension of the distance transform: `out[q] = min_p (q - p)² + f[p]`.
fn envelope(f: &[f64], out: &mut [f64], hull: &mut [usize], bounds: &mut [f64]) {
    let n = f.len();
    let mut k = 0;
    hull[0] = 0;
    bounds[0] = f64::NEG_INFINITY;
    bounds[1] = f64::INFINITY;
    // Where the parabolas of p and q meet.
    let meet = |p: usize, q: usize| {
        let (pf, qf) = (p as f64, q as f64);
        (f[q] - f[p]) / (2.0 * (qf - pf)) + 0.5 * (qf + pf)
    };
    for q in 1..n {
        let mut s = meet(hull[k], q);
        while s <= bounds[k] && k > 0 {
            k -= 1;
            s = meet(hull[k], q);
        }
        k += 1;
        hull[k] = q;
        bounds[k] = s;
        bounds[k + 1] = f64::INFINITY;
    }
    let mut k = 0;
    for (q, value) in out.iter_mut().enumerate() {
        while bounds[k + 1] < q as f64 {
            k += 1;
        }
        let p = hull[k];
        let d = q as f64 - p as f64;
        *value = d * d + f[p];
    }
}

/// Checks that every robot of `scenario` that plans has a path to its goal: run before any
/// process starts, so that a goal behind a wall is an error, not a robot stuck for the run.
pub fn check_routes(scenario: &Scenario) -> Result<(), PlanError> {
    if scenario.planner.route != crate::scenario::Route::Planned {
        return Ok(());
    }
    let grid = PlanningGrid::of(scenario)?;
    for (robot, spec) in scenario.robots.iter().enumerate() {
        grid.plan(
            robot,
            spec.start,
            spec.goal,
            spec.params.radius,
            scenario.planner.clearance,
            &[],
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute_force(walls: &[bool], columns: usize) -> Vec<f32> {
        (0..walls.len())
            .map(|cell| {
                let (x, y) = ((cell % columns) as f32, (cell / columns) as f32);
                (0..walls.len())
                    .filter(|&w| walls[w])
                    .map(|w| Vec2::new((w % columns) as f32 - x, (w / columns) as f32 - y).length())
                    .fold(f32::INFINITY, f32::min)
            })
            .collect()
    }

    #[test]
    fn the_distance_transform_is_exact() {
        let (columns, rows) = (13, 9);
        let mut state = 7u32;
        for _ in 0..20 {
            let walls: Vec<bool> = (0..columns * rows)
                .map(|_| {
                    state = state.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                    (state >> 16).is_multiple_of(11)
                })
                .collect();
            let fast = distances(&walls, columns, rows);
            let slow = brute_force(&walls, columns);
            for (cell, (a, b)) in fast.iter().zip(&slow).enumerate() {
                assert!(
                    *a == f64::from(*b) || (a - f64::from(*b)).abs() < 1e-4,
                    "cell {cell}: {a} vs {b}"
                );
            }
        }
        assert!(distances(&[false; 6], 3, 2).iter().all(|d| d.is_infinite()));
    }

    /// A wall along x = 0 from y = -30 to 30, open for |y| < `gap`; with `closed`, the goal
    /// side is a room (walls at y = +-30 and x = 30), so that the opening is the only way.
    fn gate(gap: f32, closed: bool) -> Scenario {
        let room = if closed {
            r#"
            [[obstacles]]
            vertices = [[-0.5, 30.0], [30.5, 30.0], [30.5, 31.0], [-0.5, 31.0]]
            [[obstacles]]
            vertices = [[-0.5, -31.0], [30.5, -31.0], [30.5, -30.0], [-0.5, -30.0]]
            [[obstacles]]
            vertices = [[30.0, -30.0], [31.0, -30.0], [31.0, 30.0], [30.0, 30.0]]
            "#
        } else {
            ""
        };
        let text = format!(
            r#"
            name = "gate"
            dt = 0.1
            max_steps = 100
            [planner]
            route = "planned"
            [[obstacles]]
            vertices = [[-0.5, {gap}], [0.5, {gap}], [0.5, 30.0], [-0.5, 30.0]]
            [[obstacles]]
            vertices = [[-0.5, -30.0], [0.5, -30.0], [0.5, -{gap}], [-0.5, -{gap}]]
            {room}
            [[agents]]
            start = [-10.0, 0.0]
            goal = [10.0, 0.0]
            radius = 1.0
            "#
        );
        Scenario::from_toml(&text, "gate.toml").unwrap()
    }

    #[test]
    fn a_path_goes_through_the_gate_and_keeps_off_the_wall() {
        let scenario = gate(3.0, false);
        let grid = PlanningGrid::of(&scenario).unwrap();
        let (start, goal) = (Vec2::new(-10.0, 0.0), Vec2::new(10.0, 0.0));
        // Off the gate's line, so that the path must turn into it.
        let from = Vec2::new(-10.0, 12.0);
        let path = grid.plan(0, from, goal, 1.0, 0.5, &[]).unwrap();
        assert_eq!((path.first(), path.last()), (Some(&from), Some(&goal)));
        assert!(path.len() <= 5, "pulled straight: {path:?}");
        let crossing = path.windows(2).find(|w| w[0].x < 0.0 && w[1].x >= 0.0);
        let [a, b] = crossing.expect("crosses the wall's line") else {
            unreachable!()
        };
        let y = a.y + (b.y - a.y) * (0.0 - a.x) / (b.x - a.x);
        assert!(y.abs() < 3.0 - 1.0, "crosses at y = {y}, not within the gate with room");
        for pair in path.windows(2) {
            for k in 0..=100 {
                let point = pair[0].lerp(pair[1], k as f32 / 100.0);
                for polygon in scenario.obstacle_polygons() {
                    let distance = crate::geometry::polygon_signed_distance(&polygon, point);
                    assert!(distance >= 1.0 - 1e-3, "{point} is {distance} m from a wall");
                }
            }
        }
        // In the open, straight: start and goal only.
        assert_eq!(grid.plan(0, start, goal, 1.0, 0.5, &[]).unwrap(), vec![start, goal]);
    }

    #[test]
    fn a_gate_narrower_than_the_robot_has_no_path() {
        let error = check_routes(&gate(0.9, true)).unwrap_err();
        assert!(matches!(error, PlanError::NoPath { robot: 0, .. }), "{error}");
        assert!(
            error.to_string().contains("no path from (-10, 0) to its goal (10, 0)"),
            "{error}"
        );
        // Conservative by up to a cell (0.5 m here): a 4 m gate lets a 2 m robot through.
        check_routes(&gate(2.0, true)).expect("a path through a 4 m gate");
    }

    #[test]
    fn blockers_send_the_path_around_them() {
        let scenario = gate(3.0, false);
        let grid = PlanningGrid::of(&scenario).unwrap();
        // Beyond the wall's ends at y = +-30 there is a way around; a robot parked in the gate
        // closes the short way.
        let around = grid
            .plan(
                0,
                Vec2::new(-10.0, 20.0),
                Vec2::new(10.0, 20.0),
                1.0,
                0.5,
                &[(Vec2::ZERO, 2.5)],
            )
            .unwrap();
        assert!(around.iter().any(|p| p.y.abs() > 30.0), "{around:?}");
    }
}
