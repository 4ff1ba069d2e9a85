//! Course ingestion on real files (tests/data, provenance in its README),
//! against figures computed independently by tools/reference/course_check.py.

use velopace::course::formats::FileFormat;
use velopace::course::{Course, TrackOptions, TrackPoint};

fn data(name: &str) -> Vec<u8> {
    std::fs::read(format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

fn points(name: &str) -> Vec<TrackPoint> {
    FileFormat::from_path(name).unwrap().read(&data(name)).unwrap().points
}

fn course(name: &str) -> Course {
    Course::from_track(&points(name), &TrackOptions::default()).unwrap()
}

/// (file, points read, distance m, raw ascent m, processed ascent m)
const EXPECTED: [(&str, usize, f64, f64, f64); 6] = [
    ("porec-70.3-bike.gpx", 2076, 89_654.832, 610.510, 598.575),
    ("ardennes-4078723797.fit", 8357, 57_568.606, 1341.400, 1265.331),
    ("ardennes-4078723797.gpx", 8357, 57_570.535, 1340.600, 1265.458),
    ("edge810-vector-2013-08-16.fit", 4700, 41_383.889, 833.800, 500.594),
    // Its first 26 points have no elevation.
    ("urbanbiker-2019-04-18-first-400.gpx", 400, 3_147.421, 27.050, 25.110),
    // gzip-compressed; its GPS positions jump back and forth by 60–110 m.
    ("gc-road-14582164182.fit.gz", 2760, 68_269.910, 194.400, 47.963),
];

/// A recording whose first fixes lack elevation is a course all the same:
/// the points are filled in from their neighbours, counted in the course
/// summary, and the plan says so.
#[test]
fn a_recording_that_lacks_a_few_elevations_has_them_filled_in() {
    let name = "urbanbiker-2019-04-18-first-400.gpx";
    let track = FileFormat::Gpx.read(&data(name)).unwrap();
    assert_eq!(track.filled_elevations, 26);
    // Level with the first recorded elevation, as nothing comes before it.
    let first = track.points[26].elevation_m;
    assert!(track.points[..26].iter().all(|p| p.elevation_m == first), "{:?}", &track.points[..27]);
    let doc = format!(
        r#"{{"rider": {{"mass_kg": 78, "cda_m2": 0.27}}, "course": {{"file": "{name}"}}, "limits": {{"mean_power_w": 230}},
            "options": {{"include_profile": false}}}}"#
    );
    let problem = velopace::request::parse(&doc).unwrap().into_problem(&|n: &str| Ok(data(n))).unwrap();
    assert_eq!(problem.course.summary().filled_elevation_points, 26);
    let plan = velopace::strategy::plan(&problem).unwrap();
    assert_eq!(plan.warnings, ["26 course points had no elevation; they were filled in from their neighbours"]);
}

/// A track whose points mostly lack elevation is refused, naming the course
/// member and how many.
#[test]
fn a_track_mostly_without_elevation_is_refused() {
    let point = |i: usize| {
        let ele = if i % 4 == 1 { String::new() } else { format!("<ele>{}</ele>", 100 + i) };
        format!(r#"<trkpt lat="{}" lon="13.0">{ele}</trkpt>"#, 45.0 + i as f64 * 0.001)
    };
    let points: String = (0..12).map(point).collect();
    let gpx = format!(
        r#"<?xml version="1.0"?><gpx version="1.1" creator="t" xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg>{points}</trkseg></trk></gpx>"#
    );
    let doc = serde_json::json!({"rider": {"mass_kg": 78, "cda_m2": 0.27}, "course": {"gpx": gpx}, "limits": {"mean_power_w": 230}});
    let err = velopace::request::parse(&doc.to_string()).unwrap().into_problem(&|n: &str| Err(n.to_owned())).unwrap_err();
    assert_eq!(err.pointer, "/course/gpx");
    assert_eq!(err.message, "3 of 12 points have no elevation; at most a tenth can be filled in from their neighbours");
}

#[test]
fn every_real_file_parses_to_the_independently_computed_distance_and_ascent() {
    for (name, count, distance_m, raw_ascent_m, ascent_m) in EXPECTED {
        assert_eq!(points(name).len(), count, "{name}");
        let s = course(name).summary().clone();
        assert!((s.distance_m - distance_m).abs() < 0.01, "{name}: distance {} vs {distance_m}", s.distance_m);
        assert!((s.raw_ascent_m - raw_ascent_m).abs() < 0.01, "{name}: raw ascent {} vs {raw_ascent_m}", s.raw_ascent_m);
        assert!((s.ascent_m - ascent_m).abs() < 0.01, "{name}: ascent {} vs {ascent_m}", s.ascent_m);
        assert!((s.smoothing_ascent_change_m - (ascent_m - raw_ascent_m)).abs() < 0.02);
    }
}

#[test]
fn smoothing_takes_the_noise_out_of_a_noisy_recorded_track() {
    // The Edge 810 track's altitude is noisy: 834 m of raw "climbing" on a
    // ride whose device reported 537 m. Smoothed, it lands within 10 %.
    let s = course("edge810-vector-2013-08-16.fit").summary().clone();
    assert!(s.raw_ascent_m > 1.5 * 537.0);
    assert!((s.ascent_m - 537.0).abs() < 0.1 * 537.0, "{}", s.ascent_m);
    // Stronger smoothing removes more; none leaves the resampled raw profile.
    let opts = |sigma| TrackOptions { smoothing_sigma_m: sigma, ..TrackOptions::default() };
    let pts = points("edge810-vector-2013-08-16.fit");
    let ascent = |sigma| Course::from_track(&pts, &opts(sigma)).unwrap().summary().ascent_m;
    assert!(ascent(0.0) > ascent(20.0) && ascent(20.0) > ascent(50.0) && ascent(50.0) > ascent(100.0));
}

#[test]
fn the_same_ride_as_fit_and_as_gpx_gives_the_same_course() {
    let fit = course("ardennes-4078723797.fit");
    let gpx = course("ardennes-4078723797.gpx");
    let (a, b) = (fit.summary(), gpx.summary());
    assert!((a.distance_m - b.distance_m).abs() / a.distance_m < 1e-4);
    assert!((a.ascent_m - b.ascent_m).abs() < 2.0);
}

#[test]
fn a_tcx_of_the_same_points_gives_the_same_course_as_the_gpx() {
    let pts = points("porec-70.3-bike.gpx");
    let mut tcx = String::from(
        r#"<?xml version="1.0" encoding="UTF-8"?><TrainingCenterDatabase xmlns="http://www.garmin.com/xmlschemas/TrainingCenterDatabase/v2"><Courses><Course><Name>porec</Name><Track>"#,
    );
    for p in &pts {
        tcx.push_str(&format!(
            "<Trackpoint><Position><LatitudeDegrees>{}</LatitudeDegrees><LongitudeDegrees>{}</LongitudeDegrees></Position><AltitudeMeters>{}</AltitudeMeters></Trackpoint>",
            p.lat_deg, p.lon_deg, p.elevation_m
        ));
    }
    tcx.push_str("</Track></Course></Courses></TrainingCenterDatabase>");
    let from_tcx = FileFormat::Tcx.read(tcx.as_bytes()).unwrap().points;
    assert_eq!(from_tcx, pts);
}

#[test]
fn the_real_course_is_a_closed_loop_with_bends() {
    let c = course("porec-70.3-bike.gpx");
    let first = points("porec-70.3-bike.gpx")[0];
    let last = *points("porec-70.3-bike.gpx").last().unwrap();
    let gap = velopace::course::geo::haversine_m(first.lat_deg, first.lon_deg, last.lat_deg, last.lon_deg);
    assert!(gap < 200.0, "{gap}");
    let s = c.summary();
    assert!(s.max_grade < 0.15 && s.min_grade > -0.15);
    assert!(s.min_corner_radius_m.unwrap() < 15.0);
    assert!((c.sections()[0].length_m - 10.0).abs() < 0.01);
}
