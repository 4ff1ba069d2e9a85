//! Readers for GPS course files. Each turns bytes into [`TrackPoint`]s and
//! nothing else; the course pipeline does the rest.

pub mod fit;
pub mod gpx;
pub mod tcx;

use super::{CourseError, TrackPoint};

/// The course file formats velopace reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileFormat {
    Gpx,
    Tcx,
    Fit,
}

impl FileFormat {
    /// The format named by a file name's extension (case-insensitive).
    pub fn from_path(path: &str) -> Option<Self> {
        let ext = path.rsplit('.').next()?.to_ascii_lowercase();
        match ext.as_str() {
            "gpx" => Some(Self::Gpx),
            "tcx" => Some(Self::Tcx),
            "fit" => Some(Self::Fit),
            _ => None,
        }
    }

    /// Reads track points from a file of this format.
    pub fn read(self, bytes: &[u8]) -> Result<Vec<TrackPoint>, CourseError> {
        match self {
            Self::Gpx => gpx::read(bytes),
            Self::Tcx => tcx::read(bytes),
            Self::Fit => fit::read(bytes),
        }
    }
}
