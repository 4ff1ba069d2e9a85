//! GPX 1.0/1.1: the points of all tracks (all segments, in order), or of the
//! routes when the file has no track, each with its `<ele>` if it has one.

use super::Recorded;
use crate::course::CourseError;

pub fn read(bytes: &[u8]) -> Result<Vec<Recorded>, CourseError> {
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
        let pts = read(doc.as_bytes()).unwrap();
        assert_eq!(pts.len(), 2);
        assert_eq!(pts[1], Recorded { lat_deg: 45.001, lon_deg: 13.0, elevation_m: Some(12.5) });
    }

    #[test]
    fn reads_routes_when_there_is_no_track() {
        let doc = format!("{HEAD}<rte><rtept lat=\"1\" lon=\"2\"><ele>3</ele></rtept></rte></gpx>");
        assert_eq!(read(doc.as_bytes()).unwrap(), vec![Recorded { lat_deg: 1.0, lon_deg: 2.0, elevation_m: Some(3.0) }]);
    }

    #[test]
    fn a_point_without_elevation_has_none() {
        let doc = format!(
            "{HEAD}<trk><trkseg><trkpt lat=\"45\" lon=\"13\"><ele>1</ele></trkpt><trkpt lat=\"45.1\" lon=\"13\"></trkpt></trkseg></trk></gpx>"
        );
        assert_eq!(read(doc.as_bytes()).unwrap()[1].elevation_m, None);
    }

    #[test]
    fn malformed_xml_is_unreadable() {
        assert!(matches!(read(b"<gpx><trk>"), Err(CourseError::Unreadable(_))));
    }
}
