//! Request validation: every course form, and the errors that name fields.

use velopace::request::{RequestError, parse};

fn build(doc: &str) -> Result<velopace::problem::Problem, RequestError> {
    parse(doc)?.into_problem(&|name| Err(format!("no file {name}")))
}

const RIDER: &str = r#""rider": {"mass_kg": 80, "cda_m2": 0.258}"#;
const POWER: &str = r#""power": {"constant_w": 250}"#;

#[test]
fn json_points_make_a_gps_course() {
    let pts: Vec<String> =
        (0..50).map(|i| format!(r#"{{"lat": {}, "lon": 13.0, "ele_m": {}}}"#, 45.0 + i as f64 * 0.0005, i as f64)).collect();
    let p = build(&format!(r#"{{{RIDER}, "course": {{"points": [{}], "smoothing_sigma_m": 0}}, {POWER}}}"#, pts.join(","))).unwrap();
    let d = p.course.distance_m();
    assert!((d - 49.0 * 0.0005_f64.to_radians() * 6_371_008.8).abs() < 1e-6, "{d}");
    assert!((p.course.summary().ascent_m - 49.0).abs() < 1e-6);
}

#[test]
fn a_profile_makes_a_course_taken_as_given() {
    let p = build(&format!(
        r#"{{{RIDER}, "course": {{"profile": [{{"distance_m": 0, "elevation_m": 10}}, {{"distance_m": 500, "elevation_m": 35}}]}}, {POWER}}}"#
    ))
    .unwrap();
    assert!((p.course.sections()[0].grade - 0.05).abs() < 1e-12);
}

#[test]
fn wind_on_a_course_without_headings_is_refused() {
    let err = build(&format!(
        r#"{{{RIDER}, "course": {{"segments": [{{"length_m": 500, "grade": 0}}]}}, "environment": {{"wind_speed_mps": 3, "wind_from_deg": 90}}, {POWER}}}"#
    ))
    .unwrap_err();
    assert_eq!(err.pointer, "/course");
}

#[test]
fn field_errors_name_their_pointer() {
    let seg = r#""course": {"segments": [{"length_m": 500, "grade": 0, "heading_deg": 0}]}"#;
    let cases = [
        (format!(r#"{{{RIDER}, "course": {{"segments": [{{"length_m": 500, "grade": 0.4}}]}}, {POWER}}}"#), "/course/segments/0/grade"),
        (format!(r#"{{{RIDER}, {seg}, "power": {{"per_interval_w": [250, 260]}}}}"#), "/power/per_interval_w"),
        (format!(r#"{{{RIDER}, {seg}, "power": {{"by_distance_w": [[10, 250]]}}}}"#), "/power/by_distance_w/0/0"),
        (format!(r#"{{{RIDER}, {seg}, "power": {{"constant_w": -5}}}}"#), "/power/constant_w"),
        (
            format!(r#"{{{RIDER}, {seg}, "environment": {{"air_density_kg_m3": 1.2, "temperature_c": 20}}, {POWER}}}"#),
            "/environment/air_density_kg_m3",
        ),
        (format!(r#"{{{RIDER}, {seg}, "limits": {{"cp_w": 250}}, {POWER}}}"#), "/limits/w_prime_j"),
        (format!(r#"{{{RIDER}, {seg}, "limits": {{"max_power_w": 200, "min_power_w": 250}}, {POWER}}}"#), "/limits/min_power_w"),
        (format!(r#"{{{RIDER}, {seg}}}"#), "/limits"),
        (format!(r#"{{{RIDER}, {seg}, "limits": {{"max_power_w": 300}}}}"#), "/limits"),
        (format!(r#"{{{RIDER}, {seg}, "options": {{"strategy": "constant"}}, {POWER}}}"#), "/options/strategy"),
        (format!(r#"{{"rider": {{"mass_kg": 80}}, {seg}, {POWER}}}"#), "/rider/cda_m2"),
        (format!(r#"{{{RIDER}, "course": {{"file": "x.gpx"}}, {POWER}}}"#), "/course/file"),
    ];
    for (doc, pointer) in cases {
        let err = build(&doc).unwrap_err();
        assert_eq!(err.pointer, pointer, "{err}");
    }
}
