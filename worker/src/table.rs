//! The in-memory form of a dataset: named columns of `f64`, plus an optional text label column.

use std::collections::HashMap;

use serde::{Deserialize, Serialize};

/// Name of the one column that may hold text labels (docs/data-format.md, "Optional in `static`").
pub const POINT_ID: &str = "point_id";

/// A dataset parsed once into columns. Every numeric column has `rows()` values.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    names: Vec<String>,
    /// Position of each name in `names`, so lookups and the duplicate check are O(1)
    /// (a 100k-column upload must not cost a quadratic scan).
    positions: HashMap<String, usize>,
    columns: Vec<Vec<f64>>,
    /// `point_id` labels when the column held text; numeric `point_id`s stay numeric.
    labels: Option<Vec<String>>,
    rows: usize,
}

/// min / max / mean of one numeric column.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ColumnStats {
    pub min: f64,
    pub max: f64,
    pub mean: f64,
}

impl Table {
    /// An empty table with `rows` rows and no columns.
    pub fn with_rows(rows: usize) -> Self {
        Table {
            rows,
            ..Default::default()
        }
    }

    /// Builds a table from named columns. Panics if lengths differ or a name repeats: callers
    /// inside the engine construct tables from known-good data; user data goes through [`crate::csv`].
    pub fn from_columns(columns: Vec<(String, Vec<f64>)>) -> Self {
        let rows = columns.first().map_or(0, |(_, c)| c.len());
        let mut t = Table::with_rows(rows);
        for (name, values) in columns {
            t.push(name, values);
        }
        t
    }

    /// Appends a numeric column. Panics on a length mismatch or a duplicate name.
    pub fn push(&mut self, name: impl Into<String>, values: Vec<f64>) {
        let name = name.into();
        assert_eq!(
            values.len(),
            self.rows,
            "column {name} has the wrong length"
        );
        assert!(self.index(&name).is_none(), "duplicate column {name}");
        self.positions.insert(name.clone(), self.names.len());
        self.names.push(name);
        self.columns.push(values);
    }

    /// Sets text labels for `point_id`. Panics on a length mismatch.
    pub fn set_labels(&mut self, labels: Vec<String>) {
        assert_eq!(labels.len(), self.rows);
        self.labels = Some(labels);
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Names of the numeric columns, in order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// All column names as [`crate::csv::write`] writes them (a text `point_id` first).
    pub fn all_names(&self) -> Vec<String> {
        let mut v = Vec::with_capacity(self.names.len() + 1);
        if self.labels.is_some() {
            v.push(POINT_ID.to_string());
        }
        v.extend(self.names.iter().cloned());
        v
    }

    pub fn labels(&self) -> Option<&[String]> {
        self.labels.as_deref()
    }

    pub fn index(&self, name: &str) -> Option<usize> {
        self.positions.get(name).copied()
    }

    pub fn has(&self, name: &str) -> bool {
        self.index(name).is_some() || (name == POINT_ID && self.labels.is_some())
    }

    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.index(name).map(|i| self.columns[i].as_slice())
    }

    pub fn column_at(&self, i: usize) -> &[f64] {
        &self.columns[i]
    }

    pub fn columns(&self) -> impl Iterator<Item = (&str, &[f64])> {
        self.names
            .iter()
            .map(String::as_str)
            .zip(self.columns.iter().map(Vec::as_slice))
    }

    /// The row's `point_id` as text (label or number), if the table has one.
    pub fn point_id(&self, row: usize) -> Option<String> {
        if let Some(l) = &self.labels {
            return Some(l[row].clone());
        }
        self.column(POINT_ID).map(|c| format!("{}", c[row]))
    }

    /// Keeps only the rows where `keep` is true, in order.
    pub fn filter_rows(&self, keep: &[bool]) -> Table {
        assert_eq!(keep.len(), self.rows);
        let pick = |c: &[f64]| {
            c.iter()
                .zip(keep)
                .filter(|(_, k)| **k)
                .map(|(v, _)| *v)
                .collect()
        };
        let rows = keep.iter().filter(|k| **k).count();
        Table {
            names: self.names.clone(),
            positions: self.positions.clone(),
            columns: self.columns.iter().map(|c| pick(c)).collect(),
            labels: self.labels.as_ref().map(|l| {
                l.iter()
                    .zip(keep)
                    .filter(|(_, k)| **k)
                    .map(|(v, _)| v.clone())
                    .collect()
            }),
            rows,
        }
    }

    /// Per-column statistics; `None` for an empty table.
    pub fn stats(&self) -> Vec<(String, Option<ColumnStats>)> {
        self.columns()
            .map(|(n, c)| (n.to_string(), column_stats(c)))
            .collect()
    }
}

/// min / max / mean of a slice, `None` when it is empty.
pub fn column_stats(c: &[f64]) -> Option<ColumnStats> {
    if c.is_empty() {
        return None;
    }
    let (mut min, mut max, mut sum) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
    for &v in c {
        min = min.min(v);
        max = max.max(v);
        sum += v;
    }
    Some(ColumnStats {
        min,
        max,
        mean: sum / c.len() as f64,
    })
}
