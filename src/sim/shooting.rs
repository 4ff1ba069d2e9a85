//! The multiple-shooting map of the optimiser: the course cut at the cue
//! boundaries, each interval ridden on its own from any start speed at any
//! power, with the exact derivatives of its end speed and duration.

use super::integrate::{Integrator, Span, State, Tangent, build_spans};
use super::{PowerProfile, Ride, SimError, SimOptions};
use crate::course::Course;
use crate::physics::{Environment, ForceModel, Rider};

/// What one piece of an interval does from a given entry speed at a given
/// power, and how that changes with both. Index 0 of each pair is ∂/∂(entry
/// speed), index 1 ∂/∂(power).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntervalMap {
    /// The speed at the piece's end; where the end is a node
    /// ([`Piece::node_end`]), the speed the rider would arrive with unbraked
    /// (the braked arrival is the smaller of it and the cap there).
    pub(crate) end_speed_mps: f64,
    pub(crate) duration_s: f64,
    /// ∂(end speed)/∂(entry speed) (1) and ∂(end speed)/∂P (m/s per W).
    pub(crate) d_end_speed: [f64; 2],
    /// ∂(duration)/∂(entry speed) (s per m/s) and ∂(duration)/∂P (s per W).
    pub(crate) d_duration: [f64; 2],
    /// The lowest speed at any change of gradient, wind or bend within the
    /// piece or at its end (not at a node end) — where a climbing rider is
    /// slowest — and its derivatives as for the end speed.
    pub(crate) lowest_speed_mps: f64,
    pub(crate) d_lowest_speed: [f64; 2],
}

/// Below this speed (m/s) the braking cap at a bend or a cue boundary can
/// bind: the optimiser then takes the speed there as a variable of its own.
const NODE_CAP_MPS: f64 = 35.0;
/// With a ride to go by ([`Shooter::with_nodes_near`]), a cap binds within
/// reach when it is below this multiple of the ride's speed there.
const NODE_REACH: f64 = 1.5;

/// A stretch of a cue interval ridden on its own: from the interval's start
/// or a bend to the next bend whose braking cap can bind, or to the
/// interval's end. Where a piece ends at such a place (a *node*), the speed
/// after it is min(unbraked arrival, cap): the optimiser takes it as a
/// variable bounded by both, so that which one binds is a choice of its QP
/// instead of a kink inside a map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Piece {
    pub(crate) interval: usize,
    /// Its spans, as a range of the shooter's.
    spans: (usize, usize),
    /// Whether it ends at a bend inside the interval.
    pub(crate) at_bend: bool,
    /// Whether its end is a node: a bend inside the interval, or the
    /// interval's end (not the finish) where braking can bind.
    pub(crate) node_end: bool,
    /// The braking cap at its end (the envelope's speed there), m/s.
    pub(crate) end_cap_mps: f64,
}

/// The course cut into cue intervals, and those into pieces at their
/// bends, for riding one piece at a time.
#[derive(Debug, Clone)]
pub struct Shooter {
    model: ForceModel,
    crr: f64,
    brake_mps2: f64,
    options: SimOptions,
    spans: Vec<Span>,
    /// Span index where each interval starts (plus one past the end).
    first_span: Vec<usize>,
    pieces: Vec<Piece>,
    /// Piece index where each interval starts (plus one past the end).
    first_piece: Vec<usize>,
}

impl Shooter {
    /// Cuts `course` at `interval_breaks_m` (the cue boundaries after 0, as
    /// [`simulate`](super::simulate) takes them). The start speed in
    /// `options` is ignored: every piece takes its own.
    pub fn new(course: &Course, rider: &Rider, env: &Environment, interval_breaks_m: &[f64], options: &SimOptions) -> Self {
        let model = ForceModel::new(rider, env.air_density_kg_m3);
        let spans = build_spans(course, rider, env, &PowerProfile::constant(0.0), interval_breaks_m);
        let mut first_span = vec![0];
        for &b in interval_breaks_m {
            if b > 0.0 && b < course.distance_m() {
                first_span.push(spans.partition_point(|sp| sp.start_m < b - 1e-6));
            }
        }
        first_span.push(spans.len());
        let node_u = 0.5 * NODE_CAP_MPS * NODE_CAP_MPS;
        let (pieces, first_piece) = cut_pieces(&spans, &first_span, |_, cap_u| cap_u < node_u);
        Self { model, crr: rider.crr, brake_mps2: rider.max_brake_mps2, options: *options, spans, first_span, pieces, first_piece }
    }

    /// The same shooter with nodes only where a braking cap lies within
    /// reach of `rides` (plans over the same course): below [`NODE_REACH`]
    /// times the fastest of their speeds there. Every node is a variable
    /// and two rows of the optimiser's QP, and on a GPS course most bends
    /// have caps no plan comes near; a cap a plan does reach where there is
    /// no node is still ridden exactly, as the min(arrival, cap) it is.
    pub(crate) fn with_nodes_near(mut self, rides: &[Ride]) -> Self {
        let speed_at = |s_m: f64| {
            let at = |ride: &Ride| {
                let k = ride.steps.partition_point(|st| st.end_m < s_m - 1e-9);
                ride.steps.get(k).map_or(0.0, |st| st.end_speed_mps.max(st.start_speed_mps))
            };
            rides.iter().map(at).fold(0.0, f64::max)
        };
        let near = |s: usize, cap_u: f64| cap_u < 0.5 * (NODE_REACH * speed_at(self.spans[s].end_m)).powi(2);
        (self.pieces, self.first_piece) = cut_pieces(&self.spans, &self.first_span, near);
        self
    }

    /// The rider's steady speed at `power_w` on a flat, windless road: the
    /// default start speed of a plan whose mean power that is.
    pub(crate) fn flat_steady_speed_mps(&self, power_w: f64) -> f64 {
        self.model.flat_steady_speed_mps(power_w, self.crr)
    }

    /// Number of intervals.
    pub(crate) fn interval_count(&self) -> usize {
        self.first_piece.len() - 1
    }

    /// Every piece, interval by interval.
    pub(crate) fn pieces(&self) -> &[Piece] {
        &self.pieces
    }

    /// The pieces of interval `k`, as indices into [`Shooter::pieces`].
    pub(crate) fn pieces_of(&self, k: usize) -> std::ops::Range<usize> {
        self.first_piece[k]..self.first_piece[k + 1]
    }

    /// Rides piece `p` from `entry_speed_mps` at `power_w`. The entry speed
    /// is first capped by the braking envelope there, exactly as a full
    /// simulation would be. Derivatives are those of the RK4 scheme on its
    /// step grid; a piece entered below 1 m/s (a standing start, or a crawl
    /// up a ramp), whose first metres are integrated in time, gets its
    /// derivatives by central differences instead.
    pub(crate) fn ride_piece(&self, p: usize, entry_speed_mps: f64, power_w: f64) -> Result<IntervalMap, SimError> {
        let (map, exact) = self.ride(p, entry_speed_mps, power_w, true)?;
        if exact {
            return Ok(map);
        }
        let h = 1e-4 * power_w.abs().max(1.0);
        let (up, _) = self.ride(p, entry_speed_mps, power_w + h, false)?;
        let (down, _) = self.ride(p, entry_speed_mps, (power_w - h).max(0.0), false)?;
        let width = power_w + h - (power_w - h).max(0.0);
        // The entry speed moves the map too, unless it is 0 (a standing start).
        let by_entry = |f: fn(&IntervalMap) -> f64| -> Result<f64, SimError> {
            if entry_speed_mps <= 0.0 {
                return Ok(0.0);
            }
            let hv = 1e-5_f64.min(0.5 * entry_speed_mps);
            let (fast, _) = self.ride(p, entry_speed_mps + hv, power_w, false)?;
            let (slow, _) = self.ride(p, entry_speed_mps - hv, power_w, false)?;
            Ok((f(&fast) - f(&slow)) / (2.0 * hv))
        };
        Ok(IntervalMap {
            d_end_speed: [by_entry(|m| m.end_speed_mps)?, (up.end_speed_mps - down.end_speed_mps) / width],
            d_duration: [by_entry(|m| m.duration_s)?, (up.duration_s - down.duration_s) / width],
            d_lowest_speed: [by_entry(|m| m.lowest_speed_mps)?, (up.lowest_speed_mps - down.lowest_speed_mps) / width],
            ..map
        })
    }

    /// Piece `p`'s map without derivatives (they are left at zero).
    pub(crate) fn piece_map(&self, p: usize, entry_speed_mps: f64, power_w: f64) -> Result<IntervalMap, SimError> {
        self.ride(p, entry_speed_mps, power_w, false).map(|(map, _)| map)
    }

    /// The braking envelope's speed where piece `p` starts: an entry speed
    /// above it is capped to it (and its derivative is zero there).
    pub(crate) fn entry_cap_mps(&self, p: usize) -> f64 {
        let first = &self.spans[self.pieces[p].spans.0];
        let integrator = Integrator::new(&self.model, self.brake_mps2, &self.options, &[]);
        (2.0 * integrator.envelope_u(first, first.start_m)).sqrt()
    }

    /// The speed piece `p` ends at, braked, and its duration, without
    /// derivatives: a full simulation's, for the piece alone.
    pub(crate) fn piece_end(&self, p: usize, entry_speed_mps: f64, power_w: f64) -> Result<(f64, f64), SimError> {
        let (end, _) = self.ride_braked(p, entry_speed_mps, power_w, false)?;
        Ok(((2.0 * end.state.u).sqrt(), end.state.t))
    }

    /// End speed and duration of interval `k`, piece after piece, without
    /// derivatives.
    #[cfg(test)]
    pub(crate) fn interval_end(&self, k: usize, start_speed_mps: f64, power_w: f64) -> Result<(f64, f64), SimError> {
        let (mut v, mut t) = (start_speed_mps, 0.0);
        for p in self.pieces_of(k) {
            let (end, tau) = self.piece_end(p, v, power_w)?;
            (v, t) = (end, t + tau);
        }
        Ok((v, t))
    }

    /// Piece `p` ridden with the braking envelope from `entry_speed_mps`, with
    /// the tangent when `track`; also whether the envelope held the speed
    /// down anywhere.
    fn ride_braked(&self, p: usize, entry_speed_mps: f64, power_w: f64, track: bool) -> Result<(PieceEnd, bool), SimError> {
        self.ride_with(p, entry_speed_mps, power_w, track, true)
    }

    fn ride_with(&self, p: usize, entry_speed_mps: f64, power_w: f64, track: bool, envelope: bool) -> Result<(PieceEnd, bool), SimError> {
        let piece = &self.pieces[p];
        let spans = &self.spans[piece.spans.0..piece.spans.1];
        let mut integrator = Integrator::new(&self.model, self.brake_mps2, &self.options, &[]);
        integrator.envelope = envelope;
        let first = spans[0].with_power(power_w);
        let free_u = 0.5 * entry_speed_mps * entry_speed_mps;
        let cap_u = integrator.envelope_u(&first, first.start_m);
        let capped = free_u > cap_u;
        if track {
            integrator.tangent = Some(Tangent { u: [if capped { 0.0 } else { entry_speed_mps }, 0.0], t: [0.0; 2], s: [0.0; 2] });
        }
        let mut state = State { s: first.start_m, u: free_u.min(cap_u), t: 0.0 };
        // The lowest u at a span end, with its tangent.
        let mut lowest = (f64::INFINITY, [0.0; 2]);
        for (n, span) in spans.iter().enumerate() {
            let span = span.with_power(power_w);
            if piece.node_end && n + 1 == spans.len() {
                // A node's speed is the optimiser's: the piece ends on arrival.
                state = integrator.ride_span(&span, state)?;
                break;
            }
            state = integrator.cross(&span, state)?;
            if state.u < lowest.0 {
                lowest = (state.u, integrator.tangent.map_or([0.0; 2], |tg| tg.u));
            }
        }
        if lowest.0.is_infinite() {
            // A piece of one span to a node: its entry is where it is slowest
            // but for the node itself (a variable of its own).
            lowest = (free_u.min(cap_u), [if capped || !track { 0.0 } else { entry_speed_mps }, 0.0]);
        }
        let tangent = integrator.tangent.unwrap_or_default();
        let end = PieceEnd { state, tangent, lowest, exact: !integrator.used_time_domain };
        Ok((end, integrator.braked.get()))
    }

    /// Piece `p`'s map, with the tangent when `track`; also whether the
    /// tangent is exact (no time-domain steps).
    fn ride(&self, p: usize, entry_speed_mps: f64, power_w: f64, track: bool) -> Result<(IntervalMap, bool), SimError> {
        let (braked, held) = self.ride_braked(p, entry_speed_mps, power_w, track)?;
        // At a node the end speed is the unbraked arrival.
        let arrival = if self.pieces[p].node_end && held { self.ride_with(p, entry_speed_mps, power_w, track, false)?.0 } else { braked };
        let end_speed_mps = (2.0 * arrival.state.u).sqrt();
        let lowest_speed_mps = (2.0 * braked.lowest.0).sqrt();
        let map = IntervalMap {
            end_speed_mps,
            duration_s: braked.state.t,
            d_end_speed: [arrival.tangent.u[0] / end_speed_mps, arrival.tangent.u[1] / end_speed_mps],
            d_duration: braked.tangent.t,
            lowest_speed_mps,
            d_lowest_speed: [braked.lowest.1[0] / lowest_speed_mps, braked.lowest.1[1] / lowest_speed_mps],
        };
        Ok((map, track && braked.exact && arrival.exact))
    }
}

/// The pieces of each interval (spans `first_span[k]..first_span[k + 1]`)
/// and where each interval's start: cut after every span that ends at a bend
/// whose braking cap (as u = v²/2) `binds` says can bind, and at the
/// interval's end.
fn cut_pieces(spans: &[Span], first_span: &[usize], binds: impl Fn(usize, f64) -> bool) -> (Vec<Piece>, Vec<usize>) {
    let intervals = first_span.len() - 1;
    let (mut pieces, mut first_piece) = (Vec::new(), Vec::with_capacity(intervals + 1));
    for (k, range) in first_span.windows(2).enumerate() {
        first_piece.push(pieces.len());
        let mut start = range[0];
        for (s, span) in spans.iter().enumerate().take(range[1]).skip(range[0]) {
            let last = s + 1 == range[1];
            let bend = span.end_corner_u.is_finite() && binds(s, span.end_envelope_u);
            if !(last || bend) {
                continue;
            }
            let node_end = if last { k + 1 < intervals && binds(s, span.end_envelope_u) } else { true };
            let end_cap_mps = (2.0 * span.end_envelope_u).sqrt();
            pieces.push(Piece { interval: k, spans: (start, s + 1), at_bend: !last, node_end, end_cap_mps });
            start = s + 1;
        }
    }
    first_piece.push(pieces.len());
    (pieces, first_piece)
}

/// Where a piece's ride ended: the state, its tangent, the lowest u at a
/// span end (with its tangent), and whether every step was in distance.
#[derive(Clone, Copy)]
struct PieceEnd {
    state: State,
    tangent: Tangent,
    lowest: (f64, [f64; 2]),
    exact: bool,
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
        assert!(shooter.pieces().iter().any(|p| p.at_bend), "the bends cut intervals into pieces");
        let (mut v, mut t) = (9.0, 0.0);
        for (k, &p) in powers.iter().enumerate() {
            let (end, tau) = shooter.interval_end(k, v, p).expect("interval");
            v = end;
            t += tau;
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
        for k in 0..shooter.pieces().len() {
            for &(v, p) in &[(9.0, 250.0), (6.0, 400.0), (13.0, 120.0)] {
                let map = shooter.ride_piece(k, v, p).expect("map");
                let (hv, hp) = (1e-5, 1e-3);
                let at = |v: f64, p: f64| shooter.ride_piece(k, v, p).expect("map");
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
                    assert!((g - f).abs() < 1e-5 * (1.0 + f.abs()), "piece {k} at {v} m/s, {p} W: {got:?} vs {fd:?}");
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
            let map = shooter.ride_piece(0, 4.6, p).expect("map");
            let at = |v: f64, p: f64| shooter.piece_end(0, v, p).expect("map").1;
            let fd = [(at(4.6 + 1e-5, p) - at(4.6 - 1e-5, p)) / 2e-5, (at(4.6, p + 1e-4) - at(4.6, p - 1e-4)) / 2e-4];
            for (g, f) in map.d_duration.iter().zip(fd) {
                assert!((g - f).abs() < 1e-7 * f.abs(), "{p} W: {:?} vs {fd:?}", map.d_duration);
            }
        }
    }
}
