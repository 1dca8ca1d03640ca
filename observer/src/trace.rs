//! The CSV trace of a run: one row per robot per tick, `tick,time,id,x,y,vx,vy`, tick 0 the
//! initial state. Numbers are written in Rust's shortest round-trip form (`{}` of f32), so a
//! trace read back gives the very same f32 values: traces can be compared bit for bit.

use std::fmt;
use std::io::{self, BufRead, BufWriter, Write};

use glam::Vec2;
use world::physics::Body;

use crate::metrics::tick_time;

/// The header line.
pub const HEADER: &str = "tick,time,id,x,y,vx,vy";

/// Writes a trace, buffered, to any writer.
pub struct TraceWriter<W: Write> {
    out: BufWriter<W>,
    dt: f32,
}

impl<W: Write> TraceWriter<W> {
    /// A trace for a run with time step `dt`; writes the header.
    pub fn new(out: W, dt: f32) -> io::Result<TraceWriter<W>> {
        let mut out = BufWriter::new(out);
        writeln!(out, "{HEADER}")?;
        Ok(TraceWriter { out, dt })
    }

    /// Writes the bodies of tick `tick`, robot `i` as id `i`. The time is `tick * dt` rounded
    /// once to f32 (see [`tick_time`]).
    pub fn write_tick(&mut self, tick: u64, bodies: &[Body]) -> io::Result<()> {
        let time = tick_time(tick, self.dt);
        for (id, body) in bodies.iter().enumerate() {
            let (p, v) = (body.position, body.velocity);
            writeln!(self.out, "{tick},{time},{id},{},{},{},{}", p.x, p.y, v.x, v.y)?;
        }
        Ok(())
    }

    /// Flushes the buffer and gives the writer back.
    pub fn finish(self) -> io::Result<W> {
        self.out.into_inner().map_err(io::IntoInnerError::into_error)
    }
}

/// One row of a trace.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TraceRow {
    /// The tick.
    pub tick: u64,
    /// Its time (s).
    pub time: f32,
    /// The robot.
    pub id: usize,
    /// Its state.
    pub body: Body,
}

/// Why a trace could not be read.
#[derive(Debug)]
pub enum TraceError {
    /// Reading failed.
    Io(io::Error),
    /// The first line is not [`HEADER`].
    Header(String),
    /// A row is not seven numbers.
    Row {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

impl fmt::Display for TraceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TraceError::Io(error) => write!(f, "reading the trace: {error}"),
            TraceError::Header(found) => {
                write!(f, "line 1: expected the header `{HEADER}`, found `{found}`")
            }
            TraceError::Row { line, message } => write!(f, "line {line}: {message}"),
        }
    }
}

impl std::error::Error for TraceError {}

/// Reads a trace written by [`TraceWriter`].
pub fn read_trace(input: impl BufRead) -> Result<Vec<TraceRow>, TraceError> {
    let mut lines = input.lines();
    let header = lines.next().transpose().map_err(TraceError::Io)?.unwrap_or_default();
    if header.trim_end() != HEADER {
        return Err(TraceError::Header(header));
    }
    let mut rows = Vec::new();
    for (index, line) in lines.enumerate() {
        let line = line.map_err(TraceError::Io)?;
        let number = index + 2;
        if line.trim().is_empty() {
            continue;
        }
        rows.push(parse_row(&line).map_err(|error| TraceError::Row {
            line: number,
            message: error.to_string(),
        })?);
    }
    Ok(rows)
}

/// What is wrong with one row of a trace.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RowError {
    /// Not seven fields.
    #[error("expected 7 fields, found {0}")]
    Fields(usize),
    /// A field that is not a number.
    #[error("`{text}` is not a number ({column})")]
    NotANumber { text: String, column: &'static str },
    /// The tick is not one.
    #[error("`{0}` is not a tick")]
    NotATick(String),
    /// The robot id is not one.
    #[error("`{0}` is not a robot id")]
    NotAnId(String),
}

fn parse_row(line: &str) -> Result<TraceRow, RowError> {
    let fields: Vec<&str> = line.trim_end().split(',').collect();
    if fields.len() != 7 {
        return Err(RowError::Fields(fields.len()));
    }
    let float = |k: usize| {
        fields[k].parse::<f32>().map_err(|_| RowError::NotANumber {
            text: fields[k].to_string(),
            column: HEADER.split(',').nth(k).unwrap_or(""),
        })
    };
    let tick = fields[0]
        .parse()
        .map_err(|_| RowError::NotATick(fields[0].to_string()))?;
    let id = fields[2]
        .parse()
        .map_err(|_| RowError::NotAnId(fields[2].to_string()))?;
    Ok(TraceRow {
        tick,
        time: float(1)?,
        id,
        body: Body {
            position: Vec2::new(float(3)?, float(4)?),
            velocity: Vec2::new(float(5)?, float(6)?),
        },
    })
}
