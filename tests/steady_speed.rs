//! The `steady_speed` baseline of docs/model.md: hold a target speed with power
//! clipped to the bounds, the target chosen so the limits are met exactly.

use velopace::problem::Problem;
use velopace::request::parse;
use velopace::strategy::{constant_power_w, plan};

fn problem(course: &str, limits: &str, strategy: &str) -> Problem {
    let doc = format!(
        r#"{{"rider": {{"mass_kg": 80, "cda_m2": 0.258, "crr": 0.004, "drivetrain_efficiency": 1.0, "bearing_losses": false}},
            "course": {course}, "environment": {{"air_density_kg_m3": 1.22}},
            "limits": {limits}, "options": {{"strategy": "{strategy}", "include_profile": false}}}}"#
    );
    parse(&doc).unwrap().into_problem(&|_| Err("no files".into())).unwrap()
}

/// The research course: 10 × 1 km alternating +5 % / −5 % (the bundled file).
fn research() -> String {
    include_str!("../courses/research-10km.json").to_string()
}

#[test]
fn on_a_flat_windless_road_steady_speed_is_constant_power() {
    let flat = r#"{"segments": [{"length_m": 8000, "grade": 0}]}"#;
    let steady = plan(&problem(flat, r#"{"mean_power_w": 280}"#, "steady_speed")).unwrap();
    let constant = plan(&problem(flat, r#"{"mean_power_w": 280}"#, "constant")).unwrap();
    assert!((steady.predicted_time_s - constant.predicted_time_s).abs() < 1e-6 * constant.predicted_time_s);
    assert!(steady.intervals.iter().all(|i| (i.power_w - 280.0).abs() < 1e-5));
}

#[test]
fn on_the_research_course_it_meets_the_mean_exactly_and_beats_constant_power() {
    let limits = r#"{"mean_power_w": 289, "max_power_w": 318, "min_power_w": 260}"#;
    let steady = plan(&problem(&research(), limits, "steady_speed")).unwrap();
    let constant = plan(&problem(&research(), limits, "constant")).unwrap();
    assert!((steady.summary.mean_power_w - 289.0).abs() < 1e-4, "{}", steady.summary.mean_power_w);
    assert_eq!(constant_power_w(&problem(&research(), limits, "constant")).unwrap(), 289.0);
    // Climbs at the power that holds the target on +5 % (η = 1, no bearings),
    // descents at the 260 W floor (holding the target there needs less).
    let v = steady.target_speed_mps.unwrap();
    let slope = 0.05f64.atan();
    let hold = v * (0.5 * 1.22 * 0.258 * v * v + 0.004 * 80.0 * 9.80665 * slope.cos() + 80.0 * 9.80665 * slope.sin());
    let climb = &steady.intervals[5];
    let descent = &steady.intervals[18];
    assert!((climb.power_w - hold).abs() < 1e-9 && hold < 318.0, "{} vs {hold}", climb.power_w);
    assert!((descent.power_w - 260.0).abs() < 1e-9, "{}", descent.power_w);
    assert!(steady.predicted_time_s < constant.predicted_time_s - 5.0, "{} vs {}", steady.predicted_time_s, constant.predicted_time_s);
    assert!(steady.limits.iter().all(|l| l.satisfied));
}
