//! A map's walls as segments filed in a grid of square cells, so that a LIDAR's ray and a
//! scan matcher's nearest-wall query look only at the walls of the cells they pass, not at
//! every wall of the map. Both answer exactly what a pass over every segment answers: the
//! same segments are tested with the same arithmetic, and the cells only leave out those
//! that cannot matter. Pure.
//!
//! Each segment is filed in every cell it comes within a margin of ([`FILING_MARGIN`], more
//! for maps far from the origin), so that a point on it near a cell's border is found from
//! either side despite the rounding of the walk from cell to cell; a ray from so far off that
//! its rounding could outgrow the margin (a kilometre and more) takes the pass over every
//! segment.

use glam::Vec2;

/// The side of a cell (m): a few walls each in a building, a LIDAR's ray of 12 m crosses some
/// twenty.
const CELL: f32 = 1.0;

/// At most this many cells along a side (and two more, a border): a map kilometres wide gets
/// larger cells, not a grid of millions.
const MOST_CELLS_ALONG: usize = 1024;

/// Cells a wall is filed in on average, at most (about): a map of a million walls
/// corner to corner (a hostile Setup) gets cells as large as that takes, not billions of
/// entries.
const FILINGS_PER_WALL: f32 = 16.0;

/// How far beyond a cell a segment may pass and still be filed in it (m), at the least: a
/// centimetre, so that robots within a kilometre of the origin walk the cells (see
/// [`Walls::cast`]).
const FILING_MARGIN: f32 = 1e-2;

/// The walls and their grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Walls {
    segments: Vec<(Vec2, Vec2)>,
    /// The grid's lower-left corner.
    corner: Vec2,
    cell: f32,
    /// How far beyond a cell its walls may pass (m).
    margin: f32,
    columns: usize,
    rows: usize,
    /// Cell `c`'s segments are `filed[starts[c]..starts[c + 1]]`, ascending (cells row by row).
    starts: Vec<u32>,
    filed: Vec<u32>,
}

impl Walls {
    /// The walls of `polygons` (each polygon's closed outline; a polygon of two vertices is
    /// one wall).
    pub fn of(polygons: &[Vec<Vec2>]) -> Walls {
        Walls::new(segments_of(polygons))
    }

    /// `segments` filed in their grid.
    pub fn new(segments: Vec<(Vec2, Vec2)>) -> Walls {
        let (low, high) = segments
            .iter()
            .flat_map(|&(a, b)| [a, b])
            .fold((Vec2::INFINITY, Vec2::NEG_INFINITY), |(low, high), p| {
                (low.min(p), high.max(p))
            });
        let extent = (high - low).max(Vec2::splat(CELL));
        // Each wall is filed in about as many cells as it crosses: larger cells where walls
        // are long and few, so that the filing stays within a few entries a wall.
        let crossed: f32 = segments.iter().map(|(a, b)| (*b - *a).abs().element_sum()).sum();
        let budget = FILINGS_PER_WALL * segments.len() as f32 + (MOST_CELLS_ALONG * 4) as f32;
        // Rounding grows with the coordinates: so does the margin, and the cells with it (a
        // margin of a cell would file every wall in its neighbours' cells too).
        let margin = FILING_MARGIN.max(1e-5 * low.abs().max(high.abs()).max_element());
        let cell = CELL
            .max(extent.max_element() / MOST_CELLS_ALONG as f32)
            .max(crossed / budget)
            .max(4.0 * margin);

        let corner = low - Vec2::splat(cell);
        let columns = ((extent.x / cell).ceil() as usize + 2).min(MOST_CELLS_ALONG + 2);
        let rows = ((extent.y / cell).ceil() as usize + 2).min(MOST_CELLS_ALONG + 2);
        let far = corner + Vec2::new(columns as f32, rows as f32) * cell;
        let finite = segments.iter().all(|(a, b)| a.is_finite() && b.is_finite());
        if segments.is_empty() || !(finite && corner.is_finite() && far.is_finite() && margin.is_finite()) {
            // Nothing to file, or nothing a grid can hold: one cell holds every segment.
            return Walls::one_cell(segments);
        }
        // Column by column, the rows each segment's stretch within the column's slab spans.
        let file = |visit: &mut dyn FnMut(usize, u32)| {
            for (index, &(a, b)) in segments.iter().enumerate() {
                let (left, right) = (a.x.min(b.x) - margin, a.x.max(b.x) + margin);
                let first = cell_index(corner, cell, Vec2::new(left, 0.0), columns, rows).0;
                let last = cell_index(corner, cell, Vec2::new(right, 0.0), columns, rows).0;
                for column in first..=last {
                    let slab_left = (corner.x + column as f32 * cell - margin).max(left);
                    let slab_right = (corner.x + (column + 1) as f32 * cell + margin).min(right);
                    let (low_y, high_y) = if a.x == b.x {
                        (a.y.min(b.y), a.y.max(b.y))
                    } else {
                        let at = |x: f32| {
                            let t = ((x - a.x) / (b.x - a.x)).clamp(0.0, 1.0);
                            a.y + t * (b.y - a.y)
                        };
                        let (y0, y1) = (at(slab_left), at(slab_right));
                        (y0.min(y1), y0.max(y1))
                    };
                    let bottom = cell_index(corner, cell, Vec2::new(0.0, low_y - margin), columns, rows).1;
                    let top = cell_index(corner, cell, Vec2::new(0.0, high_y + margin), columns, rows).1;
                    for row in bottom..=top {
                        visit(row * columns + column, index as u32);
                    }
                }
            }
        };
        // Counted, then filled in place: cell by cell, each cell's walls ascending.
        let mut counts = vec![0u32; columns * rows + 1];
        file(&mut |cell, _| counts[cell + 1] += 1);
        for cell in 1..counts.len() {
            counts[cell] += counts[cell - 1];
        }
        let starts = counts;
        let mut filled = starts.clone();
        let mut filed = vec![0u32; starts[columns * rows] as usize];
        file(&mut |cell, index| {
            filed[filled[cell] as usize] = index;
            filled[cell] += 1;
        });
        Walls {
            segments,
            corner,
            cell,
            margin,
            columns,
            rows,
            starts,
            filed,
        }
    }

    /// Every segment in one cell, tested by every query.
    fn one_cell(segments: Vec<(Vec2, Vec2)>) -> Walls {
        let count = segments.len() as u32;
        Walls {
            segments,
            corner: Vec2::ZERO,
            cell: f32::INFINITY,
            margin: f32::INFINITY,
            columns: 1,
            rows: 1,
            starts: vec![0, count],
            filed: (0..count).collect(),
        }
    }

    /// Every segment, in the order given.
    pub fn segments(&self) -> &[(Vec2, Vec2)] {
        &self.segments
    }

    /// How far along the unit `direction` from `origin` the ray first meets a wall, if within
    /// `range`.
    pub fn cast(&self, origin: Vec2, direction: Vec2, range: f32) -> Option<f32> {
        let (mut nearest, mut hit) = (range, false);
        // Far out the walk's rounding outgrows the margin: then every wall.
        let far = 1e-5 * origin.abs().max_element() > self.margin;
        if far || !self.cell.is_finite() || !origin.is_finite() || !direction.is_finite() {
            let every = 0..self.segments.len() as u32;
            self.meet(every, origin, direction, &mut nearest, &mut hit);
            return hit.then_some(nearest);
        }
        // The part of the ray within the grid.
        let low = self.corner;
        let high = self.corner + Vec2::new(self.columns as f32, self.rows as f32) * self.cell;
        let (mut enter, mut leave) = (0.0f32, range);
        for axis in 0..2 {
            let (o, d) = (origin[axis], direction[axis]);
            if d.abs() < 1e-12 {
                if o < low[axis] || o > high[axis] {
                    return None;
                }
            } else {
                let (t0, t1) = ((low[axis] - o) / d, (high[axis] - o) / d);
                enter = enter.max(t0.min(t1));
                leave = leave.min(t0.max(t1));
            }
        }
        if !(enter <= leave) {
            return None;
        }
        // Walk cell by cell (Amanatides and Woo) from where the ray enters the grid.
        let start = cell_index(
            self.corner,
            self.cell,
            origin + direction * enter,
            self.columns,
            self.rows,
        );
        let (mut column, mut row) = (start.0 as isize, start.1 as isize);
        let step = |d: f32| if d > 0.0 { 1isize } else { -1 };
        let (step_x, step_y) = (step(direction.x), step(direction.y));
        let boundary = |index: isize, step: isize, axis: usize| {
            let edge = if step > 0 { index + 1 } else { index };
            self.corner[axis] + edge as f32 * self.cell
        };
        let border_crossing = |index: isize, step: isize, axis: usize| {
            if direction[axis].abs() < 1e-12 {
                f32::INFINITY
            } else {
                (boundary(index, step, axis) - origin[axis]) / direction[axis]
            }
        };
        // Each crossing reckoned from the origin, not by adding a cell's width in t a step at a
        // time: on a long ray the sum's rounding would outgrow the margin.
        let (mut next_x, mut next_y) = (border_crossing(column, step_x, 0), border_crossing(row, step_y, 1));
        loop {
            let cell = row as usize * self.columns + column as usize;
            let members = &self.filed[self.starts[cell] as usize..self.starts[cell + 1] as usize];
            self.meet(members.iter().copied(), origin, direction, &mut nearest, &mut hit);
            let exit = next_x.min(next_y);
            // Every wall met before leaving this cell has been tested; so has every one met
            // before it (filed in the cells passed), and none beyond can be nearer.
            if (hit && nearest <= exit) || exit > leave {
                break;
            }
            if next_x < next_y {
                column += step_x;
                next_x = border_crossing(column, step_x, 0);
            } else {
                row += step_y;
                next_y = border_crossing(row, step_y, 1);
            }
            if column < 0 || row < 0 || column as usize >= self.columns || row as usize >= self.rows {
                break;
            }
        }
        hit.then_some(nearest)
    }

    /// Moves `nearest` to the nearest crossing of the ray with the walls `members` within it.
    fn meet(
        &self,
        members: impl IntoIterator<Item = u32>,
        origin: Vec2,
        direction: Vec2,
        nearest: &mut f32,
        hit: &mut bool,
    ) {
        for index in members {
            let (a, b) = self.segments[index as usize];
            // Whether it is on the wall indeed asked only of a crossing that would be nearest.
            if let Some(t) = crossing(origin, direction, a, b)
                && t <= *nearest
                && on_segment(origin, direction, a, b, t)
            {
                *nearest = t;
                *hit = true;
            }
        }
    }

    /// Calls `visit` with every segment that comes within `reach` of `point` (and some that do
    /// not; some more than once): those filed in the cells the square of half-side `reach`
    /// around `point` overlaps.
    pub fn near(&self, point: Vec2, reach: f32, mut visit: impl FnMut(usize)) {
        let reach = Vec2::splat(reach.max(0.0));
        let first = cell_index(self.corner, self.cell, point - reach, self.columns, self.rows);
        let last = cell_index(self.corner, self.cell, point + reach, self.columns, self.rows);
        let whole = first == (0, 0) && last == (self.columns - 1, self.rows - 1);
        if whole || !self.cell.is_finite() || !point.is_finite() || !reach.is_finite() {
            // Every segment once, not once for each cell it is filed in.
            (0..self.segments.len()).for_each(visit);
            return;
        }
        for row in first.1..=last.1 {
            let cells = row * self.columns + first.0..=row * self.columns + last.0;
            let members = &self.filed[self.starts[*cells.start()] as usize..self.starts[cells.end() + 1] as usize];
            members.iter().for_each(|&index| visit(index as usize));
        }
    }
}

/// Every edge of the polygons, as segments (a wall of two vertices is one).
fn segments_of(polygons: &[Vec<Vec2>]) -> Vec<(Vec2, Vec2)> {
    let mut segments = Vec::new();
    for polygon in polygons {
        match polygon.len() {
            0 | 1 => {}
            2 => segments.push((polygon[0], polygon[1])),
            n => segments.extend((0..n).map(|i| (polygon[i], polygon[(i + 1) % n]))),
        }
    }
    segments
}

/// The cell holding `point`, clamped into the grid.
fn cell_index(corner: Vec2, cell: f32, point: Vec2, columns: usize, rows: usize) -> (usize, usize) {
    let at = ((point - corner) / cell).floor();
    let clamp = |value: f32, count: usize| value.clamp(0.0, (count - 1) as f32) as usize;
    (clamp(at.x, columns), clamp(at.y, rows))
}

/// How far along the unit `direction` from `origin` the ray meets segment `a`-`b`, if at all.
///
/// A ray all but parallel to the segment leaves where along it they cross to rounding: a
/// crossing whose point is not on the segment (within [`ON_SEGMENT`], and a millionth of its
/// coordinates and of the ray's length more) is none, not a return from wherever the rounding
/// put it.
pub fn ray_meets_segment(origin: Vec2, direction: Vec2, a: Vec2, b: Vec2) -> Option<f32> {
    crossing(origin, direction, a, b).filter(|&t| on_segment(origin, direction, a, b, t))
}

/// Where the ray's line crosses the segment's, if ahead and within the segment by the
/// arithmetic.
fn crossing(origin: Vec2, direction: Vec2, a: Vec2, b: Vec2) -> Option<f32> {
    let along = b - a;
    let denominator = direction.perp_dot(along);
    if denominator.abs() < 1e-9 {
        return None;
    }
    let to_a = a - origin;
    let t = to_a.perp_dot(along) / denominator;
    let s = to_a.perp_dot(direction) / denominator;
    // Plus zero: a ray from on a wall meets it at +0, whichever order the walls are tried in.
    (t >= 0.0 && (0.0..=1.0).contains(&s)).then_some(t + 0.0)
}

/// Whether the crossing `t` along the ray is on the segment indeed.
fn on_segment(origin: Vec2, direction: Vec2, a: Vec2, b: Vec2, t: f32) -> bool {
    let point = origin + direction * t;
    // The crossing's rounding grows with its coordinates and with the ray's length.
    let tolerance = ON_SEGMENT + 1e-6 * (point.abs().max_element() + t);
    crate::geometry::segment_distance_squared(a, b, point) <= tolerance * tolerance
}

/// How far from its segment a crossing may be and still be on it (m): with what rounding
/// adds, under a third of the filing margin wherever the cells are walked, so that a cell a
/// crossing lies in has its wall.
const ON_SEGMENT: f32 = 1e-4;

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// What a pass over every segment says of a ray: the loop the LIDAR ran before the grid.
    fn cast_every(segments: &[(Vec2, Vec2)], origin: Vec2, direction: Vec2, range: f32) -> Option<f32> {
        let (mut nearest, mut hit) = (range, false);
        for &(a, b) in segments {
            if let Some(t) = ray_meets_segment(origin, direction, a, b)
                && t <= nearest
            {
                (nearest, hit) = (t, true);
            }
        }
        hit.then_some(nearest)
    }

    /// The same to the bit.
    fn same(grid: &Walls, origin: Vec2, direction: Vec2, range: f32) -> Result<(), TestCaseError> {
        let bits = |answer: Option<f32>| answer.map(f32::to_bits);
        let (ours, every) = (
            grid.cast(origin, direction, range),
            cast_every(grid.segments(), origin, direction, range),
        );
        prop_assert_eq!(
            bits(ours),
            bits(every),
            "from {} along {} for {}",
            origin,
            direction,
            range
        );
        Ok(())
    }

    fn point() -> impl Strategy<Value = Vec2> {
        (-12.0f32..12.0, -12.0f32..12.0).prop_map(|(x, y)| Vec2::new(x, y))
    }

    /// Walls of any length and slant, some axis-aligned on whole metres, many short ones (a
    /// ray meets walls close behind one another), some of no length.
    fn walls() -> impl Strategy<Value = Vec<(Vec2, Vec2)>> {
        let free = (point(), point());
        let on_border = (-10i32..10, -10i32..10, -10i32..10, any::<bool>()).prop_map(|(a, b, c, across)| {
            let (a, b, c) = (a as f32, b as f32, c as f32);
            if across {
                (Vec2::new(a, b), Vec2::new(a, c))
            } else {
                (Vec2::new(b, a), Vec2::new(c, a))
            }
        });
        let short = (point(), -1.0f32..1.0, -1.0f32..1.0).prop_map(|(p, dx, dy)| (p, p + Vec2::new(dx, dy)));
        let none = point().prop_map(|p| (p, p));
        prop::collection::vec(prop_oneof![2 => free, 1 => on_border, 4 => short, 1 => none], 0..120)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]

        /// Rays from anywhere meet the walls the grid has exactly where a pass over every
        /// segment says, the map scaled from centimetres to kilometres and moved off the origin.
        #[test]
        fn a_ray_meets_what_every_segment_says(
            segments in walls(),
            scale in prop_oneof![Just(1.0f32), Just(0.01), Just(100.0), Just(3000.0)],
            offset in prop_oneof![Just(Vec2::ZERO), (-1.0e4f32..1.0e4, -1.0e4f32..1.0e4).prop_map(|(x, y)| Vec2::new(x, y))],
            rays in prop::collection::vec(((-18.0f32..18.0, -18.0f32..18.0), 0.0f32..std::f32::consts::TAU, 0.0f32..40.0), 1..60),
        ) {
            let map = |p: Vec2| p * scale + offset;
            let grid = Walls::new(segments.iter().map(|&(a, b)| (map(a), map(b))).collect());
            for ((x, y), angle, range) in rays {
                same(&grid, map(Vec2::new(x, y)), Vec2::from_angle(angle), range * scale)?;
            }
        }

        /// And rays all but parallel to a wall, from points on its line: where the crossing is
        /// rounding's, both say none, or both the same return.
        #[test]
        fn a_ray_grazing_a_wall_meets_what_every_segment_says(
            segments in walls(),
            rays in prop::collection::vec((0usize..120, -3.0f32..3.0, -1.0e-4f32..1.0e-4, any::<bool>(), 0.0f32..40.0), 1..60),
        ) {
            let grid = Walls::new(segments.clone());
            for (wall, along, tilt, backwards, range) in rays {
                let Some(&(a, b)) = segments.get(wall % segments.len().max(1)) else { continue };
                if a == b {
                    continue;
                }
                let direction = (b - a).normalize() * if backwards { -1.0 } else { 1.0 };
                let origin = a + (b - a) * along;
                same(&grid, origin, Vec2::from_angle(tilt).rotate(direction), range)?;
            }
        }

        /// And rays from far off, toward the walls or nearly, from a hundred metres (walking the
        /// cells) to kilometres (past where the walk's rounding could outgrow the margin, every
        /// wall tried instead).
        #[test]
        fn a_ray_from_far_off_meets_what_every_segment_says(
            segments in walls(),
            rays in prop::collection::vec((1.0e2f32..5.0e3, 0.0f32..std::f32::consts::TAU, -1.0e-3f32..1.0e-3), 1..30),
        ) {
            let grid = Walls::new(segments);
            for (distance, bearing, aside) in rays {
                let origin = Vec2::from_angle(bearing) * distance;
                same(&grid, origin, Vec2::from_angle(aside).rotate(-origin.normalize()), 2.0 * distance)?;
            }
        }

        /// And long rays across a map of metre cells hundreds of metres wide: each crossing of
        /// a border is reckoned afresh, not summed up cell by cell.
        #[test]
        fn a_long_ray_across_a_wide_map_meets_what_every_segment_says(
            segments in prop::collection::vec(((-300.0f32..300.0, -300.0f32..300.0), -1.0f32..1.0, -1.0f32..1.0), 1..300),
            rays in prop::collection::vec(((-300.0f32..300.0, -300.0f32..300.0), 0.0f32..std::f32::consts::TAU), 1..40),
        ) {
            let mut walls = vec![(Vec2::splat(-300.0), Vec2::splat(-300.0)), (Vec2::splat(300.0), Vec2::splat(300.0))];
            walls.extend(segments.into_iter().map(|((x, y), dx, dy)| (Vec2::new(x, y), Vec2::new(x + dx, y + dy))));
            let grid = Walls::new(walls);
            for ((x, y), angle) in rays {
                same(&grid, Vec2::new(x, y), Vec2::from_angle(angle), 900.0)?;
            }
        }

        /// Every segment within reach of a point is among those `near` visits.
        #[test]
        fn near_visits_every_segment_within_reach(segments in walls(), at in point(), reach in 0.0f32..5.0) {
            let grid = Walls::new(segments.clone());
            let mut visited = vec![false; segments.len()];
            grid.near(at, reach, |index| visited[index] = true);
            for (index, &(a, b)) in segments.iter().enumerate() {
                let distance = crate::geometry::segment_distance_squared(a, b, at).sqrt();
                prop_assert!(visited[index] || distance > reach, "segment {index} at {distance} of reach {reach}");
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(1000))]

        /// So do rays along the cells' borders and through their corners, among walls on them
        /// (a lattice of whole metres, the grid's cells too: its corner is a metre below the
        /// lowest wall), and on a lattice of thirds that is not the cells'.
        #[test]
        fn a_ray_along_the_cells_borders_meets_what_every_segment_says(
            ends in prop::collection::vec(((-8i32..8, -8i32..8), (-8i32..8, -8i32..8)), 1..40),
            thirds in any::<bool>(),
            rays in prop::collection::vec(((-10i32..10, -10i32..10), 0u32..16, any::<bool>(), 0.0f32..30.0), 1..60),
        ) {
            let spacing = if thirds { 1.0 / 3.0 } else { 1.0 };
            let lattice = |(x, y): (i32, i32)| Vec2::new(x as f32, y as f32) * spacing;
            let grid = Walls::new(ends.into_iter().map(|(a, b)| (lattice(a), lattice(b))).collect());
            for (at, eighth, centred, range) in rays {
                let origin = lattice(at) + if centred { Vec2::splat(0.5 * spacing) } else { Vec2::ZERO };
                same(&grid, origin, Vec2::from_angle(eighth as f32 * std::f32::consts::FRAC_PI_8), range)?;
            }
        }
    }

    #[test]
    fn no_walls_and_walls_no_grid_can_hold_answer_as_every_segment() {
        let none = Walls::new(Vec::new());
        assert_eq!(none.cast(Vec2::ZERO, Vec2::X, 10.0), None);
        let mut visited = 0;
        none.near(Vec2::ZERO, 1.0, |_| visited += 1);
        assert_eq!(visited, 0);
        let wild = vec![
            (Vec2::new(5.0, -1.0), Vec2::new(5.0, 1.0)),
            (Vec2::new(f32::NAN, 0.0), Vec2::new(1.0, 1.0)),
        ];
        let grid = Walls::new(wild);
        assert_eq!(grid.cast(Vec2::ZERO, Vec2::X, 10.0), Some(5.0));
        grid.near(Vec2::ZERO, 0.5, |_| visited += 1);
        assert_eq!(visited, 2);
        // A grid whose corner would lie past the largest float.
        let huge = Walls::new(vec![
            (Vec2::new(-f32::MAX, 0.0), Vec2::new(-f32::MAX, 1.0e35)),
            (Vec2::new(-3.0e38, -1.0), Vec2::new(-3.0e38, 1.0)),
        ]);
        let (origin, range) = (Vec2::new(-2.9e38, 0.0), f32::MAX);
        assert_eq!(
            huge.cast(origin, -Vec2::X, range),
            cast_every(huge.segments(), origin, -Vec2::X, range)
        );
        assert!(huge.cast(origin, -Vec2::X, range).is_some());
    }

    #[test]
    fn a_map_kilometres_wide_gets_larger_cells_not_more() {
        let far = Walls::new(vec![
            (Vec2::new(-5.0e5, 0.0), Vec2::new(-5.0e5, 1.0)),
            (Vec2::new(5.0e5, 0.0), Vec2::new(5.0e5, 1.0)),
        ]);
        assert!(far.columns <= MOST_CELLS_ALONG + 2 && far.rows <= MOST_CELLS_ALONG + 2);
        assert_eq!(far.cast(Vec2::new(4.9e5, 0.5), Vec2::X, 2.0e4), Some(1.0e4));
    }

    /// A ray from a million metres off meets the nearer of two walls, though the walk from
    /// cell to cell cannot be trusted that far out.
    #[test]
    fn a_ray_from_far_off_meets_the_nearer_wall() {
        let room = Walls::new(vec![
            (Vec2::new(-10.0, -10.0), Vec2::new(-10.0, 10.0)),
            (Vec2::new(10.0, -10.0), Vec2::new(10.0, 10.0)),
        ]);
        let origin = Vec2::new(-1.0e6, 0.3);
        let answer = room.cast(origin, Vec2::X, 1.0e9);
        assert_eq!(answer, cast_every(room.segments(), origin, Vec2::X, 1.0e9));
        assert!((answer.unwrap() - (1.0e6 - 10.0)).abs() < 1.0, "{answer:?}");
    }

    /// Walls corner to corner of a kilometre's map are filed in a few cells each, not in
    /// thousands (a hostile map must not take gigabytes).
    #[test]
    fn long_walls_are_filed_in_few_cells() {
        let diagonals: Vec<_> = (0..5000)
            .map(|k| {
                let shift = Vec2::new(0.0, k as f32 * 0.2);
                (Vec2::ZERO + shift, Vec2::splat(1000.0) + shift)
            })
            .collect();
        let grid = Walls::new(diagonals.clone());
        assert!(
            grid.filed.len() <= 4 * 16 * diagonals.len(),
            "{} entries",
            grid.filed.len()
        );
        for k in 0..50 {
            let origin = Vec2::new(500.0 + k as f32, 0.0);
            same(&grid, origin, Vec2::Y, 2000.0).unwrap();
        }
    }

    /// A ray straight up a cell's border (a beam at a quarter turn leans a rounding's width
    /// off it, into the cells to its left) meets a wall that ends on that border.
    #[test]
    fn a_ray_along_a_cell_border_meets_a_wall_ending_on_it() {
        let grid = Walls::new(vec![(Vec2::new(0.0, 4.0), Vec2::new(-1.0, -6.0))]);
        let (origin, up) = (Vec2::new(-1.0, -7.0), Vec2::from_angle(std::f32::consts::FRAC_PI_2));
        let answer = grid.cast(origin, up, 20.0);
        assert_eq!(answer, cast_every(grid.segments(), origin, up, 20.0));
        assert!((answer.unwrap() - 1.0).abs() < 1e-5, "{answer:?}");
    }

    /// A ray 626 m long across a 600 m map of metre cells, to a short wall.
    #[test]
    fn a_long_ray_meets_the_wall_every_segment_says() {
        let grid = Walls::new(vec![
            (Vec2::splat(-300.0), Vec2::splat(-300.0)),
            (Vec2::splat(300.0), Vec2::splat(300.0)),
            (Vec2::new(301.00375, -97.56175), Vec2::new(301.00375, -97.55975)),
            (Vec2::new(300.64008, -97.37117), Vec2::new(301.0403, -97.57964)),
        ]);
        let (origin, direction) = (Vec2::new(-292.27, -297.54016), Vec2::from_angle(0.32511678));
        same(&grid, origin, direction, 900.0).unwrap();
    }

    /// Walls a hundred thousand kilometres from the origin (their margin a kilometre) are filed
    /// in cells at least as large as that, not in every cell of the grid.
    #[test]
    fn walls_far_from_the_origin_are_filed_in_few_cells() {
        let walls: Vec<_> = (0..20)
            .map(|k| {
                let at = Vec2::splat(1.0e8) + Vec2::new(k as f32 * 51.2, 0.0);
                (at, at + Vec2::new(0.0, 1024.0))
            })
            .collect();
        let grid = Walls::new(walls);
        assert!(grid.filed.len() <= 100 * 20, "{} entries", grid.filed.len());
    }

    #[test]
    fn a_crossing_rounding_puts_off_the_wall_is_none() {
        let wall = (
            Vec2::new(-1.666_666_7, 0.666_666_7),
            Vec2::new(1.666_666_7, -2.666_666_7),
        );
        let direction = Vec2::from_angle(7.0 * std::f32::consts::FRAC_PI_4);
        assert_eq!(ray_meets_segment(Vec2::new(2.0, -3.0), direction, wall.0, wall.1), None);
    }
}
