//! The broad phase: which pairs of boxes overlap, without comparing every pair. A uniform grid
//! as coarse as the boxes, built afresh each tick by sorting one (cell, box) entry per box: a
//! crowd of a thousand robots costs a sort of a thousand entries and a few neighbours each,
//! not half a million pair tests.

use glam::DVec2;

use super::narrow::Segment;

/// A box more than this many times the median box is compared with every box instead (a
/// long wall, a robot that jumped across the world): it would make the cells coarse.
const OVERSIZE_SHARE: f64 = 4.0;

/// Cell coordinates beyond this are compared with every box too (positions of millions of
/// kilometres): their neighbours could not be told apart.
const CELL_COORDINATE_LIMIT: f64 = (1u32 << 30) as f64;

/// Added to cell coordinates to make them non-negative in keys.
const OFFSET: i64 = 1 << 31;

/// The smallest cell (m): boxes of points would otherwise give cells of size zero.
const MIN_CELL: f64 = 1.0e-3;

/// An axis-aligned box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Lower-left corner.
    pub min: DVec2,
    /// Upper-right corner.
    pub max: DVec2,
}

impl Aabb {
    /// The box a disc of `radius` sweeps moving along `path`.
    pub fn swept_disc(path: Segment, radius: f64) -> Aabb {
        Aabb {
            min: path.from.min(path.to) - DVec2::splat(radius),
            max: path.from.max(path.to) + DVec2::splat(radius),
        }
    }

    /// The box around some points; `None` for none.
    pub fn around(points: impl IntoIterator<Item = DVec2>) -> Option<Aabb> {
        points.into_iter().fold(None, |acc, p| {
            Some(match acc {
                None => Aabb { min: p, max: p },
                Some(b) => Aabb {
                    min: b.min.min(p),
                    max: b.max.max(p),
                },
            })
        })
    }

    /// The box this one sweeps when moved along `path`.
    pub fn swept(&self, path: Segment) -> Aabb {
        Aabb {
            min: self.min + path.from.min(path.to),
            max: self.max + path.from.max(path.to),
        }
    }

    /// Grown by `margin` on every side.
    pub fn grown(&self, margin: f64) -> Aabb {
        Aabb {
            min: self.min - DVec2::splat(margin),
            max: self.max + DVec2::splat(margin),
        }
    }

    /// Whether the boxes share a point.
    pub fn overlaps(&self, other: &Aabb) -> bool {
        self.min.x <= other.max.x && other.min.x <= self.max.x && self.min.y <= other.max.y && other.min.y <= self.max.y
    }
}

/// How candidate pairs are found.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BroadPhase {
    /// A uniform grid: what a run uses.
    #[default]
    Grid,
    /// Every pair: the reference the grid is tested against.
    AllPairs,
}

/// Finds the overlapping pairs of boxes, keeping its buffers from tick to tick.
#[derive(Clone, Debug, Default)]
pub struct PairFinder {
    entries: Vec<(u64, u32)>,
    /// Each cell's key and its range of entries.
    runs: Vec<(u64, usize, usize)>,
    oversized: Vec<u32>,
    is_oversized: Vec<bool>,
    extents: Vec<f64>,
}

impl PairFinder {
    /// Puts in `out` every pair `(i, j)`, `i < j`, of overlapping boxes with `i < robots`: the
    /// first `robots` boxes are robots, the others meet robots only. Each pair once.
    pub fn find(&mut self, method: BroadPhase, boxes: &[Aabb], robots: usize, out: &mut Vec<(u32, u32)>) {
        out.clear();
        match method {
            BroadPhase::AllPairs => {
                for i in 0..robots.min(boxes.len()) {
                    for j in i + 1..boxes.len() {
                        if boxes[i].overlaps(&boxes[j]) {
                            out.push((i as u32, j as u32));
                        }
                    }
                }
            }
            BroadPhase::Grid => self.grid(boxes, robots, out),
        }
    }

    fn grid(&mut self, boxes: &[Aabb], robots: usize, out: &mut Vec<(u32, u32)>) {
        if boxes.is_empty() {
            return;
        }
        // Cells as large as the largest ordinary box, so that each box is filed once, in the
        // cell of its lower-left corner, and two boxes can overlap only when their cells are
        // neighbours. Boxes much larger than the median are compared with every box instead.
        self.extents.clear();
        self.extents.extend(boxes.iter().map(|b| (b.max - b.min).max_element()));
        let middle = self.extents.len() / 2;
        let median = *self.extents.select_nth_unstable_by(middle, f64::total_cmp).1;
        let limit = OVERSIZE_SHARE * median.max(MIN_CELL);
        let cell = boxes
            .iter()
            .map(|b| (b.max - b.min).max_element())
            .filter(|&e| e <= limit)
            .fold(MIN_CELL, f64::max);
        // Cell coordinates stay far from i32's ends, so that a neighbour is one away.
        let cell_of = |p: DVec2| {
            let (x, y) = ((p.x / cell).floor(), (p.y / cell).floor());
            (x.abs() < CELL_COORDINATE_LIMIT && y.abs() < CELL_COORDINATE_LIMIT).then_some((x as i32, y as i32))
        };
        // Offset so that keys sort as (x, y) do and the cell above is the key plus one.
        let key = |(x, y): (i32, i32)| ((i64::from(x) + OFFSET) as u64) << 32 | (i64::from(y) + OFFSET) as u64;

        self.entries.clear();
        self.oversized.clear();
        self.is_oversized.clear();
        self.is_oversized.resize(boxes.len(), false);
        for (index, b) in boxes.iter().enumerate() {
            match cell_of(b.min) {
                Some(c) if (b.max - b.min).max_element() <= cell => self.entries.push((key(c), index as u32)),
                _ => {
                    self.oversized.push(index as u32);
                    self.is_oversized[index] = true;
                }
            }
        }
        self.entries.sort_unstable();
        self.runs.clear();
        let mut start = 0;
        for (k, entry) in self.entries.iter().enumerate() {
            if k + 1 == self.entries.len() || self.entries[k + 1].0 != entry.0 {
                self.runs.push((entry.0, start, k + 1));
                start = k + 1;
            }
        }

        let test = |first: u32, second: u32, out: &mut Vec<(u32, u32)>| {
            let (i, j) = (first.min(second), first.max(second));
            if (i as usize) < robots && boxes[i as usize].overlaps(&boxes[j as usize]) {
                out.push((i, j));
            }
        };
        // The neighbours to the right are found by a cursor that only moves forward: as the
        // cells go up in (x, y), so do their right-hand neighbours.
        let mut cursor = 0;
        for (k, &(cell_key, begin, end)) in self.runs.iter().enumerate() {
            let here = &self.entries[begin..end];
            for (n, &(_, first)) in here.iter().enumerate() {
                for &(_, second) in &here[n + 1..] {
                    test(first, second, out);
                }
            }
            // Half the neighbours (above, and the three to the right): the other half find
            // this cell among theirs.
            let right_below = cell_key + (1 << 32) - 1;
            while cursor < self.runs.len() && self.runs[cursor].0 < right_below {
                cursor += 1;
            }
            let above = self.runs.get(k + 1).filter(|run| run.0 == cell_key + 1);
            let right = (cursor..(cursor + 3).min(self.runs.len()))
                .map(|c| &self.runs[c])
                .take_while(|run| run.0 <= right_below + 2);
            for &(_, other_begin, other_end) in above.into_iter().chain(right) {
                for &(_, first) in here {
                    for &(_, second) in &self.entries[other_begin..other_end] {
                        test(first, second, out);
                    }
                }
            }
        }
        for &big in &self.oversized {
            for other in 0..boxes.len() as u32 {
                if other == big || (self.is_oversized[other as usize] && other < big) {
                    continue;
                }
                test(big, other, out);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(x: f64, y: f64, size: f64) -> Aabb {
        Aabb {
            min: DVec2::new(x, y),
            max: DVec2::new(x + size, y + size),
        }
    }

    fn pairs(method: BroadPhase, boxes: &[Aabb], robots: usize) -> Vec<(u32, u32)> {
        let mut out = Vec::new();
        PairFinder::default().find(method, boxes, robots, &mut out);
        out.sort_unstable();
        out
    }

    #[test]
    fn grid_agrees_with_all_pairs_on_mixed_sizes() {
        let mut boxes = Vec::new();
        let mut state = 12345_u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..300 {
            let size = if next() < 0.05 { 40.0 * next() } else { 0.5 + next() };
            boxes.push(square(60.0 * next() - 30.0, 60.0 * next() - 30.0, size));
        }
        let robots = 250;
        assert_eq!(
            pairs(BroadPhase::Grid, &boxes, robots),
            pairs(BroadPhase::AllPairs, &boxes, robots)
        );
    }

    #[test]
    fn pairs_of_non_robots_are_left_out() {
        let boxes = [square(0.0, 0.0, 1.0), square(0.5, 0.5, 1.0), square(0.6, 0.6, 1.0)];
        assert_eq!(pairs(BroadPhase::Grid, &boxes, 1), vec![(0, 1), (0, 2)]);
    }

    #[test]
    fn enormous_coordinates_do_not_loop_forever() {
        let boxes = [
            Aabb {
                min: DVec2::splat(-1e30),
                max: DVec2::splat(1e30),
            },
            square(0.0, 0.0, 1.0),
            square(1e25, 1e25, 1.0),
        ];
        assert_eq!(pairs(BroadPhase::Grid, &boxes, 3), vec![(0, 1), (0, 2)]);
    }
}
