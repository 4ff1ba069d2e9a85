//! The multiple-shooting map of the optimiser: the course cut at the cue
//! boundaries, each interval ridden on its own from any start speed at any
//! power, with the exact derivatives of its end speed and duration.

use super::integrate::{Integrator, Span, State, Tangent, build_spans};
use super::{PowerProfile, SimError, SimOptions};
use crate::course::Course;
use crate::physics::{Environment, ForceModel, Rider};

/// What one interval does from a given start speed at a given power, and how
/// that changes with both. Index 0 of each pair is ∂/∂(start speed), index 1 ∂/∂(power).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntervalMap {
    pub(crate) end_speed_mps: f64,
    pub(crate) duration_s: f64,
    /// ∂(end speed)/∂(start speed) (1) and ∂(end speed)/∂P (m/s per W).
    pub(crate) d_end_speed: [f64; 2],
    /// ∂(duration)/∂(start speed) (s per m/s) and ∂(duration)/∂P (s per W).
    pub(crate) d_duration: [f64; 2],
    /// The lowest speed at any change of gradient, wind or bend within the
    /// interval or at its end — where a climbing rider is slowest — and its
    /// derivatives as for the end speed.
    pub(crate) lowest_speed_mps: f64,
    pub(crate) d_lowest_speed: [f64; 2],
}

/// The course cut into cue intervals for riding one interval at a time.
#[derive(Debug, Clone)]
pub struct Shooter {
    model: ForceModel,
    crr: f64,
    brake_mps2: f64,
    options: SimOptions,
    spans: Vec<Span>,
    /// Span index where each interval starts (plus one past the end).
    first_span: Vec<usize>,
}

impl Shooter {
    /// Cuts `course` at `interval_breaks_m` (the cue boundaries after 0, as
    /// [`simulate`](super::simulate) takes them). The start speed in
    /// `options` is ignored: every interval takes its own.
    pub fn new(course: &Course, rider: &Rider, env: &Environment, interval_breaks_m: &[f64], options: &SimOptions) -> Self {
        let model = ForceModel::new(rider, env.air_density_kg_m3);
        let spans = build_spans(course, rider, env, &PowerProfile::constant(0.0), interval_breaks_m, options.corner_blend_u);
        let mut first_span = vec![0];
        for &b in interval_breaks_m {
            if b > 0.0 && b < course.distance_m() {
                first_span.push(spans.partition_point(|sp| sp.start_m < b - 1e-6));
            }
        }
        first_span.push(spans.len());
        Self { model, crr: rider.crr, brake_mps2: rider.max_brake_mps2, options: *options, spans, first_span }
    }

    /// The rider's steady speed at `power_w` on a flat, windless road: the
    /// default start speed of a plan whose mean power that is.
    pub(crate) fn flat_steady_speed_mps(&self, power_w: f64) -> f64 {
        self.model.flat_steady_speed_mps(power_w, self.crr)
    }

    /// Number of intervals.
    pub(crate) fn interval_count(&self) -> usize {
        self.first_span.len() - 1
    }

    /// Rides interval `k` from `start_speed_mps` at `power_w`. The start
    /// speed is first capped by the braking envelope there, exactly as a
    /// full simulation would be. Derivatives are those of the RK4 scheme on
    /// its step grid; an interval with a standing-start phase (integrated in
    /// time) gets its power derivative by central differences instead, and
    /// no start-speed derivative (its start speed is never a variable).
    pub(crate) fn ride_interval(&self, k: usize, start_speed_mps: f64, power_w: f64) -> Result<IntervalMap, SimError> {
        let (map, exact) = self.ride(k, start_speed_mps, power_w, true)?;
        if exact {
            return Ok(map);
        }
        let h = 1e-4 * power_w.abs().max(1.0);
        let (up, _) = self.ride(k, start_speed_mps, power_w + h, false)?;
        let (down, _) = self.ride(k, start_speed_mps, (power_w - h).max(0.0), false)?;
        let width = power_w + h - (power_w - h).max(0.0);
        Ok(IntervalMap {
            d_end_speed: [0.0, (up.end_speed_mps - down.end_speed_mps) / width],
            d_duration: [0.0, (up.duration_s - down.duration_s) / width],
            d_lowest_speed: [0.0, (up.lowest_speed_mps - down.lowest_speed_mps) / width],
            ..map
        })
    }

    /// The braking envelope's speed where interval `k` starts: a start speed
    /// above it is capped to it (and its derivative is zero there).
    pub(crate) fn start_cap_mps(&self, k: usize) -> f64 {
        let first = &self.spans[self.first_span[k]];
        let integrator = Integrator::new(&self.model, self.brake_mps2, &self.options, &[]);
        (2.0 * integrator.envelope_u(first, first.start_m)).sqrt()
    }

    /// End speed and duration of interval `k` only, without derivatives.
    pub(crate) fn interval_end(&self, k: usize, start_speed_mps: f64, power_w: f64) -> Result<(f64, f64), SimError> {
        let (map, _) = self.ride(k, start_speed_mps, power_w, false)?;
        Ok((map.end_speed_mps, map.duration_s))
    }

    /// One interval's end state, with the tangent when `track`; also whether
    /// the tangent is exact (no time-domain steps).
    fn ride(&self, k: usize, start_speed_mps: f64, power_w: f64, track: bool) -> Result<(IntervalMap, bool), SimError> {
        let spans: Vec<Span> = self.spans[self.first_span[k]..self.first_span[k + 1]].iter().map(|sp| sp.with_power(power_w)).collect();
        let mut integrator = Integrator::new(&self.model, self.brake_mps2, &self.options, &[]);
        let first = spans[0];
        let free_u = 0.5 * start_speed_mps * start_speed_mps;
        let cap_u = integrator.envelope_u(&first, first.start_m);
        let capped = free_u > cap_u;
        if track {
            integrator.tangent = Some(Tangent { u: [if capped { 0.0 } else { start_speed_mps }, 0.0], t: [0.0; 2], s: [0.0; 2] });
        }
        let mut state = State { s: first.start_m, u: free_u.min(cap_u), t: 0.0 };
        // The lowest u at a span end, with its tangent.
        let mut lowest = (f64::INFINITY, [0.0; 2]);
        for span in &spans {
            state = integrator.cross(span, state)?;
            if state.u < lowest.0 {
                lowest = (state.u, integrator.tangent.map_or([0.0; 2], |tg| tg.u));
            }
        }
        let end_speed_mps = (2.0 * state.u).sqrt();
        let lowest_speed_mps = (2.0 * lowest.0).sqrt();
        let tg = integrator.tangent.unwrap_or_default();
        let map = IntervalMap {
            end_speed_mps,
            duration_s: state.t,
            d_end_speed: [tg.u[0] / end_speed_mps, tg.u[1] / end_speed_mps],
            d_duration: tg.t,
            lowest_speed_mps,
            d_lowest_speed: [lowest.1[0] / lowest_speed_mps, lowest.1[1] / lowest_speed_mps],
        };
        Ok((map, track && !integrator.used_time_domain))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::course::SegmentSpec;
    use crate::physics::Wind;
    use crate::sim::simulate;

    fn hilly() -> (Course, Rider, Environment) {
        let seg = |length_m, grade, heading: f64, corner_radius_m| SegmentSpec {
            length_m,
            grade,
            heading_deg: Some(heading),
            crr: None,
            corner_radius_m,
        };
        let segs = [
            seg(300.0, 0.0, 0.0, None),
            seg(250.0, 0.06, 45.0, Some(15.0)),
            seg(200.0, -0.08, 90.0, Some(12.0)),
            seg(250.0, 0.02, 180.0, None),
        ];
        let course = Course::from_segments(&segs).expect("course");
        let rider = Rider::with_defaults(75.0, 0.26);
        let env = Environment { air_density_kg_m3: 1.2, wind: Wind::constant(3.0, 200.0) };
        (course, rider, env)
    }

    /// Riding the intervals one after another from each one's end speed
    /// reproduces the full simulation exactly.
    #[test]
    fn chained_intervals_reproduce_the_full_ride() {
        let (course, rider, env) = hilly();
        let breaks: Vec<f64> = (1..13).map(|k| k as f64 * 80.0).collect();
        let powers: Vec<f64> = (0..13).map(|k| 220.0 + 15.0 * ((k * 7) % 5) as f64).collect();
        let options = SimOptions::with_start_speed(9.0);
        let ride = simulate(&course, &rider, &env, &PowerProfile::per_interval(80.0, &powers), &breaks, &options).expect("ride");
        let shooter = Shooter::new(&course, &rider, &env, &breaks, &options);
        assert_eq!(shooter.interval_count(), 13);
        let (mut v, mut t) = (9.0, 0.0);
        for (k, &p) in powers.iter().enumerate() {
            let map = shooter.ride_interval(k, v, p).expect("interval");
            v = map.end_speed_mps;
            t += map.duration_s;
        }
        assert!((t - ride.time_s()).abs() < 1e-9, "{t} vs {}", ride.time_s());
        assert!((v - ride.steps.last().map_or(0.0, |s| s.end_speed_mps)).abs() < 1e-9);
    }

    /// The tracked derivatives agree with central differences of the map,
    /// including intervals that brake for a bend.
    #[test]
    fn interval_derivatives_match_finite_differences() {
        let (course, rider, env) = hilly();
        let breaks: Vec<f64> = (1..13).map(|k| k as f64 * 80.0).collect();
        let shooter = Shooter::new(&course, &rider, &env, &breaks, &SimOptions::with_start_speed(9.0));
        for k in 0..13 {
            for &(v, p) in &[(9.0, 250.0), (6.0, 400.0), (13.0, 120.0)] {
                let map = shooter.ride_interval(k, v, p).expect("map");
                let (hv, hp) = (1e-5, 1e-3);
                let at = |v: f64, p: f64| shooter.ride_interval(k, v, p).expect("map");
                let (vu, vd, pu, pd) = (at(v + hv, p), at(v - hv, p), at(v, p + hp), at(v, p - hp));
                let fd = [
                    (vu.end_speed_mps - vd.end_speed_mps) / (2.0 * hv),
                    (pu.end_speed_mps - pd.end_speed_mps) / (2.0 * hp),
                    (vu.duration_s - vd.duration_s) / (2.0 * hv),
                    (pu.duration_s - pd.duration_s) / (2.0 * hp),
                    (vu.lowest_speed_mps - vd.lowest_speed_mps) / (2.0 * hv),
                    (pu.lowest_speed_mps - pd.lowest_speed_mps) / (2.0 * hp),
                ];
                let got = [
                    map.d_end_speed[0],
                    map.d_end_speed[1],
                    map.d_duration[0],
                    map.d_duration[1],
                    map.d_lowest_speed[0],
                    map.d_lowest_speed[1],
                ];
                for (g, f) in got.iter().zip(fd) {
                    assert!((g - f).abs() < 1e-5 * (1.0 + f.abs()), "interval {k} at {v} m/s, {p} W: {got:?} vs {fd:?}");
                }
            }
        }
    }

    /// Where the speed is low, steps are bounded in time and end where the
    /// speed puts them: the derivatives follow the step grid as it moves, so
    /// they agree with differences of the map to rounding, up to the stall.
    #[test]
    fn slow_climbs_have_exact_derivatives() {
        let segs = [SegmentSpec { length_m: 14.5, grade: 0.071, heading_deg: Some(0.0), crr: None, corner_radius_m: None }];
        let course = Course::from_segments(&segs).expect("course");
        let (rider, env) = (Rider::with_defaults(76.0, 0.27), Environment { air_density_kg_m3: 1.2, wind: Wind::constant(0.0, 0.0) });
        let shooter = Shooter::new(&course, &rider, &env, &[], &SimOptions::with_start_speed(4.6));
        for p in [8.0, 15.0, 40.0, 150.0] {
            let map = shooter.ride_interval(0, 4.6, p).expect("map");
            let at = |v: f64, p: f64| shooter.interval_end(0, v, p).expect("map").1;
            let fd = [(at(4.6 + 1e-5, p) - at(4.6 - 1e-5, p)) / 2e-5, (at(4.6, p + 1e-4) - at(4.6, p - 1e-4)) / 2e-4];
            for (g, f) in map.d_duration.iter().zip(fd) {
                assert!((g - f).abs() < 1e-7 * f.abs(), "{p} W: {:?} vs {fd:?}", map.d_duration);
            }
        }
    }
}
