//! The two baseline strategies of docs/model.md, worked out once per
//! request: the start of the optimal plan and what it is compared with.

use super::PlanError;
use super::constant::constant_power_w;
use super::evaluate::{evaluate, evaluate_near};
use super::steady_speed::{steady_speed_profile, steady_speed_search};
use crate::plan::Baseline;
use crate::problem::Problem;
use crate::sim::{PowerProfile, Ride};

/// The constant baseline: its power and its ride.
pub(super) struct ConstantBaseline {
    pub(super) power_w: f64,
    pub(super) ride: Ride,
    pub(super) start_speed_mps: f64,
}

/// The steady-speed baseline: its target speed and its ride.
pub(super) struct SteadyBaseline {
    pub(super) target_mps: f64,
    pub(super) ride: Ride,
    pub(super) start_speed_mps: f64,
}

/// The two baseline strategies, each its plan or why the limits admit none.
pub(super) struct Baselines {
    pub(super) constant: Result<ConstantBaseline, PlanError>,
    pub(super) steady: Result<SteadyBaseline, PlanError>,
}

impl Baselines {
    pub(super) fn of(problem: &Problem) -> Self {
        let constant = constant_power_w(problem).and_then(|power_w| {
            let (ride, start_speed_mps) = evaluate(problem, &PowerProfile::constant(power_w))?;
            Ok(ConstantBaseline { power_w, ride, start_speed_mps })
        });
        let steady = steady_speed_search(problem).and_then(|(target_mps, mean_w)| {
            let profile = steady_speed_profile(problem, target_mps);
            let (ride, start_speed_mps) = match mean_w {
                Some(mean_w) => evaluate_near(problem, &profile, mean_w)?,
                None => evaluate(problem, &profile)?,
            };
            Ok(SteadyBaseline { target_mps, ride, start_speed_mps })
        });
        Self { constant, steady }
    }

    /// Whether either baseline keeps the limits (so the limits are feasible).
    pub(super) fn any_feasible(&self) -> bool {
        self.constant.is_ok() || self.steady.is_ok()
    }

    /// Each baseline that meets the limits, with its time and what `time_s` saves on it.
    pub(super) fn compared_with(&self, time_s: f64) -> Vec<Baseline> {
        let rides =
            [("constant", self.constant.as_ref().ok().map(|b| &b.ride)), ("steady_speed", self.steady.as_ref().ok().map(|b| &b.ride))];
        rides
            .into_iter()
            .filter_map(|(strategy, ride)| {
                let base = ride?.time_s();
                Some(Baseline {
                    strategy,
                    predicted_time_s: base,
                    time_saved_s: base - time_s,
                    time_saved_pct: 100.0 * (base - time_s) / base,
                })
            })
            .collect()
    }
}
