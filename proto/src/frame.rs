//! The Frame's layout on the wire, and reading it in place.
//!
//! A Frame holds every robot's broadcast, but a robot needs only those near it: with a
//! thousand robots, decoding all of them was a fifth of the machine. So the broadcasts travel
//! grouped by square cells of the plane ([`CELL`] m a side, the side on the wire): an index
//! of the occupied cells first (fixed-size entries in ascending cell order, each with its
//! first record), then fixed-size records in the index's order (ascending robot within a
//! cell). [`FrameView`] searches the index and reads only the records of the cells a disc
//! touches, in place in the received payload: nothing is decoded or allocated for the rest.
//!
//! Decoded whole ([`Frame`]'s `Deserialize`), the layout is checked through: the index
//! ascending, the records all covered, each record in its cell, no robot twice; the
//! broadcasts come back in ascending robot order. A view checks the index the same way, and
//! each record it reads (the codec checks their content).

use glam::Vec2;
use serde::{Deserialize, Serialize};

use crate::message::{Broadcast, Frame, State};

/// The side of a cell (m): about a robot's tracking reach, so that a robot reads a few cells.
pub const CELL: f32 = 32.0;

/// Bytes of one broadcast record: the tick it was sent (u64), the robot (u32), position,
/// velocity (two f32 each) and radius (f32), little-endian.
pub const RECORD: usize = 32;

/// Bytes of one index entry: the cell's column and row (i32) and its first record (u32),
/// little-endian. A cell's records run to the next entry's first (the last's, to the end).
pub const ENTRY: usize = 12;

/// A cell of the plane: the one holding `position` is `floor(position / side)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Cell {
    /// Column.
    pub x: i32,
    /// Row.
    pub y: i32,
}

impl Cell {
    /// The cell of `position` (saturating far out; a non-finite coordinate gives 0, and the
    /// codec rejects such a state anyway).
    pub fn of(position: Vec2, side: f32) -> Cell {
        Cell {
            x: (position.x / side).floor() as i32,
            y: (position.y / side).floor() as i32,
        }
    }
}

/// A Frame as it travels. Postcard writes a sequence of bytes as its length and the bytes,
/// as it writes a byte string: a view borrows both in place.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Layout {
    side: f32,
    index: Vec<u8>,
    records: Vec<u8>,
}

/// Why a Frame's layout is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LayoutError {
    /// The cell side is not a positive finite length.
    #[error("frame cell side {0} is not a positive length")]
    Side(f32),
    /// The index is not whole entries in ascending cell order, each cell with a record.
    #[error("frame cells out of order, empty or cut")]
    Index,
    /// The records are not whole, or not all in a cell.
    #[error("frame records of {0} bytes do not match the index")]
    Records(usize),
    /// A record lies outside the cell it is filed under.
    #[error("robot {robot}'s broadcast filed under the wrong cell")]
    WrongCell {
        /// The robot of the record.
        robot: u32,
    },
    /// Two records of one robot.
    #[error("robot {0} broadcast twice in one frame")]
    Twice(u32),
    /// Not a Frame's layout at all.
    #[error("frame layout: {0}")]
    Malformed(String),
}

fn put_record(out: &mut Vec<u8>, broadcast: &Broadcast) {
    let state = &broadcast.state;
    out.extend_from_slice(&broadcast.sent.to_le_bytes());
    out.extend_from_slice(&state.robot.to_le_bytes());
    for value in [
        state.position.x,
        state.position.y,
        state.velocity.x,
        state.velocity.y,
        state.radius,
    ] {
        out.extend_from_slice(&value.to_le_bytes());
    }
}

fn word(bytes: &[u8], at: usize) -> [u8; 4] {
    [bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]
}

/// The broadcast of a record (`bytes` is [`RECORD`] long).
fn record(bytes: &[u8]) -> Broadcast {
    let float = |at: usize| f32::from_le_bytes(word(bytes, at));
    let mut sent = [0; 8];
    sent.copy_from_slice(&bytes[..8]);
    Broadcast {
        sent: u64::from_le_bytes(sent),
        state: State {
            robot: u32::from_le_bytes(word(bytes, 8)),
            position: Vec2::new(float(12), float(16)),
            velocity: Vec2::new(float(20), float(24)),
            radius: float(28),
        },
    }
}

/// Index entry `k`: its cell and first record (`index` holds whole entries).
fn entry(index: &[u8], k: usize) -> (Cell, usize) {
    let at = k * ENTRY;
    let cell = Cell {
        x: i32::from_le_bytes(word(index, at)),
        y: i32::from_le_bytes(word(index, at + 4)),
    };
    (cell, u32::from_le_bytes(word(index, at + 8)) as usize)
}

/// Checks the index against the records: whole entries, cells ascending, the first cell
/// starting at record 0, every cell holding a record, the records whole.
fn check_index(side: f32, index: &[u8], records: &[u8]) -> Result<(), LayoutError> {
    if !(side.is_finite() && side > 0.0) {
        return Err(LayoutError::Side(side));
    }
    if !records.len().is_multiple_of(RECORD) {
        return Err(LayoutError::Records(records.len()));
    }
    if !index.len().is_multiple_of(ENTRY) {
        return Err(LayoutError::Index);
    }
    let (cells, total) = (index.len() / ENTRY, records.len() / RECORD);
    if cells == 0 && total > 0 {
        return Err(LayoutError::Records(records.len()));
    }
    let mut previous: Option<(Cell, usize)> = None;
    for k in 0..cells {
        let (cell, first) = entry(index, k);
        let in_order = match previous {
            None => first == 0,
            Some((before, before_first)) => before < cell && before_first < first,
        };
        if !in_order || first >= total {
            return Err(LayoutError::Index);
        }
        previous = Some((cell, first));
    }
    Ok(())
}

/// The records of index entry `k` (of `cells`, over `total` records), by number.
fn records_of(index: &[u8], k: usize, cells: usize, total: usize) -> std::ops::Range<usize> {
    let (_, first) = entry(index, k);
    let end = if k + 1 < cells { entry(index, k + 1).1 } else { total };
    first..end
}

impl From<Frame> for Layout {
    fn from(frame: Frame) -> Self {
        let side = CELL;
        let mut order: Vec<(Cell, &Broadcast)> = frame
            .broadcasts
            .iter()
            .map(|broadcast| (Cell::of(broadcast.state.position, side), broadcast))
            .collect();
        // Stable: a cell's records stay in the Frame's (ascending robot) order.
        order.sort_by_key(|(cell, _)| *cell);
        let mut index = Vec::new();
        let mut records = Vec::with_capacity(order.len() * RECORD);
        let mut last = None;
        for (number, (cell, broadcast)) in order.into_iter().enumerate() {
            if last != Some(cell) {
                last = Some(cell);
                index.extend_from_slice(&cell.x.to_le_bytes());
                index.extend_from_slice(&cell.y.to_le_bytes());
                index.extend_from_slice(&(number as u32).to_le_bytes());
            }
            put_record(&mut records, broadcast);
        }
        Layout { side, index, records }
    }
}

impl TryFrom<Layout> for Frame {
    type Error = LayoutError;

    fn try_from(layout: Layout) -> Result<Self, Self::Error> {
        let view = FrameView::over(layout.side, &layout.index, &layout.records)?;
        let mut broadcasts = Vec::with_capacity(view.len());
        view.near(Vec2::ZERO, f32::INFINITY, |broadcast| {
            broadcasts.push(broadcast);
            Ok::<(), LayoutError>(())
        })?;
        broadcasts.sort_by_key(|broadcast| broadcast.state.robot);
        if let Some(pair) = broadcasts
            .windows(2)
            .find(|pair| pair[0].state.robot == pair[1].state.robot)
        {
            return Err(LayoutError::Twice(pair[0].state.robot));
        }
        Ok(Frame { broadcasts })
    }
}

/// A Frame's layout read in place: index and records borrowed from the payload.
#[derive(Debug)]
pub struct FrameView<'a> {
    side: f32,
    index: &'a [u8],
    records: &'a [u8],
}

impl<'a> FrameView<'a> {
    /// Reads the layout at the start of `bytes`; returns the view and what follows it.
    pub fn parse(bytes: &'a [u8]) -> Result<(Self, &'a [u8]), LayoutError> {
        let malformed = |error: postcard::Error| LayoutError::Malformed(error.to_string());
        let (side, rest) = postcard::take_from_bytes::<f32>(bytes).map_err(malformed)?;
        let (index, rest) = postcard::take_from_bytes::<&[u8]>(rest).map_err(malformed)?;
        let (records, rest) = postcard::take_from_bytes::<&[u8]>(rest).map_err(malformed)?;
        Ok((Self::over(side, index, records)?, rest))
    }

    /// The view of a layout's parts, once they pass [`check_index`].
    fn over(side: f32, index: &'a [u8], records: &'a [u8]) -> Result<Self, LayoutError> {
        check_index(side, index, records)?;
        Ok(FrameView { side, index, records })
    }

    /// Broadcasts in the Frame.
    pub fn len(&self) -> usize {
        self.records.len() / RECORD
    }

    /// Whether the Frame is empty.
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    /// Hands `each` every broadcast of the cells within `reach` of `at` (every one within
    /// `reach`, and some a little farther), cell by cell; stops at the first error `each`
    /// returns, or at a record filed under the wrong cell. Not a finite point and reach: all.
    pub fn near<E: From<LayoutError>>(
        &self,
        at: Vec2,
        reach: f32,
        mut each: impl FnMut(Broadcast) -> Result<(), E>,
    ) -> Result<(), E> {
        let (cells, total) = (self.index.len() / ENTRY, self.len());
        let mut read = |k: usize| -> Result<(), E> {
            let (cell, _) = entry(self.index, k);
            let range = records_of(self.index, k, cells, total);
            for bytes in self.records[range.start * RECORD..range.end * RECORD].chunks_exact(RECORD) {
                let broadcast = record(bytes);
                if Cell::of(broadcast.state.position, self.side) != cell {
                    return Err(LayoutError::WrongCell {
                        robot: broadcast.state.robot,
                    }
                    .into());
                }
                each(broadcast)?;
            }
            Ok(())
        };
        // A little wider than the disc, so that rounding never leaves out a cell.
        let reach = reach * 1.001 + 1e-3 * self.side;
        let low = Cell::of(at - Vec2::splat(reach), self.side);
        let high = Cell::of(at + Vec2::splat(reach), self.side);
        let columns = i64::from(high.x) - i64::from(low.x) + 1;
        let rows = i64::from(high.y) - i64::from(low.y) + 1;
        let bounded = at.is_finite() && reach.is_finite() && reach >= 0.0;
        if !bounded || columns.saturating_mul(rows) > cells as i64 {
            // No box, or more cells in it than occupied: look at each occupied one.
            let within = |cell: Cell| (low.x..=high.x).contains(&cell.x) && (low.y..=high.y).contains(&cell.y);
            for k in (0..cells).filter(|&k| !bounded || within(entry(self.index, k).0)) {
                read(k)?;
            }
            return Ok(());
        }
        for column in low.x..=high.x {
            // The first entry at or after (column, low.y): the index ascends.
            let start = Cell { x: column, y: low.y };
            let (mut lower, mut upper) = (0, cells);
            while lower < upper {
                let middle = (lower + upper) / 2;
                if entry(self.index, middle).0 < start {
                    lower = middle + 1;
                } else {
                    upper = middle;
                }
            }
            for k in lower..cells {
                let (cell, _) = entry(self.index, k);
                if cell.x != column || cell.y > high.y {
                    break;
                }
                read(k)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn broadcast(robot: u32, x: f32, y: f32) -> Broadcast {
        Broadcast {
            sent: u64::from(robot) + 1,
            state: State {
                robot,
                position: Vec2::new(x, y),
                velocity: Vec2::new(1.0, -1.0),
                radius: 0.5,
            },
        }
    }

    /// Robots on a spiral through many cells, some sharing one.
    fn frame() -> Frame {
        Frame {
            broadcasts: (0..300)
                .map(|robot| {
                    let angle = robot as f32 * 0.37;
                    let distance = 2.0 + robot as f32 * 1.3;
                    broadcast(robot, distance * angle.cos() - 40.0, distance * angle.sin() + 7.0)
                })
                .collect(),
        }
    }

    fn encoded(frame: &Frame) -> Vec<u8> {
        postcard::to_stdvec(frame).unwrap()
    }

    #[test]
    fn a_frame_comes_back_as_it_went_in_robot_order() {
        let frame = frame();
        let bytes = encoded(&frame);
        assert_eq!(postcard::from_bytes::<Frame>(&bytes).unwrap(), frame);
        let empty = Frame { broadcasts: vec![] };
        assert_eq!(postcard::from_bytes::<Frame>(&encoded(&empty)).unwrap(), empty);
    }

    #[test]
    fn a_view_near_a_point_hands_every_broadcast_within_reach_and_few_others() {
        let frame = frame();
        let bytes = encoded(&frame);
        let (view, rest) = FrameView::parse(&bytes).unwrap();
        assert!(rest.is_empty());
        assert_eq!(view.len(), frame.broadcasts.len());
        for (at, reach) in [
            (Vec2::new(-40.0, 7.0), 36.0),
            (Vec2::new(100.0, -250.0), 50.0),
            (Vec2::new(0.0, 0.0), 0.0),
            (Vec2::new(-64.0, 32.0), 32.0),
            (Vec2::new(0.0, 0.0), 1.0e9),
            (Vec2::new(f32::NAN, 0.0), 10.0),
        ] {
            let mut handed = Vec::new();
            view.near(at, reach, |broadcast| {
                handed.push(broadcast);
                Ok::<(), LayoutError>(())
            })
            .unwrap();
            let mut robots: Vec<u32> = handed.iter().map(|b| b.state.robot).collect();
            robots.sort_unstable();
            robots.dedup();
            assert_eq!(robots.len(), handed.len(), "each at most once");
            for wanted in &frame.broadcasts {
                let within = wanted.state.position.distance(at) <= reach;
                if within || !at.is_finite() {
                    assert!(
                        handed.contains(wanted),
                        "robot {} left out at {at} reach {reach}",
                        wanted.state.robot
                    );
                }
            }
            if at.is_finite() && reach < 100.0 {
                assert!(handed.len() < frame.broadcasts.len() / 2, "{} handed", handed.len());
            }
        }
    }

    #[test]
    fn a_wrong_layout_is_refused_whole_and_in_a_view() {
        let mut layout = Layout::from(frame());
        let refused = |layout: &Layout| {
            let bytes = postcard::to_stdvec(layout).unwrap();
            let whole = postcard::from_bytes::<Frame>(&bytes).is_err();
            let viewed = FrameView::parse(&bytes).map_or(true, |(view, _)| {
                view.near(Vec2::ZERO, 1.0e9, |_| Ok::<(), LayoutError>(())).is_err()
            });
            whole && viewed
        };
        assert!(!refused(&layout));
        layout.side = f32::NAN;
        assert!(refused(&layout));
        let mut layout = Layout::from(frame());
        // Two entries swapped: out of order.
        let (first, second) = (layout.index[..ENTRY].to_vec(), layout.index[ENTRY..2 * ENTRY].to_vec());
        layout.index[..ENTRY].copy_from_slice(&second);
        layout.index[ENTRY..2 * ENTRY].copy_from_slice(&first);
        assert!(refused(&layout));
        let mut layout = Layout::from(frame());
        layout.index.pop();
        assert!(refused(&layout));
        // The last cell pointing past the records.
        let mut layout = Layout::from(frame());
        let last = layout.index.len() - 4;
        layout.index[last..].copy_from_slice(&300u32.to_le_bytes());
        assert!(refused(&layout));
        let mut layout = Layout::from(frame());
        layout.records.pop();
        assert!(refused(&layout));
        // A record moved into another cell's place.
        let mut layout = Layout::from(frame());
        let last = layout.records.len() - RECORD;
        let moved: Vec<u8> = layout.records[last..].to_vec();
        layout.records[..RECORD].copy_from_slice(&moved);
        assert!(refused(&layout));
        // One robot twice, in one cell: refused whole (a view reads what it is asked for).
        let twice = Frame {
            broadcasts: vec![broadcast(1, 0.0, 0.0), broadcast(1, 1.0, 0.0)],
        };
        let layout = Layout::from(twice);
        assert!(Frame::try_from(layout.clone()).is_err_and(|error| error == LayoutError::Twice(1)));
        assert!(postcard::from_bytes::<Frame>(&postcard::to_stdvec(&layout).unwrap()).is_err());
    }
}
