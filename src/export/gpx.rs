//! The course as GPX 1.1 — its route as a track with elevations, each cue
//! a waypoint where it is announced, named by its target ("P265") with the
//! cue's text as its description — for head units and maps that follow a
//! track and show the points along it.

use super::Step;
use super::xml::escaped;
use std::fmt::Write;

/// A point of the route: distance along the course, position and elevation.
#[derive(Debug, Clone, Copy)]
pub(super) struct RoutePoint {
    pub(super) distance_m: f64,
    pub(super) lat_deg: f64,
    pub(super) lon_deg: f64,
    pub(super) elevation_m: f64,
}

/// The point `distance_m` along the route (linear between its points).
pub(super) fn at(route: &[RoutePoint], distance_m: f64) -> RoutePoint {
    let k = route.partition_point(|p| p.distance_m <= distance_m).clamp(1, route.len() - 1);
    let (a, b) = (route[k - 1], route[k]);
    let span = b.distance_m - a.distance_m;
    let u = if span > 0.0 { ((distance_m - a.distance_m) / span).clamp(0.0, 1.0) } else { 0.0 };
    let mix = |x: f64, y: f64| x + u * (y - x);
    RoutePoint {
        distance_m,
        lat_deg: mix(a.lat_deg, b.lat_deg),
        lon_deg: mix(a.lon_deg, b.lon_deg),
        elevation_m: mix(a.elevation_m, b.elevation_m),
    }
}

/// The GPX file: metadata, one waypoint per cue, the track.
pub(super) fn write(steps: &[Step<'_>], route: &[RoutePoint], name: &str) -> String {
    let name = escaped(name);
    let mut out = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    out.push_str("<gpx version=\"1.1\" creator=\"velopace\" xmlns=\"http://www.topografix.com/GPX/1/1\">\n");
    let _ = writeln!(out, "  <metadata><name>{name}</name></metadata>");
    for s in steps {
        let p = at(route, s.announce_at_m);
        let _ = writeln!(
            out,
            "  <wpt lat=\"{:.7}\" lon=\"{:.7}\"><ele>{:.1}</ele><name>P{:.0}</name><desc>{}</desc><type>cue</type></wpt>",
            p.lat_deg,
            p.lon_deg,
            p.elevation_m,
            s.target_w,
            escaped(s.text)
        );
    }
    let _ = writeln!(out, "  <trk><name>{name}</name><trkseg>");
    for p in route {
        let _ = writeln!(out, "    <trkpt lat=\"{:.7}\" lon=\"{:.7}\"><ele>{:.1}</ele></trkpt>", p.lat_deg, p.lon_deg, p.elevation_m);
    }
    out.push_str("  </trkseg></trk>\n</gpx>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::super::tests::timeline;
    use super::*;

    /// A straight road north from (45°, 13°): 6 km over three points.
    fn route() -> Vec<RoutePoint> {
        let point = |distance_m: f64, elevation_m: f64| RoutePoint {
            distance_m,
            lat_deg: 45.0 + distance_m / 111_195.0,
            lon_deg: 13.0,
            elevation_m,
        };
        vec![point(0.0, 10.0), point(3000.0, 40.0), point(6000.0, 20.0)]
    }

    #[test]
    fn points_between_are_interpolated() {
        let r = route();
        let p = at(&r, 1500.0);
        assert!((p.elevation_m - 25.0).abs() < 1e-12 && (p.lat_deg - (45.0 + 1500.0 / 111_195.0)).abs() < 1e-12);
        assert_eq!(at(&r, 6000.0).elevation_m, 20.0);
        assert_eq!(at(&r, 0.0).elevation_m, 10.0);
    }

    /// Parsed as XML: a waypoint per cue where it is announced, named by
    /// its target, and the track's points.
    #[test]
    fn the_file_has_the_cues_and_the_track() {
        let t = timeline();
        let text = write(&t.steps(), &route(), "TT & co");
        let doc = roxmltree::Document::parse(&text).expect("well-formed");
        let waypoints: Vec<_> = doc.descendants().filter(|n| n.has_tag_name("wpt")).collect();
        assert_eq!(waypoints.len(), 3);
        for (w, cue) in waypoints.iter().zip(&t.cues) {
            let lat: f64 = w.attribute("lat").unwrap().parse().unwrap();
            assert!(((lat - 45.0) * 111_195.0 - cue.announce_at_m).abs() < 0.1);
            let name = w.children().find(|n| n.has_tag_name("name")).unwrap().text().unwrap();
            assert_eq!(name, format!("P{}", cue.target_w));
            assert_eq!(w.children().find(|n| n.has_tag_name("desc")).unwrap().text(), Some(cue.text.as_str()));
        }
        assert_eq!(doc.descendants().filter(|n| n.has_tag_name("trkpt")).count(), 3);
    }

    /// `wptType`'s sequence, for waypoints and track points alike.
    const WPT_MEMBERS: &[&str] = &[
        "ele",
        "time",
        "magvar",
        "geoidheight",
        "name",
        "cmt",
        "desc",
        "src",
        "link",
        "sym",
        "type",
        "fix",
        "sat",
        "hdop",
        "vdop",
        "pdop",
        "ageofdgpsdata",
        "dgpsid",
        "extensions",
    ];

    /// The GPX 1.1 schema's sequences for what our files hold (`gpxType`,
    /// `metadataType`, `wptType`, `trkType`, `trksegType`).
    const GPX_1_1: &[super::super::xml::Sequence] = &[
        ("gpx", &["metadata", "wpt", "rte", "trk", "extensions"], &[]),
        ("metadata", &["name", "desc", "author", "copyright", "link", "time", "keywords", "bounds", "extensions"], &[]),
        ("wpt", WPT_MEMBERS, &[]),
        ("trkpt", WPT_MEMBERS, &[]),
        ("trk", &["name", "cmt", "desc", "src", "link", "number", "type", "extensions", "trkseg"], &[]),
        ("trkseg", &["trkpt", "extensions"], &[]),
    ];

    /// The file keeps the GPX 1.1 schema: its sequences, the required
    /// `version` ("1.1") and `creator`, and every point's `lat` and `lon`
    /// in their ranges, elevations as decimals.
    #[test]
    fn the_file_keeps_the_gpx_schema() {
        let t = timeline();
        let text = write(&t.steps(), &route(), "TT & co");
        let doc = roxmltree::Document::parse(&text).expect("well-formed");
        let broken = super::super::xml::sequence_violations(&doc, "http://www.topografix.com/GPX/1/1", GPX_1_1);
        assert!(broken.is_empty(), "{}", broken.join("\n"));
        let root = doc.root_element();
        assert_eq!((root.attribute("version"), root.attribute("creator")), (Some("1.1"), Some("velopace")));
        for point in doc.descendants().filter(|n| n.has_tag_name("wpt") || n.has_tag_name("trkpt")) {
            let degrees = |name: &str| point.attribute(name).and_then(|v| v.parse::<f64>().ok()).unwrap();
            assert!((-90.0..=90.0).contains(&degrees("lat")) && (-180.0..180.0).contains(&degrees("lon")));
        }
        for ele in doc.descendants().filter(|n| n.has_tag_name("ele")) {
            assert!(ele.text().unwrap().parse::<f64>().is_ok_and(f64::is_finite));
        }
    }
}
