//! A plan's sensitivity (docs/model.md "Sensitivity"): how its finishing
//! time moves with CdA, mass, Crr, wind speed, wind direction and power,
//! its powers held where they are ridden and its start speed held — the
//! exact derivative ([`crate::sim::sensitivity`]) and the time ridden again
//! at set changes of each.

use super::evaluate::sim_options;
use crate::physics::DragModel;
use crate::plan::Plan;
use crate::problem::Problem;
use crate::sim::sensitivity::{Parameter, moved, time_gradient};
use crate::sim::simulate;
use schemars::JsonSchema;
use serde::Serialize;

/// How the plan's time moves with each parameter.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct Sensitivity {
    /// The plan ridden again with its powers held where they were ridden, s
    /// (the plan's own time, to rounding).
    pub base_time_s: f64,
    pub parameters: Vec<ParameterSensitivity>,
}

/// One parameter's effect on the time.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct ParameterSensitivity {
    #[schemars(extend("enum" = ["cda_m2", "mass_kg", "crr", "wind_speed_mps", "wind_from_deg", "power_w"]))]
    pub parameter: &'static str,
    /// The parameter's value in the plan (power: the plan's mean power);
    /// null for a yaw table of CdA, or a wind that changes along the course.
    pub base: Option<f64>,
    /// The time's change for a 1 % increase of the parameter (every CdA,
    /// Crr, wind speed or power of the plan 1 % higher; `wind_from_deg`:
    /// every wind turned 1° clockwise), s: the exact derivative × 1 %.
    pub per_percent_s: f64,
    /// The same, as a percentage of the base time.
    pub per_percent_pct: f64,
    /// The time ridden again at set changes of the parameter.
    pub changes: Vec<Change>,
}

/// The plan ridden again with one parameter changed.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct Change {
    /// The change: a percentage of the parameter (`wind_from_deg`: degrees clockwise).
    pub change: f64,
    /// The parameter's value there (null where `base` is).
    pub value: Option<f64>,
    /// The finishing time, s; null when the rider stalls.
    pub time_s: Option<f64>,
    /// time_s − base_time_s, s.
    pub delta_s: Option<f64>,
    /// The same, as a percentage of the base time.
    pub delta_pct: Option<f64>,
}

/// The changes ridden for each parameter: CdA ±10 and ±20 %, mass ±5 and
/// ±10 % (as the study tabulated them), Crr and wind speed ±10 %, the wind
/// turned ±10°, power ±1 %.
fn changes_of(parameter: Parameter) -> &'static [f64] {
    match parameter {
        Parameter::CdaScale => &[-20.0, -10.0, 10.0, 20.0],
        Parameter::MassKg => &[-10.0, -5.0, 5.0, 10.0],
        Parameter::CrrScale | Parameter::WindScale | Parameter::WindRotationRad => &[-10.0, 10.0],
        Parameter::PowerScale => &[-1.0, 1.0],
    }
}

fn name_of(parameter: Parameter) -> &'static str {
    match parameter {
        Parameter::CdaScale => "cda_m2",
        Parameter::MassKg => "mass_kg",
        Parameter::CrrScale => "crr",
        Parameter::WindScale => "wind_speed_mps",
        Parameter::WindRotationRad => "wind_from_deg",
        Parameter::PowerScale => "power_w",
    }
}

/// The sensitivity of `plan`, a plan of `problem`; `None` when the plan
/// kept no powers (the request did not ask) or they cannot be ridden again
/// (they were: this does not happen).
pub(crate) fn of(problem: &Problem, plan: &Plan) -> Option<Sensitivity> {
    let ridden = plan.ridden.as_ref()?;
    let course = &problem.course;
    let breaks = problem.options.interval_breaks_m(course.distance_m());
    let options = sim_options(problem, plan.start_speed_mps);
    let env = &problem.environment;
    let rider = &problem.rider;
    let ride = simulate(course, rider, env, ridden, &breaks, &options).ok()?;
    let base_time_s = ride.time_s();
    let gradient = time_gradient(course, rider, env, ridden, &breaks, &ride);
    let windy = !env.wind.is_calm() && course.has_headings();
    let wind = env.wind.as_constant();
    let mut parameters = Vec::new();
    for (i, &parameter) in Parameter::ALL.iter().enumerate() {
        let is_wind = matches!(parameter, Parameter::WindScale | Parameter::WindRotationRad);
        if is_wind && !windy {
            continue;
        }
        let base = match parameter {
            Parameter::CdaScale => match rider.drag {
                DragModel::Constant { cda_m2 } => Some(cda_m2),
                DragModel::YawTable { .. } => None,
            },
            Parameter::MassKg => Some(rider.mass_kg),
            Parameter::CrrScale => Some(rider.crr),
            Parameter::WindScale => wind.map(|w| w.0),
            Parameter::WindRotationRad => wind.map(|w| w.1),
            Parameter::PowerScale => Some(plan.summary.mean_power_w),
        };
        let per_percent_s = match parameter {
            Parameter::MassKg => gradient[i] * rider.mass_kg * 0.01,
            Parameter::WindRotationRad => gradient[i] * 1f64.to_radians(),
            _ => gradient[i] * 0.01,
        };
        let changes = changes_of(parameter)
            .iter()
            .map(|&change| {
                let factor = 1.0 + change / 100.0;
                let (by, value) = match parameter {
                    Parameter::MassKg => (rider.mass_kg * change / 100.0, Some(rider.mass_kg * factor)),
                    Parameter::CrrScale => (change / 100.0, Some(rider.crr * factor)),
                    Parameter::WindRotationRad => (change.to_radians(), base.map(|b| (b + change).rem_euclid(360.0))),
                    _ => (change / 100.0, base.map(|b| b * factor)),
                };
                let m = moved(parameter, by, course, rider, env, ridden);
                let time_s = simulate(m.course.as_ref().unwrap_or(course), &m.rider, &m.env, &m.power, &breaks, &options)
                    .ok()
                    .map(|ride| ride.time_s());
                Change {
                    change,
                    value,
                    time_s,
                    delta_s: time_s.map(|t| t - base_time_s),
                    delta_pct: time_s.map(|t| 100.0 * (t - base_time_s) / base_time_s),
                }
            })
            .collect();
        parameters.push(ParameterSensitivity {
            parameter: name_of(parameter),
            base,
            per_percent_s,
            per_percent_pct: 100.0 * per_percent_s / base_time_s,
            changes,
        });
    }
    Some(Sensitivity { base_time_s, parameters })
}
