//! Every way a request can fail, mapped to `application/problem+json`
//! (RFC 9457) in one place. Field errors carry the JSON pointer; internal
//! failures are logged and answered without detail.

use crate::export::ExportError;
use crate::request::RequestError;
use crate::strategy::PlanError;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde_json::json;
use thiserror::Error;

/// Why the API refused or failed a request.
#[derive(Debug, Error)]
pub(crate) enum ApiError {
    #[error("a valid API key is required (Authorization: Bearer KEY)")]
    Unauthorized,
    /// No such resource for this account (another account's ids look the same).
    #[error("no {0} with that id")]
    NotFound(&'static str),
    #[error("no such endpoint")]
    NoRoute,
    #[error("method not allowed here")]
    MethodNotAllowed,
    /// A field of the document is wrong; `pointer` is its JSON pointer.
    #[error("{}", at(pointer, message))]
    Invalid { pointer: String, message: String },
    /// The body is longer than the documented limit.
    #[error("the request body is over the limit of {limit_bytes} bytes")]
    PayloadTooLarge { limit_bytes: usize },
    /// A document within the byte limit that is still too big to plan.
    #[error("{}", at(pointer, &format!("{what} is over the limit of {limit}")))]
    OverLimit { pointer: String, what: String, limit: usize },
    #[error(
        "unsupported content type {0:?}; send application/json, application/gpx+xml, application/vnd.garmin.tcx+xml or application/vnd.ant.fit"
    )]
    UnsupportedMediaType(String),
    /// The request conflicts with the resource's state (e.g. revoking an
    /// account's last key).
    #[error("{0}")]
    Conflict(String),
    /// The body did not arrive within the deadline.
    #[error("the request body did not arrive in time")]
    BodyTimeout,
    /// The limits admit no plan, or the optimiser cannot honour them.
    #[error("{0}")]
    NoPlan(String),
    /// The worker queue is full: try again shortly.
    #[error("all workers are busy and the queue is full; retry in {retry_after_s} s")]
    Busy { retry_after_s: u64 },
    /// The plan ran past the time limit and was cancelled.
    #[error("the plan ran past its time limit of {limit_s} s and was cancelled")]
    PlanTimeout { limit_s: u64 },
    /// The service is shutting down.
    #[error("the service is shutting down")]
    Unavailable,
    /// Something failed inside; the detail goes to the log only.
    #[error("internal error")]
    Internal(String),
}

/// "pointer: message", or the message alone for the whole body.
fn at(pointer: &str, message: &str) -> String {
    if pointer.is_empty() { message.to_owned() } else { format!("{pointer}: {message}") }
}

impl ApiError {
    pub(crate) fn invalid(pointer: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Invalid { pointer: pointer.into(), message: message.into() }
    }

    fn status(&self) -> StatusCode {
        match self {
            Self::Unauthorized => StatusCode::UNAUTHORIZED,
            Self::NotFound(_) | Self::NoRoute => StatusCode::NOT_FOUND,
            Self::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            Self::Invalid { .. } | Self::OverLimit { .. } | Self::NoPlan(_) => StatusCode::UNPROCESSABLE_ENTITY,
            Self::PayloadTooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
            Self::BodyTimeout => StatusCode::REQUEST_TIMEOUT,
            Self::Conflict(_) => StatusCode::CONFLICT,
            Self::UnsupportedMediaType(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            Self::Busy { .. } | Self::Unavailable => StatusCode::SERVICE_UNAVAILABLE,
            Self::PlanTimeout { .. } => StatusCode::GATEWAY_TIMEOUT,
            Self::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    /// The problem type's short name (its URI is `/problems/{slug}`).
    fn slug(&self) -> &'static str {
        match self {
            Self::Unauthorized => "unauthorized",
            Self::NotFound(_) => "not-found",
            Self::NoRoute => "no-such-endpoint",
            Self::MethodNotAllowed => "method-not-allowed",
            Self::Invalid { .. } => "invalid-field",
            Self::PayloadTooLarge { .. } => "body-too-large",
            Self::BodyTimeout => "body-timeout",
            Self::Conflict(_) => "conflict",
            Self::OverLimit { .. } => "over-limit",
            Self::UnsupportedMediaType(_) => "unsupported-media-type",
            Self::NoPlan(_) => "no-plan",
            Self::Busy { .. } => "busy",
            Self::PlanTimeout { .. } => "plan-timeout",
            Self::Unavailable => "unavailable",
            Self::Internal(_) => "internal",
        }
    }

    /// The problem document (also stored for failed batch items).
    pub(crate) fn problem(&self) -> serde_json::Value {
        let status = self.status();
        let mut body = json!({
            "type": format!("/problems/{}", self.slug()),
            "title": status.canonical_reason().unwrap_or("error"),
            "status": status.as_u16(),
            "detail": self.to_string(),
        });
        match self {
            Self::Invalid { pointer, .. } => body["pointer"] = json!(pointer),
            Self::OverLimit { pointer, limit, .. } => {
                body["pointer"] = json!(pointer);
                body["limit"] = json!(limit);
            }
            Self::PayloadTooLarge { limit_bytes } => body["limit"] = json!(limit_bytes),
            _ => {}
        }
        body
    }
}

impl From<RequestError> for ApiError {
    fn from(e: RequestError) -> Self {
        Self::Invalid { pointer: e.pointer, message: e.message }
    }
}

impl ApiError {
    /// Why the engine gave no plan; `time_limit_s` is the limit a cancelled plan ran past.
    pub(crate) fn from_plan(e: PlanError, time_limit_s: u64) -> Self {
        match e {
            PlanError::Infeasible { limit, message } => Self::invalid(format!("/limits/{limit}"), message),
            PlanError::Unsupported { limit, message } => Self::invalid(format!("/limits/{limit}"), message),
            PlanError::Ride(e) => Self::NoPlan(e.to_string()),
            // Only when neither baseline keeps the limits: nothing to answer with.
            PlanError::NotConverged { .. } => Self::NoPlan(e.to_string()),
            PlanError::Cancelled => Self::PlanTimeout { limit_s: time_limit_s },
        }
    }
}

/// An export's refusal names the query parameter at fault.
impl From<ExportError> for ApiError {
    fn from(e: ExportError) -> Self {
        match e {
            ExportError::UnknownFormat(_) => Self::invalid("format", e.to_string()),
            ExportError::FtpNeeded(_) | ExportError::FtpOutOfRange(_) => Self::invalid("ftp_w", e.to_string()),
            ExportError::RouteNeeded(_) => Self::invalid("format", e.to_string()),
            ExportError::Empty => Self::Internal(e.to_string()),
        }
    }
}

impl From<sqlx::Error> for ApiError {
    fn from(e: sqlx::Error) -> Self {
        Self::Internal(format!("database: {e}"))
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        if let Self::Internal(detail) = &self {
            tracing::error!(%detail, "internal error");
        }
        let status = self.status();
        let mut response = (status, self.problem().to_string()).into_response();
        let headers = response.headers_mut();
        headers.insert(header::CONTENT_TYPE, HeaderValue::from_static("application/problem+json"));
        match self {
            Self::Busy { retry_after_s } => {
                headers.insert(header::RETRY_AFTER, HeaderValue::from(retry_after_s));
            }
            Self::Unauthorized => {
                headers.insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
            }
            _ => {}
        }
        response
    }
}
