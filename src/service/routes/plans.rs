//! `/v1/plans`: compute and store a plan (the same document in and out as
//! `velopace plan`), read it back, and its cue schedule as JSON, CSV or
//! plain text lines for a speech engine.

use super::{Id, document, json_body, page_of, paginate, query_of};
use crate::export::{ExportFormat, ExportOptions, Timeline};
use crate::plan::Cue;
use crate::service::App;
use crate::service::auth::{Account, new_id};
use crate::service::error::ApiError;
use crate::service::planning::{compute_now, on_worker, resolve};
use crate::service::store::{After, NewPlan, PlanFilter};
use crate::service::views::{ListedPlan, PlanList, StoredPlan};
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::fmt::Write;

const JSON: &str = "application/json";

pub(crate) async fn create(
    State(app): State<App>,
    account: Account,
    headers: HeaderMap,
    bytes: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let doc: Value = document(&json_body(&headers, bytes)?)?;
    let resolved = resolve(&app, account, doc).await?;
    let plan_json = compute_now(&app, resolved.request_json.clone()).await?;
    let id = new_id("p");
    let plan = NewPlan {
        id: &id,
        request_json: &resolved.request_json,
        plan_json: &plan_json,
        rider_id: resolved.rider_id.as_deref(),
        course_id: resolved.course_id.as_deref(),
    };
    app.store.insert_plan(account.0, &plan).await?;
    Ok((StatusCode::CREATED, [(header::LOCATION, format!("/v1/plans/{id}")), (header::CONTENT_TYPE, JSON.to_owned())], plan_json)
        .into_response())
}

/// The filters and page of the plans list.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct PlanQuery {
    rider_id: Option<String>,
    course_id: Option<String>,
    /// Plans created at or after this time (RFC 3339).
    created_from: Option<String>,
    /// Plans created before this time.
    created_before: Option<String>,
    limit: Option<u32>,
    cursor: Option<String>,
}

/// A time filter: an RFC 3339 UTC time as the database writes them
/// (`2026-12-17T18:00:00Z`, fractions allowed), compared as text.
fn time_filter(value: Option<String>, name: &str) -> Result<Option<String>, ApiError> {
    let Some(v) = value else { return Ok(None) };
    let b = v.as_bytes();
    let digits = |r: std::ops::Range<usize>| r.into_iter().all(|i| b.get(i).is_some_and(u8::is_ascii_digit));
    let shape = b.len() >= 20
        && digits(0..4)
        && b[4] == b'-'
        && digits(5..7)
        && b[7] == b'-'
        && digits(8..10)
        && b[10] == b'T'
        && digits(11..13)
        && b[13] == b':'
        && digits(14..16)
        && b[16] == b':'
        && digits(17..19)
        && v.ends_with('Z')
        && (b.len() == 20 || (b[19] == b'.' && digits(20..b.len() - 1) && b.len() > 21));
    if shape { Ok(Some(v)) } else { Err(ApiError::invalid(name, "must be a UTC time such as 2026-12-17T18:00:00Z")) }
}

pub(crate) async fn list(
    State(app): State<App>,
    account: Account,
    query: Result<Query<PlanQuery>, QueryRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let query = query_of(query)?;
    let page = page_of(query.limit, query.cursor.as_deref())?;
    let filter = PlanFilter {
        rider_id: query.rider_id,
        course_id: query.course_id,
        created_from: time_filter(query.created_from, "created_from")?,
        created_before: time_filter(query.created_before, "created_before")?,
    };
    let rows = app.store.plans(account.0, &filter, &page).await?;
    let (rows, next) = paginate(rows, &page, |p| After { created_at: p.created_at.clone(), id: p.id.clone() });
    Ok(axum::Json(PlanList { plans: rows.iter().map(ListedPlan::from).collect(), next_cursor: next }))
}

/// The plan document as `POST` answered it, with the list's facts (`id`,
/// `created_at`, `rider_id`, `course_id`) added at the top level.
pub(crate) async fn read(State(app): State<App>, account: Account, Id(id): Id) -> Result<Response, ApiError> {
    let plan = app.store.plan(account.0, &id).await?.ok_or(ApiError::NotFound("plan"))?;
    Ok(axum::Json(StoredPlan::of(plan)?).into_response())
}

pub(crate) async fn remove(State(app): State<App>, account: Account, Id(id): Id) -> Result<impl IntoResponse, ApiError> {
    if app.store.delete_plan(account.0, &id).await? { Ok(StatusCode::NO_CONTENT) } else { Err(ApiError::NotFound("plan")) }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct CueQuery {
    format: Option<String>,
}

/// The cues of a stored plan document.
#[derive(Deserialize)]
struct Cues {
    cues: Vec<Cue>,
}

/// The JSON cue schedule.
#[derive(Serialize)]
struct CueSchedule<'a> {
    plan_id: &'a str,
    cues: &'a [Cue],
}

/// The cue schedule: `?format=json|csv|text`, else by the Accept header (JSON by default).
pub(crate) async fn cues(
    State(app): State<App>,
    account: Account,
    Id(id): Id,
    query: Result<Query<CueQuery>, QueryRejection>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let plan = app.store.plan(account.0, &id).await?.ok_or(ApiError::NotFound("plan"))?;
    let Cues { cues } = serde_json::from_str(&plan.plan_json).map_err(|e| ApiError::Internal(e.to_string()))?;
    let accept = headers.get(header::ACCEPT).and_then(|v| v.to_str().ok()).unwrap_or_default();
    let Query(query) = query.map_err(|e| ApiError::invalid("format", e.body_text()))?;
    let format = match query.format {
        Some(f) => f,
        None if accept.contains("text/csv") => "csv".into(),
        None if accept.contains("text/plain") => "text".into(),
        None => "json".into(),
    };
    match format.as_str() {
        "json" => Ok(axum::Json(CueSchedule { plan_id: &id, cues: &cues }).into_response()),
        "csv" => {
            let mut out = String::from("announce_at_m,start_m,end_m,target_w,expected_elapsed_s,text\n");
            for c in &cues {
                let text = c.text.replace('"', "\"\"");
                let _ =
                    writeln!(out, "{},{},{},{},{:.1},\"{text}\"", c.announce_at_m, c.start_m, c.end_m, c.target_w, c.expected_elapsed_s);
            }
            Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], out).into_response())
        }
        "text" => {
            let mut out = String::new();
            for c in &cues {
                let _ = writeln!(out, "{:.0} m: {}", c.announce_at_m, c.text);
            }
            Ok(([(header::CONTENT_TYPE, "text/plain; charset=utf-8")], out).into_response())
        }
        other => Err(ApiError::invalid("format", format!("unknown cue format {other:?}; use json, csv or text"))),
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct ExportQuery {
    format: Option<String>,
    ftp_w: Option<f64>,
}

/// A stored plan as a file for a trainer, a head unit or a spreadsheet,
/// `?format=csv|erg|mrc|zwo|fit-workout|gpx|tcx-course|fit-course` (with `ftp_w` for mrc and zwo), as an attachment.
pub(crate) async fn export(
    State(app): State<App>,
    account: Account,
    Id(id): Id,
    query: Result<Query<ExportQuery>, QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(query) = query.map_err(|e| ApiError::invalid("format", e.body_text()))?;
    let format: ExportFormat = query
        .format
        .as_deref()
        .ok_or_else(|| ApiError::invalid("format", "give the format: csv, erg, mrc, zwo, fit-workout, gpx, tcx-course or fit-course"))?
        .parse()?;
    let plan = app.store.plan(account.0, &id).await?.ok_or(ApiError::NotFound("plan"))?;
    let timeline: Timeline = serde_json::from_str(&plan.plan_json).map_err(|e| ApiError::Internal(e.to_string()))?;
    let ftp_w = query.ftp_w;
    let name = id.clone();
    let file = if format.needs_route() {
        // The course as the plan rode it, from the request stored with it: CPU work, a worker's.
        let request_json = app.store.plan_request_json(account.0, &id).await?.ok_or(ApiError::NotFound("plan"))?;
        on_worker(&app, move || {
            let course = crate::request::parse(&request_json)
                .and_then(|r| r.course.to_course("/course"))
                .map_err(|e| ApiError::Internal(e.to_string()))?;
            Ok(crate::export::export(&timeline, format, &ExportOptions { name, ftp_w, course: Some(&course) })?)
        })
        .await?
    } else {
        crate::export::export(&timeline, format, &ExportOptions { name, ftp_w, course: None })?
    };
    let disposition = format!("attachment; filename=\"plan-{id}.{}\"", format.extension());
    Ok(([(header::CONTENT_TYPE, format.content_type().to_owned()), (header::CONTENT_DISPOSITION, disposition)], file).into_response())
}
