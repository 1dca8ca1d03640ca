//! One payload per robot, carried as one: the world's Sense of a tick for every robot.
//!
//! On shared memory the batch is a single sample that every agent opens in place, reading
//! only its own record (an offset table makes that O(1)); that costs the world one service
//! instead of one per robot. Backends that address robots one by one (zenoh's
//! `sense/<robot>` keys, the in-process channels) split it at the publisher.
//!
//! Wire format, all integers little-endian `u32`:
//!
//! ```text
//! count | end[0] end[1] ... end[count-1] | records
//! ```
//!
//! Robot `i`'s record is `records[end[i-1]..end[i]]` (`end[-1]` = 0); an empty record means
//! nothing for that robot this time. Each record is a whole codec payload, checked by the
//! codec as any other.

use crate::codec::MAX_ROBOTS;

const WORD: usize = std::mem::size_of::<u32>();

/// Why a batch cannot be read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BatchError {
    /// Shorter than its own offset table.
    #[error("batch of {len} bytes is shorter than its offset table")]
    Truncated {
        /// Its length.
        len: usize,
    },
    /// Claims more robots than any run has.
    #[error("batch for {count} robots, at most {MAX_ROBOTS}")]
    TooManyRobots {
        /// The count it claims.
        count: usize,
    },
    /// An offset runs backwards or past the end of the records.
    #[error("batch record {robot} ends at {end}, outside {start}..={len}")]
    BadOffset {
        /// The robot whose record it is.
        robot: u32,
        /// Where the record before it ended.
        start: usize,
        /// Where this one claims to end.
        end: usize,
        /// Bytes of records.
        len: usize,
    },
}

/// The bytes of a batch of `robots` records of `record` bytes each.
pub fn batch_len(robots: usize, record: usize) -> usize {
    robots.saturating_mul(record.saturating_add(WORD)).saturating_add(WORD)
}

/// Builds a batch, robot by robot in increasing id.
#[derive(Clone, Debug)]
pub struct BatchBuilder {
    ends: Vec<u32>,
    records: Vec<u8>,
    /// The lowest robot that may still be pushed.
    next: usize,
}

impl BatchBuilder {
    /// An empty batch for a run of `robots` robots.
    pub fn new(robots: usize) -> Self {
        Self {
            ends: vec![0; robots],
            records: Vec::new(),
            next: 0,
        }
    }

    /// Robots in the batch.
    pub fn robots(&self) -> usize {
        self.ends.len()
    }

    /// Sets robot `robot`'s record. Robots must come in increasing id; the ones skipped get
    /// nothing. Returns false (and changes nothing) for a robot outside the batch, out of
    /// order, or past 4 GiB of records.
    pub fn push(&mut self, robot: u32, payload: &[u8]) -> bool {
        let index = robot as usize;
        if index < self.next || index >= self.ends.len() || self.records.len() + payload.len() > u32::MAX as usize {
            return false;
        }
        let start = self.records.len() as u32;
        self.ends[self.next..index].fill(start);
        self.records.extend_from_slice(payload);
        self.ends[index] = self.records.len() as u32;
        self.next = index + 1;
        true
    }

    /// The batch's bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut bytes = Vec::with_capacity(WORD * (1 + self.ends.len()) + self.records.len());
        bytes.extend_from_slice(&(self.ends.len() as u32).to_le_bytes());
        let last = self.records.len() as u32;
        for (index, end) in self.ends.iter().enumerate() {
            // Robots after the last one pushed are empty.
            let end = if index < self.next { *end } else { last };
            bytes.extend_from_slice(&end.to_le_bytes());
        }
        bytes.extend_from_slice(&self.records);
        bytes
    }
}

/// A batch opened for reading: its table checked for length, not yet its offsets.
#[derive(Clone, Copy, Debug)]
pub struct Batch<'a> {
    table: &'a [u8],
    records: &'a [u8],
}

impl<'a> Batch<'a> {
    /// Opens `bytes` as a batch.
    pub fn open(bytes: &'a [u8]) -> Result<Self, BatchError> {
        let truncated = BatchError::Truncated { len: bytes.len() };
        let count = read_u32(bytes, 0).ok_or(truncated)? as usize;
        if count > MAX_ROBOTS {
            return Err(BatchError::TooManyRobots { count });
        }
        let table_end = WORD * (1 + count);
        if bytes.len() < table_end {
            return Err(truncated);
        }
        Ok(Self {
            table: &bytes[WORD..table_end],
            records: &bytes[table_end..],
        })
    }

    /// Robots in the batch.
    pub fn robots(&self) -> usize {
        self.table.len() / WORD
    }

    /// Robot `robot`'s record: empty if it has none (or is outside the batch).
    pub fn record(&self, robot: u32) -> Result<&'a [u8], BatchError> {
        let index = robot as usize;
        if index >= self.robots() {
            return Ok(&[]);
        }
        let start = if index == 0 { 0 } else { self.end(index - 1) };
        let end = self.end(index);
        if start > end || end > self.records.len() {
            return Err(BatchError::BadOffset {
                robot,
                start,
                end,
                len: self.records.len(),
            });
        }
        Ok(&self.records[start..end])
    }

    /// What robot `robot` is handed, as every backend does it: nothing if its record is empty,
    /// an empty payload if the record cannot be read (for the codec to reject and the receiver
    /// to count), else the record.
    pub fn delivery(&self, robot: u32) -> Option<&'a [u8]> {
        match self.record(robot) {
            Ok([]) => None,
            Ok(record) => Some(record),
            Err(_) => Some(&[]),
        }
    }

    fn end(&self, index: usize) -> usize {
        read_u32(self.table, index * WORD).unwrap_or(u32::MAX) as usize
    }
}

fn read_u32(bytes: &[u8], at: usize) -> Option<u32> {
    let word = bytes.get(at..at + WORD)?;
    Some(u32::from_le_bytes(word.try_into().ok()?))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn built(records: &[(u32, &[u8])], robots: usize) -> Vec<u8> {
        let mut builder = BatchBuilder::new(robots);
        for (robot, payload) in records {
            assert!(builder.push(*robot, payload));
        }
        builder.to_bytes()
    }

    #[test]
    fn every_robot_reads_its_own_record() {
        let bytes = built(&[(0, b"zero"), (2, b"two!"), (3, b"")], 5);
        let batch = Batch::open(&bytes).unwrap();
        assert_eq!(batch.robots(), 5);
        assert_eq!(batch.record(0).unwrap(), b"zero");
        assert_eq!(batch.record(1).unwrap(), b"");
        assert_eq!(batch.record(2).unwrap(), b"two!");
        assert_eq!(batch.record(3).unwrap(), b"");
        assert_eq!(batch.record(4).unwrap(), b"");
        assert_eq!(batch.record(99).unwrap(), b"");
        let handed: Vec<Option<&[u8]>> = (0..5).map(|robot| batch.delivery(robot)).collect();
        assert_eq!(handed, vec![Some(&b"zero"[..]), None, Some(&b"two!"[..]), None, None]);
    }

    #[test]
    fn robots_out_of_order_or_outside_are_refused() {
        let mut builder = BatchBuilder::new(3);
        assert!(builder.push(1, b"one"));
        assert!(!builder.push(0, b"zero"), "out of order");
        assert!(!builder.push(1, b"again"), "pushed twice");
        assert!(!builder.push(3, b"outside"));
        assert!(builder.push(2, b"two"));
        let bytes = builder.to_bytes();
        let batch = Batch::open(&bytes).unwrap();
        assert_eq!(batch.record(0).unwrap(), b"");
        assert_eq!(batch.record(1).unwrap(), b"one");
        assert_eq!(batch.record(2).unwrap(), b"two");
    }

    #[test]
    fn corrupt_tables_are_errors_not_panics() {
        let good = built(&[(0, b"abc"), (1, b"defg")], 2);
        assert!(matches!(Batch::open(&good[..3]), Err(BatchError::Truncated { .. })));
        assert!(matches!(Batch::open(&good[..8]), Err(BatchError::Truncated { .. })));
        let huge = (MAX_ROBOTS as u32 + 1).to_le_bytes();
        assert!(matches!(Batch::open(&huge), Err(BatchError::TooManyRobots { .. })));
        // Robot 1's end past the records.
        let mut past = good.clone();
        past[8..12].copy_from_slice(&100u32.to_le_bytes());
        let batch = Batch::open(&past).unwrap();
        assert_eq!(batch.record(0).unwrap(), b"abc");
        assert!(matches!(batch.record(1), Err(BatchError::BadOffset { robot: 1, .. })));
        assert_eq!(
            batch.delivery(1),
            Some(&[][..]),
            "handed on empty, for the codec to reject"
        );
        // Robot 1 ends before robot 0.
        let mut backwards = good;
        backwards[8..12].copy_from_slice(&1u32.to_le_bytes());
        assert!(Batch::open(&backwards).unwrap().record(1).is_err());
    }
}
