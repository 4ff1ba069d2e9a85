//! From a validated [`Problem`] to a [`Plan`]: evaluate a given power plan,
//! or choose the powers by a strategy of docs/model.md — the two baselines
//! ([`constant`], [`steady_speed`]) and the [`optimal`] plan, which starts
//! from the faster of them.

mod baselines;
mod constant;
mod evaluate;
mod optimal;
mod search;
mod sensitivity;
mod steady_speed;

pub use constant::constant_power_w;
pub use evaluate::{evaluate, evaluate_near};
pub use sensitivity::{Change, ParameterSensitivity, Sensitivity};

use crate::plan::Plan;
use crate::problem::{Problem, StrategyName, Task};
use crate::sim::{PowerProfile, SimError};
use baselines::Baselines;
use optimal::optimal_plan;
use thiserror::Error;

/// Why no plan could be made for a valid request.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum PlanError {
    #[error(transparent)]
    Ride(#[from] SimError),
    /// The limits admit no plan; `limit` names the request field at fault.
    #[error("/limits/{limit}: {message}")]
    Infeasible { limit: &'static str, message: String },
    /// A limit the chosen strategy cannot honour yet (refused, never ignored).
    #[error("/limits/{limit}: {message}")]
    Unsupported { limit: &'static str, message: &'static str },
    /// An iteration did not settle: a numerical failure, never a plan.
    #[error("{what} did not converge; please report this request")]
    NotConverged { what: &'static str },
    /// The caller's time limit ([`crate::optimize::cancel`]) passed.
    #[error("the plan ran past its time limit")]
    Cancelled,
}

/// Computes the plan the problem asks for.
pub fn plan(problem: &Problem) -> Result<Plan, PlanError> {
    let mut plan = plan_without_sensitivity(problem)?;
    if problem.options.sensitivity {
        plan.sensitivity = sensitivity::of(problem, &plan);
    }
    Ok(plan)
}

fn plan_without_sensitivity(problem: &Problem) -> Result<Plan, PlanError> {
    match &problem.task {
        Task::Evaluate(profile) => {
            let (ride, start) = evaluate(problem, profile)?;
            Ok(Plan::new(problem, "evaluated", &ride, start))
        }
        Task::Strategy(name) => {
            check_climbable(problem)?;
            let baselines = Baselines::of(problem);
            let mut plan = match name {
                StrategyName::Constant => {
                    let constant = baselines.constant.as_ref().map_err(Clone::clone)?;
                    Plan::new(problem, "constant", &constant.ride, constant.start_speed_mps)
                }
                StrategyName::SteadySpeed => {
                    let steady = baselines.steady.as_ref().map_err(Clone::clone)?;
                    let mut plan = Plan::new(problem, "steady_speed", &steady.ride, steady.start_speed_mps);
                    plan.target_speed_mps = Some(steady.target_mps);
                    plan
                }
                StrategyName::Optimal => optimal_plan(problem, &baselines)?,
            };
            plan.baselines = baselines.compared_with(plan.predicted_time_s);
            Ok(plan)
        }
    }
}

/// Riding flat out at `max_power_w` is the fastest any plan can go up every
/// climb; if even that stalls, no plan exists — say so, and where.
fn check_climbable(problem: &Problem) -> Result<(), PlanError> {
    let Some(max_w) = problem.limits.max_power_w else { return Ok(()) };
    match evaluate(problem, &PowerProfile::constant(max_w)) {
        Err(SimError::Stall { distance_m, grade_pct, .. }) => Err(PlanError::Infeasible {
            limit: "max_power_w",
            message: format!("{max_w} W does not get the rider up the {grade_pct:.1} % gradient: the rider stalls at {distance_m:.0} m"),
        }),
        Err(e) => Err(PlanError::Ride(e)),
        Ok(_) => Ok(()),
    }
}

/// A problem from a course and limits document, with the research's rider (tests).
#[cfg(test)]
pub(crate) fn test_problem(course: &str, limits: &str) -> Problem {
    let doc = format!(
        r#"{{"rider": {{"mass_kg": 80, "cda_m2": 0.258}}, "course": {course}, "environment": {{"air_density_kg_m3": 1.22}},
                "limits": {limits}, "options": {{"strategy": "steady_speed"}}}}"#
    );
    crate::request::parse(&doc).unwrap().into_problem(&|_| Err(String::new())).unwrap()
}
