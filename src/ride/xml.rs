//! GPX and TCX activities: each track point a sample. GPX carries power,
//! heart rate, cadence and temperature in extensions (Garmin's
//! `TrackPointExtension`, a `power` or `PowerInWatts` element); TCX in its
//! own elements and the `TPX` extension (`Speed`, `Watts`). Elements are
//! matched by local name, whatever their namespace prefix.

use super::{RideError, Sample, time::parse_rfc3339};
use roxmltree::{Document, Node};

fn child<'a, 'i>(node: Node<'a, 'i>, name: &str) -> Option<Node<'a, 'i>> {
    node.children().find(|c| c.tag_name().name() == name)
}

fn descendant<'a, 'i>(node: Node<'a, 'i>, names: &[&str]) -> Option<Node<'a, 'i>> {
    node.descendants().find(|c| c.is_element() && names.contains(&c.tag_name().name()))
}

fn number_of(node: Option<Node>) -> Option<f64> {
    node?.text()?.trim().parse().ok().filter(|v: &f64| v.is_finite())
}

fn parse(bytes: &[u8], format: &str, tag: &str, max_samples: usize) -> Result<String, RideError> {
    crate::course::formats::check_xml(bytes, format, &[tag], max_samples).map_err(|e| match e {
        crate::course::CourseError::TooManyPoints { limit } => RideError::TooManySamples { limit },
        other => RideError::Unreadable(other.to_string()),
    })?;
    String::from_utf8(bytes.to_vec()).map_err(|_| RideError::Unreadable(format!("{format}: not UTF-8 text")))
}

/// The time of a point: refused by name when it is not RFC 3339.
fn time(node: Node, format: &str, index: usize) -> Result<Option<f64>, RideError> {
    match child(node, "time").or_else(|| child(node, "Time")).and_then(|t| t.text()) {
        None => Ok(None),
        Some(text) => parse_rfc3339(text)
            .map(Some)
            .ok_or_else(|| RideError::Unreadable(format!("{format}: point {index} has an unreadable time {:?}", text.trim()))),
    }
}

/// A GPX file's track points (all tracks and segments in order) that have a time.
pub(crate) fn read_gpx(bytes: &[u8], max_samples: usize) -> Result<Vec<Sample>, RideError> {
    let text = parse(bytes, "GPX", "trkpt", max_samples)?;
    let doc = Document::parse(&text).map_err(|e| RideError::Unreadable(format!("GPX: {e}")))?;
    let mut out = Vec::new();
    for (index, point) in doc.descendants().filter(|n| n.tag_name().name() == "trkpt").enumerate() {
        let Some(time_unix_s) = time(point, "GPX", index)? else { continue };
        let degrees = |name: &str| point.attribute(name).and_then(|v| v.trim().parse::<f64>().ok());
        let extensions = child(point, "extensions");
        let extension = |names: &[&str]| number_of(extensions.and_then(|e| descendant(e, names)));
        out.push(Sample {
            time_unix_s,
            position_deg: degrees("lat").zip(degrees("lon")),
            altitude_m: number_of(child(point, "ele")),
            distance_m: None,
            speed_mps: extension(&["speed"]),
            power_w: extension(&["power", "PowerInWatts"]),
            cadence_rpm: extension(&["cad", "cadence"]),
            heart_rate_bpm: extension(&["hr", "heartrate"]),
            temperature_c: extension(&["atemp", "temp"]),
        });
    }
    Ok(out)
}

/// A TCX file's trackpoints that have a time.
pub(crate) fn read_tcx(bytes: &[u8], max_samples: usize) -> Result<Vec<Sample>, RideError> {
    let text = parse(bytes, "TCX", "Trackpoint", max_samples)?;
    let doc = Document::parse(&text).map_err(|e| RideError::Unreadable(format!("TCX: {e}")))?;
    if doc.root_element().tag_name().name() != "TrainingCenterDatabase" {
        return Err(RideError::Unreadable("TCX: the root element is not TrainingCenterDatabase".into()));
    }
    let mut out = Vec::new();
    for (index, point) in doc.descendants().filter(|n| n.tag_name().name() == "Trackpoint").enumerate() {
        let Some(time_unix_s) = time(point, "TCX", index)? else { continue };
        let position = child(point, "Position");
        let degrees = |name: &str| number_of(position.and_then(|p| child(p, name)));
        let extensions = child(point, "Extensions");
        let extension = |names: &[&str]| number_of(extensions.and_then(|e| descendant(e, names)));
        out.push(Sample {
            time_unix_s,
            position_deg: degrees("LatitudeDegrees").zip(degrees("LongitudeDegrees")),
            altitude_m: number_of(child(point, "AltitudeMeters")),
            distance_m: number_of(child(point, "DistanceMeters")),
            speed_mps: extension(&["Speed"]),
            power_w: extension(&["Watts"]),
            cadence_rpm: number_of(child(point, "Cadence")),
            heart_rate_bpm: number_of(child(point, "HeartRateBpm").and_then(|h| child(h, "Value"))),
            temperature_c: None,
        });
    }
    Ok(out)
}
