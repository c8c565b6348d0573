//! Dataset kinds and engine metadata (docs/data-format.md, "Kinds" and "Engine metadata").

use serde::{Deserialize, Serialize};

use crate::spec::SpecError;

/// What rows of a dataset mean, which decides the required columns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum DatasetKind {
    /// One steady-state measurement point per row.
    Static,
    /// Samples of a time series at a uniform rate.
    Transient,
    /// Any numeric table that is not an engine measurement.
    Table,
    /// Written by the service (correction factors, scaled outputs).
    Derived,
}

impl DatasetKind {
    pub fn as_str(self) -> &'static str {
        match self {
            DatasetKind::Static => "static",
            DatasetKind::Transient => "transient",
            DatasetKind::Table => "table",
            DatasetKind::Derived => "derived",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "static" => DatasetKind::Static,
            "transient" => DatasetKind::Transient,
            "table" => DatasetKind::Table,
            "derived" => DatasetKind::Derived,
            _ => return None,
        })
    }

    /// Columns a dataset of this kind must have (docs/data-format.md, "Kinds").
    pub fn required_columns(self) -> &'static [&'static str] {
        match self {
            DatasetKind::Static => &["n_e", "m_f"],
            DatasetKind::Transient => &["t", "n_e", "m_f"],
            DatasetKind::Table | DatasetKind::Derived => &[],
        }
    }
}

/// Engine constants that travel beside the CSV (docs/data-format.md, "Engine metadata (JSON)").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EngineMeta {
    /// Free text, e.g. "light-duty 3.0 l".
    pub name: String,
    /// Total displaced volume V_d [m^3].
    pub displacement: f64,
    /// Stroke S [m], for the mean piston speed (5.1).
    pub stroke: f64,
    /// Number of cylinders n_cyl [-].
    pub cylinders: u32,
    /// Compression ratio r_c [-].
    pub compression_ratio: f64,
    /// Lower heating value H_l [J/kg].
    #[serde(default = "default_lhv")]
    pub lower_heating_value: f64,
    /// Stoichiometric air/fuel ratio sigma_0 [-].
    #[serde(default = "default_afr")]
    pub stoich_afr: f64,
}

fn default_lhv() -> f64 {
    42.8e6
}
fn default_afr() -> f64 {
    14.5
}

impl EngineMeta {
    /// Range checks; `prefix` is the field path of this object (e.g. `meta`).
    pub fn validate(&self, prefix: &str) -> Result<(), SpecError> {
        let at = |f: &str| format!("{prefix}.{f}");
        let positive = |v: f64, f: &str, hi: f64| {
            if v.is_finite() && v > 0.0 && v <= hi {
                Ok(())
            } else {
                Err(SpecError::new(
                    at(f),
                    format!("must be a positive number no larger than {hi}, got {v}"),
                ))
            }
        };
        if self.name.trim().is_empty() {
            return Err(SpecError::new(at("name"), "must not be empty"));
        }
        positive(self.displacement, "displacement", 1.0)?;
        positive(self.stroke, "stroke", 2.0)?;
        if self.cylinders == 0 || self.cylinders > 32 {
            return Err(SpecError::new(
                at("cylinders"),
                format!("must be 1..=32, got {}", self.cylinders),
            ));
        }
        if !(self.compression_ratio.is_finite()
            && self.compression_ratio > 1.0
            && self.compression_ratio < 40.0)
        {
            return Err(SpecError::new(
                at("compression_ratio"),
                "must be between 1 and 40",
            ));
        }
        positive(self.lower_heating_value, "lower_heating_value", 1e9)?;
        positive(self.stoich_afr, "stoich_afr", 100.0)?;
        Ok(())
    }
}
