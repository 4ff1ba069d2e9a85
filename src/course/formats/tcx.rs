//! Garmin TCX (activities and courses): every `Trackpoint` with a `Position`;
//! its `AltitudeMeters` if it has one.

use super::Recorded;
use crate::course::CourseError;
use roxmltree::{Document, Node};

fn child<'a, 'i>(node: Node<'a, 'i>, name: &str) -> Option<Node<'a, 'i>> {
    node.children().find(|c| c.tag_name().name() == name)
}

fn number(node: Node, name: &str) -> Option<f64> {
    child(node, name)?.text()?.trim().parse().ok()
}

/// The points, or an error past `max_points` trackpoints.
pub(crate) fn read(bytes: &[u8], max_points: usize) -> Result<Vec<Recorded>, CourseError> {
    super::check_xml(bytes, "TCX", &["Trackpoint"], max_points)?;
    let text = std::str::from_utf8(bytes).map_err(|_| CourseError::Unreadable("TCX: not UTF-8 text".into()))?;
    let doc = Document::parse(text).map_err(|e| CourseError::Unreadable(format!("TCX: {e}")))?;
    if doc.root_element().tag_name().name() != "TrainingCenterDatabase" {
        return Err(CourseError::Unreadable("TCX: the root element is not TrainingCenterDatabase".into()));
    }
    doc.descendants()
        .filter(|n| n.tag_name().name() == "Trackpoint")
        .filter_map(|tp| child(tp, "Position").map(|pos| (tp, pos)))
        .enumerate()
        .map(|(index, (tp, pos))| {
            let lat_deg = number(pos, "LatitudeDegrees");
            let lon_deg = number(pos, "LongitudeDegrees");
            let (Some(lat_deg), Some(lon_deg)) = (lat_deg, lon_deg) else {
                return Err(CourseError::Unreadable(format!("TCX: trackpoint {index} has an unreadable position")));
            };
            Ok(Recorded { lat_deg, lon_deg, elevation_m: number(tp, "AltitudeMeters") })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tcx(points: &str) -> String {
        format!(
            r#"<?xml version="1.0"?><TrainingCenterDatabase xmlns="http://www.garmin.com/xmlschemas/TrainingCenterDatabase/v2"><Courses><Course><Track>{points}</Track></Course></Courses></TrainingCenterDatabase>"#
        )
    }

    #[test]
    fn reads_positioned_trackpoints_and_skips_the_rest() {
        let doc = tcx(
            "<Trackpoint><Position><LatitudeDegrees>45.0</LatitudeDegrees><LongitudeDegrees>13.0</LongitudeDegrees></Position><AltitudeMeters>10</AltitudeMeters></Trackpoint>\
             <Trackpoint><AltitudeMeters>10</AltitudeMeters></Trackpoint>\
             <Trackpoint><Position><LatitudeDegrees>45.001</LatitudeDegrees><LongitudeDegrees>13.0</LongitudeDegrees></Position><AltitudeMeters>11</AltitudeMeters></Trackpoint>",
        );
        let pts = read(doc.as_bytes(), 100).unwrap();
        assert_eq!(pts.len(), 2);
        assert_eq!(pts[1].elevation_m, Some(11.0));
    }

    #[test]
    fn a_positioned_point_without_altitude_has_none() {
        let doc = tcx(
            "<Trackpoint><Position><LatitudeDegrees>45</LatitudeDegrees><LongitudeDegrees>13</LongitudeDegrees></Position></Trackpoint>",
        );
        assert_eq!(read(doc.as_bytes(), 100).unwrap()[0].elevation_m, None);
    }

    #[test]
    fn other_xml_is_refused() {
        assert!(matches!(read(b"<gpx/>", 100), Err(CourseError::Unreadable(_))));
    }
}
