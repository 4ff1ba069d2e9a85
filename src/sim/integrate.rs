//! The integrator. Distance is cut into spans at every change of section,
//! wind, distance-based power and cue boundary; within a span everything but
//! speed is constant. Each span is crossed in RK4 steps on u = v²/2 (with
//! elapsed time and ∫v ds as extra RK4 states), no longer than
//! `max_step_m` nor `max_step_s` of riding. Speed above the braking envelope
//! of the bends ahead is shed by braking; below 1 m/s at the start the ride
//! is integrated in time instead (a standing start has 1/v = ∞ at s = 0).

use super::PowerProfile;
use crate::course::Course;
use crate::physics::{Environment, ForceModel, Rider, RoadConditions};
use thiserror::Error;

/// Speed at which the rider is taken to have stalled (docs/model.md).
pub(crate) const STALL_SPEED_MPS: f64 = 0.5;
/// Below this start speed the first metres are integrated in time.
pub(super) const TIME_DOMAIN_BELOW_MPS: f64 = 1.0;
/// Time step of the standing-start phase, s.
const START_TIME_STEP_S: f64 = 0.02;
/// How closely (m) a step's meeting point with the braking envelope is found.
const MEETING_M: f64 = 1e-9;
/// How close below the braking envelope (relative, in u) a rider counts as on it.
const ON_ENVELOPE: f64 = 1e-12;
const EPS_M: f64 = 1e-9;

/// The speed (as u = v²/2) at which a rider who arrives at a corner with
/// `arrival_u` leaves it, for the corner limit `limit_u`, and its slope in
/// the arrival: min(arrival, limit). (The braking envelope brings a rider
/// to the limit; only a rider the envelope does not hold arrives above it,
/// at the very start of a ride.)
pub(crate) fn corner_exit_u(arrival_u: f64, limit_u: f64) -> (f64, f64) {
    if arrival_u <= limit_u { (arrival_u, 1.0) } else { (limit_u, 0.0) }
}

/// Integration controls.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimOptions {
    /// Longest step in distance, m (docs/model.md: at most 10 m).
    pub max_step_m: f64,
    /// Longest step in riding time, s (about 0.5 s).
    pub max_step_s: f64,
    /// Ground speed at the start line, m/s (0 = standing start).
    pub start_speed_mps: f64,
}

impl SimOptions {
    /// Default step bounds (10 m, 0.5 s) with the given start speed.
    pub fn with_start_speed(start_speed_mps: f64) -> Self {
        Self { max_step_m: 10.0, max_step_s: 0.5, start_speed_mps }
    }
}

/// Why a ride could not be completed.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum SimError {
    #[error("the rider stalls (speed falls to 0.5 m/s) at {distance_m:.0} m, on a {grade_pct:.1} % gradient at {power_w:.0} W")]
    Stall { distance_m: f64, power_w: f64, grade_pct: f64 },
    #[error("the rider cannot get going at {distance_m:.0} m: {power_w:.0} W does not overcome the resistance at standstill")]
    CannotStart { distance_m: f64, power_w: f64 },
}

/// One integration step: constant power, road and wind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    pub start_m: f64,
    pub end_m: f64,
    pub start_s: f64,
    pub end_s: f64,
    pub start_speed_mps: f64,
    pub end_speed_mps: f64,
    pub power_w: f64,
    /// ∫ v² dt over the step (= ∫ v ds), m²/s — for the speed RMSE.
    pub(crate) speed_sq_time: f64,
    pub(crate) grade: f64,
    pub(crate) end_elevation_m: f64,
    /// Whether the rider was braking for a bend during this step.
    pub braking: bool,
}

impl Step {
    pub fn duration_s(&self) -> f64 {
        self.end_s - self.start_s
    }
}

/// A simulated ride: every step in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Ride {
    pub steps: Vec<Step>,
}

impl Ride {
    pub fn time_s(&self) -> f64 {
        self.steps.last().map_or(0.0, |s| s.end_s)
    }

    pub fn distance_m(&self) -> f64 {
        self.steps.last().map_or(0.0, |s| s.end_m)
    }

    /// Elapsed time (s) when the rider passes `s_m`, interpolated within a step.
    pub(crate) fn elapsed_at_m(&self, s_m: f64) -> f64 {
        let idx = self.steps.partition_point(|st| st.end_m < s_m);
        match self.steps.get(idx) {
            None => self.time_s(),
            Some(st) if st.end_m - st.start_m <= 0.0 => st.start_s,
            Some(st) => {
                let f = ((s_m - st.start_m) / (st.end_m - st.start_m)).clamp(0.0, 1.0);
                st.start_s + f * (st.end_s - st.start_s)
            }
        }
    }
}

/// A stretch where road, wind and (distance-based) power are constant.
#[derive(Debug, Clone, Copy)]
pub(super) struct Span {
    pub(super) start_m: f64,
    pub(super) end_m: f64,
    pub(super) road: RoadConditions,
    grade: f64,
    section_start_m: f64,
    section_start_elevation_m: f64,
    /// Distance-based power here (None for a time-based profile).
    pub(super) power_w: Option<f64>,
    /// Braking envelope at the span end, as u = v²/2 (∞: no bend ahead).
    pub(super) end_envelope_u: f64,
    /// The corner limit of a bend at the span end, as u = v²/2 (∞: none).
    pub(super) end_corner_u: f64,
}

impl Span {
    /// The same span ridden at a fixed power.
    pub(super) fn with_power(&self, power_w: f64) -> Self {
        Self { power_w: Some(power_w), ..*self }
    }
}

/// Where the rider is.
#[derive(Debug, Clone, Copy)]
pub(super) struct State {
    pub(super) s: f64,
    pub(super) u: f64,
    pub(super) t: f64,
}

/// What a trial step would give.
#[derive(Debug, Clone, Copy)]
struct Trial {
    h: f64,
    u: f64,
    dt: f64,
    dq: f64,
    braking: bool,
    /// The tangent after the step, when sensitivities are tracked.
    tangent: Option<Tangent>,
}

/// Derivatives of u = v²/2, of elapsed time and of the position reached
/// with respect to the two seeds of an interval: its start speed and its
/// power. Steps bounded in time end where the speed puts them, so the
/// position moves with the seeds inside a span; at a span's end it is fixed.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct Tangent {
    pub(super) u: [f64; 2],
    pub(super) t: [f64; 2],
    pub(super) s: [f64; 2],
}

impl Tangent {
    /// On the braking envelope, where the state is a function of position
    /// alone: the tangent at the nominal position (the true one less the
    /// shift `s`), reached `s / v` sooner.
    fn on_envelope(self, v: f64) -> Self {
        Self { u: [0.0; 2], t: [self.t[0] - self.s[0] / v, self.t[1] - self.s[1] / v], s: [0.0; 2] }
    }
}

/// One RK4 stage: the slope of u, the speed, and their tangents.
struct Stage {
    k: f64,
    v: f64,
    dk: [f64; 2],
    /// Tangent of dt/ds = 1/v.
    dg: [f64; 2],
}

fn axpy(x: [f64; 2], a: f64, y: [f64; 2]) -> [f64; 2] {
    [x[0] + a * y[0], x[1] + a * y[1]]
}

/// Simulates `power` over `course`. `breaks_m` are extra distances (cue
/// boundaries) that no step may cross, so per-interval figures are exact.
pub fn simulate(
    course: &Course,
    rider: &Rider,
    env: &Environment,
    power: &PowerProfile,
    breaks_m: &[f64],
    options: &SimOptions,
) -> Result<Ride, SimError> {
    let model = ForceModel::new(rider, env.air_density_kg_m3);
    let spans = build_spans(course, rider, env, power, breaks_m);
    let time_breaks: &[(f64, f64)] = match power {
        PowerProfile::ByTime(p) => p,
        PowerProfile::ByDistance(_) => &[],
    };
    let mut integrator = Integrator::new(&model, rider.max_brake_mps2, options, time_breaks);
    integrator.record = true;
    integrator.steps.reserve(course.distance_m() as usize / 4 + spans.len());
    let first_envelope = spans.first().map_or(f64::INFINITY, |sp| integrator.envelope_u(sp, 0.0));
    let start_u = (0.5 * options.start_speed_mps.powi(2)).min(first_envelope);
    let mut state = State { s: 0.0, u: start_u, t: 0.0 };
    for span in &spans {
        state = integrator.cross(span, state)?;
    }
    Ok(Ride { steps: integrator.steps })
}

/// A stretch of the course where road and wind are constant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadPiece {
    pub(crate) start_m: f64,
    pub(crate) end_m: f64,
    /// Index of the course section the piece lies in.
    pub(crate) section: usize,
    pub(crate) road: RoadConditions,
}

/// Cuts the course at every section and wind change and at `extra_cuts_m`,
/// giving the road and wind of each piece.
pub fn road_pieces(course: &Course, rider: &Rider, env: &Environment, extra_cuts_m: &[f64]) -> Vec<RoadPiece> {
    let distance_m = course.distance_m();
    let mut cuts: Vec<f64> = course.sections().iter().map(|s| s.start_m).collect();
    cuts.extend(env.wind.breakpoints_m());
    cuts.extend_from_slice(extra_cuts_m);
    cuts.push(distance_m);
    cuts.retain(|&c| c > EPS_M && c <= distance_m);
    cuts.sort_by(f64::total_cmp);
    cuts.dedup_by(|a, b| (*a - *b).abs() < 1e-6);

    let sections = course.sections();
    let mut pieces = Vec::with_capacity(cuts.len());
    let mut start_m = 0.0;
    let mut si = 0;
    for &end_m in &cuts {
        let mid = 0.5 * (start_m + end_m);
        while si + 1 < sections.len() && sections[si].end_m() <= mid {
            si += 1;
        }
        let sec = &sections[si];
        let wind = env.wind.at(start_m);
        let road = RoadConditions::new(sec.grade, sec.crr.unwrap_or(rider.crr), sec.heading_deg, wind.vector());
        pieces.push(RoadPiece { start_m, end_m, section: si, road });
        start_m = end_m;
    }
    pieces
}

/// Cuts the course into spans and computes the braking envelope backwards.
pub(super) fn build_spans(course: &Course, rider: &Rider, env: &Environment, power: &PowerProfile, breaks_m: &[f64]) -> Vec<Span> {
    let mut cuts = breaks_m.to_vec();
    if let PowerProfile::ByDistance(p) = power {
        cuts.extend(p.iter().map(|x| x.0));
    }
    let sections = course.sections();
    let mut spans: Vec<Span> = road_pieces(course, rider, env, &cuts)
        .into_iter()
        .map(|piece| {
            let mid = 0.5 * (piece.start_m + piece.end_m);
            let sec = &sections[piece.section];
            let power_w = match power {
                PowerProfile::ByDistance(p) => {
                    let k = p.partition_point(|x| x.0 <= mid).max(1);
                    Some(p[k - 1].1)
                }
                PowerProfile::ByTime(_) => None,
            };
            Span {
                start_m: piece.start_m,
                end_m: piece.end_m,
                road: piece.road,
                grade: sec.grade,
                section_start_m: sec.start_m,
                section_start_elevation_m: sec.start_elevation_m,
                power_w,
                end_envelope_u: f64::INFINITY,
                end_corner_u: f64::INFINITY,
            }
        })
        .collect();
    // Backwards: the envelope at a span's end is the tighter of a bend there
    // and what braking at max_brake from the next span's end allows.
    let bend_u_at = |s_m: f64| -> f64 {
        let idx = sections.partition_point(|sec| sec.end_m() < s_m - 1e-6);
        match sections.get(idx) {
            Some(sec) if (sec.end_m() - s_m).abs() < 1e-6 => {
                sec.end_corner_radius_m.map_or(f64::INFINITY, |r| 0.5 * rider.corner_speed_limit_mps(r).powi(2))
            }
            _ => f64::INFINITY,
        }
    };
    let mut next_u = f64::INFINITY;
    let mut next_len = 0.0;
    for span in spans.iter_mut().rev() {
        let reachable = next_u + rider.max_brake_mps2 * next_len;
        span.end_corner_u = bend_u_at(span.end_m);
        span.end_envelope_u = span.end_corner_u.min(reachable);
        next_u = span.end_envelope_u;
        next_len = span.end_m - span.start_m;
    }
    spans
}

pub(super) struct Integrator<'a> {
    model: &'a ForceModel,
    brake_mps2: f64,
    options: &'a SimOptions,
    time_breaks: &'a [(f64, f64)],
    /// Whether the rider has reached 1 m/s (the standing-start phase is over).
    rolling: bool,
    /// Whether steps are kept (not when only the end state is wanted).
    record: bool,
    /// Sensitivities of the state to the seeds, when tracked.
    pub(super) tangent: Option<Tangent>,
    /// Whether any time-domain (standing-start) step was taken; those carry no tangent.
    pub(super) used_time_domain: bool,
    /// Whether the braking envelope holds the speed down (off: the ride a
    /// rider would have unbraked, [`Shooter`](super::Shooter)'s bend arrivals).
    pub(super) envelope: bool,
    /// Whether the envelope held the speed down on any step so far.
    pub(super) braked: std::cell::Cell<bool>,
    steps: Vec<Step>,
}

impl<'a> Integrator<'a> {
    /// An integrator at rest: not rolling yet, keeping no steps, tracking no tangent.
    pub(super) fn new(model: &'a ForceModel, brake_mps2: f64, options: &'a SimOptions, time_breaks: &'a [(f64, f64)]) -> Self {
        Self {
            model,
            brake_mps2,
            options,
            time_breaks,
            rolling: false,
            record: false,
            tangent: None,
            used_time_domain: false,
            envelope: true,
            braked: std::cell::Cell::new(false),
            steps: Vec::new(),
        }
    }

    /// Braking envelope (as u = v²/2) at distance `s` within `span`.
    pub(super) fn envelope_u(&self, span: &Span, s: f64) -> f64 {
        span.end_envelope_u + self.brake_mps2 * (span.end_m - s)
    }

    /// Power at elapsed time `t` in `span`, and the next time it changes.
    fn power_at(&self, span: &Span, t: f64) -> (f64, f64) {
        match span.power_w {
            Some(p) => (p, f64::INFINITY),
            None => {
                let k = self.time_breaks.partition_point(|x| x.0 <= t + 1e-12).max(1);
                let next = self.time_breaks.get(k).map_or(f64::INFINITY, |x| x.0);
                (self.time_breaks[k - 1].1, next)
            }
        }
    }

    /// Rides from `state` to the end of `span`, through its end's corner.
    pub(super) fn cross(&mut self, span: &Span, state: State) -> Result<State, SimError> {
        let mut state = self.ride_span(span, state)?;
        if span.end_corner_u.is_finite() {
            let (u, slope) = corner_exit_u(state.u, span.end_corner_u);
            state.u = u;
            // The step into the corner ends at the speed it leaves it at.
            if let Some(last) = self.steps.last_mut().filter(|st| st.end_m == span.end_m) {
                last.end_speed_mps = (2.0 * u).sqrt();
            }
            if let Some(tg) = self.tangent.as_mut() {
                tg.u = [tg.u[0] * slope, tg.u[1] * slope];
            }
        }
        Ok(state)
    }

    /// Rides from `state` to the end of `span`.
    pub(super) fn ride_span(&mut self, span: &Span, mut state: State) -> Result<State, SimError> {
        while span.end_m - state.s > EPS_M {
            let (power_w, next_change_s) = self.power_at(span, state.t);
            let v = (2.0 * state.u).sqrt();
            self.rolling |= v >= TIME_DOMAIN_BELOW_MPS;
            let trial = if !self.rolling {
                self.used_time_domain = true;
                self.time_step(span, state, power_w, next_change_s)?
            } else {
                self.distance_step(span, state, power_w, next_change_s)?
            };
            let end_m = if span.end_m - (state.s + trial.h) < 1e-7 { span.end_m } else { state.s + trial.h };
            if let Some(tangent) = trial.tangent {
                self.tangent = Some(if end_m == span.end_m { Tangent { s: [0.0; 2], ..tangent } } else { tangent });
            }
            let next = State { s: end_m, u: trial.u, t: state.t + trial.dt };
            if !self.record {
                state = next;
                continue;
            }
            self.steps.push(Step {
                start_m: state.s,
                end_m,
                start_s: state.t,
                end_s: next.t,
                start_speed_mps: v,
                end_speed_mps: (2.0 * next.u).sqrt(),
                power_w,
                speed_sq_time: trial.dq,
                grade: span.grade,
                end_elevation_m: span.section_start_elevation_m + span.grade * (end_m - span.section_start_m),
                braking: trial.braking,
            });
            state = next;
        }
        Ok(state)
    }

    /// One distance-domain step, shortened to land on a bend's envelope or
    /// on the next change of a time-based power.
    fn distance_step(&self, span: &Span, state: State, power_w: f64, next_change_s: f64) -> Result<Trial, SimError> {
        let v = (2.0 * state.u).sqrt();
        let (remaining, by_time) = (span.end_m - state.s, self.options.max_step_s * v);
        let h_max = remaining.min(self.options.max_step_m).min(by_time);
        // How the step length moves with the seeds: a step to the span's end
        // ends at a fixed place, one bounded in time moves with the speed.
        let dh = self.tangent.map_or([0.0; 2], |tg| {
            if h_max == remaining {
                [-tg.s[0], -tg.s[1]]
            } else if h_max == by_time {
                [self.options.max_step_s * tg.u[0] / v, self.options.max_step_s * tg.u[1] / v]
            } else {
                [0.0; 2]
            }
        });
        let mut trial = self.limited_step(span, state, power_w, h_max, dh)?;
        if state.t + trial.dt > next_change_s + 1e-9 {
            // Elapsed time grows almost linearly with distance: secant on h.
            let target = next_change_s - state.t;
            for _ in 0..30 {
                let h = trial.h * target / trial.dt;
                trial = self.limited_step(span, state, power_w, h, [0.0; 2])?;
                if (trial.dt - target).abs() < 1e-10 {
                    break;
                }
            }
        }
        Ok(trial)
    }

    /// A step of at most `h` (moving with the seeds by `dh`), respecting
    /// the braking envelope.
    fn limited_step(&self, span: &Span, state: State, power_w: f64, h: f64, dh: [f64; 2]) -> Result<Trial, SimError> {
        let free = self.rk4(span, state, power_w, h, dh, true)?;
        let env_end = self.envelope_u(span, state.s + h);
        if !self.envelope || free.u <= env_end {
            return Ok(free);
        }
        self.braked.set(true);
        let env_start = self.envelope_u(span, state.s);
        if state.u >= env_start * (1.0 - ON_ENVELOPE) {
            return Ok(self.on_envelope(span, state.s, h));
        }
        // Below the envelope now, above it at the end: find where they meet,
        // by regula falsi with the Illinois rule (the gap to the envelope is
        // smooth in the step length), keeping the last step below it.
        let (mut lo, mut hi) = (0.0, h);
        let (mut gap_lo, mut gap_hi) = (state.u - env_start, free.u - env_end);
        let mut best = None;
        let mut last_below = None;
        // Where the free ride meets the envelope, the time to a fixed place
        // does not depend on the meeting point's shift (both sides ride it at
        // the same speed): the step ends at a fixed place.
        let to_fixed = self.tangent.map_or([0.0; 2], |tg| [-tg.s[0], -tg.s[1]]);
        // The meeting point is searched without the tangent, which only the
        // step finally taken needs.
        // Two secant steps running that do not halve the bracket are
        // followed by a bisection, so that it always shrinks.
        let mut slow = 0;
        for _ in 0..100 {
            let secant = (lo * gap_hi - hi * gap_lo) / (gap_hi - gap_lo);
            let width = hi - lo;
            let mid = if slow < 2 && secant > lo && secant < hi { secant } else { 0.5 * (lo + hi) };
            let t = self.rk4(span, state, power_w, mid, to_fixed, false)?;
            let env_mid = self.envelope_u(span, state.s + mid);
            let gap = t.u - env_mid;
            let below = gap <= 0.0;
            if below {
                (lo, gap_lo) = (mid, gap);
                best = Some(t);
            } else {
                (hi, gap_hi) = (mid, gap);
            }
            // The side kept twice running has its gap halved, so that the
            // other side moves too.
            if last_below == Some(below) {
                if below {
                    gap_hi *= 0.5;
                } else {
                    gap_lo *= 0.5;
                }
            }
            last_below = Some(below);
            slow = if hi - lo > 0.5 * width { slow + 1 } else { 0 };
            // Within the on-envelope test's tolerance the next step rides the envelope.
            if hi - lo < MEETING_M || (below && -gap <= ON_ENVELOPE * env_mid) {
                break;
            }
        }
        match best {
            // Clamped onto the envelope at a fixed place, u no longer depends on the seeds.
            // A meeting point within `MEETING_M` of the start is the start:
            // a shorter step could be lost in the rounding of the place.
            Some(t) if t.h > MEETING_M => {
                let t = if self.tangent.is_some() { self.rk4(span, state, power_w, t.h, to_fixed, true)? } else { t };
                let tangent = t.tangent.map(|tg| Tangent { u: [0.0; 2], s: [0.0; 2], ..tg });
                Ok(Trial { u: self.envelope_u(span, state.s + t.h).min(t.u), tangent, ..t })
            }
            _ => Ok(self.on_envelope(span, state.s, h)),
        }
    }

    /// Riding exactly on the braking envelope v² = c − 2·a·s: time and ∫v ds in closed form.
    fn on_envelope(&self, span: &Span, s: f64, h: f64) -> Trial {
        let a = self.brake_mps2;
        let v0 = (2.0 * self.envelope_u(span, s)).sqrt();
        let u1 = self.envelope_u(span, s + h);
        let v1 = (2.0 * u1).sqrt();
        let tangent = self.tangent.map(|tg| tg.on_envelope(v0));
        Trial { h, u: u1, dt: (v0 - v1) / a, dq: (v0.powi(3) - v1.powi(3)) / (3.0 * a), braking: true, tangent }
    }

    /// Classical RK4 on (u, t, q) over distance h; with a tangent and
    /// `track`, also the RK4 scheme's own derivatives (the discrete map
    /// differentiated exactly, the step length moving with the seeds by `dh`).
    fn rk4(&self, span: &Span, state: State, power_w: f64, h: f64, dh: [f64; 2], track: bool) -> Result<Trial, SimError> {
        let seeds = if track { self.tangent } else { None };
        let stall_u = 0.5 * STALL_SPEED_MPS * STALL_SPEED_MPS;
        let stage = |u: f64, du: [f64; 2]| -> Result<Stage, SimError> {
            if u < stall_u {
                return Err(SimError::Stall { distance_m: state.s + h, power_w, grade_pct: span.grade * 100.0 });
            }
            let v = (2.0 * u).sqrt();
            if seeds.is_none() {
                return Ok(Stage { k: self.model.kinetic_slope(power_w, v, &span.road), v, dk: [0.0; 2], dg: [0.0; 2] });
            }
            let (k, dk_dv, dk_dp) = self.model.kinetic_slope_derivs(power_w, v, &span.road);
            let (dk_du, dg_du) = (dk_dv / v, -1.0 / (v * v * v));
            Ok(Stage { k, v, dk: [dk_du * du[0], dk_du * du[1] + dk_dp], dg: [dg_du * du[0], dg_du * du[1]] })
        };
        let du0 = seeds.map_or([0.0; 2], |tg| tg.u);
        // A stage's input u + c·h·k moves by c·(h·dk + dh·k).
        let input = |c: f64, prior: &Stage| axpy(axpy(du0, c * h, prior.dk), c * prior.k, dh);
        let s1 = stage(state.u, du0)?;
        let s2 = stage(state.u + 0.5 * h * s1.k, input(0.5, &s1))?;
        let s3 = stage(state.u + 0.5 * h * s2.k, input(0.5, &s2))?;
        let s4 = stage(state.u + h * s3.k, input(1.0, &s3))?;
        let u = state.u + h / 6.0 * (s1.k + 2.0 * s2.k + 2.0 * s3.k + s4.k);
        if u < stall_u {
            return Err(SimError::Stall { distance_m: state.s + h, power_w, grade_pct: span.grade * 100.0 });
        }
        let dt = h / 6.0 * (1.0 / s1.v + 2.0 / s2.v + 2.0 / s3.v + 1.0 / s4.v);
        let dq = h / 6.0 * (s1.v + 2.0 * s2.v + 2.0 * s3.v + s4.v);
        let tangent = seeds.map(|tg| {
            let weighted = |f: fn(&Stage) -> [f64; 2]| {
                let (a, b, c, d) = (f(&s1), f(&s2), f(&s3), f(&s4));
                [h / 6.0 * (a[0] + 2.0 * b[0] + 2.0 * c[0] + d[0]), h / 6.0 * (a[1] + 2.0 * b[1] + 2.0 * c[1] + d[1])]
            };
            let (du, dtt) = (weighted(|s| s.dk), weighted(|s| s.dg));
            // The increments' own growth with the step length: (u' − u)/h and Δt/h.
            let (rate_u, rate_t) = ((u - state.u) / h, dt / h);
            Tangent {
                u: [tg.u[0] + du[0] + rate_u * dh[0], tg.u[1] + du[1] + rate_u * dh[1]],
                t: [tg.t[0] + dtt[0] + rate_t * dh[0], tg.t[1] + dtt[1] + rate_t * dh[1]],
                s: [tg.s[0] + dh[0], tg.s[1] + dh[1]],
            }
        });
        Ok(Trial { h, u, dt, dq, braking: false, tangent })
    }

    /// One time-domain RK4 step of the standing-start phase on (s, v, ∫v²dt),
    /// shortened so it ends at the span end or the next power change.
    fn time_step(&self, span: &Span, state: State, power_w: f64, next_change_s: f64) -> Result<Trial, SimError> {
        let m = self.model.effective_mass_kg();
        let accel = |v: f64| self.model.net_force_n(power_w, v, &span.road) / m;
        let v0 = (2.0 * state.u).sqrt();
        if accel(v0) <= 0.0 {
            return Err(SimError::CannotStart { distance_m: state.s, power_w });
        }
        let step = |dt: f64| {
            let (a1, a2) = (accel(v0), accel(v0 + 0.5 * dt * accel(v0)));
            let vb = v0 + 0.5 * dt * a2;
            let a3 = accel(vb);
            let vc = v0 + dt * a3;
            let a4 = accel(vc);
            let va = v0 + 0.5 * dt * a1;
            let v = v0 + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
            let ds = dt / 6.0 * (v0 + 2.0 * va + 2.0 * vb + vc);
            let dq = dt / 6.0 * (v0 * v0 + 2.0 * va * va + 2.0 * vb * vb + vc * vc);
            (v, ds, dq)
        };
        let mut dt = START_TIME_STEP_S.min(next_change_s - state.t).max(1e-9);
        let remaining = span.end_m - state.s;
        let (mut v, mut ds, mut dq) = step(dt);
        for _ in 0..40 {
            if ds <= remaining {
                break;
            }
            dt *= remaining / ds;
            (v, ds, dq) = step(dt);
        }
        Ok(Trial { h: ds.min(remaining), u: 0.5 * v * v, dt, dq, braking: false, tangent: None })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::course::SegmentSpec;

    /// Steps from `state` to the end of `span` in steps of at most `max_h`,
    /// as `ride_span` does but failing after 40 steps where it would loop;
    /// `check` sees each step's trial and end.
    fn steps_to_end(integrator: &Integrator, span: &Span, mut state: State, max_h: f64, mut check: impl FnMut(&Trial, f64)) -> State {
        let power_w = span.power_w.expect("a span at a fixed power");
        for _ in 0..40 {
            if span.end_m - state.s <= EPS_M {
                return state;
            }
            let trial = integrator.limited_step(span, state, power_w, (span.end_m - state.s).min(max_h), [0.0; 2]).expect("ridden");
            let end_m = if span.end_m - (state.s + trial.h) < 1e-7 { span.end_m } else { state.s + trial.h };
            check(&trial, end_m);
            state = State { s: end_m, u: trial.u, t: state.t + trial.dt };
        }
        panic!("stuck at {} m, {} m before the span's end", state.s, span.end_m - state.s);
    }

    /// A rider a hair below the braking envelope, accelerating hard, meets
    /// it within a step or two and rides it to the bend: the meeting point's
    /// search ends where the next step counts as on the envelope, never in
    /// steps too short to move the rider.
    #[test]
    fn a_ride_just_below_the_envelope_joins_it_at_once() {
        // 2 000 km out, where a step of 10⁻¹⁰ m is lost in the rounding of the place.
        let seg = |length_m, corner| SegmentSpec { length_m, grade: -0.02, heading_deg: Some(0.0), crr: None, corner_radius_m: corner };
        let course = Course::from_segments(&[seg(2e6, Some(6.0)), seg(400.0, None)]).expect("course");
        let rider = Rider::with_defaults(75.0, 0.25);
        let env = Environment::default();
        let spans = build_spans(&course, &rider, &env, &PowerProfile::constant(900.0), &[]);
        let span = spans.iter().find(|sp| sp.end_envelope_u.is_finite()).expect("a span before the bend");
        let model = ForceModel::new(&rider, env.air_density_kg_m3);
        let options = SimOptions::with_start_speed(10.0);
        let integrator = Integrator::new(&model, rider.max_brake_mps2, &options, &[]);
        // Where the search lands against the rounding of the place is a
        // matter of luck: many starts and gaps.
        for to_bend_m in (0..200).map(|j| 0.3 + 0.0137 * f64::from(j)).chain([3.0, 60.0]) {
            for k in 0..40 {
                let below = 5e-13 * 1.1_f64.powi(k);
                let s = span.end_m - to_bend_m;
                let start = State { s, u: integrator.envelope_u(span, s) * (1.0 - below), t: 0.0 };
                let state = steps_to_end(&integrator, span, start, 2.0, |trial, end_m| {
                    assert!(
                        trial.u <= integrator.envelope_u(span, end_m) * (1.0 + 1e-12),
                        "{below:e} below: above the envelope at {end_m} m"
                    );
                });
                assert!((state.u - span.end_envelope_u).abs() < 1e-9 * span.end_envelope_u, "{} vs {}", state.u, span.end_envelope_u);
            }
        }
    }

    /// A rider climbing at the steady speed of its power meets a braking
    /// envelope only because the envelope falls towards the bend: within a
    /// step shorter than the rounding of the place, the gap to it does not
    /// close at all. The meeting point is then the start, and the rider
    /// rides the envelope, instead of taking steps that leave it in place.
    #[test]
    fn a_steady_climb_into_a_bend_joins_the_envelope_where_rounding_hides_the_meeting_point() {
        let seg = |length_m, corner| SegmentSpec { length_m, grade: 0.06, heading_deg: Some(0.0), crr: None, corner_radius_m: corner };
        let course = Course::from_segments(&[seg(50_000.0, Some(6.0)), seg(400.0, None)]).expect("course");
        let rider = Rider::with_defaults(75.0, 0.25);
        let env = Environment::default();
        let model = ForceModel::new(&rider, env.air_density_kg_m3);
        let options = SimOptions::with_start_speed(3.0);
        let integrator = Integrator::new(&model, rider.max_brake_mps2, &options, &[]);
        let spans = build_spans(&course, &rider, &env, &PowerProfile::constant(0.0), &[]);
        let span = *spans.iter().find(|sp| sp.end_envelope_u.is_finite()).expect("a span before the bend");
        for j in 0..100 {
            let s = span.end_m - 0.75 - 1e-3 * f64::from(j);
            let envelope = integrator.envelope_u(&span, s);
            // The power that holds the envelope's speed there: no acceleration.
            let power_w = model.crank_power_w((2.0 * envelope).sqrt(), &span.road, 0.0);
            let span = span.with_power(power_w);
            for k in 0..30 {
                let below = 1.05e-12 * 1.15_f64.powi(k);
                steps_to_end(&integrator, &span, State { s, u: envelope * (1.0 - below), t: 0.0 }, 0.25, |_, _| {});
            }
        }
    }
}
