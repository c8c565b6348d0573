//! The measurement-data format (docs/data-format.md): parse CSV bytes once into a
//! [`Table`], refusing bad input with the 1-based line and column and the rule broken, and
//! write a table back so that every value round-trips exactly.

use std::collections::HashSet;
use std::fmt;

use crate::meta::DatasetKind;
use crate::names;
use crate::table::{POINT_ID, Table};

/// Which rule of docs/data-format.md an upload broke (a stable code for clients).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rule {
    NotUtf8,
    MissingHeader,
    EmptyColumnName,
    DuplicateColumnName,
    UnprintableColumnName,
    ColumnNameTooLong,
    TooManyColumns,
    WrongFieldCount,
    NotANumber,
    NotFinite,
    EmptyCell,
    UnitMismatch,
    MissingColumn,
    TimeNotIncreasing,
    OutOfRange,
    NoRows,
}

impl Rule {
    pub fn code(self) -> &'static str {
        match self {
            Rule::NotUtf8 => "not_utf8",
            Rule::MissingHeader => "missing_header",
            Rule::EmptyColumnName => "empty_column_name",
            Rule::DuplicateColumnName => "duplicate_column_name",
            Rule::UnprintableColumnName => "unprintable_column_name",
            Rule::ColumnNameTooLong => "column_name_too_long",
            Rule::TooManyColumns => "too_many_columns",
            Rule::WrongFieldCount => "wrong_field_count",
            Rule::NotANumber => "not_a_number",
            Rule::NotFinite => "not_finite",
            Rule::EmptyCell => "empty_cell",
            Rule::UnitMismatch => "unit_mismatch",
            Rule::MissingColumn => "missing_column",
            Rule::TimeNotIncreasing => "time_not_increasing",
            Rule::OutOfRange => "out_of_range",
            Rule::NoRows => "no_rows",
        }
    }
}

/// A refused upload: where (1-based line and column; column absent for whole-line or
/// whole-file problems) and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CsvError {
    pub rule: Rule,
    pub line: usize,
    pub column: Option<usize>,
    /// The column's name when known.
    pub column_name: Option<String>,
    pub message: String,
}

impl fmt::Display for CsvError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.column {
            Some(c) => write!(f, "line {}, column {}: {}", self.line, c, self.message),
            None => write!(f, "line {}: {}", self.line, self.message),
        }
    }
}

impl std::error::Error for CsvError {}

fn err(
    rule: Rule,
    line: usize,
    column: Option<usize>,
    name: Option<&str>,
    message: String,
) -> CsvError {
    CsvError {
        rule,
        line,
        column,
        column_name: name.map(str::to_string),
        message,
    }
}

/// The unit a known column must carry when its header names one, and the spellings accepted.
fn expected_units(name: &str) -> Option<&'static [&'static str]> {
    const DIMLESS: &[&str] = &["-", "1", ""];
    const CA: &[&str] = &["degCA", "deg", "°CA", "°", "degCAaTDC"];
    Some(match name {
        "n_e" => &["rpm", "1/min", "min^-1"],
        "m_f" | "m_egr" | "m_ia" | "nox" => &["kg/s"],
        "t_e" => &["Nm", "N*m", "N.m"],
        "t" => &["s"],
        "u_vtg" | "u_egr" | "u_thr" | "lambda" | "lambda_co" | "pm" | "base_map" => DIMLESS,
        "x_air" | "x_o2" | "x_co2" | "x_bg" => DIMLESS,
        "u_soi" | "phi_b01" | "phi_b05" | "phi_b10" | "phi_b50" | "phi_b90" | "phi_b95"
        | "dphi_b10_b50" | "dphi_b50_b90" | "dphi_co" | "phi_pmax" | "phi_qmax" => CA,
        "p_f" | "p_2" | "p_3" | "p_max" => &["Pa"],
        "temp_2" | "temp_3" => &["K"],
        "t_inj" | "tau_id" => &["us", "µs", "μs"],
        "w_tc" => &["rad/s"],
        "m_e" | "m_air" | "m_o2" | "m_co2" | "m_bg" => &["kg"],
        "q_max" => &["J/degCA", "J/deg", "J/°CA"],
        "l_liq" | "l_lo" => &["m"],
        _ => return None,
    })
}

/// The unit of a column the jobs know by meaning, as docs/data-format.md writes it (`-` for a
/// dimensionless one), or `None` for other columns. Derived columns: `c_m` m/s and `p_mf` Pa
/// (5.1, 5.2), a base-map value `u0_<u>` has the unit of `u`, a correction factor `gamma_<u>`
/// (5.6) is dimensionless.
pub fn unit_of(name: &str) -> Option<&'static str> {
    match name {
        "c_m" => Some("m/s"),
        "p_mf" => Some("Pa"),
        _ if name.starts_with("gamma_") => Some("-"),
        _ => match name.strip_prefix("u0_") {
            Some(u) => unit_of(u),
            None => expected_units(name).map(|u| u[0]),
        },
    }
}

/// The physical range of a known column, as (lowest, highest, description).
fn physical_range(name: &str) -> Option<(f64, f64, &'static str)> {
    Some(match name {
        "m_f" | "m_egr" | "m_ia" | "m_e" | "m_air" | "m_o2" | "m_co2" | "m_bg" | "nox" => {
            (0.0, f64::INFINITY, "a mass must not be negative")
        }
        "p_f" | "p_2" | "p_3" | "p_max" => (0.0, f64::INFINITY, "a pressure must not be negative"),
        "temp_2" | "temp_3" => (
            0.0,
            f64::INFINITY,
            "an absolute temperature must be positive",
        ),
        "n_e" => (0.0, f64::INFINITY, "engine speed must not be negative"),
        "pm" => (
            0.0,
            f64::INFINITY,
            "a filter smoke number must not be negative",
        ),
        "x_air" | "x_o2" | "x_co2" | "x_bg" => (0.0, 1.0, "a mass fraction must lie in 0..1"),
        "u_vtg" | "u_egr" | "u_thr" => (0.0, 1.0, "an actuator position must lie in 0..1"),
        "lambda" | "lambda_co" => (0.0, f64::INFINITY, "an air/fuel ratio must not be negative"),
        "base_map" => (0.0, 1.0, "base_map must be 0 or 1"),
        _ => return None,
    })
}

/// Splits one CSV record, honouring RFC 4180 double quotes. `None` on an unterminated quote.
fn split_record(line: &str, out: &mut Vec<String>) -> Option<()> {
    out.clear();
    if !line.contains('"') {
        out.extend(line.split(',').map(str::to_string));
        return Some(());
    }
    let mut field = String::new();
    let mut chars = line.chars().peekable();
    let mut quoted = false;
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                field.push('"');
                chars.next();
            }
            (true, '"') => quoted = false,
            (false, '"') if field.is_empty() => quoted = true,
            (false, ',') => out.push(std::mem::take(&mut field)),
            _ => field.push(c),
        }
    }
    if quoted {
        return None;
    }
    out.push(field);
    Some(())
}

/// A header cell split into the column name and an optional unit in brackets: `p_2[Pa]`.
fn split_unit(cell: &str) -> (&str, Option<&str>) {
    let cell = cell.trim();
    if let (Some(open), true) = (cell.find('['), cell.ends_with(']')) {
        return (
            cell[..open].trim(),
            Some(cell[open + 1..cell.len() - 1].trim()),
        );
    }
    (cell, None)
}

fn parse_number(cell: &str) -> Result<f64, Rule> {
    let s = cell.trim();
    if s.is_empty() {
        return Err(Rule::EmptyCell);
    }
    // Rust's parser takes "inf", "NaN" and friends; the format refuses them explicitly.
    let lower = s.trim_start_matches(['+', '-']).to_ascii_lowercase();
    if lower.starts_with("inf") || lower == "nan" {
        return Err(Rule::NotFinite);
    }
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(Rule::NotFinite),
        Err(_) => Err(Rule::NotANumber),
    }
}

/// Limits an upload is checked against; the server makes them configurable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Most columns a header may have.
    pub max_columns: usize,
    /// Longest column name, in characters.
    pub max_name_chars: usize,
}

/// A generous default for the number of columns (a thesis static set has about 45).
pub const DEFAULT_MAX_COLUMNS: usize = 10_000;

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_columns: DEFAULT_MAX_COLUMNS,
            max_name_chars: names::DEFAULT_MAX_NAME_CHARS,
        }
    }
}

/// Parses and validates a CSV upload of the given kind with the default [`Limits`].
pub fn parse(bytes: &[u8], kind: DatasetKind) -> Result<Table, CsvError> {
    let mut p = Parser::new(kind, Limits::default());
    p.feed(bytes)?;
    p.finish()
}

/// Values are kept row by row in blocks of this many, so building the table never holds a
/// doubled `Vec` (at most one block is slack) and each block is freed once distributed.
const BLOCK_VALUES: usize = 1 << 17;

/// The header, once read.
struct Header {
    names: Vec<String>,
    label_col: Option<usize>,
    time_col: Option<usize>,
}

/// An incremental parser: bytes go in as they arrive ([`Parser::feed`]), complete lines are
/// parsed at once, and only the values (never the text) are kept. Every line costs time
/// linear in its length, a header of 100k columns included.
pub struct Parser {
    kind: DatasetKind,
    limits: Limits,
    /// The bytes of the line that has not ended yet.
    pending: Vec<u8>,
    /// Lines completed so far (the next one is `lines + 1`).
    lines: usize,
    header: Option<Header>,
    /// The first of the whitespace-only lines seen since the last row: trailing blank lines
    /// are allowed, blank lines between rows are not (they are parsed, and refused, when a
    /// row follows).
    held_blank: Option<(usize, String)>,
    fields: Vec<String>,
    rows: Rows,
}

/// The values of the rows parsed so far.
#[derive(Default)]
struct Rows {
    blocks: Vec<Vec<f64>>,
    label_text: Vec<String>,
    labels_are_text: bool,
    count: usize,
    last_time: Option<f64>,
}

impl Parser {
    pub fn new(kind: DatasetKind, limits: Limits) -> Parser {
        Parser {
            kind,
            limits,
            pending: Vec::new(),
            lines: 0,
            header: None,
            held_blank: None,
            fields: Vec::new(),
            rows: Rows::default(),
        }
    }

    /// Parses every line that `chunk` completes; the rest waits for the next chunk.
    pub fn feed(&mut self, mut chunk: &[u8]) -> Result<(), CsvError> {
        while let Some(nl) = chunk.iter().position(|&b| b == b'\n') {
            let (line, rest) = (&chunk[..nl], &chunk[nl + 1..]);
            chunk = rest;
            if self.pending.is_empty() {
                self.line(line)?;
            } else {
                let mut whole = std::mem::take(&mut self.pending);
                whole.extend_from_slice(line);
                self.line(&whole)?;
            }
        }
        self.pending.extend_from_slice(chunk);
        Ok(())
    }

    /// Parses the last line (when the file does not end with a newline) and builds the table.
    pub fn finish(mut self) -> Result<Table, CsvError> {
        if !self.pending.is_empty() || self.lines == 0 {
            let last = std::mem::take(&mut self.pending);
            self.line(&last)?;
        }
        let Some(header) = self.header.take() else {
            return Err(err(
                Rule::MissingHeader,
                1,
                None,
                None,
                "missing header row".into(),
            ));
        };
        if self.rows.count == 0 {
            return Err(err(
                Rule::NoRows,
                2,
                None,
                None,
                "the file has a header but no data rows".into(),
            ));
        }
        Ok(self.rows.into_table(header))
    }

    fn line(&mut self, raw: &[u8]) -> Result<(), CsvError> {
        self.lines += 1;
        let lineno = self.lines;
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        let text = std::str::from_utf8(raw).map_err(|_| {
            err(
                Rule::NotUtf8,
                lineno,
                None,
                None,
                "the file is not valid UTF-8".into(),
            )
        })?;
        if self.header.is_none() {
            let text = text.strip_prefix('\u{feff}').unwrap_or(text);
            let header = self.header_line(text)?;
            self.header = Some(header);
            return Ok(());
        }
        if text.trim().is_empty() {
            if self.held_blank.is_none() {
                self.held_blank = Some((lineno, text.to_string()));
            }
            return Ok(());
        }
        if let Some((n, blank)) = self.held_blank.take() {
            self.row(n, &blank)?;
        }
        self.row(lineno, text)
    }

    fn header_line(&mut self, line: &str) -> Result<Header, CsvError> {
        if line.trim().is_empty() {
            return Err(err(
                Rule::MissingHeader,
                1,
                None,
                None,
                "missing header row".into(),
            ));
        }
        let mut fields = Vec::new();
        if split_record(line, &mut fields).is_none() {
            return Err(err(
                Rule::MissingHeader,
                1,
                None,
                None,
                "unterminated quote in the header".into(),
            ));
        }
        if fields.len() > self.limits.max_columns {
            return Err(err(
                Rule::TooManyColumns,
                1,
                Some(self.limits.max_columns + 1),
                None,
                format!(
                    "the header has {} columns, more than the limit of {} (max_columns)",
                    fields.len(),
                    self.limits.max_columns
                ),
            ));
        }
        let mut names: Vec<String> = Vec::with_capacity(fields.len());
        let mut seen: HashSet<&str> = HashSet::with_capacity(fields.len());
        for (c, cell) in fields.iter().enumerate() {
            let col = Some(c + 1);
            let (name, unit) = split_unit(cell);
            match names::check(name, self.limits.max_name_chars) {
                Ok(()) => {}
                Err(names::NameProblem::Empty) => {
                    return Err(err(
                        Rule::EmptyColumnName,
                        1,
                        col,
                        None,
                        format!("column {} has an empty name", c + 1),
                    ));
                }
                Err(p @ names::NameProblem::TooLong { .. }) => {
                    return Err(err(
                        Rule::ColumnNameTooLong,
                        1,
                        col,
                        None,
                        format!(
                            "column {} `{}`: {p} (max_name_length)",
                            c + 1,
                            names::excerpt(name)
                        ),
                    ));
                }
                Err(p @ names::NameProblem::Unprintable { .. }) => {
                    return Err(err(
                        Rule::UnprintableColumnName,
                        1,
                        col,
                        None,
                        format!("column name `{}`: {p}", names::excerpt(name)),
                    ));
                }
            }
            if !seen.insert(name) {
                return Err(err(
                    Rule::DuplicateColumnName,
                    1,
                    col,
                    Some(name),
                    format!("duplicate column name `{name}`"),
                ));
            }
            if let (Some(unit), Some(allowed)) = (unit, expected_units(name)) {
                let norm: String = unit.chars().filter(|ch| !ch.is_whitespace()).collect();
                if !allowed.contains(&norm.as_str()) {
                    return Err(err(
                        Rule::UnitMismatch,
                        1,
                        col,
                        Some(name),
                        format!(
                            "column `{name}` is in [{}], the format requires [{}]",
                            names::excerpt(unit),
                            allowed[0]
                        ),
                    ));
                }
            }
            names.push(name.to_string());
        }
        if names.iter().all(|n| parse_number(n).is_ok()) {
            return Err(err(
                Rule::MissingHeader,
                1,
                None,
                None,
                "missing header row: the first row holds numbers, not column names".into(),
            ));
        }
        for req in self.kind.required_columns() {
            if !seen.contains(req) {
                return Err(err(
                    Rule::MissingColumn,
                    1,
                    None,
                    Some(req),
                    format!("a {} dataset needs the column `{req}`", self.kind.as_str()),
                ));
            }
        }
        let label_col = names.iter().position(|n| n == POINT_ID);
        let time_col = (self.kind == DatasetKind::Transient)
            .then(|| names.iter().position(|n| n == "t"))
            .flatten();
        Ok(Header {
            names,
            label_col,
            time_col,
        })
    }

    fn row(&mut self, lineno: usize, line: &str) -> Result<(), CsvError> {
        let header = self.header.as_ref().expect("rows follow the header");
        self.rows.parse(header, lineno, line, &mut self.fields)
    }
}

impl Rows {
    fn push_value(&mut self, v: f64) {
        match self.blocks.last_mut() {
            Some(b) if b.len() < BLOCK_VALUES => b.push(v),
            _ => {
                let mut b = Vec::with_capacity(BLOCK_VALUES);
                b.push(v);
                self.blocks.push(b);
            }
        }
    }

    fn parse(
        &mut self,
        header: &Header,
        lineno: usize,
        line: &str,
        fields: &mut Vec<String>,
    ) -> Result<(), CsvError> {
        let ncol = header.names.len();
        if split_record(line, fields).is_none() {
            return Err(err(
                Rule::WrongFieldCount,
                lineno,
                None,
                None,
                "unterminated quote".into(),
            ));
        }
        if fields.len() != ncol {
            return Err(err(
                Rule::WrongFieldCount,
                lineno,
                Some(fields.len().min(ncol) + 1),
                None,
                format!("expected {ncol} fields, found {}", fields.len()),
            ));
        }
        for (c, cell) in fields.iter().enumerate() {
            let name = &header.names[c];
            if Some(c) == header.label_col {
                let t = cell.trim();
                if t.is_empty() {
                    return Err(err(
                        Rule::EmptyCell,
                        lineno,
                        Some(c + 1),
                        Some(name),
                        "empty point_id".into(),
                    ));
                }
                match parse_number(t) {
                    Ok(v) => self.push_value(v),
                    Err(_) => {
                        self.labels_are_text = true;
                        self.push_value(f64::NAN);
                    }
                }
                self.label_text.push(t.to_string());
                continue;
            }
            let v = parse_number(cell).map_err(|rule| {
                let what = match rule {
                    Rule::EmptyCell => "empty cell (missing value)".to_string(),
                    Rule::NotFinite => {
                        format!("`{}` is not a finite number", names::excerpt(cell.trim()))
                    }
                    _ => format!("`{}` is not a number", names::excerpt(cell.trim())),
                };
                err(
                    rule,
                    lineno,
                    Some(c + 1),
                    Some(name),
                    format!("{what} in column `{name}`"),
                )
            })?;
            if let Some((lo, hi, why)) = physical_range(name) {
                let bad = v < lo || v > hi || (name == "base_map" && v != 0.0 && v != 1.0);
                if bad || (matches!(name.as_str(), "temp_2" | "temp_3") && v <= 0.0) {
                    return Err(err(
                        Rule::OutOfRange,
                        lineno,
                        Some(c + 1),
                        Some(name),
                        format!("{why}: `{name}` = {v}"),
                    ));
                }
            }
            if Some(c) == header.time_col {
                if let Some(prev) = self.last_time.filter(|&prev| v <= prev) {
                    return Err(err(
                        Rule::TimeNotIncreasing,
                        lineno,
                        Some(c + 1),
                        Some("t"),
                        format!("`t` must increase strictly: {v} follows {prev}"),
                    ));
                }
                self.last_time = Some(v);
            }
            self.push_value(v);
        }
        self.count += 1;
        Ok(())
    }

    /// Distributes the row-major blocks into exact-size columns, freeing each block after.
    fn into_table(self, header: Header) -> Table {
        let ncol = header.names.len();
        let mut columns: Vec<Vec<f64>> =
            (0..ncol).map(|_| Vec::with_capacity(self.count)).collect();
        let mut c = 0;
        for block in self.blocks {
            for v in block {
                columns[c].push(v);
                c += 1;
                if c == ncol {
                    c = 0;
                }
            }
        }
        let mut table = Table::with_rows(self.count);
        let mut label_text = Some(self.label_text);
        let mut labels = None;
        for (c, (name, col)) in header.names.into_iter().zip(columns).enumerate() {
            if Some(c) == header.label_col && self.labels_are_text {
                labels = label_text.take();
            } else {
                table.push(name, col);
            }
        }
        if let Some(l) = labels {
            table.set_labels(l);
        }
        table
    }
}

fn quote(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Writes a table as CSV. Rust's `Display` for `f64` prints the shortest string that parses
/// back to the same bits, so [`parse`] of the output returns the same values.
pub fn write(table: &Table) -> Vec<u8> {
    use std::fmt::Write as _;
    let mut out = String::with_capacity(table.rows() * (table.names().len() + 1) * 12 + 64);
    let labels = table.labels();
    let mut header: Vec<String> = Vec::new();
    if labels.is_some() {
        header.push(POINT_ID.to_string());
    }
    header.extend(table.names().iter().map(|n| quote(n)));
    out.push_str(&header.join(","));
    out.push('\n');
    let cols: Vec<&[f64]> = table.columns().map(|(_, c)| c).collect();
    for r in 0..table.rows() {
        let mut first = true;
        if let Some(l) = labels {
            out.push_str(&quote(&l[r]));
            first = false;
        }
        for c in &cols {
            if !first {
                out.push(',');
            }
            first = false;
            let _ = write!(out, "{}", c[r]);
        }
        out.push('\n');
    }
    out.into_bytes()
}

#[cfg(test)]
mod tests {
    #[test]
    fn units_of_known_derived_and_unknown_columns() {
        use super::unit_of;
        assert_eq!(unit_of("n_e"), Some("rpm"));
        assert_eq!(unit_of("m_f"), Some("kg/s"));
        assert_eq!(unit_of("u_egr"), Some("-"));
        assert_eq!(unit_of("u_soi"), Some("degCA"));
        assert_eq!(unit_of("c_m"), Some("m/s"));
        assert_eq!(unit_of("u0_p_2"), Some("Pa"));
        assert_eq!(unit_of("gamma_nox"), Some("-"));
        assert_eq!(unit_of("u0_mystery"), None);
        assert_eq!(unit_of("NOX"), None);
    }

    use super::*;

    fn refuse(csv: &str, kind: DatasetKind) -> CsvError {
        parse(csv.as_bytes(), kind).expect_err("should be refused")
    }

    #[test]
    fn parses_a_static_table_with_units_and_labels() {
        let t = parse(
            b"point_id,n_e[rpm],m_f[kg/s],nox\r\nA1,2000,0.001,1e-5\r\nB2,2250,0.002,2e-5\r\n",
            DatasetKind::Static,
        )
        .unwrap();
        assert_eq!(t.rows(), 2);
        assert_eq!(t.names(), ["n_e", "m_f", "nox"]);
        assert_eq!(t.labels().unwrap(), ["A1", "B2"]);
        assert_eq!(t.column("m_f").unwrap(), [0.001, 0.002]);
    }

    #[test]
    fn each_rule_names_line_and_column() {
        let k = DatasetKind::Table;
        let e = refuse("a,b\n1,2\n3,x\n", k);
        assert_eq!((e.rule, e.line, e.column), (Rule::NotANumber, 3, Some(2)));
        let e = refuse("a,b\n1,2\n3\n", k);
        assert_eq!((e.rule, e.line), (Rule::WrongFieldCount, 3));
        let e = refuse("a,a\n1,2\n", k);
        assert_eq!(
            (e.rule, e.line, e.column),
            (Rule::DuplicateColumnName, 1, Some(2))
        );
        let e = refuse("a,,c\n1,2,3\n", k);
        assert_eq!((e.rule, e.column), (Rule::EmptyColumnName, Some(2)));
        let e = refuse("a,b\n1,NaN\n", k);
        assert_eq!((e.rule, e.line, e.column), (Rule::NotFinite, 2, Some(2)));
        let e = refuse("a,b\n1,inf\n", k);
        assert_eq!(e.rule, Rule::NotFinite);
        let e = refuse("a,b\n1,\n", k);
        assert_eq!((e.rule, e.column), (Rule::EmptyCell, Some(2)));
        let e = refuse("", k);
        assert_eq!(e.rule, Rule::MissingHeader);
        let e = refuse("1.5,2\n3,4\n", k);
        assert_eq!(e.rule, Rule::MissingHeader);
        let e = refuse("a,b\n", k);
        assert_eq!(e.rule, Rule::NoRows);
        let e = refuse("n_e,m_f[g/s]\n1,2\n", DatasetKind::Static);
        assert_eq!((e.rule, e.line, e.column), (Rule::UnitMismatch, 1, Some(2)));
        let e = refuse("n_e,nox\n1,2\n", DatasetKind::Static);
        assert_eq!(
            (e.rule, e.column_name.as_deref()),
            (Rule::MissingColumn, Some("m_f"))
        );
        let e = refuse(
            "t,n_e,m_f\n0,1,1\n0.01,1,1\n0.01,1,1\n",
            DatasetKind::Transient,
        );
        assert_eq!(
            (e.rule, e.line, e.column),
            (Rule::TimeNotIncreasing, 4, Some(1))
        );
        let e = refuse("n_e,m_f,p_2\n1000,0.001,-5\n", DatasetKind::Static);
        assert_eq!((e.rule, e.line, e.column), (Rule::OutOfRange, 2, Some(3)));
        let e = refuse("x_o2\n1.2\n", k);
        assert_eq!(e.rule, Rule::OutOfRange);
        let e = refuse("a\n\u{7f}\n", k);
        assert_eq!(e.rule, Rule::NotANumber);
        let e = parse(&[b'a', b'\n', 0xff, b'\n'], k).unwrap_err();
        assert_eq!((e.rule, e.line), (Rule::NotUtf8, 2));
    }

    #[test]
    #[allow(clippy::excessive_precision)]
    fn write_then_parse_round_trips_bits() {
        let vals = vec![
            0.1,
            -0.0,
            1e-300,
            123_456_789.123_456_79,
            f64::MIN_POSITIVE,
            -2.5e17,
            1.0 / 3.0,
        ];
        let mut t = Table::with_rows(vals.len());
        t.push("a", vals.clone());
        t.push("b,c", vals.iter().map(|v| v * 7.0).collect());
        t.set_labels((0..vals.len()).map(|i| format!("p \"{i}\", x")).collect());
        let back = parse(&write(&t), DatasetKind::Table).unwrap();
        assert_eq!(back.labels(), t.labels());
        for (a, b) in t.columns().zip(back.columns()) {
            assert_eq!(a.0, b.0);
            assert!(a.1.iter().zip(b.1).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
    }
    #[test]
    fn chunked_feeding_parses_like_one_slice() {
        let csv =
            "\u{feff}point_id,n_e[rpm],m_f,nox\r\nA1,2000,0.001,1e-5\r\nB2,2250,0.002,2e-5\n\n\n";
        let whole = parse(csv.as_bytes(), DatasetKind::Static).unwrap();
        for size in 1..9 {
            let mut p = Parser::new(DatasetKind::Static, Limits::default());
            for chunk in csv.as_bytes().chunks(size) {
                p.feed(chunk).unwrap();
            }
            assert_eq!(p.finish().unwrap(), whole, "chunks of {size}");
        }
        // A blank line between rows is refused when the next row arrives, on its own line.
        let e = refuse("a,b\n1,2\n\n3,4\n", DatasetKind::Table);
        assert_eq!((e.rule, e.line), (Rule::WrongFieldCount, 3));
    }

    #[test]
    fn wide_headers_are_linear_and_capped() {
        let header: Vec<String> = (0..100_000).map(|i| format!("c{i}")).collect();
        let row = vec!["1"; header.len()].join(",");
        let csv = format!("{}\n{row}\n", header.join(","));
        let limits = Limits {
            max_columns: 100_000,
            ..Limits::default()
        };
        let t0 = std::time::Instant::now();
        let mut p = Parser::new(DatasetKind::Table, limits);
        p.feed(csv.as_bytes()).unwrap();
        let t = p.finish().unwrap();
        assert_eq!((t.names().len(), t.rows()), (100_000, 1));
        assert!(t0.elapsed().as_secs_f64() < 5.0, "{:?}", t0.elapsed());
        let e = refuse(&csv, DatasetKind::Table);
        assert_eq!((e.rule, e.line), (Rule::TooManyColumns, 1));
        assert!(e.message.contains("10000"), "{}", e.message);
    }

    #[test]
    fn messages_quote_a_bounded_prefix_and_names_are_printable() {
        let big = "9".repeat(1 << 20) + "x";
        let e = refuse(&format!("a,b\n1,{big}\n"), DatasetKind::Table);
        assert_eq!(e.rule, Rule::NotANumber);
        assert!(e.message.len() < 200, "{}", e.message.len());
        for bad in ["a\u{202e}b", "\u{200b}x", "x\u{2028}y"] {
            let e = refuse(&format!("{bad},c\n1,2\n"), DatasetKind::Table);
            assert_eq!(e.rule, Rule::UnprintableColumnName, "{bad:?}");
        }
        let long = "n".repeat(300);
        let e = refuse(&format!("{long},c\n1,2\n"), DatasetKind::Table);
        assert_eq!((e.rule, e.column), (Rule::ColumnNameTooLong, Some(1)));
        assert!(e.message.len() < 200, "{}", e.message);
    }
}
