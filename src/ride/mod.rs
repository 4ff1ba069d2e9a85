//! Recorded rides: a FIT, TCX or GPX activity (also gzip-compressed) read
//! into a time series of samples in UTC, with duplicate timestamps merged,
//! the few missing altitudes and positions interpolated (and counted),
//! distance and speed derived where the file lacks them, pauses in the
//! recording and stops on the road found, and the ride's figures: mean,
//! normalized, max and best 30 s power, work and, with CP and W′, the
//! lowest W′ balance — the plan's own definitions (docs/model.md).

mod analysis;
mod calibrate;
pub mod corners;
mod fit;
mod predict;
mod time;
mod xml;

pub use analysis::{Figures, Interval, RideReport};
pub use calibrate::{
    AIR_DENSITY_RANGE_KG_M3, CRR_PRIOR_RANGE, Calibration, CalibrationError, CalibrationInputs, air_density, air_density_in, calibrate,
};
pub use predict::{PowerPlacement, Prediction, PredictionError, Split, predict};

use crate::course::formats::FileFormat;
use crate::course::geo::haversine_m;

/// The most samples a ride may have: 55 hours at one a second.
pub const MAX_SAMPLES: usize = 200_000;

/// Why a file is not a ride.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RideError {
    #[error("{0}")]
    Unreadable(String),
    #[error("the ride has more than {limit} samples")]
    TooManySamples { limit: usize },
    #[error("the file has no samples with a time")]
    NoSamples,
    #[error("the ride has fewer than two samples from {from_s} s to {to_s} s")]
    EmptyWindow { from_s: f64, to_s: f64 },
}

/// One sample of a recording, as the file gives it (times in UTC seconds
/// since 1970).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Sample {
    pub(crate) time_unix_s: f64,
    pub(crate) position_deg: Option<(f64, f64)>,
    pub(crate) altitude_m: Option<f64>,
    pub(crate) distance_m: Option<f64>,
    pub(crate) speed_mps: Option<f64>,
    pub(crate) power_w: Option<f64>,
    pub(crate) cadence_rpm: Option<f64>,
    pub(crate) heart_rate_bpm: Option<f64>,
    pub(crate) temperature_c: Option<f64>,
}

/// A ride's samples in time order, one per timestamp, with what was done
/// to make them so.
#[derive(Debug, Clone)]
pub struct Recording {
    pub(crate) samples: Vec<Sample>,
    /// Samples that shared a timestamp with another and were merged into it.
    pub(crate) merged_duplicates: usize,
    /// Samples whose altitude (position) was interpolated from their neighbours'.
    pub(crate) filled_altitudes: usize,
    pub(crate) filled_positions: usize,
    /// Where distance and speed came from: the file, or derived.
    pub(crate) distance_source: &'static str,
    pub(crate) speed_source: &'static str,
}

impl Recording {
    /// The part of the ride from `from_s` to `to_s` seconds after its first
    /// sample (both ends included), e.g. to calibrate on one part of a ride
    /// and predict another.
    pub fn window(&self, from_s: f64, to_s: f64) -> Result<Recording, RideError> {
        let t0 = self.samples.first().map_or(0.0, |s| s.time_unix_s);
        let samples: Vec<Sample> = self.samples.iter().filter(|s| (from_s..=to_s).contains(&(s.time_unix_s - t0))).copied().collect();
        if samples.len() < 2 {
            return Err(RideError::EmptyWindow { from_s, to_s });
        }
        Ok(Recording { samples, ..self.clone() })
    }
}

/// Reads a ride from a file of `format` (gzip-compressed or not).
pub fn read(format: FileFormat, bytes: &[u8]) -> Result<Recording, RideError> {
    let unpacked;
    let bytes = if bytes.starts_with(&[0x1f, 0x8b]) {
        unpacked = crate::course::formats::gunzip(bytes).map_err(|e| RideError::Unreadable(e.to_string()))?;
        &unpacked[..]
    } else {
        bytes
    };
    let samples = match format {
        FileFormat::Fit => fit::read(bytes, MAX_SAMPLES),
        FileFormat::Gpx => xml::read_gpx(bytes, MAX_SAMPLES),
        FileFormat::Tcx => xml::read_tcx(bytes, MAX_SAMPLES),
    }?;
    Recording::new(samples)
}

/// The mean of the values present, if any.
fn mean(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let (sum, n) = values.flatten().fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// Fills the missing values of one column linearly in time between the
/// nearest samples that have one, level with the nearest at either end;
/// returns how many were filled (none where no sample has a value).
fn fill(times: &[f64], column: &mut [Option<f64>]) -> usize {
    let known: Vec<usize> = (0..column.len()).filter(|&i| column[i].is_some()).collect();
    if known.is_empty() || known.len() == column.len() {
        return 0;
    }
    let mut filled = 0;
    for i in 0..column.len() {
        if column[i].is_some() {
            continue;
        }
        let after = known.partition_point(|&k| k < i);
        let value = match (after.checked_sub(1).map(|b| known[b]), known.get(after).copied()) {
            (Some(a), Some(b)) => {
                let (va, vb) = (column[a].unwrap_or_default(), column[b].unwrap_or_default());
                va + (vb - va) * (times[i] - times[a]) / (times[b] - times[a])
            }
            (Some(a), None) => column[a].unwrap_or_default(),
            (None, Some(b)) => column[b].unwrap_or_default(),
            (None, None) => continue,
        };
        column[i] = Some(value);
        filled += 1;
    }
    filled
}

impl Recording {
    /// Sorts, merges duplicate timestamps, fills gaps and derives distance and speed.
    pub(crate) fn new(mut raw: Vec<Sample>) -> Result<Self, RideError> {
        raw.retain(|s| s.time_unix_s.is_finite());
        if raw.is_empty() {
            return Err(RideError::NoSamples);
        }
        raw.sort_by(|a, b| a.time_unix_s.total_cmp(&b.time_unix_s));
        // Duplicates: each field the mean of the duplicates that have it.
        let mut samples: Vec<Sample> = Vec::with_capacity(raw.len());
        let mut merged_duplicates = 0;
        for group in raw.chunk_by(|a, b| a.time_unix_s == b.time_unix_s) {
            merged_duplicates += group.len() - 1;
            let lat = mean(group.iter().map(|s| s.position_deg.map(|p| p.0)));
            let lon = mean(group.iter().map(|s| s.position_deg.map(|p| p.1)));
            samples.push(Sample {
                time_unix_s: group[0].time_unix_s,
                position_deg: lat.zip(lon),
                altitude_m: mean(group.iter().map(|s| s.altitude_m)),
                distance_m: mean(group.iter().map(|s| s.distance_m)),
                speed_mps: mean(group.iter().map(|s| s.speed_mps)),
                power_w: mean(group.iter().map(|s| s.power_w)),
                cadence_rpm: mean(group.iter().map(|s| s.cadence_rpm)),
                heart_rate_bpm: mean(group.iter().map(|s| s.heart_rate_bpm)),
                temperature_c: mean(group.iter().map(|s| s.temperature_c)),
            });
        }
        let times: Vec<f64> = samples.iter().map(|s| s.time_unix_s).collect();
        let mut altitude: Vec<Option<f64>> = samples.iter().map(|s| s.altitude_m).collect();
        let filled_altitudes = fill(&times, &mut altitude);
        let mut lat: Vec<Option<f64>> = samples.iter().map(|s| s.position_deg.map(|p| p.0)).collect();
        let mut lon: Vec<Option<f64>> = samples.iter().map(|s| s.position_deg.map(|p| p.1)).collect();
        let filled_positions = fill(&times, &mut lat);
        fill(&times, &mut lon);
        for (k, s) in samples.iter_mut().enumerate() {
            s.altitude_m = altitude[k];
            s.position_deg = lat[k].zip(lon[k]);
        }
        // Distance: the file's (a few gaps interpolated), else along the positions.
        let mut distance: Vec<Option<f64>> = samples.iter().map(|s| s.distance_m).collect();
        let distance_source = if distance.iter().any(Option::is_some) {
            fill(&times, &mut distance);
            "recorded"
        } else if samples.iter().all(|s| s.position_deg.is_some()) {
            let mut along = 0.0;
            for k in 0..samples.len() {
                if k > 0 {
                    let (a, b) = (samples[k - 1].position_deg.unwrap_or_default(), samples[k].position_deg.unwrap_or_default());
                    along += haversine_m(a.0, a.1, b.0, b.1);
                }
                distance[k] = Some(along);
            }
            "positions"
        } else {
            "none"
        };
        // Speed: the file's, else the change of distance over the neighbouring samples.
        let recorded_speed = samples.iter().any(|s| s.speed_mps.is_some());
        let last = samples.len() - 1;
        for k in 0..samples.len() {
            samples[k].distance_m = distance[k];
            if samples[k].speed_mps.is_none() {
                let (a, b) = (k.saturating_sub(1), (k + 1).min(last));
                let derived = match (distance[a], distance[b]) {
                    (Some(da), Some(db)) if times[b] > times[a] => Some(((db - da) / (times[b] - times[a])).max(0.0)),
                    _ => None,
                };
                samples[k].speed_mps = derived;
            }
        }
        let speed_source = match (recorded_speed, distance_source) {
            (true, _) => "recorded",
            (false, "none") => "none",
            (false, _) => "distance",
        };
        Ok(Self { samples, merged_duplicates, filled_altitudes, filled_positions, distance_source, speed_source })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(t: f64) -> Sample {
        Sample { time_unix_s: t, ..Sample::default() }
    }

    #[test]
    fn duplicates_merge_and_gaps_fill_in_time() {
        let samples = vec![
            Sample { altitude_m: Some(100.0), power_w: Some(200.0), position_deg: Some((45.0, 13.0)), ..at(10.0) },
            Sample { power_w: Some(300.0), position_deg: Some((45.0, 13.0)), ..at(11.0) },
            Sample { altitude_m: Some(104.0), position_deg: Some((45.0002, 13.0)), ..at(12.0) },
            Sample { altitude_m: Some(110.0), power_w: Some(100.0), ..at(12.0) },
            Sample { altitude_m: Some(108.0), position_deg: Some((45.0004, 13.0)), ..at(14.0) },
        ];
        let r = Recording::new(samples).unwrap();
        assert_eq!(r.samples.len(), 4);
        assert_eq!(r.merged_duplicates, 1);
        assert_eq!(r.samples[2].altitude_m, Some(107.0));
        assert_eq!(r.samples[2].power_w, Some(100.0));
        assert_eq!(r.samples[1].altitude_m, Some(103.5), "halfway in time to the merged 107 m");
        assert_eq!((r.filled_altitudes, r.filled_positions), (1, 0));
        assert_eq!(r.distance_source, "positions");
        let d = r.samples[3].distance_m.unwrap();
        assert!((d - 0.0004 * 111_195.0).abs() < 0.5, "{d}");
        assert!(r.samples[3].speed_mps.unwrap() > 0.0);
    }

    #[test]
    fn out_of_order_samples_are_sorted_and_empty_files_refused() {
        let r = Recording::new(vec![at(5.0), at(3.0), at(4.0)]).unwrap();
        assert_eq!(r.samples.iter().map(|s| s.time_unix_s).collect::<Vec<_>>(), [3.0, 4.0, 5.0]);
        assert_eq!(r.distance_source, "none");
        assert_eq!(Recording::new(vec![]).unwrap_err(), RideError::NoSamples);
    }
}
