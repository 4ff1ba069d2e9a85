//! The course summary of docs/model.md.

use super::Section;
use serde::Serialize;

/// Distance, climbing and steepness of a course, and what smoothing did.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct CourseSummary {
    /// Length of the course, m.
    pub distance_m: f64,
    /// Sum of rises of the processed (smoothed, resampled) profile, m.
    pub ascent_m: f64,
    /// Sum of falls of the processed profile, m.
    pub(crate) descent_m: f64,
    /// Steepest uphill gradient (fraction), after clipping.
    pub max_grade: f64,
    /// Steepest downhill gradient (fraction, negative), after clipping.
    pub min_grade: f64,
    /// Ascent of the input points as given, before resampling and smoothing, m.
    pub raw_ascent_m: f64,
    /// `ascent_m − raw_ascent_m`: how much smoothing changed the climbing, m.
    pub smoothing_ascent_change_m: f64,
    /// Gaussian smoothing width used, m (absent: the profile was taken as given).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) smoothing_sigma_m: Option<f64>,
    /// Sections of constant gradient, heading and rolling resistance
    /// the course is ridden in.
    pub(crate) sections: usize,
    /// Track points the file gave no elevation, filled in from their
    /// neighbours (absent when none were).
    #[serde(skip_serializing_if = "is_zero")]
    pub filled_elevation_points: usize,
    /// Tightest bend, m (absent: no bend known).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_corner_radius_m: Option<f64>,
}

/// Total of the positive differences of a sequence of elevations, m.
pub(crate) fn ascent_of(elevations: impl IntoIterator<Item = f64>) -> f64 {
    let mut iter = elevations.into_iter();
    let Some(mut prev) = iter.next() else { return 0.0 };
    let mut total = 0.0;
    for e in iter {
        total += (e - prev).max(0.0);
        prev = e;
    }
    total
}

impl CourseSummary {
    pub(super) fn of(sections: &[Section], raw_ascent_m: f64, smoothing_sigma_m: Option<f64>) -> Self {
        let distance_m = sections.last().map_or(0.0, Section::end_m);
        let (mut ascent_m, mut descent_m) = (0.0, 0.0);
        let (mut max_grade, mut min_grade) = (f64::NEG_INFINITY, f64::INFINITY);
        for s in sections {
            let rise = s.grade * s.length_m;
            if rise > 0.0 {
                ascent_m += rise
            } else {
                descent_m -= rise
            }
            max_grade = max_grade.max(s.grade);
            min_grade = min_grade.min(s.grade);
        }
        let min_corner_radius_m = sections.iter().filter_map(|s| s.end_corner_radius_m).reduce(f64::min);
        Self {
            distance_m,
            ascent_m,
            descent_m,
            max_grade,
            min_grade,
            raw_ascent_m,
            smoothing_ascent_change_m: ascent_m - raw_ascent_m,
            smoothing_sigma_m,
            sections: sections.len(),
            filled_elevation_points: 0,
            min_corner_radius_m,
        }
    }
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}
