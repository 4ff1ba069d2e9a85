//! The course as a TCX course (Garmin's TrainingCenterDatabase v2): one lap,
//! the route as track points timed at the plan's speeds, and each cue a
//! course point where it is announced — named by its target and number
//! (at most 10 characters, unique), with a track point of its own at the
//! same time, as head units match them.

use super::gpx::{RoutePoint, at};
use super::xml::escaped;
use super::{IntervalRow, Step};
use std::fmt::Write;

/// The plan's clock starts here (a course's times are relative; devices
/// race them as a virtual partner).
const START_DATE: (i64, i64, i64) = (2000, 1, 1);
/// Longest course name Garmin devices take.
const NAME_CHARS: usize = 15;

/// The planned elapsed time at `distance_m`: linear in distance within
/// each interval, the last ending at the predicted finish.
pub(super) fn elapsed_at(intervals: &[IntervalRow], finish_s: f64, distance_m: f64) -> f64 {
    let k = intervals.partition_point(|i| i.end_m <= distance_m).min(intervals.len() - 1);
    let i = &intervals[k];
    let end_s = intervals.get(k + 1).map_or(finish_s, |n| n.expected_elapsed_s);
    let u = ((distance_m - i.start_m) / (i.end_m - i.start_m)).clamp(0.0, 1.0);
    i.expected_elapsed_s + u * (end_s - i.expected_elapsed_s)
}

/// `seconds` after the start as an ISO 8601 UTC time, to the millisecond.
fn timestamp(seconds: f64) -> String {
    let ms = (seconds * 1000.0).round() as i64;
    let (days, ms) = (ms / 86_400_000, ms % 86_400_000);
    let (y, m, d) = START_DATE;
    let (h, min, s, milli) = (ms / 3_600_000, ms / 60_000 % 60, ms / 1000 % 60, ms % 1000);
    // Plans last hours, not months: the day of January is enough.
    format!("{y:04}-{m:02}-{:02}T{h:02}:{min:02}:{s:02}.{milli:03}Z", d + days)
}

/// The TCX file.
pub(super) fn write(steps: &[Step<'_>], route: &[RoutePoint], intervals: &[IntervalRow], finish_s: f64, name: &str) -> String {
    let time = |d: f64| timestamp(elapsed_at(intervals, finish_s, d));
    let position = |p: &RoutePoint| {
        format!(
            "<Position><LatitudeDegrees>{:.7}</LatitudeDegrees><LongitudeDegrees>{:.7}</LongitudeDegrees></Position>",
            p.lat_deg, p.lon_deg
        )
    };
    // The route's points and one at each cue's announce point, in order.
    let mut points: Vec<RoutePoint> = route.to_vec();
    points.extend(steps.iter().map(|s| at(route, s.announce_at_m)));
    points.sort_by(|a, b| a.distance_m.total_cmp(&b.distance_m));
    points.dedup_by(|later, kept| (later.distance_m - kept.distance_m).abs() < 1e-9);
    let (first, last) = (route[0], route[route.len() - 1]);
    let name: String = name.chars().take(NAME_CHARS).collect();
    let mut out = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    out.push_str("<TrainingCenterDatabase xmlns=\"http://www.garmin.com/xmlschemas/TrainingCenterDatabase/v2\">\n");
    let _ = writeln!(out, "  <Courses>\n    <Course>\n      <Name>{}</Name>", escaped(&name));
    let _ = writeln!(
        out,
        "      <Lap><TotalTimeSeconds>{finish_s:.3}</TotalTimeSeconds><DistanceMeters>{:.2}</DistanceMeters><BeginPosition>{}</BeginPosition><EndPosition>{}</EndPosition><Intensity>Active</Intensity></Lap>",
        last.distance_m,
        inner(&position(&first)),
        inner(&position(&last)),
    );
    out.push_str("      <Track>\n");
    for p in &points {
        let _ = writeln!(
            out,
            "        <Trackpoint><Time>{}</Time>{}<AltitudeMeters>{:.1}</AltitudeMeters><DistanceMeters>{:.2}</DistanceMeters></Trackpoint>",
            time(p.distance_m),
            position(p),
            p.elevation_m,
            p.distance_m
        );
    }
    out.push_str("      </Track>\n");
    for (k, s) in steps.iter().enumerate() {
        let p = at(route, s.announce_at_m);
        let _ = writeln!(
            out,
            "      <CoursePoint><Name>{}</Name><Time>{}</Time>{}<PointType>Generic</PointType><Notes>{}</Notes></CoursePoint>",
            point_name(s.target_w, k),
            time(p.distance_m),
            position(&p),
            escaped(s.text)
        );
    }
    out.push_str("    </Course>\n  </Courses>\n</TrainingCenterDatabase>\n");
    out
}

/// A cue's course point name: its target and its number, e.g. "P265 12".
fn point_name(target_w: f64, index: usize) -> String {
    format!("P{:.0} {}", target_w, index + 1)
}

/// The children of a `<Position>` element (a lap's begin and end use them).
fn inner(position: &str) -> &str {
    position.trim_start_matches("<Position>").trim_end_matches("</Position>")
}

#[cfg(test)]
mod tests {
    use super::super::tests::timeline;
    use super::*;

    fn route() -> Vec<RoutePoint> {
        let point = |distance_m: f64| RoutePoint { distance_m, lat_deg: 45.0 + distance_m / 111_195.0, lon_deg: 13.0, elevation_m: 5.0 };
        (0..=12).map(|k| point(500.0 * k as f64)).collect()
    }

    #[test]
    fn times_run_with_the_plan() {
        let t = timeline();
        assert_eq!(elapsed_at(&t.intervals, 600.0, 0.0), 0.0);
        assert_eq!(elapsed_at(&t.intervals, 600.0, 2000.0), 225.0);
        assert_eq!(elapsed_at(&t.intervals, 600.0, 6000.0), 600.0);
        assert_eq!(timestamp(3725.5), "2000-01-01T01:02:05.500Z");
        assert_eq!(timestamp(86_400.0 + 1.0), "2000-01-02T00:00:01.000Z");
    }

    /// Parsed as XML: names of at most 10 characters, unique; each course
    /// point's time is a track point's; times and distances run forward.
    #[test]
    fn course_points_sit_on_track_points() {
        let t = timeline();
        let text = write(&t.steps(), &route(), &t.intervals, t.predicted_time_s, "A very long course name");
        let doc = roxmltree::Document::parse(&text).expect("well-formed");
        let texts = |tag: &str, within: &str| -> Vec<String> {
            doc.descendants()
                .filter(|n| n.has_tag_name(within))
                .map(|n| n.descendants().find(|c| c.has_tag_name(tag)).and_then(|c| c.text()).unwrap().to_owned())
                .collect()
        };
        let track_times = texts("Time", "Trackpoint");
        let distances: Vec<f64> = texts("DistanceMeters", "Trackpoint").iter().map(|d| d.parse().unwrap()).collect();
        assert!(distances.windows(2).all(|w| w[1] > w[0]) && track_times.windows(2).all(|w| w[1] > w[0]));
        let names = texts("Name", "CoursePoint");
        assert_eq!(names, ["P300 1", "P250 2", "P320 3"]);
        for (time, name) in texts("Time", "CoursePoint").iter().zip(&names) {
            assert!(track_times.contains(time), "{name} at {time} is on no track point");
        }
        assert_eq!(texts("Name", "Course"), ["A very long cou"]);
        assert_eq!(track_times.last().unwrap(), "2000-01-01T00:10:00.000Z");
    }

    /// The TrainingCenterDatabase v2 schema's sequences for what a course
    /// file holds (`Course_t`, `CourseLap_t`, `Track_t`, `Trackpoint_t`,
    /// `Position_t`, `CoursePoint_t`).
    const TCX_V2: &[super::super::xml::Sequence] = &[
        ("TrainingCenterDatabase", &["Folders", "Activities", "Workouts", "Courses", "Author", "Extensions"], &[]),
        ("Courses", &["Course"], &[]),
        ("Course", &["Name", "Lap", "Track", "Notes", "CoursePoint", "Creator", "Extensions"], &["Name"]),
        (
            "Lap",
            &[
                "TotalTimeSeconds",
                "DistanceMeters",
                "BeginPosition",
                "BeginAltitudeMeters",
                "EndPosition",
                "EndAltitudeMeters",
                "AverageHeartRateBpm",
                "MaximumHeartRateBpm",
                "Intensity",
                "Cadence",
                "Extensions",
            ],
            &["TotalTimeSeconds", "DistanceMeters", "Intensity"],
        ),
        ("Track", &["Trackpoint"], &["Trackpoint"]),
        (
            "Trackpoint",
            &["Time", "Position", "AltitudeMeters", "DistanceMeters", "HeartRateBpm", "Cadence", "SensorState", "Extensions"],
            &["Time"],
        ),
        ("Position", &["LatitudeDegrees", "LongitudeDegrees"], &["LatitudeDegrees", "LongitudeDegrees"]),
        ("BeginPosition", &["LatitudeDegrees", "LongitudeDegrees"], &["LatitudeDegrees", "LongitudeDegrees"]),
        ("EndPosition", &["LatitudeDegrees", "LongitudeDegrees"], &["LatitudeDegrees", "LongitudeDegrees"]),
        (
            "CoursePoint",
            &["Name", "Time", "Position", "AltitudeMeters", "PointType", "Notes", "Extensions"],
            &["Name", "Time", "Position", "PointType"],
        ),
    ];

    /// The file keeps the schema's rules: its sequences, the simple types'
    /// lexical forms (xsd:dateTime, xsd:double, degrees in range), course
    /// point names as 1–10 character tokens, the course name 1–15, and a
    /// point type from the enumeration.
    #[test]
    fn the_file_keeps_the_tcx_schema() {
        let t = timeline();
        let text = write(&t.steps(), &route(), &t.intervals, t.predicted_time_s, "  Ronde  & co, a long name  ");
        let doc = roxmltree::Document::parse(&text).expect("well-formed");
        let namespace = "http://www.garmin.com/xmlschemas/TrainingCenterDatabase/v2";
        let broken = super::super::xml::sequence_violations(&doc, namespace, TCX_V2);
        assert!(broken.is_empty(), "{}", broken.join("\n"));
        let token = |text: &str, max: usize| {
            let collapsed = text.split_whitespace().collect::<Vec<_>>().join(" ");
            (1..=max).contains(&collapsed.chars().count())
        };
        let date_time = |text: &str| {
            let b = text.as_bytes();
            b.len() == 24
                && text.ends_with('Z')
                && b[4] == b'-'
                && b[7] == b'-'
                && b[10] == b'T'
                && b[13] == b':'
                && b[16] == b':'
                && b[19] == b'.'
        };
        for node in doc.descendants().filter(|n| n.is_element()) {
            let value = node.text().unwrap_or_default();
            let parent = node.parent_element().map(|p| p.tag_name().name()).unwrap_or_default();
            match node.tag_name().name() {
                "Time" => assert!(date_time(value), "{value}"),
                "TotalTimeSeconds" | "DistanceMeters" | "AltitudeMeters" => {
                    assert!(value.parse::<f64>().is_ok_and(f64::is_finite), "{value}")
                }
                "LatitudeDegrees" => assert!(value.parse::<f64>().is_ok_and(|v| (-90.0..=90.0).contains(&v)), "{value}"),
                "LongitudeDegrees" => assert!(value.parse::<f64>().is_ok_and(|v| (-180.0..180.0).contains(&v)), "{value}"),
                "Name" if parent == "CoursePoint" => assert!(token(value, 10), "{value:?}"),
                "Name" => assert!(token(value, 15), "{value:?}"),
                "PointType" => {
                    assert!(["Generic", "Summit", "Valley", "Water", "Food", "Danger", "Left", "Right", "Straight"].contains(&value))
                }
                "Intensity" => assert!(["Active", "Resting"].contains(&value)),
                _ => {}
            }
        }
    }
}
