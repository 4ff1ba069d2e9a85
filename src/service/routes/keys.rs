//! `/v1/keys`: an account's API keys. A new key is shown once, in the
//! answer that makes it; only its SHA-256 is stored, and lists show each
//! key's id, name and age, never the key.

use super::{Id, check_name, document, json_body};
use crate::service::App;
use crate::service::accounts::add_key;
use crate::service::auth::Account;
use crate::service::error::ApiError;
use crate::service::store::KeyRevocation;
use crate::service::views::{KeyList, KeyView, NewKey};
use axum::Json;
use axum::body::Bytes;
use axum::extract::State;
use axum::extract::rejection::BytesRejection;
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::IntoResponse;
use serde::Deserialize;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct KeyBody {
    name: String,
}

pub(crate) async fn list(State(app): State<App>, account: Account) -> Result<impl IntoResponse, ApiError> {
    Ok(Json(KeyList { keys: app.store.keys(account.0).await?.iter().map(KeyView::from).collect() }))
}

/// A new key for the calling account; the key itself is in this answer only.
pub(crate) async fn create(
    State(app): State<App>,
    account: Account,
    headers: HeaderMap,
    bytes: Result<Bytes, BytesRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let body: KeyBody = document(&json_body(&headers, bytes)?)?;
    check_name(&body.name, "/name")?;
    let (key, stored) = add_key(&app.store, account.0, &body.name).await?;
    let out = NewKey { stored: KeyView::from(&stored), key };
    Ok((StatusCode::CREATED, [(header::LOCATION, format!("/v1/keys/{}", stored.id))], Json(out)))
}

/// Revokes a key of the calling account (the one in use too), but never
/// its last: 409 then.
pub(crate) async fn remove(State(app): State<App>, account: Account, Id(id): Id) -> Result<impl IntoResponse, ApiError> {
    let id: i64 = id.parse().map_err(|_| ApiError::NotFound("key"))?;
    match app.store.delete_key(account.0, id).await? {
        KeyRevocation::Revoked => Ok(StatusCode::NO_CONTENT),
        KeyRevocation::NotFound => Err(ApiError::NotFound("key")),
        KeyRevocation::LastKey => Err(ApiError::Conflict("this is the account's only key; make another before revoking it".into())),
    }
}
