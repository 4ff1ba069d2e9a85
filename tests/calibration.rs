//! Models from recorded rides: CdA and Crr by virtual elevation, recovered
//! from rides the engine itself rode with known values and held back where
//! a ride cannot tell them apart; and rides predicted from their own power.

use serde_json::{Value, json};
use velopace::course::formats::FileFormat;
use velopace::ride::{CalibrationInputs, PowerPlacement, Recording, calibrate, predict, read};

/// A ride of `request` (an evaluation of given powers) as the engine
/// predicts it, on a straight road north from (45°, 13°), written as a TCX
/// activity (one trackpoint per integration step) and read back.
fn ridden(request: Value) -> Recording {
    ridden_along(request, |_| 0.0)
}

/// [`ridden`], the road heading `heading_deg(distance)` from (45°, 13°).
fn ridden_along(request: Value, heading_deg: impl Fn(f64) -> f64) -> Recording {
    let problem = velopace::request::parse(&request.to_string()).unwrap().into_problem(&velopace::request::no_files).unwrap();
    let plan = serde_json::to_value(velopace::strategy::plan(&problem).unwrap()).unwrap();
    let p = &plan["profile"];
    let column = |name: &str| -> Vec<f64> { p[name].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect() };
    let (d, h, v, t, w) = (column("distance_m"), column("elevation_m"), column("speed_mps"), column("elapsed_s"), column("power_w"));
    let mut points = String::new();
    let (mut lat, mut lon) = (45.0_f64, 13.0_f64);
    for k in 0..d.len() {
        if k > 0 {
            let (step, heading) = (d[k] - d[k - 1], heading_deg(0.5 * (d[k] + d[k - 1])).to_radians());
            lat += step * heading.cos() / METRES_PER_DEGREE;
            lon += step * heading.sin() / (METRES_PER_DEGREE * lat.to_radians().cos());
        }
        // The profile's power is that of the step ending at each row; a sample's holds until the next.
        let power = w[(k + 1).min(d.len() - 1)];
        let ms = (t[k] * 1000.0).round() as u64;
        points.push_str(&format!(
            "<Trackpoint><Time>2020-06-01T{:02}:{:02}:{:02}.{:03}Z</Time><Position><LatitudeDegrees>{lat}</LatitudeDegrees><LongitudeDegrees>{lon}</LongitudeDegrees></Position>\
             <AltitudeMeters>{}</AltitudeMeters><DistanceMeters>{}</DistanceMeters><Extensions><TPX><Speed>{}</Speed><Watts>{power}</Watts></TPX></Extensions></Trackpoint>",
            8 + ms / 3_600_000,
            ms / 60_000 % 60,
            ms / 1000 % 60,
            ms % 1000,
            h[k],
            d[k],
            v[k]
        ));
    }
    let tcx = format!(
        "<TrainingCenterDatabase><Activities><Activity Sport=\"Biking\"><Lap><Track>{points}</Track></Lap></Activity></Activities></TrainingCenterDatabase>"
    );
    read(FileFormat::Tcx, tcx.as_bytes()).unwrap()
}

/// Metres per degree of latitude on the sphere the course pipeline measures with.
const METRES_PER_DEGREE: f64 = 6_371_008.8 * std::f64::consts::PI / 180.0;

fn inputs(mass_kg: f64) -> CalibrationInputs {
    CalibrationInputs {
        air_density_kg_m3: Some(1.2),
        ..CalibrationInputs::for_rider(&velopace::physics::Rider::with_defaults(mass_kg, 0.3), 0.004)
    }
}

/// A rolling road (±4 %) ridden at powers that change every few hundred metres.
fn rolling(cda_m2: f64, crr: f64) -> Value {
    let grades = [0.02, -0.03, 0.04, 0.0, -0.02, 0.03, -0.04, 0.01, 0.0, -0.01];
    let segments: Vec<Value> =
        (0..30).map(|k| json!({"length_m": 400.0 + 37.0 * f64::from(k % 7), "grade": grades[k as usize % 10]})).collect();
    let powers: Vec<Value> = (0..40).map(|k| json!([f64::from(k) * 300.0, 150.0 + 40.0 * f64::from((k * 7) % 9)])).collect();
    json!({"rider": {"mass_kg": 78, "cda_m2": cda_m2, "crr": crr},
           "course": {"segments": segments},
           "environment": {"air_density_kg_m3": 1.2},
           "options": {"start_speed_mps": 9},
           "power": {"by_distance_w": powers}})
}

#[test]
fn known_cda_and_crr_are_recovered_from_a_ride_the_engine_rode() {
    for (cda, crr) in [(0.25, 0.004), (0.32, 0.006)] {
        let found = calibrate(&[ridden(rolling(cda, crr))], &inputs(78.0)).unwrap();
        assert!(found.separable, "{:?}", found.notes);
        assert!((found.cda_m2 / cda - 1.0).abs() < 0.01, "CdA {} for {cda}", found.cda_m2);
        assert!((found.crr / crr - 1.0).abs() < 0.01, "Crr {} for {crr}", found.crr);
        assert!(found.rms_elevation_error_m < 0.05, "{}", found.rms_elevation_error_m);
        assert!(found.cda_sd_m2 < 0.01 * cda, "a clean ride's estimate is tight: ±{}", found.cda_sd_m2);
    }
}

#[test]
fn a_constant_wind_is_recovered_with_cda_and_crr() {
    // Round a 2 km square four times: every heading, into and with the wind.
    let grades = [0.02, -0.03, 0.04, 0.0, -0.02, 0.03, -0.04, 0.01];
    let heading = |s: f64| 90.0 * ((s / 500.0).floor() % 4.0);
    let segments: Vec<Value> =
        (0..16).map(|k| json!({"length_m": 500.0, "grade": grades[k % 8], "heading_deg": heading(500.0 * k as f64 + 1.0)})).collect();
    let powers: Vec<Value> = (0..27).map(|k| json!([f64::from(k) * 300.0, 150.0 + 40.0 * f64::from((k * 7) % 9)])).collect();
    let request = json!({"rider": {"mass_kg": 78, "cda_m2": 0.27, "crr": 0.005},
                         "course": {"segments": segments},
                         "environment": {"air_density_kg_m3": 1.2, "wind_speed_mps": 4, "wind_from_deg": 60},
                         "options": {"start_speed_mps": 9},
                         "power": {"by_distance_w": powers}});
    let ride = ridden_along(request, heading);
    let mut given = inputs(78.0);
    given.fit_wind = true;
    let found = calibrate(std::slice::from_ref(&ride), &given).unwrap();
    let wind = found.wind.expect("asked for");
    assert!((wind.wind_speed_mps - 4.0).abs() < 0.1 && (wind.wind_from_deg - 60.0).abs() < 2.0, "{wind:?}");
    assert!(wind.wind_speed_sd_mps < 0.2 && wind.wind_from_sd_deg < 5.0, "{wind:?}");
    assert!(found.separable, "{:?}", found.notes);
    assert!((found.cda_m2 / 0.27 - 1.0).abs() < 0.01, "CdA {}", found.cda_m2);
    assert!((found.crr / 0.005 - 1.0).abs() < 0.02, "Crr {}", found.crr);
    // Taken as still air, the same ride fits worse.
    let still = calibrate(&[ride], &inputs(78.0)).unwrap();
    assert!(still.wind.is_none());
    assert!(
        still.rms_elevation_error_m > 5.0 * found.rms_elevation_error_m,
        "{} against {}",
        still.rms_elevation_error_m,
        found.rms_elevation_error_m
    );
}

#[test]
fn a_flat_ride_at_constant_power_cannot_tell_cda_from_crr_so_crr_is_held() {
    let request = json!({"rider": {"mass_kg": 78, "cda_m2": 0.27, "crr": 0.005},
                         "course": {"segments": [{"length_m": 8000, "grade": 0.0}]},
                         "environment": {"air_density_kg_m3": 1.2},
                         "options": {"start_speed_mps": 10.5},
                         "power": {"constant_w": 230}});
    let mut given = inputs(78.0);
    given.crr_prior = 0.005;
    let found = calibrate(&[ridden(request)], &given).unwrap();
    assert!(!found.separable && found.crr_sd.is_none(), "{found:?}");
    assert_eq!(found.crr, 0.005);
    assert!(found.notes[0].contains("cannot tell CdA from Crr"), "{:?}", found.notes);
    // With the right Crr held, CdA itself is still found.
    assert!((found.cda_m2 / 0.27 - 1.0).abs() < 0.01, "{}", found.cda_m2);
}

#[test]
fn real_rides_calibrate_saying_what_was_used_and_left_out() {
    let ride = |file: &str| {
        let path = format!("{}/tests/data/{file}", env!("CARGO_MANIFEST_DIR"));
        read(FileFormat::from_path(file).unwrap(), &std::fs::read(path).unwrap()).unwrap()
    };
    let mut given = inputs(80.0);
    given.air_density_kg_m3 = None;
    let found = calibrate(&[ride("edge810-vector-2013-08-16.fit")], &given).unwrap();
    let used = &found.rides[0];
    assert!(used.air_density_from.contains("19.3 °C"), "{}", used.air_density_from);
    assert!(used.used_s > 4000.0 && used.excluded.stopped_s > 0.0 && used.excluded.braking_s > 0.0, "{:?}", used.excluded);
    assert!(found.cda_m2 > 0.2 && found.cda_m2 < 0.6 && found.cda_sd_m2 > 0.0, "{found:?}");
    let trace = &used.trace;
    assert_eq!(trace.time_s.len(), 4700);
    assert!(trace.virtual_elevation_m.iter().filter(|v| v.is_some()).count() > 4000);
    // Two rides of one rider: one fit over both, each ride's share reported.
    let both = calibrate(&[ride("ardennes-4078723797.fit"), ride("ardennes-4078723797.gpx")], &given).unwrap();
    assert_eq!(both.rides.len(), 2);
    // A ride without power cannot be used, and says which.
    let err = calibrate(&[ride("edge810-vector-2013-08-16.fit"), ride("gc-road-2012-01-11.fit")], &given).unwrap_err();
    assert_eq!(err.to_string(), "ride 1: it records no power");
}

#[test]
fn a_ride_the_engine_rode_is_predicted_from_its_own_power() {
    let rider = json!({"mass_kg": 78, "cda_m2": 0.27, "crr": 0.005});
    let air = json!({"air_density_kg_m3": 1.2});
    // On a flat road the replay is the ride, to rounding.
    let mut flat = rolling(0.27, 0.005);
    for segment in flat["course"]["segments"].as_array_mut().unwrap() {
        segment["grade"] = json!(0.0);
    }
    let p = predict(&ridden(flat), &rider, &air, PowerPlacement::Distance).unwrap();
    assert!(p.error_pct.abs() < 1e-3 && p.speed_rmse_mps < 1e-3, "{p:?}");
    // On the rolling road the course pipeline's 50 m smoothing of a GPS
    // track's elevation rounds its crests and dips: that alone parts them.
    let ride = ridden(rolling(0.27, 0.005));
    let p = predict(&ride, &rider, &air, PowerPlacement::Distance).unwrap();
    assert!(p.error_pct.abs() < 1.0, "{p:?}");
    assert!(p.speed_rmse_mps < 0.3, "{}", p.speed_rmse_mps);
    let (actual, predicted): (f64, f64) = (p.splits.iter().map(|s| s.actual_s).sum(), p.splits.iter().map(|s| s.predicted_s).sum());
    assert!((actual - p.actual_time_s).abs() < 1e-6 && (predicted - p.predicted_time_s).abs() < 1e-6);
    assert_eq!(p.splits.len(), (p.distance_m / 1000.0).ceil() as usize);
    // Placed by time, the same ride.
    let by_time = predict(&ride, &rider, &air, PowerPlacement::Time).unwrap();
    assert!(by_time.error_pct.abs() < 1.0, "{by_time:?}");
    // A CdA 10 % high: slower, by about what the engine says.
    let draggier = predict(&ride, &json!({"mass_kg": 78, "cda_m2": 0.297, "crr": 0.005}), &air, PowerPlacement::Distance).unwrap();
    assert!(draggier.error_pct - p.error_pct > 2.0 && draggier.error_pct - p.error_pct < 5.0, "{}", draggier.error_pct);
}

#[test]
fn a_recorded_ride_is_predicted_with_its_moving_time_and_splits() {
    let path = format!("{}/tests/data/ardennes-4078723797.fit", env!("CARGO_MANIFEST_DIR"));
    let ride = read(FileFormat::Fit, &std::fs::read(path).unwrap()).unwrap();
    let summary = velopace::ride::RideReport::of(&ride, None, false);
    let rider = json!({"mass_kg": 80, "cda_m2": 0.35});
    let p = predict(&ride, &rider, &json!({"air_density_kg_m3": 1.164}), PowerPlacement::Distance).unwrap();
    // The moving time from setting off to the last movement: the summary's, less the roll to a halt.
    assert!(
        p.actual_time_s <= summary.moving_time_s && p.actual_time_s > summary.moving_time_s - 30.0,
        "{} vs {}",
        p.actual_time_s,
        summary.moving_time_s
    );
    assert!(p.predicted_time_s > 0.5 * p.actual_time_s && p.predicted_time_s < 1.5 * p.actual_time_s, "{p:?}");
    assert_eq!(p.splits.len(), 58);
    // Out-of-range riders are the request's own refusals, by member.
    let err = predict(&ride, &json!({"mass_kg": 5, "cda_m2": 0.35}), &json!({}), PowerPlacement::Distance).unwrap_err();
    assert!(err.to_string().contains("/rider/mass_kg"), "{err}");
}
