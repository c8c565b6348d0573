//! The two mappings of the service's errors: to REST's status, code and details, and to gRPC's
//! code and message (docs/api.md, "Errors").

use axum::http::StatusCode;
use serde_json::json;
use tonic::Code;

use super::*;
use crate::http::error::ApiError;

fn both(e: impl Fn() -> Error) -> (ApiError, tonic::Status) {
    (ApiError::from(e()), crate::grpc::status(e()))
}

#[test]
fn each_error_has_one_status_code_and_message_per_door() {
    type Case = (
        fn() -> Error,
        StatusCode,
        &'static str,
        serde_json::Value,
        Code,
    );
    let cases: [Case; 8] = [
        (
            || Error::malformed("not JSON"),
            StatusCode::BAD_REQUEST,
            "malformed",
            json!({}),
            Code::InvalidArgument,
        ),
        (
            || Error::not_found("model", "mdl_x"),
            StatusCode::NOT_FOUND,
            "not_found",
            json!({"id": "mdl_x"}),
            Code::NotFound,
        ),
        (
            || Error::conflict("job j already ended", json!({"state": "succeeded"})),
            StatusCode::CONFLICT,
            "conflict",
            json!({"state": "succeeded"}),
            Code::FailedPrecondition,
        ),
        (
            || Error::too_large(10),
            StatusCode::PAYLOAD_TOO_LARGE,
            "too_large",
            json!({"limit": 10, "setting": "upload_limit"}),
            Code::ResourceExhausted,
        ),
        (
            || Error::TimedOut {
                message: "slow".into(),
                details: json!({"limit": "body_timeout"}),
            },
            StatusCode::REQUEST_TIMEOUT,
            "timeout",
            json!({"limit": "body_timeout"}),
            Code::DeadlineExceeded,
        ),
        (
            || Error::busy("busy", json!({"limit": "max_parallel_uploads"})),
            StatusCode::SERVICE_UNAVAILABLE,
            "busy",
            json!({"limit": "max_parallel_uploads"}),
            Code::Unavailable,
        ),
        (
            || Error::StorageFull,
            StatusCode::INSUFFICIENT_STORAGE,
            "storage_full",
            json!({}),
            Code::ResourceExhausted,
        ),
        (
            || Error::Internal,
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            json!({}),
            Code::Internal,
        ),
    ];
    for (e, status, code, details, grpc) in cases {
        let message = e().to_string();
        let (a, g) = both(e);
        assert_eq!(
            (a.status, a.code, &a.details, a.message.as_str()),
            (status, code, &details, message.as_str())
        );
        assert_eq!(
            a.retry_after,
            (status == StatusCode::SERVICE_UNAVAILABLE).then_some(1)
        );
        assert_eq!((g.code(), g.message()), (grpc, message.as_str()));
    }
}

#[test]
fn a_field_refusal_names_its_path_in_both_doors_and_an_unknown_id_is_not_found() {
    let (a, g) = both(|| Error::invalid("params.population", "must be at least 4"));
    assert_eq!(
        (a.status, a.code, a.details),
        (
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_spec",
            json!({"field": "params.population"})
        )
    );
    assert_eq!(a.message, "params.population: must be at least 4");
    assert_eq!(g.code(), Code::InvalidArgument);
    assert_eq!(
        g.message(),
        "params.population: must be at least 4 [field params.population]"
    );

    let (a, g) = both(|| Error::unknown("datasets[0]", "dataset", "ds_x"));
    assert_eq!(
        (a.status, a.code, a.details),
        (
            StatusCode::NOT_FOUND,
            "not_found",
            json!({"field": "datasets[0]", "id": "ds_x"})
        )
    );
    assert_eq!(g.code(), Code::NotFound);
    assert!(
        g.message().ends_with("[field datasets[0]]"),
        "{}",
        g.message()
    );
}
