//! From a validated [`Problem`] to a [`Plan`]: evaluate a given power plan,
//! or choose the powers by a strategy of docs/model.md.

use crate::optimize::pacing::Row;
use crate::optimize::{OptimiseError, Resume, SolverReport, Start, StartSpeed, Termination, Unfinished, optimise};
use crate::physics::{ForceModel, RoadConditions, WindVector};
use crate::plan::{Baseline, Plan};
use crate::problem::{Limits, Problem, StrategyName, Task};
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

/// The two baseline strategies of docs/model.md, worked out once per request.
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
            steady: steady_speed_search(problem).and_then(|(v, mean_w)| {
                let profile = steady_speed_profile(problem, v);
                match mean_w {
                    Some(mean_w) => {
                        let (ride, start) = evaluate_near(problem, &profile, mean_w)?;
                        Ok((v, ride, start))
                    }
                    None => ride(v, profile),
                }
            }),
        }
    }

    /// Whether either baseline keeps the limits (so the limits are feasible).
    fn any_feasible(&self) -> bool {
        self.constant.is_ok() || self.steady.is_ok()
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

/// The `optimal` plan (docs/model.md): SQP from the faster baseline plan, its W′
/// branches seeded by the steady-speed plan. Without a given start speed
/// the start is the flat steady speed at the plan's own mean power, a fixed
/// point: the optimiser settles it as far as it can ([`StartSpeed`]), and
/// optimises again from a corrected start until a round moves it by less
/// than `START_SPEED_TOLERANCE_MPS`.
fn optimal_plan(problem: &Problem, baselines: &Baselines) -> Result<Plan, PlanError> {
    power_ceiling_w(&problem.limits)?;
    let distance_m = problem.course.distance_m();
    let count = problem.options.interval_count(distance_m);
    // The faster baseline is the nearer start. The steady-speed plan, where
    // there is one, seeds the W′ branches: its powers straddle CP as the
    // optimum's do, where constant power puts every interval on one side
    // (and the branch rounds take longer, or end at a slower branch optimum).
    let steady_w = baselines.steady.as_ref().ok().map(|(target, ..)| steady_speed_powers(problem, *target));
    let constant_faster = match (&baselines.constant, &baselines.steady) {
        (Ok((_, constant, _)), Ok((_, steady, _))) => constant.time_s() < steady.time_s(),
        (Ok(_), Err(_)) => true,
        (Err(_), _) => false,
    };
    let mut warm = match (&baselines.constant, &steady_w) {
        (Ok((p, ..)), _) if constant_faster => vec![*p; count],
        (_, Some(powers)) => powers.clone(),
        (Ok((p, ..)), None) => vec![*p; count],
        (Err(constant_err), None) => return Err(constant_err.clone()),
    };
    let seeds = steady_w.unwrap_or_else(|| warm.clone());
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
    let mut resume: Option<Resume> = None;
    let mut last_report: Option<SolverReport> = None;
    let (mut iterations, mut qp_iterations) = (0, 0);
    let at_mean = |mean_w: f64| flat_steady_speed_mps(problem, mean_w);
    for _ in 0..START_SPEED_ROUNDS {
        let speed = match problem.options.start_speed_mps {
            Some(_) => StartSpeed::Fixed(start),
            None => StartSpeed::Settling { initial: start, at_mean: &at_mean },
        };
        // The first round from the baseline; a later one that must start
        // afresh, from the last round's optimum.
        let fresh = || match resume {
            None => optimise(&shooter, speed, &problem.limits, Start::Seeded { powers_w: &warm, branch_powers_w: &seeds }),
            Some(_) => optimise(&shooter, speed, &problem.limits, Start::Powers(&warm)),
        };
        // A resumed solve that fails is not the last word: a fresh one from
        // the same powers is.
        let solved = match &resume {
            Some(r) => match optimise(&shooter, speed, &problem.limits, Start::Resume(r)) {
                Err(e) if e != OptimiseError::Cancelled => fresh(),
                resumed => resumed,
            },
            None => fresh(),
        };
        let mut optimum = match solved {
            Ok(optimum) => optimum,
            // Limits a baseline keeps are feasible: an inconsistent
            // linearisation is then the solver's failure, not the rider's.
            // (With neither baseline, a run that stops short has nothing
            // to answer with either.)
            Err(OptimiseError::NotConverged(mut unfinished) | OptimiseError::Infeasible { mut unfinished, .. })
                if baselines.any_feasible() =>
            {
                unfinished.report.iterations += iterations;
                unfinished.report.qp_iterations += qp_iterations;
                return best_feasible_plan(problem, baselines, &unfinished);
            }
            Err(e) => return Err(optimiser_error(problem, e)),
        };
        iterations += optimum.report.iterations;
        qp_iterations += optimum.report.qp_iterations;
        // The optimiser may have moved a settling start.
        start = optimum.start_speed_mps;
        let profile = PowerProfile::per_interval(problem.options.cue_interval_m, &optimum.powers_w);
        let ride = simulate_from(problem, &profile, start)?;
        let trace = PowerTrace::from_ride(&ride);
        let next_start = flat_steady_speed_mps(problem, trace.work_j() / trace.duration_s());
        if problem.options.start_speed_mps.is_some() || (next_start - start).abs() < START_SPEED_TOLERANCE_MPS {
            let mut plan = Plan::new(problem, "optimal", &ride, start);
            // The work of every start-speed round counts.
            optimum.report.iterations = iterations;
            optimum.report.qp_iterations = qp_iterations;
            if !plan.limits.iter().all(|l| l.satisfied) {
                // The SQP meets its rows to its tolerance (a 30 s window to
                // ~10⁻⁵ W), the plan's checks to 10⁻⁹: an optimum over a
                // limit by that much is lowered until it keeps them. One
                // further over is no plan to hand out: the fallback repairs it.
                match lowered_plan(problem, &optimum.powers_w) {
                    Some((lowered, offset_w)) if offset_w <= SOLVER_SLACK_W => plan = lowered,
                    _ => {
                        let report = SolverReport { converged: false, termination: Termination::LimitBroken, ..optimum.report };
                        return best_feasible_plan(problem, baselines, &Unfinished { report, candidates_w: vec![optimum.powers_w] });
                    }
                }
            }
            plan.solver = Some(optimum.report);
            return Ok(plan);
        }
        // The next round starts where this one ended: the optimum moves
        // little with the start speed.
        start = next_start;
        warm = optimum.powers_w;
        last_report = Some(optimum.report);
        resume = Some(optimum.resume);
    }
    // Each round an optimum for its own start, none at its fixed point: the
    // last round's powers, ridden from their own fixed point, are a plan.
    let report = SolverReport {
        iterations,
        qp_iterations,
        converged: false,
        termination: Termination::StartSpeedUnsettled,
        ..last_report.expect("at least one start-speed round ran")
    };
    best_feasible_plan(problem, baselines, &Unfinished { report, candidates_w: vec![warm] })
}

/// The answer when the optimiser stops short of a certified optimum: the
/// fastest plan that keeps every limit among the optimiser's candidates,
/// each lowered by a uniform offset, or blended towards the faster
/// baseline, as far as it must be to keep them, and the faster baseline
/// itself — so never slower than either baseline. The plan says so: `solver.converged` false, its termination,
/// and a warning in words.
fn best_feasible_plan(problem: &Problem, baselines: &Baselines, unfinished: &Unfinished) -> Result<Plan, PlanError> {
    let count = problem.options.interval_count(problem.course.distance_m());
    let constant = baselines.constant.as_ref().ok().map(|(p, ride, start)| (vec![*p; count], ride, *start, "constant"));
    let steady = baselines.steady.as_ref().ok().map(|(v, ride, start)| (steady_speed_powers(problem, *v), ride, *start, "steady_speed"));
    let anchor = match (constant, steady) {
        (Some(c), Some(s)) => Some(if s.1.time_s() < c.1.time_s() { s } else { c }),
        (c, s) => c.or(s),
    };
    let Some((anchor_w, anchor_ride, anchor_start, anchor_name)) = anchor else {
        // No baseline keeps the limits: nothing certain to answer with.
        return Err(PlanError::NotConverged { what: "the optimiser" });
    };
    let (floor_w, ceiling_w) = problem.limits.power_bounds_w();
    let feasible = |powers_w: &[f64]| feasible_plan(problem, powers_w);
    let mut best: Option<Plan> = None;
    for candidate in &unfinished.candidates_w {
        let clamped: Vec<f64> = candidate.iter().map(|p| p.clamp(floor_w, ceiling_w)).collect();
        if let Some(plan) = feasible(&clamped) {
            keep_faster(&mut best, plan);
            continue;
        }
        // The candidate lowered as little as keeps the limits, and the
        // largest share of it, blended with the baseline (share 0), that does.
        if let Some((plan, _)) = lowered_plan(problem, &clamped) {
            keep_faster(&mut best, plan);
        }
        bisect(&mut best, &feasible, 0.0, 1.0, |share| anchor_w.iter().zip(&clamped).map(|(a, c)| a + share * (c - a)).collect());
    }
    let anchor_time_s = anchor_ride.time_s();
    let found = best.filter(|plan| plan.predicted_time_s < anchor_time_s);
    let (mut plan, what) = match found {
        Some(plan) => {
            let saved_s = anchor_time_s - plan.predicted_time_s;
            (plan, format!("the fastest plan it found that keeps every limit, {saved_s:.1} s faster than the {anchor_name} baseline"))
        }
        None => {
            let plan = Plan::new(problem, "optimal", anchor_ride, anchor_start);
            (plan, format!("the {anchor_name} baseline, the fastest plan found that keeps every limit"))
        }
    };
    let report = &unfinished.report;
    tracing::warn!(termination = ?report.termination, iterations = report.iterations, kkt = report.kkt_residual, "optimiser stopped short of an optimum");
    plan.warnings.push(format!(
        "not a certified optimum: the optimiser stopped because {} (after {} iterations, KKT residual {:.1e}); this plan is {what}",
        report.termination.describe(),
        report.iterations,
        report.kkt_residual,
    ));
    plan.solver = Some(report.clone());
    Ok(plan)
}

/// The plan of per-interval powers, if its ride keeps every limit.
fn feasible_plan(problem: &Problem, powers_w: &[f64]) -> Option<Plan> {
    let profile = PowerProfile::per_interval(problem.options.cue_interval_m, powers_w);
    let (ride, start) = evaluate(problem, &profile).ok()?;
    let plan = Plan::new(problem, "optimal", &ride, start);
    plan.limits.iter().all(|l| l.satisfied).then_some(plan)
}

/// `powers_w` lowered by the least uniform offset (within the power bounds:
/// every limit eases as power falls) that keeps every limit, and that
/// offset in watts: bracketed from `FIRST_OFFSET_W` down in doubling steps
/// (far down a rider may stall on a climb), then bisected. `None` when no
/// offset tried keeps them.
fn lowered_plan(problem: &Problem, powers_w: &[f64]) -> Option<(Plan, f64)> {
    let (floor_w, ceiling_w) = problem.limits.power_bounds_w();
    let lowered = |offset_w: f64| -> Vec<f64> { powers_w.iter().map(|p| (p + offset_w).clamp(floor_w, ceiling_w)).collect() };
    let feasible = |p: &[f64]| feasible_plan(problem, p);
    let mut step_w = FIRST_OFFSET_W;
    for _ in 0..OFFSET_DOUBLINGS {
        if let Some(plan) = feasible(&lowered(-step_w)) {
            let mut best = Some(plan);
            if step_w > FIRST_OFFSET_W {
                bisect(&mut best, &feasible, -step_w, -0.5 * step_w, lowered);
            }
            return best.map(|plan| {
                let offset_w = powers_w.iter().zip(&plan.intervals).map(|(p, iv)| p - iv.power_w).fold(0.0, f64::max);
                (plan, offset_w)
            });
        }
        step_w *= 2.0;
    }
    None
}

/// The first offset the lowering tries, W, and how often it doubles
/// (10⁻⁶ W · 2³² ≈ 4 kW: every plan's range).
const FIRST_OFFSET_W: f64 = 1e-6;
const OFFSET_DOUBLINGS: usize = 32;
/// An optimum over a limit by what a lowering of at most this repairs is
/// over it by the SQP's tolerance alone (its rows are met to ~10⁻⁷ in units
/// of 100 W): the lowered plan is the optimum.
const SOLVER_SLACK_W: f64 = 1e-3;

/// Keeps the faster of `best` and `plan` in `best`.
fn keep_faster(best: &mut Option<Plan>, plan: Plan) {
    if best.as_ref().is_none_or(|b| plan.predicted_time_s < b.predicted_time_s) {
        *best = Some(plan);
    }
}

/// Bisects between a parameter whose powers (`powers_at`) keep every limit
/// (`good`) and one whose do not (`bad`), keeping the fastest feasible plan
/// met in `best`.
fn bisect(
    best: &mut Option<Plan>,
    feasible: &impl Fn(&[f64]) -> Option<Plan>,
    mut good: f64,
    mut bad: f64,
    powers_at: impl Fn(f64) -> Vec<f64>,
) {
    for _ in 0..FALLBACK_ROUNDS {
        let mid = 0.5 * (good + bad);
        match feasible(&powers_at(mid)) {
            Some(plan) => {
                keep_faster(best, plan);
                good = mid;
            }
            None => bad = mid,
        }
    }
}

/// Bisection rounds for the offset and the share of a candidate that the
/// fallback can keep (and for the offset of a lowered plan).
const FALLBACK_ROUNDS: usize = 12;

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
        OptimiseError::Infeasible { row, interval, .. } => {
            let (start_m, end_m) = problem.options.interval_bounds_m(interval, problem.course.distance_m());
            let limit = match row {
                Row::MeanPower => "mean_power_w",
                Row::WorkLimit => "work_j",
                Row::MinPower(_) => "min_power_w",
                Row::MaxPower(_) | Row::Speed(_) | Row::Clock(_) | Row::WorkLink(_) | Row::SpeedFloor(_) => "max_power_w",
                Row::StepUp(_) | Row::StepDown(_) => "max_step_w",
                Row::Balance(_) | Row::BalanceFloor(_) | Row::RecoveryFloor(_) | Row::RecoveryCover(_) | Row::Branch(_) => "w_prime_j",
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
/// rolling-start speed ("critical speed") of docs/model.md.
pub fn flat_steady_speed_mps(problem: &Problem, power_w: f64) -> f64 {
    let model = ForceModel::new(&problem.rider, problem.environment.air_density_kg_m3);
    model.steady_speed_mps(power_w, &RoadConditions::new(0.0, problem.rider.crr, None, WindVector::CALM))
}

/// The integration controls of a request: its step bound, 0.5 s of riding at most.
fn sim_options(problem: &Problem, start_speed_mps: f64) -> SimOptions {
    SimOptions { max_step_m: problem.options.max_step_m, ..SimOptions::with_start_speed(start_speed_mps) }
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
    evaluate_within(problem, profile, mean_guess_w, START_FIXED_POINT_W)
}

/// [`evaluate_near`], with the default start speed's fixed point met to
/// `tolerance_w` in the ride's mean power.
fn evaluate_within(problem: &Problem, profile: &PowerProfile, mean_guess_w: f64, tolerance_w: f64) -> Result<(Ride, f64), SimError> {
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
/// The steady-speed search's trials meet it to this, W, first: 10⁻⁶ W in
/// the mean moves the start by ~10⁻⁸ m/s and a limit's relative excess by
/// ~10⁻¹², so it matters only within `STEADY_TRIAL_REFINE` of a limit,
/// where the trial is refined to `START_FIXED_POINT_W`. (The fixed point
/// contracts by ~5·10⁻⁴ a step: this spares the third ride of most trials.)
const STEADY_TRIAL_W: f64 = 1e-6;
const STEADY_TRIAL_REFINE: f64 = 1e-6;

/// Search ceiling for a constant power when only work or W′ bound it, W.
const CONSTANT_SEARCH_CEILING_W: f64 = 2500.0;

/// The largest constant power the limits allow (docs/model.md `constant`).
/// Mean, normalized and peak-30-s power of a constant plan all equal the
/// power itself; work and W′ balance are monotone in it and are met by
/// regula falsi to 1e-6 W (or exactly, to 1e-11, when they bind).
pub fn constant_power_w(problem: &Problem) -> Result<f64, PlanError> {
    let l = &problem.limits;
    let direct = power_ceiling_w(&problem.limits)?;
    let needs_search = l.work_j.is_some() || l.w_prime.is_some();
    // How far a constant power oversteps the work and W′ limits (Err: stall).
    let excess = |p: f64| -> Result<Excess, SimError> {
        let (ride, _) = evaluate(problem, &PowerProfile::constant(p))?;
        let trace = PowerTrace::from_ride(&ride);
        let work = l.work_j.map(|w| trace.work_j() / w - 1.0);
        let balance = l.w_prime.map(|wp| -trace.lowest_w_prime_balance_j(&wp) / wp.w_prime_j);
        Ok(Excess(work.into_iter().chain(balance).collect()))
    };
    if !needs_search {
        return Ok(direct);
    }
    let limit = if l.work_j.is_some() { "work_j" } else { "w_prime_j" };
    let hi_cap = direct.min(CONSTANT_SEARCH_CEILING_W);
    let hi_excess = match excess(hi_cap) {
        Ok(e) if e.worst() <= 0.0 && direct.is_finite() => return Ok(direct),
        Ok(e) if e.worst() <= 0.0 => {
            return Err(PlanError::Infeasible {
                limit,
                message: format!("the limits allow more than {CONSTANT_SEARCH_CEILING_W} W; give max_power_w or mean_power_w too"),
            });
        }
        Ok(e) => Some(e),
        Err(_) => None,
    };
    // A constant CP never draws on W′: with W′ the only limit searched, the
    // search starts there, far nearer the answer than the floor power (at
    // which the rider may not even get round).
    let floor = l.min_power_w;
    let near_cp = l.w_prime.map(|wp| wp.cp_w).filter(|&cp| l.work_j.is_none() && cp > floor && cp < hi_cap);
    let (lo, lo_excess) = match near_cp.map(|cp| (cp, excess(cp))) {
        Some((cp, Ok(e))) if e.worst() <= 0.0 => (cp, Ok(e)),
        _ => (floor, excess(floor)),
    };
    let (lo, lo_excess) = match lo_excess {
        Ok(e) if e.worst() > 0.0 => (lo, Ok(e)),
        lo_excess => search_largest(lo, lo_excess, hi_cap, hi_excess, 1e-6, excess),
    };
    match lo_excess {
        Ok(e) if e.worst() <= 0.0 => Ok(lo),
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

/// The `steady_speed` plan for `target_mps` (docs/model.md, the research's
/// heuristic): in every stretch of constant road and wind, the crank power
/// that holds the target speed there, clipped to [min_power_w, max_power_w];
/// each cue interval gets the distance-weighted mean of its stretches.
pub fn steady_speed_profile(problem: &Problem, target_mps: f64) -> PowerProfile {
    PowerProfile::per_interval(problem.options.cue_interval_m, &steady_speed_powers(problem, target_mps))
}

/// The per-interval powers of [`steady_speed_profile`].
pub fn steady_speed_powers(problem: &Problem, target_mps: f64) -> Vec<f64> {
    SteadyPlanner::new(problem).powers_w(target_mps)
}

/// The road pieces of a problem, ready to price steady-speed plans.
struct SteadyPlanner<'a> {
    problem: &'a Problem,
    model: ForceModel,
    /// (interval, length, road) of every piece.
    pieces: Vec<(usize, f64, RoadConditions)>,
}

impl<'a> SteadyPlanner<'a> {
    fn new(problem: &'a Problem) -> Self {
        let distance_m = problem.course.distance_m();
        let breaks = problem.options.interval_breaks_m(distance_m);
        let pieces = road_pieces(&problem.course, &problem.rider, &problem.environment, &breaks)
            .into_iter()
            .map(|piece| {
                let k = problem.options.interval_index(0.5 * (piece.start_m + piece.end_m), distance_m);
                (k, piece.end_m - piece.start_m, piece.road)
            })
            .collect();
        Self { problem, model: ForceModel::new(&problem.rider, problem.environment.air_density_kg_m3), pieces }
    }

    /// Each interval's distance-weighted mean of the clipped powers that hold `target_mps`.
    fn powers_w(&self, target_mps: f64) -> Vec<f64> {
        let (p, distance_m) = (self.problem, self.problem.course.distance_m());
        let (lo, hi) = p.limits.power_bounds_w();
        let mut energy = vec![0.0; p.options.interval_count(distance_m)];
        for (k, length_m, road) in &self.pieces {
            energy[*k] += self.model.crank_power_w(target_mps, road, 0.0).clamp(lo, hi) * length_m;
        }
        energy
            .iter()
            .enumerate()
            .map(|(k, e)| {
                let (start, end) = p.options.interval_bounds_m(k, distance_m);
                e / (end - start)
            })
            .collect()
    }

    /// [`ForceModel::steady_speed_mps`] by a few Newton steps from `guess_mps`
    /// (enough for an estimate), falling back to its bisection.
    fn quick_steady_speed_mps(&self, power_w: f64, road: &RoadConditions, guess_mps: f64) -> f64 {
        let net = |v: f64| self.model.net_force_n(power_w, v, road);
        let mut v = guess_mps;
        for _ in 0..8 {
            let f = net(v);
            let slope = (net(v + 1e-6) - f) / 1e-6;
            let next = v - f / slope;
            if !(next.is_finite() && next > 1.0) {
                break;
            }
            if (next - v).abs() < 1e-7 {
                return next;
            }
            v = next;
        }
        self.model.steady_speed_mps(power_w, road)
    }

    /// The highest target in [floor, ceiling] whose plan ridden without
    /// inertia keeps the limits (mean, work, NP, 30 s and W′ alike; to
    /// 1e-5 m/s), with the slope there of the excess of the limit it meets
    /// (relative excess per m/s); `None` unless the floor keeps them and the
    /// ceiling does not. It costs no ride. At the lowest targets a climb's
    /// power can be just what holds the rider at a standstill, where the
    /// ride without inertia never gets going: the floor doubles until it can.
    fn estimated_target(&self, floor: f64, ceiling: f64) -> Option<(f64, f64)> {
        let mut floor = floor;
        let lo = loop {
            match self.quasi_steady_excess(floor) {
                Some(e) => break e,
                None if 2.0 * floor < ceiling => floor *= 2.0,
                None => return None,
            }
        };
        // Above the floor, a piece that cannot be held breaks the limits.
        let quasi = |v: f64| self.quasi_steady_excess(v).unwrap_or_else(|| Excess(vec![f64::INFINITY]));
        let hi = quasi(ceiling);
        if !(lo.worst() <= 0.0 && hi.worst() > 0.0) {
            return None;
        }
        let v = search_largest(floor, Ok(lo), ceiling, Some(hi), 1e-5, |v| Ok(quasi(v))).0;
        let h = 1e-4 * v;
        let (at, above) = (quasi(v), quasi(v + h));
        let j = above.worst_limit()?;
        let slope = (above.0[j] - at.0.get(j)?) / h;
        slope.is_finite().then_some((v, slope))
    }

    /// The limits' excesses ([`limit_excesses`]) of the plan for
    /// `target_mps` ridden without inertia; `None` where a piece cannot be
    /// held. A cheap guide to where the search should start.
    fn quasi_steady_excess(&self, target_mps: f64) -> Option<Excess> {
        Some(Excess::of(self.problem, &PowerTrace::from_pieces(self.quasi_steady_pieces(target_mps)?)))
    }

    /// The time-weighted mean power of the plan for `target_mps` ridden
    /// without inertia (NaN where a piece cannot be held). A cheap guide to
    /// a ride's mean power.
    fn quasi_steady_mean_w(&self, target_mps: f64) -> f64 {
        let Some(pieces) = self.quasi_steady_pieces(target_mps) else { return f64::NAN };
        let (work_j, time_s) = pieces.iter().fold((0.0, 0.0), |(w, t), (dt, p)| (w + p * dt, t + dt));
        work_j / time_s
    }

    /// The plan for `target_mps` ridden without inertia, as (duration,
    /// power) pieces: each piece at the steady speed of its interval's
    /// power; `None` where that speed is 0 (the power cannot hold the rider
    /// on the piece's gradient).
    fn quasi_steady_pieces(&self, target_mps: f64) -> Option<Vec<(f64, f64)>> {
        let powers = self.powers_w(target_mps);
        self.pieces
            .iter()
            .map(|(k, length_m, road)| {
                let v = self.quick_steady_speed_mps(powers[*k], road, target_mps);
                (v > 0.0).then(|| (length_m / v, powers[*k]))
            })
            .collect()
    }
}

/// How far a ride oversteps each limit that a plan's shape does not already
/// guarantee, the ones the problem sets: the relative excess of mean, work,
/// normalized and 30 s power over their limits, and the W′ deficit as a
/// fraction of W′ (≤ 0 when kept).
fn limit_excesses(problem: &Problem, trace: &PowerTrace) -> Vec<(&'static str, f64)> {
    let l = &problem.limits;
    // Only the figures a limit asks for: NP and the 30 s peak cost more than the ride.
    let excess = [
        ("mean_power_w", l.mean_power_w.map(|v| trace.work_j() / trace.duration_s() / v - 1.0)),
        ("work_j", l.work_j.map(|v| trace.work_j() / v - 1.0)),
        ("normalized_power_w", l.normalized_power_w.map(|v| trace.normalized_power_w() / v - 1.0)),
        ("peak_30s_w", l.peak_30s_w.map(|v| trace.max_30s_power_w() / v - 1.0)),
        ("w_prime_j", l.w_prime.map(|wp| -trace.lowest_w_prime_balance_j(&wp) / wp.w_prime_j)),
    ];
    excess.into_iter().filter_map(|(name, e)| e.map(|e| (name, e))).collect()
}

/// The limit a ride's power trace oversteps most (see [`limit_excesses`])
/// and by how much; ("", −∞) when the problem sets none.
fn worst_limit(problem: &Problem, trace: &PowerTrace) -> (&'static str, f64) {
    limit_excesses(problem, trace).into_iter().fold(("", f64::NEG_INFINITY), |w, c| if c.1 > w.1 { c } else { w })
}

/// A ride's relative excess over each limit a search keeps (> 0: broken),
/// in an order fixed for the search.
#[derive(Debug, Clone, PartialEq)]
struct Excess(Vec<f64>);

impl Excess {
    /// A ride's excess over each limit the problem sets ([`limit_excesses`]).
    fn of(problem: &Problem, trace: &PowerTrace) -> Self {
        Excess(limit_excesses(problem, trace).into_iter().map(|(_, e)| e).collect())
    }

    /// The largest excess: ≤ 0 when every limit is kept (−∞ with none).
    fn worst(&self) -> f64 {
        self.0.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    }

    /// Which limit is broken worst (`None` with none).
    fn worst_limit(&self) -> Option<usize> {
        (0..self.0.len()).max_by(|&a, &b| self.0[a].total_cmp(&self.0[b]))
    }
}

/// Factor between the first two target speeds while bracketing from a
/// flat-road guess (it squares at every further step).
const BRACKET_STEP: f64 = 1.1;
/// Lowest and highest target speeds searched by `steady_speed`, m/s.
const STEADY_SPEED_RANGE_MPS: (f64, f64) = (1.0, 30.0);

/// The highest target speed whose `steady_speed` plan keeps the limits, to
/// 1e-9 m/s or with a binding limit met to 1e-11. The search starts from
/// where the limits are met without inertia (else the flat steady speed at
/// the tightest power ceiling), brackets the answer in growing steps, then
/// closes in by regula falsi.
pub fn steady_speed_target_mps(problem: &Problem) -> Result<f64, PlanError> {
    steady_speed_search(problem).map(|(target, _)| target)
}

/// [`steady_speed_target_mps`], with the mean power of its ride (which
/// seeds that ride's start-speed search again).
fn steady_speed_search(problem: &Problem) -> Result<(f64, Option<f64>), PlanError> {
    // The rides so far, (target, mean power, that mean less the mean without
    // inertia): the difference at the two nearest targets, added to the new
    // target's mean without inertia, predicts its ride's mean, which seeds
    // its start-speed search (the difference varies far more slowly with
    // the target than the mean does); the means themselves where there is
    // no mean without inertia (a piece the rider cannot hold).
    let rides = std::cell::RefCell::new(Vec::<(f64, f64, f64)>::new());
    let planner = SteadyPlanner::new(problem);
    let excess = |v: f64| -> Result<Excess, SimError> {
        let profile = PowerProfile::per_interval(problem.options.cue_interval_m, &planner.powers_w(v));
        let quasi_w = planner.quasi_steady_mean_w(v);
        let inertia: Vec<(f64, f64)> = rides.borrow().iter().filter(|r| r.2.is_finite()).map(|&(target, _, d)| (target, d)).collect();
        let means: Vec<(f64, f64)> = rides.borrow().iter().map(|&(target, mean, _)| (target, mean)).collect();
        let predicted = match predicted_w(&inertia, v) {
            Some(d) if quasi_w.is_finite() => Some(quasi_w + d),
            _ => predicted_w(&means, v),
        };
        let guess = predicted.unwrap_or_else(|| profile.nominal_mean_w(problem.course.distance_m()));
        let (ride, _) = evaluate_within(problem, &profile, guess, STEADY_TRIAL_W)?;
        let mut trace = PowerTrace::from_ride(&ride);
        let mut excess = Excess::of(problem, &trace);
        if excess.0.iter().any(|e| e.abs() < STEADY_TRIAL_REFINE) {
            let (ride, _) = evaluate_near(problem, &profile, trace.work_j() / trace.duration_s())?;
            trace = PowerTrace::from_ride(&ride);
            excess = Excess::of(problem, &trace);
        }
        let mean_w = trace.work_j() / trace.duration_s();
        rides.borrow_mut().push((v, mean_w, mean_w - quasi_w));
        Ok(excess)
    };
    let (floor, ceiling) = STEADY_SPEED_RANGE_MPS;
    let tightest = power_ceiling_w(&problem.limits).unwrap_or(f64::INFINITY);
    let flat_guess = if tightest.is_finite() { flat_steady_speed_mps(problem, tightest) } else { 10.0 }.clamp(floor, ceiling);
    // The ride without inertia says closely where the answer lies: start
    // there and bracket in small, growing steps.
    let estimate = planner.estimated_target(floor, ceiling);
    let guess = estimate.map_or(flat_guess, |(v, _)| v);
    let fits = |e: &Result<Excess, SimError>| !matches!(e, Ok(x) if x.worst() > 0.0);
    let (mut lo, mut lo_excess) = (guess, excess(guess));
    // From the estimate, the first step is Newton's with the estimate's
    // slope, a fifth longer so that it brackets; then the steps double.
    let mut step = match (estimate, &lo_excess) {
        (Some((v, slope)), Ok(e)) if slope > 0.0 => 1.0 + (1.2 * e.worst().abs() / (slope * v)).clamp(1e-6, BRACKET_STEP - 1.0),
        _ => BRACKET_STEP,
    };
    let mut hi = guess;
    let mut hi_excess: Option<Excess>;
    if fits(&lo_excess) {
        loop {
            if lo >= ceiling {
                return Ok((ceiling, None));
            }
            let up = (lo * step).min(ceiling);
            step = step * step;
            match excess(up) {
                Ok(e) if e.worst() > 0.0 => {
                    (hi, hi_excess) = (up, Some(e));
                    break;
                }
                other => (lo, lo_excess) = (up, other),
            }
        }
    } else {
        hi_excess = lo_excess.clone().ok();
        loop {
            if lo <= floor {
                let (ride, _) = evaluate(problem, &steady_speed_profile(problem, floor))?;
                let (limit, _) = worst_limit(problem, &PowerTrace::from_ride(&ride));
                return Err(PlanError::Infeasible { limit, message: format!("even holding {floor} m/s breaks it") });
            }
            let down = (lo / step).max(floor);
            step = step * step;
            let e = excess(down);
            if fits(&e) {
                (lo, lo_excess) = (down, e);
                break;
            }
            (hi, hi_excess) = (down, e.ok());
            lo = down;
        }
    }
    let (lo, lo_excess) = search_largest(lo, lo_excess, hi, hi_excess, 1e-9, excess);
    match lo_excess {
        Ok(_) => Ok((lo, rides.borrow().iter().find(|r| r.0 == lo).map(|r| r.1))),
        Err(e) => Err(PlanError::Ride(e)),
    }
}

/// A ride's figure (W: its mean power, or that mean's excess over the
/// mean without inertia) at target `v`, from (target, figure) pairs of the
/// rides so far: by linear interpolation (or extrapolation) between the two
/// with the nearest targets; the only one's alone.
fn predicted_w(rides: &[(f64, f64)], v: f64) -> Option<f64> {
    let mut near: Vec<&(f64, f64)> = rides.iter().collect();
    near.sort_by(|a, b| (a.0 - v).abs().total_cmp(&(b.0 - v).abs()));
    match near.as_slice() {
        [] => None,
        [(_, m)] => Some(*m),
        [(v0, m0), (v1, m1), ..] if (v1 - v0).abs() > 1e-12 => Some(m0 + (m1 - m0) * (v - v0) / (v1 - v0)),
        [(_, m0), ..] => Some(*m0),
    }
}

/// Which end of the bracket the last search step moved.
#[derive(PartialEq)]
enum Moved {
    Low,
    High,
    Neither,
}

/// Finds the largest x in [lo, hi] whose worst limit excess is ≤ 0, given
/// `lo_excess` (≤ 0, or a stall: the answer lies higher) and `hi_excess`
/// (> 0; `None` when unknown). Illinois regula falsi on the excess of the
/// limit broken worst at the high end — the worst excess bends where the
/// worst limit changes, that limit's own excess does not — with bisection
/// while an end has no value; stops when the bracket is narrower than
/// `tolerance` or the low end meets its binding limit to 1e-11. Returns the
/// low end and its excess.
fn search_largest(
    mut lo: f64,
    mut lo_excess: Result<Excess, SimError>,
    mut hi: f64,
    mut hi_excess: Option<Excess>,
    tolerance: f64,
    excess: impl Fn(f64) -> Result<Excess, SimError>,
) -> (f64, Result<Excess, SimError>) {
    // Illinois weights on the two ends' values of the limit interpolated.
    let (mut lo_weight, mut hi_weight) = (1.0, 1.0);
    let mut moved = Moved::Neither;
    let mut limit = None;
    for _ in 0..SEARCH_STEPS {
        if hi - lo <= tolerance || matches!(&lo_excess, Ok(e) if e.worst() >= -SEARCH_MET) {
            break;
        }
        let crossing = hi_excess.as_ref().and_then(Excess::worst_limit);
        if crossing != limit {
            (lo_weight, hi_weight, moved, limit) = (1.0, 1.0, Moved::Neither, crossing);
        }
        let ends = match (crossing, &lo_excess, &hi_excess) {
            (Some(j), Ok(a), Some(b)) => Some((lo_weight * a.0[j], hi_weight * b.0[j])).filter(|(a, b)| a.is_finite() && b.is_finite()),
            _ => None,
        };
        // A secant point within rounding of an end (the root sits at that
        // end) is moved half the tolerance inside: one more ride then
        // closes the bracket, where bisection would take dozens.
        let x = match ends {
            Some((a, b)) => lo + (hi - lo) * a / (a - b),
            None => f64::NAN,
        };
        let x = if x.is_finite() { x.max(lo + 0.5 * tolerance).min(hi - 0.5 * tolerance) } else { 0.5 * (lo + hi) };
        match excess(x) {
            Ok(e) if e.worst() > 0.0 => {
                hi = x;
                hi_excess = Some(e);
                if moved == Moved::High {
                    lo_weight *= 0.5;
                }
                hi_weight = 1.0;
                moved = Moved::High;
            }
            Ok(e) => {
                lo = x;
                lo_excess = Ok(e);
                if moved == Moved::Low {
                    hi_weight *= 0.5;
                }
                lo_weight = 1.0;
                moved = Moved::Low;
            }
            Err(e) => {
                lo = x;
                lo_excess = Err(e);
                moved = Moved::Neither;
            }
        }
    }
    (lo, lo_excess)
}

/// Most steps of [`search_largest`].
const SEARCH_STEPS: usize = 200;
/// Relative excess within which a binding limit counts as met exactly: the
/// start-speed fixed point settles a ride's mean power to 1e-9 W (a few
/// parts in 10¹², the finest the excess is known), so closer is noise.
const SEARCH_MET: f64 = 1e-11;

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `search_largest` on [lo, hi] for a made-up excess, counting its evaluations.
    fn searched(lo: f64, hi: f64, tolerance: f64, f: impl Fn(f64) -> Vec<f64>) -> (f64, usize) {
        let calls = std::cell::Cell::new(0);
        let excess = |x: f64| {
            calls.set(calls.get() + 1);
            Ok(Excess(f(x)))
        };
        let (lo_e, hi_e) = (excess(lo), excess(hi).ok());
        let (x, e) = search_largest(lo, lo_e, hi, hi_e, tolerance, excess);
        assert!(e.expect("no stall").worst() <= 0.0);
        (x, calls.get() - 2)
    }

    /// Two limits, one worst at the low end and the other crossing zero: the
    /// search interpolates the crossing limit and lands on its root at once,
    /// where interpolating the worst excess (bent where the worst limit
    /// changes) creeps up on it.
    #[test]
    fn the_search_follows_the_limit_that_crosses() {
        let (x, rides) = searched(0.0, 3.0, 1e-9, |x| vec![x - 2.0, 0.1 * x - 0.5]);
        assert!((x - 2.0).abs() < 1e-9, "{x}");
        assert!(rides <= 2, "{rides} rides");
    }

    /// A root within rounding of the high end: one step just inside it closes
    /// the bracket (bisection towards it took dozens of rides).
    #[test]
    fn a_root_at_the_bracket_end_takes_one_more_ride() {
        let (x, rides) = searched(0.0, 3.0, 1e-9, |x| vec![x - 3.0 + 1e-14]);
        assert!(3.0 - x <= 1e-9, "{x}");
        assert!(rides <= 2, "{rides} rides");
    }

    fn problem(course: &str, limits: &str) -> Problem {
        let doc = format!(
            r#"{{"rider": {{"mass_kg": 80, "cda_m2": 0.258}}, "course": {course}, "environment": {{"air_density_kg_m3": 1.22}},
                "limits": {limits}, "options": {{"strategy": "steady_speed"}}}}"#
        );
        crate::request::parse(&doc).unwrap().into_problem(&|_| Err(String::new())).unwrap()
    }

    /// An optimiser that stops short still answers a plan: the fastest of
    /// its candidates that keeps every limit — here one that breaks the mean
    /// and the ceiling, blended back towards the faster baseline until it
    /// keeps them — and says why it is not certified.
    #[test]
    fn a_run_that_stops_short_answers_its_best_feasible_plan() {
        let course =
            r#"{"segments": [{"length_m": 1000, "grade": 0.05}, {"length_m": 1000, "grade": -0.05}, {"length_m": 800, "grade": 0.02}]}"#;
        let problem = problem(course, r#"{"mean_power_w": 260, "max_power_w": 330}"#);
        let baselines = Baselines::of(&problem);
        let faster_s = baselines.compared_with(0.0).iter().map(|b| b.predicted_time_s).fold(f64::INFINITY, f64::min);
        let count = problem.options.interval_count(problem.course.distance_m());
        // The optimum with 15 W more everywhere: over the mean and, up the
        // climb, over the ceiling.
        let optimum = optimal_plan(&problem, &baselines).unwrap();
        let candidate: Vec<f64> = optimum.intervals.iter().map(|i| i.power_w + 15.0).collect();
        let report = SolverReport {
            method: "sqp",
            iterations: 7,
            converged: false,
            termination: Termination::LineSearchStalled,
            qp_status: None,
            kkt_residual: 0.3,
            qp_iterations: 40,
            variables: 3 * count,
            constraints: 3 * count,
        };
        let plan = best_feasible_plan(&problem, &baselines, &Unfinished { report, candidates_w: vec![candidate] }).unwrap();
        assert!(plan.limits.iter().all(|l| l.satisfied), "{:?}", plan.limits);
        assert!(plan.predicted_time_s < faster_s, "{} s against the faster baseline's {faster_s} s", plan.predicted_time_s);
        assert!(
            plan.predicted_time_s < optimum.predicted_time_s + 1.5,
            "{} s against the optimum's {} s",
            plan.predicted_time_s,
            optimum.predicted_time_s
        );
        let solver = plan.solver.as_ref().unwrap();
        assert!(!solver.converged && solver.termination == Termination::LineSearchStalled);
        assert_eq!(plan.warnings.len(), 1);
        assert!(
            plan.warnings[0].starts_with("not a certified optimum: the optimiser stopped because its line search stalled"),
            "{}",
            plan.warnings[0]
        );
        // A candidate no share of which helps: the faster baseline itself.
        let report = SolverReport { termination: Termination::IterationLimit, ..solver.clone() };
        let worse = vec![vec![0.0; count]];
        let plan = best_feasible_plan(&problem, &baselines, &Unfinished { report, candidates_w: worse }).unwrap();
        assert!((plan.predicted_time_s - faster_s).abs() < 1e-9, "{} vs {faster_s}", plan.predicted_time_s);
        assert!(plan.warnings[0].contains("baseline, the fastest plan found"), "{}", plan.warnings[0]);
    }

    #[test]
    fn a_new_ride_is_predicted_from_the_nearest_two() {
        assert_eq!(predicted_w(&[], 5.0), None);
        assert_eq!(predicted_w(&[(6.0, 280.0)], 5.0), Some(280.0));
        let rides = [(6.0, 280.0), (9.0, 400.0), (6.5, 290.0)];
        // Nearest to 6.2: 6.0 and 6.5 → 280 + 10·0.2/0.5.
        assert!((predicted_w(&rides, 6.2).unwrap() - 284.0).abs() < 1e-12);
    }

    /// Newton's steady speed agrees with the bisection's, uphill, downhill
    /// and into wind, from a poor first guess.
    #[test]
    fn the_quick_steady_speed_is_the_steady_speed() {
        let p = problem(r#"{"segments": [{"length_m": 1000, "grade": 0.0}]}"#, r#"{"mean_power_w": 250}"#);
        let planner = SteadyPlanner::new(&p);
        for (grade, wind) in [(0.0, 0.0), (0.06, 0.0), (-0.04, 0.0), (0.0, 6.0)] {
            let road = RoadConditions::new(grade, 0.004, Some(0.0), WindVector { speed_mps: wind, from_deg: 0.0 });
            for power in [50.0, 250.0, 600.0] {
                let exact = planner.model.steady_speed_mps(power, &road);
                let quick = planner.quick_steady_speed_mps(power, &road, 25.0);
                assert!((quick - exact).abs() < 1e-6, "{grade} {wind} {power}: {quick} vs {exact}");
            }
        }
    }

    /// On a flat windless course without bounds the steady-speed plan is one
    /// constant power, so the estimate without inertia is that power.
    #[test]
    fn without_inertia_a_flat_steady_plan_averages_its_power() {
        let p = problem(r#"{"segments": [{"length_m": 4000, "grade": 0.0}]}"#, r#"{"mean_power_w": 250}"#);
        let planner = SteadyPlanner::new(&p);
        let v = flat_steady_speed_mps(&p, 250.0);
        assert!((planner.quasi_steady_mean_w(v) - 250.0).abs() < 1e-6);
        assert!((steady_speed_target_mps(&p).unwrap() - v).abs() < 1e-6);
    }

    /// With a CP/W′ pair binding on a rolling course the estimate without
    /// inertia sees the W′ limit, not just the mean (which it would meet at
    /// a far higher target): it lies within 0.5 % of the target found.
    #[test]
    fn the_estimate_without_inertia_sees_a_binding_w_prime_limit() {
        let course = r#"{"segments": [{"length_m": 1500, "grade": 0.0}, {"length_m": 1000, "grade": 0.04}, {"length_m": 1000, "grade": -0.04}, {"length_m": 1500, "grade": 0.0}]}"#;
        let p = problem(course, r#"{"mean_power_w": 300, "max_power_w": 450, "cp_w": 250, "w_prime_j": 8000}"#);
        let planner = SteadyPlanner::new(&p);
        let (estimate, slope) = planner.estimated_target(1.0, 30.0).expect("an estimate");
        let target = steady_speed_target_mps(&p).unwrap();
        assert!(slope > 0.0 && (estimate / target - 1.0).abs() < 5e-3, "estimate {estimate}, target {target}");
        let found = PowerTrace::from_ride(&evaluate(&p, &steady_speed_profile(&p, target)).unwrap().0);
        let mean_only = planner.quasi_steady_mean_w(target * 1.02);
        assert!(found.lowest_w_prime_balance_j(&p.limits.w_prime.unwrap()).abs() < 1.0 && mean_only < 300.0, "the W′ limit binds");
    }
}
