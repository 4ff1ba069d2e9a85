//! `/v1/rides`: recorded rides uploaded as GPX, TCX or FIT bodies, kept as
//! the file and its summary; a ride predicted from its own power; and
//! `/v1/riders/{id}/calibrations`, the rider's CdA and Crr from rides.

use super::{Id, PageQuery, body, check_name, document, json_body, page_of, paginate, query_of, upload_format};
use crate::course::formats::FileFormat;
use crate::request::{EnvironmentDoc, RiderDoc};
use crate::ride::{
    AIR_DENSITY_RANGE_KG_M3, CRR_PRIOR_RANGE, CalibrationError, CalibrationInputs, PowerPlacement, PredictionError, Recording, RideError,
    RideReport,
};
use crate::service::App;
use crate::service::auth::{Account, new_id};
use crate::service::error::ApiError;
use crate::service::planning::on_worker;
use crate::service::store::{After, RideRecord};
use crate::service::views::{RideList, RideView};
use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::IntoResponse;
use serde::Deserialize;
use serde_json::Value;

/// At most this many rides in one calibration.
pub(crate) const MAX_CALIBRATION_RIDES: usize = 20;

/// `?name=` of an upload.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct NameQuery {
    name: Option<String>,
}

fn ride_error(e: RideError) -> ApiError {
    match e {
        RideError::TooManySamples { limit } => ApiError::OverLimit { pointer: String::new(), what: "the number of samples".into(), limit },
        other => ApiError::invalid("", other.to_string()),
    }
}

/// The format a stored ride's `source` names.
fn format_of(source: &str) -> Result<FileFormat, ApiError> {
    FileFormat::from_path(&format!("ride.{source}")).ok_or_else(|| ApiError::Internal(format!("a stored ride of source {source:?}")))
}

pub(crate) async fn create(
    State(app): State<App>,
    account: Account,
    headers: HeaderMap,
    query: Result<Query<NameQuery>, QueryRejection>,
    bytes: Result<Bytes, BytesRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let bytes = body(bytes)?;
    // A ride is a file; a JSON body is no ride.
    let (format, source) = upload_format(&headers)?.ok_or_else(|| ApiError::UnsupportedMediaType("application/json".into()))?;
    let query = query_of(query)?;
    let name = query.name.unwrap_or_else(|| format!("uploaded {source} ride"));
    check_name(&name, "name")?;
    let file = bytes.clone();
    // Reading the file happens on a worker.
    let summary = on_worker(&app, move || {
        let recording = crate::ride::read(format, &file).map_err(ride_error)?;
        serde_json::to_string(&RideReport::of(&recording, None, false)).map_err(|e| ApiError::Internal(e.to_string()))
    })
    .await?;
    let record = RideRecord { id: new_id("d"), name, source: source.to_owned(), summary_json: summary, created_at: String::new() };
    app.store.insert_ride(account.0, &record, &bytes).await?;
    let stored = app.store.ride(account.0, &record.id).await?.ok_or(ApiError::NotFound("ride"))?;
    Ok((StatusCode::CREATED, [(header::LOCATION, format!("/v1/rides/{}", stored.id))], Json(RideView::from(&stored))))
}

pub(crate) async fn list(
    State(app): State<App>,
    account: Account,
    query: Result<Query<PageQuery>, QueryRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let query = query_of(query)?;
    let page = page_of(query.limit, query.cursor.as_deref())?;
    let rows = app.store.rides(account.0, &page).await?;
    let (rows, next) = paginate(rows, &page, |r| After { created_at: r.created_at.clone(), id: r.id.clone() });
    Ok(Json(RideList { rides: rows.iter().map(RideView::from).collect(), next_cursor: next }))
}

pub(crate) async fn read(State(app): State<App>, account: Account, Id(id): Id) -> Result<impl IntoResponse, ApiError> {
    let ride = app.store.ride(account.0, &id).await?.ok_or(ApiError::NotFound("ride"))?;
    Ok(Json(RideView::from(&ride)))
}

pub(crate) async fn remove(State(app): State<App>, account: Account, Id(id): Id) -> Result<impl IntoResponse, ApiError> {
    if app.store.delete_ride(account.0, &id).await? { Ok(StatusCode::NO_CONTENT) } else { Err(ApiError::NotFound("ride")) }
}

/// A stored ride's file and format, if the account has the ride.
async fn ride_file(app: &App, account: i64, id: &str) -> Result<Option<(FileFormat, Vec<u8>)>, ApiError> {
    match app.store.ride_file(account, id).await? {
        Some((source, file)) => Ok(Some((format_of(&source)?, file))),
        None => Ok(None),
    }
}

/// The recording in a stored ride's file (CPU-bound: on a worker).
fn recording((format, file): &(FileFormat, Vec<u8>)) -> Result<Recording, ApiError> {
    crate::ride::read(*format, file).map_err(ride_error)
}

/// The ride's sharp bends, how its rider took them, and the lateral
/// acceleration they fit (docs/corners.md).
pub(crate) async fn corners(State(app): State<App>, account: Account, Id(id): Id) -> Result<impl IntoResponse, ApiError> {
    let file = ride_file(&app, account.0, &id).await?.ok_or(ApiError::NotFound("ride"))?;
    let found = on_worker(&app, move || {
        let recording = recording(&file)?;
        crate::ride::corners::of(&recording).map_err(|e| ApiError::invalid("", e.to_string()))
    })
    .await?;
    Ok(Json(found))
}

/// How a ride is predicted: the rider (stored or given), the day, where the power goes.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PredictionBody {
    rider_id: Option<String>,
    rider: Option<RiderDoc>,
    environment: Option<EnvironmentDoc>,
    by: Option<PowerPlacement>,
}

/// The rider document a body names: stored (`rider_id`) or given, exactly one.
async fn rider_doc(app: &App, account: i64, id: Option<&str>, given: Option<RiderDoc>) -> Result<Value, ApiError> {
    match (id, given) {
        (Some(id), None) => {
            let rider = app
                .store
                .rider(account, id)
                .await?
                .ok_or_else(|| ApiError::invalid("/rider_id", format!("no rider {id:?} in this account")))?;
            serde_json::from_str(&rider.json).map_err(|e| ApiError::Internal(e.to_string()))
        }
        (None, Some(doc)) => serde_json::to_value(doc).map_err(|e| ApiError::Internal(e.to_string())),
        _ => Err(ApiError::invalid("", "give exactly one of rider_id and rider")),
    }
}

pub(crate) async fn prediction(
    State(app): State<App>,
    account: Account,
    Id(id): Id,
    headers: HeaderMap,
    bytes: Result<Bytes, BytesRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let bytes = json_body(&headers, bytes)?;
    let body: PredictionBody = document(&bytes)?;
    let file = ride_file(&app, account.0, &id).await?.ok_or(ApiError::NotFound("ride"))?;
    let rider = rider_doc(&app, account.0, body.rider_id.as_deref(), body.rider).await?;
    let given = body.environment.map(|e| serde_json::to_value(e).map_err(|e| ApiError::Internal(e.to_string()))).transpose()?;
    let by = body.by.unwrap_or(PowerPlacement::Distance);
    let prediction = on_worker(&app, move || {
        let recording = recording(&file)?;
        // Without an environment, the ride's own air density.
        let environment = given.unwrap_or_else(|| serde_json::json!({"air_density_kg_m3": crate::ride::air_density(&recording).0}));
        crate::ride::predict(&recording, &rider, &environment, by).map_err(|e| match e {
            // The engine names the member of the rider or environment ("/rider/mass_kg: …"), as this body does.
            PredictionError::Engine(message) => match message.split_once(": ") {
                Some((pointer, rest)) if pointer.starts_with('/') && !pointer.contains(' ') => ApiError::invalid(pointer, rest),
                _ => ApiError::invalid("", message),
            },
            other => ApiError::invalid("", other.to_string()),
        })
    })
    .await?;
    Ok(Json(prediction))
}

/// A calibration asked of a rider: which rides, the Crr to hold if need
/// be, the air density if known, and whether to store the estimates.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrationBody {
    ride_ids: Vec<String>,
    crr_prior: Option<f64>,
    air_density_kg_m3: Option<f64>,
    wind: Option<bool>,
    apply: Option<bool>,
}

pub(crate) async fn calibration(
    State(app): State<App>,
    account: Account,
    Id(id): Id,
    headers: HeaderMap,
    bytes: Result<Bytes, BytesRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let bytes = json_body(&headers, bytes)?;
    let body: CalibrationBody = document(&bytes)?;
    let stored = app.store.rider(account.0, &id).await?.ok_or(ApiError::NotFound("rider"))?;
    if body.ride_ids.is_empty() || body.ride_ids.len() > MAX_CALIBRATION_RIDES {
        return Err(ApiError::invalid("/ride_ids", format!("give 1 to {MAX_CALIBRATION_RIDES} ride ids")));
    }
    let crr_prior = body.crr_prior.unwrap_or(crate::physics::rider::DEFAULT_CRR);
    let within = |pointer: &str, value: f64, (low, high): (f64, f64)| {
        if value.is_finite() && (low..=high).contains(&value) {
            Ok(())
        } else {
            Err(ApiError::invalid(pointer, format!("must be between {low} and {high} (got {value})")))
        }
    };
    within("/crr_prior", crr_prior, CRR_PRIOR_RANGE)?;
    if let Some(rho) = body.air_density_kg_m3 {
        within("/air_density_kg_m3", rho, AIR_DENSITY_RANGE_KG_M3)?;
    }
    let mut doc: RiderDoc = serde_json::from_str(&stored.json).map_err(|e| ApiError::Internal(e.to_string()))?;
    let rider = doc.to_rider()?;
    let inputs = CalibrationInputs {
        air_density_kg_m3: body.air_density_kg_m3,
        fit_wind: body.wind.unwrap_or(false),
        ..CalibrationInputs::for_rider(&rider, crr_prior)
    };
    let mut files = Vec::with_capacity(body.ride_ids.len());
    for (k, ride) in body.ride_ids.iter().enumerate() {
        let file = ride_file(&app, account.0, ride).await?;
        files.push(file.ok_or_else(|| ApiError::invalid(format!("/ride_ids/{k}"), format!("no ride {ride:?} in this account")))?);
    }
    let found = on_worker(&app, move || {
        let rides = files.iter().map(recording).collect::<Result<Vec<_>, _>>()?;
        crate::ride::calibrate(&rides, &inputs).map_err(|e| match e {
            CalibrationError::Unusable { ride, what } => ApiError::invalid(format!("/ride_ids/{ride}"), what),
            CalibrationError::TooLittle => ApiError::invalid("/ride_ids", e.to_string()),
        })
    })
    .await?;
    let applied = body.apply.unwrap_or(false);
    if applied {
        // The rider's drag becomes the estimate (a yaw table gives way to it).
        doc.cda_m2 = Some(found.cda_m2);
        doc.cda_yaw_table = None;
        doc.crr = Some(found.crr);
        let json = serde_json::to_string(&doc).map_err(|e| ApiError::Internal(e.to_string()))?;
        app.store.update_rider(account.0, &id, &stored.name, &json, stored.limits_json.as_deref()).await?;
    }
    let mut answer = serde_json::to_value(&found).map_err(|e| ApiError::Internal(e.to_string()))?;
    answer["applied"] = Value::Bool(applied);
    Ok(Json(answer))
}
