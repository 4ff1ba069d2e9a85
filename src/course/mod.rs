//! Courses (docs/model.md): what the rider rides, as a sequence of [`Section`]s of
//! constant gradient, heading and rolling resistance, with bends at their ends.
//!
//! GPS tracks (GPX, TCX, FIT, JSON points) go through [`track`]: great-circle
//! distances, resampling, elevation smoothing, gradient clipping, heading and
//! curvature. Research segments and distance profiles are taken as given.

pub mod formats;
pub mod geo;
pub(crate) mod summary;
pub(crate) mod track;

pub(crate) use summary::CourseSummary;
pub use track::{TrackOptions, TrackPoint};

use thiserror::Error;

/// Gradients are clipped to ±30 % (docs/model.md).
pub(crate) const MAX_ABS_GRADE: f64 = 0.30;

/// Most points a course may be given as: segments, profile points or
/// track points (a day of riding recorded every second is 86 400).
pub const MAX_POINTS: usize = 100_000;

/// Why a course could not be built.
#[derive(Debug, Error, PartialEq)]
pub enum CourseError {
    #[error("the course file could not be read: {0}")]
    Unreadable(String),
    #[error("point {index} has no elevation")]
    MissingElevation { index: usize },
    #[error("{missing} of {total} points have no elevation; at most a tenth can be filled in from their neighbours")]
    MissingElevations { missing: usize, total: usize },
    #[error("the course has {count} usable point(s); at least 2 are needed")]
    TooFewPoints { count: usize },
    #[error("the course is {distance_m:.1} m long; at least 1 m is needed")]
    TooShort { distance_m: f64 },
    #[error("the course has more than {limit} points")]
    TooManyPoints { limit: usize },
    #[error("point {index} is not a valid position (lat {lat_deg}, lon {lon_deg})")]
    BadPosition { index: usize, lat_deg: f64, lon_deg: f64 },
}

/// A stretch of road with constant properties.
#[derive(Debug, Clone, PartialEq)]
pub struct Section {
    pub(crate) start_m: f64,
    pub length_m: f64,
    /// Gradient as a fraction, positive uphill, within ±[`MAX_ABS_GRADE`].
    pub grade: f64,
    pub(crate) start_elevation_m: f64,
    /// Direction of travel; `None` when the course does not say (then wind
    /// cannot be resolved and the request layer refuses wind).
    pub(crate) heading_deg: Option<f64>,
    /// Rolling resistance here, overriding the rider's.
    pub(crate) crr: Option<f64>,
    /// Plan-view radius of the bend at this section's end, m.
    pub(crate) end_corner_radius_m: Option<f64>,
}

impl Section {
    pub(crate) fn end_m(&self) -> f64 {
        self.start_m + self.length_m
    }

    /// Elevation at distance `s_m` within the section (linear).
    pub(crate) fn elevation_at_m(&self, s_m: f64) -> f64 {
        self.start_elevation_m + self.grade * (s_m - self.start_m)
    }
}

/// One research segment (docs/model.md JSON segments).
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentSpec {
    pub length_m: f64,
    pub grade: f64,
    pub heading_deg: Option<f64>,
    pub crr: Option<f64>,
    pub corner_radius_m: Option<f64>,
}

/// One point of a distance–elevation profile (docs/model.md JSON profile).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ProfilePoint {
    pub(crate) distance_m: f64,
    pub(crate) elevation_m: f64,
    pub(crate) heading_deg: Option<f64>,
}

/// A course ready to ride: sections in order, plus its summary.
#[derive(Debug, Clone, PartialEq)]
pub struct Course {
    sections: Vec<Section>,
    summary: CourseSummary,
    /// For a course from positions: where each section starts, and the
    /// finish (one more than the sections), as (latitude, longitude) in degrees.
    route: Option<Vec<(f64, f64)>>,
}

impl Course {
    /// Builds a course from already-checked sections and the ascent of the raw
    /// input (before smoothing) for the summary.
    fn new(sections: Vec<Section>, raw_ascent_m: f64, smoothing_sigma_m: Option<f64>) -> Self {
        let summary = CourseSummary::of(&sections, raw_ascent_m, smoothing_sigma_m);
        Self { sections, summary, route: None }
    }

    /// A research course from segments, taken as given (no smoothing, corners
    /// only where a segment names one). Segments must have positive length.
    pub fn from_segments(segments: &[SegmentSpec]) -> Result<Self, CourseError> {
        if segments.is_empty() {
            return Err(CourseError::TooFewPoints { count: 0 });
        }
        let mut sections = Vec::with_capacity(segments.len());
        let (mut start_m, mut elevation_m) = (0.0, 0.0);
        for seg in segments {
            let grade = seg.grade.clamp(-MAX_ABS_GRADE, MAX_ABS_GRADE);
            sections.push(Section {
                start_m,
                length_m: seg.length_m,
                grade,
                start_elevation_m: elevation_m,
                heading_deg: seg.heading_deg,
                crr: seg.crr,
                end_corner_radius_m: seg.corner_radius_m,
            });
            start_m += seg.length_m;
            elevation_m += grade * seg.length_m;
        }
        let raw_ascent = summary::ascent_of(sections.iter().map(|s| s.start_elevation_m).chain([elevation_m]));
        Ok(Self::new(sections, raw_ascent, None))
    }

    /// A course from a distance–elevation profile, taken as given: the
    /// gradient between consecutive points is constant, a point's heading
    /// holds until the next. Distances must increase strictly.
    pub(crate) fn from_profile(points: &[ProfilePoint]) -> Result<Self, CourseError> {
        if points.len() < 2 {
            return Err(CourseError::TooFewPoints { count: points.len() });
        }
        let origin = points[0].distance_m;
        let sections = points
            .windows(2)
            .map(|w| {
                let length_m = w[1].distance_m - w[0].distance_m;
                Section {
                    start_m: w[0].distance_m - origin,
                    length_m,
                    grade: ((w[1].elevation_m - w[0].elevation_m) / length_m).clamp(-MAX_ABS_GRADE, MAX_ABS_GRADE),
                    start_elevation_m: w[0].elevation_m,
                    heading_deg: w[0].heading_deg,
                    crr: None,
                    end_corner_radius_m: None,
                }
            })
            .collect();
        let raw_ascent = summary::ascent_of(points.iter().map(|p| p.elevation_m));
        Ok(Self::new(sections, raw_ascent, None))
    }

    /// A course from a GPS track (GPX, TCX, FIT or JSON points).
    pub fn from_track(points: &[TrackPoint], options: &TrackOptions) -> Result<Self, CourseError> {
        track::build(points, options)
    }

    /// The course, its summary counting `count` points whose elevation the
    /// file lacked and that were filled in from their neighbours.
    pub(crate) fn with_filled_elevations(mut self, count: usize) -> Self {
        self.summary.filled_elevation_points = count;
        self
    }

    /// The route drawn by the course's positions (section starts, then the
    /// finish), when it was built from positions.
    pub(crate) fn route(&self) -> Option<&[(f64, f64)]> {
        self.route.as_deref()
    }

    /// The same course with every segment's own Crr times `factor`.
    pub(crate) fn with_crr_scaled(&self, factor: f64) -> Self {
        let mut course = self.clone();
        for sec in &mut course.sections {
            sec.crr = sec.crr.map(|c| c * factor);
        }
        course
    }

    pub fn sections(&self) -> &[Section] {
        &self.sections
    }

    pub fn summary(&self) -> &CourseSummary {
        &self.summary
    }

    pub fn distance_m(&self) -> f64 {
        self.summary.distance_m
    }

    /// Distance-weighted mean elevation, m (where air density is taken when
    /// only the weather, not the pressure, is known).
    pub(crate) fn mean_elevation_m(&self) -> f64 {
        let total: f64 = self.sections.iter().map(|s| s.length_m * (s.start_elevation_m + 0.5 * s.grade * s.length_m)).sum();
        total / self.distance_m()
    }

    /// Whether every section knows its heading (needed to resolve wind).
    pub(crate) fn has_headings(&self) -> bool {
        self.sections.iter().all(|s| s.heading_deg.is_some())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(length_m: f64, grade: f64) -> SegmentSpec {
        SegmentSpec { length_m, grade, heading_deg: Some(0.0), crr: None, corner_radius_m: None }
    }

    #[test]
    fn research_segments_stack_elevation() {
        let course = Course::from_segments(&[seg(1000.0, 0.05), seg(1000.0, -0.05)]).unwrap();
        assert_eq!(course.sections()[1].start_m, 1000.0);
        assert!((course.sections()[1].start_elevation_m - 50.0).abs() < 1e-12);
        let s = course.summary();
        assert_eq!(s.distance_m, 2000.0);
        assert!((s.ascent_m - 50.0).abs() < 1e-9 && (s.descent_m - 50.0).abs() < 1e-9);
        assert!((s.max_grade - 0.05).abs() < 1e-12);
        assert!((course.mean_elevation_m() - 25.0).abs() < 1e-9);
    }

    #[test]
    fn profile_gradients_come_from_consecutive_points() {
        let p = |d, e| ProfilePoint { distance_m: d, elevation_m: e, heading_deg: None };
        let course = Course::from_profile(&[p(0.0, 100.0), p(200.0, 110.0), p(300.0, 105.0)]).unwrap();
        assert!((course.sections()[0].grade - 0.05).abs() < 1e-12);
        assert!((course.sections()[1].grade + 0.05).abs() < 1e-12);
        assert!(!course.has_headings());
    }

    #[test]
    fn steep_segments_are_clipped_to_30_percent() {
        let course = Course::from_segments(&[seg(100.0, 0.45)]).unwrap();
        assert_eq!(course.sections()[0].grade, 0.30);
    }
}
