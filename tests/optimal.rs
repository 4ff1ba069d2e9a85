//! The `optimal` strategy of docs/model.md: the plan is a true optimum of the
//! discretised problem, reproduces the research case, and reports its solver.

use velopace::optimize::pacing::SPEED_FLOOR_MPS;
use velopace::plan::Plan;
use velopace::problem::Problem;
use velopace::request::parse;
use velopace::sim::{PowerProfile, PowerTrace, RideMetrics};
use velopace::strategy::{evaluate, plan};

const RESEARCH_RIDER: &str = r#"{"mass_kg": 80, "cda_m2": 0.258, "crr": 0.004, "drivetrain_efficiency": 1.0, "bearing_losses": false}"#;

fn problem(course: &str, limits: &str, options: &str) -> Problem {
    let doc = format!(
        r#"{{"rider": {RESEARCH_RIDER}, "course": {course}, "environment": {{"air_density_kg_m3": 1.22}},
            "limits": {limits}, "options": {{"include_profile": false {options}}}}}"#
    );
    parse(&doc).unwrap().into_problem(&|_| Err("no files".into())).unwrap()
}

/// The research course: 10 × 1 km alternating +5 % / −5 % (the bundled file).
fn research() -> String {
    include_str!("../courses/research-10km.json").to_string()
}

const RESEARCH_LIMITS: &str = r#"{"mean_power_w": 289, "max_power_w": 318, "min_power_w": 260}"#;

fn optimal(problem: &Problem) -> Plan {
    let plan = plan(problem).unwrap();
    assert_eq!(plan.strategy, "optimal");
    let solver = plan.solver.as_ref().unwrap();
    assert!(solver.converged && solver.kkt_residual < 1e-6, "{solver:?}");
    plan
}

fn powers(plan: &Plan) -> Vec<f64> {
    plan.intervals.iter().map(|i| i.power_w).collect()
}

/// Time and metrics of a per-interval power plan, from the plan's own start speed.
fn ride(problem: &Problem, powers: &[f64]) -> RideMetrics {
    let (ride, _) = evaluate(problem, &PowerProfile::per_interval(problem.options.cue_interval_m, powers)).unwrap();
    RideMetrics::of(&ride, &PowerTrace::from_ride(&ride), None)
}

/// The problem of request `doc` and its optimal plan, which keeps every
/// limit and beats both baselines.
fn optimal_that_keeps_and_beats(doc: &str) -> (Problem, Plan) {
    let p = parse(doc).unwrap().into_problem(&|_| Err("no files".into())).unwrap();
    let plan = optimal(&p);
    assert!(plan.limits.iter().all(|l| l.satisfied), "{:?}", plan.limits);
    assert!(plan.baselines.iter().all(|b| b.time_saved_s > 0.0), "{:?}", plan.baselines);
    (p, plan)
}

/// A per-interval plan of a CP/W′ problem ridden from its own default
/// start: its figures, W′ balance included, and its time.
fn ridden_with_w_prime(problem: &Problem, powers: &[f64]) -> (RideMetrics, f64) {
    let (ride, _) = evaluate(problem, &PowerProfile::per_interval(problem.options.cue_interval_m, powers)).unwrap();
    (RideMetrics::of(&ride, &PowerTrace::from_ride(&ride), problem.limits.w_prime.as_ref()), ride.time_s())
}

/// Asserts that no ±2 W change of one interval of `best` (kept within
/// 0..=`max_w`) that `judge` finds feasible rides faster than `t_best_s`
/// less `slack_s`; `judge` gives (feasible, time). Returns how many were feasible.
fn no_single_change_is_faster(best: &[f64], max_w: f64, t_best_s: f64, slack_s: f64, judge: impl Fn(&[f64]) -> (bool, f64)) -> usize {
    let mut tried = 0;
    for i in 0..best.len() {
        for delta in [-2.0, 2.0] {
            let mut trial = best.to_vec();
            trial[i] = (trial[i] + delta).clamp(0.0, max_w);
            let (ok, t) = judge(&trial);
            if ok {
                tried += 1;
                assert!(t >= t_best_s - slack_s, "changing interval {i} by {delta} W is faster: {t} < {t_best_s}");
            }
        }
    }
    tried
}

/// The published case: 289 W constant is 1048.0 s here (1047 s published);
/// the optimum under mean 289 W within 260–318 W is 1026.72 s, saving 21.3 s.
#[test]
fn reproduces_the_research_course() {
    let p = problem(&research(), RESEARCH_LIMITS, "");
    let plan = optimal(&p);
    assert!((plan.predicted_time_s - 1026.72).abs() < 0.01, "{}", plan.predicted_time_s);
    assert!((plan.summary.mean_power_w - 289.0).abs() < 1e-6);
    let constant = plan.baselines.iter().find(|b| b.strategy == "constant").unwrap();
    assert!((constant.predicted_time_s - 1048.02).abs() < 0.01, "{constant:?}");
    assert!((constant.time_saved_s - 21.30).abs() < 0.01, "{constant:?}");
    let steady = plan.baselines.iter().find(|b| b.strategy == "steady_speed").unwrap();
    assert!(steady.time_saved_s > 4.0, "{steady:?}");
    // Climbs at the ceiling, descents at the floor.
    let p = powers(&plan);
    assert!((p[5] - 318.0).abs() < 1e-6 && (p[18] - 260.0).abs() < 1e-6, "{:?}", &p[..20]);
}

/// No small feasible shift of power between two intervals — the second
/// re-set so the mean stays at its limit, both inside the bounds — is faster.
#[test]
fn no_feasible_pair_perturbation_is_faster() {
    let course = r#"{"segments": [{"length_m": 700, "grade": 0.0}, {"length_m": 900, "grade": 0.04}, {"length_m": 800, "grade": -0.03}, {"length_m": 600, "grade": 0.01}]}"#;
    let p = problem(course, r#"{"mean_power_w": 280, "max_power_w": 360, "min_power_w": 150}"#, "");
    let plan = optimal(&p);
    let best = powers(&plan);
    let base = ride(&p, &best).time_s;
    assert!((base - plan.predicted_time_s).abs() < 1e-9);
    let n = best.len();
    let mut tried = 0;
    for i in 0..n {
        for j in [(i + 3) % n, (i + 11) % n, (i + 20) % n] {
            for delta in [-4.0, -0.5, 0.5, 4.0] {
                let mut trial = best.clone();
                trial[i] += delta;
                if !(150.0..=360.0).contains(&trial[i]) {
                    continue;
                }
                // Secant on P_j for mean power = 280 W.
                let mean_err = |pj: f64| {
                    let mut t = trial.clone();
                    t[j] = pj;
                    ride(&p, &t).mean_power_w - 280.0
                };
                let (mut a, mut b) = (best[j] - delta, best[j] - 1.5 * delta);
                let (mut fa, mut fb) = (mean_err(a), mean_err(b));
                for _ in 0..30 {
                    if (fb - fa).abs() < 1e-14 {
                        break;
                    }
                    let c = b - fb * (b - a) / (fb - fa);
                    (a, fa, b) = (b, fb, c);
                    fb = mean_err(b);
                    if fb.abs() < 1e-10 {
                        break;
                    }
                }
                trial[j] = b;
                if !(150.0..=360.0).contains(&trial[j]) || fb.abs() > 1e-8 {
                    continue;
                }
                let t = ride(&p, &trial).time_s;
                assert!(t >= base - 1e-6, "shifting {delta} W to interval {i} from {j} is faster: {t} < {base}");
                tried += 1;
            }
        }
    }
    assert!(tried > 50, "only {tried} feasible perturbations");
}

/// Flat, windless, only a mean-power limit: the optimum is constant power,
/// except at the ends — the last metres are coasted, since speed at the
/// line is wasted and coasting lowers the time-weighted mean, and the first
/// intervals settle from the given start speed.
#[test]
fn on_a_flat_windless_road_the_optimum_is_constant_power() {
    let flat = r#"{"segments": [{"length_m": 6000, "grade": 0}]}"#;
    let plan = optimal(&problem(flat, r#"{"mean_power_w": 300}"#, ""));
    let n = plan.intervals.len();
    let interior = &plan.intervals[8..n - 8];
    let level = interior[0].power_w;
    for iv in interior {
        assert!((iv.power_w - level).abs() < 0.5, "interval {}: {} W vs {level} W", iv.index, iv.power_w);
    }
    assert!(plan.intervals[n - 1].power_w < 1e-6, "the last interval is coasted");
    let constant = plan.baselines.iter().find(|b| b.strategy == "constant").unwrap();
    assert!(constant.time_saved_s > 0.0 && constant.time_saved_pct < 1.0, "{constant:?}");
}

/// With a work limit and no bounds the interior of an undulating course is
/// ridden at (nearly) constant speed — Bos et al. (2024).
#[test]
fn with_only_a_work_limit_the_interior_is_ridden_at_constant_speed() {
    let segs: Vec<String> =
        (0..12).map(|i| format!(r#"{{"length_m": 480, "grade": {}}}"#, if i % 2 == 0 { 0.02 } else { -0.02 })).collect();
    let course = format!(r#"{{"segments": [{}]}}"#, segs.join(","));
    let plan = optimal(&problem(&course, r#"{"work_j": 150000}"#, r#", "start_speed_mps": 10"#));
    let interior: Vec<f64> = plan.intervals[12..60].iter().map(|i| i.expected_speed_mps).collect();
    let mean = interior.iter().sum::<f64>() / interior.len() as f64;
    let spread = interior.iter().fold(0.0_f64, |m, v| m.max((v - mean).abs()));
    assert!(spread / mean < 0.01, "interior speeds vary by {:.2} % about {mean:.3} m/s", 100.0 * spread / mean);
    assert!((plan.summary.work_j - 150_000.0).abs() < 1e-3);
}

/// A 30 s peak limit holds everywhere and costs time against the unlimited plan.
#[test]
fn a_peak_30s_limit_holds_and_costs_time() {
    let free = optimal(&problem(&research(), r#"{"mean_power_w": 289, "max_power_w": 400}"#, ""));
    let capped = optimal(&problem(&research(), r#"{"mean_power_w": 289, "max_power_w": 400, "peak_30s_w": 320}"#, ""));
    assert!(free.summary.max_30s_power_w > 330.0, "{}", free.summary.max_30s_power_w);
    assert!(capped.summary.max_30s_power_w <= 320.0 + 1e-4, "{}", capped.summary.max_30s_power_w);
    assert!(capped.predicted_time_s > free.predicted_time_s);
    assert!(capped.limits.iter().all(|l| l.satisfied), "{:?}", capped.limits);
}

/// A climb the rider cannot get up within max_power_w names the limit and the place.
#[test]
fn an_unclimbable_ramp_names_max_power_and_where() {
    let course = r#"{"segments": [{"length_m": 500, "grade": 0}, {"length_m": 400, "grade": 0.25}]}"#;
    let err = plan(&problem(course, r#"{"mean_power_w": 150, "max_power_w": 160}"#, "")).unwrap_err().to_string();
    assert!(err.starts_with("/limits/max_power_w") && err.contains(" m"), "{err}");
}

/// A normalized-power limit holds (to the plan's own NP figure) and binds:
/// the plan is slower than under the mean limit alone, and still beats both
/// baselines under the same limits.
#[test]
fn a_normalized_power_limit_holds_and_binds() {
    let free = optimal(&problem(&research(), RESEARCH_LIMITS, ""));
    assert!(free.summary.normalized_power_w > 292.3, "{}", free.summary.normalized_power_w);
    let limits = r#"{"mean_power_w": 289, "normalized_power_w": 292, "max_power_w": 318, "min_power_w": 260}"#;
    let capped = optimal(&problem(&research(), limits, ""));
    assert!(capped.summary.normalized_power_w <= 292.0 + 1e-6, "{}", capped.summary.normalized_power_w);
    assert!(capped.summary.mean_power_w <= 289.0 + 1e-6);
    assert!(capped.predicted_time_s > free.predicted_time_s);
    assert!(capped.limits.iter().all(|l| l.satisfied), "{:?}", capped.limits);
    assert!(capped.baselines.iter().all(|b| b.time_saved_s > 0.0), "{:?}", capped.baselines);
}

/// A binding CP/W′ pair: the balance reaches zero and never goes below it,
/// intervals sit exactly at CP where the Skiba model has its kink, and no
/// feasible single-interval change of power is faster.
#[test]
fn a_binding_w_prime_limit_holds_and_the_answer_is_optimal() {
    let limits = r#"{"mean_power_w": 289, "max_power_w": 400, "cp_w": 280, "w_prime_j": 15000}"#;
    let p = problem(&research(), limits, "");
    let plan = optimal(&p);
    let lowest = plan.summary.min_w_prime_balance_j.unwrap();
    assert!(lowest > -1e-3 && lowest < 1.0, "lowest W′ balance {lowest} J");
    assert!(plan.limits.iter().all(|l| l.satisfied), "{:?}", plan.limits);
    assert!(plan.intervals.iter().any(|i| (i.power_w - 280.0).abs() < 1e-6), "no interval at CP");
    let best = powers(&plan);
    let (ride_best, _) = evaluate(&p, &PowerProfile::per_interval(80.0, &best)).unwrap();
    let wp = p.limits.w_prime.unwrap();
    let feasible = |powers: &[f64]| {
        let (ride, _) = evaluate(&p, &PowerProfile::per_interval(80.0, powers)).unwrap();
        let trace = PowerTrace::from_ride(&ride);
        let m = RideMetrics::of(&ride, &trace, Some(&wp));
        (m.min_w_prime_balance_j.unwrap() >= 0.0 && m.mean_power_w <= 289.0 + 1e-9, ride.time_s())
    };
    let tried = no_single_change_is_faster(&best, 400.0, ride_best.time_s(), 1e-6, feasible);
    assert!(tried > 10, "only {tried} feasible changes");
    // The default start speed, settled inside the optimiser here (CP/W′),
    // is the powers' own fixed point: riding them as any plan is ridden
    // gives the plan's start and time.
    let (_, start) = evaluate(&p, &PowerProfile::per_interval(80.0, &best)).unwrap();
    assert!((start - plan.start_speed_mps).abs() < 1e-7, "{start} against {}", plan.start_speed_mps);
    assert!((ride_best.time_s() - plan.predicted_time_s).abs() < 1e-7, "{} against {}", ride_best.time_s(), plan.predicted_time_s);
}

/// The optimum does not depend on where the SQP starts: from the
/// steady-speed plan (the default), from constant power and from a
/// saw-tooth, the finish times agree to a microsecond.
#[test]
fn the_answer_does_not_depend_on_the_warm_start() {
    use velopace::optimize::{Start, StartSpeed, optimize};
    use velopace::sim::{Shooter, SimOptions};
    let p = problem(&research(), RESEARCH_LIMITS, r#", "start_speed_mps": 11"#);
    let reference = optimal(&p).predicted_time_s;
    let distance = p.course.distance_m();
    let breaks = p.options.interval_breaks_m(distance);
    let shooter = Shooter::new(&p.course, &p.rider, &p.environment, &breaks, &SimOptions::with_start_speed(11.0));
    let n = p.options.interval_count(distance);
    for warm in [vec![289.0; n], (0..n).map(|k| if k % 3 == 0 { 265.0 } else { 310.0 }).collect()] {
        let optimum = optimize(&shooter, StartSpeed::Fixed(11.0), &p.limits, Start::Powers(&warm)).unwrap();
        assert!(optimum.report.converged);
        let t = ride(&p, &optimum.powers_w).time_s;
        assert!((t - reference).abs() < 1e-6, "{t} vs {reference}");
    }
}

/// W′ limits on their own and tight, where branch rows pinned by the
/// augmentation and steps cut by the Maratos effect can stall an SQP short
/// of its tolerance: each converges, empties W′ and beats both baselines.
#[test]
fn w_prime_alone_and_tight_w_prime_converge() {
    for limits in [
        r#"{"cp_w": 280, "w_prime_j": 15000, "max_power_w": 500}"#,
        r#"{"mean_power_w": 289, "max_power_w": 400, "cp_w": 280, "w_prime_j": 8000}"#,
    ] {
        let plan = optimal(&problem(&research(), limits, ""));
        let lowest = plan.summary.min_w_prime_balance_j.unwrap();
        assert!(lowest > -1e-3 && lowest < 1.0, "{limits}: lowest W′ balance {lowest} J");
        assert!(plan.limits.iter().all(|l| l.satisfied), "{limits}: {:?}", plan.limits);
        assert!(plan.baselines.iter().all(|b| b.time_saved_s > 0.0), "{limits}: {:?}", plan.baselines);
    }
}

/// An optimum resumed at a slightly different start speed (what the default
/// start speed's fixed point does) converges in a quarter of the iterations of a fresh solve, W′
/// branches and all, to the optimum a fresh solve finds there.
#[test]
fn a_resumed_solve_matches_a_fresh_one() {
    use velopace::optimize::{Start, StartSpeed, optimize};
    use velopace::sim::{Shooter, SimOptions};
    let limits = r#"{"mean_power_w": 289, "max_power_w": 400, "cp_w": 280, "w_prime_j": 15000}"#;
    let p = problem(&research(), limits, "");
    let distance = p.course.distance_m();
    let breaks = p.options.interval_breaks_m(distance);
    let shooter = Shooter::new(&p.course, &p.rider, &p.environment, &breaks, &SimOptions::with_start_speed(0.0));
    let warm = vec![285.0; p.options.interval_count(distance)];
    let first = optimize(&shooter, StartSpeed::Fixed(11.0), &p.limits, Start::Powers(&warm)).unwrap();
    let resumed = optimize(&shooter, StartSpeed::Fixed(11.01), &p.limits, Start::Resume(&first.resume)).unwrap();
    let fresh = optimize(&shooter, StartSpeed::Fixed(11.01), &p.limits, Start::Powers(&warm)).unwrap();
    assert!(resumed.report.converged, "{:?}", resumed.report);
    assert!(4 * resumed.report.iterations <= fresh.report.iterations, "{:?} vs {:?}", resumed.report, fresh.report);
    let time = |powers: &[f64]| {
        let doc = r#", "start_speed_mps": 11.01"#;
        ride(&problem(&research(), limits, doc), powers).time_s
    };
    let (t_resumed, t_fresh) = (time(&resumed.powers_w), time(&fresh.powers_w));
    assert!((t_resumed - t_fresh).abs() < 1e-6, "{t_resumed} vs {t_fresh}");
}

/// W′ that cannot cover the course even at the floor power names the limit
/// and where W′ runs out.
#[test]
fn w_prime_that_cannot_cover_the_course_says_where_it_runs_out() {
    let flat = r#"{"segments": [{"length_m": 20000, "grade": 0}]}"#;
    let limits = r#"{"mean_power_w": 320, "min_power_w": 300, "cp_w": 280, "w_prime_j": 10000}"#;
    let err = plan(&problem(flat, limits, "")).unwrap_err().to_string();
    assert!(err.starts_with("/limits/w_prime_j") && err.contains("runs out at"), "{err}");
}

/// A step limit holds between every pair of neighbouring cues and costs time.
#[test]
fn a_step_limit_holds_between_neighbouring_cues() {
    let free = optimal(&problem(&research(), RESEARCH_LIMITS, ""));
    let limits = r#"{"mean_power_w": 289, "max_power_w": 318, "min_power_w": 260, "max_step_w": 15}"#;
    let stepped = optimal(&problem(&research(), limits, ""));
    let p = powers(&stepped);
    assert!(p.windows(2).all(|w| (w[1] - w[0]).abs() <= 15.0 + 1e-6), "{p:?}");
    assert!(stepped.predicted_time_s > free.predicted_time_s);
    assert!(stepped.limits.iter().all(|l| l.satisfied), "{:?}", stepped.limits);
}

/// The 40 km CP/W′ benchmark plan ends its branch rounds with intervals
/// still pressing across CP, and the smooth polish goes on from there to a
/// faster optimum. It must hold every limit, and no feasible ±2 W change of
/// one interval may beat it by more than 10⁻⁶ of the time.
#[test]
fn the_polished_w_prime_plan_is_one_no_single_change_beats() {
    let doc = format!(
        r#"{{"rider": {{"mass_kg": 78, "cda_m2": 0.24}}, "course": {}, "environment": {{"air_density_kg_m3": 1.2, "wind_speed_mps": 3, "wind_from_deg": 30}},
            "limits": {{"mean_power_w": 300, "max_power_w": 400, "peak_30s_w": 340, "cp_w": 290, "w_prime_j": 20000}},
            "options": {{"include_profile": false}}}}"#,
        include_str!("../courses/flat-40km-out-and-back.json")
    );
    let p = parse(&doc).unwrap().into_problem(&|_| Err("no files".into())).unwrap();
    let plan = optimal(&p);
    assert!(plan.limits.iter().all(|l| l.satisfied), "{:?}", plan.limits);
    let best = powers(&plan);
    let judge = |powers: &[f64]| {
        let (m, time_s) = ridden_with_w_prime(&p, powers);
        (m.min_w_prime_balance_j.unwrap() >= 0.0 && m.mean_power_w <= 300.0 + 1e-9 && m.max_30s_power_w <= 340.0 + 1e-9, time_s)
    };
    let (_, t_best) = judge(&best);
    let tried = no_single_change_is_faster(&best, 400.0, t_best, t_best * 1e-6, judge);
    assert!(tried > 50, "only {tried} feasible changes");
}

/// The 40 km plan with NP and CP/W′ limits: its branch optimum still has
/// intervals pressing across CP, and the smooth polish fails there, so the
/// branch answer stands (the fallback of `optimize::optimize` when the
/// polish fails). It must
/// converge, hold every limit, beat both baselines, and no feasible ±2 W
/// change of one interval may beat it by more than 10⁻⁶ of the time.
#[test]
fn the_np_and_w_prime_plan_on_40_km_holds_and_no_single_change_beats_it() {
    let doc = format!(
        r#"{{"rider": {{"mass_kg": 78, "cda_m2": 0.24}}, "course": {}, "environment": {{"air_density_kg_m3": 1.2, "wind_speed_mps": 3, "wind_from_deg": 30}},
            "limits": {{"normalized_power_w": 305, "max_power_w": 400, "cp_w": 295, "w_prime_j": 15000}},
            "options": {{"include_profile": false}}}}"#,
        include_str!("../courses/flat-40km-out-and-back.json")
    );
    let (p, plan) = optimal_that_keeps_and_beats(&doc);
    let best = powers(&plan);
    let judge = |powers: &[f64]| {
        let (m, time_s) = ridden_with_w_prime(&p, powers);
        (m.min_w_prime_balance_j.unwrap() >= 0.0 && m.normalized_power_w <= 305.0 + 1e-9, time_s)
    };
    let (_, t_best) = judge(&best);
    let tried = no_single_change_is_faster(&best, 400.0, t_best, t_best * 1e-6, judge);
    assert!(tried > 50, "only {tried} feasible changes");
}

/// A cue interval that holds a crest and the descent after it: its power is
/// spent mostly going down, and under a time-weighted mean every second
/// crawled over the top adds to the budget spent elsewhere, so easing off
/// pays all the way down to the stall. The optimum rides over the crest on
/// the speed floor (1.01 m/s) — converged, and never slower than the floor.
#[test]
fn a_crest_is_crawled_over_on_the_speed_floor() {
    let doc = r#"{"rider": {"mass_kg": 76, "cda_m2": 0.27},
        "course": {"segments": [{"length_m": 500, "grade": 0.0}, {"length_m": 470, "grade": 0.12}, {"length_m": 600, "grade": -0.08}]},
        "environment": {"air_density_kg_m3": 1.2}, "limits": {"mean_power_w": 230, "max_power_w": 450}, "options": {"include_profile": false}}"#;
    let p = parse(doc).unwrap().into_problem(&|_| Err("no files".into())).unwrap();
    let plan = optimal(&p);
    let (ride, _) = evaluate(&p, &PowerProfile::per_interval(p.options.cue_interval_m, &powers(&plan))).unwrap();
    let slowest = ride.steps.iter().min_by(|a, b| a.end_speed_mps.total_cmp(&b.end_speed_mps)).unwrap();
    assert!((slowest.end_speed_mps - SPEED_FLOOR_MPS).abs() < 1e-6, "slowest {} m/s at {} m", slowest.end_speed_mps, slowest.end_m);
    assert!((slowest.end_m - 970.0).abs() < 1e-6, "slowest at {} m, not the crest", slowest.end_m);
    assert!(plan.baselines.iter().all(|b| b.time_saved_s > 0.0), "{:?}", plan.baselines);
}

/// A starting plan may crawl below the speed floor where the limits do not
/// make the rider: here the steady-speed plan coasts down into an 8.6 m
/// hairpin at the foot of a 4 % climb and crawls up from it at 41 W, below
/// 1 m/s. The floor stays at 1.01 m/s there (a ride at the rider's max
/// power clears it), the optimum keeps it at every cue, and the SQP does
/// not run along the propulsive force's cap at 1 m/s, on which it stalled.
#[test]
fn a_start_that_crawls_where_the_limits_need_not_leaves_the_floor_in_place() {
    let doc = r#"{"rider": {"mass_kg": 76, "cda_m2": 0.27},
        "course": {"segments": [
            {"length_m": 193.63769698964327, "grade": -0.05780962271058461, "heading_deg": 180},
            {"length_m": 519.0524302011637, "grade": 0.09431257049668851, "heading_deg": 132.36259283344998, "corner_radius_m": 11.18720470583038},
            {"length_m": 637.8166736794308, "grade": -0.06525298042866791, "heading_deg": 82.10603775608342, "corner_radius_m": 27.519558416595768},
            {"length_m": 555.5995567974651, "grade": 0.10154338203649188, "heading_deg": 84.12358938487625, "corner_radius_m": 13.592687744780173},
            {"length_m": 722.0934197550204, "grade": 0.1363358476342855, "heading_deg": 264.12358938487625},
            {"length_m": 312.9864174744965, "grade": 0.017658246952924922, "heading_deg": 264.12358938487625},
            {"length_m": 219.94694628906706, "grade": 0.07767739542678924, "heading_deg": 264.12358938487625},
            {"length_m": 407.7935284641414, "grade": 0.14037220370978346, "heading_deg": 84.12358938487625},
            {"length_m": 328.14076433143015, "grade": -0.04040080925340685, "heading_deg": 84.12358938487625, "corner_radius_m": 8.613547971625543},
            {"length_m": 554.1184551084021, "grade": 0.043604065297999234, "heading_deg": 264.12358938487625}]},
        "environment": {"air_density_kg_m3": 1.2, "wind_speed_mps": 4.855218199796496, "wind_from_deg": 250},
        "limits": {"mean_power_w": 219.89961332242808, "max_power_w": 439.4975635706495},
        "options": {"include_profile": false}}"#;
    let p = parse(doc).unwrap().into_problem(&|_| Err("no files".into())).unwrap();
    let plan = optimal(&p);
    let (ride, _) = evaluate(&p, &PowerProfile::per_interval(p.options.cue_interval_m, &powers(&plan))).unwrap();
    let cue_m = p.options.cue_interval_m;
    let at_cues: Vec<_> = ride.steps.iter().filter(|s| ((s.end_m / cue_m).round() * cue_m - s.end_m).abs() < 1e-6).collect();
    assert!(at_cues.len() > 50, "{} cue ends", at_cues.len());
    for s in at_cues {
        assert!(s.end_speed_mps > SPEED_FLOOR_MPS - 1e-6, "{} m/s at {} m", s.end_speed_mps, s.end_m);
    }
    assert!(plan.baselines.iter().all(|b| b.time_saved_s > 0.0), "{:?}", plan.baselines);
}

/// Under CP/W′ alone the plan's mean power is free, and with it the default
/// start, the flat steady speed at that mean: the optimum is the optimum
/// with the start tied in. Held only at its own start's fixed point, the
/// plan of this random road's W′ budget was certified 0.044 s slower than
/// constant power (its mean 3.4 W lower, its start slower). It must beat
/// constant power, and no feasible ±2 W change of one interval, ridden from
/// its own default start, may beat it.
#[test]
fn under_cp_w_prime_alone_the_optimum_weighs_what_its_mean_does_to_the_start() {
    let doc = r#"{"rider": {"mass_kg": 76, "cda_m2": 0.27}, "course": {"segments": [
            {"length_m": 268.6, "grade": 0.1444, "heading_deg": 323.9}, {"length_m": 427.5, "grade": -0.0277, "heading_deg": 316.6},
            {"length_m": 93.4, "grade": 0.1448, "heading_deg": 316.6, "corner_radius_m": 31.5}, {"length_m": 644.3, "grade": -0.0421, "heading_deg": 136.6},
            {"length_m": 229.2, "grade": -0.1378, "heading_deg": 140.0}, {"length_m": 85.5, "grade": -0.1176, "heading_deg": 150.8, "corner_radius_m": 7.7},
            {"length_m": 486.5, "grade": -0.1116, "heading_deg": 205.5}, {"length_m": 889.9, "grade": 0.0349, "heading_deg": 25.5, "corner_radius_m": 24.3}]},
        "environment": {"air_density_kg_m3": 1.2, "wind_speed_mps": 5.7, "wind_from_deg": 250},
        "limits": {"peak_30s_w": 238.4, "cp_w": 195.9, "w_prime_j": 19330}, "options": {"include_profile": false}}"#;
    let (p, plan) = optimal_that_keeps_and_beats(doc);
    let best = powers(&plan);
    let judge = |powers: &[f64]| {
        let (m, time_s) = ridden_with_w_prime(&p, powers);
        (m.min_w_prime_balance_j.unwrap() >= 0.0 && m.max_30s_power_w <= 238.4 + 1e-9, time_s)
    };
    let (_, t_best) = judge(&best);
    assert!((t_best - plan.predicted_time_s).abs() < 1e-6 * t_best, "{t_best} against {}", plan.predicted_time_s);
    let tried = no_single_change_is_faster(&best, 2000.0, t_best, t_best * 1e-7, judge);
    assert!(tried > 20, "only {tried} feasible changes");
}
