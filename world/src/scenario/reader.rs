//! A small reader over a parsed TOML document that remembers where every value came from, so
//! that each complaint names the line and the full key (`agents[3].radius`), and that keys
//! nobody asked for are reported as unknown.

use std::ops::Range;

use glam::Vec2;
use toml::Spanned;
use toml::de::{DeTable, DeValue};

/// What is wrong, where: a byte range of the source, the key path, and the complaint.
#[derive(Clone, Debug, PartialEq)]
pub struct Complaint {
    /// Byte range in the source.
    pub span: Range<usize>,
    /// Full key path, such as `agents[3].radius`.
    pub key: String,
    /// What is wrong.
    pub message: String,
}

pub type Result<T> = std::result::Result<T, Complaint>;

/// A TOML table being read.
pub struct Table<'a> {
    path: String,
    span: Range<usize>,
    entries: Vec<(&'a str, &'a Spanned<DeValue<'a>>)>,
    used: Vec<bool>,
}

/// What a number must be.
#[derive(Clone, Copy, Debug)]
pub enum Bound {
    /// Any finite number.
    Finite,
    /// Finite and > 0.
    Positive,
    /// Finite and >= 0.
    NonNegative,
    /// In [0, 1].
    Probability,
}

impl<'a> Table<'a> {
    /// The root table of a document.
    pub fn root(table: &'a Spanned<DeTable<'a>>) -> Self {
        Self::new(String::new(), table.span(), table.get_ref())
    }

    fn new(path: String, span: Range<usize>, table: &'a DeTable<'a>) -> Self {
        let entries: Vec<_> = table.iter().map(|(k, v)| (k.get_ref().as_ref(), v)).collect();
        let used = vec![false; entries.len()];
        Self {
            path,
            span,
            entries,
            used,
        }
    }

    /// The full path of `key` in this table.
    pub fn key_path(&self, key: &str) -> String {
        if self.path.is_empty() {
            key.to_string()
        } else {
            format!("{}.{key}", self.path)
        }
    }

    /// Where this table starts.
    pub fn span(&self) -> Range<usize> {
        self.span.clone()
    }

    /// A complaint about the value of `key` (at its line), or about the table if it is absent.
    pub fn complaint_about(&self, key: &str, message: impl Into<String>) -> Complaint {
        let span = self
            .entries
            .iter()
            .find(|(k, _)| *k == key)
            .map_or(self.span.clone(), |(_, value)| value.span());
        Complaint {
            span,
            key: self.key_path(key),
            message: message.into(),
        }
    }

    /// A complaint about this table as a whole.
    pub fn complaint(&self, message: impl Into<String>) -> Complaint {
        Complaint {
            span: self.span.clone(),
            key: self.path.clone(),
            message: message.into(),
        }
    }

    /// Each key is read once: a key already read is absent from then on.
    fn take(&mut self, key: &str) -> Option<&'a Spanned<DeValue<'a>>> {
        let index = (0..self.entries.len()).find(|&i| !self.used[i] && self.entries[i].0 == key)?;
        self.used[index] = true;
        Some(self.entries[index].1)
    }

    fn wrong(&self, key: &str, span: Range<usize>, message: impl Into<String>) -> Complaint {
        Complaint {
            span,
            key: self.key_path(key),
            message: message.into(),
        }
    }

    /// A required value: complains about a missing key at the table.
    pub fn required<T>(&self, key: &str, value: Option<T>) -> Result<T> {
        value.ok_or_else(|| Complaint {
            span: self.span.clone(),
            key: self.key_path(key),
            message: "missing".into(),
        })
    }

    /// An optional number within `bound`; integers are accepted where numbers are expected.
    pub fn number(&mut self, key: &str, bound: Bound) -> Result<Option<f64>> {
        let Some(value) = self.take(key) else {
            return Ok(None);
        };
        let number = as_number(value)
            .ok_or_else(|| self.wrong(key, value.span(), format!("expected a number, found {}", kind(value))))?;
        check_bound(number, bound).map_err(|error| self.wrong(key, value.span(), error.to_string()))?;
        Ok(Some(number))
    }

    /// An optional number that may also be the string "inf" (returned as infinity).
    pub fn number_or_inf(&mut self, key: &str, bound: Bound) -> Result<Option<f64>> {
        let Some(value) = self.take(key) else {
            return Ok(None);
        };
        let number = match value.get_ref() {
            DeValue::String(text) if text == "inf" => return Ok(Some(f64::INFINITY)),
            _ => as_number(value),
        };
        match number {
            Some(f64::INFINITY) => Ok(Some(f64::INFINITY)),
            Some(number) => check_bound(number, bound)
                .map(|()| Some(number))
                .map_err(|error| self.wrong(key, value.span(), error.to_string())),
            None => Err(self.wrong(
                key,
                value.span(),
                format!("expected a number or \"inf\", found {}", kind(value)),
            )),
        }
    }

    /// An optional non-negative integer.
    pub fn integer(&mut self, key: &str) -> Result<Option<u64>> {
        let Some(value) = self.take(key) else {
            return Ok(None);
        };
        match value.get_ref() {
            DeValue::Integer(integer) => u64::from_str_radix(integer.as_str(), integer.radix())
                .map(Some)
                .map_err(|_| self.wrong(key, value.span(), "expected a non-negative integer")),
            _ => Err(self.wrong(
                key,
                value.span(),
                format!("expected a non-negative integer, found {}", kind(value)),
            )),
        }
    }

    /// An optional string.
    pub fn string(&mut self, key: &str) -> Result<Option<(String, Range<usize>)>> {
        let Some(value) = self.take(key) else {
            return Ok(None);
        };
        match value.get_ref() {
            DeValue::String(text) => Ok(Some((text.to_string(), value.span()))),
            _ => Err(self.wrong(key, value.span(), format!("expected a string, found {}", kind(value)))),
        }
    }

    /// An optional boolean.
    pub fn boolean(&mut self, key: &str) -> Result<Option<bool>> {
        let Some(value) = self.take(key) else {
            return Ok(None);
        };
        match value.get_ref() {
            DeValue::Boolean(on) => Ok(Some(*on)),
            _ => Err(self.wrong(
                key,
                value.span(),
                format!("expected true or false, found {}", kind(value)),
            )),
        }
    }

    /// An optional string that must name one of `choices`, read as that choice's value.
    pub fn choice<T: Copy>(&mut self, key: &str, choices: &[(&str, T)]) -> Result<Option<T>> {
        let Some((text, span)) = self.string(key)? else {
            return Ok(None);
        };
        match choices.iter().find(|(name, _)| *name == text) {
            Some((_, value)) => Ok(Some(*value)),
            None => {
                let names: Vec<String> = choices.iter().map(|(name, _)| format!("\"{name}\"")).collect();
                let expected = match names.as_slice() {
                    [only] => only.clone(),
                    [init @ .., last] => format!("{} or {last}", init.join(", ")),
                    [] => "nothing".into(),
                };
                Err(self.wrong(key, span, format!("expected {expected}, found \"{text}\"")))
            }
        }
    }

    /// An optional point `[x, y]` of finite numbers.
    pub fn point(&mut self, key: &str) -> Result<Option<(Vec2, Range<usize>)>> {
        let Some(value) = self.take(key) else {
            return Ok(None);
        };
        let point = as_point(value).map_err(|error| self.wrong(key, value.span(), error.to_string()))?;
        Ok(Some((point, value.span())))
    }

    /// An optional point `[x, y]`, or one number meaning `[n, n]`.
    pub fn point_or_scalar(&mut self, key: &str) -> Result<Option<Vec2>> {
        let Some(value) = self.take(key) else {
            return Ok(None);
        };
        if let Some(number) = as_number(value) {
            check_bound(number, Bound::Finite).map_err(|error| self.wrong(key, value.span(), error.to_string()))?;
            return Ok(Some(Vec2::splat(number as f32)));
        }
        as_point(value)
            .map(Some)
            .map_err(|error| self.wrong(key, value.span(), error.to_string()))
    }

    /// An optional list of points `[[x, y], ...]`.
    pub fn points(&mut self, key: &str) -> Result<Option<(Vec<Vec2>, Range<usize>)>> {
        let Some(value) = self.take(key) else {
            return Ok(None);
        };
        let DeValue::Array(items) = value.get_ref() else {
            return Err(self.wrong(
                key,
                value.span(),
                format!("expected a list of [x, y] points, found {}", kind(value)),
            ));
        };
        let mut points = Vec::with_capacity(items.len());
        for (index, item) in items.iter().enumerate() {
            let point = as_point(item).map_err(|error| Complaint {
                span: item.span(),
                key: format!("{}[{index}]", self.key_path(key)),
                message: error.to_string(),
            })?;
            points.push(point);
        }
        Ok(Some((points, value.span())))
    }

    /// An optional sub-table (`[defaults]`).
    pub fn table(&mut self, key: &str) -> Result<Option<Table<'a>>> {
        let Some(value) = self.take(key) else {
            return Ok(None);
        };
        match value.get_ref() {
            DeValue::Table(table) => Ok(Some(Table::new(self.key_path(key), value.span(), table))),
            _ => Err(self.wrong(key, value.span(), format!("expected a table, found {}", kind(value)))),
        }
    }

    /// An optional array of tables (`[[agents]]`); empty when absent.
    pub fn tables(&mut self, key: &str) -> Result<Vec<Table<'a>>> {
        let Some(value) = self.take(key) else {
            return Ok(Vec::new());
        };
        let DeValue::Array(items) = value.get_ref() else {
            return Err(self.wrong(
                key,
                value.span(),
                format!("expected an array of tables ([[{key}]]), found {}", kind(value)),
            ));
        };
        items
            .iter()
            .enumerate()
            .map(|(index, item)| match item.get_ref() {
                DeValue::Table(table) => Ok(Table::new(
                    format!("{}[{index}]", self.key_path(key)),
                    item.span(),
                    table,
                )),
                _ => Err(Complaint {
                    span: item.span(),
                    key: format!("{}[{index}]", self.key_path(key)),
                    message: format!("expected a table, found {}", kind(item)),
                }),
            })
            .collect()
    }

    /// Complains about the first key that was never read.
    pub fn finish(self) -> Result<()> {
        match self.used.iter().position(|used| !used) {
            None => Ok(()),
            Some(index) => {
                let (key, value) = self.entries[index];
                Err(Complaint {
                    span: value.span(),
                    key: self.key_path(key),
                    message: "unknown key".into(),
                })
            }
        }
    }
}

fn kind(value: &Spanned<DeValue<'_>>) -> &'static str {
    match value.get_ref() {
        DeValue::String(_) => "a string",
        DeValue::Integer(_) => "an integer",
        DeValue::Float(_) => "a float",
        DeValue::Boolean(_) => "a boolean",
        DeValue::Datetime(_) => "a date",
        DeValue::Array(_) => "an array",
        DeValue::Table(_) => "a table",
    }
}

fn as_number(value: &Spanned<DeValue<'_>>) -> Option<f64> {
    match value.get_ref() {
        DeValue::Float(float) => float.as_str().parse::<f64>().ok(),
        DeValue::Integer(integer) => i64::from_str_radix(integer.as_str(), integer.radix())
            .ok()
            .map(|i| i as f64),
        _ => None,
    }
}

/// What is wrong with a value, wherever it stands (the reader adds where).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ValueError {
    /// Not a point.
    #[error("expected a point [x, y], found {0}")]
    NotAPoint(&'static str),
    /// A point of other than two numbers.
    #[error("expected a point [x, y], found {0} numbers")]
    PointLength(usize),
    /// Not a number.
    #[error("expected a number, found {0}")]
    NotANumber(&'static str),
    /// Infinite or NaN.
    #[error("must be a finite number, got {0}")]
    NotFinite(f64),
    /// Beyond f32.
    #[error("{0} is too large")]
    TooLarge(f64),
    /// Zero or negative where it must be positive.
    #[error("must be positive, got {0}")]
    NotPositive(f64),
    /// Negative.
    #[error("must not be negative, got {0}")]
    Negative(f64),
    /// Outside 0 to 1.
    #[error("must be between 0 and 1, got {0}")]
    NotAProbability(f64),
}

fn as_point(value: &Spanned<DeValue<'_>>) -> std::result::Result<Vec2, ValueError> {
    let DeValue::Array(items) = value.get_ref() else {
        return Err(ValueError::NotAPoint(kind(value)));
    };
    if items.len() != 2 {
        return Err(ValueError::PointLength(items.len()));
    }
    let mut coordinates = [0.0_f32; 2];
    for (slot, item) in coordinates.iter_mut().zip(items.iter()) {
        let number = as_number(item).ok_or_else(|| ValueError::NotANumber(kind(item)))?;
        check_bound(number, Bound::Finite)?;
        *slot = to_f32(number)?;
    }
    Ok(Vec2::from(coordinates))
}

/// Narrows to f32 (the precision of the ORCA core), refusing values that overflow it.
pub fn to_f32(number: f64) -> std::result::Result<f32, ValueError> {
    let narrow = number as f32;
    if number.is_finite() && !narrow.is_finite() {
        Err(ValueError::TooLarge(number))
    } else {
        Ok(narrow)
    }
}

fn check_bound(number: f64, bound: Bound) -> std::result::Result<(), ValueError> {
    if !number.is_finite() {
        return Err(ValueError::NotFinite(number));
    }
    // The cores compute in f32: judge the value they will see (1e-50 is 0 there).
    let narrow = to_f32(number)?;
    let ok = match bound {
        Bound::Finite => true,
        Bound::Positive => narrow > 0.0,
        Bound::NonNegative => narrow >= 0.0,
        Bound::Probability => (0.0..=1.0).contains(&narrow),
    };
    if ok {
        Ok(())
    } else {
        Err(match bound {
            Bound::Positive => ValueError::NotPositive(number),
            Bound::NonNegative => ValueError::Negative(number),
            // Every finite number is within Bound::Finite: only a probability is left.
            Bound::Probability | Bound::Finite => ValueError::NotAProbability(number),
        })
    }
}
