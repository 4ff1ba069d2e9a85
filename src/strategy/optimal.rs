//! The `optimal` strategy: the SQP from the faster baseline, settled at the
//! default start speed, and the best feasible plan when it stops short.

use super::PlanError;
use super::baselines::Baselines;
use super::constant::power_ceiling_w;
use super::evaluate::{evaluate, flat_steady_speed_mps, sim_options, simulate_from};
use super::steady_speed::steady_speed_powers;
use crate::optimize::{OptimizeError, Resume, SolverReport, Start, StartSpeed, Termination, Unfinished, optimize};
use crate::plan::Plan;
use crate::problem::Problem;
use crate::sim::{PowerProfile, PowerTrace, Ride, Shooter};

/// The `optimal` plan (docs/model.md): SQP from the faster baseline plan, its W′
/// branches seeded by the steady-speed plan. Without a given start speed
/// the start is the flat steady speed at the plan's own mean power, a fixed
/// point: the optimiser settles it as far as it can ([`StartSpeed`]), and
/// optimises again from a corrected start until a round moves it by less
/// than `START_SPEED_TOLERANCE_MPS`.
pub(super) fn optimal_plan(problem: &Problem, baselines: &Baselines) -> Result<Plan, PlanError> {
    power_ceiling_w(&problem.limits)?;
    let distance_m = problem.course.distance_m();
    let count = problem.options.interval_count(distance_m);
    // The faster baseline is the nearer start. The steady-speed plan, where
    // there is one, seeds the W′ branches: its powers straddle CP as the
    // optimum's do, where constant power puts every interval on one side
    // (and the branch rounds take longer, or end at a slower branch optimum).
    let steady_w = baselines.steady.as_ref().ok().map(|steady| steady_speed_powers(problem, steady.target_mps));
    // With the W′ pair the only budget of effort, the steady-speed plan is
    // the start even where constant power is faster: a constant plan draws
    // W′ down evenly and never recovers, and from there the SQP settles on
    // a local optimum that holds CP and spends W′ only at the end, where
    // one that spends it on each climb and wins it back on the descents
    // after is faster (0.35 % on 12 km of Poreč, docs/optimiser.md). The
    // steady-speed plan has the optimum's shape: above CP up hills, below
    // it down them. A mean, work or NP limit gives the descents' power a
    // price of its own, and the two starts reach the same optimum.
    let w_prime_only = problem.limits.w_prime_is_the_only_budget();
    let start_from_constant = match (&baselines.constant, &baselines.steady) {
        (Ok(_), Ok(_)) if w_prime_only => false,
        (Ok(constant), Ok(steady)) => constant.ride.time_s() < steady.ride.time_s(),
        (Ok(_), Err(_)) => true,
        (Err(_), _) => false,
    };
    let mut warm = match (&baselines.constant, &steady_w) {
        (Ok(constant), _) if start_from_constant => vec![constant.power_w; count],
        (_, Some(powers)) => powers.clone(),
        (Ok(constant), None) => vec![constant.power_w; count],
        (Err(constant_err), None) => return Err(constant_err.clone()),
    };
    let seeds = steady_w.unwrap_or_else(|| warm.clone());
    let breaks = problem.options.interval_breaks_m(distance_m);
    let shooter = Shooter::new(&problem.course, &problem.rider, &problem.environment, &breaks, &sim_options(problem, 0.0));
    // The bends whose braking caps the optimiser takes as nodes: those
    // within reach of the starting plan's speeds.
    let start_ride = match (&baselines.constant, &baselines.steady) {
        (Ok(constant), _) if start_from_constant => Some(&constant.ride),
        (_, Ok(steady)) => Some(&steady.ride),
        (Ok(constant), Err(_)) => Some(&constant.ride),
        (Err(_), Err(_)) => None,
    };
    let mut node_rides: Vec<Ride> = start_ride.into_iter().cloned().collect();
    let mut shooter = if node_rides.is_empty() { shooter } else { shooter.with_nodes_near(&node_rides) };
    // An optimum spends about what the best constant power does (all of a
    // binding mean-power limit): start from the steady speed there.
    let mut start = match (problem.options.start_speed_mps, &baselines.constant, problem.limits.mean_power_w) {
        (Some(v0), ..) => v0,
        (None, Ok(constant), _) => flat_steady_speed_mps(problem, constant.power_w),
        (None, Err(_), Some(mean_w)) => flat_steady_speed_mps(problem, mean_w),
        (None, Err(_), None) => evaluate(problem, &PowerProfile::per_interval(problem.options.cue_interval_m, &warm))?.1,
    };
    let mut resume: Option<Resume> = None;
    let mut last_report: Option<SolverReport> = None;
    let (mut iterations, mut qp_iterations) = (0, 0);
    for _ in 0..START_SPEED_ROUNDS {
        let speed = match problem.options.start_speed_mps {
            Some(_) => StartSpeed::Fixed(start),
            None => StartSpeed::Settling { initial: start },
        };
        // The first round from the baseline; a later one that must start
        // afresh, from the last round's optimum.
        let fresh = || match resume {
            None => optimize(&shooter, speed, &problem.limits, Start::Seeded { powers_w: &warm, branch_powers_w: &seeds }),
            Some(_) => optimize(&shooter, speed, &problem.limits, Start::Powers(&warm)),
        };
        // A resumed solve that fails is not the last word: a fresh one from
        // the same powers is.
        let solved = match &resume {
            Some(r) => match optimize(&shooter, speed, &problem.limits, Start::Resume(r)) {
                Err(e) if e != OptimizeError::Cancelled => fresh(),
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
            Err(OptimizeError::NotConverged(mut unfinished) | OptimizeError::Infeasible { mut unfinished, .. })
                if baselines.any_feasible() =>
            {
                unfinished.report.iterations += iterations;
                unfinished.report.qp_iterations += qp_iterations;
                // A run whose plan reached braking caps where the shooter
                // had no nodes met their kinks: once, it runs again afresh
                // from there, with nodes near that plan's speeds as well.
                if node_rides.len() == 1 {
                    if let Some(powers_w) = unfinished.candidates_w.last() {
                        let profile = PowerProfile::per_interval(problem.options.cue_interval_m, powers_w);
                        if let Ok(ride) = simulate_from(problem, &profile, start) {
                            node_rides.push(ride);
                            let widened = shooter.clone().with_nodes_near(&node_rides);
                            // More nodes: more pieces, or boundaries that became nodes.
                            if widened.pieces() != shooter.pieces() {
                                shooter = widened;
                                warm.clone_from(powers_w);
                                (iterations, qp_iterations) = (unfinished.report.iterations, unfinished.report.qp_iterations);
                                resume = None;
                                continue;
                            }
                        }
                    }
                }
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
    let constant = baselines.constant.as_ref().ok().map(|b| (vec![b.power_w; count], &b.ride, b.start_speed_mps, "constant"));
    let steady =
        baselines.steady.as_ref().ok().map(|b| (steady_speed_powers(problem, b.target_mps), &b.ride, b.start_speed_mps, "steady_speed"));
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
fn optimiser_error(problem: &Problem, err: OptimizeError) -> PlanError {
    match err {
        OptimizeError::Start(e) => PlanError::Ride(e),
        OptimizeError::NotConverged { .. } => PlanError::NotConverged { what: "the optimiser" },
        OptimizeError::Cancelled => PlanError::Cancelled,
        OptimizeError::Infeasible { row, interval, .. } => {
            let (start_m, end_m) = problem.options.interval_bounds_m(interval, problem.course.distance_m());
            let limit = row.limit_field();
            PlanError::Infeasible {
                limit,
                message: format!("cannot be met together with the other limits (first broken at {start_m:.0}–{end_m:.0} m)"),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::strategy::test_problem as problem;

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
}
