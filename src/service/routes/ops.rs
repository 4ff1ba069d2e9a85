//! Health, readiness, metrics, the OpenAPI document and its page (no key needed).

use super::OPENAPI_JSON;
use crate::service::App;
use crate::service::auth::{bearer, key_hash};
use crate::service::error::ApiError;
use crate::service::views::{Health, Readiness};
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::IntoResponse;

/// The process is up.
pub(crate) async fn healthz() -> impl IntoResponse {
    axum::Json(Health { status: "ok" })
}

/// The database answers and the workers take jobs.
pub(crate) async fn readyz(State(app): State<App>) -> impl IntoResponse {
    let database = app.store.ping().await;
    let status = if database { StatusCode::OK } else { StatusCode::SERVICE_UNAVAILABLE };
    (status, axum::Json(Readiness::of(database)))
}

/// The Prometheus exposition; behind `Config::metrics_key` when one is set.
pub(crate) async fn metrics(State(app): State<App>, headers: HeaderMap) -> Result<impl IntoResponse, ApiError> {
    if let Some(want) = &app.config.metrics_key {
        let given = bearer(&headers).ok_or(ApiError::Unauthorized)?;
        // Compared as hashes: equal-length inputs, no early exit on the key's bytes.
        if key_hash(given) != key_hash(want) {
            return Err(ApiError::Unauthorized);
        }
    }
    Ok(([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], app.metrics.render(app.pool.queued(), app.pool.capacity())))
}

/// The page that renders the OpenAPI document for people (self-contained:
/// it loads nothing but `/openapi.json`).
const API_PAGE: &str = include_str!("../api.html");

/// Only the page's own inline script and style, and fetches of this origin.
const API_PAGE_POLICY: &str = "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; connect-src 'self'";

pub(crate) async fn api_page() -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "text/html; charset=utf-8"), (header::CONTENT_SECURITY_POLICY, API_PAGE_POLICY)], API_PAGE)
}

pub(crate) async fn openapi() -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "application/json")], OPENAPI_JSON)
}
