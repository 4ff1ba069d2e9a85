//! `/v1/riders`: the rider documents of docs/model.md, stored under a name.

use super::{Id, PageQuery, check_name, document, json_body, page_of, paginate, query_of};
use crate::request::{LimitsDoc, RiderDoc};
use crate::service::App;
use crate::service::auth::{Account, new_id};
use crate::service::error::ApiError;
use crate::service::store::After;
use crate::service::views::{RiderList, RiderView};
use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::IntoResponse;
use serde::Deserialize;
use serde_json::Value;

/// A rider as clients send it: the rider document of docs/model.md and, if the
/// coach wants, default limits (CP, W′, mean power…) that plans naming
/// this rider use wherever they set no limit of their own.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RiderBody {
    name: String,
    rider: RiderDoc,
    limits: Option<LimitsDoc>,
}

/// A validated rider body: name, rider JSON, default limits JSON.
struct RiderFields {
    name: String,
    rider_json: String,
    limits_json: Option<String>,
}

/// Parses and validates a rider body.
fn rider_body(bytes: &[u8]) -> Result<RiderFields, ApiError> {
    let body: RiderBody = document(bytes)?;
    check_name(&body.name, "/name")?;
    body.rider.to_rider()?;
    let internal = |e: serde_json::Error| ApiError::Internal(e.to_string());
    let limits_json = match &body.limits {
        Some(limits) => {
            limits.check()?;
            // Stored as given: only the limits set (unset ones stay open for the plan).
            let mut value = serde_json::to_value(limits).map_err(internal)?;
            if let Value::Object(members) = &mut value {
                members.retain(|_, v| !v.is_null());
            }
            Some(value.to_string())
        }
        None => None,
    };
    Ok(RiderFields { name: body.name, rider_json: serde_json::to_string(&body.rider).map_err(internal)?, limits_json })
}

pub(crate) async fn create(
    State(app): State<App>,
    account: Account,
    headers: HeaderMap,
    bytes: Result<Bytes, BytesRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let fields = rider_body(&json_body(&headers, bytes)?)?;
    let id = new_id("r");
    app.store.insert_rider(account.0, &id, &fields.name, &fields.rider_json, fields.limits_json.as_deref()).await?;
    let stored = app.store.rider(account.0, &id).await?.ok_or(ApiError::NotFound("rider"))?;
    Ok((StatusCode::CREATED, [(header::LOCATION, format!("/v1/riders/{id}"))], Json(RiderView::from(&stored))))
}

pub(crate) async fn list(
    State(app): State<App>,
    account: Account,
    query: Result<Query<PageQuery>, QueryRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let query = query_of(query)?;
    let page = page_of(query.limit, query.cursor.as_deref())?;
    let rows = app.store.riders(account.0, &page).await?;
    let (rows, next) = paginate(rows, &page, |r| After { created_at: r.created_at.clone(), id: r.id.clone() });
    Ok(Json(RiderList { riders: rows.iter().map(RiderView::from).collect(), next_cursor: next }))
}

pub(crate) async fn read(State(app): State<App>, account: Account, Id(id): Id) -> Result<impl IntoResponse, ApiError> {
    let rider = app.store.rider(account.0, &id).await?.ok_or(ApiError::NotFound("rider"))?;
    Ok(Json(RiderView::from(&rider)))
}

pub(crate) async fn update(
    State(app): State<App>,
    account: Account,
    Id(id): Id,
    headers: HeaderMap,
    bytes: Result<Bytes, BytesRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let fields = rider_body(&json_body(&headers, bytes)?)?;
    if !app.store.update_rider(account.0, &id, &fields.name, &fields.rider_json, fields.limits_json.as_deref()).await? {
        return Err(ApiError::NotFound("rider"));
    }
    let rider = app.store.rider(account.0, &id).await?.ok_or(ApiError::NotFound("rider"))?;
    Ok(Json(RiderView::from(&rider)))
}

pub(crate) async fn remove(State(app): State<App>, account: Account, Id(id): Id) -> Result<impl IntoResponse, ApiError> {
    if app.store.delete_rider(account.0, &id).await? { Ok(StatusCode::NO_CONTENT) } else { Err(ApiError::NotFound("rider")) }
}
