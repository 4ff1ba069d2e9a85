//! The problem the core solves: a course, a rider, the air, the rider's
//! limits and what to compute. The request layer builds it from the wire
//! document (`request`), checked; the strategies, the optimiser and the
//! plan read it.

use crate::course::Course;
use crate::physics::{Environment, Rider};
use crate::sim::{PowerProfile, WPrime};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A validated request: everything the core needs, in its own types.
#[derive(Debug, Clone)]
pub struct Problem {
    pub course: Course,
    pub rider: Rider,
    pub environment: Environment,
    pub limits: Limits,
    pub options: PlanOptions,
    pub(crate) task: Task,
}

/// What to do with the problem.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Task {
    /// Evaluate a given power plan.
    Evaluate(PowerProfile),
    /// Compute a plan by one of the strategies of docs/model.md.
    Strategy(StrategyName),
}

/// The rider's limits (docs/model.md), all checked positive and consistent.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Limits {
    pub(crate) mean_power_w: Option<f64>,
    pub(crate) work_j: Option<f64>,
    pub(crate) normalized_power_w: Option<f64>,
    pub(crate) max_power_w: Option<f64>,
    /// Lowest power of any cue (0 when not given).
    pub(crate) min_power_w: f64,
    pub peak_30s_w: Option<f64>,
    pub w_prime: Option<WPrime>,
    pub(crate) max_step_w: Option<f64>,
}

impl Limits {
    /// Whether a limit reads the work done (mean, work, 30 s and normalized
    /// power do), so that the pacing NLP carries work states.
    pub(crate) fn needs_work_states(&self) -> bool {
        self.mean_power_w.is_some() || self.work_j.is_some() || self.peak_30s_w.is_some() || self.normalized_power_w.is_some()
    }

    /// Whether CP/W′ is the only limit on the total effort: no mean, work or
    /// NP limit (a power bound or the 30 s peak limits it only locally).
    pub(crate) fn w_prime_is_the_only_budget(&self) -> bool {
        self.w_prime.is_some() && self.mean_power_w.is_none() && self.work_j.is_none() && self.normalized_power_w.is_none()
    }

    /// The floor and the ceiling on every cue's power, W (∞ without a max).
    pub fn power_bounds_w(&self) -> (f64, f64) {
        (self.min_power_w, self.max_power_w.unwrap_or(f64::INFINITY))
    }
}

/// Plan and integration options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanOptions {
    pub cue_interval_m: f64,
    /// `None`: the steady flat-road speed at the plan's mean power.
    pub(crate) start_speed_mps: Option<f64>,
    pub(crate) max_step_m: f64,
    pub(crate) include_profile: bool,
    /// Whether the plan reports its sensitivity (strategy/sensitivity.rs).
    pub(crate) sensitivity: bool,
}

impl PlanOptions {
    /// Number of cue intervals on a course of `distance_m` (the last may be shorter).
    pub fn interval_count(&self, distance_m: f64) -> usize {
        ((distance_m / self.cue_interval_m) - 1e-9).ceil().max(1.0) as usize
    }

    /// Start and end (m) of cue interval `k` (0-based) on a course of `distance_m`.
    pub(crate) fn interval_bounds_m(&self, k: usize, distance_m: f64) -> (f64, f64) {
        let end = if k + 1 == self.interval_count(distance_m) { distance_m } else { (k + 1) as f64 * self.cue_interval_m };
        (k as f64 * self.cue_interval_m, end)
    }

    /// The cue interval holding distance `s_m` on a course of `distance_m`.
    pub(crate) fn interval_index(&self, s_m: f64, distance_m: f64) -> usize {
        ((s_m / self.cue_interval_m) as usize).min(self.interval_count(distance_m) - 1)
    }

    /// Interior cue boundaries, m.
    pub fn interval_breaks_m(&self, distance_m: f64) -> Vec<f64> {
        (1..self.interval_count(distance_m)).map(|k| k as f64 * self.cue_interval_m).collect()
    }
}

/// How the powers are chosen: the optimum, a held speed, or one power.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub(crate) enum StrategyName {
    Optimal,
    SteadySpeed,
    Constant,
}
