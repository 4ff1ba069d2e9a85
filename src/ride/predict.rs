//! A recorded ride predicted from its own power: its track as the course
//! (through the course pipeline, as any GPS course), its power placed by
//! distance (the default: it cannot run out before the line) or by time,
//! its first speed as the start; the prediction against the ride's moving
//! time, per kilometre, and the speeds against the recorded ones.

use super::Recording;
use super::analysis::{PAUSE_GAP_S, STOP_SPEED_MPS};
use crate::course::geo::haversine_m;
use serde::Serialize;
use serde_json::{Value, json};

/// How the recorded power is laid on the model's ride.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum PowerPlacement {
    /// Each sample's power from where it was recorded on the road.
    Distance,
    /// Each sample's power from when it was recorded (moving time).
    Time,
}

/// One kilometre (the last one shorter) of the prediction.
#[derive(Debug, Clone, Copy, Serialize, schemars::JsonSchema)]
pub struct Split {
    pub end_m: f64,
    pub actual_s: f64,
    pub predicted_s: f64,
    pub error_pct: f64,
}

/// The prediction of one ride.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Prediction {
    pub predicted_time_s: f64,
    /// The ride's moving time, from when the rider set off to when they last
    /// moved, less pauses and stops.
    pub actual_time_s: f64,
    pub error_s: f64,
    pub error_pct: f64,
    pub by: PowerPlacement,
    pub distance_m: f64,
    pub splits: Vec<Split>,
    /// Model against recorded speed at the recorded samples (moving), m/s.
    pub speed_rmse_mps: f64,
    /// The engine's warnings for the ride, if any.
    pub warnings: Vec<String>,
}

/// Why a ride cannot be predicted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PredictionError {
    #[error("the ride has no positions to make its course of")]
    NoPositions,
    #[error("the ride records no power")]
    NoPower,
    #[error("the ride is not a course the engine takes: {0}")]
    Engine(String),
}

/// Linear interpolation over ascending `xs`.
fn interp(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    let k = xs.partition_point(|&v| v < x);
    if k == 0 {
        return ys[0];
    }
    if k >= xs.len() {
        return ys[ys.len() - 1];
    }
    let (x0, x1) = (xs[k - 1], xs[k]);
    if x1 > x0 { ys[k - 1] + (ys[k] - ys[k - 1]) * (x - x0) / (x1 - x0) } else { ys[k] }
}

/// Predicts `recording` for a rider (`rider`, the request's rider member)
/// in `environment` (the request's environment member).
pub fn predict(recording: &Recording, rider: &Value, environment: &Value, by: PowerPlacement) -> Result<Prediction, PredictionError> {
    if recording.samples.iter().any(|x| x.position_deg.is_none()) {
        return Err(PredictionError::NoPositions);
    }
    if recording.samples.iter().all(|x| x.power_w.is_none()) {
        return Err(PredictionError::NoPower);
    }
    // The ride runs from when the rider set off to when they last moved:
    // standing at the start (often at 0 W) and rolling to a halt at the end
    // are not riding, and a model a little slower would stall on them.
    let moving = |x: &super::Sample| x.speed_mps.is_some_and(|v| v >= STOP_SPEED_MPS);
    let first = recording.samples.iter().position(moving).unwrap_or(0);
    let last = recording.samples.iter().rposition(moving).unwrap_or(recording.samples.len() - 1).max(first + 1);
    let trimmed = Recording { samples: recording.samples[first..=last.min(recording.samples.len() - 1)].to_vec(), ..recording.clone() };
    let recording = &trimmed;
    let s = &recording.samples;
    if s.len() < 2 {
        return Err(PredictionError::Engine("the ride never moves".into()));
    }
    let t = recording.offsets_s();
    let stops = recording.stops(&t);
    // The moving clock: time with pauses and stops taken out.
    let stopped = |a: f64| stops.iter().any(|st| a >= st.start_s && a < st.end_s);
    let mut clock = vec![0.0; s.len()];
    for k in 1..s.len() {
        let dt = t[k] - t[k - 1];
        clock[k] = clock[k - 1] + if dt > PAUSE_GAP_S || stopped(t[k - 1]) { 0.0 } else { dt };
    }
    // Distance along the track, as the course pipeline measures it.
    let position = |k: usize| s[k].position_deg.unwrap_or_default();
    let mut along = vec![0.0; s.len()];
    for k in 1..s.len() {
        let (a, b) = (position(k - 1), position(k));
        along[k] = along[k - 1] + haversine_m(a.0, a.1, b.0, b.1);
    }
    let points: Vec<Value> =
        (0..s.len()).map(|k| json!({"lat": position(k).0, "lon": position(k).1, "ele_m": s[k].altitude_m.unwrap_or(0.0)})).collect();
    let problem = |power: Value| -> Result<crate::problem::Problem, PredictionError> {
        let request = json!({
            "rider": rider,
            "course": {"points": points},
            "environment": environment,
            "options": {"start_speed_mps": s[0].speed_mps.unwrap_or(0.0).clamp(0.0, 30.0)},
            "power": power,
        });
        crate::request::parse(&request.to_string())
            .map_err(|e| PredictionError::Engine(e.to_string()))?
            .into_problem(&crate::request::no_files)
            .map_err(|e| PredictionError::Engine(e.to_string()))
    };
    // The course's distance is what the pipeline kept of the track's; the
    // samples' places are scaled onto it.
    let course_m = problem(json!({"constant_w": 200.0}))?.course.distance_m();
    let scale = if along[along.len() - 1] > 0.0 { course_m / along[along.len() - 1] } else { 1.0 };
    let place: Vec<f64> = along.iter().map(|d| d * scale).collect();
    let mut pairs: Vec<[f64; 2]> = Vec::new();
    for k in 0..s.len().saturating_sub(1) {
        if t[k + 1] - t[k] > PAUSE_GAP_S {
            continue;
        }
        let key = match by {
            PowerPlacement::Distance => place[k],
            PowerPlacement::Time => clock[k],
        };
        let limit = if by == PowerPlacement::Distance { course_m } else { f64::INFINITY };
        let power = s[k].power_w.unwrap_or(0.0).clamp(0.0, 3000.0);
        match pairs.last() {
            None => pairs.push([0.0, power]),
            Some(last) if key > last[0] && key < limit => pairs.push([key, power]),
            _ => {}
        }
    }
    let member = if by == PowerPlacement::Distance { "by_distance_w" } else { "by_time_w" };
    let plan = crate::strategy::plan(&problem(json!({ member: pairs }))?).map_err(|e| PredictionError::Engine(e.to_string()))?;
    let plan = serde_json::to_value(plan).map_err(|e| PredictionError::Engine(e.to_string()))?;
    let column = |name: &str| -> Vec<f64> {
        plan["profile"][name].as_array().map(|a| a.iter().filter_map(Value::as_f64).collect()).unwrap_or_default()
    };
    let (model_m, model_s, model_v) = (column("distance_m"), column("elapsed_s"), column("speed_mps"));
    let predicted_time_s = plan["predicted_time_s"].as_f64().unwrap_or(f64::NAN);
    let actual_time_s = clock[clock.len() - 1];
    // Splits at every whole kilometre and the line.
    let mut splits = Vec::new();
    let (mut last_actual, mut last_predicted, mut start) = (0.0, 0.0, 0.0);
    while start < course_m - 1e-6 {
        let end_m = (start + 1000.0).min(course_m);
        let actual = interp(&place, &clock, end_m);
        let predicted = interp(&model_m, &model_s, end_m);
        let (a, p) = (actual - last_actual, predicted - last_predicted);
        splits.push(Split { end_m, actual_s: a, predicted_s: p, error_pct: if a > 0.0 { 100.0 * (p - a) / a } else { 0.0 } });
        (last_actual, last_predicted, start) = (actual, predicted, end_m);
    }
    let moving: Vec<usize> = (0..s.len()).filter(|&k| !stopped(t[k]) && s[k].speed_mps.is_some()).collect();
    let squares: f64 = moving.iter().map(|&k| (interp(&model_m, &model_v, place[k]) - s[k].speed_mps.unwrap_or_default()).powi(2)).sum();
    let warnings =
        plan["warnings"].as_array().map(|w| w.iter().filter_map(|x| x.as_str().map(str::to_owned)).collect()).unwrap_or_default();
    Ok(Prediction {
        predicted_time_s,
        actual_time_s,
        error_s: predicted_time_s - actual_time_s,
        error_pct: 100.0 * (predicted_time_s - actual_time_s) / actual_time_s,
        by,
        distance_m: course_m,
        splits,
        speed_rmse_mps: (squares / moving.len().max(1) as f64).sqrt(),
        warnings,
    })
}
