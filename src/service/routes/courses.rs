//! `/v1/courses`: a course document of docs/model.md as JSON, or a GPX, TCX or
//! FIT file as the raw body. Files are kept as the track points read from
//! them, so a stored course is always a course document.

use super::{Id, PageQuery, body, check_name, document, json_body, page_of, paginate, upload_format};
use crate::course::CourseError;
use crate::course::formats::FileFormat;
use crate::request::{CourseDoc, PointDoc};
use crate::service::App;
use crate::service::auth::Account;
use crate::service::course_records::{prepare_course, store_course};
use crate::service::error::ApiError;
use crate::service::planning::on_worker;
use crate::service::store::After;
use crate::service::views::{CourseList, CourseView};
use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::IntoResponse;
use serde::Deserialize;
use serde_json::Value;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CourseBody {
    name: String,
    course: CourseDoc,
}

/// Query parameters of a file upload.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct FileQuery {
    name: Option<String>,
    resample_m: Option<f64>,
    smoothing_sigma_m: Option<f64>,
}

/// The query of an upload, or 422 saying what is wrong with it.
fn upload_query(query: Result<FileQuery, QueryRejection>) -> Result<FileQuery, ApiError> {
    query.map_err(|e| ApiError::invalid("", format!("query: {}", e.body_text())))
}

/// Whether a JSON body is a `{"name", "course"}` wrapper (else a bare course document).
fn wrapped(bytes: &[u8]) -> bool {
    serde_json::from_slice::<Value>(bytes).is_ok_and(|v| v.get("course").is_some())
}

/// The course document of an uploaded file.
fn file_course(format: FileFormat, bytes: &[u8], query: &FileQuery) -> Result<CourseDoc, ApiError> {
    let points = format
        .read(bytes)
        .map_err(|e| match e {
            CourseError::TooManyPoints { limit } => {
                ApiError::OverLimit { pointer: String::new(), what: "the number of track points".into(), limit }
            }
            other => ApiError::invalid("", other.to_string()),
        })?
        .points;
    let points = points.iter().map(|p| PointDoc { lat: p.lat_deg, lon: p.lon_deg, ele_m: p.elevation_m }).collect();
    Ok(CourseDoc { points: Some(points), resample_m: query.resample_m, smoothing_sigma_m: query.smoothing_sigma_m, ..CourseDoc::default() })
}

pub(crate) async fn create(
    State(app): State<App>,
    account: Account,
    headers: HeaderMap,
    query: Result<Query<FileQuery>, QueryRejection>,
    bytes: Result<Bytes, BytesRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let bytes = body(bytes)?;
    let format = upload_format(&headers)?;
    let query = query.map(|q| q.0);
    // Reading the file and building the course happen on a worker.
    let record = on_worker(&app, move || {
        let (name, source, doc) = match format {
            // `{"name", "course": {…}}`, or the course document itself named by `?name=`.
            None if wrapped(&bytes) => {
                let body: CourseBody = document(&bytes)?;
                check_name(&body.name, "/name")?;
                (body.name, "json", body.course)
            }
            None => {
                let query = upload_query(query)?;
                let name = query.name.unwrap_or_else(|| "course".to_owned());
                check_name(&name, "name")?;
                let doc: CourseDoc = document(&bytes)?;
                (name, "json", doc)
            }
            Some((format, source)) => {
                let query = upload_query(query)?;
                let name = query.name.clone().unwrap_or_else(|| format!("uploaded {source} course"));
                check_name(&name, "name")?;
                let doc = file_course(format, &bytes, &query)?;
                (name, source, doc)
            }
        };
        prepare_course(&name, source, &doc)
    })
    .await?;
    let id = store_course(&app.store, account.0, &record).await?;
    let stored = app.store.course(account.0, &id).await?.ok_or(ApiError::NotFound("course"))?;
    Ok((StatusCode::CREATED, [(header::LOCATION, format!("/v1/courses/{id}"))], Json(CourseView::listed(&stored))))
}

pub(crate) async fn list(
    State(app): State<App>,
    account: Account,
    query: Result<Query<PageQuery>, QueryRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let query = super::query_of(query)?;
    let page = page_of(query.limit, query.cursor.as_deref())?;
    let rows = app.store.courses(account.0, &page).await?;
    let (rows, next) = paginate(rows, &page, |c| After { created_at: c.created_at.clone(), id: c.id.clone() });
    Ok(Json(CourseList { courses: rows.iter().map(CourseView::listed).collect(), next_cursor: next }))
}

/// What a course's PATCH may change: its name (a new file is a new course).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CoursePatch {
    name: String,
}

pub(crate) async fn update(
    State(app): State<App>,
    account: Account,
    Id(id): Id,
    headers: HeaderMap,
    bytes: Result<Bytes, BytesRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let patch: CoursePatch = document(&json_body(&headers, bytes)?)?;
    check_name(&patch.name, "/name")?;
    if !app.store.rename_course(account.0, &id, &patch.name).await? {
        return Err(ApiError::NotFound("course"));
    }
    let stored = app.store.course(account.0, &id).await?.ok_or(ApiError::NotFound("course"))?;
    Ok(Json(CourseView::listed(&stored)))
}

pub(crate) async fn read(State(app): State<App>, account: Account, Id(id): Id) -> Result<impl IntoResponse, ApiError> {
    let stored = app.store.course(account.0, &id).await?.ok_or(ApiError::NotFound("course"))?;
    // Rebuilding the profile is CPU work: a worker's.
    let view = on_worker(&app, move || {
        let doc: CourseDoc = serde_json::from_str(&stored.course_json).map_err(|e| ApiError::Internal(e.to_string()))?;
        let course = doc.to_course("/course").map_err(|e| ApiError::Internal(e.to_string()))?;
        Ok(CourseView::with_profile(&stored, &course))
    })
    .await?;
    Ok(Json(view))
}

pub(crate) async fn remove(State(app): State<App>, account: Account, Id(id): Id) -> Result<impl IntoResponse, ApiError> {
    if app.store.delete_course(account.0, &id).await? { Ok(StatusCode::NO_CONTENT) } else { Err(ApiError::NotFound("course")) }
}
