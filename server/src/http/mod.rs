//! The REST door (api.md, "REST"): axum handlers over [`Service`], OpenAPI from the handlers.

pub mod datasets;
pub mod error;
pub mod jobs;
pub mod models;
pub mod predict;

use axum::Json;
use axum::Router;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::service::Service;

#[derive(OpenApi)]
#[openapi(
    info(title = "calib", description = "Control-oriented emission models and optimal actuator trajectories from engine test-bench data (M. Benz, ETH 2010)."),
    tags((name = "datasets"), (name = "jobs"), (name = "models"), (name = "service"))
)]
struct ApiDoc;

/// Liveness: `{"status": "ok"}`.
#[utoipa::path(get, path = "/healthz", tag = "service", responses((status = 200, description = "the service is up")))]
async fn healthz() -> Json<serde_json::Value> {
    Json(serde_json::json!({"status": "ok"}))
}

static DOC: std::sync::OnceLock<String> = std::sync::OnceLock::new();

/// This OpenAPI document.
#[utoipa::path(get, path = "/api/v1/openapi.json", tag = "service", responses((status = 200, description = "the OpenAPI 3.1 document of every route")))]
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
        .split_for_parts();
    let _ = DOC.set(
        api.to_pretty_json()
            .expect("the OpenAPI document serialises"),
    );
    router
}
