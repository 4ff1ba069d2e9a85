//! GPS track processing (docs/model.md): great-circle distances, resampling into
//! equal steps, Gaussian elevation smoothing, clipped gradients, headings and
//! plan-view bend radii.

use super::geo::{haversine_m, heading_change_deg, initial_bearing_deg};
use super::{Course, CourseError, MAX_ABS_GRADE, Section, summary};

/// Default resampling step, m (docs/model.md).
pub(crate) const DEFAULT_RESAMPLE_M: f64 = 10.0;
/// Default Gaussian smoothing width (standard deviation) over distance, m.
///
/// Chosen on the real tracks in `tests/data`: at 50 m the ascent of the
/// Ardennes ride's GPS/barometric track falls from 1341 m (raw) to 1266 m,
/// against the 1269 m its recording device reported.
pub(crate) const DEFAULT_SMOOTHING_SIGMA_M: f64 = 50.0;
/// Half-width of the window over which the heading change at a node is
/// measured for its bend radius, m.
pub(crate) const CURVATURE_HALF_WINDOW_M: f64 = 20.0;
/// Bends wider than this are treated as straight road, m.
pub(crate) const MAX_CORNER_RADIUS_M: f64 = 500.0;

/// A recorded or drawn position with elevation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackPoint {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub elevation_m: f64,
}

/// How a GPS track is turned into sections.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackOptions {
    /// Target resampling step, m; the course is cut into n equal steps with
    /// n = round(distance / step).
    pub resample_m: f64,
    /// Gaussian σ over distance for elevation, m; 0 turns smoothing off.
    pub smoothing_sigma_m: f64,
}

impl Default for TrackOptions {
    fn default() -> Self {
        Self { resample_m: DEFAULT_RESAMPLE_M, smoothing_sigma_m: DEFAULT_SMOOTHING_SIGMA_M }
    }
}

/// Builds a course from track points (see the module docs for the steps).
pub(super) fn build(points: &[TrackPoint], options: &TrackOptions) -> Result<Course, CourseError> {
    for (index, p) in points.iter().enumerate() {
        let valid = p.lat_deg.is_finite() && p.lon_deg.is_finite() && p.lat_deg.abs() <= 90.0 && p.lon_deg.abs() <= 180.0;
        if !valid {
            return Err(CourseError::BadPosition { index, lat_deg: p.lat_deg, lon_deg: p.lon_deg });
        }
        if !p.elevation_m.is_finite() {
            return Err(CourseError::MissingElevation { index });
        }
    }
    // Cumulative great-circle distance, dropping repeated positions.
    let mut kept: Vec<TrackPoint> = Vec::with_capacity(points.len());
    let mut cumulative_m: Vec<f64> = Vec::with_capacity(points.len());
    for p in points {
        match kept.last() {
            None => {
                kept.push(*p);
                cumulative_m.push(0.0);
            }
            Some(last) => {
                let d = haversine_m(last.lat_deg, last.lon_deg, p.lat_deg, p.lon_deg);
                if d > 1e-3 {
                    let total = cumulative_m[cumulative_m.len() - 1] + d;
                    kept.push(*p);
                    cumulative_m.push(total);
                }
            }
        }
    }
    if kept.len() < 2 {
        return Err(CourseError::TooFewPoints { count: kept.len() });
    }
    let distance_m = cumulative_m[cumulative_m.len() - 1];
    if distance_m < 1.0 {
        return Err(CourseError::TooShort { distance_m });
    }
    let raw_ascent_m = summary::ascent_of(kept.iter().map(|p| p.elevation_m));

    let nodes = resample(&kept, &cumulative_m, options.resample_m.max(0.1));
    let step_m = distance_m / (nodes.len() - 1) as f64;
    let elevations: Vec<f64> = nodes.iter().map(|p| p.elevation_m).collect();
    let smoothed = gaussian_smooth(&elevations, step_m, options.smoothing_sigma_m);
    let headings: Vec<f64> =
        nodes.windows(2).map(|w| initial_bearing_deg(w[0].lat_deg, w[0].lon_deg, w[1].lat_deg, w[1].lon_deg)).collect();
    let radii = bend_radii(&nodes, step_m);

    let mut sections = Vec::with_capacity(nodes.len() - 1);
    let mut elevation_m = smoothed[0];
    for i in 0..nodes.len() - 1 {
        let grade = ((smoothed[i + 1] - smoothed[i]) / step_m).clamp(-MAX_ABS_GRADE, MAX_ABS_GRADE);
        sections.push(Section {
            start_m: i as f64 * step_m,
            length_m: step_m,
            grade,
            start_elevation_m: elevation_m,
            heading_deg: Some(headings[i]),
            crr: None,
            end_corner_radius_m: radii[i + 1],
        });
        // Integrate the clipped gradient so the plotted profile is the ridden one.
        elevation_m += grade * step_m;
    }
    let sigma = (options.smoothing_sigma_m > 0.0).then_some(options.smoothing_sigma_m);
    let mut course = Course::new(sections, raw_ascent_m, sigma);
    course.route = Some(nodes.iter().map(|p| (p.lat_deg, p.lon_deg)).collect());
    Ok(course)
}

/// Linear interpolation of the track at n + 1 equally spaced distances,
/// n = max(1, round(distance / step)).
fn resample(points: &[TrackPoint], cumulative_m: &[f64], step_m: f64) -> Vec<TrackPoint> {
    let distance_m = cumulative_m[cumulative_m.len() - 1];
    let n = ((distance_m / step_m).round() as usize).max(1);
    let step = distance_m / n as f64;
    let mut out = Vec::with_capacity(n + 1);
    let mut j = 0;
    for i in 0..=n {
        let s = if i == n { distance_m } else { i as f64 * step };
        while j + 2 < cumulative_m.len() && cumulative_m[j + 1] < s {
            j += 1;
        }
        let (a, b) = (points[j], points[j + 1]);
        let t = ((s - cumulative_m[j]) / (cumulative_m[j + 1] - cumulative_m[j])).clamp(0.0, 1.0);
        out.push(TrackPoint {
            lat_deg: a.lat_deg + t * (b.lat_deg - a.lat_deg),
            lon_deg: a.lon_deg + t * (b.lon_deg - a.lon_deg),
            elevation_m: a.elevation_m + t * (b.elevation_m - a.elevation_m),
        });
    }
    out
}

/// Gaussian kernel smoothing of equally spaced values (spacing `step_m`)
/// with standard deviation `sigma_m`, truncated at 3σ and renormalised at
/// the ends of the course.
pub(crate) fn gaussian_smooth(values: &[f64], step_m: f64, sigma_m: f64) -> Vec<f64> {
    if sigma_m <= 0.0 || values.len() < 3 {
        return values.to_vec();
    }
    let half = ((3.0 * sigma_m / step_m).ceil() as usize).max(1);
    let weights: Vec<f64> = (0..=half).map(|k| (-0.5 * (k as f64 * step_m / sigma_m).powi(2)).exp()).collect();
    let n = values.len();
    (0..n)
        .map(|i| {
            let lo = i.saturating_sub(half);
            let hi = (i + half).min(n - 1);
            let (mut sum, mut wsum) = (0.0, 0.0);
            for (j, v) in values.iter().enumerate().take(hi + 1).skip(lo) {
                let w = weights[i.abs_diff(j)];
                sum += w * v;
                wsum += w;
            }
            sum / wsum
        })
        .collect()
}

/// Plan-view bend radius at every node: R = arc / |Δψ|, where Δψ is the
/// change of heading between the chords from the node
/// [`CURVATURE_HALF_WINDOW_M`] back and forward, and arc that half-window.
/// A reversal (U-turn) gives Δψ = π. `None` at the ends and on straights.
fn bend_radii(nodes: &[TrackPoint], step_m: f64) -> Vec<Option<f64>> {
    let w = ((CURVATURE_HALF_WINDOW_M / step_m).round() as usize).max(1);
    let n = nodes.len();
    (0..n)
        .map(|i| {
            if i < w || i + w >= n {
                return None;
            }
            let (a, b, c) = (nodes[i - w], nodes[i], nodes[i + w]);
            let back = initial_bearing_deg(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg);
            let ahead = initial_bearing_deg(b.lat_deg, b.lon_deg, c.lat_deg, c.lon_deg);
            let turn = heading_change_deg(back, ahead).abs().to_radians();
            let radius = w as f64 * step_m / turn;
            (turn > 0.0 && radius < MAX_CORNER_RADIUS_M).then_some(radius)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::course::geo::EARTH_RADIUS_M;

    /// Points due north from (45, 13), `step_m` apart, elevation from `ele`.
    fn northward(n: usize, step_m: f64, ele: impl Fn(f64) -> f64) -> Vec<TrackPoint> {
        let dlat = (step_m / EARTH_RADIUS_M).to_degrees();
        (0..n).map(|i| TrackPoint { lat_deg: 45.0 + i as f64 * dlat, lon_deg: 13.0, elevation_m: ele(i as f64 * step_m) }).collect()
    }

    #[test]
    fn straight_climb_resamples_to_equal_steps_with_its_gradient() {
        let pts = northward(11, 37.0, |s| 0.04 * s);
        let course = Course::from_track(&pts, &TrackOptions { resample_m: 10.0, smoothing_sigma_m: 0.0 }).unwrap();
        let s = course.summary();
        assert!((s.distance_m - 370.0).abs() < 1e-6);
        assert_eq!(course.sections().len(), 37);
        assert!(course.sections().iter().all(|sec| (sec.grade - 0.04).abs() < 1e-9));
        assert!(course.sections().iter().all(|sec| sec.end_corner_radius_m.is_none()));
        assert!(course.sections().iter().all(|sec| sec.heading_deg.unwrap().abs() < 1e-6));
    }

    #[test]
    fn smoothing_keeps_a_linear_climb_inside_the_course() {
        let v: Vec<f64> = (0..50).map(|i| 2.0 * i as f64).collect();
        let sm = gaussian_smooth(&v, 10.0, 30.0);
        for i in 10..40 {
            assert!((sm[i] - v[i]).abs() < 1e-9);
        }
    }

    #[test]
    fn smoothing_removes_alternating_noise() {
        let v: Vec<f64> = (0..200).map(|i| if i % 2 == 0 { 1.0 } else { -1.0 }).collect();
        let raw = summary::ascent_of(v.iter().copied());
        let sm = summary::ascent_of(gaussian_smooth(&v, 10.0, 50.0));
        assert!(raw > 190.0 && sm < 0.5, "{raw} {sm}");
    }

    #[test]
    fn a_reversal_is_a_tight_bend() {
        let mut pts = northward(30, 10.0, |_| 0.0);
        let back: Vec<TrackPoint> = pts.iter().rev().skip(1).map(|p| TrackPoint { lon_deg: p.lon_deg + 1e-6, ..*p }).collect();
        pts.extend(back);
        let course = Course::from_track(&pts, &TrackOptions::default()).unwrap();
        let r = course.summary().min_corner_radius_m.unwrap();
        assert!(r < 10.0, "{r}");
        assert!((course.distance_m() - 580.0).abs() < 0.1);
    }

    #[test]
    fn repeated_points_and_missing_elevation() {
        let mut pts = northward(5, 10.0, |_| 0.0);
        pts.insert(2, pts[2]);
        assert!(Course::from_track(&pts, &TrackOptions::default()).is_ok());
        pts[3].elevation_m = f64::NAN;
        assert_eq!(Course::from_track(&pts, &TrackOptions::default()), Err(CourseError::MissingElevation { index: 3 }));
        let same = vec![pts[0]; 4];
        assert_eq!(Course::from_track(&same, &TrackOptions::default()), Err(CourseError::TooFewPoints { count: 1 }));
    }
}
