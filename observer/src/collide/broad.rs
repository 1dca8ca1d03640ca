//! The broad phase: which pairs of boxes overlap, without comparing every pair. A uniform grid
//! as fine as a typical box, built afresh each tick by sorting (box, cell) entries: a crowd of
//! a thousand robots costs a few thousand entries, not half a million pair tests.

use glam::DVec2;

use super::narrow::Segment;

/// A box covering more cells than this is compared with every box instead (a long wall, a
/// robot that jumped across the world): it would flood the grid.
const MAX_CELLS_PER_BOX: i64 = 16;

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
        // Cells as large as the median box: most boxes then cover one to four cells.
        self.extents.clear();
        self.extents.extend(boxes.iter().map(|b| (b.max - b.min).max_element()));
        let middle = self.extents.len() / 2;
        let (_, median, _) = self.extents.select_nth_unstable_by(middle, f64::total_cmp);
        let cell = if median.is_finite() { median.max(MIN_CELL) } else { MIN_CELL };
        let cell_of = |p: DVec2| ((p.x / cell).floor() as i32, (p.y / cell).floor() as i32);
        let key = |(x, y): (i32, i32)| (u64::from(x as u32) << 32) | u64::from(y as u32);

        self.entries.clear();
        self.oversized.clear();
        self.is_oversized.clear();
        self.is_oversized.resize(boxes.len(), false);
        for (index, b) in boxes.iter().enumerate() {
            let (x0, y0) = cell_of(b.min);
            let (x1, y1) = cell_of(b.max);
            let cells = (i64::from(x1) - i64::from(x0) + 1).saturating_mul(i64::from(y1) - i64::from(y0) + 1);
            if cells > MAX_CELLS_PER_BOX {
                self.oversized.push(index as u32);
                self.is_oversized[index] = true;
                continue;
            }
            for x in x0..=x1 {
                for y in y0..=y1 {
                    self.entries.push((key((x, y)), index as u32));
                }
            }
        }
        self.entries.sort_unstable();

        for run in self.entries.chunk_by(|a, b| a.0 == b.0) {
            for (k, &(cell_key, first)) in run.iter().enumerate() {
                for &(_, second) in &run[k + 1..] {
                    let (i, j) = (first.min(second), first.max(second));
                    if i as usize >= robots || !boxes[i as usize].overlaps(&boxes[j as usize]) {
                        continue;
                    }
                    // Two boxes share several cells: report the pair from the one holding the
                    // corner where their overlap begins, which both cover.
                    let corner = boxes[i as usize].min.max(boxes[j as usize].min);
                    if key(cell_of(corner)) == cell_key {
                        out.push((i, j));
                    }
                }
            }
        }
        for &big in &self.oversized {
            for other in 0..boxes.len() as u32 {
                if other == big || (self.is_oversized[other as usize] && other < big) {
                    continue;
                }
                let (i, j) = (big.min(other), big.max(other));
                if (i as usize) < robots && boxes[i as usize].overlaps(&boxes[j as usize]) {
                    out.push((i, j));
                }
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
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..300 {
            let size = if next() < 0.05 { 40.0 * next() } else { 0.5 + next() };
            boxes.push(square(60.0 * next() - 30.0, 60.0 * next() - 30.0, size));
        }
        let robots = 250;
        assert_eq!(pairs(BroadPhase::Grid, &boxes, robots), pairs(BroadPhase::AllPairs, &boxes, robots));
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
