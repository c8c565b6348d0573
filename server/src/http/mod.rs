//! The REST door (docs/api.md, "REST"): axum handlers over [`Service`], OpenAPI from the handlers.

pub mod datasets;
pub mod envelope;
pub mod error;
pub mod guard;
pub mod jobs;
pub mod models;
pub mod openapi;
pub mod predict;
pub mod views;

use axum::Json;
use axum::Router;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::service::Service;
use error::ApiError;

/// Reads a JSON request body of at most `limit` bytes (`what` names it in refusals): 415
/// unless `Content-Type` is JSON (a cross-site form cannot send that), 413 past the limit,
/// 408 when it arrives too slowly, 400 when it is not JSON.
pub async fn json_body(
    headers: &axum::http::HeaderMap,
    body: axum::body::Body,
    limit: usize,
    what: &str,
) -> Result<serde_json::Value, ApiError> {
    let content_type = headers
        .get(axum::http::header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    let essence = content_type.split(';').next().unwrap_or("").trim();
    let json = essence.eq_ignore_ascii_case("application/json")
        || (essence.len() > 5 && essence[essence.len() - 5..].eq_ignore_ascii_case("+json"));
    if !json {
        return Err(ApiError::new(
            axum::http::StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported_media_type",
            format!(
                "{what} is sent as `Content-Type: application/json`; got `{}`",
                calib_worker::names::excerpt(if essence.is_empty() { "none" } else { essence })
            ),
        ));
    }
    use http_body_util::BodyExt;
    let bytes = match http_body_util::Limited::new(body, limit).collect().await {
        Ok(b) => b.to_bytes(),
        Err(e)
            if e.downcast_ref::<http_body_util::LengthLimitError>()
                .is_some() =>
        {
            return Err(ApiError::too_large_for(what, limit, "a fixed limit"));
        }
        Err(e) => {
            return Err(match crate::net::BodyTimedOut::find(e.as_ref()) {
                Some(t) => t.api_error(),
                None => ApiError::bad_request(format!("reading the body failed: {e}")),
            });
        }
    };
    serde_json::from_slice(&bytes)
        .map_err(|e| ApiError::bad_request(format!("the body is not JSON: {e}")))
}

#[derive(OpenApi)]
#[openapi(
    info(title = "calib", description = "Control-oriented emission models and optimal actuator trajectories from engine test-bench data (M. Benz, ETH 2010)."),
    tags((name = "datasets"), (name = "jobs"), (name = "models"), (name = "service"))
)]
struct ApiDoc;

/// Health: `{"status": "ok"}` when the store can write, 503 with the reason otherwise.
#[utoipa::path(get, operation_id = "service_healthz", path = "/healthz", tag = "service", responses((status = 200, description = "the service is up and its store writes"),
    (status = 503, description = "the store cannot write (read-only, full or locked database)")))]
async fn healthz(
    axum::extract::State(svc): axum::extract::State<Service>,
) -> Result<Json<serde_json::Value>, ApiError> {
    svc.check_health().await.map_err(|reason| {
        ApiError::new(
            axum::http::StatusCode::SERVICE_UNAVAILABLE,
            "unhealthy",
            reason,
        )
    })?;
    Ok(Json(serde_json::json!({"status": "ok"})))
}

/// The job kinds this build runs, each with its dataset needs and its params schema (JSON
/// Schema 2020-12 from the worker's types; the dashboard builds its forms from it and offers
/// only these kinds; a release build has no test-only kinds).
#[utoipa::path(get, operation_id = "service_kinds", path = "/api/v1/kinds", tag = "jobs", responses((status = 200, description = "the job kinds of this build")))]
async fn kinds() -> Json<serde_json::Value> {
    let kinds: Vec<serde_json::Value> = calib_worker::job::JobKind::ALL
        .iter()
        .map(|&k| crate::schema::kind_contract(k))
        .collect();
    Json(serde_json::json!({ "kinds": kinds }))
}

/// One job kind: its dataset needs and its params schema (defaults, ranges, doc strings).
#[utoipa::path(get, operation_id = "service_kind", path = "/api/v1/kinds/{kind}", tag = "jobs", params(("kind" = String, Path)),
    responses((status = 200, description = "the kind's params schema and dataset needs"), (status = 404, description = "no such kind in this build")))]
async fn kind(
    axum::extract::Path(kind): axum::extract::Path<String>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let k = calib_worker::job::JobKind::parse(&kind).ok_or_else(|| {
        let known: Vec<&str> = calib_worker::job::JobKind::ALL
            .iter()
            .map(|k| k.as_str())
            .collect();
        ApiError::new(
            axum::http::StatusCode::NOT_FOUND,
            "not_found",
            format!(
                "no job kind `{}` in this build; known: {}",
                calib_worker::names::excerpt(&kind),
                known.join(", ")
            ),
        )
    })?;
    Ok(Json(crate::schema::kind_contract(k)))
}

static DOC: std::sync::OnceLock<String> = std::sync::OnceLock::new();

/// This OpenAPI document.
#[utoipa::path(get, operation_id = "service_openapi_doc", path = "/api/v1/openapi.json", tag = "service", responses((status = 200, description = "the OpenAPI 3.1 document of every route")))]
async fn openapi_doc() -> impl axum::response::IntoResponse {
    (
        [(axum::http::header::CONTENT_TYPE, "application/json")],
        DOC.get().cloned().unwrap_or_default(),
    )
}

/// The REST routes and the OpenAPI document generated from them.
pub fn router(service: Service) -> Router {
    let (router, api) = OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(routes!(healthz))
        .routes(routes!(openapi_doc))
        .routes(routes!(kinds))
        .routes(routes!(kind))
        .routes(routes!(datasets::upload, datasets::list))
        .routes(routes!(datasets::get, datasets::delete))
        .routes(routes!(datasets::csv))
        .routes(routes!(datasets::engines))
        .routes(routes!(jobs::submit, jobs::list))
        .routes(routes!(jobs::get))
        .routes(routes!(jobs::events))
        .routes(routes!(jobs::result))
        .routes(routes!(jobs::cancel))
        .routes(routes!(predict::predict))
        .routes(routes!(models::create, models::list))
        .routes(routes!(models::get, models::delete))
        .routes(routes!(models::predict))
        .with_state(service)
        // Every handler reads its body with its own limit (uploads: --upload-limit).
        .layer(axum::extract::DefaultBodyLimit::disable())
        .split_for_parts();
    let mut doc = serde_json::to_value(&api).expect("the OpenAPI document serialises");
    openapi::complete(&mut doc);
    let _ = DOC.set(serde_json::to_string_pretty(&doc).expect("the OpenAPI document serialises"));
    router
}
