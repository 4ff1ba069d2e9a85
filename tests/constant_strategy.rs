//! The `constant` strategy: the largest constant power each kind of limit
//! allows, and clear errors where the limits admit none.

use velopace::problem::Problem;
use velopace::request::parse;
use velopace::strategy::{PlanError, constant_power_w, plan};

fn problem(limits: &str) -> Problem {
    let doc = format!(
        r#"{{"rider": {{"mass_kg": 78, "cda_m2": 0.25}},
            "course": {{"segments": [{{"length_m": 3000, "grade": 0.03}}, {{"length_m": 3000, "grade": -0.02}}]}},
            "limits": {limits}, "options": {{"strategy": "constant", "include_profile": false}}}}"#
    );
    parse(&doc).unwrap().into_problem(&|_| Err("no files".into())).unwrap()
}

#[test]
fn mean_normalized_peak_and_max_limits_cap_a_constant_power_directly() {
    assert_eq!(constant_power_w(&problem(r#"{"mean_power_w": 300}"#)).unwrap(), 300.0);
    assert_eq!(constant_power_w(&problem(r#"{"normalized_power_w": 310, "max_power_w": 305}"#)).unwrap(), 305.0);
    assert_eq!(constant_power_w(&problem(r#"{"mean_power_w": 320, "peak_30s_w": 290}"#)).unwrap(), 290.0);
}

#[test]
fn a_work_limit_is_met_exactly() {
    let p = problem(r#"{"work_j": 150000}"#);
    let plan = plan(&p).unwrap();
    assert!((plan.summary.work_j - 150_000.0).abs() < 0.5, "{}", plan.summary.work_j);
    // A watt more would do more work than allowed.
    let power = constant_power_w(&p).unwrap();
    assert!((plan.summary.mean_power_w - power).abs() < 1e-6);
}

#[test]
fn the_cp_and_w_prime_pair_empties_w_prime_exactly_at_the_finish() {
    let p = problem(r#"{"cp_w": 260, "w_prime_j": 15000}"#);
    let plan = plan(&p).unwrap();
    let power = plan.summary.mean_power_w;
    // Above CP for the whole ride: (P − CP) · T = W′.
    assert!(((power - 260.0) * plan.predicted_time_s - 15_000.0).abs() < 0.5, "{power} W for {} s", plan.predicted_time_s);
    assert!(plan.summary.min_w_prime_balance_j.unwrap().abs() < 0.5);
    assert!(plan.limits.iter().all(|l| l.satisfied));
}

#[test]
fn the_tightest_of_several_limits_wins() {
    let loose = constant_power_w(&problem(r#"{"cp_w": 260, "w_prime_j": 15000}"#)).unwrap();
    let tight = constant_power_w(&problem(r#"{"cp_w": 260, "w_prime_j": 15000, "mean_power_w": 265}"#)).unwrap();
    assert!(loose > 265.0);
    assert_eq!(tight, 265.0);
}

#[test]
fn a_minimum_above_what_the_limits_allow_is_infeasible() {
    let err = constant_power_w(&problem(r#"{"mean_power_w": 250, "min_power_w": 260}"#)).unwrap_err();
    assert!(matches!(err, PlanError::Infeasible { limit: "min_power_w", .. }), "{err}");
    assert!(err.to_string().starts_with("/limits/min_power_w"));
}

#[test]
fn a_work_limit_alone_with_no_ceiling_is_refused_not_guessed() {
    let err = constant_power_w(&problem(r#"{"work_j": 900000000}"#)).unwrap_err();
    assert!(matches!(err, PlanError::Infeasible { limit: "work_j", .. }), "{err}");
}
