//! The plan document: predicted time, summary figures, the cue
//! intervals exactly as ridden, the merged cues a rider hears, limit checks
//! and the per-step profile for plotting.

use crate::course::CourseSummary;
use crate::optimize::SolverReport;
use crate::problem::{Limits, Problem};
use crate::sim::{PowerProfile, PowerTrace, Ride, RideMetrics};
use crate::strategy::Sensitivity;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Cue targets are rounded to this many watts.
pub(crate) const CUE_ROUNDING_W: f64 = 5.0;
/// A cue is announced this far before its start, m.
pub(crate) const CUE_ANNOUNCE_AHEAD_M: f64 = 10.0;
/// Mean gradient beyond which a cue's road is "climbing"/"descending".
pub(crate) const TERRAIN_GRADE: f64 = 0.02;

/// The answer to a plan request.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct Plan {
    /// How the powers were chosen: `evaluated` (given), `constant`,
    /// `steady_speed` or `optimal`.
    #[schemars(extend("enum" = ["evaluated", "constant", "steady_speed", "optimal"]))]
    pub strategy: &'static str,
    /// Finishing time, s.
    pub predicted_time_s: f64,
    /// Speed at the start line, m/s.
    pub start_speed_mps: f64,
    /// The held target speed of a `steady_speed` plan, m/s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_speed_mps: Option<f64>,
    /// Air density the plan was computed with, kg/m³.
    pub(crate) air_density_kg_m3: f64,
    /// The baseline strategies for the same rider, course and limits, and
    /// the time this plan saves on each (strategy plans only).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub baselines: Vec<Baseline>,
    /// The ride's figures.
    pub summary: RideMetrics,
    /// The course as processed.
    pub(crate) course: CourseSummary,
    /// Each limit of the request against what the plan does.
    pub limits: Vec<LimitCheck>,
    /// One per cue interval, exactly as ridden.
    pub intervals: Vec<Interval>,
    /// What the rider hears: intervals with the same rounded target merged.
    pub(crate) cues: Vec<Cue>,
    /// Columns for plotting (absent with `include_profile: false`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) profile: Option<Profile>,
    /// How the optimiser got there (optimal plans only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub solver: Option<SolverReport>,
    /// How the time moves with CdA, mass, Crr, wind and power, the powers
    /// held (with `options.sensitivity: true`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensitivity: Option<Sensitivity>,
    /// What the user should know about this plan, in words (e.g. an
    /// optimiser that stopped short of a certified optimum).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// The powers as ridden, each from where it began: kept only when the
    /// request asks for the sensitivity, which rides them again.
    #[serde(skip)]
    #[schemars(skip)]
    pub(crate) ridden: Option<PowerProfile>,
}

/// A baseline strategy's predicted time and what the plan saves on it.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Baseline {
    #[schemars(extend("enum" = ["constant", "steady_speed"]))]
    pub strategy: &'static str,
    /// The baseline's finishing time, s.
    pub predicted_time_s: f64,
    /// Baseline time minus the plan's time, s (positive: the plan is faster).
    pub time_saved_s: f64,
    /// The saving as a percentage of the baseline time.
    pub time_saved_pct: f64,
}

/// One cue interval, exactly as ridden.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct Interval {
    /// Position in the plan, from 0.
    pub index: usize,
    /// Where the interval starts, m from the start line.
    pub(crate) start_m: f64,
    /// Where it ends, m.
    pub(crate) end_m: f64,
    /// Time-weighted mean power over the interval (the plan's power when it is per interval), W.
    pub power_w: f64,
    /// Interval length over time taken, m/s.
    pub expected_speed_mps: f64,
    /// Elapsed time at the interval's start, s.
    pub(crate) expected_elapsed_s: f64,
    /// Mean gradient of the interval's road (rise over run).
    pub(crate) grade: f64,
    /// Whether the rider brakes for a bend within the interval.
    #[serde(skip)]
    pub(crate) braking: bool,
}

/// What the rider hears and sees: consecutive intervals whose targets round
/// to the same 5 W, merged.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub(crate) struct Cue {
    /// Where the cue's target begins, m.
    pub(crate) start_m: f64,
    /// Where it ends, m.
    pub(crate) end_m: f64,
    /// Where to announce it: 10 m before `start_m` (0 for the first).
    pub(crate) announce_at_m: f64,
    /// The target rounded to 5 W, never outside the power limits.
    pub(crate) target_w: f64,
    /// Elapsed time at `start_m`, s.
    pub(crate) expected_elapsed_s: f64,
    /// A short phrase to speak, e.g. "310 watts, climbing, for 240 metres".
    pub(crate) text: String,
}

/// One limit of the request and how the plan stands against it.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct LimitCheck {
    /// The limit's member name in the request (`w_prime_balance_j`: the
    /// W′ balance of `cp_w` and `w_prime_j`, which must stay at least 0).
    #[schemars(extend("enum" = ["mean_power_w", "work_j", "normalized_power_w", "max_power_w", "min_power_w", "peak_30s_w", "max_step_w", "w_prime_balance_j"]))]
    pub limit: &'static str,
    /// The limit as requested, W or J (0 for `w_prime_balance_j`).
    pub(crate) value: f64,
    /// What the plan does: its mean, work, NP, highest or lowest power,
    /// highest 30 s mean, largest step or lowest W′ balance.
    pub actual: f64,
    /// Whether the plan keeps the limit.
    pub satisfied: bool,
}

/// Columns at every integration step end (plus the start), for plotting.
#[derive(Debug, Clone, Default, Serialize, JsonSchema)]
pub(crate) struct Profile {
    /// Distance of each row, m.
    pub(crate) distance_m: Vec<f64>,
    pub(crate) elevation_m: Vec<f64>,
    pub(crate) gradient: Vec<f64>,
    /// Power the rider holds over the step ending at each row, W.
    pub(crate) power_w: Vec<f64>,
    pub(crate) speed_mps: Vec<f64>,
    pub(crate) elapsed_s: Vec<f64>,
    /// W′ balance at each row, J (with CP and W′).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) w_prime_balance_j: Option<Vec<f64>>,
}

impl Plan {
    /// Assembles the plan for a simulated `ride` of `problem`.
    pub fn new(problem: &Problem, strategy: &'static str, ride: &Ride, start_speed_mps: f64) -> Self {
        let trace = PowerTrace::from_ride(ride);
        let wp = problem.limits.w_prime.as_ref();
        let summary = RideMetrics::of(ride, &trace, wp);
        let intervals = intervals(problem, ride);
        let cues = cues(&intervals, &problem.limits);
        let limits = limit_checks(&problem.limits, &summary, ride, &intervals);
        let profile = problem.options.include_profile.then(|| profile(problem, ride));
        Self {
            strategy,
            predicted_time_s: summary.time_s,
            start_speed_mps,
            target_speed_mps: None,
            air_density_kg_m3: problem.environment.air_density_kg_m3,
            baselines: Vec::new(),
            summary,
            course: problem.course.summary().clone(),
            limits,
            intervals,
            cues,
            profile,
            solver: None,
            sensitivity: None,
            warnings: course_warnings(problem),
            ridden: problem.options.sensitivity.then(|| ridden_powers(ride)),
        }
    }
}

/// The ride's powers by distance: each step's power from its start, runs
/// of equal powers merged.
fn ridden_powers(ride: &Ride) -> PowerProfile {
    let mut pieces: Vec<(f64, f64)> = Vec::new();
    for step in &ride.steps {
        if pieces.last().is_none_or(|&(_, w)| w != step.power_w) {
            pieces.push((step.start_m, step.power_w));
        }
    }
    if pieces.is_empty() {
        pieces.push((0.0, 0.0));
    }
    pieces[0].0 = 0.0;
    PowerProfile::ByDistance(pieces)
}

/// What the user should know about the course the plan rides.
fn course_warnings(problem: &Problem) -> Vec<String> {
    let filled = problem.course.summary().filled_elevation_points;
    match filled {
        0 => Vec::new(),
        1 => vec!["1 course point had no elevation; it was filled in from its neighbours".to_owned()],
        n => vec![format!("{n} course points had no elevation; they were filled in from their neighbours")],
    }
}

fn intervals(problem: &Problem, ride: &Ride) -> Vec<Interval> {
    let distance_m = problem.course.distance_m();
    let count = problem.options.interval_count(distance_m);
    let mut out: Vec<Interval> = (0..count)
        .map(|k| {
            let (start_m, end_m) = problem.options.interval_bounds_m(k, distance_m);
            Interval {
                index: k,
                start_m,
                end_m,
                power_w: 0.0,
                expected_speed_mps: 0.0,
                expected_elapsed_s: 0.0,
                grade: 0.0,
                braking: false,
            }
        })
        .collect();
    // Steps never cross a cue boundary, so each belongs to one interval.
    let mut work = vec![0.0; count];
    let mut time = vec![0.0; count];
    let mut rise = vec![0.0; count];
    for step in &ride.steps {
        let k = problem.options.interval_index((step.start_m + step.end_m) * 0.5, distance_m);
        work[k] += step.power_w * step.duration_s();
        time[k] += step.duration_s();
        rise[k] += step.grade * (step.end_m - step.start_m);
        out[k].braking |= step.braking;
    }
    for (k, iv) in out.iter_mut().enumerate() {
        iv.power_w = if time[k] > 0.0 { work[k] / time[k] } else { 0.0 };
        iv.expected_speed_mps = (iv.end_m - iv.start_m) / time[k];
        iv.expected_elapsed_s = ride.elapsed_at_m(iv.start_m);
        iv.grade = rise[k] / (iv.end_m - iv.start_m);
    }
    out
}

fn round_to(value: f64, step: f64) -> f64 {
    (value / step).round() * step
}

/// The target a rider is told for a power: the nearest 5 W, kept within
/// the request's power bounds (a 171 W floor is announced as 171 W, not 170 W).
fn cue_target_w(power_w: f64, limits: &Limits) -> f64 {
    let (floor_w, ceiling_w) = limits.power_bounds_w();
    round_to(power_w, CUE_ROUNDING_W).clamp(floor_w, ceiling_w)
}

fn cues(intervals: &[Interval], limits: &Limits) -> Vec<Cue> {
    let mut out: Vec<Cue> = Vec::new();
    let mut group: Vec<&Interval> = Vec::new();
    let flush = |group: &mut Vec<&Interval>, out: &mut Vec<Cue>| {
        let (Some(first), Some(last)) = (group.first(), group.last()) else { return };
        let (start_m, end_m) = (first.start_m, last.end_m);
        let target_w = cue_target_w(first.power_w, limits);
        let rise: f64 = group.iter().map(|i| i.grade * (i.end_m - i.start_m)).sum();
        let grade = rise / (end_m - start_m);
        let braking = group.iter().any(|i| i.braking);
        let terrain = if grade > TERRAIN_GRADE {
            "climbing"
        } else if grade < -TERRAIN_GRADE {
            "descending"
        } else {
            "flat"
        };
        let turn = if braking { ", turn ahead" } else { "" };
        let metres = round_to(end_m - start_m, 10.0).max(10.0);
        out.push(Cue {
            start_m,
            end_m,
            announce_at_m: (start_m - CUE_ANNOUNCE_AHEAD_M).max(0.0),
            target_w,
            expected_elapsed_s: first.expected_elapsed_s,
            text: format!("{target_w:.0} watts, {terrain}{turn}, for {metres:.0} metres"),
        });
        group.clear();
    };
    for iv in intervals {
        if group.first().is_some_and(|g| cue_target_w(g.power_w, limits) != cue_target_w(iv.power_w, limits)) {
            flush(&mut group, &mut out);
        }
        group.push(iv);
    }
    flush(&mut group, &mut out);
    out
}

/// Relative slack when judging a limit met (floating point, not physics).
const LIMIT_TOLERANCE: f64 = 1e-9;

fn limit_checks(limits: &Limits, summary: &RideMetrics, ride: &Ride, intervals: &[Interval]) -> Vec<LimitCheck> {
    let mut out = Vec::new();
    let mut at_most = |limit: &'static str, value: Option<f64>, actual: f64| {
        if let Some(value) = value {
            out.push(LimitCheck { limit, value, actual, satisfied: actual <= value * (1.0 + LIMIT_TOLERANCE) + LIMIT_TOLERANCE });
        }
    };
    at_most("mean_power_w", limits.mean_power_w, summary.mean_power_w);
    at_most("work_j", limits.work_j, summary.work_j);
    at_most("normalized_power_w", limits.normalized_power_w, summary.normalized_power_w);
    at_most("max_power_w", limits.max_power_w, summary.max_power_w);
    at_most("peak_30s_w", limits.peak_30s_w, summary.max_30s_power_w);
    let largest_step = intervals.windows(2).map(|w| (w[1].power_w - w[0].power_w).abs()).fold(0.0, f64::max);
    at_most("max_step_w", limits.max_step_w, largest_step);
    if limits.min_power_w > 0.0 {
        let lowest = ride.steps.iter().filter(|s| s.duration_s() > 0.0).map(|s| s.power_w).fold(f64::INFINITY, f64::min);
        out.push(LimitCheck {
            limit: "min_power_w",
            value: limits.min_power_w,
            actual: lowest,
            satisfied: lowest >= limits.min_power_w * (1.0 - LIMIT_TOLERANCE),
        });
    }
    if let (Some(_), Some(min_balance)) = (limits.w_prime, summary.min_w_prime_balance_j) {
        out.push(LimitCheck { limit: "w_prime_balance_j", value: 0.0, actual: min_balance, satisfied: min_balance >= -1e-6 });
    }
    out
}

fn profile(problem: &Problem, ride: &Ride) -> Profile {
    let n = ride.steps.len() + 1;
    let mut p = Profile {
        distance_m: Vec::with_capacity(n),
        elevation_m: Vec::with_capacity(n),
        gradient: Vec::with_capacity(n),
        power_w: Vec::with_capacity(n),
        speed_mps: Vec::with_capacity(n),
        elapsed_s: Vec::with_capacity(n),
        w_prime_balance_j: None,
    };
    if let Some(first) = ride.steps.first() {
        let start_elevation = problem.course.sections().first().map_or(0.0, |s| s.start_elevation_m);
        p.distance_m.push(0.0);
        p.elevation_m.push(start_elevation);
        p.gradient.push(first.grade);
        p.power_w.push(first.power_w);
        p.speed_mps.push(first.start_speed_mps);
        p.elapsed_s.push(0.0);
    }
    for s in &ride.steps {
        p.distance_m.push(s.end_m);
        p.elevation_m.push(s.end_elevation_m);
        p.gradient.push(s.grade);
        p.power_w.push(s.power_w);
        p.speed_mps.push(s.end_speed_mps);
        p.elapsed_s.push(s.end_s);
    }
    if let Some(wp) = &problem.limits.w_prime {
        // One balance per step boundary, steps of zero duration carrying the previous value.
        let mut balance = wp.w_prime_j;
        let mut col = Vec::with_capacity(n);
        col.push(balance);
        for s in &ride.steps {
            balance = wp.step(balance, s.power_w, s.duration_s());
            col.push(balance);
        }
        p.w_prime_balance_j = Some(col);
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iv(index: usize, power_w: f64, grade: f64, braking: bool) -> Interval {
        let start_m = index as f64 * 80.0;
        Interval {
            index,
            start_m,
            end_m: start_m + 80.0,
            power_w,
            expected_speed_mps: 10.0,
            expected_elapsed_s: index as f64 * 8.0,
            grade,
            braking,
        }
    }

    #[test]
    fn intervals_rounding_to_the_same_5_w_merge_into_one_cue() {
        let cues =
            cues(&[iv(0, 301.0, 0.05, false), iv(1, 298.0, 0.05, false), iv(2, 302.4, 0.04, false), iv(3, 250.0, -0.05, true)], &open());
        assert_eq!(cues.len(), 2);
        assert_eq!((cues[0].start_m, cues[0].end_m, cues[0].target_w), (0.0, 240.0, 300.0));
        assert_eq!(cues[0].text, "300 watts, climbing, for 240 metres");
        assert_eq!((cues[1].announce_at_m, cues[1].expected_elapsed_s), (230.0, 24.0));
        assert_eq!(cues[1].text, "250 watts, descending, turn ahead, for 80 metres");
    }

    /// Limits with no bounds but the default floor of 0 W.
    fn open() -> Limits {
        Limits {
            mean_power_w: Some(250.0),
            work_j: None,
            normalized_power_w: None,
            max_power_w: None,
            min_power_w: 0.0,
            peak_30s_w: None,
            w_prime: None,
            max_step_w: None,
        }
    }

    /// A rounded target never leaves the power bounds: a 171 W floor and a
    /// 333 W ceiling are announced as themselves.
    #[test]
    fn cue_targets_stay_within_the_power_bounds() {
        let bounded = Limits { min_power_w: 171.0, max_power_w: Some(333.0), ..open() };
        let cues = cues(&[iv(0, 171.0, 0.0, false), iv(1, 333.0, 0.0, false), iv(2, 251.0, 0.0, false)], &bounded);
        let targets: Vec<f64> = cues.iter().map(|c| c.target_w).collect();
        assert_eq!(targets, vec![171.0, 333.0, 250.0]);
        assert_eq!(cues[0].text, "171 watts, flat, for 80 metres");
    }

    #[test]
    fn the_first_cue_is_announced_at_the_start_line() {
        let cues = cues(&[iv(0, 200.0, 0.0, false)], &open());
        assert_eq!(cues[0].announce_at_m, 0.0);
        assert_eq!(cues[0].text, "200 watts, flat, for 80 metres");
    }
}
