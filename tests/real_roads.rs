//! Optimal plans on real GPS roads: the recorded courses in `tests/data`
//! (a 90 km triathlon course, a 58 km Ardennes ride and a 41 km hilly ride,
//! each with its bends, noisy gradients and descents) under six limit sets,
//! with and without wind. Every plan converges, rides again to the time it
//! claims, keeps every limit, beats both baselines, and no feasible shift of
//! power between two intervals (the binding limit met again) is faster.
//! The same holds for a 34 km hill climb under CP/W′ alone.

use std::path::Path;
use velopace::plan::Plan;
use velopace::problem::Problem;
use velopace::request::parse;
use velopace::sim::{PowerProfile, PowerTrace, RideMetrics};
use velopace::strategy::{evaluate, plan};

const RIDER: &str = r#"{"mass_kg": 78, "cda_m2": 0.27}"#;
const CALM: &str = r#"{"temperature_c": 20}"#;
const WINDY: &str = r#"{"temperature_c": 20, "wind_speed_mps": 3, "wind_from_deg": 250}"#;

const MEAN: &str = r#"{"mean_power_w": 230}"#;
const MEAN_MAX: &str = r#"{"mean_power_w": 230, "max_power_w": 400}"#;
const PEAK_30S: &str = r#"{"mean_power_w": 230, "max_power_w": 450, "peak_30s_w": 350}"#;
const W_PRIME: &str = r#"{"mean_power_w": 230, "max_power_w": 450, "peak_30s_w": 350, "cp_w": 240, "w_prime_j": 18000}"#;
const NP: &str = r#"{"normalized_power_w": 235, "max_power_w": 400}"#;
const BAND: &str = r#"{"mean_power_w": 230, "min_power_w": 150, "max_power_w": 320}"#;

const POREC: &str = "porec-70.3-bike.gpx";
const ARDENNES: &str = "ardennes-4078723797.gpx";
const EDGE: &str = "edge810-vector-2013-08-16.fit";

fn problem(file: &str, limits: &str, environment: &str) -> Problem {
    let doc = format!(
        r#"{{"rider": {RIDER}, "course": {{"file": "{file}"}}, "environment": {environment},
            "limits": {limits}, "options": {{"include_profile": false}}}}"#
    );
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    parse(&doc).unwrap().into_problem(&|name: &str| std::fs::read(dir.join(name)).map_err(|e| e.to_string())).unwrap()
}

/// The ride of per-interval powers from their own default start, its
/// metrics and the plan document (with its limit checks).
fn ride(problem: &Problem, powers_w: &[f64]) -> (RideMetrics, Plan) {
    let (ride, start) = evaluate(problem, &PowerProfile::per_interval(problem.options.cue_interval_m, powers_w)).unwrap();
    let metrics = RideMetrics::of(&ride, &PowerTrace::from_ride(&ride), problem.limits.w_prime.as_ref());
    (metrics, Plan::new(problem, "evaluated", &ride, start))
}

/// What a shift of power re-meets by its second interval: the binding
/// whole-ride limit, or (where W′ binds instead) the plan's own work.
#[derive(Clone, Copy)]
enum Binding {
    Mean(f64),
    Normalized(f64),
    Work,
}

impl Binding {
    fn of(metrics: &RideMetrics, binding: Binding, best_work_j: f64) -> f64 {
        match binding {
            Binding::Mean(limit) => metrics.mean_power_w - limit,
            Binding::Normalized(limit) => metrics.normalized_power_w - limit,
            Binding::Work => (metrics.work_j - best_work_j) / 1000.0,
        }
    }
}

/// Checks one course under one limit set, calm and windy.
fn holds(file: &str, limits: &str, binding: Binding) {
    for environment in [CALM, WINDY] {
        let p = problem(file, limits, environment);
        let label = format!("{file} {limits} {environment}");
        holds_for(&p, &label, binding);
    }
}

/// Checks one problem's optimal plan: converged, ridden again to its time,
/// every limit kept, both baselines beaten, no faster feasible shift.
fn holds_for(p: &Problem, label: &str, binding: Binding) {
    let plan = plan(p).unwrap_or_else(|e| panic!("{label}: {e}"));
    assert!(plan.warnings.is_empty(), "{label}: {:?}", plan.warnings);
    plan_holds(p, &plan, label, binding);
}

/// [`holds_for`]'s checks of a plan already made, its warnings aside.
fn plan_holds(p: &Problem, plan: &Plan, label: &str, binding: Binding) {
    let solver = plan.solver.as_ref().unwrap();
    assert!(solver.converged && solver.kkt_residual < 1e-6, "{label}: {solver:?}");
    for check in &plan.limits {
        assert!(check.satisfied, "{label}: {check:?}");
    }
    assert_eq!(plan.baselines.len(), 2, "{label}");
    for baseline in &plan.baselines {
        assert!(baseline.time_saved_s > 0.0, "{label}: {baseline:?}");
    }
    let best: Vec<f64> = plan.intervals.iter().map(|i| i.power_w).collect();
    let t_best = plan.predicted_time_s;
    let (again, _) = ride(p, &best);
    assert!((again.time_s - t_best).abs() < 1e-6 * t_best, "{label}: rides {} s, claims {t_best} s", again.time_s);
    shifts_are_slower(p, label, &best, (t_best, again.work_j), binding);
}

/// No shift of ±1 W into one interval, re-met from another by secant on
/// its power, that keeps every limit rides faster than `t_best` (the best
/// plan's time, with its work `work_j`).
fn shifts_are_slower(p: &Problem, label: &str, best: &[f64], (t_best, work_j): (f64, f64), binding: Binding) {
    let (lo, hi) = p.limits.power_bounds_w();
    // Inside the bounds, and (with a 30 s limit) away from it and from the
    // windows that press on it.
    let peak = p.limits.peak_30s_w.unwrap_or(f64::INFINITY);
    let calm = |k: usize| best[k.saturating_sub(4)..(k + 5).min(best.len())].iter().all(|&w| w < peak - 30.0);
    let inside: Vec<usize> = (0..best.len()).filter(|&k| best[k] > lo + 5.0 && best[k] < hi - 5.0 && calm(k)).collect();
    // Plans that coast into many bends and ride the rest near the 30 s limit
    // have few such intervals (ten on the 41 km ride): the pairs spread over them.
    assert!(inside.len() >= 2 * PAIRS - 2, "{label}: only {} intervals inside the bounds", inside.len());
    let mut tried = 0;
    for n in 0..PAIRS {
        let (i, j) = (inside[(2 * n + 1) * inside.len() / (2 * PAIRS + 1)], inside[(2 * n + 2) * inside.len() / (2 * PAIRS + 1)]);
        for delta in [-1.0, 1.0] {
            let mut trial = best.to_vec();
            trial[i] += delta;
            let excess = |pj: f64| {
                let mut t = trial.clone();
                t[j] = pj;
                Binding::of(&ride(p, &t).0, binding, work_j)
            };
            let (mut a, mut b) = (best[j], best[j] - delta);
            let (mut fa, mut fb) = (excess(a), excess(b));
            for _ in 0..20 {
                if fb.abs() < 1e-10 || (fb - fa).abs() < 1e-15 {
                    break;
                }
                let c = b - fb * (b - a) / (fb - fa);
                (a, fa, b) = (b, fb, c);
                fb = excess(b);
            }
            trial[j] = b;
            let (metrics, shifted) = ride(p, &trial);
            if fb.abs() > 1e-8 || !(lo..=hi).contains(&b) || !shifted.limits.iter().all(|c| c.satisfied) {
                continue;
            }
            tried += 1;
            assert!(
                metrics.time_s >= t_best * (1.0 - SLACK),
                "{label}: {delta} W into interval {i}, from {j}, rides {} s < {t_best} s",
                metrics.time_s
            );
        }
    }
    // Where W′ binds, a shift that keeps the work almost always overdraws
    // it somewhere: such plans may have no feasible shift among these.
    if !matches!(binding, Binding::Work) {
        assert!(tried >= 1, "{label}: no feasible shift");
    }
}

/// Interval pairs tried per plan.
const PAIRS: usize = 6;
/// Relative time a shift may gain: the KKT residual's worth (10⁻⁸ of the
/// time, 40 µs on the 41 km ride), far inside the required 0.05 %.
const SLACK: f64 = 1e-8;

/// A 23.6 km road ride whose optimum under a 30 s limit, as the SQP meets
/// its rows (to ~10⁻⁵ W), lies 3·10⁻⁶ W over the limit: lowered by that
/// much it keeps every limit, and it is still the converged optimum.
#[test]
fn an_optimum_over_a_limit_by_the_solver_tolerance_is_lowered_onto_it() {
    let p = problem("gc-road-2012-01-11.fit", PEAK_30S, WINDY);
    let plan = plan(&p).unwrap();
    let solver = plan.solver.as_ref().unwrap();
    assert!(solver.converged && plan.warnings.is_empty(), "{solver:?} {:?}", plan.warnings);
    for check in &plan.limits {
        assert!(check.satisfied, "{check:?}");
    }
    let peak = plan.limits.iter().find(|c| c.limit == "peak_30s_w").unwrap();
    assert!(peak.actual > 350.0 - 1e-3, "the 30 s limit binds: {peak:?}");
}

#[test]
fn porec_mean() {
    holds(POREC, MEAN, Binding::Mean(230.0));
}

#[test]
fn porec_mean_max() {
    holds(POREC, MEAN_MAX, Binding::Mean(230.0));
}

#[test]
fn porec_peak_30s() {
    holds(POREC, PEAK_30S, Binding::Mean(230.0));
}

#[test]
fn porec_w_prime() {
    holds(POREC, W_PRIME, Binding::Work);
}

#[test]
fn porec_normalized() {
    holds(POREC, NP, Binding::Normalized(235.0));
}

#[test]
fn porec_band() {
    holds(POREC, BAND, Binding::Mean(230.0));
}

#[test]
fn ardennes_mean() {
    holds(ARDENNES, MEAN, Binding::Mean(230.0));
}

#[test]
fn ardennes_mean_max() {
    holds(ARDENNES, MEAN_MAX, Binding::Mean(230.0));
}

#[test]
fn ardennes_peak_30s() {
    holds(ARDENNES, PEAK_30S, Binding::Mean(230.0));
}

#[test]
fn ardennes_w_prime() {
    holds(ARDENNES, W_PRIME, Binding::Work);
}

#[test]
fn ardennes_normalized() {
    holds(ARDENNES, NP, Binding::Normalized(235.0));
}

#[test]
fn ardennes_band() {
    holds(ARDENNES, BAND, Binding::Mean(230.0));
}

#[test]
fn edge_mean() {
    holds(EDGE, MEAN, Binding::Mean(230.0));
}

#[test]
fn edge_mean_max() {
    holds(EDGE, MEAN_MAX, Binding::Mean(230.0));
}

#[test]
fn edge_peak_30s() {
    holds(EDGE, PEAK_30S, Binding::Mean(230.0));
}

#[test]
fn edge_w_prime() {
    holds(EDGE, W_PRIME, Binding::Work);
}

#[test]
fn edge_normalized() {
    holds(EDGE, NP, Binding::Normalized(235.0));
}

#[test]
fn edge_band() {
    holds(EDGE, BAND, Binding::Mean(230.0));
}

/// A long steady climb under CP/W′ alone, where W′ can be spent almost
/// anywhere for the same time: the SQP's convexified model is far stiffer
/// than the problem along that valley, and without longer steps the plan
/// crept to the iteration limit 0.07 % short of the optimum.
#[test]
fn a_long_climb_under_cp_w_prime() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let course = std::fs::read_to_string(root.join("benches/data/hill-climb-34km.json")).unwrap();
    let doc = format!(
        r#"{{"rider": {{"mass_kg": 72, "cda_m2": 0.3}}, "course": {course}, "environment": {{"temperature_c": 15}},
            "limits": {{"cp_w": 260, "w_prime_j": 20000, "max_power_w": 450}}, "options": {{"include_profile": false}}}}"#
    );
    let p = parse(&doc).unwrap().into_problem(&|name: &str| Err(format!("no file {name}"))).unwrap();
    holds_for(&p, "hill climb 34 km, CP/W′", Binding::Work);
}

/// A 21.1 km ride recorded as GPX (its first 26 points without elevation)
/// under a mean alone, calm: the first run meets a kink at 3.7 km that it
/// has no node for, and its line search feels its way along it in steps
/// cut to 10⁻⁸ of the QP's. Stopped as stuck once 15 of 20 steps were that
/// short, the run again with nodes near its speeds converges in a few more;
/// let run to its iteration limit, the first run alone took 300.
#[test]
fn a_run_stuck_on_a_kink_hands_over_to_the_next() {
    let label = "urbanbiker mean calm";
    let p = problem("urbanbiker-2019-04-18.gpx.gz", MEAN, CALM);
    let plan = plan(&p).unwrap_or_else(|e| panic!("{label}: {e}"));
    let solver = plan.solver.as_ref().unwrap();
    assert!(solver.iterations < 100, "{label}: {solver:?}");
    assert_eq!(plan.warnings.len(), 1, "{label}: only the course's own warning: {:?}", plan.warnings);
    assert!(plan.warnings[0].contains("no elevation"), "{label}: {:?}", plan.warnings);
    plan_holds(&p, &plan, label, Binding::Mean(230.0));
}

/// `examples/porec-constant.json` (mean 230 W and CP/W′ with no power
/// ceiling, in a wind) as an optimal plan. Its W′ spent at the finish takes
/// the rider into bends far faster than the starting plan does, where the
/// first run has no nodes and stalls on their kinks; run again with nodes
/// near that run's speeds too, it converges.
#[test]
fn the_porec_example_as_an_optimal_plan() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
    let doc =
        std::fs::read_to_string(root.join("porec-constant.json")).unwrap().replace(r#""strategy": "constant""#, r#""strategy": "optimal""#);
    assert!(doc.contains(r#""strategy": "optimal""#));
    let p = parse(&doc).unwrap().into_problem(&|name: &str| std::fs::read(root.join(name)).map_err(|e| e.to_string())).unwrap();
    // W′ binds as well as the mean: shifts keep the work, and may find none that keeps W′.
    holds_for(&p, "examples/porec-constant.json, optimal", Binding::Work);
}
