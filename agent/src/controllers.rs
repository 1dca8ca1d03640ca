//! Loading ORCA-FL's controllers: the built-in .fis files, or the ones a scenario names.
//! This is the IO that [`crate::policy`] stays free of.

use world::scenario::Fuzzy;

use crate::fuzzy::{Fis, fis_file};
use crate::policy::{OrcaFl, ShapeError};

/// The built-in FLC1 (responsibility), MATLAB .fis text.
pub const FLC1: &str = include_str!("../fis/flc1.fis");
/// The built-in FLC2 (predicted velocity), MATLAB .fis text.
pub const FLC2: &str = include_str!("../fis/flc2.fis");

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
            LoadError::Parse { path, source } => write!(f, "{path}: {source}"),
            LoadError::Shape(error) => error.fmt(f),
        }
    }
}

impl std::error::Error for LoadError {}

fn load(path: &Option<String>, builtin: &str, controller: &'static str) -> Result<Fis, LoadError> {
    let (text, name) = match path {
        Some(path) => (
            std::fs::read_to_string(path).map_err(|source| LoadError::Read {
                path: path.clone(),
                source,
            })?,
            path.clone(),
        ),
        None => (builtin.to_string(), format!("built-in {controller}")),
    };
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
    let read = |path: &Option<String>, builtin: &str| match path {
        Some(path) => std::fs::read_to_string(path).map_err(|source| LoadError::Read {
            path: path.clone(),
            source,
        }),
        None => Ok(builtin.to_string()),
    };
    Ok((read(&settings.flc1, FLC1)?, read(&settings.flc2, FLC2)?))
}

/// ORCA-FL from .fis texts (as received in Setup).
pub fn orca_fl_from_texts(flc1: &str, flc2: &str, settings: &Fuzzy, sensor_range: f32) -> Result<OrcaFl, LoadError> {
    let parse = |text: &str, name: &str| {
        fis_file::parse(text).map_err(|source| LoadError::Parse {
            path: name.to_string(),
            source,
        })
    };
    OrcaFl::new(parse(flc1, "FLC1 of Setup")?, parse(flc2, "FLC2 of Setup")?, settings, sensor_range)
        .map_err(LoadError::Shape)
}
