//! Refusals of job specifications and uploads, each naming the offending field path.

use std::fmt;

/// A well-formed request whose content is invalid: which field (a JSON path such as
/// `params.population`) and why. Maps to HTTP 422 / gRPC INVALID_ARGUMENT.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SpecError {
    pub field: String,
    pub message: String,
    /// Set when the problem is a dataset id that does not exist (HTTP 404 naming the id).
    pub unknown_id: Option<String>,
    /// Set when the problem is a column a dataset lacks.
    pub column: Option<String>,
}

impl SpecError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        SpecError { field: field.into(), message: message.into(), unknown_id: None, column: None }
    }

    /// A dataset lacks a column the job needs.
    pub fn missing_column(field: impl Into<String>, dataset: &str, column: &str) -> Self {
        SpecError {
            field: field.into(),
            message: format!("dataset {dataset} has no column `{column}`"),
            unknown_id: None,
            column: Some(column.to_string()),
        }
    }
}

impl fmt::Display for SpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

impl std::error::Error for SpecError {}

/// Shorthand for range checks in `validate` methods.
pub fn check(ok: bool, field: &str, message: impl FnOnce() -> String) -> Result<(), SpecError> {
    if ok { Ok(()) } else { Err(SpecError::new(field, message())) }
}

/// `lo <= v <= hi` for numbers, with a message that states the range.
pub fn in_range<T: PartialOrd + fmt::Display + Copy>(v: T, lo: T, hi: T, field: &str) -> Result<(), SpecError> {
    check(v >= lo && v <= hi, field, || format!("must be between {lo} and {hi}, got {v}"))
}
