//! From a validated [`Problem`] to a [`Plan`]: evaluate a given power plan,
//! or choose the powers by a strategy of SPEC §4.

use crate::physics::{ForceModel, RoadConditions};
use crate::plan::Plan;
use crate::request::{Problem, StrategyName, Task};
use crate::sim::{PowerProfile, PowerTrace, Ride, RideMetrics, SimError, SimOptions, road_pieces, simulate};
use thiserror::Error;

/// Why no plan could be made for a valid request.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum PlanError {
    #[error(transparent)]
    Ride(#[from] SimError),
    /// The limits admit no plan; `limit` names the request field at fault.
    #[error("/limits/{limit}: {message}")]
    Infeasible { limit: &'static str, message: String },
    #[error(
        "/options/strategy: the {0} strategy is not available in this version; use \"constant\" or \"steady_speed\", or give a power plan"
    )]
    NotAvailable(&'static str),
}

/// Computes the plan the problem asks for.
pub fn plan(problem: &Problem) -> Result<Plan, PlanError> {
    match &problem.task {
        Task::Evaluate(profile) => {
            let (ride, start) = evaluate(problem, profile)?;
            Ok(Plan::new(problem, "evaluated", &ride, start))
        }
        Task::Strategy(StrategyName::Constant) => {
            let power_w = constant_power_w(problem)?;
            let (ride, start) = evaluate(problem, &PowerProfile::constant(power_w))?;
            Ok(Plan::new(problem, "constant", &ride, start))
        }
        Task::Strategy(StrategyName::SteadySpeed) => {
            let target_mps = steady_speed_target_mps(problem)?;
            let profile = steady_speed_profile(problem, target_mps);
            let (ride, start) = evaluate(problem, &profile)?;
            let mut plan = Plan::new(problem, "steady_speed", &ride, start);
            plan.target_speed_mps = Some(target_mps);
            Ok(plan)
        }
        Task::Strategy(StrategyName::Optimal) => Err(PlanError::NotAvailable("optimal")),
    }
}

/// Steady speed (m/s) on a flat, windless road at `power_w` — the default
/// rolling-start speed ("critical speed") of SPEC §2.
pub fn flat_steady_speed_mps(problem: &Problem, power_w: f64) -> f64 {
    let model = ForceModel::new(&problem.rider, problem.environment.air_density_kg_m3);
    model.steady_speed_mps(power_w, &RoadConditions::new(0.0, problem.rider.crr, None, 0.0, 0.0))
}

fn simulate_from(problem: &Problem, profile: &PowerProfile, start_speed_mps: f64) -> Result<Ride, SimError> {
    let options = SimOptions { max_step_m: problem.options.max_step_m, max_step_s: 0.5, start_speed_mps };
    let breaks = problem.options.interval_breaks_m(problem.course.distance_m());
    simulate(&problem.course, &problem.rider, &problem.environment, profile, &breaks, &options)
}

/// Simulates `profile` and returns the ride with the start speed used. With
/// no start speed given, the start is the flat steady speed at the ride's
/// own time-weighted mean power, found by fixed-point iteration.
pub fn evaluate(problem: &Problem, profile: &PowerProfile) -> Result<(Ride, f64), SimError> {
    if let Some(v0) = problem.options.start_speed_mps {
        return Ok((simulate_from(problem, profile, v0)?, v0));
    }
    if let PowerProfile::ByDistance(p) = profile {
        if p.len() == 1 {
            let v0 = flat_steady_speed_mps(problem, p[0].1);
            return Ok((simulate_from(problem, profile, v0)?, v0));
        }
    }
    let mut mean_w = profile.nominal_mean_w(problem.course.distance_m());
    let mut v0 = flat_steady_speed_mps(problem, mean_w);
    let mut ride = simulate_from(problem, profile, v0)?;
    for _ in 0..30 {
        let trace = PowerTrace::from_ride(&ride);
        let next_mean = trace.work_j() / trace.duration_s();
        if (next_mean - mean_w).abs() < 1e-9 {
            break;
        }
        mean_w = next_mean;
        v0 = flat_steady_speed_mps(problem, mean_w);
        ride = simulate_from(problem, profile, v0)?;
    }
    Ok((ride, v0))
}

/// Search ceiling for a constant power when only work or W′ bound it, W.
const CONSTANT_SEARCH_CEILING_W: f64 = 2500.0;

/// The largest constant power the limits allow (SPEC §4 `constant`).
/// Mean, normalized and peak-30-s power of a constant plan all equal the
/// power itself; work and W′ balance are monotone in it and are met by
/// bisection to 1e-6 W.
pub fn constant_power_w(problem: &Problem) -> Result<f64, PlanError> {
    let l = &problem.limits;
    let direct = [l.mean_power_w, l.normalized_power_w, l.peak_30s_w, l.max_power_w].into_iter().flatten().fold(f64::INFINITY, f64::min);
    if l.min_power_w > direct {
        return Err(PlanError::Infeasible {
            limit: "min_power_w",
            message: format!("{} W is above the {direct} W that the power limits allow", l.min_power_w),
        });
    }
    let needs_search = l.work_j.is_some() || l.w_prime.is_some();
    // Whether a constant power meets the work and W′ limits (Err: stall).
    let fits = |p: f64| -> Result<bool, SimError> {
        let (ride, _) = evaluate(problem, &PowerProfile::constant(p))?;
        let trace = PowerTrace::from_ride(&ride);
        let work_ok = l.work_j.is_none_or(|w| trace.work_j() <= w);
        let wp_ok = l.w_prime.is_none_or(|wp| trace.w_prime_balance_j(&wp).into_iter().all(|b| b >= 0.0));
        Ok(work_ok && wp_ok)
    };
    if !needs_search {
        return Ok(direct);
    }
    let hi_cap = direct.min(CONSTANT_SEARCH_CEILING_W);
    match fits(hi_cap) {
        Ok(true) if direct.is_finite() => return Ok(direct),
        Ok(true) => {
            return Err(PlanError::Infeasible {
                limit: if l.work_j.is_some() { "work_j" } else { "w_prime_j" },
                message: format!("the limits allow more than {CONSTANT_SEARCH_CEILING_W} W; give max_power_w or mean_power_w too"),
            });
        }
        _ => {}
    }
    let lo = l.min_power_w;
    let (lo, lo_fits) = match fits(lo) {
        Ok(false) => (lo, Ok(false)),
        lo_fits => bisect_largest(lo, hi_cap, lo_fits, 1e-6, fits),
    };
    match lo_fits {
        Ok(true) => Ok(lo),
        Ok(false) => Err(PlanError::Infeasible {
            limit: if l.work_j.is_some() { "work_j" } else { "w_prime_j" },
            message: format!("even the lowest allowed power ({} W) does not meet it", l.min_power_w),
        }),
        Err(e) => Err(PlanError::Ride(e)),
    }
}

/// The `steady_speed` plan for `target_mps` (SPEC §4, the research's
/// heuristic): in every stretch of constant road and wind, the crank power
/// that holds the target speed there, clipped to [min_power_w, max_power_w];
/// each cue interval gets the distance-weighted mean of its stretches.
pub fn steady_speed_profile(problem: &Problem, target_mps: f64) -> PowerProfile {
    let model = ForceModel::new(&problem.rider, problem.environment.air_density_kg_m3);
    let distance_m = problem.course.distance_m();
    let width = problem.options.cue_interval_m;
    let count = problem.options.interval_count(distance_m);
    let breaks = problem.options.interval_breaks_m(distance_m);
    let (lo, hi) = (problem.limits.min_power_w, problem.limits.max_power_w.unwrap_or(f64::INFINITY));
    let mut energy = vec![0.0; count];
    for piece in road_pieces(&problem.course, &problem.rider, &problem.environment, &breaks) {
        let k = problem.options.interval_index(0.5 * (piece.start_m + piece.end_m), distance_m);
        let hold_w = model.crank_power_w(target_mps, &piece.road, 0.0).clamp(lo, hi);
        energy[k] += hold_w * (piece.end_m - piece.start_m);
    }
    let powers: Vec<f64> = energy
        .iter()
        .enumerate()
        .map(|(k, e)| {
            let (start, end) = problem.options.interval_bounds_m(k, distance_m);
            e / (end - start)
        })
        .collect();
    PowerProfile::per_interval(width, &powers)
}

/// Whether a ride keeps the limits that a plan's shape does not already
/// guarantee: mean, work, normalized and 30 s power, and W′ balance.
fn keeps_limits(problem: &Problem, ride: &Ride) -> bool {
    let l = &problem.limits;
    let m = RideMetrics::of(ride, &PowerTrace::from_ride(ride), l.w_prime.as_ref());
    l.mean_power_w.is_none_or(|v| m.mean_power_w <= v)
        && l.work_j.is_none_or(|v| m.work_j <= v)
        && l.normalized_power_w.is_none_or(|v| m.normalized_power_w <= v)
        && l.peak_30s_w.is_none_or(|v| m.max_30s_power_w <= v)
        && m.min_w_prime_balance_j.is_none_or(|b| b >= 0.0)
}

/// Lowest and highest target speeds searched by `steady_speed`, m/s.
const STEADY_SPEED_RANGE_MPS: (f64, f64) = (1.0, 30.0);

/// The highest target speed whose `steady_speed` plan keeps the limits,
/// by bisection to 1e-9 m/s (so a binding mean-power limit is met exactly).
pub fn steady_speed_target_mps(problem: &Problem) -> Result<f64, PlanError> {
    let fits = |v: f64| -> Result<bool, SimError> {
        let (ride, _) = evaluate(problem, &steady_speed_profile(problem, v))?;
        Ok(keeps_limits(problem, &ride))
    };
    let (lo, hi) = STEADY_SPEED_RANGE_MPS;
    if matches!(fits(hi), Ok(true)) {
        return Ok(hi);
    }
    let lo_fits = fits(lo);
    if matches!(lo_fits, Ok(false)) {
        return Err(PlanError::Infeasible { limit: "mean_power_w", message: format!("even a target of {lo} m/s breaks the limits") });
    }
    let (lo, lo_fits) = bisect_largest(lo, hi, lo_fits, 1e-9, fits);
    match lo_fits {
        Ok(_) => Ok(lo),
        Err(e) => Err(PlanError::Ride(e)),
    }
}

/// Bisects [lo, hi] down to `tolerance` for the largest value that fits.
/// Below the answer `fits` says `Ok(true)` or fails with a stall (which only
/// says the answer, if any, lies higher); above it, `Ok(false)`. `lo_fits` is
/// what `fits(lo)` said and must not be `Ok(false)`. Returns the final lower
/// end and what `fits` said there.
fn bisect_largest(
    mut lo: f64,
    mut hi: f64,
    mut lo_fits: Result<bool, SimError>,
    tolerance: f64,
    fits: impl Fn(f64) -> Result<bool, SimError>,
) -> (f64, Result<bool, SimError>) {
    while hi - lo > tolerance {
        let mid = 0.5 * (lo + hi);
        match fits(mid) {
            Ok(false) => hi = mid,
            other => {
                lo = mid;
                lo_fits = other;
            }
        }
    }
    (lo, lo_fits)
}
