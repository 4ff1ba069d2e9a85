//! `/v1/batches`: many plan requests at once. Every item is validated and
//! stored before the 202; the batch runner then works them in order.

use super::{Id, PageQuery, document, json_body, page_of, paginate, query_of};
use crate::service::App;
use crate::service::auth::{Account, new_id};
use crate::service::error::ApiError;
use crate::service::limits::MAX_BATCH_ITEMS;
use crate::service::planning::{on_worker, problem_of, resolve};
use crate::service::store::After;
use crate::service::views::{BatchList, BatchView};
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

async fn batch_view(app: &App, account: Account, id: &str) -> Result<BatchView, ApiError> {
    let created_at = app.store.batch(account.0, id).await?.ok_or(ApiError::NotFound("batch"))?;
    Ok(BatchView::with_items(id, created_at, &app.store.batch_items(id).await?))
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
    Ok(Json(BatchList { batches: rows.iter().map(BatchView::listed).collect(), next_cursor: next }))
}

/// Cancels the batch's items that have no plan yet (a plan being computed
/// for one is dropped); the batch as it then stands.
pub(crate) async fn cancel(State(app): State<App>, account: Account, Id(id): Id) -> Result<impl IntoResponse, ApiError> {
    app.store.cancel_batch(account.0, &id).await?.ok_or(ApiError::NotFound("batch"))?;
    Ok(Json(batch_view(&app, account, &id).await?))
}

pub(crate) async fn read(State(app): State<App>, account: Account, Id(id): Id) -> Result<impl IntoResponse, ApiError> {
    Ok(Json(batch_view(&app, account, &id).await?))
}
