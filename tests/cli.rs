//! The `velopace plan` command end to end: good requests print a plan, bad
//! ones print one line naming the problem and exit with status 2.

use std::io::Write;
use std::process::{Command, Output, Stdio};

fn velopace(args: &[&str], stdin: &str) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_velopace"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // A command that refuses its arguments exits without reading its input.
    match child.stdin.take().unwrap().write_all(stdin.as_bytes()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => panic!("cannot write to velopace: {e}"),
        _ => {}
    }
    child.wait_with_output().unwrap()
}

fn plan_stdin(doc: &str) -> Output {
    velopace(&["plan", "-"], doc)
}

/// The one stderr line of a refused request.
fn refusal(out: &Output) -> String {
    assert_eq!(out.status.code(), Some(2), "stdout: {}", String::from_utf8_lossy(&out.stdout));
    assert!(out.stdout.is_empty());
    let err = String::from_utf8(out.stderr.clone()).unwrap();
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    err
}

/// The path of a database file that does not exist yet, in a directory of
/// its own for the test `name`.
fn fresh_database(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("velopace-cli-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let db = dir.join("velopace.db");
    let _ = std::fs::remove_file(&db);
    db
}

const RIDER: &str = r#""rider": {"mass_kg": 80, "cda_m2": 0.258}"#;
const SEGMENTS: &str = r#""course": {"segments": [{"length_m": 2000, "grade": 0.02, "heading_deg": 0}]}"#;

#[test]
fn the_bundled_example_prints_a_plan() {
    let out = velopace(&["plan", "examples/research-10km-constant.json"], "");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let plan: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let t = plan["predicted_time_s"].as_f64().unwrap();
    assert!(t > 900.0 && t < 1200.0, "{t}");
    assert_eq!(plan["intervals"].as_array().unwrap().len(), 125);
    // One constant power: every interval rounds to 290 W, so one merged cue.
    let cues = plan["cues"].as_array().unwrap();
    assert_eq!(cues.len(), 1);
    assert_eq!(cues[0]["target_w"], 290.0);
    assert!(cues[0]["text"].as_str().unwrap().starts_with("290 watts"));
}

#[test]
fn every_bundled_course_can_be_ridden() {
    for file in ["research-10km.json", "flat-40km-out-and-back.json", "porec-70.3-bike.gpx"] {
        let doc = format!(
            r#"{{{RIDER}, "course": {{"file": "courses/{file}"}}, "power": {{"constant_w": 250}}, "options": {{"include_profile": false}}}}"#
        );
        let out = plan_stdin(&doc);
        assert!(out.status.success(), "{file}: {}", String::from_utf8_lossy(&out.stderr));
    }
}

#[test]
fn the_constant_strategy_finds_the_largest_power_the_limits_allow() {
    let doc =
        format!(r#"{{{RIDER}, {SEGMENTS}, "limits": {{"mean_power_w": 300, "work_j": 60000}}, "options": {{"strategy": "constant"}}}}"#);
    let out = plan_stdin(&doc);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let plan: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let work = plan["summary"]["work_j"].as_f64().unwrap();
    let power = plan["summary"]["mean_power_w"].as_f64().unwrap();
    // The work limit binds (300 W for ~220 s would be ~66 kJ).
    assert!((work - 60_000.0).abs() < 1.0, "{work}");
    assert!(power < 300.0);
    assert_eq!(plan["strategy"], "constant");
}

#[test]
fn unknown_fields_are_named() {
    let err = refusal(&plan_stdin(&format!(r#"{{{RIDER}, {SEGMENTS}, "power": {{"constant_w": 250, "extra": 1}}}}"#)));
    assert!(err.contains("/power/extra") && err.contains("unknown field"), "{err}");
}

#[test]
fn nan_is_refused() {
    let err = refusal(&plan_stdin(&format!(r#"{{{RIDER}, {SEGMENTS}, "power": {{"constant_w": NaN}}}}"#)));
    assert!(err.contains("/power/constant_w"), "{err}");
}

#[test]
fn negative_mass_is_refused() {
    let doc = format!(r#"{{"rider": {{"mass_kg": -80, "cda_m2": 0.258}}, {SEGMENTS}, "power": {{"constant_w": 250}}}}"#);
    let err = refusal(&plan_stdin(&doc));
    assert!(err.contains("/rider/mass_kg"), "{err}");
}

#[test]
fn an_empty_course_is_refused() {
    let err = refusal(&plan_stdin(&format!(r#"{{{RIDER}, "course": {{"segments": []}}, "power": {{"constant_w": 250}}}}"#)));
    assert!(err.contains("/course/segments"), "{err}");
    let err = refusal(&plan_stdin(&format!(r#"{{{RIDER}, "course": {{}}, "power": {{"constant_w": 250}}}}"#)));
    assert!(err.contains("/course"), "{err}");
}

#[test]
fn a_gpx_without_elevation_is_refused() {
    let gpx = r#"<?xml version=\"1.0\"?><gpx version=\"1.1\" creator=\"t\" xmlns=\"http://www.topografix.com/GPX/1/1\"><trk><trkseg><trkpt lat=\"45\" lon=\"13\"></trkpt><trkpt lat=\"45.01\" lon=\"13\"></trkpt></trkseg></trk></gpx>"#;
    let err = refusal(&plan_stdin(&format!(r#"{{{RIDER}, "course": {{"gpx": "{gpx}"}}, "power": {{"constant_w": 250}}}}"#)));
    assert!(err.contains("/course/gpx") && err.contains("no elevation"), "{err}");
}

#[test]
fn a_stall_names_the_distance() {
    let doc = format!(
        r#"{{{RIDER}, "course": {{"segments": [{{"length_m": 400, "grade": 0}}, {{"length_m": 1000, "grade": 0.28}}]}}, "power": {{"constant_w": 120}}}}"#
    );
    let err = refusal(&plan_stdin(&doc));
    assert!(err.contains("stalls") && err.contains(" m"), "{err}");
}

/// The README's first command: the optimal plan for the research course.
#[test]
fn the_readme_example_prints_an_optimal_plan_with_baselines() {
    let out = velopace(&["plan", "examples/research-10km-optimal.json"], "");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let plan: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(plan["strategy"], "optimal");
    assert!((plan["predicted_time_s"].as_f64().unwrap() - 1026.72).abs() < 0.01);
    let saved: Vec<f64> = plan["baselines"].as_array().unwrap().iter().map(|b| b["time_saved_s"].as_f64().unwrap()).collect();
    assert!(saved.len() == 2 && saved.iter().all(|&s| s > 0.0), "{saved:?}");
}

#[test]
fn the_default_strategy_is_optimal_and_reports_its_solver() {
    let out =
        plan_stdin(&format!(r#"{{{RIDER}, {SEGMENTS}, "limits": {{"mean_power_w": 300}}, "options": {{"include_profile": false}}}}"#));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let plan: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(plan["strategy"], "optimal");
    assert_eq!(plan["solver"]["converged"], true);
    assert!(plan["solver"]["kkt_residual"].as_f64().unwrap() < 1e-6);
    assert!((plan["summary"]["mean_power_w"].as_f64().unwrap() - 300.0).abs() < 1e-3);
}

#[test]
fn a_floor_above_the_mean_is_refused_naming_it() {
    let err = refusal(&plan_stdin(&format!(r#"{{{RIDER}, {SEGMENTS}, "limits": {{"mean_power_w": 250, "min_power_w": 260}}}}"#)));
    assert!(err.contains(": /limits/min_power_w: 260 W is above"), "{err}");
}

#[test]
fn help_documents_the_request() {
    let out = velopace(&["plan", "--help"], "");
    let help = String::from_utf8(out.stdout).unwrap();
    for word in ["mass_kg", "segments", "wind_from_deg", "per_interval_w", "strategy", "exits with status 2"] {
        assert!(help.contains(word), "--help lacks {word}");
    }
}

/// The README's first command: `velopace serve` on an empty database prints
/// a key that works at once, with the bundled courses stored for it, and
/// SIGTERM stops it cleanly. `keys create` prints a key alone on stdout.
#[test]
fn serve_prints_a_working_key_and_keys_create_adds_one() {
    use std::io::{BufRead, BufReader, Read};
    let db = fresh_database("serve");
    let mut child = Command::new(env!("CARGO_BIN_EXE_velopace"))
        .args(["serve", "--addr", "127.0.0.1:0", "--database", db.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    stdout.read_line(&mut line).unwrap();
    let key = line.trim().strip_prefix("api key: ").unwrap_or_else(|| panic!("first line: {line:?}")).to_owned();
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let addr = loop {
        let mut log = String::new();
        assert!(stderr.read_line(&mut log).unwrap() > 0, "the server stopped before listening");
        if let Some(rest) = log.split("addr=").nth(1) {
            break rest.split_whitespace().next().unwrap().to_owned();
        }
    };
    let mut stream = std::net::TcpStream::connect(&addr).unwrap();
    write!(stream, "GET /v1/courses HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {key}\r\nConnection: close\r\n\r\n").unwrap();
    let mut reply = String::new();
    stream.read_to_string(&mut reply).unwrap();
    assert!(reply.starts_with("HTTP/1.1 200"), "{reply}");
    for name in ["research-10km", "flat-40km-out-and-back", "porec-70.3-bike"] {
        assert!(reply.contains(&format!("\"name\":\"{name}\"")), "{name} missing: {reply}");
    }
    let killed = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(killed.success());
    assert!(child.wait().unwrap().success(), "a graceful stop exits 0");

    let out = velopace(&["keys", "create", "--name", "coach", "--database", db.to_str().unwrap()], "");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let printed = String::from_utf8(out.stdout).unwrap();
    assert_eq!(printed.lines().count(), 1);
    assert!(printed.starts_with("vp_") && printed.trim().len() == 35, "{printed:?}");
}

/// An operator's key work: list every account's keys (never the keys), add
/// one to an account, revoke one, and refuse to revoke an account's last.
#[test]
fn keys_are_listed_added_and_revoked_but_never_the_last() {
    let db = fresh_database("keys");
    let db = db.to_str().unwrap();
    let ok = |args: &[&str]| {
        let out = velopace(args, "");
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap()
    };
    let first = ok(&["keys", "create", "--name", "club", "--database", db]);
    let rows = |listing: &str| listing.lines().skip(1).map(|l| l.split('\t').map(str::to_owned).collect::<Vec<_>>()).collect::<Vec<_>>();
    let listed = rows(&ok(&["keys", "list", "--database", db]));
    assert_eq!(listed.len(), 1);
    assert_eq!((listed[0][1].as_str(), listed[0][3].as_str()), ("club", "club"));
    assert!(!ok(&["keys", "list", "--database", db]).contains(first.trim()), "a listing never shows a key");
    let (account, first_id) = (listed[0][0].clone(), listed[0][2].clone());

    let refused = refusal(&velopace(&["keys", "revoke", &first_id, "--database", db], ""));
    assert!(refused.contains("only key") && refused.contains(&format!("--account {account}")), "{refused}");

    let second = ok(&["keys", "add", "--account", &account, "--name", "laptop", "--database", db]);
    assert!(second.starts_with("vp_") && second.trim() != first.trim());
    assert_eq!(rows(&ok(&["keys", "list", "--database", db])).len(), 2);
    ok(&["keys", "revoke", &first_id, "--database", db]);
    let left = rows(&ok(&["keys", "list", "--database", db]));
    assert_eq!(left.len(), 1);
    assert_eq!(left[0][3], "laptop");

    assert!(refusal(&velopace(&["keys", "add", "--account", "999", "--name", "x", "--database", db], "")).contains("no account 999"));
    assert!(refusal(&velopace(&["keys", "revoke", "999", "--database", db], "")).contains("no key 999"));
    assert!(refusal(&velopace(&["keys", "add", "--account", &account, "--name", " ", "--database", db], "")).contains("--name"));
}

/// `velopace export` turns the JSON `velopace plan` prints into a workout:
/// an ERG with a vertex pair per cue ending at the plan's finish, a ZWO
/// that parses; a relative format without `--ftp-w`, an unknown format or
/// input that is no plan get one line and status 2.
#[test]
fn a_plan_exports_from_the_command_line() {
    let planned = velopace(&["plan", "examples/research-10km-optimal.json"], "");
    assert!(planned.status.success(), "{}", String::from_utf8_lossy(&planned.stderr));
    let plan_json = String::from_utf8(planned.stdout).unwrap();
    let plan: serde_json::Value = serde_json::from_str(&plan_json).unwrap();
    let erg = velopace(&["export", "-", "--format", "erg"], &plan_json);
    assert!(erg.status.success(), "{}", String::from_utf8_lossy(&erg.stderr));
    let erg = String::from_utf8(erg.stdout).unwrap();
    let data: Vec<&str> = erg.split("[COURSE DATA]\n").nth(1).unwrap().lines().take_while(|l| !l.starts_with('[')).collect();
    assert_eq!(data.len(), 2 * plan["cues"].as_array().unwrap().len());
    let last_minutes: f64 = data.last().unwrap().split('\t').next().unwrap().parse().unwrap();
    assert!((last_minutes * 60.0 - plan["predicted_time_s"].as_f64().unwrap()).abs() < 0.01);
    let zwo = velopace(&["export", "-", "--format", "zwo", "--ftp-w", "300", "--name", "TT"], &plan_json);
    assert!(zwo.status.success());
    let text = String::from_utf8(zwo.stdout).unwrap();
    assert!(roxmltree::Document::parse(&text).is_ok() && text.contains("<name>TT</name>"));
    let fit = velopace(&["export", "-", "--format", "fit-workout"], &plan_json);
    assert!(fit.status.success());
    let records = fitparser::from_bytes(&fit.stdout).expect("a FIT file");
    let steps = records.iter().filter(|r| r.kind() == fitparser::profile::MesgNum::WorkoutStep).count();
    assert_eq!(steps, plan["cues"].as_array().unwrap().len());
    assert!(refusal(&velopace(&["export", "-", "--format", "mrc"], &plan_json)).contains("--ftp-w"));
    assert!(refusal(&velopace(&["export", "-", "--format", "fit"], &plan_json)).contains("--format"));
    assert!(refusal(&velopace(&["export", "-", "--format", "gpx"], &plan_json)).contains("plan REQUEST --export gpx"));
    let road = velopace(&["plan", "examples/porec-constant.json", "--export", "gpx"], "");
    assert!(road.status.success(), "{}", String::from_utf8_lossy(&road.stderr));
    let gpx = String::from_utf8(road.stdout).unwrap();
    let doc = roxmltree::Document::parse(&gpx).unwrap();
    // A constant plan: one cue, announced at the start of a 90 km track.
    assert_eq!(doc.descendants().filter(|n| n.has_tag_name("wpt")).count(), 1);
    assert!(doc.descendants().filter(|n| n.has_tag_name("trkpt")).count() > 1000);
    let course = velopace(&["plan", "examples/porec-constant.json", "--export", "fit-course"], "");
    assert!(course.status.success(), "{}", String::from_utf8_lossy(&course.stderr));
    let records = fitparser::from_bytes(&course.stdout).expect("a FIT course");
    assert_eq!(records.iter().filter(|r| r.kind() == fitparser::profile::MesgNum::CoursePoint).count(), 1);
    let direct = velopace(&["plan", "examples/research-10km-optimal.json", "--export", "erg"], "");
    assert_eq!(String::from_utf8(direct.stdout).unwrap(), erg, "plan --export is plan, then export");
    assert!(refusal(&velopace(&["plan", "examples/research-10km-optimal.json", "--export", "kml"], "")).contains("--export"));
    let no_route = refusal(&velopace(&["plan", "examples/research-10km-optimal.json", "--export", "gpx"], ""));
    assert!(no_route.contains("draws the route"), "a segments course has no positions: {no_route}");
    assert!(refusal(&velopace(&["export", "-", "--format", "csv"], "{\"rider\": {}}")).contains("not a plan document"));
}

#[test]
fn a_recorded_ride_reads_and_calibrates_from_the_command_line() {
    let out =
        velopace(&["ride", "summary", "tests/data/edge810-vector-2013-08-16.fit", "--cp-w", "240", "--w-prime-j", "18000", "--series"], "");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["samples"], 4700);
    assert!((report["figures"]["normalized_power_w"].as_f64().unwrap() - 300.5892).abs() < 1e-3);
    assert!(report["figures"]["lowest_w_prime_balance_j"].as_f64().unwrap() < 0.0);
    assert_eq!(report["series"]["power_w"].as_array().unwrap().len(), 4700);
    let out = velopace(&["ride", "calibrate", "tests/data/edge810-vector-2013-08-16.fit", "--mass-kg", "80"], "");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let found: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(found["cda_m2"].as_f64().unwrap() > 0.2 && found["cda_sd_m2"].as_f64().unwrap() > 0.0, "{found}");
    assert_eq!(found["rides"][0]["trace"]["virtual_elevation_m"].as_array().unwrap().len(), 4700);
    // Two rides predicted from their own power: each, and the errors over both.
    let out = velopace(
        &[
            "ride",
            "predict",
            "tests/data/ardennes-4078723797.fit",
            "tests/data/edge810-vector-2013-08-16.fit",
            "--mass-kg",
            "80",
            "--cda-m2",
            "0.35",
        ],
        "",
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let errors: Vec<f64> = report["rides"].as_array().unwrap().iter().map(|r| r["error_pct"].as_f64().unwrap()).collect();
    assert_eq!(report["rides"][1]["file"], "tests/data/edge810-vector-2013-08-16.fit");
    assert!((report["mean_absolute_error_pct"].as_f64().unwrap() - (errors[0].abs() + errors[1].abs()) / 2.0).abs() < 1e-9);
    for (args, names) in [
        (vec!["ride", "predict", "tests/data/gc-road-2012-01-11.fit", "--mass-kg", "80", "--cda-m2", "0.3"], "records no power"),
        (vec!["ride", "predict", "tests/data/edge810-vector-2013-08-16.fit", "--mass-kg", "80", "--cda-m2", "3"], "/rider/cda_m2"),
        (vec!["ride", "summary", "tests/data/README.md"], "a .fit, .tcx or .gpx"),
        (vec!["ride", "summary", "tests/data/no-such-ride.fit"], "cannot read"),
        (vec!["ride", "summary", "tests/data/gc-road-2012-01-11.fit", "--cp-w", "20", "--w-prime-j", "18000"], "--cp-w"),
        (
            vec!["ride", "calibrate", "tests/data/gc-road-2012-01-11.fit", "--mass-kg", "80"],
            "tests/data/gc-road-2012-01-11.fit: it records no power",
        ),
        (vec!["ride", "calibrate", "tests/data/edge810-vector-2013-08-16.fit", "--mass-kg", "8"], "--mass-kg"),
        (vec!["ride", "calibrate", "tests/data/edge810-vector-2013-08-16.fit"], "--mass-kg (or rider.mass_kg in --with) is needed"),
        (vec!["ride", "predict", "tests/data/edge810-vector-2013-08-16.fit", "--mass-kg", "80"], "--cda-m2"),
    ] {
        let line = refusal(&velopace(&args, ""));
        assert!(line.contains(names), "{args:?}: {line}");
    }
}

#[test]
fn ride_commands_take_the_rider_and_the_day_as_a_document() {
    let ride = "tests/data/edge810-vector-2013-08-16.fit";
    let json = |out: Output| -> serde_json::Value {
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    // The same rider and day by options and by a document on stdin.
    let by_options = json(velopace(
        &["ride", "predict", ride, "--mass-kg", "80", "--cda-m2", "0.4", "--crr", "0.005", "--air-density-kg-m3", "1.18"],
        "",
    ));
    let day = r#"{"rider": {"mass_kg": 80, "cda_m2": 0.4, "crr": 0.005}, "environment": {"air_density_kg_m3": 1.18}}"#;
    let by_document = json(velopace(&["ride", "predict", ride, "--with", "-"], day));
    assert_eq!(by_options["predicted_time_s"], by_document["predicted_time_s"]);
    // Options override the document's members; the document's weather sets the density.
    let heavier = json(velopace(&["ride", "predict", ride, "--with", "-", "--mass-kg", "90"], day));
    assert!(heavier["predicted_time_s"].as_f64() > by_document["predicted_time_s"].as_f64());
    let warm = r#"{"rider": {"mass_kg": 80, "wheel_inertia_kg_m2": 0.2}, "environment": {"temperature_c": 30, "altitude_m": 1500}}"#;
    let calibrated = json(velopace(&["ride", "calibrate", ride, "--with", "-"], warm));
    let rho = calibrated["rides"][0]["air_density_kg_m3"].as_f64().unwrap();
    assert!(rho > 0.95 && rho < 1.05 && calibrated["rides"][0]["air_density_from"] == "the given weather", "{rho}");
    // A temperature alone is taken at the ride's own altitude, as a prediction takes it.
    let cold =
        json(velopace(&["ride", "calibrate", ride, "--with", "-"], r#"{"rider": {"mass_kg": 80}, "environment": {"temperature_c": 0}}"#));
    let from = cold["rides"][0]["air_density_from"].as_str().unwrap();
    assert!(from.contains("0.0 °C") && from.contains("the ride's mean altitude"), "{from}");
    // The document's Crr is the prior the calibration holds.
    let held = json(velopace(&["ride", "calibrate", ride, "--with", "-"], r#"{"rider": {"mass_kg": 80, "crr": 0.008}}"#));
    assert_eq!(held["crr"], 0.008);
    // A part of the ride: its own distance, time and fit.
    let half = json(velopace(&["ride", "predict", ride, "--with", "-", "--from-s", "2349", "--to-s", "4699"], day));
    let (d_half, d_all) = (half["distance_m"].as_f64().unwrap(), by_document["distance_m"].as_f64().unwrap());
    assert!(d_half > 0.3 * d_all && d_half < 0.7 * d_all, "{d_half} of {d_all}");
    assert!(half["actual_time_s"].as_f64().unwrap() < 0.6 * by_document["actual_time_s"].as_f64().unwrap());
    let first = json(velopace(&["ride", "calibrate", ride, "--mass-kg", "80", "--to-s", "2349"], ""));
    assert!(first["rides"][0]["used_s"].as_f64().unwrap() < 2349.0);
    assert!(refusal(&velopace(&["ride", "calibrate", ride, "--mass-kg", "80", "--from-s", "9000"], "")).contains("fewer than two samples"));
    assert!(refusal(&velopace(&["ride", "calibrate", ride, "--mass-kg", "80", "--from-s", "50", "--to-s", "10"], "")).contains("--from-s"));
    // Refused with one line naming what is wrong.
    for (stdin, names) in [
        (r#"{"rider": {"mass_kg": 80}, "limits": {}}"#, "--with: /limits"),
        (r#"{"rider": {"mass_kg": 800}}"#, "/rider/mass_kg"),
        ("not json", "--with: not JSON"),
    ] {
        let line = refusal(&velopace(&["ride", "calibrate", ride, "--with", "-"], stdin));
        assert!(line.contains(names), "{stdin}: {line}");
    }
}

/// A PostgreSQL password never shows: not in `serve --help` (which lists
/// the environment's settings), not in the error of a database that does
/// not answer.
#[test]
fn database_passwords_never_show() {
    let url = "postgres://velopace:s3cret@127.0.0.1:1/velopace";
    let help = Command::new(env!("CARGO_BIN_EXE_velopace"))
        .args(["serve", "--help"])
        .env("DATABASE_URL", url)
        .env("VELOPACE_METRICS_KEY", "m3tric")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&help.stdout);
    assert!(help.status.success() && text.contains("--database"), "{text}");
    assert!(!text.contains("s3cret") && !text.contains("m3tric"), "{text}");
    let refused = velopace(&["keys", "list", "--database", url], "");
    let line = refusal(&refused);
    assert!(line.contains("velopace:***@127.0.0.1:1") && !line.contains("s3cret"), "{line}");
}
