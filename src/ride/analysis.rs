//! What a recording says about the ride: its pauses (the recording stopped),
//! its stops (the rider stood still), moving time, and its figures, computed
//! for the power each sample holds until the next one, pauses left out.

use super::Recording;
use super::time::format_utc;
use crate::sim::metrics::{PowerTrace, WPrime};
use serde::Serialize;

/// A gap between samples longer than this is a pause in the recording, s.
pub const PAUSE_GAP_S: f64 = 10.0;
/// Below this speed the rider is stopped, m/s.
pub const STOP_SPEED_MPS: f64 = 1.0;
/// A stop lasts at least this long, s (a slow U-turn is not one).
pub const STOP_MIN_S: f64 = 5.0;

/// A span of the ride, in seconds from its first sample, and where it was.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Interval {
    pub start_s: f64,
    pub end_s: f64,
    /// Distance at its start, m (when the ride has distances).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub at_m: Option<f64>,
}

/// The ride's power figures, as a plan's (docs/model.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Figures {
    /// Time with power: the recording less its pauses, s.
    pub duration_s: f64,
    pub mean_power_w: f64,
    pub normalized_power_w: f64,
    pub max_power_w: f64,
    pub max_30s_power_w: f64,
    pub work_j: f64,
    /// With CP and W′ given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lowest_w_prime_balance_j: Option<f64>,
}

/// The columns of the time series, for plotting (null where a sample lacks one).
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Series {
    pub time_s: Vec<f64>,
    pub distance_m: Vec<Option<f64>>,
    pub altitude_m: Vec<Option<f64>>,
    pub speed_mps: Vec<Option<f64>>,
    pub power_w: Vec<Option<f64>>,
    pub cadence_rpm: Vec<Option<f64>>,
    pub heart_rate_bpm: Vec<Option<f64>>,
    pub temperature_c: Vec<Option<f64>>,
}

/// What `velopace ride` prints.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct RideReport {
    /// The first sample's time, UTC.
    pub start_utc: String,
    pub samples: usize,
    pub merged_duplicates: usize,
    pub filled_altitudes: usize,
    pub filled_positions: usize,
    /// Samples without power (counted as 0 W in the figures).
    pub samples_without_power: usize,
    /// `recorded` or `positions` (along the track) or `none`.
    pub distance_source: &'static str,
    /// `recorded`, `distance` (its change between samples) or `none`.
    pub speed_source: &'static str,
    pub elapsed_s: f64,
    pub moving_time_s: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance_m: Option<f64>,
    pub pauses: Vec<Interval>,
    pub stops: Vec<Interval>,
    /// Null when the file has no power.
    pub figures: Option<Figures>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub series: Option<Series>,
}

impl Recording {
    /// Each sample's seconds from the first, to the microsecond (a file's
    /// times carry at most milliseconds; the rest is the epoch's rounding).
    pub(crate) fn offsets_s(&self) -> Vec<f64> {
        let t0 = self.samples[0].time_unix_s;
        self.samples.iter().map(|x| ((x.time_unix_s - t0) * 1e6).round() / 1e6).collect()
    }

    /// The stops: runs of samples slower than [`STOP_SPEED_MPS`], not
    /// broken by a pause, lasting at least [`STOP_MIN_S`] — from the first
    /// slow sample to the next sample after the run; `t` from [`Self::offsets_s`].
    pub(crate) fn stops(&self, t: &[f64]) -> Vec<Interval> {
        let s = &self.samples;
        let mut stops = Vec::new();
        let slow = |k: usize| s[k].speed_mps.is_some_and(|v| v < STOP_SPEED_MPS);
        let mut k = 0;
        while k < s.len() {
            if !slow(k) {
                k += 1;
                continue;
            }
            let first = k;
            while k + 1 < s.len() && slow(k + 1) && t[k + 1] - t[k] <= PAUSE_GAP_S {
                k += 1;
            }
            let end = if k + 1 < s.len() && t[k + 1] - t[k] <= PAUSE_GAP_S { t[k + 1] } else { t[k] };
            if end - t[first] >= STOP_MIN_S {
                stops.push(Interval { start_s: t[first], end_s: end, at_m: s[first].distance_m });
            }
            k += 1;
        }
        stops
    }
}

impl RideReport {
    /// The report of `recording`, with the W′ balance for `w_prime` and the
    /// time series if `with_series`.
    pub fn of(recording: &Recording, w_prime: Option<(f64, f64)>, with_series: bool) -> Self {
        let s = &recording.samples;
        let t0 = s[0].time_unix_s;
        let t = recording.offsets_s();
        let at = |k: usize| s[k].distance_m;
        let pauses: Vec<Interval> = (1..s.len())
            .filter(|&k| t[k] - t[k - 1] > PAUSE_GAP_S)
            .map(|k| Interval { start_s: t[k - 1], end_s: t[k], at_m: at(k - 1) })
            .collect();
        let stops = recording.stops(&t);
        let elapsed_s = t[t.len() - 1];
        let paused: f64 = pauses.iter().map(|p| p.end_s - p.start_s).sum();
        let stopped: f64 = stops.iter().map(|p| p.end_s - p.start_s).sum();
        let samples_without_power = s.iter().filter(|x| x.power_w.is_none()).count();
        let figures = (samples_without_power < s.len()).then(|| {
            let pieces =
                (1..s.len()).filter(|&k| t[k] - t[k - 1] <= PAUSE_GAP_S).map(|k| (t[k] - t[k - 1], s[k - 1].power_w.unwrap_or(0.0)));
            let trace = PowerTrace::from_pieces(pieces);
            let duration_s = trace.duration_s();
            let work_j = trace.work_j();
            let lowest = w_prime.map(|(cp_w, w_prime_j)| trace.lowest_w_prime_balance_j(&WPrime { cp_w, w_prime_j }));
            Figures {
                duration_s,
                mean_power_w: if duration_s > 0.0 { work_j / duration_s } else { 0.0 },
                normalized_power_w: trace.normalized_power_w(),
                max_power_w: trace.max_power_w(),
                max_30s_power_w: trace.max_30s_power_w(),
                work_j,
                lowest_w_prime_balance_j: lowest,
            }
        });
        let distance_m = match (s[0].distance_m, s[s.len() - 1].distance_m) {
            (Some(a), Some(b)) => Some(b - a),
            _ => None,
        };
        let series = with_series.then(|| Series {
            time_s: t.clone(),
            distance_m: s.iter().map(|x| x.distance_m).collect(),
            altitude_m: s.iter().map(|x| x.altitude_m).collect(),
            speed_mps: s.iter().map(|x| x.speed_mps).collect(),
            power_w: s.iter().map(|x| x.power_w).collect(),
            cadence_rpm: s.iter().map(|x| x.cadence_rpm).collect(),
            heart_rate_bpm: s.iter().map(|x| x.heart_rate_bpm).collect(),
            temperature_c: s.iter().map(|x| x.temperature_c).collect(),
        });
        Self {
            start_utc: format_utc(t0),
            samples: s.len(),
            merged_duplicates: recording.merged_duplicates,
            filled_altitudes: recording.filled_altitudes,
            filled_positions: recording.filled_positions,
            samples_without_power,
            distance_source: recording.distance_source,
            speed_source: recording.speed_source,
            elapsed_s,
            moving_time_s: (elapsed_s - paused - stopped).max(0.0),
            distance_m,
            pauses,
            stops,
            figures,
            series,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::Sample;
    use super::*;

    /// One sample a second at `speed`, `power`.
    fn ride(rows: &[(f64, f64, f64)]) -> Recording {
        let samples = rows
            .iter()
            .map(|&(t, v, p)| Sample { time_unix_s: 1.0e9 + t, speed_mps: Some(v), power_w: Some(p), ..Sample::default() })
            .collect();
        Recording::new(samples).unwrap()
    }

    #[test]
    fn pauses_stops_and_figures() {
        // 0–20 s at 10 m/s and 200 W; stopped 20–30 s; a 60 s pause; 90–100 s at 300 W.
        let mut rows: Vec<(f64, f64, f64)> = (0..20).map(|t| (f64::from(t), 10.0, 200.0)).collect();
        rows.extend((20..30).map(|t| (f64::from(t), 0.0, 0.0)));
        rows.extend((90..=100).map(|t| (f64::from(t), 10.0, 300.0)));
        let report = RideReport::of(&ride(&rows), Some((250.0, 10_000.0)), false);
        assert_eq!(report.pauses, [Interval { start_s: 29.0, end_s: 90.0, at_m: None }]);
        assert_eq!(report.stops, [Interval { start_s: 20.0, end_s: 29.0, at_m: None }]);
        assert_eq!(report.elapsed_s, 100.0);
        assert_eq!(report.moving_time_s, 100.0 - 61.0 - 9.0);
        let f = report.figures.unwrap();
        // 20 s at 200 W, 9 s at 0 (the sample at 29 s holds over no time: the pause follows), 10 s at 300 W.
        assert_eq!(f.duration_s, 39.0);
        assert_eq!(f.work_j, 20.0 * 200.0 + 10.0 * 300.0);
        assert_eq!(f.max_power_w, 300.0);
        assert!((f.mean_power_w - 7000.0 / 39.0).abs() < 1e-9);
        assert!(f.normalized_power_w > f.mean_power_w && f.max_30s_power_w < 300.0);
        assert!((f.lowest_w_prime_balance_j.unwrap() - (10_000.0 - 500.0)).abs() < 1.0);
    }

    #[test]
    fn a_slow_u_turn_is_no_stop_and_a_ride_without_power_has_no_figures() {
        let rows: Vec<(f64, f64, f64)> = (0..30).map(|t| (f64::from(t), if (10..13).contains(&t) { 0.5 } else { 8.0 }, 0.0)).collect();
        let report = RideReport::of(&ride(&rows), None, true);
        assert!(report.stops.is_empty() && report.pauses.is_empty());
        assert_eq!(report.series.unwrap().time_s.len(), 30);
        let bare = Recording::new(vec![Sample { time_unix_s: 5.0, ..Sample::default() }, Sample { time_unix_s: 6.0, ..Sample::default() }]);
        assert!(RideReport::of(&bare.unwrap(), None, false).figures.is_none());
    }
}
