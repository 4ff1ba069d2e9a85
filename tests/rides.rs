//! Recorded rides read from real files (tests/data, with provenance in its
//! README): the figures agree with `tools/reference/ride_check.py`, an
//! independent implementation of docs/rides.md (python-fitparse for FIT).

use velopace::course::formats::FileFormat;
use velopace::ride::{RideReport, read};

fn report(file: &str, w_prime: Option<(f64, f64)>) -> RideReport {
    let path = format!("{}/tests/data/{file}", env!("CARGO_MANIFEST_DIR"));
    let format = FileFormat::from_path(file).unwrap();
    RideReport::of(&read(format, &std::fs::read(path).unwrap()).unwrap(), w_prime, false)
}

/// What the reference printed for a file: samples, merged, elapsed, moving,
/// pauses, stops, then duration, work, mean, NP, best 30 s, max and the
/// lowest W′ balance at CP 240 W, W′ 18 kJ.
struct Expected {
    file: &'static str,
    counts: (usize, usize, usize, usize),
    elapsed_s: f64,
    moving_s: f64,
    figures: Option<(f64, f64, f64, f64, f64, f64, f64)>,
}

const EXPECTED: [Expected; 6] = [
    Expected {
        file: "edge810-vector-2013-08-16.fit",
        counts: (4700, 0, 0, 2),
        elapsed_s: 4699.0,
        moving_s: 4647.0,
        figures: Some((4699.0, 1_294_783.0, 275.5444, 300.5892, 445.1333, 619.0, -68_372.863)),
    },
    Expected {
        file: "gc-road-14582164182.fit.gz",
        counts: (2760, 0, 0, 3),
        elapsed_s: 2759.0,
        moving_s: 1631.0,
        figures: Some((2759.0, 394_547.0, 143.0036, 185.9492, 338.1667, 588.0, 12_043.170)),
    },
    Expected {
        file: "urbanbiker-2019-04-18-first-400.gpx",
        counts: (400, 0, 0, 0),
        elapsed_s: 438.001,
        moving_s: 438.001,
        figures: Some((438.001, 95_259.868, 217.4878, 270.2053, 415.7833, 618.0, 1795.113)),
    },
    Expected {
        file: "ardennes-4078723797.gpx",
        counts: (8357, 0, 0, 3),
        elapsed_s: 8356.0,
        moving_s: 8090.0,
        figures: Some((8356.0, 1_830_773.0, 219.0968, 267.1986, 418.0667, 1022.0, -83_806.630)),
    },
    Expected {
        file: "ardennes-4078723797.fit",
        counts: (8357, 0, 0, 3),
        elapsed_s: 8356.0,
        moving_s: 8090.0,
        figures: Some((8356.0, 1_830_773.0, 219.0968, 267.1986, 418.0667, 1022.0, -83_806.630)),
    },
    Expected { file: "gc-road-2012-01-11.fit", counts: (1155, 2, 33, 24), elapsed_s: 4016.0, moving_s: 2955.0, figures: None },
];

#[test]
fn real_rides_agree_with_the_reference() {
    for e in &EXPECTED {
        let r = report(e.file, Some((240.0, 18_000.0)));
        let name = e.file;
        assert_eq!((r.samples, r.merged_duplicates, r.pauses.len(), r.stops.len()), e.counts, "{name}");
        assert!((r.elapsed_s - e.elapsed_s).abs() < 1e-3 && (r.moving_time_s - e.moving_s).abs() < 1e-3, "{name}: {r:?}");
        match (e.figures, r.figures) {
            (None, None) => {}
            (Some((duration, work, mean, np, best30, max, lowest)), Some(f)) => {
                let close =
                    |got: f64, want: f64, tol: f64, what: &str| assert!((got - want).abs() <= tol, "{name} {what}: {got} vs {want}");
                close(f.duration_s, duration, 1e-3, "duration");
                close(f.work_j, work, 0.01, "work");
                close(f.mean_power_w, mean, 1e-3, "mean");
                close(f.normalized_power_w, np, 1e-3, "NP");
                close(f.max_30s_power_w, best30, 1e-3, "best 30 s");
                close(f.max_power_w, max, 1e-9, "max");
                close(f.lowest_w_prime_balance_j.unwrap(), lowest, 0.01, "lowest W′ balance");
            }
            (want, got) => panic!("{name}: figures {want:?} vs {got:?}"),
        }
    }
}

#[test]
fn a_gpx_missing_a_few_elevations_is_filled_and_counted_and_a_fit_and_its_gpx_agree() {
    let gpx = report("urbanbiker-2019-04-18-first-400.gpx", None);
    assert_eq!((gpx.filled_altitudes, gpx.samples_without_power), (26, 21));
    assert_eq!((gpx.distance_source, gpx.start_utc.as_str()), ("positions", "2019-04-18T14:12:19.000Z"));
    assert!((gpx.distance_m.unwrap() - 3147.421).abs() < 0.01, "the course pipeline's raw distance (tests/courses.rs)");
    // The same ride exported by its service as FIT and as GPX.
    let (fit, gpx) = (report("ardennes-4078723797.fit", None), report("ardennes-4078723797.gpx", None));
    assert_eq!((fit.distance_source, gpx.distance_source), ("recorded", "positions"));
    assert_eq!(fit.start_utc, gpx.start_utc);
    assert!((fit.distance_m.unwrap() - gpx.distance_m.unwrap()).abs() < 10.0, "{:?} vs {:?}", fit.distance_m, gpx.distance_m);
    assert_eq!(fit.figures.unwrap().work_j, gpx.figures.unwrap().work_j);
}

#[test]
fn files_that_are_not_rides_are_refused_by_name() {
    let refused = |format: FileFormat, bytes: &[u8]| read(format, bytes).unwrap_err().to_string();
    assert!(refused(FileFormat::Fit, b"not a fit file").starts_with("FIT:"));
    assert!(refused(FileFormat::Tcx, b"<gpx/>").contains("TrainingCenterDatabase"));
    assert_eq!(
        refused(FileFormat::Gpx, br#"<gpx><trk><trkseg><trkpt lat="1" lon="2"/></trkseg></trk></gpx>"#),
        "the file has no samples with a time"
    );
    let bad_time = br#"<gpx><trk><trkseg><trkpt lat="1" lon="2"><time>yesterday</time></trkpt></trkseg></trk></gpx>"#;
    assert!(refused(FileFormat::Gpx, bad_time).contains("point 0 has an unreadable time"));
}

#[test]
fn a_tcx_activity_with_power_and_duplicate_times() {
    let point = |t: &str, d: f64, w: f64| {
        format!(
            "<Trackpoint><Time>{t}</Time><Position><LatitudeDegrees>45</LatitudeDegrees><LongitudeDegrees>13</LongitudeDegrees></Position>\
             <AltitudeMeters>10</AltitudeMeters><DistanceMeters>{d}</DistanceMeters><Extensions><ns3:TPX><ns3:Speed>8</ns3:Speed><ns3:Watts>{w}</ns3:Watts></ns3:TPX></Extensions></Trackpoint>"
        )
    };
    let points = [
        point("2020-05-01T10:00:00+02:00", 0.0, 200.0),
        point("2020-05-01T08:00:01Z", 8.0, 300.0),
        point("2020-05-01T08:00:01Z", 8.0, 100.0),
        point("2020-05-01T08:00:02Z", 16.0, 250.0),
    ];
    let tcx = format!(
        r#"<TrainingCenterDatabase xmlns="http://www.garmin.com/xmlschemas/TrainingCenterDatabase/v2" xmlns:ns3="http://www.garmin.com/xmlschemas/ActivityExtension/v2"><Activities><Activity Sport="Biking"><Lap><Track>{}</Track></Lap></Activity></Activities></TrainingCenterDatabase>"#,
        points.concat()
    );
    let r = RideReport::of(&read(FileFormat::Tcx, tcx.as_bytes()).unwrap(), None, false);
    assert_eq!((r.samples, r.merged_duplicates, r.start_utc.as_str()), (3, 1, "2020-05-01T08:00:00.000Z"));
    let f = r.figures.unwrap();
    assert_eq!((f.duration_s, f.work_j), (2.0, 200.0 + 200.0), "the duplicates' mean, 200 W, holds over the second second");
    assert_eq!(r.distance_m, Some(16.0));
}
