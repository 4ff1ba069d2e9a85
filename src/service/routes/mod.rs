//! The routes of the API and what they share: body reading within the
//! documented limit, JSON documents with pointer-named errors, the
//! fallbacks that answer problem+json.

mod app;
mod batches;
mod courses;
mod keys;
mod ops;
mod plans;
mod riders;
mod rides;

use super::App;
use super::error::ApiError;
use super::limits::{BODY_LIMIT_BYTES, DEFAULT_PAGE, MAX_PAGE, name_problem};
use super::metrics::track;
use super::store::{After, Page, can_name_a_row};
use crate::course::formats::FileFormat;
use axum::Router;
use axum::body::Bytes;
use axum::extract::DefaultBodyLimit;
use axum::extract::rejection::BytesRejection;
use axum::extract::rejection::QueryRejection;
use axum::extract::{FromRequestParts, Path, Query};
use axum::http::request::Parts;
use axum::http::{HeaderMap, HeaderName, HeaderValue, Method, StatusCode, header};
use axum::middleware;
use axum::routing::get;
use serde::Deserialize;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::cors::{AllowOrigin, CorsLayer};
use tower_http::timeout::{RequestBodyDeadlineLayer, TimeoutError};

/// The OpenAPI document, served as it is in `openapi/`.
pub const OPENAPI_JSON: &str = include_str!("../../../openapi/openapi.json");

pub(crate) fn router(app: App) -> Router {
    Router::new()
        .route("/", get(app::index))
        .route("/app/{file}", get(app::file))
        .route("/healthz", get(ops::healthz))
        .route("/readyz", get(ops::readyz))
        .route("/metrics", get(ops::metrics))
        .route("/openapi.json", get(ops::openapi))
        .route("/docs", get(ops::api_page))
        .route("/v1/riders", get(riders::list).post(riders::create))
        .route("/v1/riders/{id}", get(riders::read).put(riders::update).delete(riders::remove))
        .route("/v1/courses", get(courses::list).post(courses::create))
        .route("/v1/courses/{id}", get(courses::read).patch(courses::update).delete(courses::remove))
        .route("/v1/plans", get(plans::list).post(plans::create))
        .route("/v1/plans/{id}", get(plans::read).delete(plans::remove))
        .route("/v1/plans/{id}/cues", get(plans::cues))
        .route("/v1/plans/{id}/export", get(plans::export))
        .route("/v1/riders/{id}/calibrations", axum::routing::post(rides::calibration))
        .route("/v1/rides", get(rides::list).post(rides::create))
        .route("/v1/rides/{id}", get(rides::read).delete(rides::remove))
        .route("/v1/rides/{id}/prediction", axum::routing::post(rides::prediction))
        .route("/v1/rides/{id}/corners", get(rides::corners))
        .route("/v1/batches", get(batches::list).post(batches::create))
        .route("/v1/batches/{id}", get(batches::read))
        .route("/v1/batches/{id}/cancel", axum::routing::post(batches::cancel))
        .route("/v1/keys", get(keys::list).post(keys::create))
        .route("/v1/keys/{id}", axum::routing::delete(keys::remove))
        .method_not_allowed_fallback(|| async { ApiError::MethodNotAllowed })
        .fallback(|| async { ApiError::NoRoute })
        .route_layer(middleware::from_fn_with_state(app.clone(), track))
        .layer(DefaultBodyLimit::max(BODY_LIMIT_BYTES))
        .layer(RequestBodyDeadlineLayer::new(app.config.body_deadline))
        .layer(cors(&app.config.cors_origins))
        .layer(CatchPanicLayer::custom(|_| axum::response::IntoResponse::into_response(ApiError::Internal("a handler panicked".into()))))
        .with_state(app)
}

/// Refuses an origin CORS could not match: each is `*` or
/// `scheme://host[:port]`, with no path.
pub(crate) fn check_cors_origins(origins: &[String]) -> Result<(), String> {
    for origin in origins.iter().filter(|o| o.as_str() != "*") {
        let rest = origin.strip_prefix("https://").or_else(|| origin.strip_prefix("http://"));
        let valid = rest.is_some_and(|r| !r.is_empty() && !r.contains('/')) && HeaderValue::from_str(origin).is_ok();
        if !valid {
            return Err(format!(
                "--cors-origin {origin:?}: give an origin such as https://app.example.com (scheme, host, optional port; no path), or *"
            ));
        }
    }
    Ok(())
}

/// Cross-origin access for browser front ends on the given origins (none:
/// no CORS headers at all). Keys travel in `Authorization`, never in
/// cookies, so no credentials mode is needed.
fn cors(origins: &[String]) -> CorsLayer {
    if origins.is_empty() {
        return CorsLayer::new();
    }
    let allow = if origins.iter().any(|o| o == "*") {
        AllowOrigin::any()
    } else {
        AllowOrigin::list(origins.iter().filter_map(|o| HeaderValue::from_str(o).ok()))
    };
    let request_id = HeaderName::from_static("x-request-id");
    CorsLayer::new()
        .allow_origin(allow)
        .allow_methods([Method::GET, Method::POST, Method::PUT, Method::PATCH, Method::DELETE])
        .allow_headers([header::AUTHORIZATION, header::CONTENT_TYPE, header::ACCEPT, request_id.clone()])
        .expose_headers([header::LOCATION, header::RETRY_AFTER, request_id])
        .max_age(std::time::Duration::from_secs(3600))
}

/// The body, or 413 past the limit, or 408 past the deadline (`Config::body_deadline`).
fn body(bytes: Result<Bytes, BytesRejection>) -> Result<Bytes, ApiError> {
    bytes.map_err(|e| {
        let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(&e);
        let timed_out = std::iter::from_fn(|| {
            let here = cause?;
            cause = here.source();
            Some(here)
        })
        .any(|c| c.is::<TimeoutError>());
        if timed_out {
            ApiError::BodyTimeout
        } else if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::PayloadTooLarge { limit_bytes: BODY_LIMIT_BYTES }
        } else {
            ApiError::invalid("", e.body_text())
        }
    })
}

/// The body of a request that must be JSON: 415 unless its Content-Type is
/// `application/json` (parameters such as `charset=utf-8` allowed).
fn json_body(headers: &HeaderMap, bytes: Result<Bytes, BytesRejection>) -> Result<Bytes, ApiError> {
    let given = headers.get(header::CONTENT_TYPE).map(|v| v.to_str().unwrap_or("(not text)"));
    let media = given.map(|t| t.split(';').next().unwrap_or_default().trim().to_ascii_lowercase());
    if media.as_deref() != Some("application/json") {
        return Err(ApiError::UnsupportedMediaType(given.unwrap_or("(none)").to_owned()));
    }
    body(bytes)
}

/// What an upload's Content-Type names: a JSON document (`None`) or a
/// GPX, TCX or FIT file (its format and source name); 415 for anything else.
fn upload_format(headers: &HeaderMap) -> Result<Option<(FileFormat, &'static str)>, ApiError> {
    let content_type = headers.get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).unwrap_or("(none)");
    let media = content_type.split(';').next().unwrap_or_default().trim().to_ascii_lowercase();
    match media.as_str() {
        "application/json" => Ok(None),
        "application/gpx+xml" => Ok(Some((FileFormat::Gpx, "gpx"))),
        "application/vnd.garmin.tcx+xml" => Ok(Some((FileFormat::Tcx, "tcx"))),
        "application/vnd.ant.fit" => Ok(Some((FileFormat::Fit, "fit"))),
        other => Err(ApiError::UnsupportedMediaType(other.to_owned())),
    }
}

/// `?limit=&cursor=` of a list that has no filters.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct PageQuery {
    limit: Option<u32>,
    cursor: Option<String>,
}

/// A list's query, or 422 naming what is wrong with it (unknown
/// parameters included: a filter a list does not have is not ignored).
fn query_of<T>(query: Result<Query<T>, QueryRejection>) -> Result<T, ApiError> {
    query.map(|q| q.0).map_err(|e| ApiError::invalid("", format!("query: {}", e.body_text())))
}

/// The page a list's `limit` and `cursor` ask for.
fn page_of(limit: Option<u32>, cursor: Option<&str>) -> Result<Page, ApiError> {
    let limit = limit.unwrap_or(DEFAULT_PAGE);
    if !(1..=MAX_PAGE).contains(&limit) {
        return Err(ApiError::invalid("limit", format!("must be 1 to {MAX_PAGE}")));
    }
    let after = cursor.map(|c| decode_cursor(c).ok_or_else(|| ApiError::invalid("cursor", "not a cursor this API gave"))).transpose()?;
    Ok(Page { limit, after })
}

/// A cursor: the (created_at, id) of a page's last row, as hex, so that it
/// is one opaque URL-safe token.
fn encode_cursor(after: &After) -> String {
    format!("{}\t{}", after.created_at, after.id).bytes().map(|b| format!("{b:02x}")).collect()
}

fn decode_cursor(cursor: &str) -> Option<After> {
    if cursor.len() % 2 != 0 || cursor.len() > 512 {
        return None;
    }
    let bytes: Option<Vec<u8>> = (0..cursor.len()).step_by(2).map(|i| u8::from_str_radix(cursor.get(i..i + 2)?, 16).ok()).collect();
    let text = String::from_utf8(bytes?).ok()?;
    let (created_at, id) = text.split_once('\t')?;
    if !can_name_a_row(created_at) || !can_name_a_row(id) {
        return None;
    }
    Some(After { created_at: created_at.to_owned(), id: id.to_owned() })
}

/// A page's rows (the store fetched one more than the limit, to know) and
/// the cursor of the next page, if there is one.
fn paginate<T>(mut rows: Vec<T>, page: &Page, key: impl Fn(&T) -> After) -> (Vec<T>, Option<String>) {
    let more = rows.len() > page.limit as usize;
    rows.truncate(page.limit as usize);
    let next = if more { rows.last().map(|r| encode_cursor(&key(r))) } else { None };
    (rows, next)
}

/// A resource id from the path; one that is not text, or that no row can
/// hold, names no resource (404).
pub(crate) struct Id(pub String);

impl<S: Send + Sync> FromRequestParts<S> for Id {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        match Path::<String>::from_request_parts(parts, state).await {
            Ok(Path(id)) if can_name_a_row(&id) => Ok(Id(id)),
            _ => Err(ApiError::NotFound("resource")),
        }
    }
}

fn check_name(name: &str, pointer: &str) -> Result<(), ApiError> {
    name_problem(name).map_or(Ok(()), |reason| Err(ApiError::invalid(pointer, reason)))
}

/// A JSON document of the API, errors naming the field.
fn document<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    let text = std::str::from_utf8(bytes).map_err(|_| ApiError::invalid("", "the body is not UTF-8 text"))?;
    Ok(crate::request::parse_document(text)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cursors_round_trip_and_garbage_is_refused() {
        let after = After { created_at: "2026-12-17T18:00:00.123Z".into(), id: "p_0123456789abcdef".into() };
        assert_eq!(decode_cursor(&encode_cursor(&after)), Some(after));
        for bad in ["", "zz", "abc", "00", &"61".repeat(300)] {
            assert_eq!(decode_cursor(bad), None, "{bad:?}");
        }
        assert!(page_of(Some(0), None).is_err() && page_of(Some(MAX_PAGE + 1), None).is_err());
        assert_eq!(page_of(None, None).unwrap().limit, DEFAULT_PAGE);
    }

    #[test]
    fn names_are_plain_text_of_at_most_200_characters() {
        for good in ["Poreč 70.3", "a", &"é".repeat(200), "Ronde — 2026"] {
            assert!(check_name(good, "/name").is_ok(), "{good:?}");
        }
        for bad in ["", "   ", &"é".repeat(201), "a\0b", "line\nbreak", "tab\there", "evil\u{202E}txt.exe", "x\u{2066}y", "\u{200F}"] {
            assert!(check_name(bad, "/name").is_err(), "{bad:?}");
        }
    }
}
