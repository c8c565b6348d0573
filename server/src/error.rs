//! The service's errors ([`Error`]): what went wrong in an operation, whichever door asked.
//! Each door maps them once: REST to a status and docs/api.md's error envelope
//! (`http::error::ApiError`), gRPC to a status code (`grpc::status`).

use calib_worker::csv::CsvError;
use calib_worker::spec::SpecError;
use serde_json::{Value, json};

#[derive(Debug)]
pub enum Error {
    /// The request does not parse (REST 400 `malformed`, gRPC INVALID_ARGUMENT).
    Malformed(String),
    /// No resource of this kind with this id (404 `not_found`, NOT_FOUND).
    NotFound { what: &'static str, id: String },
    /// A field of the request is invalid, with its path (422 `invalid_spec`, INVALID_ARGUMENT);
    /// a field naming an unknown id (`unknown_id`) is 404 `not_found`, NOT_FOUND.
    Invalid(SpecError),
    /// Refused CSV data, with line and column (422 `bad_csv`, INVALID_ARGUMENT).
    Csv(CsvError),
    /// The resource's state does not allow it (409 `conflict`, FAILED_PRECONDITION).
    Conflict { message: String, details: Value },
    /// Over a size limit, `details` naming it (413 `too_large`, RESOURCE_EXHAUSTED).
    TooLarge { message: String, details: Value },
    /// The request arrived too slowly (408 `timeout`, DEADLINE_EXCEEDED).
    TimedOut { message: String, details: Value },
    /// A bounded resource is in use; the request may be retried (503 `busy` with
    /// `Retry-After: 1`, UNAVAILABLE).
    Busy { message: String, details: Value },
    /// The disk (or the database) is full; nothing was stored (507 `storage_full`,
    /// RESOURCE_EXHAUSTED).
    StorageFull,
    /// A failure that is not the request's fault, logged where it happened (500 `internal`,
    /// INTERNAL).
    Internal,
}

impl Error {
    pub fn malformed(message: impl Into<String>) -> Self {
        Error::Malformed(message.into())
    }
    pub fn not_found(what: &'static str, id: &str) -> Self {
        Error::NotFound {
            what,
            id: id.to_string(),
        }
    }
    /// A refusal of the request field `field`.
    pub fn invalid(field: &str, message: impl Into<String>) -> Self {
        Error::Invalid(SpecError::new(field, message))
    }
    /// The request field `field` names no `what` with id `id` (404 with the field path).
    pub fn unknown(field: impl Into<String>, what: &str, id: &str) -> Self {
        let mut e = SpecError::new(field, format!("no {what} with id `{id}`"));
        e.unknown_id = Some(id.to_string());
        Error::Invalid(e)
    }
    pub fn conflict(message: impl Into<String>, details: Value) -> Self {
        Error::Conflict {
            message: message.into(),
            details,
        }
    }
    /// `what` exceeds `limit` bytes (`setting` is the flag that sets it).
    pub fn too_large_for(what: &str, limit: usize, setting: &str) -> Self {
        Error::TooLarge {
            message: format!("{what} exceeds the limit of {limit} bytes ({setting})"),
            details: json!({"limit": limit, "setting": setting}),
        }
    }
    /// A dataset upload over `--upload-limit`.
    pub fn too_large(limit: usize) -> Self {
        Self::too_large_for("the upload", limit, "upload_limit")
    }
    pub fn busy(message: impl Into<String>, details: Value) -> Self {
        Error::Busy {
            message: message.into(),
            details,
        }
    }
    /// Logs `e` and answers without its details.
    pub fn internal(e: impl std::fmt::Display) -> Self {
        tracing::error!(error = %e, "internal error");
        Error::Internal
    }
    /// Logs `e`: the disk is full.
    pub fn storage_full(e: impl std::fmt::Display) -> Self {
        tracing::error!(error = %e, "the disk is full");
        Error::StorageFull
    }

    /// The request field the error is about, if any.
    pub fn field(&self) -> Option<&str> {
        match self {
            Error::Invalid(e) => Some(&e.field),
            _ => None,
        }
    }
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Error::Malformed(m) => f.write_str(m),
            Error::NotFound { what, id } => write!(f, "no {what} with id `{id}`"),
            Error::Invalid(e) => write!(f, "{e}"),
            Error::Csv(e) => write!(f, "{e}"),
            Error::Conflict { message, .. }
            | Error::TooLarge { message, .. }
            | Error::TimedOut { message, .. }
            | Error::Busy { message, .. } => f.write_str(message),
            Error::StorageFull => {
                f.write_str("the server's disk is full: nothing was stored; free space and retry")
            }
            Error::Internal => f.write_str("internal error; see the server log"),
        }
    }
}

impl From<SpecError> for Error {
    fn from(e: SpecError) -> Self {
        Error::Invalid(e)
    }
}

impl From<CsvError> for Error {
    fn from(e: CsvError) -> Self {
        Error::Csv(e)
    }
}

/// Whether an error (anywhere in its chain) says the disk or the database is full:
/// `ENOSPC` from a payload file, SQLite's `SQLITE_FULL` (13) or PostgreSQL's SQLSTATE
/// `53100` (disk_full).
pub fn is_storage_full(e: &anyhow::Error) -> bool {
    e.chain().any(|cause| {
        if let Some(io) = cause.downcast_ref::<std::io::Error>() {
            return io.kind() == std::io::ErrorKind::StorageFull;
        }
        if let Some(sqlx::Error::Database(db)) = cause.downcast_ref::<sqlx::Error>() {
            return matches!(db.code().as_deref(), Some("13" | "53100"));
        }
        if let Some(sqlx::Error::Io(io)) = cause.downcast_ref::<sqlx::Error>() {
            return io.kind() == std::io::ErrorKind::StorageFull;
        }
        false
    })
}

/// A store failure: the disk is full, or an internal error.
impl From<anyhow::Error> for Error {
    fn from(e: anyhow::Error) -> Self {
        if is_storage_full(&e) {
            Error::storage_full(format!("{e:#}"))
        } else {
            Error::internal(format!("{e:#}"))
        }
    }
}

#[cfg(test)]
mod tests;
