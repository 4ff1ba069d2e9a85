//! Corners as recorded riders take them (docs/corners.md): every sharp bend
//! of a ride's track, measured by the course pipeline as a plan's course
//! is, the lowest speed the rider held through it and the lateral
//! acceleration that asked; and the practical limit on lateral acceleration
//! fitted to such bends over many rides.

use super::Recording;
use super::analysis::{PAUSE_GAP_S, STOP_SPEED_MPS};
use crate::course::geo::haversine_m;
use crate::course::track::{CURVATURE_HALF_WINDOW_M, chord_turn_deg};
use crate::course::{Course, TrackOptions, TrackPoint};
use serde::Serialize;

/// A bend is sharp (a junction, hairpin or U-turn, where the bend and not
/// the road sets the speed) when the heading turns at least this much
/// between the chords [`CURVATURE_HALF_WINDOW_M`] behind and ahead, degrees.
pub const SHARP_TURN_DEG: f64 = 45.0;
/// The recorded speeds within this distance of a bend's apex are the
/// rider's through it, and no sharper node lies this close to an apex, m.
pub const BEND_REACH_M: f64 = 25.0;
/// The fitted limit is this quantile of the bends' lateral accelerations:
/// the median, so that the model takes each class of bend at about the
/// speed the median recorded rider held (docs/corners.md).
pub const LIMIT_QUANTILE: f64 = 0.5;
/// A lowest speed through a bend above this, or a lateral acceleration
/// above [`MAX_PLAUSIBLE_ACCEL_MPS2`], is no rider's: the file's times are
/// not a ride's (a drawn course's made-up times), m/s.
pub const MAX_PLAUSIBLE_SPEED_MPS: f64 = 30.0;
/// 1 g, a 45° lean: more than any rider holds through a bend, m/s².
pub const MAX_PLAUSIBLE_ACCEL_MPS2: f64 = crate::G_MPS2;
/// Turn classes the fit reports separately, degrees.
const TURN_CLASSES_DEG: [(f64, f64); 3] = [(45.0, 90.0), (90.0, 135.0), (135.0, 180.0)];

/// One sharp bend of a ride.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Bend {
    /// Where its apex is along the track, m.
    pub at_m: f64,
    /// Heading change over the chords 20 m behind and ahead of the apex, degrees.
    pub turn_deg: f64,
    /// Its tightest plan-view radius as the course pipeline measures it, m.
    pub radius_m: f64,
    /// The lowest recorded speed within 25 m of the apex, m/s.
    pub min_speed_mps: f64,
    /// min_speed² / radius, m/s².
    pub lateral_accel_mps2: f64,
}

/// A ride's sharp bends, and those it did not count.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct RideBends {
    pub bends: Vec<Bend>,
    /// Sharp bends where the rider stopped (below 1 m/s) or the recording
    /// paused, which say nothing about cornering.
    pub stopped_or_paused: usize,
    /// Sharp bends taken faster than 30 m/s, or at more than 1 g, by the
    /// file's times: not a rider's speeds (a drawn course's made-up
    /// times), left out.
    pub implausible_speed: usize,
}

/// One class of turn in the fit: what riders held and what the fitted
/// limit lets the model ride.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct TurnClass {
    pub from_deg: f64,
    pub to_deg: f64,
    pub bends: usize,
    pub median_radius_m: f64,
    pub median_min_speed_mps: f64,
    /// sqrt(radius · limit), the median over the class, m/s.
    pub median_model_speed_mps: f64,
}

/// The practical lateral-acceleration limit fitted to bends.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct CornerFit {
    pub bends: usize,
    /// The [`LIMIT_QUANTILE`] quantile of the bends' lateral accelerations, m/s².
    pub max_lateral_accel_mps2: f64,
    pub quantile: f64,
    /// The lateral accelerations' 10 % and 90 % quantiles, m/s²: the spread
    /// among riders and bends.
    pub spread_mps2: (f64, f64),
    pub by_turn: Vec<TurnClass>,
}

/// One ride's sharp bends and the limit fitted to them (what
/// `GET /v1/rides/{id}/corners` answers).
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Corners {
    pub bends: Vec<Bend>,
    /// Sharp bends where the rider stopped or the recording paused.
    pub stopped_or_paused: usize,
    /// Sharp bends whose speeds are no rider's (past 30 m/s or 1 g).
    pub implausible_speed: usize,
    /// The median lateral acceleration and its classes; null without bends.
    pub fit: Option<CornerFit>,
}

/// The sharp bends of `recording` and the limit they fit.
pub fn of(recording: &Recording) -> Result<Corners, CornerError> {
    let found = bends(recording)?;
    let fit = fit(&found.bends);
    Ok(Corners { bends: found.bends, stopped_or_paused: found.stopped_or_paused, implausible_speed: found.implausible_speed, fit })
}

/// Why a ride's bends cannot be measured.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CornerError {
    #[error("the ride has no positions to find its bends in")]
    NoPositions,
    #[error("the ride records no speed")]
    NoSpeed,
    #[error("the ride's track is not a course: {0}")]
    Track(String),
}

/// The sharp bends of `recording`.
pub fn bends(recording: &Recording) -> Result<RideBends, CornerError> {
    let s: Vec<_> = recording.samples.iter().filter(|x| x.position_deg.is_some()).collect();
    if s.len() < 2 {
        return Err(CornerError::NoPositions);
    }
    if s.iter().all(|x| x.speed_mps.is_none()) {
        return Err(CornerError::NoSpeed);
    }
    let position = |k: usize| s[k].position_deg.unwrap_or_default();
    let points: Vec<TrackPoint> = (0..s.len())
        .map(|k| TrackPoint { lat_deg: position(k).0, lon_deg: position(k).1, elevation_m: s[k].altitude_m.unwrap_or(0.0) })
        .collect();
    let course = Course::from_track(&points, &TrackOptions::default()).map_err(|e| CornerError::Track(e.to_string()))?;
    // Each sample's distance along the track, as the course pipeline measures it.
    let mut along = vec![0.0; s.len()];
    for k in 1..s.len() {
        let (a, b) = (position(k - 1), position(k));
        along[k] = along[k - 1] + haversine_m(a.0, a.1, b.0, b.1);
    }
    let nodes = course.route().unwrap_or_default();
    let n = nodes.len();
    if n < 3 {
        return Ok(RideBends { bends: Vec::new(), stopped_or_paused: 0, implausible_speed: 0 });
    }
    let step_m = course.distance_m() / (n - 1) as f64;
    let w = ((CURVATURE_HALF_WINDOW_M / step_m).round() as usize).max(1);
    let turn_deg: Vec<f64> = (0..n)
        .map(|i| {
            if i < w || i + w >= n {
                return 0.0;
            }
            chord_turn_deg(nodes[i - w], nodes[i], nodes[i + w])
        })
        .collect();
    // Node i's radius is that at the end of section i − 1.
    let radius = |i: usize| if i == 0 { None } else { course.sections()[i - 1].end_corner_radius_m };
    // Nodes within BEND_REACH_M of the apex (by distance, not rounded steps).
    let apart = (BEND_REACH_M / step_m + 1e-9).floor() as usize;
    let reach = (CURVATURE_HALF_WINDOW_M / step_m).round() as usize;
    let mut found = RideBends { bends: Vec::new(), stopped_or_paused: 0, implausible_speed: 0 };
    for i in 0..n {
        let t = turn_deg[i];
        let (lo, hi) = (i.saturating_sub(apart), (i + apart).min(n - 1));
        // The apex: the sharpest node within reach (the first of equals).
        if t < SHARP_TURN_DEG || (lo..=hi).any(|j| turn_deg[j] > t || (j < i && turn_deg[j] == t)) {
            continue;
        }
        let Some(radius_m) = (i.saturating_sub(reach)..=(i + reach).min(n - 1)).filter_map(radius).reduce(f64::min) else {
            continue;
        };
        let at_m = i as f64 * step_m;
        let near: Vec<usize> = (0..s.len()).filter(|&k| (along[k] - at_m).abs() <= BEND_REACH_M).collect();
        let paused = near.windows(2).any(|p| s[p[1]].time_unix_s - s[p[0]].time_unix_s > PAUSE_GAP_S);
        let speeds: Vec<f64> = near.iter().filter_map(|&k| s[k].speed_mps).collect();
        let Some(min_speed_mps) = speeds.iter().copied().reduce(f64::min) else {
            continue;
        };
        if paused || min_speed_mps < STOP_SPEED_MPS {
            found.stopped_or_paused += 1;
            continue;
        }
        if min_speed_mps > MAX_PLAUSIBLE_SPEED_MPS || min_speed_mps * min_speed_mps / radius_m > MAX_PLAUSIBLE_ACCEL_MPS2 {
            found.implausible_speed += 1;
            continue;
        }
        found.bends.push(Bend { at_m, turn_deg: t, radius_m, min_speed_mps, lateral_accel_mps2: min_speed_mps * min_speed_mps / radius_m });
    }
    Ok(found)
}

/// The `q` quantile of ascending `sorted` values, interpolated linearly
/// between order statistics (the value at rank (n − 1)·q, from 0).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * q;
    let k = h.floor() as usize;
    match sorted.get(k + 1) {
        Some(next) => sorted[k] + (h - k as f64) * (next - sorted[k]),
        None => sorted[k],
    }
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    quantile(&values, 0.5)
}

/// The limit fitted to `bends`; `None` without bends.
pub fn fit(bends: &[Bend]) -> Option<CornerFit> {
    if bends.is_empty() {
        return None;
    }
    let mut accel: Vec<f64> = bends.iter().map(|b| b.lateral_accel_mps2).collect();
    accel.sort_by(f64::total_cmp);
    let limit = quantile(&accel, LIMIT_QUANTILE);
    let by_turn = TURN_CLASSES_DEG
        .iter()
        .filter_map(|&(from_deg, to_deg)| {
            let class: Vec<&Bend> = bends.iter().filter(|b| b.turn_deg >= from_deg && (b.turn_deg < to_deg || to_deg >= 180.0)).collect();
            (!class.is_empty()).then(|| TurnClass {
                from_deg,
                to_deg,
                bends: class.len(),
                median_radius_m: median(class.iter().map(|b| b.radius_m).collect()),
                median_min_speed_mps: median(class.iter().map(|b| b.min_speed_mps).collect()),
                median_model_speed_mps: median(class.iter().map(|b| (b.radius_m * limit).sqrt()).collect()),
            })
        })
        .collect();
    Some(CornerFit {
        bends: bends.len(),
        max_lateral_accel_mps2: limit,
        quantile: LIMIT_QUANTILE,
        spread_mps2: (quantile(&accel, 0.1), quantile(&accel, 0.9)),
        by_turn,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bend(turn_deg: f64, radius_m: f64, v: f64) -> Bend {
        Bend { at_m: 0.0, turn_deg, radius_m, min_speed_mps: v, lateral_accel_mps2: v * v / radius_m }
    }

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0];
        assert_eq!(quantile(&v, 0.9), 10.0);
        assert_eq!(quantile(&v, 0.5), 6.0);
        assert!((quantile(&[1.0, 2.0], 0.9) - 1.9).abs() < 1e-12);
        assert_eq!(quantile(&[3.0], 0.9), 3.0);
    }

    #[test]
    fn the_fit_is_the_quantile_and_classes_hold_their_bends() {
        let bends: Vec<Bend> = (1..=10).map(|k| bend(if k <= 5 { 60.0 } else { 170.0 }, 4.0, k as f64)).collect();
        let f = fit(&bends).unwrap();
        assert!((f.max_lateral_accel_mps2 - (25.0 + 0.5 * 11.0) / 4.0).abs() < 1e-12);
        assert!((f.spread_mps2.1 - (81.0 + 0.1 * 19.0) / 4.0).abs() < 1e-12);
        assert_eq!(f.by_turn.len(), 2);
        assert_eq!(f.by_turn[0].bends + f.by_turn[1].bends, 10);
        assert_eq!(f.by_turn[1].median_min_speed_mps, 8.0);
        assert!(fit(&[]).is_none());
    }
}
