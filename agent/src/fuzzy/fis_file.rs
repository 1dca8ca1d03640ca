//! MATLAB's text `.fis` format (Fuzzy Logic Toolbox): [`parse`] reads one into a [`Fis`],
//! [`write`] writes one.
//!
//! [`write`] produces exactly this layout (Version is always 2.0):
//!
//! ```text
//! [System]
//! Name='flc1'
//! Type='mamdani'
//! Version=2.0
//! NumInputs=3
//! NumOutputs=1
//! NumRules=48
//! AndMethod='min'
//! OrMethod='max'
//! ImpMethod='min'
//! AggMethod='max'
//! DefuzzMethod='centroid'
//!
//! [Input1]
//! Name='distance'
//! Range=[0 100]
//! NumMFs=4
//! MF1='VN':'trimf',[-33 0 33]
//! ...
//!
//! [Output1]
//! ...
//!
//! [Rules]
//! 1 4 1, 1 (1) : 1
//! ```
//!
//! A rule line holds the input term numbers (0 = don't care, negative = NOT), a comma, the
//! output term numbers, the weight in parentheses, a colon and the connection (1 = AND,
//! 2 = OR).
//!
//! [`parse`] is tolerant of layout: blank lines and `%` comments (whole lines, or after a
//! value) are ignored, spaces may surround `=` and the tokens of a value, sections may come
//! in any order, numbers in brackets may be separated by commas, a [Rules] section with no
//! rules may be left out and Version is optional. It is strict about content: anything
//! malformed is a [`FisError`] naming the line, never a panic, and a system that parses can
//! be evaluated (every rule refers to existing terms, every range is increasing).
//!
//! Strings are in single quotes; a quote inside one is doubled (`'it''s'`), as in MATLAB
//! source. A control character (a line break, say) cannot be written inside a name: [`write`]
//! writes it as a space, and [`parse`] refuses one.
//! Numbers are written in Rust's shortest round-trip form (`100`, `0.5`), so that they read
//! back to the same `f64`, and a file that [`write`] produced is written again byte for byte
//! after [`parse`].

use std::collections::BTreeMap;
use std::fmt::{self, Write as _};

use super::defuzzify::Defuzzification;
use super::membership::Membership;
use super::system::{Aggregation, AndMethod, Connection, Fis, Implication, OrMethod, Rule, Term, Variable};

/// What kind of mistake a [`FisError`] reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FisErrorKind {
    /// A line that is neither `[Section]`, `Key=value` nor a rule, or a value of the wrong
    /// shape (a missing quote, bracket, comma or colon, something left over).
    Syntax,
    /// An unknown, repeated or missing section.
    Section,
    /// An unknown, repeated or missing key.
    Key,
    /// Not a number, not a finite one, or not a whole one where a count or a term number is
    /// due.
    Number,
    /// NumInputs, NumOutputs, NumRules or NumMFs disagreeing with what the file holds.
    Count,
    /// A Type other than 'mamdani', or an unknown method name.
    Method,
    /// A Range that is not two numbers, low below high.
    Range,
    /// Membership function parameters that [`Membership::from_matlab`] rejects.
    Membership,
    /// A rule with the wrong number of terms, a term that does not exist, a weight outside
    /// [0, 1] or a connection other than 1 or 2.
    Rule,
}

/// Why a `.fis` text could not be read: where, and what is wrong.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FisError {
    /// The line (1-based).
    pub line: usize,
    /// The kind of mistake.
    pub kind: FisErrorKind,
    /// What is wrong.
    pub message: String,
}

impl FisError {
    fn new(line: usize, kind: FisErrorKind, message: impl Into<String>) -> Self {
        Self {
            line,
            kind,
            message: message.into(),
        }
    }
}

impl fmt::Display for FisError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}: {}", self.line, self.message)
    }
}

impl std::error::Error for FisError {}

type Result<T> = std::result::Result<T, FisError>;

const AND_METHODS: &[(&str, AndMethod)] = &[("min", AndMethod::Min), ("prod", AndMethod::Prod)];
const OR_METHODS: &[(&str, OrMethod)] = &[("max", OrMethod::Max), ("probor", OrMethod::ProbOr)];
const IMPLICATIONS: &[(&str, Implication)] = &[("min", Implication::Min), ("prod", Implication::Prod)];
const AGGREGATIONS: &[(&str, Aggregation)] = &[
    ("max", Aggregation::Max),
    ("sum", Aggregation::Sum),
    ("probor", Aggregation::ProbOr),
];
const DEFUZZIFICATIONS: [Defuzzification; 5] = [
    Defuzzification::Centroid,
    Defuzzification::Bisector,
    Defuzzification::MeanOfMaximum,
    Defuzzification::SmallestOfMaximum,
    Defuzzification::LargestOfMaximum,
];

fn name_in<T: PartialEq>(table: &[(&'static str, T)], value: &T) -> &'static str {
    table
        .iter()
        .find(|(_, v)| v == value)
        .map(|(name, _)| *name)
        .expect("every method has a MATLAB name")
}

// ---------------------------------------------------------------------------------------------
// Writing

/// Writes `fis` in MATLAB's `.fis` text layout (see the module documentation).
pub fn write(fis: &Fis) -> String {
    let mut out = String::new();
    write_to(&mut out, fis).expect("writing to a String cannot fail");
    out
}

fn write_to(out: &mut String, fis: &Fis) -> fmt::Result {
    writeln!(out, "[System]")?;
    writeln!(out, "Name={}", quote(&fis.name))?;
    writeln!(out, "Type='mamdani'")?;
    writeln!(out, "Version=2.0")?;
    writeln!(out, "NumInputs={}", fis.inputs.len())?;
    writeln!(out, "NumOutputs={}", fis.outputs.len())?;
    writeln!(out, "NumRules={}", fis.rules.len())?;
    writeln!(out, "AndMethod='{}'", name_in(AND_METHODS, &fis.and_method))?;
    writeln!(out, "OrMethod='{}'", name_in(OR_METHODS, &fis.or_method))?;
    writeln!(out, "ImpMethod='{}'", name_in(IMPLICATIONS, &fis.implication))?;
    writeln!(out, "AggMethod='{}'", name_in(AGGREGATIONS, &fis.aggregation))?;
    writeln!(out, "DefuzzMethod='{}'", fis.defuzzification.matlab_name())?;
    for (kind, variables) in [("Input", &fis.inputs), ("Output", &fis.outputs)] {
        for (index, variable) in variables.iter().enumerate() {
            writeln!(out)?;
            writeln!(out, "[{kind}{}]", index + 1)?;
            writeln!(out, "Name={}", quote(&variable.name))?;
            writeln!(out, "Range=[{} {}]", variable.range[0], variable.range[1])?;
            writeln!(out, "NumMFs={}", variable.terms.len())?;
            for (number, term) in variable.terms.iter().enumerate() {
                writeln!(
                    out,
                    "MF{}={}:'{}',[{}]",
                    number + 1,
                    quote(&term.name),
                    term.membership.matlab_name(),
                    joined(&term.membership.params())
                )?;
            }
        }
    }
    writeln!(out)?;
    writeln!(out, "[Rules]")?;
    for rule in &fis.rules {
        let connection = match rule.connection {
            Connection::And => 1,
            Connection::Or => 2,
        };
        writeln!(
            out,
            "{}, {} ({}) : {}",
            joined(&rule.antecedent),
            joined(&rule.consequent),
            rule.weight,
            connection
        )?;
    }
    Ok(())
}

/// `items` with their `Display` forms separated by spaces.
fn joined<T: fmt::Display>(items: &[T]) -> String {
    let mut out = String::new();
    for (i, item) in items.iter().enumerate() {
        if i > 0 {
            out.push(' ');
        }
        // Writing to a String cannot fail.
        let _ = write!(out, "{item}");
    }
    out
}

/// `text` in single quotes, quotes doubled, control characters as spaces.
fn quote(text: &str) -> String {
    let mut out = String::with_capacity(text.len() + 2);
    out.push('\'');
    for c in text.chars() {
        match c {
            '\'' => out.push_str("''"),
            c if c.is_control() => out.push(' '),
            c => out.push(c),
        }
    }
    out.push('\'');
    out
}

// ---------------------------------------------------------------------------------------------
// Reading: tokens of one value

/// A token of a value: a quoted string, a bare word (a number) or a punctuation mark.
#[derive(Clone, Debug, PartialEq)]
enum Token<'a> {
    Str(String),
    Word(&'a str),
    Punct(char),
}

const PUNCTUATION: &[char] = &['[', ']', '(', ')', ',', ':', '=', ';'];

fn describe(token: Option<&Token<'_>>) -> String {
    match token {
        None => "the end of the line".into(),
        Some(Token::Str(s)) => format!("the string '{s}'"),
        Some(Token::Word(w)) => format!("'{w}'"),
        Some(Token::Punct(c)) => format!("'{c}'"),
    }
}

/// Splits `text` into tokens; a `%` outside a string starts a comment.
fn tokenize<'a>(text: &'a str, line: usize, context: &str) -> Result<Vec<Token<'a>>> {
    let mut tokens = Vec::new();
    let mut chars = text.char_indices().peekable();
    while let Some(&(start, c)) = chars.peek() {
        if c.is_whitespace() {
            chars.next();
        } else if c == '%' {
            break;
        } else if c == '\'' {
            chars.next();
            let mut string = String::new();
            loop {
                match chars.next() {
                    None => {
                        return Err(FisError::new(
                            line,
                            FisErrorKind::Syntax,
                            format!("{context}: a string is not closed (a quote is missing)"),
                        ));
                    }
                    Some((_, '\'')) => {
                        if matches!(chars.peek(), Some(&(_, '\''))) {
                            chars.next();
                            string.push('\'');
                        } else {
                            break;
                        }
                    }
                    // A name holds no control characters (a stray carriage return in
                    // a line would otherwise not survive being written again).
                    Some((_, c)) if c.is_control() => {
                        return Err(FisError::new(
                            line,
                            FisErrorKind::Syntax,
                            format!("{context}: a string holds the control character {c:?}"),
                        ));
                    }
                    Some((_, c)) => string.push(c),
                }
            }
            tokens.push(Token::Str(string));
        } else if PUNCTUATION.contains(&c) {
            chars.next();
            tokens.push(Token::Punct(c));
        } else {
            let mut end = start;
            while let Some(&(i, c)) = chars.peek() {
                if c.is_whitespace() || c == '%' || c == '\'' || PUNCTUATION.contains(&c) {
                    break;
                }
                end = i + c.len_utf8();
                chars.next();
            }
            tokens.push(Token::Word(&text[start..end]));
        }
    }
    Ok(tokens)
}

/// Reads the tokens of one value in order, with errors naming the line and the key.
struct Cursor<'a> {
    tokens: Vec<Token<'a>>,
    position: usize,
    line: usize,
    context: String,
}

impl<'a> Cursor<'a> {
    fn new(text: &'a str, line: usize, context: impl Into<String>) -> Result<Self> {
        let context = context.into();
        Ok(Self {
            tokens: tokenize(text, line, &context)?,
            position: 0,
            line,
            context,
        })
    }

    fn peek(&self) -> Option<&Token<'a>> {
        self.tokens.get(self.position)
    }

    fn error(&self, kind: FisErrorKind, message: impl fmt::Display) -> FisError {
        FisError::new(self.line, kind, format!("{}: {message}", self.context))
    }

    fn expected(&self, what: &str) -> FisError {
        self.error(
            FisErrorKind::Syntax,
            format_args!("expected {what}, found {}", describe(self.peek())),
        )
    }

    fn punct(&mut self, c: char) -> Result<()> {
        if self.peek() == Some(&Token::Punct(c)) {
            self.position += 1;
            Ok(())
        } else {
            Err(self.expected(&format!("'{c}'")))
        }
    }

    fn string(&mut self, what: &str) -> Result<String> {
        if let Some(Token::Str(s)) = self.peek() {
            let s = s.clone();
            self.position += 1;
            Ok(s)
        } else {
            Err(self.expected(&format!("{what} in single quotes")))
        }
    }

    fn word(&mut self, what: &str) -> Result<&'a str> {
        if let Some(&Token::Word(w)) = self.peek() {
            self.position += 1;
            Ok(w)
        } else {
            Err(self.expected(what))
        }
    }

    fn number(&mut self) -> Result<f64> {
        let word = self.word("a number")?;
        match word.parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(x),
            Ok(_) => Err(self.error(FisErrorKind::Number, format_args!("'{word}' is not a finite number"))),
            Err(_) => Err(self.error(FisErrorKind::Number, format_args!("'{word}' is not a number"))),
        }
    }

    fn count(&mut self) -> Result<usize> {
        let word = self.word("a whole number")?;
        word.parse().map_err(|_| {
            self.error(
                FisErrorKind::Number,
                format_args!("'{word}' is not a count (a whole number, 0 or more)"),
            )
        })
    }

    fn integer(&mut self) -> Result<i32> {
        let word = self.word("a whole number")?;
        word.parse()
            .map_err(|_| self.error(FisErrorKind::Number, format_args!("'{word}' is not a whole number")))
    }

    /// `[x y z]`, the numbers separated by spaces or commas.
    fn numbers_in_brackets(&mut self) -> Result<Vec<f64>> {
        self.punct('[')?;
        let mut numbers = Vec::new();
        loop {
            if self.peek() == Some(&Token::Punct(']')) {
                self.position += 1;
                return Ok(numbers);
            }
            if !numbers.is_empty() && self.peek() == Some(&Token::Punct(',')) {
                self.position += 1;
            }
            if !matches!(self.peek(), Some(Token::Word(_))) {
                return Err(self.expected("a number or ']'"));
            }
            numbers.push(self.number()?);
        }
    }

    /// A method name from `table`.
    fn method<T: Copy>(&mut self, table: &[(&'static str, T)]) -> Result<T> {
        let name = self.string("a method name")?;
        match table.iter().find(|(n, _)| *n == name) {
            Some(&(_, method)) => Ok(method),
            None => {
                let known: Vec<&str> = table.iter().map(|(n, _)| *n).collect();
                Err(self.error(
                    FisErrorKind::Method,
                    format_args!("unknown method '{name}' (known: {})", known.join(", ")),
                ))
            }
        }
    }

    fn end(&self) -> Result<()> {
        if self.position == self.tokens.len() {
            Ok(())
        } else {
            Err(self.expected("the end of the line"))
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Reading: sections and keys

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum SectionId {
    System,
    Input(usize),
    Output(usize),
    Rules,
}

impl fmt::Display for SectionId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SectionId::System => write!(f, "[System]"),
            SectionId::Input(n) => write!(f, "[Input{n}]"),
            SectionId::Output(n) => write!(f, "[Output{n}]"),
            SectionId::Rules => write!(f, "[Rules]"),
        }
    }
}

/// A section: its header's line and its other lines (line number, trimmed text), without
/// blank lines and comments.
struct Section<'a> {
    id: SectionId,
    line: usize,
    body: Vec<(usize, &'a str)>,
}

fn section_header(text: &str, line: usize) -> Result<SectionId> {
    let syntax = |message: String| FisError::new(line, FisErrorKind::Syntax, message);
    let Some(close) = text.find(']') else {
        return Err(syntax(format!("section header '{text}' has no ']'")));
    };
    let rest = text[close + 1..].trim_start();
    if !(rest.is_empty() || rest.starts_with('%')) {
        return Err(syntax(format!("unexpected '{rest}' after the section header")));
    }
    let name = text[1..close].trim();
    let numbered = |prefix: &str| {
        name.strip_prefix(prefix)
            .filter(|digits| !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()))
    };
    let section_error = |message: String| FisError::new(line, FisErrorKind::Section, message);
    let number = |digits: &str, what: &str| match digits.parse::<usize>() {
        Ok(0) => Err(section_error(format!("[{name}]: {what} are numbered from 1"))),
        Ok(n) => Ok(n),
        Err(_) => Err(section_error(format!("[{name}]: the number is too large"))),
    };
    match name {
        "System" => Ok(SectionId::System),
        "Rules" => Ok(SectionId::Rules),
        _ => {
            if let Some(digits) = numbered("Input") {
                number(digits, "inputs").map(SectionId::Input)
            } else if let Some(digits) = numbered("Output") {
                number(digits, "outputs").map(SectionId::Output)
            } else {
                Err(section_error(format!(
                    "unknown section [{name}] (known: [System], [InputN], [OutputN], [Rules])"
                )))
            }
        }
    }
}

/// The sections of `text`, and the number of its last line.
fn split_sections(text: &str) -> Result<(Vec<Section<'_>>, usize)> {
    let mut sections: Vec<Section<'_>> = Vec::new();
    let mut last_line = 0;
    for (index, raw) in text.lines().enumerate() {
        let line = index + 1;
        last_line = line;
        let trimmed = raw.trim();
        if trimmed.is_empty() || trimmed.starts_with('%') {
            continue;
        }
        if trimmed.starts_with('[') {
            let id = section_header(trimmed, line)?;
            if let Some(first) = sections.iter().find(|s| s.id == id) {
                return Err(FisError::new(
                    line,
                    FisErrorKind::Section,
                    format!("{id} appears twice (first on line {})", first.line),
                ));
            }
            sections.push(Section {
                id,
                line,
                body: Vec::new(),
            });
        } else if let Some(section) = sections.last_mut() {
            section.body.push((line, trimmed));
        } else {
            return Err(FisError::new(
                line,
                FisErrorKind::Syntax,
                format!("expected a section header such as [System], found '{trimmed}'"),
            ));
        }
    }
    Ok((sections, last_line))
}

/// One `Key=value` line of a section.
#[derive(Clone, Copy)]
struct Entry<'a> {
    line: usize,
    key: &'a str,
    value: &'a str,
    section: SectionId,
}

impl<'a> Entry<'a> {
    fn new(line: usize, text: &'a str, section: SectionId) -> Result<Self> {
        match text.split_once('=') {
            Some((key, value)) if !key.trim().is_empty() => Ok(Self {
                line,
                key: key.trim(),
                value,
                section,
            }),
            _ => Err(FisError::new(
                line,
                FisErrorKind::Syntax,
                format!("expected Key=value, found '{text}'"),
            )),
        }
    }

    fn error(&self, kind: FisErrorKind, message: String) -> FisError {
        FisError::new(self.line, kind, message)
    }

    /// The value, read by `read`, which must use all of it.
    fn read<T>(&self, read: impl FnOnce(&mut Cursor<'a>) -> Result<T>) -> Result<T> {
        let mut cursor = Cursor::new(self.value, self.line, self.key)?;
        let value = read(&mut cursor)?;
        cursor.end()?;
        Ok(value)
    }

    /// Keeps `value` in `slot`, which must be empty: a key is given once.
    fn store<T>(&self, slot: &mut Slot<T>, value: T) -> Result<()> {
        if let Some((_, first)) = slot {
            return Err(self.error(
                FisErrorKind::Key,
                format!("{} appears twice in {} (first on line {first})", self.key, self.section),
            ));
        }
        *slot = Some((value, self.line));
        Ok(())
    }

    /// Reads the value with `read` and keeps it in `slot`.
    fn set<T>(&self, slot: &mut Slot<T>, read: impl FnOnce(&mut Cursor<'a>) -> Result<T>) -> Result<()> {
        let value = self.read(read)?;
        self.store(slot, value)
    }

    fn unknown(&self) -> FisError {
        self.error(
            FisErrorKind::Key,
            format!("unknown key '{}' in {}", self.key, self.section),
        )
    }
}

/// A value with the line it was read from.
type Slot<T> = Option<(T, usize)>;

fn required<T>(slot: Slot<T>, key: &str, section: &Section<'_>) -> Result<(T, usize)> {
    slot.ok_or_else(|| FisError::new(section.line, FisErrorKind::Key, format!("{} has no {key}", section.id)))
}

/// What [System] says; the counts with the lines they were read from.
struct System {
    name: String,
    num_inputs: (usize, usize),
    num_outputs: (usize, usize),
    num_rules: (usize, usize),
    and_method: AndMethod,
    or_method: OrMethod,
    implication: Implication,
    aggregation: Aggregation,
    defuzzification: Defuzzification,
}

fn defuzzification(cursor: &mut Cursor<'_>) -> Result<Defuzzification> {
    let name = cursor.string("a method name")?;
    Defuzzification::from_matlab(&name).ok_or_else(|| {
        let known: Vec<&str> = DEFUZZIFICATIONS.iter().map(|d| d.matlab_name()).collect();
        cursor.error(
            FisErrorKind::Method,
            format_args!("unknown method '{name}' (known: {})", known.join(", ")),
        )
    })
}

fn parse_system(section: &Section<'_>) -> Result<System> {
    let (mut name, mut kind, mut version) = (None, None, None);
    let (mut num_inputs, mut num_outputs, mut num_rules) = (None, None, None);
    let (mut and_method, mut or_method, mut implication, mut aggregation, mut defuzz) = (None, None, None, None, None);
    for &(line, text) in &section.body {
        let entry = Entry::new(line, text, section.id)?;
        match entry.key {
            "Name" => entry.set(&mut name, |c| c.string("the name"))?,
            "Type" => {
                let type_name = entry.read(|c| c.string("the type"))?;
                if type_name != "mamdani" {
                    return Err(entry.error(
                        FisErrorKind::Method,
                        format!("Type is '{type_name}'; only 'mamdani' systems are supported"),
                    ));
                }
                entry.store(&mut kind, ())?;
            }
            "Version" => entry.set(&mut version, Cursor::number)?,
            "NumInputs" => entry.set(&mut num_inputs, Cursor::count)?,
            "NumOutputs" => entry.set(&mut num_outputs, Cursor::count)?,
            "NumRules" => entry.set(&mut num_rules, Cursor::count)?,
            "AndMethod" => entry.set(&mut and_method, |c| c.method(AND_METHODS))?,
            "OrMethod" => entry.set(&mut or_method, |c| c.method(OR_METHODS))?,
            "ImpMethod" => entry.set(&mut implication, |c| c.method(IMPLICATIONS))?,
            "AggMethod" => entry.set(&mut aggregation, |c| c.method(AGGREGATIONS))?,
            "DefuzzMethod" => entry.set(&mut defuzz, defuzzification)?,
            _ => return Err(entry.unknown()),
        }
    }
    let name = required(name, "Name", section)?.0;
    required(kind, "Type", section)?;
    let num_inputs = required(num_inputs, "NumInputs", section)?;
    let num_outputs = required(num_outputs, "NumOutputs", section)?;
    let num_rules = required(num_rules, "NumRules", section)?;
    Ok(System {
        name,
        num_inputs,
        num_outputs,
        num_rules,
        and_method: required(and_method, "AndMethod", section)?.0,
        or_method: required(or_method, "OrMethod", section)?.0,
        implication: required(implication, "ImpMethod", section)?.0,
        aggregation: required(aggregation, "AggMethod", section)?.0,
        defuzzification: required(defuzz, "DefuzzMethod", section)?.0,
    })
}

/// `MF7` → Some("7").
fn mf_digits(key: &str) -> Option<&str> {
    key.strip_prefix("MF")
        .filter(|digits| !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()))
}

/// `'name':'kind',[params]`.
fn parse_term(entry: &Entry<'_>) -> Result<Term> {
    let (name, kind, params) = entry.read(|c| {
        let name = c.string("the term's name")?;
        c.punct(':')?;
        let kind = c.string("the membership function's type")?;
        c.punct(',')?;
        let params = c.numbers_in_brackets()?;
        Ok((name, kind, params))
    })?;
    let membership = Membership::from_matlab(&kind, &params)
        .map_err(|e| entry.error(FisErrorKind::Membership, format!("{} '{name}': {e}", entry.key)))?;
    Ok(Term { name, membership })
}

fn parse_range(entry: &Entry<'_>) -> Result<[f64; 2]> {
    let numbers = entry.read(Cursor::numbers_in_brackets)?;
    let &[low, high] = numbers.as_slice() else {
        return Err(entry.error(
            FisErrorKind::Range,
            format!("Range needs two numbers [low high], found {}", numbers.len()),
        ));
    };
    if low >= high {
        return Err(entry.error(FisErrorKind::Range, format!("Range [{low} {high}] needs low < high")));
    }
    Ok([low, high])
}

fn parse_variable(section: &Section<'_>) -> Result<Variable> {
    let id = section.id;
    let (mut name, mut range, mut num_mfs) = (None, None, None);
    let mut terms: BTreeMap<usize, (Term, usize)> = BTreeMap::new();
    for &(line, text) in &section.body {
        let entry = Entry::new(line, text, id)?;
        match entry.key {
            "Name" => entry.set(&mut name, |c| c.string("the name"))?,
            "Range" => {
                let value = parse_range(&entry)?;
                entry.store(&mut range, value)?;
            }
            "NumMFs" => entry.set(&mut num_mfs, Cursor::count)?,
            key => {
                let Some(digits) = mf_digits(key) else {
                    return Err(entry.unknown());
                };
                let number = match digits.parse::<usize>() {
                    Ok(0) => return Err(entry.error(FisErrorKind::Key, format!("{key}: terms are numbered from 1"))),
                    Ok(n) => n,
                    Err(_) => return Err(entry.error(FisErrorKind::Key, format!("{key}: the number is too large"))),
                };
                let term = parse_term(&entry)?;
                if let Some((_, first)) = terms.get(&number) {
                    return Err(entry.error(
                        FisErrorKind::Key,
                        format!("MF{number} appears twice in {id} (first on line {first})"),
                    ));
                }
                terms.insert(number, (term, line));
            }
        }
    }
    let name = required(name, "Name", section)?.0;
    let range = required(range, "Range", section)?.0;
    let (num_mfs, num_mfs_line) = required(num_mfs, "NumMFs", section)?;
    for (&number, &(_, line)) in &terms {
        if number > num_mfs {
            return Err(FisError::new(
                line,
                FisErrorKind::Count,
                format!("MF{number} in {id}, which has NumMFs={num_mfs}"),
            ));
        }
    }
    if terms.len() < num_mfs {
        let missing = first_missing(terms.keys());
        return Err(FisError::new(
            num_mfs_line,
            FisErrorKind::Count,
            format!("NumMFs={num_mfs} but {id} has no MF{missing}"),
        ));
    }
    Ok(Variable {
        name,
        range,
        terms: terms.into_values().map(|(term, _)| term).collect(),
    })
}

/// The smallest number from 1 up that `numbers` (increasing, distinct, ≥ 1) lacks.
fn first_missing<'n>(numbers: impl Iterator<Item = &'n usize>) -> usize {
    let mut expected = 1;
    for &number in numbers {
        if number != expected {
            break;
        }
        expected += 1;
    }
    expected
}

/// The [InputN] (or [OutputN]) sections as variables, checked against NumInputs (NumOutputs).
fn parse_variables(
    sections: &[Section<'_>],
    number_of: fn(SectionId) -> Option<usize>,
    (count, count_line): (usize, usize),
    count_key: &str,
    kind: &str,
) -> Result<Vec<Variable>> {
    let numbered: BTreeMap<usize, &Section<'_>> = sections
        .iter()
        .filter_map(|s| number_of(s.id).map(|n| (n, s)))
        .collect();
    for (&number, section) in &numbered {
        if number > count {
            return Err(FisError::new(
                section.line,
                FisErrorKind::Count,
                format!("{} but {count_key}={count}", section.id),
            ));
        }
    }
    if numbered.len() < count {
        let missing = first_missing(numbered.keys());
        return Err(FisError::new(
            count_line,
            FisErrorKind::Count,
            format!("{count_key}={count} but there is no [{kind}{missing}]"),
        ));
    }
    numbered.values().map(|section| parse_variable(section)).collect()
}

fn parse_rule(text: &str, line: usize, number: usize, inputs: &[Variable], outputs: &[Variable]) -> Result<Rule> {
    let mut cursor = Cursor::new(text, line, format!("rule {number}"))?;
    let read_terms = |cursor: &mut Cursor<'_>| -> Result<Vec<i32>> {
        let mut terms = Vec::new();
        while let Some(Token::Word(_)) = cursor.peek() {
            terms.push(cursor.integer()?);
        }
        Ok(terms)
    };
    let antecedent = read_terms(&mut cursor)?;
    cursor.punct(',')?;
    let consequent = read_terms(&mut cursor)?;
    cursor.punct('(')?;
    let weight = cursor.number()?;
    cursor.punct(')')?;
    cursor.punct(':')?;
    let connection = cursor.integer()?;
    cursor.end()?;

    for (terms, variables, what, count_key) in [
        (&antecedent, inputs, "input", "NumInputs"),
        (&consequent, outputs, "output", "NumOutputs"),
    ] {
        if terms.len() != variables.len() {
            return Err(cursor.error(
                FisErrorKind::Rule,
                format_args!(
                    "has {} {what} terms, expected {} ({count_key}={})",
                    terms.len(),
                    variables.len(),
                    variables.len()
                ),
            ));
        }
        for (index, (&term, variable)) in terms.iter().zip(variables).enumerate() {
            if term.unsigned_abs() as usize > variable.terms.len() {
                return Err(cursor.error(
                    FisErrorKind::Rule,
                    format_args!(
                        "{what} {} ('{}') has no term {term} (NumMFs={})",
                        index + 1,
                        variable.name,
                        variable.terms.len()
                    ),
                ));
            }
        }
    }
    if !(0.0..=1.0).contains(&weight) {
        return Err(cursor.error(FisErrorKind::Rule, format_args!("weight {weight} is outside [0, 1]")));
    }
    let connection = match connection {
        1 => Connection::And,
        2 => Connection::Or,
        other => {
            return Err(cursor.error(
                FisErrorKind::Rule,
                format_args!("connection {other} is neither 1 (AND) nor 2 (OR)"),
            ));
        }
    };
    Ok(Rule {
        antecedent,
        consequent,
        weight,
        connection,
    })
}

/// Reads a `.fis` text (see the module documentation). The result can be evaluated: every
/// rule has one term per variable, each existing, and every range is increasing.
pub fn parse(text: &str) -> Result<Fis> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let (sections, last_line) = split_sections(text)?;
    let Some(system_section) = sections.iter().find(|s| s.id == SectionId::System) else {
        return Err(FisError::new(
            last_line.max(1),
            FisErrorKind::Section,
            "there is no [System] section",
        ));
    };
    let system = parse_system(system_section)?;
    let input_number = |id: SectionId| match id {
        SectionId::Input(n) => Some(n),
        _ => None,
    };
    let output_number = |id: SectionId| match id {
        SectionId::Output(n) => Some(n),
        _ => None,
    };
    let inputs = parse_variables(&sections, input_number, system.num_inputs, "NumInputs", "Input")?;
    let outputs = parse_variables(&sections, output_number, system.num_outputs, "NumOutputs", "Output")?;

    let rule_lines: &[(usize, &str)] = sections
        .iter()
        .find(|s| s.id == SectionId::Rules)
        .map_or(&[], |s| s.body.as_slice());
    let rules = rule_lines
        .iter()
        .enumerate()
        .map(|(index, &(line, text))| parse_rule(text, line, index + 1, &inputs, &outputs))
        .collect::<Result<Vec<Rule>>>()?;
    let (num_rules, num_rules_line) = system.num_rules;
    if rules.len() != num_rules {
        return Err(FisError::new(
            num_rules_line,
            FisErrorKind::Count,
            format!("NumRules={num_rules} but [Rules] holds {} rules", rules.len()),
        ));
    }
    Ok(Fis {
        name: system.name,
        and_method: system.and_method,
        or_method: system.or_method,
        implication: system.implication,
        aggregation: system.aggregation,
        defuzzification: system.defuzzification,
        inputs,
        outputs,
        rules,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fuzzy::Resolution;
    use proptest::prelude::*;

    /// The canonical text of [`tipper`], as [`write`] lays it out.
    const TIPPER: &str = "\
[System]
Name='tipper'
Type='mamdani'
Version=2.0
NumInputs=2
NumOutputs=1
NumRules=3
AndMethod='prod'
OrMethod='probor'
ImpMethod='prod'
AggMethod='sum'
DefuzzMethod='bisector'

[Input1]
Name='service'
Range=[0 10]
NumMFs=3
MF1='poor':'gaussmf',[1.5 0]
MF2='good':'gaussmf',[1.5 5]
MF3='excellent':'gaussmf',[1.5 10]

[Input2]
Name='food'
Range=[0 10]
NumMFs=2
MF1='rancid':'trapmf',[0 0 1 3]
MF2='delicious':'trapmf',[7 9 10 10]

[Output1]
Name='tip'
Range=[0 30]
NumMFs=3
MF1='cheap':'trimf',[0 5 10]
MF2='average':'trimf',[10 15 20]
MF3='generous':'trimf',[20 25 30]

[Rules]
1 1, 1 (1) : 2
2 0, 2 (0.5) : 1
-3 2, 3 (1) : 2
";

    /// The same system written by hand: comments, blank lines, spaces, CRLF, sections out of
    /// order, commas in brackets, no Version.
    const TIPPER_BY_HAND: &str = "% The tipping problem, by hand.\r\n\
\r\n\
[System]   % the system\r\n\
  Name = 'tipper'\r\n\
Type='mamdani'\r\n\
NumInputs = 2\r\n\
NumOutputs=1\r\n\
NumRules=3\r\n\
AndMethod='prod'\r\n\
OrMethod='probor'\r\n\
ImpMethod='prod'\r\n\
AggMethod='sum'\r\n\
DefuzzMethod = 'bisector' % halves the area\r\n\
\r\n\
[Output1]\r\n\
Name='tip'\r\n\
Range=[0, 30]\r\n\
NumMFs=3\r\n\
MF3='generous':'trimf',[20 25 30]\r\n\
MF1 = 'cheap' : 'trimf' , [ 0 5 10 ]\r\n\
MF2='average':'trimf',[10,15,20]\r\n\
\r\n\
[Input2]\r\n\
Name='food'\r\n\
Range=[0 10]\r\n\
NumMFs=2\r\n\
MF1='rancid':'trapmf',[0 0 1 3]\r\n\
% a comment between terms\r\n\
MF2='delicious':'trapmf',[7 9 10 10]\r\n\
\r\n\
[Input1]\r\n\
Name='service'\r\n\
Range=[0.0 1e1]\r\n\
NumMFs=3\r\n\
MF1='poor':'gaussmf',[1.5 0]\r\n\
MF2='good':'gaussmf',[1.5 5]\r\n\
MF3='excellent':'gaussmf',[1.5 10]\r\n\
\r\n\
[Rules]\r\n\
1  1 ,1 (1):2\r\n\
2 0, 2 (0.5) : 1   % weight one half\r\n\
-3 2, 3 (1) : 2\r\n";

    fn term(name: &str, membership: Membership) -> Term {
        Term {
            name: name.into(),
            membership,
        }
    }

    fn gauss(sigma: f64, c: f64) -> Membership {
        Membership::Gaussian { sigma, c }
    }

    fn trap(a: f64, b: f64, c: f64, d: f64) -> Membership {
        Membership::Trapezoid { a, b, c, d }
    }

    fn tri(a: f64, b: f64, c: f64) -> Membership {
        Membership::Triangle { a, b, c }
    }

    fn rule(antecedent: &[i32], consequent: i32, weight: f64, connection: Connection) -> Rule {
        Rule {
            antecedent: antecedent.to_vec(),
            consequent: vec![consequent],
            weight,
            connection,
        }
    }

    /// MATLAB's tipper, with prod/probor/prod/sum/bisector, NOT, a don't care and a weight.
    fn tipper() -> Fis {
        Fis {
            name: "tipper".into(),
            and_method: AndMethod::Prod,
            or_method: OrMethod::ProbOr,
            implication: Implication::Prod,
            aggregation: Aggregation::Sum,
            defuzzification: Defuzzification::Bisector,
            inputs: vec![
                Variable {
                    name: "service".into(),
                    range: [0.0, 10.0],
                    terms: vec![
                        term("poor", gauss(1.5, 0.0)),
                        term("good", gauss(1.5, 5.0)),
                        term("excellent", gauss(1.5, 10.0)),
                    ],
                },
                Variable {
                    name: "food".into(),
                    range: [0.0, 10.0],
                    terms: vec![
                        term("rancid", trap(0.0, 0.0, 1.0, 3.0)),
                        term("delicious", trap(7.0, 9.0, 10.0, 10.0)),
                    ],
                },
            ],
            outputs: vec![Variable {
                name: "tip".into(),
                range: [0.0, 30.0],
                terms: vec![
                    term("cheap", tri(0.0, 5.0, 10.0)),
                    term("average", tri(10.0, 15.0, 20.0)),
                    term("generous", tri(20.0, 25.0, 30.0)),
                ],
            }],
            rules: vec![
                rule(&[1, 1], 1, 1.0, Connection::Or),
                rule(&[2, 0], 2, 0.5, Connection::And),
                rule(&[-3, 2], 3, 1.0, Connection::Or),
            ],
        }
    }

    #[test]
    fn a_hand_written_file_parses_to_the_expected_fields() {
        let fis = parse(TIPPER_BY_HAND).unwrap();
        assert_eq!(fis.name, "tipper");
        assert_eq!(fis.and_method, AndMethod::Prod);
        assert_eq!(fis.or_method, OrMethod::ProbOr);
        assert_eq!(fis.implication, Implication::Prod);
        assert_eq!(fis.aggregation, Aggregation::Sum);
        assert_eq!(fis.defuzzification, Defuzzification::Bisector);
        assert_eq!(fis.inputs.len(), 2);
        assert_eq!(fis.inputs[0].name, "service");
        assert_eq!(fis.inputs[0].range, [0.0, 10.0]);
        assert_eq!(fis.inputs[1].terms[1], term("delicious", trap(7.0, 9.0, 10.0, 10.0)));
        // MF lines out of order are put in order of their numbers.
        let names: Vec<&str> = fis.outputs[0].terms.iter().map(|t| t.name.as_str()).collect();
        assert_eq!(names, ["cheap", "average", "generous"]);
        assert_eq!(fis.rules[0], rule(&[1, 1], 1, 1.0, Connection::Or));
        assert_eq!(fis.rules[1], rule(&[2, 0], 2, 0.5, Connection::And));
        assert_eq!(fis.rules[2], rule(&[-3, 2], 3, 1.0, Connection::Or));
        assert_eq!(fis, tipper());
        assert_eq!(parse(TIPPER).unwrap(), tipper());
    }

    #[test]
    fn round_trip_is_byte_identical() {
        assert_eq!(write(&tipper()), TIPPER);
        assert_eq!(write(&parse(TIPPER).unwrap()), TIPPER);
        // A tolerant file is written in the canonical layout, and that is stable.
        assert_eq!(write(&parse(TIPPER_BY_HAND).unwrap()), TIPPER);
    }

    #[test]
    fn the_built_in_controllers_parse_and_round_trip() {
        for text in [include_str!("../../fis/flc1.fis"), include_str!("../../fis/flc2.fis")] {
            let fis = parse(text).unwrap();
            assert_eq!((fis.inputs.len(), fis.outputs.len()), (3, 1));
            let written = write(&fis);
            assert_eq!(parse(&written).unwrap(), fis);
            assert_eq!(write(&parse(&written).unwrap()), written);
        }
    }

    #[test]
    fn a_parsed_file_evaluates_like_the_system_built_in_code() {
        let parsed = parse(TIPPER_BY_HAND).unwrap();
        let mut built = tipper();
        let mut parsed = parsed;
        for method in DEFUZZIFICATIONS {
            built.defuzzification = method;
            parsed.defuzzification = method;
            for service in [0.0, 1.3, 2.5, 5.0, 7.7, 10.0, 12.0] {
                for food in [-1.0, 0.0, 2.0, 5.0, 8.0, 9.5, 10.0] {
                    let from_file = parsed.evaluate(&[service, food], Resolution::Exact).unwrap();
                    let from_code = built.evaluate(&[service, food], Resolution::Exact).unwrap();
                    assert_eq!(from_file, from_code, "{method:?} at ({service}, {food})");
                    assert!(from_file[0].is_finite());
                }
            }
        }
        // And one by hand: service 0 and food 0 fire only "poor OR rancid" -> cheap, fully
        // (the other rules a little), so the tip is near the middle of "cheap".
        let tip = built.evaluate(&[0.0, 0.0], Resolution::Exact).unwrap()[0];
        assert!((tip - 5.0).abs() < 1.5, "{tip}");
    }

    #[test]
    fn names_with_quotes_and_percent_round_trip() {
        let mut fis = tipper();
        fis.name = "it's 100% 'tipper'".into();
        fis.inputs[0].terms[0].name = String::new();
        fis.outputs[0].name = "a':'b,[c]=%".into();
        let text = write(&fis);
        assert!(text.contains("Name='it''s 100% ''tipper'''\n"));
        assert_eq!(parse(&text).unwrap(), fis);
        assert_eq!(write(&parse(&text).unwrap()), text);
        // A line break cannot be written inside a name: it becomes a space.
        fis.name = "two\nlines".into();
        let text = write(&fis);
        assert_eq!(parse(&text).unwrap().name, "two lines");
        assert_eq!(write(&parse(&text).unwrap()), text);
    }

    #[test]
    fn numbers_read_back_to_the_same_f64() {
        let mut fis = tipper();
        let awkward = [0.1 + 0.2, -1e-300, 123_456_789.123_456_78, 1e300, 5e-324, -0.0];
        for (i, &x) in awkward.iter().enumerate() {
            fis.outputs[0].terms[0].membership = gauss(1.0 + i as f64, x);
            let text = write(&fis);
            assert_eq!(parse(&text).unwrap(), fis, "{x}");
            assert_eq!(write(&parse(&text).unwrap()), text);
        }
        fis.rules[1].weight = 1.0 / 3.0;
        assert_eq!(parse(&write(&fis)).unwrap().rules[1].weight, 1.0 / 3.0);
    }

    #[test]
    fn empty_systems_round_trip() {
        let fis = Fis {
            name: String::new(),
            and_method: AndMethod::Min,
            or_method: OrMethod::Max,
            implication: Implication::Min,
            aggregation: Aggregation::ProbOr,
            defuzzification: Defuzzification::LargestOfMaximum,
            inputs: vec![],
            outputs: vec![Variable {
                name: "y".into(),
                range: [-1.0, 1.0],
                terms: vec![],
            }],
            rules: vec![Rule {
                antecedent: vec![],
                consequent: vec![0],
                weight: 0.0,
                connection: Connection::And,
            }],
        };
        let text = write(&fis);
        assert!(text.ends_with("[Rules]\n, 0 (0) : 1\n"), "{text}");
        assert_eq!(parse(&text).unwrap(), fis);
        assert_eq!(write(&parse(&text).unwrap()), text);
        // No rules: [Rules] may be left out.
        let none = text
            .replace("NumRules=1", "NumRules=0")
            .replace("[Rules]\n, 0 (0) : 1\n", "");
        assert!(parse(&none).unwrap().rules.is_empty());
    }

    /// [`TIPPER`] with line `number` (1-based), which must read `old`, replaced by `new`.
    fn with_line(number: usize, old: &str, new: &str) -> String {
        let mut lines: Vec<&str> = TIPPER.lines().collect();
        assert_eq!(lines[number - 1], old, "line {number} of TIPPER");
        lines[number - 1] = new;
        lines.join("\n") + "\n"
    }

    #[test]
    fn errors_name_the_line() {
        use FisErrorKind as K;
        #[rustfmt::skip]
        let cases: &[(usize, &str, &str, usize, FisErrorKind, &str)] = &[
            // Sections.
            (22, "[Input2]", "[Inptu2]", 22, K::Section, "unknown section [Inptu2]"),
            (22, "[Input2]", "[Input0]", 22, K::Section, "numbered from 1"),
            (29, "[Output1]", "[Input1]", 29, K::Section, "[Input1] appears twice (first on line 14)"),
            (1, "[System]", "Name='x'", 1, K::Syntax, "expected a section header"),
            (37, "[Rules]", "[Rules", 37, K::Syntax, "no ']'"),
            (37, "[Rules]", "[Rules] x", 37, K::Syntax, "after the section header"),
            // Keys.
            (6, "NumOutputs=1", "", 1, K::Key, "[System] has no NumOutputs"),
            (3, "Type='mamdani'", "", 1, K::Key, "[System] has no Type"),
            (25, "NumMFs=2", "", 22, K::Key, "[Input2] has no NumMFs"),
            (30, "Name='tip'", "", 29, K::Key, "[Output1] has no Name"),
            (15, "Name='service'", "Nmae='service'", 15, K::Key, "unknown key 'Nmae' in [Input1]"),
            (4, "Version=2.0", "Name='again'", 4, K::Key, "Name appears twice in [System] (first on line 2)"),
            (19, "MF2='good':'gaussmf',[1.5 5]", "MF1='good':'gaussmf',[1.5 5]", 19, K::Key, "MF1 appears twice"),
            (19, "MF2='good':'gaussmf',[1.5 5]", "MF0='good':'gaussmf',[1.5 5]", 19, K::Key, "numbered from 1"),
            // Syntax of values.
            (30, "Name='tip'", "Name='tip", 30, K::Syntax, "not closed"),
            (30, "Name='tip'", "Name=tip", 30, K::Syntax, "Name: expected the name in single quotes, found 'tip'"),
            (30, "Name='tip'", "Name", 30, K::Syntax, "expected Key=value"),
            (32, "NumMFs=3", "NumMFs=3 4", 32, K::Syntax, "expected the end of the line, found '4'"),
            (33, "MF1='cheap':'trimf',[0 5 10]", "MF1='cheap','trimf',[0 5 10]", 33, K::Syntax, "expected ':'"),
            (33, "MF1='cheap':'trimf',[0 5 10]", "MF1='cheap':'trimf',[0 5 10", 33, K::Syntax, "expected a number or ']'"),
            (38, "1 1, 1 (1) : 2", "1 1 1 (1) : 2", 38, K::Syntax, "rule 1: expected ','"),
            (38, "1 1, 1 (1) : 2", "1 1, 1 (1) 2", 38, K::Syntax, "rule 1: expected ':'"),
            (39, "2 0, 2 (0.5) : 1", "2 0, 2 : 1", 39, K::Syntax, "rule 2: expected '('"),
            // Numbers.
            (16, "Range=[0 10]", "Range=[0 1O]", 16, K::Number, "'1O' is not a number"),
            (5, "NumInputs=2", "NumInputs=two", 5, K::Number, "'two' is not a count"),
            (5, "NumInputs=2", "NumInputs=-2", 5, K::Number, "'-2' is not a count"),
            (5, "NumInputs=2", "NumInputs=2.5", 5, K::Number, "'2.5' is not a count"),
            (38, "1 1, 1 (1) : 2", "1 x, 1 (1) : 2", 38, K::Number, "rule 1: 'x' is not a whole number"),
            (38, "1 1, 1 (1) : 2", "1 1.5, 1 (1) : 2", 38, K::Number, "'1.5' is not a whole number"),
            (38, "1 1, 1 (1) : 2", "1 99999999999, 1 (1) : 2", 38, K::Number, "not a whole number"),
            (4, "Version=2.0", "Version=two", 4, K::Number, "'two' is not a number"),
            // NaN and infinities.
            (33, "MF1='cheap':'trimf',[0 5 10]", "MF1='cheap':'trimf',[0 NaN 10]", 33, K::Number, "'NaN' is not a finite number"),
            (31, "Range=[0 30]", "Range=[0 inf]", 31, K::Number, "'inf' is not a finite number"),
            (31, "Range=[0 30]", "Range=[-infinity 30]", 31, K::Number, "not a finite number"),
            (39, "2 0, 2 (0.5) : 1", "2 0, 2 (1e999) : 1", 39, K::Number, "'1e999' is not a finite number"),
            // Counts.
            (5, "NumInputs=2", "NumInputs=3", 5, K::Count, "NumInputs=3 but there is no [Input3]"),
            (5, "NumInputs=2", "NumInputs=1", 22, K::Count, "[Input2] but NumInputs=1"),
            (6, "NumOutputs=1", "NumOutputs=0", 29, K::Count, "[Output1] but NumOutputs=0"),
            (14, "[Input1]", "[Input3]", 14, K::Count, "[Input3] but NumInputs=2"),
            (22, "[Input2]", "[Input3]", 22, K::Count, "[Input3] but NumInputs=2"),
            (25, "NumMFs=2", "NumMFs=3", 25, K::Count, "NumMFs=3 but [Input2] has no MF3"),
            (25, "NumMFs=2", "NumMFs=1", 27, K::Count, "MF2 in [Input2], which has NumMFs=1"),
            (18, "MF1='poor':'gaussmf',[1.5 0]", "", 17, K::Count, "NumMFs=3 but [Input1] has no MF1"),
            (7, "NumRules=3", "NumRules=4", 7, K::Count, "NumRules=4 but [Rules] holds 3 rules"),
            (7, "NumRules=3", "NumRules=18446744073709551615", 7, K::Count, "holds 3 rules"),
            (7, "NumRules=3", "NumRules=18446744073709551616", 7, K::Number, "not a count"),
            // Methods.
            (3, "Type='mamdani'", "Type='sugeno'", 3, K::Method, "Type is 'sugeno'; only 'mamdani'"),
            (8, "AndMethod='prod'", "AndMethod='max'", 8, K::Method, "AndMethod: unknown method 'max' (known: min, prod)"),
            (9, "OrMethod='probor'", "OrMethod='min'", 9, K::Method, "OrMethod: unknown method 'min' (known: max, probor)"),
            (10, "ImpMethod='prod'", "ImpMethod='sum'", 10, K::Method, "ImpMethod: unknown method 'sum'"),
            (11, "AggMethod='sum'", "AggMethod='min'", 11, K::Method, "AggMethod: unknown method 'min' (known: max, sum, probor)"),
            (12, "DefuzzMethod='bisector'", "DefuzzMethod='wtaver'", 12, K::Method, "(known: centroid, bisector, mom, som, lom)"),
            (12, "DefuzzMethod='bisector'", "DefuzzMethod=centroid", 12, K::Syntax, "in single quotes"),
            // Ranges.
            (16, "Range=[0 10]", "Range=[10 0]", 16, K::Range, "needs low < high"),
            (16, "Range=[0 10]", "Range=[5 5]", 16, K::Range, "needs low < high"),
            (16, "Range=[0 10]", "Range=[0]", 16, K::Range, "two numbers"),
            (16, "Range=[0 10]", "Range=[0 1 2]", 16, K::Range, "two numbers"),
            // Rules.
            (40, "-3 2, 3 (1) : 2", "-3 3, 3 (1) : 2", 40, K::Rule, "rule 3: input 2 ('food') has no term 3 (NumMFs=2)"),
            (40, "-3 2, 3 (1) : 2", "-4 2, 3 (1) : 2", 40, K::Rule, "input 1 ('service') has no term -4"),
            (38, "1 1, 1 (1) : 2", "1 1, 4 (1) : 2", 38, K::Rule, "output 1 ('tip') has no term 4"),
            (39, "2 0, 2 (0.5) : 1", "2, 2 (0.5) : 1", 39, K::Rule, "rule 2: has 1 input terms, expected 2"),
            (39, "2 0, 2 (0.5) : 1", "2 0 1, 2 (0.5) : 1", 39, K::Rule, "has 3 input terms"),
            (39, "2 0, 2 (0.5) : 1", "2 0, 2 1 (0.5) : 1", 39, K::Rule, "has 2 output terms, expected 1"),
            (39, "2 0, 2 (0.5) : 1", "2 0, (0.5) : 1", 39, K::Rule, "has 0 output terms"),
            (39, "2 0, 2 (0.5) : 1", "2 0, 2 (1.5) : 1", 39, K::Rule, "weight 1.5 is outside [0, 1]"),
            (39, "2 0, 2 (0.5) : 1", "2 0, 2 (-0.1) : 1", 39, K::Rule, "weight -0.1 is outside"),
            (39, "2 0, 2 (0.5) : 1", "2 0, 2 (0.5) : 3", 39, K::Rule, "connection 3 is neither 1 (AND) nor 2 (OR)"),
            (39, "2 0, 2 (0.5) : 1", "2 0, 2 (0.5) : 0", 39, K::Rule, "connection 0"),
            (39, "2 0, 2 (0.5) : 1", "2 0, 2 (0.5) : 1.0", 39, K::Number, "'1.0' is not a whole number"),
        ];
        for &(number, old, new, line, kind, message) in cases {
            let text = with_line(number, old, new);
            let error = parse(&text).expect_err(new);
            assert_eq!((error.line, error.kind), (line, kind), "{new:?}: {error}");
            assert!(error.message.contains(message), "{new:?}: {error}");
            assert_eq!(error.to_string(), format!("line {line}: {}", error.message));
        }
    }

    #[test]
    fn membership_errors_carry_the_engines_message() {
        for (new, kind, params) in [
            ("MF2='average':'trimf',[20 15 10]", "trimf", vec![20.0, 15.0, 10.0]),
            ("MF2='average':'trimf',[10 15]", "trimf", vec![10.0, 15.0]),
            ("MF2='average':'zmf',[10 15]", "zmf", vec![10.0, 15.0]),
            ("MF2='average':'gaussmf',[0 15]", "gaussmf", vec![0.0, 15.0]),
            ("MF2='average':'trapmf',[]", "trapmf", vec![]),
        ] {
            let text = with_line(34, "MF2='average':'trimf',[10 15 20]", new);
            let error = parse(&text).unwrap_err();
            let engine = Membership::from_matlab(kind, &params).unwrap_err().to_string();
            assert_eq!((error.line, error.kind), (34, FisErrorKind::Membership), "{error}");
            assert_eq!(error.message, format!("MF2 'average': {engine}"));
        }
    }

    #[test]
    fn missing_system_and_empty_input() {
        let error = parse("").unwrap_err();
        assert_eq!((error.line, error.kind), (1, FisErrorKind::Section));
        assert!(error.message.contains("no [System]"));
        let error = parse("% only a comment\n\n[Rules]\n").unwrap_err();
        assert_eq!((error.line, error.kind), (3, FisErrorKind::Section));
        // A gap in the numbering is named.
        let text = with_line(14, "[Input1]", "[Input3]").replace("NumInputs=2", "NumInputs=3");
        let error = parse(&text).unwrap_err();
        assert_eq!((error.line, error.kind), (5, FisErrorKind::Count), "{error}");
        assert!(
            error.message.contains("NumInputs=3 but there is no [Input1]"),
            "{error}"
        );
        // No [Rules] although NumRules says 3.
        let text = TIPPER.split("\n[Rules]").next().unwrap();
        let error = parse(text).unwrap_err();
        assert_eq!((error.line, error.kind), (7, FisErrorKind::Count), "{error}");
    }

    /// Systems [`write`] can represent: finite numbers, names without control characters, rules that
    /// refer to existing terms.
    fn any_fis() -> impl Strategy<Value = Fis> {
        use proptest::num::f64 as float;
        let number = || float::POSITIVE | float::NEGATIVE | float::NORMAL | float::SUBNORMAL | float::ZERO;
        let name = || "[^\\p{Cc}]{0,8}";
        let membership = (0..5usize, prop::collection::vec(number(), 4)).prop_map(|(kind, mut p)| {
            p.sort_by(f64::total_cmp);
            let nonzero = |x: f64| if x == 0.0 { 1.0 } else { x };
            match kind {
                0 => Membership::Triangle {
                    a: p[0],
                    b: p[1],
                    c: p[2],
                },
                1 => Membership::Trapezoid {
                    a: p[0],
                    b: p[1],
                    c: p[2],
                    d: p[3],
                },
                2 => Membership::Gaussian {
                    sigma: nonzero(p[0]),
                    c: p[1],
                },
                3 => Membership::Bell {
                    a: nonzero(p[0]),
                    b: p[1],
                    c: p[2],
                },
                _ => Membership::Sigmoid { a: p[0], c: p[1] },
            }
        });
        let variable = (
            name(),
            (number(), number()).prop_filter("an increasing range", |(a, b)| a != b),
            prop::collection::vec(
                (name(), membership).prop_map(|(name, membership)| Term { name, membership }),
                0..4,
            ),
        )
            .prop_map(|(name, (a, b), terms)| Variable {
                name,
                range: [a.min(b), a.max(b)],
                terms,
            });
        let variables = || prop::collection::vec(variable.clone(), 0..3);
        let methods = (0..2usize, 0..2usize, 0..2usize, 0..3usize, 0..5usize);
        (
            name(),
            variables(),
            variables(),
            methods,
            prop::collection::vec(any::<(u64, bool, u8)>(), 0..5),
        )
            .prop_map(|(name, inputs, outputs, (and, or, imp, agg, defuzz), rules)| {
                let term_of = |seed: u64, variable: &Variable| {
                    let n = variable.terms.len() as i64;
                    (seed as i64).rem_euclid(2 * n + 1) as i32 - n as i32
                };
                let rules = rules
                    .into_iter()
                    .map(|(seed, or_rule, weight)| Rule {
                        antecedent: inputs
                            .iter()
                            .enumerate()
                            .map(|(i, v)| term_of(seed >> (8 * i), v))
                            .collect(),
                        consequent: outputs
                            .iter()
                            .enumerate()
                            .map(|(i, v)| term_of(seed >> (8 * i + 4), v))
                            .collect(),
                        weight: f64::from(weight) / 255.0,
                        connection: if or_rule { Connection::Or } else { Connection::And },
                    })
                    .collect();
                Fis {
                    name,
                    and_method: AND_METHODS[and].1,
                    or_method: OR_METHODS[or].1,
                    implication: IMPLICATIONS[imp].1,
                    aggregation: AGGREGATIONS[agg].1,
                    defuzzification: DEFUZZIFICATIONS[defuzz],
                    inputs,
                    outputs,
                    rules,
                }
            })
    }

    /// One edit of a text: where (a fraction of its length) and what.
    #[derive(Clone, Debug)]
    enum Edit {
        DeleteChar(f64),
        InsertChar(f64, char),
        ReplaceChar(f64, char),
        DeleteLine(f64),
        DuplicateLine(f64),
        SwapLines(f64, f64),
    }

    fn any_edit() -> impl Strategy<Value = Edit> {
        let at = || 0.0..1.0f64;
        let c = || {
            prop_oneof![
                prop::sample::select(vec![
                    '[', ']', '(', ')', ',', ':', '=', '\'', '%', '-', '.', ' ', '\n', '0', '9', 'e', 'x'
                ]),
                any::<char>(),
            ]
        };
        prop_oneof![
            at().prop_map(Edit::DeleteChar),
            (at(), c()).prop_map(|(at, c)| Edit::InsertChar(at, c)),
            (at(), c()).prop_map(|(at, c)| Edit::ReplaceChar(at, c)),
            at().prop_map(Edit::DeleteLine),
            at().prop_map(Edit::DuplicateLine),
            (at(), at()).prop_map(|(a, b)| Edit::SwapLines(a, b)),
        ]
    }

    fn apply(text: &str, edit: &Edit) -> String {
        let mut chars: Vec<char> = text.chars().collect();
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        let index = |at: f64, len: usize| ((at * len as f64) as usize).min(len.saturating_sub(1));
        match *edit {
            Edit::DeleteChar(at) if !chars.is_empty() => {
                chars.remove(index(at, chars.len()));
            }
            Edit::InsertChar(at, c) => chars.insert(index(at, chars.len() + 1), c),
            Edit::ReplaceChar(at, c) if !chars.is_empty() => {
                let i = index(at, chars.len());
                chars[i] = c;
            }
            Edit::DeleteLine(at) if !lines.is_empty() => {
                lines.remove(index(at, lines.len()));
                return lines.join("\n");
            }
            Edit::DuplicateLine(at) if !lines.is_empty() => {
                let i = index(at, lines.len());
                lines.insert(i, lines[i].clone());
                return lines.join("\n");
            }
            Edit::SwapLines(a, b) if !lines.is_empty() => {
                let (a, b) = (index(a, lines.len()), index(b, lines.len()));
                lines.swap(a, b);
                return lines.join("\n");
            }
            _ => {}
        }
        chars.into_iter().collect()
    }

    /// A parsed system must be usable: evaluating it never panics, and it writes and reads back.
    fn check_usable(fis: &Fis) {
        let middle: Vec<f64> = fis.inputs.iter().map(|v| 0.5 * (v.range[0] + v.range[1])).collect();
        let low: Vec<f64> = fis.inputs.iter().map(|v| v.range[0] - 1.0).collect();
        for inputs in [middle, low] {
            let _ = fis.evaluate(&inputs, Resolution::Exact);
            let _ = fis.evaluate(&inputs, Resolution::Samples(11));
        }
        let text = write(fis);
        assert_eq!(parse(&text).as_ref(), Ok(fis));
        assert_eq!(write(&parse(&text).unwrap()), text);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        #[test]
        fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
            let _ = parse(&String::from_utf8_lossy(&bytes));
        }

        #[test]
        fn random_fis_like_text_never_panics(text in "[\\[\\]A-Za-z0-9=',:() %.\n-]{0,400}") {
            if let Ok(fis) = parse(&text) {
                check_usable(&fis);
            }
        }

        #[test]
        fn mutations_of_a_valid_file_never_panic(edits in prop::collection::vec(any_edit(), 1..4)) {
            let mut text = TIPPER.to_string();
            for edit in &edits {
                text = apply(&text, edit);
            }
            if let Ok(fis) = parse(&text) {
                check_usable(&fis);
            }
        }

        #[test]
        fn any_representable_system_round_trips(fis in any_fis()) {
            let text = write(&fis);
            let parsed = parse(&text).map_err(|e| TestCaseError::fail(format!("{e}\n{text}")))?;
            prop_assert_eq!(&parsed, &fis);
            prop_assert_eq!(write(&parsed), text);
        }
    }
}
