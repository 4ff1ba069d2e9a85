//! Riding a given power plan: the simulation at the request's step bound,
//! from the given start speed or the default one, a fixed point.

use crate::physics::ForceModel;
use crate::problem::Problem;
use crate::sim::{PowerProfile, PowerTrace, Ride, SimError, SimOptions, simulate};

/// Steady speed (m/s) on a flat, windless road at `power_w` — the default
/// rolling-start speed ("critical speed") of docs/model.md.
pub(crate) fn flat_steady_speed_mps(problem: &Problem, power_w: f64) -> f64 {
    ForceModel::new(&problem.rider, problem.environment.air_density_kg_m3).flat_steady_speed_mps(power_w, problem.rider.crr)
}

/// The integration controls of a request: its step bound, 0.5 s of riding at most.
pub(super) fn sim_options(problem: &Problem, start_speed_mps: f64) -> SimOptions {
    SimOptions { max_step_m: problem.options.max_step_m, ..SimOptions::with_start_speed(start_speed_mps) }
}

pub(super) fn simulate_from(problem: &Problem, profile: &PowerProfile, start_speed_mps: f64) -> Result<Ride, SimError> {
    let breaks = problem.options.interval_breaks_m(problem.course.distance_m());
    simulate(&problem.course, &problem.rider, &problem.environment, profile, &breaks, &sim_options(problem, start_speed_mps))
}

/// Simulates `profile` and returns the ride with the start speed used. With
/// no start speed given, the start is the flat steady speed at the ride's
/// own time-weighted mean power, a fixed point found by secant iteration.
pub fn evaluate(problem: &Problem, profile: &PowerProfile) -> Result<(Ride, f64), SimError> {
    evaluate_near(problem, profile, profile.nominal_mean_w(problem.course.distance_m()))
}

/// [`evaluate`], with the fixed-point search for the default start speed
/// begun from the mean power `mean_guess_w`.
pub fn evaluate_near(problem: &Problem, profile: &PowerProfile, mean_guess_w: f64) -> Result<(Ride, f64), SimError> {
    evaluate_within(problem, profile, mean_guess_w, START_FIXED_POINT_W)
}

/// [`evaluate_near`], with the default start speed's fixed point met to
/// `tolerance_w` in the ride's mean power.
pub(super) fn evaluate_within(
    problem: &Problem,
    profile: &PowerProfile,
    mean_guess_w: f64,
    tolerance_w: f64,
) -> Result<(Ride, f64), SimError> {
    if let Some(v0) = problem.options.start_speed_mps {
        return Ok((simulate_from(problem, profile, v0)?, v0));
    }
    if let PowerProfile::ByDistance(p) = profile {
        if p.len() == 1 {
            let v0 = flat_steady_speed_mps(problem, p[0].1);
            return Ok((simulate_from(problem, profile, v0)?, v0));
        }
    }
    // g(m) = (mean power of the ride started at the steady speed for m) − m.
    let ride_for = |mean_w: f64| -> Result<(f64, Ride, f64), SimError> {
        let v0 = flat_steady_speed_mps(problem, mean_w);
        let ride = simulate_from(problem, profile, v0)?;
        let trace = PowerTrace::from_ride(&ride);
        Ok((trace.work_j() / trace.duration_s() - mean_w, ride, v0))
    };
    let (mut m0, mut m1) = (mean_guess_w, mean_guess_w);
    let (mut g0, mut ride, mut v0) = ride_for(m1)?;
    let mut g1 = g0;
    for round in 0..START_FIXED_POINT_ROUNDS {
        if g1.abs() < tolerance_w {
            break;
        }
        // A plain fixed-point step first, then secant steps.
        let next = if round == 0 || (g1 - g0).abs() < 1e-15 { m1 + g1 } else { m1 - g1 * (m1 - m0) / (g1 - g0) };
        (m0, g0) = (m1, g1);
        m1 = next;
        (g1, ride, v0) = ride_for(m1)?;
    }
    Ok((ride, v0))
}

/// Most rides spent finding the default start speed.
const START_FIXED_POINT_ROUNDS: usize = 30;
/// The default start speed's fixed point is met to this in mean power, W.
const START_FIXED_POINT_W: f64 = 1e-9;
