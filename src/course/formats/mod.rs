//! Readers for GPS course files. Each turns bytes into [`Recorded`] points
//! and nothing else; [`FileFormat::read`] unpacks gzip first and fills the
//! few elevations a recording may lack, and the course pipeline does the rest.

pub(crate) mod fit;
pub(crate) mod gpx;
pub(crate) mod tcx;

use super::{CourseError, TrackPoint, geo::haversine_m};
use std::io::Read;

/// The course file formats velopace reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileFormat {
    Gpx,
    Tcx,
    Fit,
}

/// A position as a file records it, with its elevation if it has one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Recorded {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub elevation_m: Option<f64>,
}

/// A file's track points, with how many of their elevations were filled in.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    pub points: Vec<TrackPoint>,
    /// Points the file gave no elevation, interpolated from their neighbours.
    pub filled_elevations: usize,
}

/// The largest share of a track's points whose elevation may be missing:
/// a recording drops a few (the first fixes before the barometer settles,
/// a tunnel); past this the file is not a course with elevation.
pub(crate) const MAX_MISSING_ELEVATION_SHARE: f64 = 0.1;

/// The most bytes a gzip-compressed file may unpack to (64 MiB).
pub(crate) const MAX_UNPACKED_BYTES: u64 = 64 << 20;

impl FileFormat {
    /// The format named by a file name's extension (case-insensitive),
    /// under an optional `.gz`.
    pub fn from_path(path: &str) -> Option<Self> {
        let lower = path.to_ascii_lowercase();
        let name = lower.strip_suffix(".gz").unwrap_or(&lower);
        match name.rsplit('.').next()? {
            "gpx" => Some(Self::Gpx),
            "tcx" => Some(Self::Tcx),
            "fit" => Some(Self::Fit),
            _ => None,
        }
    }

    /// Reads the track from a file of this format, gzip-compressed or not.
    /// A file of more than [`MAX_POINTS`](crate::course::MAX_POINTS) points
    /// is refused before it is decoded in full, so what reading costs stays
    /// in proportion to what is kept.
    pub fn read(self, bytes: &[u8]) -> Result<Track, CourseError> {
        let unpacked;
        let bytes = if bytes.starts_with(&[0x1f, 0x8b]) {
            unpacked = gunzip(bytes)?;
            &unpacked[..]
        } else {
            bytes
        };
        let recorded = match self {
            Self::Gpx => gpx::read(bytes, crate::course::MAX_POINTS),
            Self::Tcx => tcx::read(bytes, crate::course::MAX_POINTS),
            Self::Fit => fit::read(bytes, crate::course::MAX_POINTS),
        }?;
        fill_elevations(&recorded)
    }
}

/// Refuses an XML document that declares a DTD (no course format uses
/// one; its entities could expand a small file into a huge one) or that
/// has more than `max_points` elements named by one of `tags` (counted in
/// the text, before any parsing).
pub(crate) fn check_xml(text: &[u8], format: &str, tags: &[&str], max_points: usize) -> Result<(), CourseError> {
    let count = |needle: &[u8]| text.windows(needle.len()).filter(|w| *w == needle).count();
    if count(b"<!DOCTYPE") > 0 || count(b"<!ENTITY") > 0 {
        return Err(CourseError::Unreadable(format!("{format}: a document type declaration (DTD) is not accepted")));
    }
    let count: usize = tags.iter().map(|t| count(format!("<{t}").as_bytes())).sum();
    if count > max_points { Err(CourseError::TooManyPoints { limit: max_points }) } else { Ok(()) }
}

/// The bytes of a gzip stream, at most [`MAX_UNPACKED_BYTES`] of them.
pub(crate) fn gunzip(bytes: &[u8]) -> Result<Vec<u8>, CourseError> {
    let mut out = Vec::new();
    flate2::read::MultiGzDecoder::new(bytes)
        .take(MAX_UNPACKED_BYTES + 1)
        .read_to_end(&mut out)
        .map_err(|e| CourseError::Unreadable(format!("gzip: {e}")))?;
    if out.len() as u64 > MAX_UNPACKED_BYTES {
        return Err(CourseError::Unreadable(format!("gzip: the file unpacks to more than {} MiB", MAX_UNPACKED_BYTES >> 20)));
    }
    Ok(out)
}

/// Track points with every missing elevation filled in: linearly in
/// distance between the nearest points on either side that have one, or
/// level with the nearest where only one side has (the start or the end of
/// a recording). At most [`MAX_MISSING_ELEVATION_SHARE`] of the points may
/// lack one.
pub fn fill_elevations(recorded: &[Recorded]) -> Result<Track, CourseError> {
    let total = recorded.len();
    let missing = recorded.iter().filter(|p| p.elevation_m.is_none()).count();
    if missing == 0 {
        let points =
            recorded.iter().map(|p| TrackPoint { lat_deg: p.lat_deg, lon_deg: p.lon_deg, elevation_m: p.elevation_m.unwrap_or_default() });
        return Ok(Track { points: points.collect(), filled_elevations: 0 });
    }
    if missing == total || missing as f64 > MAX_MISSING_ELEVATION_SHARE * total as f64 {
        return Err(CourseError::MissingElevations { missing, total });
    }
    // Distance along the track, for the interpolation.
    let mut along_m = Vec::with_capacity(total);
    let mut s = 0.0;
    for (i, p) in recorded.iter().enumerate() {
        if i > 0 {
            let q = &recorded[i - 1];
            let step = haversine_m(q.lat_deg, q.lon_deg, p.lat_deg, p.lon_deg);
            // A bad position is named later by the course pipeline.
            s += if step.is_finite() { step } else { 0.0 };
        }
        along_m.push(s);
    }
    let known: Vec<usize> = (0..total).filter(|&i| recorded[i].elevation_m.is_some()).collect();
    let elevation = |i: usize| recorded[i].elevation_m.unwrap_or_default();
    let points = (0..total)
        .map(|i| {
            let elevation_m = recorded[i].elevation_m.unwrap_or_else(|| {
                let after = known.partition_point(|&k| k < i);
                match (after.checked_sub(1).map(|b| known[b]), known.get(after).copied()) {
                    (Some(a), Some(b)) if along_m[b] > along_m[a] => {
                        let w = (along_m[i] - along_m[a]) / (along_m[b] - along_m[a]);
                        elevation(a) + w * (elevation(b) - elevation(a))
                    }
                    (Some(a), _) => elevation(a),
                    (None, Some(b)) => elevation(b),
                    (None, None) => unreachable!("at least one point has an elevation"),
                }
            });
            TrackPoint { lat_deg: recorded[i].lat_deg, lon_deg: recorded[i].lon_deg, elevation_m }
        })
        .collect();
    Ok(Track { points, filled_elevations: missing })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(lat_deg: f64, elevation_m: Option<f64>) -> Recorded {
        Recorded { lat_deg, lon_deg: 13.0, elevation_m }
    }

    /// Ten points 111 m apart northwards, with the elevations given.
    fn line(elevations: &[Option<f64>]) -> Vec<Recorded> {
        elevations.iter().enumerate().map(|(i, &e)| at(45.0 + i as f64 * 0.001, e)).collect()
    }

    #[test]
    fn a_missing_elevation_is_interpolated_by_distance() {
        let mut e = vec![Some(100.0); 20];
        e[5] = Some(110.0);
        e[6] = None;
        e[7] = None;
        e[8] = Some(140.0);
        let track = fill_elevations(&line(&e)).unwrap();
        assert_eq!(track.filled_elevations, 2);
        assert!((track.points[6].elevation_m - 120.0).abs() < 1e-6, "{:?}", track.points[6]);
        assert!((track.points[7].elevation_m - 130.0).abs() < 1e-6, "{:?}", track.points[7]);
        assert_eq!(track.points[8].elevation_m, 140.0);
    }

    #[test]
    fn the_ends_of_a_recording_are_level_with_the_nearest_elevation() {
        let mut e: Vec<Option<f64>> = (0..20).map(|i| Some(200.0 + i as f64)).collect();
        e[0] = None;
        e[19] = None;
        let track = fill_elevations(&line(&e)).unwrap();
        assert_eq!((track.points[0].elevation_m, track.points[19].elevation_m), (201.0, 218.0));
    }

    #[test]
    fn a_track_mostly_without_elevation_is_refused() {
        let mut e = vec![Some(1.0); 10];
        e[2] = None;
        e[3] = None;
        assert_eq!(fill_elevations(&line(&e)), Err(CourseError::MissingElevations { missing: 2, total: 10 }));
        assert_eq!(fill_elevations(&line(&[None, None])), Err(CourseError::MissingElevations { missing: 2, total: 2 }));
    }

    #[test]
    fn gzip_is_unpacked_whatever_the_name() {
        use flate2::{Compression, write::GzEncoder};
        use std::io::Write;
        let gpx = r#"<?xml version="1.0"?><gpx version="1.1" creator="t" xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg><trkpt lat="45.0" lon="13.0"><ele>10</ele></trkpt><trkpt lat="45.001" lon="13.0"><ele>12</ele></trkpt></trkseg></trk></gpx>"#;
        let mut encoder = GzEncoder::new(Vec::new(), Compression::default());
        encoder.write_all(gpx.as_bytes()).unwrap();
        let packed = encoder.finish().unwrap();
        assert_eq!(FileFormat::Gpx.read(&packed), FileFormat::Gpx.read(gpx.as_bytes()));
        assert_eq!(FileFormat::Gpx.read(&packed).unwrap().points.len(), 2);
        assert!(matches!(FileFormat::Gpx.read(&packed[..packed.len() / 2]), Err(CourseError::Unreadable(_))));
    }

    #[test]
    fn names_under_gz_keep_their_format() {
        assert_eq!(FileFormat::from_path("ride.FIT.gz"), Some(FileFormat::Fit));
        assert_eq!(FileFormat::from_path("a.gpx"), Some(FileFormat::Gpx));
        assert_eq!(FileFormat::from_path("a.gz"), None);
        assert_eq!(FileFormat::from_path("a.txt"), None);
    }
}
