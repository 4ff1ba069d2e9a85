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
/// Half-width of the shorter window that sees a hairpin or U-turn within a
/// few metres, m. Used only where the recorded points lie at most this far
/// apart: between sparser points the shape of a turn is unknown.
pub(crate) const TIGHT_HALF_WINDOW_M: f64 = 10.0;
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
    let radii = bend_radii(&nodes, step_m, &kept, &cumulative_m);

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

/// The track's position `s_m` along it (clamped to its ends).
fn position_at(points: &[TrackPoint], cumulative_m: &[f64], s_m: f64) -> (f64, f64) {
    let j = cumulative_m.partition_point(|&c| c <= s_m).clamp(1, cumulative_m.len() - 1) - 1;
    let (a, b) = (points[j], points[j + 1]);
    let t = ((s_m - cumulative_m[j]) / (cumulative_m[j + 1] - cumulative_m[j])).clamp(0.0, 1.0);
    (a.lat_deg + t * (b.lat_deg - a.lat_deg), a.lon_deg + t * (b.lon_deg - a.lon_deg))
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

/// |Δψ|, degrees: the change of heading from the chord `a`→`b` to the
/// chord `b`→`c` (positions as (lat, lon) in degrees).
pub(crate) fn chord_turn_deg(a: (f64, f64), b: (f64, f64), c: (f64, f64)) -> f64 {
    let back = initial_bearing_deg(a.0, a.1, b.0, b.1);
    let ahead = initial_bearing_deg(b.0, b.1, c.0, c.1);
    heading_change_deg(back, ahead).abs()
}

/// R = w / |Δψ| for the change of heading Δψ between the chords from
/// `b` to the points `a` and `c` a half-window w behind and ahead.
fn chord_radius(a: (f64, f64), b: (f64, f64), c: (f64, f64), w_m: f64) -> Option<f64> {
    let turn = chord_turn_deg(a, b, c).to_radians();
    (turn > 0.0).then(|| w_m / turn)
}

/// Plan-view bend radius at every node: R = arc / |Δψ|, where Δψ is the
/// change of heading between the chords from the node a half-window back
/// and forward, and arc that half-window. Over [`CURVATURE_HALF_WINDOW_M`]
/// a reversal gives at best 20 m / π ≈ 6.4 m, however tight it is. Where
/// the recorded points lie at most [`TIGHT_HALF_WINDOW_M`] apart, the
/// [`TIGHT_HALF_WINDOW_M`] window is measured too, on the recorded track at
/// metre spacing around the node (a turn shorter than the resampling step
/// falls between nodes), and the smaller radius kept: a U-turn a few
/// metres across comes out a few metres. `None` at the ends and on
/// straights.
fn bend_radii(nodes: &[TrackPoint], step_m: f64, track: &[TrackPoint], cumulative_m: &[f64]) -> Vec<Option<f64>> {
    let wide = ((CURVATURE_HALF_WINDOW_M / step_m).round() as usize).max(1);
    let n = nodes.len();
    let at = |s_m: f64| position_at(track, cumulative_m, s_m);
    let node = |p: TrackPoint| (p.lat_deg, p.lon_deg);
    let tight = |s_m: f64| {
        let (lo, hi) = (s_m - step_m / 2.0 - TIGHT_HALF_WINDOW_M, s_m + step_m / 2.0 + TIGHT_HALF_WINDOW_M);
        let first = cumulative_m.partition_point(|&c| c <= lo).saturating_sub(1);
        let dense = cumulative_m[first..].windows(2).take_while(|w| w[0] < hi).all(|w| w[1] - w[0] <= TIGHT_HALF_WINDOW_M);
        if !dense {
            return None;
        }
        let probes = (step_m.ceil() as usize).max(1);
        (0..=probes)
            .filter_map(|k| {
                let s = s_m - step_m / 2.0 + step_m * k as f64 / probes as f64;
                chord_radius(at(s - TIGHT_HALF_WINDOW_M), at(s), at(s + TIGHT_HALF_WINDOW_M), TIGHT_HALF_WINDOW_M)
            })
            .reduce(f64::min)
    };
    (0..n)
        .map(|i| {
            if i < wide || i + wide >= n {
                return None;
            }
            let wide_radius = chord_radius(node(nodes[i - wide]), node(nodes[i]), node(nodes[i + wide]), wide as f64 * step_m);
            let r = match (wide_radius, tight(i as f64 * step_m)) {
                (Some(a), Some(b)) => a.min(b),
                (a, b) => a.or(b)?,
            };
            (r < MAX_CORNER_RADIUS_M).then_some(r)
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

    /// A semicircular U-turn of `radius_m` between two 200 m legs, points
    /// `spacing_m` apart along the path.
    fn hairpin(radius_m: f64, spacing_m: f64) -> Vec<TrackPoint> {
        let m_per_deg = EARTH_RADIUS_M.to_radians();
        let arc = std::f64::consts::PI * radius_m;
        let total = 400.0 + arc;
        let n = (total / spacing_m).round() as usize;
        (0..=n)
            .map(|k| {
                let s = k as f64 * total / n as f64;
                // Up the east leg, round the top, down the west leg (x east, y north).
                let (x, y) = if s < 200.0 {
                    (radius_m, s)
                } else if s < 200.0 + arc {
                    let a = (s - 200.0) / radius_m;
                    (radius_m * a.cos(), 200.0 + radius_m * a.sin())
                } else {
                    (-radius_m, 200.0 - (s - 200.0 - arc))
                };
                TrackPoint { lat_deg: 45.0 + y / m_per_deg, lon_deg: 13.0 + x / (m_per_deg * 45f64.to_radians().cos()), elevation_m: 0.0 }
            })
            .collect()
    }

    #[test]
    fn a_densely_recorded_u_turn_is_seen_a_few_metres_across() {
        let options = TrackOptions { resample_m: 10.0, smoothing_sigma_m: 0.0 };
        let dense = Course::from_track(&hairpin(4.0, 3.0), &options).unwrap();
        let r = dense.summary().min_corner_radius_m.unwrap();
        assert!((2.5..5.0).contains(&r), "{r}");
        // Between points 30 m apart only the wide window is trusted.
        let sparse = Course::from_track(&hairpin(4.0, 30.0), &options).unwrap();
        let r = sparse.summary().min_corner_radius_m.unwrap();
        assert!(r > 6.0 && r < 10.0, "{r}");
    }

    #[test]
    fn a_wide_bend_keeps_its_radius_at_both_windows() {
        let m_per_deg = EARTH_RADIUS_M.to_radians();
        let radius_m: f64 = 120.0;
        let pts: Vec<TrackPoint> = (0..=200)
            .map(|k| {
                let a = k as f64 * 2.0 / radius_m;
                let (x, y) = (radius_m * (1.0 - a.cos()), radius_m * a.sin());
                TrackPoint { lat_deg: 45.0 + y / m_per_deg, lon_deg: 13.0 + x / (m_per_deg * 45f64.to_radians().cos()), elevation_m: 0.0 }
            })
            .collect();
        let course = Course::from_track(&pts, &TrackOptions { resample_m: 10.0, smoothing_sigma_m: 0.0 }).unwrap();
        let radii: Vec<f64> = course.sections().iter().filter_map(|s| s.end_corner_radius_m).collect();
        assert!(radii.len() > 30);
        assert!(radii.iter().all(|r| (r - radius_m).abs() < 0.02 * radius_m), "{radii:?}");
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
