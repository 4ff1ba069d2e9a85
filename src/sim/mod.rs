//! Forward simulation of a power plan over a course (docs/model.md): integrates
//! the distance-domain equation of motion and reports every step, from which
//! [`metrics`] derives the plan's figures.

pub(crate) mod integrate;
pub(crate) mod metrics;
pub(crate) mod sensitivity;
pub(crate) mod shooting;

pub use integrate::{Ride, RoadPiece, SimError, SimOptions, Step, road_pieces, simulate};
pub use metrics::{PowerTrace, RideMetrics, WPrime};
pub use shooting::{IntervalMap, Shooter};

/// The rider's power as a function of distance or of elapsed time; each
/// power holds from its start until the next one starts.
#[derive(Debug, Clone, PartialEq)]
pub enum PowerProfile {
    /// (start_m, power_w), sorted by strictly increasing start, first at 0.
    ByDistance(Vec<(f64, f64)>),
    /// (start_s, power_w), sorted by strictly increasing start, first at 0.
    ByTime(Vec<(f64, f64)>),
}

impl PowerProfile {
    /// The same power everywhere.
    pub fn constant(power_w: f64) -> Self {
        Self::ByDistance(vec![(0.0, power_w)])
    }

    /// One power per cue interval of `interval_m`, the first starting at 0.
    pub fn per_interval(interval_m: f64, powers_w: &[f64]) -> Self {
        Self::ByDistance(powers_w.iter().enumerate().map(|(k, &p)| (k as f64 * interval_m, p)).collect())
    }

    /// Distance-weighted mean power over `[0, distance_m]`, or the plain mean
    /// of a time profile's powers weighted by their durations up to its last
    /// start (a first guess before the ride's own timing is known).
    pub(crate) fn nominal_mean_w(&self, distance_m: f64) -> f64 {
        let pieces = match self {
            Self::ByDistance(p) | Self::ByTime(p) => p,
        };
        let end = match self {
            Self::ByDistance(_) => distance_m,
            Self::ByTime(p) => p.last().map_or(0.0, |l| l.0 + 1.0),
        };
        let mut total = 0.0;
        for (i, &(start, power)) in pieces.iter().enumerate() {
            let stop = pieces.get(i + 1).map_or(end, |n| n.0).min(end);
            total += power * (stop - start).max(0.0);
        }
        if end > 0.0 { total / end } else { pieces.first().map_or(0.0, |p| p.1) }
    }
}
