//! `/v1/riders`: the rider documents of SPEC §7, stored under a name.

use super::{Id, check_name, document, json_body};
use crate::request::RiderDoc;
use crate::service::App;
use crate::service::auth::{Account, new_id};
use crate::service::error::ApiError;
use crate::service::store::Record;
use axum::Json;
use axum::body::Bytes;
use axum::extract::State;
use axum::extract::rejection::BytesRejection;
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::IntoResponse;
use serde::Deserialize;
use serde_json::{Value, json};

/// A rider as clients send it.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RiderBody {
    name: String,
    rider: RiderDoc,
}

/// Parses and validates a rider body; (name, rider JSON).
fn rider_body(bytes: &[u8]) -> Result<(String, String), ApiError> {
    let body: RiderBody = document(bytes)?;
    check_name(&body.name, "/name")?;
    body.rider.to_rider()?;
    let json = serde_json::to_string(&body.rider).map_err(|e| ApiError::Internal(e.to_string()))?;
    Ok((body.name, json))
}

fn view(r: &Record) -> Value {
    json!({"id": r.id, "name": r.name, "rider": serde_json::from_str::<Value>(&r.json).unwrap_or(Value::Null), "created_at": r.created_at})
}

pub async fn create(
    State(app): State<App>,
    account: Account,
    headers: HeaderMap,
    bytes: Result<Bytes, BytesRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let (name, json) = rider_body(&json_body(&headers, bytes)?)?;
    let id = new_id("r");
    app.store.insert_rider(account.0, &id, &name, &json).await?;
    let stored = app.store.rider(account.0, &id).await?.ok_or(ApiError::NotFound("rider"))?;
    Ok((StatusCode::CREATED, [(header::LOCATION, format!("/v1/riders/{id}"))], Json(view(&stored))))
}

pub async fn list(State(app): State<App>, account: Account) -> Result<impl IntoResponse, ApiError> {
    let riders: Vec<Value> = app.store.riders(account.0).await?.iter().map(view).collect();
    Ok(Json(json!({"riders": riders})))
}

pub async fn read(State(app): State<App>, account: Account, Id(id): Id) -> Result<impl IntoResponse, ApiError> {
    let rider = app.store.rider(account.0, &id).await?.ok_or(ApiError::NotFound("rider"))?;
    Ok(Json(view(&rider)))
}

pub async fn update(
    State(app): State<App>,
    account: Account,
    Id(id): Id,
    headers: HeaderMap,
    bytes: Result<Bytes, BytesRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let (name, json) = rider_body(&json_body(&headers, bytes)?)?;
    if !app.store.update_rider(account.0, &id, &name, &json).await? {
        return Err(ApiError::NotFound("rider"));
    }
    let rider = app.store.rider(account.0, &id).await?.ok_or(ApiError::NotFound("rider"))?;
    Ok(Json(view(&rider)))
}

pub async fn remove(State(app): State<App>, account: Account, Id(id): Id) -> Result<impl IntoResponse, ApiError> {
    if app.store.delete_rider(account.0, &id).await? { Ok(StatusCode::NO_CONTENT) } else { Err(ApiError::NotFound("rider")) }
}
