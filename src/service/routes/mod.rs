//! The routes of the API and what they share: body reading within the
//! documented limit, JSON documents with pointer-named errors, the
//! fallbacks that answer problem+json.

mod batches;
mod courses;
mod ops;
mod plans;
mod riders;

use super::App;
use super::error::ApiError;
use super::metrics::track;
use super::store::Store;
use axum::Router;
use axum::body::Bytes;
use axum::extract::DefaultBodyLimit;
use axum::extract::rejection::BytesRejection;
use axum::http::StatusCode;
use axum::middleware;
use axum::routing::get;
use tower_http::catch_panic::CatchPanicLayer;

/// Largest request body accepted (a long GPX track fits), bytes.
pub const BODY_LIMIT_BYTES: usize = 16 * 1024 * 1024;

/// The OpenAPI document, served as it is in `openapi/`.
pub const OPENAPI_JSON: &str = include_str!("../../../openapi/openapi.json");

pub fn router(app: App) -> Router {
    Router::new()
        .route("/healthz", get(ops::healthz))
        .route("/readyz", get(ops::readyz))
        .route("/metrics", get(ops::metrics))
        .route("/openapi.json", get(ops::openapi))
        .route("/v1/riders", get(riders::list).post(riders::create))
        .route("/v1/riders/{id}", get(riders::read).put(riders::update).delete(riders::remove))
        .route("/v1/courses", get(courses::list).post(courses::create))
        .route("/v1/courses/{id}", get(courses::read).delete(courses::remove))
        .route("/v1/plans", get(plans::list).post(plans::create))
        .route("/v1/plans/{id}", get(plans::read))
        .route("/v1/plans/{id}/cues", get(plans::cues))
        .route("/v1/batches", axum::routing::post(batches::create))
        .route("/v1/batches/{id}", get(batches::read))
        .method_not_allowed_fallback(|| async { ApiError::MethodNotAllowed })
        .fallback(|| async { ApiError::NoRoute })
        .route_layer(middleware::from_fn_with_state(app.clone(), track))
        .layer(DefaultBodyLimit::max(BODY_LIMIT_BYTES))
        .layer(CatchPanicLayer::custom(|_| axum::response::IntoResponse::into_response(ApiError::Internal("a handler panicked".into()))))
        .with_state(app)
}

/// The body, or 413 past the limit.
fn body(bytes: Result<Bytes, BytesRejection>) -> Result<Bytes, ApiError> {
    bytes.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::PayloadTooLarge { limit_bytes: BODY_LIMIT_BYTES }
        } else {
            ApiError::invalid("", e.body_text())
        }
    })
}

/// A stored name: 1 to 200 characters, not all blank.
fn check_name(name: &str, pointer: &str) -> Result<(), ApiError> {
    if name.trim().is_empty() || name.len() > 200 { Err(ApiError::invalid(pointer, "must be 1 to 200 characters")) } else { Ok(()) }
}

/// A JSON document of the API, errors naming the field.
fn document<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    let text = std::str::from_utf8(bytes).map_err(|_| ApiError::invalid("", "the body is not UTF-8 text"))?;
    Ok(crate::request::parse_document(text)?)
}

/// Stores a bundled course for a new account; its id.
pub async fn import_bundled(store: &Store, account: i64, name: &str, source: &str, text: &str) -> Result<String, String> {
    let doc = match source {
        "gpx" => crate::request::CourseDoc { gpx: Some(text.to_owned()), ..Default::default() },
        _ => serde_json::from_str(text).map_err(|e| e.to_string())?,
    };
    courses::store_course(store, account, name, source, doc).await.map_err(|e| e.to_string())
}
