//! The API's answers, one type per shape on the wire: stored riders,
//! courses, plans in lists, batches, keys, health. (A plan itself is the
//! core's [`crate::plan::Plan`].) Stored documents are embedded as stored.

use super::error::ApiError;
use super::store::{BatchRecord, CourseRecord, ItemRecord, KeyRecord, PlanRecord, Record, RideRecord};
use crate::course::Course;
use serde::Serialize;
use serde_json::Value;

/// A stored JSON document as a value (`null` should it not parse).
fn stored(json: &str) -> Value {
    serde_json::from_str(json).unwrap_or(Value::Null)
}

/// `GET /healthz`: the process is up.
#[derive(Serialize)]
pub(crate) struct Health {
    pub(crate) status: &'static str,
}

/// `GET /readyz`: whether the database answers.
#[derive(Serialize)]
pub(crate) struct Readiness {
    status: &'static str,
    database: bool,
}

impl Readiness {
    pub(crate) fn of(database: bool) -> Self {
        Self { status: if database { "ready" } else { "not ready" }, database }
    }
}

/// A stored rider: its document and, where the coach gave them, its default limits.
#[derive(Serialize)]
pub(crate) struct RiderView {
    id: String,
    name: String,
    rider: Value,
    created_at: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    limits: Option<Value>,
}

impl From<&Record> for RiderView {
    fn from(r: &Record) -> Self {
        Self {
            id: r.id.clone(),
            name: r.name.clone(),
            rider: stored(&r.json),
            created_at: r.created_at.clone(),
            limits: r.limits_json.as_deref().map(stored),
        }
    }
}

/// A page of riders.
#[derive(Serialize)]
pub(crate) struct RiderList {
    pub(crate) riders: Vec<RiderView>,
    pub(crate) next_cursor: Option<String>,
}

/// A stored course and its summary; read on its own, its profile too.
#[derive(Serialize)]
pub(crate) struct CourseView {
    id: String,
    name: String,
    source: String,
    created_at: String,
    summary: Value,
    #[serde(skip_serializing_if = "Option::is_none")]
    profile: Option<Profile>,
}

impl CourseView {
    /// The course as lists show it (no profile).
    pub(crate) fn listed(c: &CourseRecord) -> Self {
        Self {
            id: c.id.clone(),
            name: c.name.clone(),
            source: c.source.clone(),
            created_at: c.created_at.clone(),
            summary: stored(&c.summary_json),
            profile: None,
        }
    }

    /// The course with the profile of `course`, its parsed document.
    pub(crate) fn with_profile(c: &CourseRecord, course: &Course) -> Self {
        Self { profile: Some(Profile::of(course)), ..Self::listed(c) }
    }
}

/// A course's resampled profile: elevation at every section boundary, the
/// gradient of each section, and where the course has positions, one per
/// profile point to draw the route.
#[derive(Serialize)]
pub(crate) struct Profile {
    distance_m: Vec<f64>,
    elevation_m: Vec<f64>,
    gradient: Vec<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    lat_deg: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    lon_deg: Option<Vec<f64>>,
}

impl Profile {
    fn of(course: &Course) -> Self {
        let sections = course.sections();
        let mut distance_m: Vec<f64> = sections.iter().map(|s| s.start_m).collect();
        let mut elevation_m: Vec<f64> = sections.iter().map(|s| s.start_elevation_m).collect();
        if let Some(last) = sections.last() {
            distance_m.push(last.end_m());
            elevation_m.push(last.elevation_at_m(last.end_m()));
        }
        let gradient = sections.iter().map(|s| s.grade).collect();
        let route = course.route();
        let lat_deg = route.as_ref().map(|r| r.iter().map(|p| p.0).collect());
        let lon_deg = route.as_ref().map(|r| r.iter().map(|p| p.1).collect());
        Self { distance_m, elevation_m, gradient, lat_deg, lon_deg }
    }
}

/// A stored ride and its summary (`velopace ride summary`'s report).
#[derive(Serialize)]
pub(crate) struct RideView {
    id: String,
    name: String,
    source: String,
    created_at: String,
    summary: Value,
}

impl From<&RideRecord> for RideView {
    fn from(r: &RideRecord) -> Self {
        Self {
            id: r.id.clone(),
            name: r.name.clone(),
            source: r.source.clone(),
            created_at: r.created_at.clone(),
            summary: stored(&r.summary_json),
        }
    }
}

/// A page of rides.
#[derive(Serialize)]
pub(crate) struct RideList {
    pub(crate) rides: Vec<RideView>,
    pub(crate) next_cursor: Option<String>,
}

/// A page of courses.
#[derive(Serialize)]
pub(crate) struct CourseList {
    pub(crate) courses: Vec<CourseView>,
    pub(crate) next_cursor: Option<String>,
}

/// A plan as lists show it: which rider and course (when stored ones were
/// named), strategy, predicted time and summary.
#[derive(Serialize)]
pub(crate) struct ListedPlan {
    id: String,
    created_at: String,
    rider_id: Option<String>,
    course_id: Option<String>,
    strategy: Option<String>,
    predicted_time_s: Option<f64>,
    summary: Option<Value>,
}

impl From<&PlanRecord> for ListedPlan {
    fn from(p: &PlanRecord) -> Self {
        Self {
            id: p.id.clone(),
            created_at: p.created_at.clone(),
            rider_id: p.rider_id.clone(),
            course_id: p.course_id.clone(),
            strategy: p.strategy.clone(),
            predicted_time_s: p.predicted_time_s,
            summary: p.summary_json.as_deref().and_then(|s| serde_json::from_str(s).ok()),
        }
    }
}

/// A stored plan: the plan document as `POST` answered it, with the list's
/// facts added at the top level.
#[derive(Serialize)]
pub(crate) struct StoredPlan {
    #[serde(flatten)]
    plan: serde_json::Map<String, Value>,
    id: String,
    created_at: String,
    rider_id: Option<String>,
    course_id: Option<String>,
}

impl StoredPlan {
    /// The stored plan of `record`; an error if its document is not a JSON object.
    pub(crate) fn of(record: PlanRecord) -> Result<Self, ApiError> {
        let plan = serde_json::from_str(&record.plan_json).map_err(|e| ApiError::Internal(e.to_string()))?;
        Ok(Self { plan, id: record.id, created_at: record.created_at, rider_id: record.rider_id, course_id: record.course_id })
    }
}

/// A page of plans.
#[derive(Serialize)]
pub(crate) struct PlanList {
    pub(crate) plans: Vec<ListedPlan>,
    pub(crate) next_cursor: Option<String>,
}

/// A batch and how far its items have got; read on its own, each item too.
#[derive(Serialize)]
pub(crate) struct BatchView {
    id: String,
    created_at: String,
    status: &'static str,
    total: i64,
    done: i64,
    failed: i64,
    cancelled: i64,
    pending: i64,
    #[serde(skip_serializing_if = "Option::is_none")]
    items: Option<Vec<ItemView>>,
}

impl BatchView {
    /// The batch as lists show it (counts only).
    pub(crate) fn listed(b: &BatchRecord) -> Self {
        Self {
            id: b.id.clone(),
            created_at: b.created_at.clone(),
            status: if b.pending == 0 { "complete" } else { "running" },
            total: b.total,
            done: b.done,
            failed: b.failed,
            cancelled: b.cancelled,
            pending: b.pending,
            items: None,
        }
    }

    /// The batch `id` with its items.
    pub(crate) fn with_items(id: &str, created_at: String, items: &[ItemRecord]) -> Self {
        let count = |s: &str| items.iter().filter(|i| i.status == s).count() as i64;
        let pending = count("pending");
        Self {
            id: id.to_owned(),
            created_at,
            status: if pending == 0 { "complete" } else { "running" },
            total: items.len() as i64,
            done: count("done"),
            failed: count("failed"),
            cancelled: count("cancelled"),
            pending,
            items: Some(items.iter().map(ItemView::from).collect()),
        }
    }
}

/// One item of a batch: its plan once done, its problem document if it failed.
#[derive(Serialize)]
pub(crate) struct ItemView {
    position: i64,
    status: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    plan_id: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<Value>,
}

impl From<&ItemRecord> for ItemView {
    fn from(i: &ItemRecord) -> Self {
        Self { position: i.position, status: i.status.clone(), plan_id: i.plan_id.clone(), error: i.error_json.as_deref().map(stored) }
    }
}

/// A page of batches.
#[derive(Serialize)]
pub(crate) struct BatchList {
    pub(crate) batches: Vec<BatchView>,
    pub(crate) next_cursor: Option<String>,
}

/// An API key as the API shows it (never the key itself, but once: [`NewKey`]).
#[derive(Serialize)]
pub(crate) struct KeyView {
    id: String,
    name: String,
    created_at: String,
}

impl From<&KeyRecord> for KeyView {
    fn from(k: &KeyRecord) -> Self {
        Self { id: k.id.to_string(), name: k.name.clone(), created_at: k.created_at.clone() }
    }
}

/// The account's keys.
#[derive(Serialize)]
pub(crate) struct KeyList {
    pub(crate) keys: Vec<KeyView>,
}

/// A key just made: the only answer that carries the key.
#[derive(Serialize)]
pub(crate) struct NewKey {
    #[serde(flatten)]
    pub(crate) stored: KeyView,
    pub(crate) key: String,
}
