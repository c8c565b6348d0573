//! The dashboard's files, built into the binary (`web/` at compile time), so `calib serve`
//! serves it from any folder and after `cargo install`; `--web-dir` serves a folder instead.

use axum::http::{StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};

use crate::http::error::ApiError;

#[derive(rust_embed::Embed)]
#[folder = "../web/"]
#[exclude = "node_modules/*"]
#[exclude = "package.json"]
#[exclude = "README.md"]
#[exclude = ".gitignore"]
struct Assets;

/// `GET /<path>`: the file, `/` the index page; 404 in the API's error envelope otherwise.
pub async fn serve(uri: Uri) -> Response {
    let path = uri.path().trim_start_matches('/');
    let path = if path.is_empty() { "index.html" } else { path };
    match Assets::get(path) {
        Some(file) => (
            [
                (header::CONTENT_TYPE, file.metadata.mimetype().to_string()),
                (header::CACHE_CONTROL, "no-cache".to_string()),
            ],
            file.data,
        )
            .into_response(),
        None => ApiError::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("no route or dashboard file `{}`", uri.path()),
        )
        .into_response(),
    }
}
