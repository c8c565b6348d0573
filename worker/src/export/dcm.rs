//! ASAM DCM 2.0 (`KONSERVIERUNG_FORMAT 2.0`), the text exchange format of calibration tools:
//! one `KENNFELD <name> <nx> <ny>` block per base map with `LANGNAME`, `EINHEIT_X`,
//! `EINHEIT_Y`, `EINHEIT_W`, the x axis `ST/X`, and per y value an `ST/Y` line followed by
//! that row's values `WERT`; at most six numbers a line; comment lines start with `*`.
//! Numbers are written so that they read back to the same `f64`. [`read`] reads the
//! `KENNFELD` blocks of such a file back (the other block kinds of the format are skipped).

use super::grid::MapGrid;

/// Numbers per `ST/X` / `WERT` line.
const PER_LINE: usize = 6;

/// A DCM name: ASCII letters, digits and `_`, starting with a letter (other characters become
/// `_`; a name not starting with a letter gets `m_` in front).
fn dcm_name(s: &str) -> String {
    let n: String = s
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if n.starts_with(|c: char| c.is_ascii_alphabetic()) {
        n
    } else {
        format!("m_{n}")
    }
}

/// A string for between the double quotes of a DCM text field.
fn dcm_text(s: &str) -> String {
    s.chars()
        .map(|c| if c == '"' || c.is_control() { '\'' } else { c })
        .collect()
}

/// Shortest text that reads back to the same `f64`.
fn number(v: f64) -> String {
    if v == 0.0 || (1e-4..1e15).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

fn numbers(out: &mut String, key: &str, values: &[f64]) {
    for chunk in values.chunks(PER_LINE) {
        out.push_str(&format!("   {key:<6}"));
        for v in chunk {
            out.push_str(&format!(" {}", number(*v)));
        }
        out.push('\n');
    }
}

/// The grid's maps as a DCM 2.0 file; `title` goes into the header comment (one line).
pub fn write(grid: &MapGrid, title: &str) -> String {
    let mut out = String::new();
    out.push_str(&format!("* {}\n", dcm_text(title)));
    out.push_str(
        "* Base maps of the extended quasi-static model (thesis 5.3, 5.7), resampled from the\n\
         * triangulation of the base-map points; outside its hull the value of the nearest hull point.\n",
    );
    out.push_str("KONSERVIERUNG_FORMAT 2.0\n\n");
    let mut used: Vec<String> = Vec::new();
    for m in &grid.maps {
        let base = dcm_name(&m.name);
        let mut name = base.clone();
        let mut k = 2;
        while used.contains(&name) {
            name = format!("{base}_{k}");
            k += 1;
        }
        used.push(name.clone());
        out.push_str(&format!(
            "KENNFELD {name} {} {}\n",
            grid.x.values.len(),
            grid.y.values.len()
        ));
        out.push_str(&format!(
            "   LANGNAME \"base map of {} over {} x {}\"\n",
            dcm_text(&m.column),
            grid.x.name,
            grid.y.name
        ));
        out.push_str(&format!("   EINHEIT_X \"{}\"\n", grid.x.unit));
        out.push_str(&format!("   EINHEIT_Y \"{}\"\n", grid.y.unit));
        out.push_str(&format!("   EINHEIT_W \"{}\"\n", dcm_text(&m.unit)));
        numbers(&mut out, "ST/X", &grid.x.values);
        for (j, row) in m.values.iter().enumerate() {
            out.push_str(&format!("   ST/Y   {}\n", number(grid.y.values[j])));
            numbers(&mut out, "WERT", row);
        }
        out.push_str("END\n\n");
    }
    out
}

/// One `KENNFELD` block read back.
#[derive(Debug, Clone, PartialEq)]
pub struct Kennfeld {
    pub name: String,
    pub langname: Option<String>,
    /// `EINHEIT_X`, `EINHEIT_Y`, `EINHEIT_W`.
    pub units: [Option<String>; 3],
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    /// `values[j][i]` at (x[i], y[j]).
    pub values: Vec<Vec<f64>>,
}

/// A DCM file the reader cannot take: the line (1-based) and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct DcmError {
    pub line: usize,
    pub message: String,
}

fn quoted(rest: &str) -> String {
    rest.trim().trim_matches('"').to_string()
}

/// Reads the `KENNFELD` blocks of a DCM file. Refused: a file without
/// `KONSERVIERUNG_FORMAT`, a block header without name and sizes, a number that does not
/// parse, `WERT` before `ST/Y`, a block without `END`, and sizes that disagree with the values.
pub fn read(text: &str) -> Result<Vec<Kennfeld>, DcmError> {
    let err = |line: usize, message: String| DcmError { line, message };
    let mut maps = Vec::new();
    let mut format = false;
    let mut open: Option<(usize, usize, usize, Kennfeld)> = None;
    let mut last = 0;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        last = line;
        let t = raw.trim();
        if t.is_empty() || t.starts_with(['*', '!', '.']) {
            continue;
        }
        let (key, rest) = t.split_once(char::is_whitespace).unwrap_or((t, ""));
        let parse_numbers = |rest: &str| -> Result<Vec<f64>, DcmError> {
            rest.split_whitespace()
                .map(|w| {
                    w.parse::<f64>()
                        .map_err(|_| err(line, format!("`{w}` is not a number")))
                })
                .collect()
        };
        match (key, open.as_mut()) {
            ("KONSERVIERUNG_FORMAT", None) => format = true,
            ("KENNFELD", None) => {
                let w: Vec<&str> = rest.split_whitespace().collect();
                let size = |k: usize| w.get(k).and_then(|s| s.parse::<usize>().ok());
                let (Some(name), Some(nx), Some(ny)) = (w.first(), size(1), size(2)) else {
                    return Err(err(line, "KENNFELD needs a name and two sizes".into()));
                };
                open = Some((
                    line,
                    nx,
                    ny,
                    Kennfeld {
                        name: name.to_string(),
                        langname: None,
                        units: [None, None, None],
                        x: vec![],
                        y: vec![],
                        values: vec![],
                    },
                ));
            }
            ("END", Some(_)) => {
                let (start, nx, ny, k) = open.take().expect("open");
                if k.x.len() != nx || k.y.len() != ny || k.values.iter().any(|r| r.len() != nx) {
                    return Err(err(
                        start,
                        format!(
                            "KENNFELD {} declares {nx} x {ny} values but holds {} x {}",
                            k.name,
                            k.x.len(),
                            k.y.len()
                        ),
                    ));
                }
                maps.push(k);
            }
            ("LANGNAME", Some((.., k))) => k.langname = Some(quoted(rest)),
            ("EINHEIT_X", Some((.., k))) => k.units[0] = Some(quoted(rest)),
            ("EINHEIT_Y", Some((.., k))) => k.units[1] = Some(quoted(rest)),
            ("EINHEIT_W", Some((.., k))) => k.units[2] = Some(quoted(rest)),
            ("ST/X", Some((.., k))) => k.x.extend(parse_numbers(rest)?),
            ("ST/Y", Some((.., k))) => {
                k.y.extend(parse_numbers(rest)?);
                k.values.push(vec![]);
            }
            ("WERT", Some((.., k))) => match k.values.last_mut() {
                Some(row) => row.extend(parse_numbers(rest)?),
                None => return Err(err(line, "WERT before the first ST/Y".into())),
            },
            // other keywords of the format (FUNKTION, DISPLAYNAME, other block kinds) are skipped
            _ => {}
        }
        if !format && open.is_some() {
            return Err(err(
                line,
                "no KONSERVIERUNG_FORMAT line before the first block".into(),
            ));
        }
    }
    if let Some((start, _, _, k)) = open {
        return Err(err(
            last.max(start),
            format!("KENNFELD {} has no END", k.name),
        ));
    }
    if !format {
        return Err(err(
            last.max(1),
            "no KONSERVIERUNG_FORMAT line: not a DCM file".into(),
        ));
    }
    Ok(maps)
}
