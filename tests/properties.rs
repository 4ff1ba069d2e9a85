//! Property tests: parsers never panic and keep what they read; physical
//! invariants hold for any reasonable rider and road.

use proptest::prelude::*;
use velopace::course::formats::{FileFormat, Recorded, fill_elevations};
use velopace::course::{Course, SegmentSpec, TrackOptions, TrackPoint};
use velopace::physics::{Environment, Rider, Wind};
use velopace::sim::{PowerProfile, SimOptions, simulate};

fn time(course: &Course, rider: &Rider, env: &Environment, power_w: f64, v0: f64) -> Option<f64> {
    simulate(course, rider, env, &PowerProfile::constant(power_w), &[], &SimOptions::with_start_speed(v0)).ok().map(|r| r.time_s())
}

fn segments() -> impl Strategy<Value = Vec<SegmentSpec>> {
    prop::collection::vec(
        (50.0..800.0f64, -0.08..0.08f64, 0.0..360.0f64, prop::option::of(4.0..60.0f64)).prop_map(|(length_m, grade, heading, corner)| {
            SegmentSpec { length_m, grade, heading_deg: Some(heading), crr: None, corner_radius_m: corner }
        }),
        1..6,
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn more_power_is_never_slower(segs in segments(), p in 150.0..400.0f64, extra in 1.0..100.0f64, wind in 0.0..8.0f64, from in 0.0..360.0f64) {
        let course = Course::from_segments(&segs).unwrap();
        let rider = Rider::with_defaults(78.0, 0.25);
        let env = Environment { air_density_kg_m3: 1.2, wind: Wind::constant(wind, from) };
        if let (Some(slow), Some(fast)) = (time(&course, &rider, &env, p, 9.0), time(&course, &rider, &env, p + extra, 9.0)) {
            prop_assert!(fast <= slow + 1e-9, "{fast} > {slow}");
        }
    }

    #[test]
    fn more_mass_is_slower_uphill(len in 200.0..2000.0f64, grade in 0.02..0.12f64, p in 200.0..400.0f64, m in 55.0..95.0f64, dm in 1.0..20.0f64) {
        let course = Course::from_segments(&[SegmentSpec { length_m: len, grade, heading_deg: None, crr: None, corner_radius_m: None }]).unwrap();
        let env = Environment::default();
        let light = time(&course, &Rider::with_defaults(m, 0.3), &env, p, 5.0).unwrap();
        let heavy = time(&course, &Rider::with_defaults(m + dm, 0.3), &env, p, 5.0).unwrap();
        prop_assert!(heavy > light);
    }

    #[test]
    fn elapsed_time_and_distance_only_grow(segs in segments(), p in 100.0..450.0f64, v0 in 0.0..14.0f64) {
        let course = Course::from_segments(&segs).unwrap();
        let rider = Rider::with_defaults(75.0, 0.25);
        if let Ok(ride) = simulate(&course, &rider, &Environment::default(), &PowerProfile::constant(p), &[], &SimOptions::with_start_speed(v0)) {
            prop_assert!(ride.steps.windows(2).all(|w| w[1].start_m == w[0].end_m && w[1].start_s == w[0].end_s));
            prop_assert!(ride.steps.iter().all(|s| s.end_m > s.start_m && s.end_s > s.start_s && s.end_speed_mps > 0.0));
            prop_assert!((ride.distance_m() - course.distance_m()).abs() < 1e-6);
        }
    }

    #[test]
    fn gpx_round_trips_any_track(pts in prop::collection::vec((-60.0..60.0f64, -170.0..170.0f64, -100.0..3000.0f64), 1..40)) {
        let mut doc = String::from(r#"<?xml version="1.0"?><gpx version="1.1" creator="p" xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg>"#);
        for (lat, lon, ele) in &pts {
            doc.push_str(&format!(r#"<trkpt lat="{lat}" lon="{lon}"><ele>{ele}</ele></trkpt>"#));
        }
        doc.push_str("</trkseg></trk></gpx>");
        let read = FileFormat::Gpx.read(doc.as_bytes()).unwrap().points;
        let expected: Vec<TrackPoint> = pts.iter().map(|&(lat_deg, lon_deg, elevation_m)| TrackPoint { lat_deg, lon_deg, elevation_m }).collect();
        prop_assert_eq!(read, expected);
    }

    #[test]
    fn course_readers_never_panic_on_garbage(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        for format in [FileFormat::Gpx, FileFormat::Tcx, FileFormat::Fit] {
            let _ = format.read(&bytes);
            // The same bytes behind gzip's magic number, as a broken gzip stream.
            let _ = format.read(&[&[0x1f, 0x8b][..], &bytes].concat());
        }
        // Behind a well-formed FIT header, so that garbage reaches the
        // message decoder, not only the header check.
        let size = u32::try_from(bytes.len()).unwrap_or(u32::MAX).to_le_bytes();
        let header = [14, 0x20, 0x08, 0x08, size[0], size[1], size[2], size[3], b'.', b'F', b'I', b'T', 0, 0];
        let _ = FileFormat::Fit.read(&[&header[..], &bytes].concat());
    }

    #[test]
    fn filled_elevations_keep_the_recorded_ones_and_stay_between_them(
        pts in prop::collection::vec((-60.0..60.0f64, -170.0..170.0f64, -100.0..3000.0f64, any::<bool>()), 2..60),
        share in 0.0..0.1f64,
    ) {
        // Drop the elevation of some points, at most a tenth of them and never all.
        let drop = ((share * pts.len() as f64) as usize).min(pts.len() - 1);
        let dropped: Vec<bool> = pts.iter().map(|p| p.3).scan(0, |n, flag| { let d = flag && *n < drop; *n += usize::from(d); Some(d) }).collect();
        let recorded: Vec<Recorded> = pts.iter().zip(&dropped).map(|(&(lat_deg, lon_deg, e, _), &d)| Recorded { lat_deg, lon_deg, elevation_m: (!d).then_some(e) }).collect();
        let track = fill_elevations(&recorded).unwrap();
        prop_assert_eq!(track.filled_elevations, dropped.iter().filter(|&&d| d).count());
        let known: Vec<f64> = recorded.iter().filter_map(|p| p.elevation_m).collect();
        let (lo, hi) = known.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &e| (a.min(e), b.max(e)));
        for (p, r) in track.points.iter().zip(&recorded) {
            prop_assert_eq!((p.lat_deg, p.lon_deg), (r.lat_deg, r.lon_deg));
            match r.elevation_m {
                Some(e) => prop_assert_eq!(p.elevation_m, e),
                None => prop_assert!(p.elevation_m >= lo - 1e-9 && p.elevation_m <= hi + 1e-9),
            }
        }
    }

    #[test]
    fn request_parser_never_panics(text in "\\PC{0,200}") {
        let _ = velopace::request::parse(&text);
    }

    #[test]
    fn any_track_gives_a_course_of_its_length(steps in prop::collection::vec((0.0..0.002f64, 0.0..0.002f64, -5.0..5.0f64), 2..60)) {
        let mut pts = vec![TrackPoint { lat_deg: 45.0, lon_deg: 13.0, elevation_m: 100.0 }];
        for (dlat, dlon, de) in steps {
            let last = *pts.last().unwrap();
            pts.push(TrackPoint { lat_deg: last.lat_deg + dlat, lon_deg: last.lon_deg + dlon, elevation_m: last.elevation_m + de });
        }
        let length: f64 = pts.windows(2).map(|w| velopace::course::geo::haversine_m(w[0].lat_deg, w[0].lon_deg, w[1].lat_deg, w[1].lon_deg)).sum();
        match Course::from_track(&pts, &TrackOptions::default()) {
            Ok(course) => {
                prop_assert!((course.distance_m() - length).abs() < 1e-6 * length.max(1.0));
                prop_assert!(course.sections().iter().all(|s| s.grade.abs() <= 0.30 && s.length_m > 0.0));
            }
            Err(_) => prop_assert!(length < 1.0),
        }
    }
}
