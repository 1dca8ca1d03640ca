//! Loading ORCA-FL's controllers: the built-in .fis files, or the ones a scenario names.
//! This is the IO that [`crate::policy`] stays free of.

use world::scenario::Fuzzy;

use crate::fuzzy::{Fis, fis_file};
use crate::policy::{OrcaFl, ShapeError};

/// The built-in FLC1 (responsibility), MATLAB .fis text.
pub const FLC1: &str = include_str!("../fis/flc1.fis");
/// The built-in FLC2 (predicted velocity), MATLAB .fis text.
pub const FLC2: &str = include_str!("../fis/flc2.fis");

/// The largest .fis file read (bytes): far beyond any controller (the built-in ones are a few
/// kilobytes), small enough that a path to the wrong file costs nothing.
pub const MAX_FIS_BYTES: u64 = 1 << 20;

/// Why ORCA-FL's controllers could not be loaded.
#[derive(Debug)]
pub enum LoadError {
    /// A .fis file could not be read.
    Read {
        /// Its path.
        path: String,
        /// What the OS said.
        source: std::io::Error,
    },
    /// A .fis path names no regular file (a directory, a device such as `/dev/zero`).
    NotAFile {
        /// Its path.
        path: String,
    },
    /// A .fis file is larger than [`MAX_FIS_BYTES`].
    TooLarge {
        /// Its path.
        path: String,
    },
    /// A .fis file is not UTF-8 text.
    NotText {
        /// Its path.
        path: String,
    },
    /// A .fis text is malformed.
    Parse {
        /// Its path, or "built-in FLCn".
        path: String,
        /// What is wrong.
        source: fis_file::FisError,
    },
    /// A controller does not have 3 inputs and 1 output.
    Shape(ShapeError),
}

impl std::fmt::Display for LoadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LoadError::Read { path, source } => write!(f, "cannot read {path}: {source}"),
            LoadError::NotAFile { path } => write!(f, "{path}: not a regular file, so not a .fis file"),
            LoadError::TooLarge { path } => write!(f, "{path}: larger than {MAX_FIS_BYTES} bytes, so not a .fis file"),
            LoadError::NotText { path } => write!(f, "{path}: not UTF-8 text, so not a .fis file"),
            LoadError::Parse { path, source } => write!(f, "{path}: {source}"),
            LoadError::Shape(error) => error.fmt(f),
        }
    }
}

impl std::error::Error for LoadError {}

/// Reads a .fis file: a regular file of at most [`MAX_FIS_BYTES`] of UTF-8.
pub fn read_fis(path: &str) -> Result<String, LoadError> {
    use std::io::Read;
    let io = |source| LoadError::Read {
        path: path.to_string(),
        source,
    };
    // Asked before opening: opening a FIFO would block until someone writes to it.
    if !std::fs::metadata(path).map_err(io)?.is_file() {
        return Err(LoadError::NotAFile { path: path.to_string() });
    }
    let file = std::fs::File::open(path).map_err(io)?;
    if !file.metadata().map_err(io)?.is_file() {
        return Err(LoadError::NotAFile { path: path.to_string() });
    }
    let mut bytes = Vec::new();
    file.take(MAX_FIS_BYTES + 1).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() as u64 > MAX_FIS_BYTES {
        return Err(LoadError::TooLarge { path: path.to_string() });
    }
    String::from_utf8(bytes).map_err(|_| LoadError::NotText { path: path.to_string() })
}

/// The text of a controller and the name its errors give: the file `path` names, or the
/// built-in one.
fn text(path: &Option<String>, builtin: &str, controller: &'static str) -> Result<(String, String), LoadError> {
    match path {
        Some(path) => Ok((read_fis(path)?, path.clone())),
        None => Ok((builtin.to_string(), format!("built-in {controller}"))),
    }
}

fn load(path: &Option<String>, builtin: &str, controller: &'static str) -> Result<Fis, LoadError> {
    let (text, name) = text(path, builtin, controller)?;
    fis_file::parse(&text).map_err(|source| LoadError::Parse { path: name, source })
}

/// ORCA-FL with the controllers `settings` name (the built-in ones by default).
pub fn orca_fl(settings: &Fuzzy, sensor_range: f32) -> Result<OrcaFl, LoadError> {
    let flc1 = load(&settings.flc1, FLC1, "FLC1")?;
    let flc2 = load(&settings.flc2, FLC2, "FLC2")?;
    OrcaFl::new(flc1, flc2, settings, sensor_range).map_err(LoadError::Shape)
}

/// The .fis texts of FLC1 and FLC2 named by `settings` (the built-in ones where none is
/// named), to hand to robots that have no files.
pub fn texts(settings: &Fuzzy) -> Result<(String, String), LoadError> {
    let (flc1, _) = text(&settings.flc1, FLC1, "FLC1")?;
    let (flc2, _) = text(&settings.flc2, FLC2, "FLC2")?;
    Ok((flc1, flc2))
}

/// ORCA-FL from .fis texts (as received in Setup).
pub fn orca_fl_from_texts(flc1: &str, flc2: &str, settings: &Fuzzy, sensor_range: f32) -> Result<OrcaFl, LoadError> {
    let parse = |text: &str, name: &str| {
        fis_file::parse(text).map_err(|source| LoadError::Parse {
            path: name.to_string(),
            source,
        })
    };
    OrcaFl::new(
        parse(flc1, "FLC1 of Setup")?,
        parse(flc2, "FLC2 of Setup")?,
        settings,
        sensor_range,
    )
    .map_err(LoadError::Shape)
}
