//! The measurement-data format (shared/design/data-format.md): parse CSV bytes once into a
//! [`Table`], refusing bad input with the 1-based line and column and the rule broken, and
//! write a table back so that every value round-trips exactly.

use std::fmt;

use crate::meta::DatasetKind;
use crate::table::{POINT_ID, Table};

/// Which rule of data-format.md an upload broke (a stable code for clients).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rule {
    NotUtf8,
    MissingHeader,
    EmptyColumnName,
    DuplicateColumnName,
    UnprintableColumnName,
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

fn err(rule: Rule, line: usize, column: Option<usize>, name: Option<&str>, message: String) -> CsvError {
    CsvError { rule, line, column, column_name: name.map(str::to_string), message }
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
        "u_soi" | "phi_b01" | "phi_b05" | "phi_b10" | "phi_b50" | "phi_b90" | "phi_b95" | "dphi_b10_b50"
        | "dphi_b50_b90" | "dphi_co" | "phi_pmax" | "phi_qmax" => CA,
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

/// The physical range of a known column, as (lowest, highest, description).
fn physical_range(name: &str) -> Option<(f64, f64, &'static str)> {
    Some(match name {
        "m_f" | "m_egr" | "m_ia" | "m_e" | "m_air" | "m_o2" | "m_co2" | "m_bg" | "nox" => {
            (0.0, f64::INFINITY, "a mass must not be negative")
        }
        "p_f" | "p_2" | "p_3" | "p_max" => (0.0, f64::INFINITY, "a pressure must not be negative"),
        "temp_2" | "temp_3" => (0.0, f64::INFINITY, "an absolute temperature must be positive"),
        "n_e" => (0.0, f64::INFINITY, "engine speed must not be negative"),
        "pm" => (0.0, f64::INFINITY, "a filter smoke number must not be negative"),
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
        return (cell[..open].trim(), Some(cell[open + 1..cell.len() - 1].trim()));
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

/// Parses and validates a CSV upload of the given kind.
pub fn parse(bytes: &[u8], kind: DatasetKind) -> Result<Table, CsvError> {
    let text = match std::str::from_utf8(bytes) {
        Ok(t) => t,
        Err(e) => {
            let line = bytes[..e.valid_up_to()].iter().filter(|&&b| b == b'\n').count() + 1;
            return Err(err(Rule::NotUtf8, line, None, None, "the file is not valid UTF-8".into()));
        }
    };
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text.split('\n').map(|l| l.strip_suffix('\r').unwrap_or(l)).enumerate();
    let mut fields = Vec::new();

    // Header.
    let header = match lines.next() {
        Some((_, h)) if !h.trim().is_empty() => h,
        _ => return Err(err(Rule::MissingHeader, 1, None, None, "missing header row".into())),
    };
    if split_record(header, &mut fields).is_none() {
        return Err(err(Rule::MissingHeader, 1, None, None, "unterminated quote in the header".into()));
    }
    let mut names: Vec<String> = Vec::with_capacity(fields.len());
    for (c, cell) in fields.iter().enumerate() {
        let col = Some(c + 1);
        let (name, unit) = split_unit(cell);
        if name.is_empty() {
            return Err(err(Rule::EmptyColumnName, 1, col, None, format!("column {} has an empty name", c + 1)));
        }
        if name.chars().any(|ch| ch.is_control()) {
            return Err(err(Rule::UnprintableColumnName, 1, col, None, "column name has unprintable characters".into()));
        }
        if names.iter().any(|n| n == name) {
            return Err(err(Rule::DuplicateColumnName, 1, col, Some(name), format!("duplicate column name `{name}`")));
        }
        if let (Some(unit), Some(allowed)) = (unit, expected_units(name)) {
            let norm: String = unit.chars().filter(|ch| !ch.is_whitespace()).collect();
            if !allowed.contains(&norm.as_str()) {
                return Err(err(
                    Rule::UnitMismatch,
                    1,
                    col,
                    Some(name),
                    format!("column `{name}` is in [{unit}], the format requires [{}]", allowed[0]),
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
    for req in kind.required_columns() {
        if !names.iter().any(|n| n == req) {
            return Err(err(
                Rule::MissingColumn,
                1,
                None,
                Some(req),
                format!("a {} dataset needs the column `{req}`", kind.as_str()),
            ));
        }
    }

    // Rows.
    let ncol = names.len();
    let label_col = names.iter().position(|n| n == POINT_ID);
    let mut columns: Vec<Vec<f64>> = vec![Vec::new(); ncol];
    let mut label_text: Vec<String> = Vec::new();
    let mut label_numeric = true;
    let mut rows = 0usize;
    let all: Vec<(usize, &str)> = lines.collect();
    let last_data = all.iter().rposition(|(_, l)| !l.trim().is_empty()).map_or(0, |p| p + 1);
    for &(i, line) in &all[..last_data] {
        let lineno = i + 1;
        if split_record(line, &mut fields).is_none() {
            return Err(err(Rule::WrongFieldCount, lineno, None, None, "unterminated quote".into()));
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
            let name = &names[c];
            if Some(c) == label_col {
                let t = cell.trim();
                if t.is_empty() {
                    return Err(err(Rule::EmptyCell, lineno, Some(c + 1), Some(name), "empty point_id".into()));
                }
                match parse_number(t) {
                    Ok(v) => columns[c].push(v),
                    Err(_) => {
                        label_numeric = false;
                        columns[c].push(f64::NAN);
                    }
                }
                label_text.push(t.to_string());
                continue;
            }
            let v = parse_number(cell).map_err(|rule| {
                let what = match rule {
                    Rule::EmptyCell => "empty cell (missing value)".to_string(),
                    Rule::NotFinite => format!("`{}` is not a finite number", cell.trim()),
                    _ => format!("`{}` is not a number", cell.trim()),
                };
                err(rule, lineno, Some(c + 1), Some(name), format!("{what} in column `{name}`"))
            })?;
            if let Some((lo, hi, why)) = physical_range(name) {
                let bad = v < lo || v > hi || (name == "base_map" && v != 0.0 && v != 1.0);
                if bad || (matches!(name.as_str(), "temp_2" | "temp_3") && v <= 0.0) {
                    return Err(err(Rule::OutOfRange, lineno, Some(c + 1), Some(name), format!("{why}: `{name}` = {v}")));
                }
            }
            columns[c].push(v);
        }
        rows += 1;
    }
    if rows == 0 {
        return Err(err(Rule::NoRows, 2, None, None, "the file has a header but no data rows".into()));
    }
    if kind == DatasetKind::Transient {
        let tc = names.iter().position(|n| n == "t").expect("checked above");
        if let Some(k) = columns[tc].windows(2).position(|w| w[1] <= w[0]) {
            // Data line numbers: header is line 1, first row line 2, but blank lines are not
            // allowed in between (they fail the field count), so row k+1 is on line k+3.
            return Err(err(
                Rule::TimeNotIncreasing,
                k + 3,
                Some(tc + 1),
                Some("t"),
                format!("`t` must increase strictly: {} follows {}", columns[tc][k + 1], columns[tc][k]),
            ));
        }
    }

    let mut table = Table::with_rows(rows);
    let mut labels = None;
    for (c, (name, col)) in names.into_iter().zip(columns).enumerate() {
        if Some(c) == label_col && !label_numeric {
            labels = Some(std::mem::take(&mut label_text));
        } else {
            table.push(name, col);
        }
    }
    if let Some(l) = labels {
        table.set_labels(l);
    }
    Ok(table)
}

fn quote(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_string() }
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
    use super::*;

    fn refuse(csv: &str, kind: DatasetKind) -> CsvError {
        parse(csv.as_bytes(), kind).expect_err("should be refused")
    }

    #[test]
    fn parses_a_static_table_with_units_and_labels() {
        let t = parse(b"point_id,n_e[rpm],m_f[kg/s],nox\r\nA1,2000,0.001,1e-5\r\nB2,2250,0.002,2e-5\r\n", DatasetKind::Static)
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
        assert_eq!((e.rule, e.line, e.column), (Rule::DuplicateColumnName, 1, Some(2)));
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
        assert_eq!((e.rule, e.column_name.as_deref()), (Rule::MissingColumn, Some("m_f")));
        let e = refuse("t,n_e,m_f\n0,1,1\n0.01,1,1\n0.01,1,1\n", DatasetKind::Transient);
        assert_eq!((e.rule, e.line, e.column), (Rule::TimeNotIncreasing, 4, Some(1)));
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
    fn write_then_parse_round_trips_bits() {
        let vals = vec![0.1, -0.0, 1e-300, 123456789.123456789, f64::MIN_POSITIVE, -2.5e17, 1.0 / 3.0];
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
}
