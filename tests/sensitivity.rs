//! A plan's sensitivity (`options.sensitivity: true`): its derivatives
//! against the API's own finite differences, its re-ridden changes against
//! evaluations of the same powers, and the study's published table.

use serde_json::{Value, json};
use velopace::plan::Plan;

fn plan(request: &Value) -> Plan {
    let problem = velopace::request::parse(&request.to_string()).unwrap().into_problem(&|_| Err("no files".into())).unwrap();
    velopace::strategy::plan(&problem).unwrap()
}

fn research_course() -> Value {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/courses/research-10km.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// The changed parameter's member in a request: (path, value at factor or turn).
fn perturbed(base: &Value, parameter: &str, factor: f64, turn_deg: f64) -> Value {
    let mut r = base.clone();
    let scale = |v: &mut Value, f: f64| *v = json!(v.as_f64().unwrap() * f);
    match parameter {
        "cda_m2" => scale(&mut r["rider"]["cda_m2"], factor),
        "mass_kg" => scale(&mut r["rider"]["mass_kg"], factor),
        "crr" => scale(&mut r["rider"]["crr"], factor),
        "wind_speed_mps" => scale(&mut r["environment"]["wind_speed_mps"], factor),
        "wind_from_deg" => r["environment"]["wind_from_deg"] = json!(r["environment"]["wind_from_deg"].as_f64().unwrap() + turn_deg),
        "power_w" => {
            let powers: Vec<f64> = r["power"]["per_interval_w"].as_array().unwrap().iter().map(|p| p.as_f64().unwrap() * factor).collect();
            r["power"]["per_interval_w"] = json!(powers);
        }
        other => panic!("{other}"),
    }
    r
}

#[test]
fn the_derivatives_are_the_api_s_finite_differences_and_the_changes_its_evaluations() {
    let request = json!({
        "rider": {"mass_kg": 78, "cda_m2": 0.27, "crr": 0.0045},
        "course": research_course(),
        "environment": {"air_density_kg_m3": 1.2, "wind_speed_mps": 4, "wind_from_deg": 30},
        "limits": {"mean_power_w": 290, "max_power_w": 420},
        "options": {"sensitivity": true, "include_profile": false}
    });
    let optimal = plan(&request);
    let sensitivity = optimal.sensitivity.as_ref().expect("asked for");
    assert!((sensitivity.base_time_s - optimal.predicted_time_s).abs() < 1e-6 * optimal.predicted_time_s);
    let names: Vec<&str> = sensitivity.parameters.iter().map(|p| p.parameter).collect();
    assert_eq!(names, ["cda_m2", "mass_kg", "crr", "wind_speed_mps", "wind_from_deg", "power_w"]);
    // The same powers, evaluated through the API from the plan's own start.
    let powers: Vec<f64> = optimal.intervals.iter().map(|i| i.power_w).collect();
    let mut held = request.clone();
    held["limits"] = json!({});
    held["options"] = json!({"include_profile": false, "start_speed_mps": optimal.start_speed_mps});
    held["power"] = json!({"per_interval_w": powers});
    let time = |r: &Value| plan(r).predicted_time_s;
    assert!((time(&held) - sensitivity.base_time_s).abs() < 1e-6 * sensitivity.base_time_s);
    for p in &sensitivity.parameters {
        let turn = p.parameter == "wind_from_deg";
        let (plus, minus) = if turn {
            (perturbed(&held, p.parameter, 1.0, 0.05), perturbed(&held, p.parameter, 1.0, -0.05))
        } else {
            (perturbed(&held, p.parameter, 1.0005, 0.0), perturbed(&held, p.parameter, 0.9995, 0.0))
        };
        // Per 1 % (per degree for the wind's direction).
        let fd = (time(&plus) - time(&minus)) / 0.1;
        assert!((p.per_percent_s - fd).abs() < 2e-3 * fd.abs().max(0.01), "{}: exact {} fd {fd}", p.parameter, p.per_percent_s);
        assert!((p.per_percent_pct - 100.0 * p.per_percent_s / sensitivity.base_time_s).abs() < 1e-12);
        for c in &p.changes {
            let at = if turn {
                perturbed(&held, p.parameter, 1.0, c.change)
            } else {
                perturbed(&held, p.parameter, 1.0 + c.change / 100.0, 0.0)
            };
            let t = time(&at);
            let reported = c.time_s.unwrap();
            assert!((reported - t).abs() < 1e-6 * t, "{} {}: {reported} against {t}", p.parameter, c.change);
            assert!((c.delta_s.unwrap() - (reported - sensitivity.base_time_s)).abs() < 1e-9);
            // The derivative predicts the change to first order.
            let linear = p.per_percent_s * c.change;
            assert!(
                (c.delta_s.unwrap() - linear).abs() < 0.2 * linear.abs(),
                "{} {}: {} against {linear}",
                p.parameter,
                c.change,
                c.delta_s.unwrap()
            );
        }
    }
    // More drag, more mass, more rolling resistance, more headwind: slower; more power: faster.
    let per: Vec<f64> = sensitivity.parameters.iter().map(|p| p.per_percent_s).collect();
    assert!(per[0] > 0.0 && per[1] > 0.0 && per[2] > 0.0 && per[5] < 0.0, "{per:?}");
}

/// The study's Table 10.1 (SPEC §6): its 4 km course, 863 N rider, CdA 0.30,
/// base 354.3 s. The course's profile is not published; on a flat 4 km
/// out-and-back at the power that rides it in about that time the
/// percentages agree to a tenth or two of a point.
#[test]
fn the_study_s_table_on_a_flat_4_km_course() {
    let request = json!({
        "rider": {"mass_kg": 88, "cda_m2": 0.30},
        "course": {"segments": [{"length_m": 2000, "grade": 0, "heading_deg": 0}, {"length_m": 2000, "grade": 0, "heading_deg": 180}]},
        "environment": {"air_density_kg_m3": 1.2},
        "power": {"constant_w": 330},
        "options": {"sensitivity": true, "include_profile": false, "start_speed_mps": 0}
    });
    let p = plan(&request);
    let s = p.sensitivity.unwrap();
    assert!((s.base_time_s - 354.3).abs() < 0.01 * 354.3, "{}", s.base_time_s);
    let at = |name: &str, change: f64| {
        let param = s.parameters.iter().find(|q| q.parameter == name).unwrap();
        param.changes.iter().find(|c| c.change == change).unwrap().delta_pct.unwrap()
    };
    for (change, study) in [(-20.0, -6.1), (-10.0, -2.9), (10.0, 2.8), (20.0, 5.4)] {
        assert!((at("cda_m2", change) - study).abs() < 0.15, "CdA {change} %: {} against {study}", at("cda_m2", change));
    }
    for (change, study) in [(-10.0, -0.7), (-5.0, -0.4), (5.0, 0.4), (10.0, 0.8)] {
        assert!((at("mass_kg", change) - study).abs() < 0.1, "mass {change} %: {} against {study}", at("mass_kg", change));
    }
    // Calm air: no wind rows.
    assert!(s.parameters.iter().all(|q| !q.parameter.starts_with("wind")));
}

#[test]
fn without_the_option_no_sensitivity_and_a_wrong_one_is_refused() {
    let mut request = json!({
        "rider": {"mass_kg": 75, "cda_m2": 0.3},
        "course": {"segments": [{"length_m": 1000, "grade": 0.01}]},
        "power": {"constant_w": 250}
    });
    assert!(plan(&request).sensitivity.is_none());
    request["options"] = json!({"sensitivity": "yes"});
    let Err(e) = velopace::request::parse(&request.to_string()) else { panic!("accepted") };
    let e = e.to_string();
    assert!(e.contains("/options/sensitivity"), "{e}");
}
