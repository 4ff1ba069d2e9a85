//! GPX 1.0/1.1: the points of all tracks (all segments, in order), or of the
//! routes when the file has no track, each with its `<ele>` if it has one.

use super::Recorded;
use crate::course::CourseError;

/// The points, or an error past `max_points` track and route points.
pub(crate) fn read(bytes: &[u8], max_points: usize) -> Result<Vec<Recorded>, CourseError> {
    super::check_xml(bytes, "GPX", &["trkpt", "rtept"], max_points)?;
    let doc = gpx::read(bytes).map_err(|e| CourseError::Unreadable(format!("GPX: {e}")))?;
    let track_points: Vec<&gpx::Waypoint> = doc.tracks.iter().flat_map(|t| t.segments.iter()).flat_map(|s| s.points.iter()).collect();
    let points = if track_points.is_empty() { doc.routes.iter().flat_map(|r| r.points.iter()).collect() } else { track_points };
    Ok(points
        .into_iter()
        .map(|wp| {
            let p = wp.point();
            Recorded { lat_deg: p.y(), lon_deg: p.x(), elevation_m: wp.elevation }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD: &str = r#"<?xml version="1.0"?><gpx version="1.1" creator="t" xmlns="http://www.topografix.com/GPX/1/1">"#;

    #[test]
    fn reads_track_points_with_elevation() {
        let doc = format!(
            "{HEAD}<trk><trkseg><trkpt lat=\"45.0\" lon=\"13.0\"><ele>10</ele></trkpt><trkpt lat=\"45.001\" lon=\"13.0\"><ele>12.5</ele></trkpt></trkseg></trk></gpx>"
        );
        let pts = read(doc.as_bytes(), 100).unwrap();
        assert_eq!(pts.len(), 2);
        assert_eq!(pts[1], Recorded { lat_deg: 45.001, lon_deg: 13.0, elevation_m: Some(12.5) });
    }

    #[test]
    fn reads_routes_when_there_is_no_track() {
        let doc = format!("{HEAD}<rte><rtept lat=\"1\" lon=\"2\"><ele>3</ele></rtept></rte></gpx>");
        assert_eq!(read(doc.as_bytes(), 100).unwrap(), vec![Recorded { lat_deg: 1.0, lon_deg: 2.0, elevation_m: Some(3.0) }]);
    }

    #[test]
    fn a_point_without_elevation_has_none() {
        let doc = format!(
            "{HEAD}<trk><trkseg><trkpt lat=\"45\" lon=\"13\"><ele>1</ele></trkpt><trkpt lat=\"45.1\" lon=\"13\"></trkpt></trkseg></trk></gpx>"
        );
        assert_eq!(read(doc.as_bytes(), 100).unwrap()[1].elevation_m, None);
    }

    #[test]
    fn too_many_points_or_a_dtd_are_refused_before_parsing() {
        let point = "<trkpt lat=\"45\" lon=\"13\"><ele>1</ele></trkpt>";
        let doc = format!("{HEAD}<trk><trkseg>{}</trkseg></trk></gpx>", point.repeat(3));
        assert_eq!(read(doc.as_bytes(), 3).unwrap().len(), 3);
        assert_eq!(read(doc.as_bytes(), 2), Err(CourseError::TooManyPoints { limit: 2 }));
        let bomb = format!(
            "<?xml version=\"1.0\"?><!DOCTYPE gpx [<!ENTITY a \"aaaaaaaaaa\"><!ENTITY b \"&a;&a;&a;&a;&a;&a;&a;&a;\">]>{}",
            &HEAD[21..]
        );
        assert!(
            matches!(read(format!("{bomb}<trk><name>&b;</name></trk></gpx>").as_bytes(), 100), Err(CourseError::Unreadable(m)) if m.contains("DTD"))
        );
    }

    #[test]
    fn malformed_xml_is_unreadable() {
        assert!(matches!(read(b"<gpx><trk>", 100), Err(CourseError::Unreadable(_))));
    }
}
