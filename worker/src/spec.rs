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

/// The most characters a refusal's field path or message carries: a refusal quotes at most a
/// bounded prefix of what it refuses (a 100 kB string where a number belongs gives a short
/// answer, not the string back).
pub const MAX_REFUSAL_CHARS: usize = 300;

/// `s` cut to [`MAX_REFUSAL_CHARS`] characters, marked with `…` where it was cut.
fn bounded(s: String) -> String {
    match s.char_indices().nth(MAX_REFUSAL_CHARS) {
        Some((at, _)) => format!("{}…", &s[..at]),
        None => s,
    }
}

impl SpecError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        SpecError {
            field: bounded(field.into()),
            message: bounded(message.into()),
            unknown_id: None,
            column: None,
        }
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
    if ok {
        Ok(())
    } else {
        Err(SpecError::new(field, message()))
    }
}

/// `lo <= v <= hi` for numbers, with a message that states the range.
pub fn in_range<T: PartialOrd + fmt::Display + Copy>(
    v: T,
    lo: T,
    hi: T,
    field: &str,
) -> Result<(), SpecError> {
    check(v >= lo && v <= hi, field, || {
        format!("must be between {lo} and {hi}, got {v}")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refusals_are_bounded() {
        let e = SpecError::new(
            "params.grid",
            format!("invalid type: string \"{}\"", "ü".repeat(100_000)),
        );
        assert_eq!(e.message.chars().count(), MAX_REFUSAL_CHARS + 1);
        assert!(e.message.ends_with('…'));
        let short = SpecError::new("params.grid", "must be positive");
        assert_eq!(short.message, "must be positive");
    }
}
