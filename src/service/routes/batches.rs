//! `/v1/batches`: many plan requests at once. Every item is validated and
//! stored before the 202; the batch runner then works them in order.

use super::{Id, PageQuery, document, json_body, page_of, paginate, query_of};
use crate::service::App;
use crate::service::auth::{Account, new_id};
use crate::service::error::ApiError;
use crate::service::planning::{on_worker, problem_of, resolve};
use crate::service::store::After;
use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::IntoResponse;
use serde::Deserialize;
use serde_json::{Value, json};

/// Most plan requests in one batch.
pub(crate) const MAX_BATCH_ITEMS: usize = 1000;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BatchBody {
    items: Vec<Value>,
}

/// Prefixes an item's error pointer with its place in the batch.
fn in_item(i: usize, e: ApiError) -> ApiError {
    match e {
        ApiError::Invalid { pointer, message } => ApiError::Invalid { pointer: format!("/items/{i}{pointer}"), message },
        ApiError::OverLimit { pointer, what, limit } => ApiError::OverLimit { pointer: format!("/items/{i}{pointer}"), what, limit },
        other => other,
    }
}

pub(crate) async fn create(
    State(app): State<App>,
    account: Account,
    headers: HeaderMap,
    bytes: Result<Bytes, BytesRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let batch: BatchBody = document(&json_body(&headers, bytes)?)?;
    if batch.items.is_empty() {
        return Err(ApiError::invalid("/items", "needs at least one plan request"));
    }
    if batch.items.len() > MAX_BATCH_ITEMS {
        return Err(ApiError::OverLimit { pointer: "/items".into(), what: "the number of items".into(), limit: MAX_BATCH_ITEMS });
    }
    let mut requests = Vec::with_capacity(batch.items.len());
    for (i, item) in batch.items.into_iter().enumerate() {
        requests.push(resolve(&app, account, item).await.map_err(|e| in_item(i, e))?);
    }
    // Every item validated, on a worker, before anything is stored.
    let requests = on_worker(&app, move || {
        for (i, request) in requests.iter().enumerate() {
            problem_of(&request.request_json).map_err(|e| in_item(i, e))?;
        }
        Ok(requests)
    })
    .await?;
    let id = new_id("b");
    app.store.insert_batch(account.0, &id, &requests).await?;
    app.batch_wake.notify_one();
    let view = batch_view(&app, account, &id).await?;
    Ok((StatusCode::ACCEPTED, [(header::LOCATION, format!("/v1/batches/{id}"))], Json(view)))
}

async fn batch_view(app: &App, account: Account, id: &str) -> Result<Value, ApiError> {
    let created_at = app.store.batch(account.0, id).await?.ok_or(ApiError::NotFound("batch"))?;
    let items = app.store.batch_items(id).await?;
    let count = |s: &str| items.iter().filter(|i| i.status == s).count();
    let (done, failed, cancelled, pending) = (count("done"), count("failed"), count("cancelled"), count("pending"));
    let items: Vec<Value> = items
        .iter()
        .map(|i| {
            let mut v = json!({"position": i.position, "status": i.status});
            if let Some(plan) = &i.plan_id {
                v["plan_id"] = json!(plan);
            }
            if let Some(error) = &i.error_json {
                v["error"] = serde_json::from_str(error).unwrap_or(Value::Null);
            }
            v
        })
        .collect();
    Ok(json!({
        "id": id, "created_at": created_at, "status": if pending == 0 { "complete" } else { "running" },
        "total": items.len(), "done": done, "failed": failed, "cancelled": cancelled, "pending": pending, "items": items,
    }))
}

pub(crate) async fn list(
    State(app): State<App>,
    account: Account,
    query: Result<Query<PageQuery>, QueryRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let query = query_of(query)?;
    let page = page_of(query.limit, query.cursor.as_deref())?;
    let rows = app.store.batches(account.0, &page).await?;
    let (rows, next) = paginate(rows, &page, |b| After { created_at: b.created_at.clone(), id: b.id.clone() });
    let batches: Vec<Value> = rows
        .iter()
        .map(|b| {
            json!({"id": b.id, "created_at": b.created_at, "status": if b.pending == 0 { "complete" } else { "running" },
                   "total": b.total, "done": b.done, "failed": b.failed, "cancelled": b.cancelled, "pending": b.pending})
        })
        .collect();
    Ok(Json(json!({"batches": batches, "next_cursor": next})))
}

/// Cancels the batch's pending items (items being planned finish); the
/// batch as it then stands.
pub(crate) async fn cancel(State(app): State<App>, account: Account, Id(id): Id) -> Result<impl IntoResponse, ApiError> {
    app.store.cancel_batch(account.0, &id).await?.ok_or(ApiError::NotFound("batch"))?;
    Ok(Json(batch_view(&app, account, &id).await?))
}

pub(crate) async fn read(State(app): State<App>, account: Account, Id(id): Id) -> Result<impl IntoResponse, ApiError> {
    Ok(Json(batch_view(&app, account, &id).await?))
}
