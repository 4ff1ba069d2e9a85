//! `/v1/plans`: compute and store a plan (the same document in and out as
//! `velopace plan`), read it back, and its cue schedule as JSON, CSV or
//! plain text lines for a speech engine.

use super::{Id, document, json_body};
use crate::service::App;
use crate::service::auth::{Account, new_id};
use crate::service::error::ApiError;
use crate::service::planning::{compute_now, resolve};
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::{Value, json};
use std::fmt::Write;

const JSON: &str = "application/json";

pub async fn create(
    State(app): State<App>,
    account: Account,
    headers: HeaderMap,
    bytes: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let doc: Value = document(&json_body(&headers, bytes)?)?;
    let resolved = resolve(&app, account, doc).await?.to_string();
    let plan_json = compute_now(&app, resolved.clone()).await?;
    let id = new_id("p");
    app.store.insert_plan(account.0, &id, &resolved, &plan_json).await?;
    Ok((StatusCode::CREATED, [(header::LOCATION, format!("/v1/plans/{id}")), (header::CONTENT_TYPE, JSON.to_owned())], plan_json)
        .into_response())
}

pub async fn list(State(app): State<App>, account: Account) -> Result<impl IntoResponse, ApiError> {
    let plans: Vec<Value> = app.store.plans(account.0).await?.iter().map(|p| json!({"id": p.id, "created_at": p.created_at})).collect();
    Ok(axum::Json(json!({"plans": plans})))
}

pub async fn read(State(app): State<App>, account: Account, Id(id): Id) -> Result<Response, ApiError> {
    let plan = app.store.plan(account.0, &id).await?.ok_or(ApiError::NotFound("plan"))?;
    Ok(([(header::CONTENT_TYPE, JSON)], plan.plan_json).into_response())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CueQuery {
    format: Option<String>,
}

/// One cue of the schedule.
#[derive(Deserialize)]
struct Cue {
    start_m: f64,
    end_m: f64,
    announce_at_m: f64,
    target_w: f64,
    expected_elapsed_s: f64,
    text: String,
}

#[derive(Deserialize)]
struct Cues {
    cues: Vec<Cue>,
}

/// The cue schedule: `?format=json|csv|text`, else by the Accept header (JSON by default).
pub async fn cues(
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
        "json" => {
            let cues: Vec<Value> = cues
                .iter()
                .map(|c| {
                    json!({"distance_m": c.announce_at_m, "start_m": c.start_m, "end_m": c.end_m, "target_w": c.target_w,
                           "expected_elapsed_s": c.expected_elapsed_s, "text": c.text})
                })
                .collect();
            Ok(axum::Json(json!({"plan_id": id, "cues": cues})).into_response())
        }
        "csv" => {
            let mut out = String::from("distance_m,start_m,end_m,target_w,expected_elapsed_s,text\n");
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
