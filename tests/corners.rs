//! The corner model's default is the data's: the lateral-acceleration limit
//! fitted to the sharp bends of the recorded rides in `tests/data`
//! (docs/corners.md), and what it makes the model ride.

use std::process::Command;
use velopace::course::formats::FileFormat;
use velopace::ride::corners::{Bend, bends, fit};

/// The rides the default is fitted on (tests/data/README.md): every
/// recording with positions and speeds but the one whose GPS jumps.
const FIT_RIDES: [&str; 7] = [
    "edge810-vector-2013-08-16.fit",
    "ardennes-4078723797.fit",
    "gc-road-2013-04-11.fit",
    "gc-road-2012-01-11.fit",
    "gc-garmin920-2016.fit",
    "gc-road-2013-07-16.fit",
    "urbanbiker-2019-04-18.gpx.gz",
];

fn path(name: &str) -> String {
    format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn all_bends() -> Vec<Bend> {
    let mut all = Vec::new();
    for name in FIT_RIDES {
        let bytes = std::fs::read(path(name)).unwrap();
        let recording = velopace::ride::read(FileFormat::from_path(name).unwrap(), &bytes).unwrap();
        let found = bends(&recording).unwrap();
        assert!(!found.bends.is_empty(), "{name}");
        all.extend(found.bends);
    }
    all
}

#[test]
fn the_default_lateral_limit_is_the_fit_to_recorded_rides() {
    let bends = all_bends();
    let fitted = fit(&bends).unwrap();
    // The independent reference (tools/reference/corner_check.py) finds the same bends.
    assert_eq!(fitted.bends, 97);
    assert!((fitted.max_lateral_accel_mps2 - 1.2747).abs() < 5e-5, "{}", fitted.max_lateral_accel_mps2);
    let default = velopace::physics::Rider::with_defaults(75.0, 0.3).lateral_accel_limit_mps2();
    assert!((fitted.max_lateral_accel_mps2 - default).abs() < 0.005, "fitted {} default {default}", fitted.max_lateral_accel_mps2);
    // Far below a 40° lean (8.2 m/s²): the lean angle is not what sets corner speeds.
    assert!(default < 0.25 * 9.80665 * 40f64.to_radians().tan());
}

#[test]
fn the_fitted_model_rides_each_class_of_bend_at_the_recorded_riders_speed() {
    let fitted = fit(&all_bends()).unwrap();
    let populated: Vec<_> = fitted.by_turn.iter().filter(|c| c.bends >= 10).collect();
    assert!(populated.len() >= 2, "{:?}", fitted.by_turn);
    for class in populated {
        assert!(
            (class.median_model_speed_mps - class.median_min_speed_mps).abs() < 0.5,
            "{}–{}°: model {} recorded {}",
            class.from_deg,
            class.to_deg,
            class.median_model_speed_mps,
            class.median_min_speed_mps
        );
    }
    // Sharper bends are tighter and slower, in the data and in the model.
    let c = &fitted.by_turn;
    assert!(c[0].median_radius_m > c[1].median_radius_m && c[0].median_min_speed_mps > c[1].median_min_speed_mps);
}

#[test]
fn a_u_turn_in_a_plan_is_taken_at_the_fitted_limit_and_lean_only_binds_below_it() {
    // Out and back along a 4 m-radius U-turn given as segments.
    let plan = |rider: serde_json::Value| {
        let request = serde_json::json!({
            "rider": rider,
            "course": {"segments": [
                {"length_m": 500, "grade": 0, "heading_deg": 0, "corner_radius_m": 4},
                {"length_m": 500, "grade": 0, "heading_deg": 180}
            ]},
            "power": {"constant_w": 250},
            "options": {"start_speed_mps": 10}
        });
        let out = Command::new(env!("CARGO_BIN_EXE_velopace"))
            .args(["plan", "-"])
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .and_then(|mut child| {
                use std::io::Write;
                child.stdin.take().unwrap().write_all(request.to_string().as_bytes())?;
                child.wait_with_output()
            })
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stdout));
        let plan: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let profile = &plan["profile"];
        let d = profile["distance_m"].as_array().unwrap();
        let v = profile["speed_mps"].as_array().unwrap();
        let at = d.iter().position(|x| x.as_f64().unwrap() >= 500.0).unwrap();
        v[at].as_f64().unwrap()
    };
    let fitted = (4.0 * 1.27_f64).sqrt();
    let v = plan(serde_json::json!({"mass_kg": 75, "cda_m2": 0.3}));
    assert!((v - fitted).abs() < 0.02, "{v} against {fitted}");
    let v = plan(serde_json::json!({"mass_kg": 75, "cda_m2": 0.3, "max_lateral_accel_mps2": 3.0}));
    assert!((v - 12f64.sqrt()).abs() < 0.02, "{v}");
    // A 5° lean allows less than the practical limit: the smaller binds.
    let v = plan(serde_json::json!({"mass_kg": 75, "cda_m2": 0.3, "max_lean_deg": 5}));
    assert!((v - (4.0 * 9.80665 * 5f64.to_radians().tan()).sqrt()).abs() < 0.02, "{v}");
}

#[test]
fn ride_corners_prints_the_bends_and_the_fit() {
    let out = Command::new(env!("CARGO_BIN_EXE_velopace"))
        .args(["ride", "corners", &path("edge810-vector-2013-08-16.fit"), &path("gc-road-2013-07-16.fit")])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rides = v["rides"].as_array().unwrap();
    assert_eq!(rides.len(), 2);
    let n: usize = rides.iter().map(|r| r["bends"].as_array().unwrap().len()).sum();
    assert_eq!(v["fit"]["bends"].as_u64().unwrap() as usize, n);
    for b in rides.iter().flat_map(|r| r["bends"].as_array().unwrap()) {
        let (r, speed, a) =
            (b["radius_m"].as_f64().unwrap(), b["min_speed_mps"].as_f64().unwrap(), b["lateral_accel_mps2"].as_f64().unwrap());
        assert!(b["turn_deg"].as_f64().unwrap() >= 45.0);
        assert!((a - speed * speed / r).abs() < 1e-9);
    }
    // A drawn course's made-up times are no rider's speeds: its bends are left out.
    let out = Command::new(env!("CARGO_BIN_EXE_velopace")).args(["ride", "corners", &path("porec-70.3-bike.gpx")]).output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["rides"][0]["implausible_speed"].as_u64().unwrap() >= 2, "{}", v["rides"][0]);
    for b in v["rides"][0]["bends"].as_array().unwrap() {
        assert!(b["min_speed_mps"].as_f64().unwrap() <= 30.0 && b["lateral_accel_mps2"].as_f64().unwrap() <= 9.80665, "{b}");
    }
    // A file without positions is refused with one line and exit 2.
    let out = Command::new(env!("CARGO_BIN_EXE_velopace")).args(["ride", "corners", &path("reference-times.txt")]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}
