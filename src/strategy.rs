//! From a validated [`Problem`] to a [`Plan`]: evaluate a given power plan,
//! or choose the powers by a strategy of SPEC §4.

use crate::optimize::pacing::Row;
use crate::optimize::{OptimiseError, optimise};
use crate::physics::{ForceModel, RoadConditions};
use crate::plan::{Baseline, Plan};
use crate::request::{Limits, Problem, StrategyName, Task};
use crate::sim::{PowerProfile, PowerTrace, Ride, Shooter, SimError, SimOptions, road_pieces, simulate};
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
                    let (_, ride, start) = baselines.constant.as_ref().map_err(Clone::clone)?;
                    Plan::new(problem, "constant", ride, *start)
                }
                StrategyName::SteadySpeed => {
                    let (target_mps, ride, start) = baselines.steady.as_ref().map_err(Clone::clone)?;
                    let mut plan = Plan::new(problem, "steady_speed", ride, *start);
                    plan.target_speed_mps = Some(*target_mps);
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

/// The two baseline strategies of SPEC §4, worked out once per request.
struct Baselines {
    /// The constant power, its ride and start speed.
    constant: Result<(f64, Ride, f64), PlanError>,
    /// The steady-speed target, its ride and start speed.
    steady: Result<(f64, Ride, f64), PlanError>,
}

impl Baselines {
    fn of(problem: &Problem) -> Self {
        let ride = |value: f64, profile: PowerProfile| -> Result<(f64, Ride, f64), PlanError> {
            let (ride, start) = evaluate(problem, &profile)?;
            Ok((value, ride, start))
        };
        Self {
            constant: constant_power_w(problem).and_then(|p| ride(p, PowerProfile::constant(p))),
            steady: steady_speed_target_mps(problem).and_then(|v| ride(v, steady_speed_profile(problem, v))),
        }
    }

    /// Each baseline that meets the limits, with its time and what `time_s` saves on it.
    fn compared_with(&self, time_s: f64) -> Vec<Baseline> {
        [("constant", &self.constant), ("steady_speed", &self.steady)]
            .into_iter()
            .filter_map(|(strategy, found)| {
                let base = found.as_ref().ok()?.1.time_s();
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

/// The `optimal` plan (SPEC §4): SQP from the steady-speed plan (or, when
/// that breaks a limit, the constant one). Without a given start speed the
/// start is the flat steady speed at the plan's own mean power; the
/// optimiser holds it fixed and the pair is iterated to a fixed point.
fn optimal_plan(problem: &Problem, baselines: &Baselines) -> Result<Plan, PlanError> {
    power_ceiling_w(&problem.limits)?;
    let distance_m = problem.course.distance_m();
    let count = problem.options.interval_count(distance_m);
    let mut warm = match (&baselines.steady, &baselines.constant) {
        (Ok((target, ..)), _) => steady_speed_powers(problem, *target),
        (Err(_), Ok((p, ..))) => vec![*p; count],
        (Err(_), Err(constant_err)) => return Err(constant_err.clone()),
    };
    let breaks = problem.options.interval_breaks_m(distance_m);
    let shooter = Shooter::new(&problem.course, &problem.rider, &problem.environment, &breaks, &sim_options(problem, 0.0));
    // An optimum spends about what the best constant power does (all of a
    // binding mean-power limit): start from the steady speed there.
    let mut start = match (problem.options.start_speed_mps, &baselines.constant, problem.limits.mean_power_w) {
        (Some(v0), ..) => v0,
        (None, Ok((power_w, ..)), _) => flat_steady_speed_mps(problem, *power_w),
        (None, Err(_), Some(mean_w)) => flat_steady_speed_mps(problem, mean_w),
        (None, Err(_), None) => evaluate(problem, &PowerProfile::per_interval(problem.options.cue_interval_m, &warm))?.1,
    };
    for _ in 0..START_SPEED_ROUNDS {
        let optimum = optimise(&shooter, start, &problem.limits, &warm).map_err(|e| optimiser_error(problem, e))?;
        let profile = PowerProfile::per_interval(problem.options.cue_interval_m, &optimum.powers_w);
        let ride = simulate_from(problem, &profile, start)?;
        let trace = PowerTrace::from_ride(&ride);
        let next_start = flat_steady_speed_mps(problem, trace.work_j() / trace.duration_s());
        if problem.options.start_speed_mps.is_some() || (next_start - start).abs() < START_SPEED_TOLERANCE_MPS {
            let mut plan = Plan::new(problem, "optimal", &ride, start);
            plan.solver = Some(optimum.report);
            return Ok(plan);
        }
        start = next_start;
        warm = optimum.powers_w;
    }
    Err(PlanError::NotConverged { what: "the default start speed (flat steady speed at the plan's mean power)" })
}

/// The default start speed is settled once a round moves it less than this
/// (a micrometre per second changes the finish time by well under 1 µs).
const START_SPEED_TOLERANCE_MPS: f64 = 1e-6;
/// Rounds of re-optimising with an updated default start speed.
const START_SPEED_ROUNDS: usize = 20;

/// Names the limit and the place behind an optimiser failure.
fn optimiser_error(problem: &Problem, err: OptimiseError) -> PlanError {
    match err {
        OptimiseError::Start(e) => PlanError::Ride(e),
        OptimiseError::NotConverged { .. } => PlanError::NotConverged { what: "the optimiser" },
        OptimiseError::Cancelled => PlanError::Cancelled,
        OptimiseError::Infeasible { row, interval } => {
            let (start_m, end_m) = problem.options.interval_bounds_m(interval, problem.course.distance_m());
            let limit = match row {
                Row::MeanPower => "mean_power_w",
                Row::Work => "work_j",
                Row::MinPower(_) => "min_power_w",
                Row::MaxPower(_) | Row::Speed(_) | Row::Clock(_) | Row::Energy(_) => "max_power_w",
                Row::StepUp(_) | Row::StepDown(_) => "max_step_w",
                Row::Balance(_) | Row::BalanceFloor(_) | Row::Branch(_) => "w_prime_j",
                Row::PeakFrom(_) | Row::PeakTo(_) => "peak_30s_w",
                Row::NpStep(_) | Row::NormalizedPower => "normalized_power_w",
            };
            PlanError::Infeasible {
                limit,
                message: format!("cannot be met together with the other limits (first broken at {start_m:.0}–{end_m:.0} m)"),
            }
        }
    }
}

/// Steady speed (m/s) on a flat, windless road at `power_w` — the default
/// rolling-start speed ("critical speed") of SPEC §2.
pub fn flat_steady_speed_mps(problem: &Problem, power_w: f64) -> f64 {
    let model = ForceModel::new(&problem.rider, problem.environment.air_density_kg_m3);
    model.steady_speed_mps(power_w, &RoadConditions::new(0.0, problem.rider.crr, None, 0.0, 0.0))
}

/// The integration controls of a request: its step bound, 0.5 s of riding at most.
fn sim_options(problem: &Problem, start_speed_mps: f64) -> SimOptions {
    SimOptions { max_step_m: problem.options.max_step_m, max_step_s: 0.5, start_speed_mps }
}

fn simulate_from(problem: &Problem, profile: &PowerProfile, start_speed_mps: f64) -> Result<Ride, SimError> {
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
        if g1.abs() < 1e-9 {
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

/// Search ceiling for a constant power when only work or W′ bound it, W.
const CONSTANT_SEARCH_CEILING_W: f64 = 2500.0;

/// The largest constant power the limits allow (SPEC §4 `constant`).
/// Mean, normalized and peak-30-s power of a constant plan all equal the
/// power itself; work and W′ balance are monotone in it and are met by
/// regula falsi to 1e-6 W (or exactly, to 1e-12, when they bind).
pub fn constant_power_w(problem: &Problem) -> Result<f64, PlanError> {
    let l = &problem.limits;
    let direct = power_ceiling_w(&problem.limits)?;
    let needs_search = l.work_j.is_some() || l.w_prime.is_some();
    // How far a constant power oversteps the work and W′ limits (Err: stall).
    let excess = |p: f64| -> Result<f64, SimError> {
        let (ride, _) = evaluate(problem, &PowerProfile::constant(p))?;
        let trace = PowerTrace::from_ride(&ride);
        let work = l.work_j.map_or(f64::NEG_INFINITY, |w| trace.work_j() / w - 1.0);
        let balance = l.w_prime.map_or(f64::NEG_INFINITY, |wp| -trace.lowest_w_prime_balance_j(&wp) / wp.w_prime_j);
        Ok(work.max(balance))
    };
    if !needs_search {
        return Ok(direct);
    }
    let limit = if l.work_j.is_some() { "work_j" } else { "w_prime_j" };
    let hi_cap = direct.min(CONSTANT_SEARCH_CEILING_W);
    let hi_excess = match excess(hi_cap) {
        Ok(e) if e <= 0.0 && direct.is_finite() => return Ok(direct),
        Ok(e) if e <= 0.0 => {
            return Err(PlanError::Infeasible {
                limit,
                message: format!("the limits allow more than {CONSTANT_SEARCH_CEILING_W} W; give max_power_w or mean_power_w too"),
            });
        }
        Ok(e) => e,
        Err(_) => f64::INFINITY,
    };
    let lo = l.min_power_w;
    let (lo, lo_excess) = match excess(lo) {
        Ok(e) if e > 0.0 => (lo, Ok(e)),
        lo_excess => search_largest(lo, lo_excess, hi_cap, hi_excess, 1e-6, excess),
    };
    match lo_excess {
        Ok(e) if e <= 0.0 => Ok(lo),
        Ok(_) => Err(PlanError::Infeasible { limit, message: constant_shortfall(problem, lo) }),
        Err(e) => Err(PlanError::Ride(e)),
    }
}

/// Why even the floor power breaks the work or W′ limit, and where.
fn constant_shortfall(problem: &Problem, power_w: f64) -> String {
    let floor = format!("even the lowest allowed power ({power_w} W) does not meet it");
    let (Some(wp), Ok((ride, _))) = (problem.limits.w_prime, evaluate(problem, &PowerProfile::constant(power_w))) else {
        return floor;
    };
    let mut balance = wp.w_prime_j;
    for step in &ride.steps {
        balance = wp.step(balance, step.power_w, step.duration_s());
        if balance < 0.0 {
            return format!("{floor}: W′ runs out at {:.0} m", step.end_m);
        }
    }
    floor
}

/// The lowest of the limits that no plan's mean power can exceed (mean,
/// normalized, 30 s peak and max power) — an error naming `min_power_w` when
/// the floor lies above it, since every plan's mean is at least the floor.
fn power_ceiling_w(l: &Limits) -> Result<f64, PlanError> {
    let ceiling = [l.mean_power_w, l.normalized_power_w, l.peak_30s_w, l.max_power_w].into_iter().flatten().fold(f64::INFINITY, f64::min);
    if l.min_power_w > ceiling {
        return Err(PlanError::Infeasible {
            limit: "min_power_w",
            message: format!("{} W is above the {ceiling} W that the power limits allow", l.min_power_w),
        });
    }
    Ok(ceiling)
}

/// The `steady_speed` plan for `target_mps` (SPEC §4, the research's
/// heuristic): in every stretch of constant road and wind, the crank power
/// that holds the target speed there, clipped to [min_power_w, max_power_w];
/// each cue interval gets the distance-weighted mean of its stretches.
pub fn steady_speed_profile(problem: &Problem, target_mps: f64) -> PowerProfile {
    PowerProfile::per_interval(problem.options.cue_interval_m, &steady_speed_powers(problem, target_mps))
}

/// The per-interval powers of [`steady_speed_profile`].
pub fn steady_speed_powers(problem: &Problem, target_mps: f64) -> Vec<f64> {
    let model = ForceModel::new(&problem.rider, problem.environment.air_density_kg_m3);
    let distance_m = problem.course.distance_m();
    let count = problem.options.interval_count(distance_m);
    let breaks = problem.options.interval_breaks_m(distance_m);
    let (lo, hi) = (problem.limits.min_power_w, problem.limits.max_power_w.unwrap_or(f64::INFINITY));
    let mut energy = vec![0.0; count];
    for piece in road_pieces(&problem.course, &problem.rider, &problem.environment, &breaks) {
        let k = problem.options.interval_index(0.5 * (piece.start_m + piece.end_m), distance_m);
        let hold_w = model.crank_power_w(target_mps, &piece.road, 0.0).clamp(lo, hi);
        energy[k] += hold_w * (piece.end_m - piece.start_m);
    }
    energy
        .iter()
        .enumerate()
        .map(|(k, e)| {
            let (start, end) = problem.options.interval_bounds_m(k, distance_m);
            e / (end - start)
        })
        .collect()
}

/// How far a ride oversteps the limits that a plan's shape does not already
/// guarantee: the largest relative excess of mean, work, normalized and 30 s
/// power over their limits, and the W′ deficit as a fraction of W′.
/// ≤ 0 when all are kept; −∞ when there are none.
fn limit_excess(problem: &Problem, trace: &PowerTrace) -> f64 {
    worst_limit(problem, trace).1
}

/// The limit a ride's power trace oversteps most (see [`limit_excess`]) and by how much.
fn worst_limit(problem: &Problem, trace: &PowerTrace) -> (&'static str, f64) {
    let l = &problem.limits;
    // Only the figures a limit asks for: NP and the 30 s peak cost more than the ride.
    let excess = [
        ("mean_power_w", l.mean_power_w.map(|v| trace.work_j() / trace.duration_s() / v - 1.0)),
        ("work_j", l.work_j.map(|v| trace.work_j() / v - 1.0)),
        ("normalized_power_w", l.normalized_power_w.map(|v| trace.normalized_power_w() / v - 1.0)),
        ("peak_30s_w", l.peak_30s_w.map(|v| trace.max_30s_power_w() / v - 1.0)),
        ("w_prime_j", l.w_prime.map(|wp| -trace.lowest_w_prime_balance_j(&wp) / wp.w_prime_j)),
    ];
    excess.into_iter().filter_map(|(name, e)| e.map(|e| (name, e))).fold(("", f64::NEG_INFINITY), |w, c| if c.1 > w.1 { c } else { w })
}

/// Factor between successive target speeds while bracketing.
const BRACKET_STEP: f64 = 1.1;
/// Lowest and highest target speeds searched by `steady_speed`, m/s.
const STEADY_SPEED_RANGE_MPS: (f64, f64) = (1.0, 30.0);

/// The highest target speed whose `steady_speed` plan keeps the limits, to
/// 1e-9 m/s or with a binding limit met to 1e-12. The search starts from the
/// flat steady speed at the tightest power ceiling, brackets the answer in
/// steps of 10 %, then closes in by regula falsi.
pub fn steady_speed_target_mps(problem: &Problem) -> Result<f64, PlanError> {
    // Each ride's mean power seeds the next one's start-speed search.
    let last_mean = std::cell::Cell::new(f64::NAN);
    let excess = |v: f64| -> Result<f64, SimError> {
        let profile = steady_speed_profile(problem, v);
        let guess = if last_mean.get().is_finite() { last_mean.get() } else { profile.nominal_mean_w(problem.course.distance_m()) };
        let (ride, _) = evaluate_near(problem, &profile, guess)?;
        let trace = PowerTrace::from_ride(&ride);
        last_mean.set(trace.work_j() / trace.duration_s());
        Ok(limit_excess(problem, &trace))
    };
    let (floor, ceiling) = STEADY_SPEED_RANGE_MPS;
    let tightest = power_ceiling_w(&problem.limits).unwrap_or(f64::INFINITY);
    let guess = if tightest.is_finite() { flat_steady_speed_mps(problem, tightest) } else { 10.0 }.clamp(floor, ceiling);
    let fits = |e: &Result<f64, SimError>| !matches!(e, Ok(x) if *x > 0.0);
    let (mut lo, mut lo_excess) = (guess, excess(guess));
    let mut hi = guess;
    let mut hi_excess: f64;
    if fits(&lo_excess) {
        loop {
            if lo >= ceiling {
                return Ok(ceiling);
            }
            let up = (lo * BRACKET_STEP).min(ceiling);
            match excess(up) {
                Ok(e) if e > 0.0 => {
                    (hi, hi_excess) = (up, e);
                    break;
                }
                other => (lo, lo_excess) = (up, other),
            }
        }
    } else {
        hi_excess = lo_excess.clone().unwrap_or(f64::INFINITY);
        loop {
            if lo <= floor {
                let (ride, _) = evaluate(problem, &steady_speed_profile(problem, floor))?;
                let (limit, _) = worst_limit(problem, &PowerTrace::from_ride(&ride));
                return Err(PlanError::Infeasible { limit, message: format!("even holding {floor} m/s breaks it") });
            }
            let down = (lo / BRACKET_STEP).max(floor);
            let e = excess(down);
            if fits(&e) {
                (lo, lo_excess) = (down, e);
                break;
            }
            (hi, hi_excess) = (down, e.unwrap_or(f64::INFINITY));
            lo = down;
        }
    }
    let (lo, lo_excess) = search_largest(lo, lo_excess, hi, hi_excess, 1e-9, excess);
    match lo_excess {
        Ok(_) => Ok(lo),
        Err(e) => Err(PlanError::Ride(e)),
    }
}

/// Which end of the bracket the last search step moved.
#[derive(PartialEq)]
enum Moved {
    Low,
    High,
    Neither,
}

/// Finds the largest x in [lo, hi] whose limit excess (see [`limit_excess`])
/// is ≤ 0, given `lo_excess` (≤ 0, or a stall: the answer lies higher) and
/// `hi_excess` > 0. Illinois regula falsi, with bisection while the low end
/// has no value; stops when the bracket is narrower than `tolerance` or the
/// low end meets its binding limit to 1e-12. Returns the low end and its excess.
fn search_largest(
    mut lo: f64,
    mut lo_excess: Result<f64, SimError>,
    mut hi: f64,
    hi_excess: f64,
    tolerance: f64,
    excess: impl Fn(f64) -> Result<f64, SimError>,
) -> (f64, Result<f64, SimError>) {
    let mut fa = lo_excess.as_ref().ok().copied().filter(|v| v.is_finite());
    let mut fb = hi_excess;
    let mut moved = Moved::Neither;
    for _ in 0..SEARCH_STEPS {
        if hi - lo <= tolerance || matches!(lo_excess, Ok(v) if v >= -SEARCH_MET) {
            break;
        }
        let mid = 0.5 * (lo + hi);
        let x = match fa {
            Some(a) if fb.is_finite() => {
                let x = lo + (hi - lo) * a / (a - fb);
                if x > lo && x < hi { x } else { mid }
            }
            _ => mid,
        };
        match excess(x) {
            Ok(v) if v > 0.0 => {
                hi = x;
                fb = v;
                if moved == Moved::High {
                    fa = fa.map(|a| 0.5 * a);
                }
                moved = Moved::High;
            }
            Ok(v) => {
                lo = x;
                fa = Some(v).filter(|v| v.is_finite());
                lo_excess = Ok(v);
                if moved == Moved::Low {
                    fb *= 0.5;
                }
                moved = Moved::Low;
            }
            Err(e) => {
                lo = x;
                fa = None;
                lo_excess = Err(e);
                moved = Moved::Neither;
            }
        }
    }
    (lo, lo_excess)
}

/// Most steps of [`search_largest`].
const SEARCH_STEPS: usize = 200;
/// Relative excess within which a binding limit counts as met exactly.
const SEARCH_MET: f64 = 1e-12;
