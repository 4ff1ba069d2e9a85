//! From a plan request over HTTP to a stored plan: stored riders and
//! courses filled in, the document validated with the service's size
//! limits, and the plan computed on the worker pool under a time limit.

use super::App;
use super::auth::Account;
use super::error::ApiError;
use super::limits::{MAX_COURSE_POINTS, MAX_INTERVALS};
use super::store::Resolved;
use super::workers::Refused;
use crate::optimize::cancel;
use crate::problem::Problem;
use crate::request;
use crate::strategy::{self, PlanError};
use serde_json::Value;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// What a client is told to wait before retrying when the queue is full, s.
pub(crate) const RETRY_AFTER_S: u64 = 1;

/// Replaces `rider_id` and `course.course_id` by the account's stored
/// documents, so the stored request says exactly what was planned. A
/// stored rider's default limits fill in every limit the request does not
/// set itself.
pub(crate) async fn resolve(app: &App, account: Account, mut doc: Value) -> Result<Resolved, ApiError> {
    let Some(object) = doc.as_object_mut() else {
        return Err(ApiError::invalid("", "the request must be a JSON object"));
    };
    let internal = |e: serde_json::Error| ApiError::Internal(e.to_string());
    let mut rider_id = None;
    let mut course_id = None;
    if let Some(id) = object.remove("rider_id") {
        if object.contains_key("rider") {
            return Err(ApiError::invalid("/rider_id", "give rider or rider_id, not both"));
        }
        let id = id.as_str().ok_or_else(|| ApiError::invalid("/rider_id", "must be a rider id (a string)"))?;
        let rider = app.store.rider(account.0, id).await?.ok_or_else(|| ApiError::invalid("/rider_id", format!("no rider {id}")))?;
        object.insert("rider".into(), serde_json::from_str(&rider.json).map_err(internal)?);
        if let Some(defaults) = &rider.limits_json {
            let Value::Object(defaults) = serde_json::from_str(defaults).map_err(internal)? else {
                return Err(ApiError::Internal(format!("rider {id}: stored limits are not an object")));
            };
            match object.entry("limits").or_insert_with(|| Value::Object(Default::default())) {
                Value::Object(limits) => {
                    for (name, value) in defaults {
                        limits.entry(name).or_insert(value);
                    }
                }
                _ => return Err(ApiError::invalid("/limits", "must be an object")),
            }
        }
        rider_id = Some(rider.id);
    }
    if let Some(course) = object.get_mut("course").and_then(Value::as_object_mut) {
        if let Some(id) = course.remove("course_id") {
            if !course.is_empty() {
                return Err(ApiError::invalid("/course/course_id", "a course_id stands alone: give no other course member with it"));
            }
            let id = id.as_str().ok_or_else(|| ApiError::invalid("/course/course_id", "must be a course id (a string)"))?;
            let stored =
                app.store.course(account.0, id).await?.ok_or_else(|| ApiError::invalid("/course/course_id", format!("no course {id}")))?;
            *course = serde_json::from_str(&stored.course_json).map_err(internal)?;
            course_id = Some(stored.id);
        }
    }
    Ok(Resolved { request_json: doc.to_string(), rider_id, course_id })
}

/// Validates a resolved request (its JSON text, as stored) into a problem
/// within the size limits.
pub(crate) fn problem_of(text: &str) -> Result<Problem, ApiError> {
    let request = request::parse(text)?;
    check_course_size(&request.course, "/course")?;
    let problem = request.into_problem(&request::no_files)?;
    if problem.course.sections().len() > MAX_COURSE_POINTS {
        return Err(ApiError::OverLimit {
            pointer: "/course".into(),
            what: "the number of course points".into(),
            limit: MAX_COURSE_POINTS,
        });
    }
    let intervals = problem.options.interval_count(problem.course.distance_m());
    if intervals > MAX_INTERVALS {
        return Err(ApiError::OverLimit {
            pointer: "/options/cue_interval_m".into(),
            what: format!("the number of cue intervals ({intervals})"),
            limit: MAX_INTERVALS,
        });
    }
    Ok(problem)
}

/// 422 `over-limit` for a course document of more than
/// [`MAX_COURSE_POINTS`] segments, profile points or track points, before
/// any of them is looked at.
pub(crate) fn check_course_size(course: &request::CourseDoc, base: &str) -> Result<(), ApiError> {
    match course.oversized_member() {
        Some(name) => Err(ApiError::OverLimit {
            pointer: format!("{base}/{name}"),
            what: "the number of course points".into(),
            limit: MAX_COURSE_POINTS,
        }),
        None => Ok(()),
    }
}

/// A job's answer: the request refused, or what the engine made of it.
type Planned = Result<Result<String, PlanError>, ApiError>;

/// The job a worker runs: the resolved request (its JSON text) validated,
/// then planned under the time limit, as JSON.
fn job(text: String, limit: Duration) -> impl FnOnce() -> Planned + Send + 'static {
    move || {
        let problem = problem_of(&text)?;
        Ok(cancel::with_deadline(Instant::now() + limit, || strategy::plan(&problem))
            .and_then(|plan| serde_json::to_string(&plan).map_err(|_| PlanError::NotConverged { what: "writing the plan" })))
    }
}

/// Runs CPU-bound request work (reading a course file, validating a
/// document) on the worker pool, under the same admission control as
/// plans: 503 at once when the queue is full.
pub(crate) async fn on_worker<T: Send + 'static>(
    app: &App,
    work: impl FnOnce() -> Result<T, ApiError> + Send + 'static,
) -> Result<T, ApiError> {
    let receiver = app.pool.try_run(work).map_err(|e| refused(app, e))?;
    receiver.await.map_err(|_| ApiError::Internal("a worker dropped its job".into()))?
}

/// The answer to a job the queue would not take.
fn refused(app: &App, e: Refused) -> ApiError {
    match e {
        Refused::Full => {
            app.metrics.plans_rejected_busy.fetch_add(1, Ordering::Relaxed);
            ApiError::Busy { retry_after_s: RETRY_AFTER_S }
        }
        Refused::Closed => ApiError::Unavailable,
    }
}

/// Counts and maps a finished job.
fn finish(app: &App, outcome: Result<String, PlanError>) -> Result<String, ApiError> {
    match outcome {
        Ok(json) => {
            app.metrics.plans_computed.fetch_add(1, Ordering::Relaxed);
            Ok(json)
        }
        Err(e) => {
            let counter = if e == PlanError::Cancelled { &app.metrics.plans_timed_out } else { &app.metrics.plans_failed };
            counter.fetch_add(1, Ordering::Relaxed);
            Err(ApiError::from_plan(e, app.config.plan_time_limit.as_secs()))
        }
    }
}

/// Validates and plans a resolved request now, or refuses with 503 when
/// the queue is full.
pub(crate) async fn compute_now(app: &App, request_json: String) -> Result<String, ApiError> {
    let receiver = app.pool.try_run(job(request_json, app.config.plan_time_limit)).map_err(|e| refused(app, e))?;
    let outcome = receiver.await.map_err(|_| ApiError::Internal("a worker dropped its job".into()))?;
    finish(app, outcome?)
}

/// Validates and plans a resolved request, waiting for room in the queue
/// (batch items).
pub(crate) async fn compute_waiting(app: &App, request_json: String) -> Result<String, ApiError> {
    let outcome = app.pool.run(job(request_json, app.config.plan_time_limit)).await.map_err(|_| ApiError::Unavailable)?;
    finish(app, outcome?)
}
