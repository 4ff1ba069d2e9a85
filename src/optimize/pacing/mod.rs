//! The pacing problem of docs/model.md as an NLP in multiple-shooting form.
//!
//! Variables: the power of every cue interval and, at every cue boundary,
//! the speed, the elapsed time, the work done, with a CP/W′ pair the W′
//! balance (and per interval its recovery power, see [`Var::Recovery`]), and
//! with an NP limit the integral ∫ Pbar30⁴ dt. Each interval is ridden on its own by the [`Shooter`], which
//! gives its end speed and duration with exact derivatives; the boundary
//! states are tied together by equality rows. The objective is the finish
//! time t_K and every limit is a short row in a few neighbouring boundary
//! states — mean power is e_K − M·t_K ≤ 0, a 30 s window reads e and t at
//! its two ends — so the Jacobian and the Hessian are sparse and banded.

mod hessian;
mod np;
mod terms;
mod windows;
mod wprime;

use super::qp::Triplets;
use super::sqp::{Derivatives, Nlp, Values};
use crate::problem::Limits;
use crate::sim::{IntervalMap, Shooter, SimError};
use hessian::Curvature;
use np::interval_integral;
use terms::Terms;
use windows::{window_from_in, window_to_in};
use wprime::balance_step;
pub use wprime::{Branch, Kink};

/// Power variables are in units of this many watts.
pub const POWER_SCALE_W: f64 = 100.0;
/// No plan has the rider slower than this at a change of gradient or a
/// cue (or than its starting plan, where that is slower). The pacing problem's
/// time-weighted mean power pays for every second of crawling with power
/// to spend elsewhere, so over a steep crest or up a finishing ramp its
/// optimum creeps towards the stall at 0.5 m/s, where the model ends and no
/// optimum is attained; below 1 m/s the propulsive force is capped, a kink.
/// The floor keeps the answer a true optimum of a well-posed problem
/// (docs/real-roads.md measures what it costs against that infimum), 1 %
/// above the cap so that the RK4 stages of a step that ends on the floor
/// stay clear of the kink.
pub const SPEED_FLOOR_MPS: f64 = 1.01;
/// How far below its starting plan's lowest speed an interval's floor lies,
/// where that plan is slower than [`SPEED_FLOOR_MPS`].
const FLOOR_MARGIN_MPS: f64 = 0.01;
/// How far below 0 W a trial power may lie and still be ridden.
const POWER_FLOOR_SLACK_W: f64 = 1e-3;
/// W′ balance variables are in kJ.
const BALANCE_SCALE_J: f64 = 1000.0;
/// Work variables are in units of this many joules (seconds at 300 W).
const WORK_SCALE_J: f64 = 300.0;
/// Smallest move of a settling start speed (m/s): a plan ridden from a
/// start this far off its fixed point moves its finish by ~10⁻⁹ s and a
/// binding W′ floor by ~10⁻⁷ J.
const SETTLE_STEP_MPS: f64 = 1e-8;

/// Which limit or link a constraint row stands for, and where (interval or boundary index).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Row {
    /// Speed at boundary k + 1 is the end speed of interval k.
    Speed(usize),
    /// Time at boundary k + 1 is the time at k plus interval k's duration.
    Clock(usize),
    /// Work at boundary k + 1 is the work at k plus interval k's.
    WorkLink(usize),
    /// W′ balance at boundary k + 1 follows from interval k.
    Balance(usize),
    /// The time-weighted mean power at most `mean_power_w`.
    MeanPower,
    /// The total work at most `work_j`.
    WorkLimit,
    MinPower(usize),
    MaxPower(usize),
    /// Interval k's lowest speed (at a change of gradient or its end) is at
    /// least its floor ([`SPEED_FLOOR_MPS`]).
    SpeedFloor(usize),
    StepUp(usize),
    StepDown(usize),
    /// W′ balance at boundary k ≥ 0.
    BalanceFloor(usize),
    /// The 30 s window that starts at boundary k.
    PeakFrom(usize),
    /// The 30 s window that ends at boundary k.
    PeakTo(usize),
    /// The NP integral at boundary k + 1 is that at k plus interval k's.
    NpStep(usize),
    NormalizedPower,
    /// Interval k's recovery power is ≥ 0 ([`Kink::Smooth`]).
    RecoveryFloor(usize),
    /// Interval k's recovery power is ≥ CP − P_k ([`Kink::Smooth`]).
    RecoveryCover(usize),
    /// Interval k's power stays on the side of CP its W′ branch models
    /// ([`Kink::Branches`]).
    Branch(usize),
}

/// Which state a variable is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Var {
    Power(usize),
    Speed(usize),
    Time(usize),
    Work(usize),
    Balance(usize),
    /// ∫ Pbar30⁴ dt up to a boundary (normalized power).
    Np(usize),
    /// Interval k's recovery power r ≥ max(0, CP − P) ([`Kink::Smooth`];
    /// with branches r is 0 or CP − P by the branch), in the smooth form
    /// of the Skiba step (see [`balance_step`]): W′ recovers at the rate of
    /// r and falls at the rate of P − CP + r. With r = max(0, CP − P) that is
    /// the model's step; any larger r only lowers the balance, so the
    /// constraint set in the powers is exactly the model's, without its kink.
    Recovery(usize),
}

/// The pacing NLP for one problem and one start speed.
pub struct PacingNlp<'a> {
    shooter: &'a Shooter,
    intervals: usize,
    start_speed_mps: f64,
    limits: Limits,
    rows: Vec<Row>,
    n_eq: usize,
    /// Whether work states exist (needed by mean, work and 30 s limits).
    has_work: bool,
    /// Interval maps at the last point whose derivatives were taken.
    maps: Vec<IntervalMap>,
    /// Explicit second partials of the rows at that point: (row, a, b, value), scaled.
    second: Vec<(usize, usize, usize, f64)>,
    /// The last point evaluated, with its values and derivatives.
    last: Option<(Vec<f64>, Values, Derivatives)>,
    /// Each interval's map curvature, where it was last taken.
    curvature: Vec<Option<Curvature>>,
    /// Whether recovery powers are variables ([`Kink::Smooth`] with CP/W′).
    smooth: bool,
    /// Each interval's W′ branch ([`Kink::Branches`] with CP/W′; else empty).
    branches: Vec<Branch>,
    /// Multipliers to start the SQP from (a resumed or re-run solve).
    warm_multipliers: Option<Vec<f64>>,
    /// The start speed for a mean power, while the start speed follows the plan.
    settle: bool,
    /// The stand-in Hessian's interval blocks and floors at the last
    /// [`Nlp::hessian`] (the rows' part is added only when
    /// [`Nlp::stand_in`] is asked for).
    stand_in: Triplets,
    /// The last Hessian's interval blocks, exact (for [`Nlp::partly_convex`]).
    blocks: Triplets,
    /// The positive semidefinite parts of the rows' own curvature under the
    /// last Hessian's multipliers, once the partly convex Hessian or the
    /// stand-in has asked for them (both add the same ones).
    rows_psd: Option<Triplets>,
    /// Per boundary, the intervals its 30 s windows are read in (see
    /// [`PacingNlp::relayout`]; empty: where they lie at each point).
    layout: Vec<(usize, usize)>,
    /// Whether the windows are read where they lie at each point, for good.
    windows_free: bool,
    /// Each interval's [`Row::SpeedFloor`], m/s.
    speed_floors_mps: Vec<f64>,
    /// Whether the next point evaluated sets the floors ([`PacingNlp::fit_speed_floors`]).
    fit_floors: bool,
}

/// A point of the NLP in physical units; index k is boundary k (0 = start).
#[derive(Debug, Clone)]
pub struct Point {
    pub powers_w: Vec<f64>,
    /// Speeds at boundaries 0..K−1.
    pub speeds_mps: Vec<f64>,
    /// Elapsed times at boundaries 0..=K.
    pub times_s: Vec<f64>,
    /// Work done by boundaries 0..=K (empty when not tracked).
    pub work_j: Vec<f64>,
    /// W′ balance at boundaries 0..=K (empty without CP/W′).
    pub balances_j: Vec<f64>,
    /// ∫ Pbar30⁴ dt up to boundaries 0..=K, W⁴·s (empty without an NP limit).
    pub np_integral_w4s: Vec<f64>,
    /// Each interval's recovery power, W (empty without CP/W′).
    pub recovery_w: Vec<f64>,
}

impl Point {
    /// Time-weighted mean power of the ride, W: Σ P_k·τ_k / t_K.
    pub fn mean_power_w(&self) -> f64 {
        let work_j: f64 = self.powers_w.iter().zip(self.times_s.windows(2)).map(|(p, t)| p * (t[1] - t[0])).sum();
        work_j / self.times_s[self.times_s.len() - 1]
    }
}

#[cfg(test)]
impl Point {
    /// The boundary times and work of intervals lasting `tau` s at `p` W (tests).
    pub(crate) fn of_trace(tau: &[f64], p: &[f64]) -> Self {
        let (mut times_s, mut work_j) = (vec![0.0], vec![0.0]);
        for (t, w) in tau.iter().zip(p) {
            times_s.push(times_s[times_s.len() - 1] + t);
            work_j.push(work_j[work_j.len() - 1] + t * w);
        }
        Point {
            powers_w: p.to_vec(),
            speeds_mps: vec![10.0; p.len()],
            times_s,
            work_j,
            balances_j: Vec::new(),
            np_integral_w4s: Vec::new(),
            recovery_w: Vec::new(),
        }
    }

    /// This point with one power, time or work state moved by `d` (tests).
    pub(crate) fn nudged(&self, var: Var, d: f64) -> Self {
        let mut q = self.clone();
        match var {
            Var::Power(n) => q.powers_w[n] += d,
            Var::Time(n) => q.times_s[n] += d,
            Var::Work(n) => q.work_j[n] += d,
            other => unreachable!("{other:?} is not nudged in tests"),
        }
        q
    }
}

impl<'a> PacingNlp<'a> {
    pub fn new(shooter: &'a Shooter, start_speed_mps: f64, limits: Limits, kink: Kink) -> Self {
        let k = shooter.interval_count();
        let smooth = kink == Kink::Smooth && limits.w_prime.is_some();
        let has_work =
            limits.mean_power_w.is_some() || limits.work_j.is_some() || limits.peak_30s_w.is_some() || limits.normalized_power_w.is_some();
        let mut rows: Vec<Row> = (0..k.saturating_sub(1)).map(Row::Speed).collect();
        rows.extend((0..k).map(Row::Clock));
        if has_work {
            rows.extend((0..k).map(Row::WorkLink));
        }
        if limits.w_prime.is_some() {
            rows.extend((0..k).map(Row::Balance));
        }
        if limits.normalized_power_w.is_some() {
            rows.extend((0..k).map(Row::NpStep));
        }
        let n_eq = rows.len();
        if limits.mean_power_w.is_some() {
            rows.push(Row::MeanPower);
        }
        if limits.work_j.is_some() {
            rows.push(Row::WorkLimit);
        }
        rows.extend((0..k).map(Row::MinPower));
        if limits.max_power_w.is_some() {
            rows.extend((0..k).map(Row::MaxPower));
        }
        rows.extend((0..k).map(Row::SpeedFloor));
        if limits.max_step_w.is_some() {
            rows.extend((1..k).flat_map(|i| [Row::StepUp(i), Row::StepDown(i)]));
        }
        if limits.w_prime.is_some() {
            rows.extend((1..=k).map(Row::BalanceFloor));
            if smooth {
                rows.extend((0..k).map(Row::RecoveryFloor));
                rows.extend((0..k).map(Row::RecoveryCover));
            } else {
                rows.extend((0..k).map(Row::Branch));
            }
        }
        if limits.peak_30s_w.is_some() {
            rows.extend((0..k).map(Row::PeakFrom));
            rows.extend((1..=k).map(Row::PeakTo));
        }
        if limits.normalized_power_w.is_some() {
            rows.push(Row::NormalizedPower);
        }
        Self {
            shooter,
            intervals: k,
            start_speed_mps,
            limits,
            rows,
            n_eq,
            has_work,
            maps: Vec::new(),
            second: Vec::new(),
            last: None,
            curvature: vec![None; k],
            speed_floors_mps: vec![SPEED_FLOOR_MPS; k],
            fit_floors: false,
            smooth,
            branches: Vec::new(),
            warm_multipliers: None,
            settle: false,
            stand_in: Triplets::default(),
            blocks: Triplets::default(),
            rows_psd: None,
            layout: Vec::new(),
            windows_free: false,
        }
    }

    /// Rides from `start_speed_mps` from now on (the variables keep their
    /// layout: the start speed is not one of them).
    pub fn set_start_speed(&mut self, start_speed_mps: f64) {
        self.start_speed_mps = start_speed_mps;
        self.last = None;
    }

    /// The speed the first interval starts at.
    pub fn start_speed_mps(&self) -> f64 {
        self.start_speed_mps
    }

    /// From now on, moves the start speed to the flat steady speed at the mean power of every
    /// point the SQP accepts ([`Nlp::refresh`]), so that it converges with
    /// the plan to the fixed point it depends on.
    pub fn settle_start(&mut self) {
        self.settle = true;
    }

    /// What each constraint row stands for.
    pub fn rows(&self) -> &[Row] {
        &self.rows
    }

    /// The multipliers the next SQP run starts from instead of the default guess.
    pub fn warm_multipliers(&mut self, multipliers: Vec<f64>) {
        self.warm_multipliers = Some(multipliers);
    }

    /// Has the next point evaluated (the starting plan of the next run) set
    /// each interval's speed floor: [`SPEED_FLOOR_MPS`], or just under the
    /// interval's lowest speed there where that is slower, so that a climb
    /// the limits only let the rider crawl up stays feasible. (Taken from
    /// that point's own rides, which the run needs anyway.)
    pub fn fit_speed_floors(&mut self) {
        self.fit_floors = true;
        self.last = None;
    }

    /// Each interval's speed floor, m/s.
    pub fn speed_floors_mps(&self) -> &[f64] {
        &self.speed_floors_mps
    }

    /// Takes the speed floors of another model of the same course.
    pub fn set_speed_floors(&mut self, floors_mps: &[f64]) {
        self.speed_floors_mps = floors_mps.to_vec();
        self.fit_floors = false;
        self.last = None;
    }

    /// Column of a variable; `None` for the fixed start states (boundary 0).
    fn col(&self, var: Var) -> Option<usize> {
        let k = self.intervals;
        let work_base = 2 * k - 1 + k;
        let balance_base = work_base + if self.has_work { k } else { 0 };
        let recovery_base = balance_base + if self.limits.w_prime.is_some() { k } else { 0 };
        let np_base = recovery_base + if self.smooth { k } else { 0 };
        match var {
            Var::Power(i) => Some(i),
            Var::Recovery(i) => self.smooth.then_some(recovery_base + i),
            Var::Speed(0) | Var::Time(0) | Var::Work(0) | Var::Balance(0) | Var::Np(0) => None,
            Var::Speed(n) => Some(k + n - 1),
            Var::Time(n) => Some(2 * k - 1 + n - 1),
            Var::Work(n) => Some(work_base + n - 1),
            Var::Balance(n) => Some(balance_base + n - 1),
            Var::Np(n) => Some(np_base + n - 1),
        }
    }

    /// Physical units of one scaled variable.
    fn unit(&self, var: Var) -> f64 {
        match var {
            Var::Power(_) | Var::Recovery(_) => POWER_SCALE_W,
            Var::Speed(_) | Var::Time(_) => 1.0,
            Var::Work(_) => WORK_SCALE_J,
            Var::Balance(_) => BALANCE_SCALE_J,
            Var::Np(_) => self.np_scale(),
        }
    }

    /// The NP integral is in units of N⁴·s (N the NP limit), so it reads in seconds.
    fn np_scale(&self) -> f64 {
        self.limits.normalized_power_w.map_or(1.0, |n| n.powi(4))
    }

    /// The variable vector of a point.
    pub fn pack(&self, point: &Point) -> Vec<f64> {
        let mut x: Vec<f64> = point.powers_w.iter().map(|p| p / POWER_SCALE_W).collect();
        x.extend_from_slice(&point.speeds_mps[1..]);
        x.extend_from_slice(&point.times_s[1..]);
        if self.has_work {
            x.extend(point.work_j[1..].iter().map(|w| w / WORK_SCALE_J));
        }
        if self.limits.w_prime.is_some() {
            x.extend(point.balances_j[1..].iter().map(|b| b / BALANCE_SCALE_J));
        }
        if self.smooth {
            x.extend(point.recovery_w.iter().map(|r| r / POWER_SCALE_W));
        }
        if self.limits.normalized_power_w.is_some() {
            x.extend(point.np_integral_w4s[1..].iter().map(|q| q / self.np_scale()));
        }
        x
    }

    /// The point of a variable vector.
    pub fn unpack(&self, x: &[f64]) -> Point {
        let k = self.intervals;
        let with_start = |first: f64, slice: &[f64], unit: f64| {
            let mut v = vec![first];
            v.extend(slice.iter().map(|s| s * unit));
            v
        };
        let mut at = 2 * k - 1;
        let speeds_mps = with_start(self.start_speed_mps, &x[k..at], 1.0);
        let times_s = with_start(0.0, &x[at..at + k], 1.0);
        at += k;
        let work_j = if self.has_work {
            at += k;
            with_start(0.0, &x[at - k..at], WORK_SCALE_J)
        } else {
            Vec::new()
        };
        let powers_w: Vec<f64> = x[..k].iter().map(|p| p * POWER_SCALE_W).collect();
        let (balances_j, recovery_w) = match &self.limits.w_prime {
            Some(wp) => {
                at += k;
                let balances = with_start(wp.w_prime_j, &x[at - k..at], BALANCE_SCALE_J);
                let recovery = if self.smooth {
                    at += k;
                    x[at - k..at].iter().map(|r| r * POWER_SCALE_W).collect()
                } else {
                    self.branches.iter().zip(&powers_w).map(|(b, p)| if *b == Branch::Recovery { wp.cp_w - p } else { 0.0 }).collect()
                };
                (balances, recovery)
            }
            None => (Vec::new(), Vec::new()),
        };
        let np_integral_w4s =
            if self.limits.normalized_power_w.is_some() { with_start(0.0, &x[at..at + k], self.np_scale()) } else { Vec::new() };
        Point { powers_w, speeds_mps, times_s, work_j, balances_j, np_integral_w4s, recovery_w }
    }

    /// The consistent point for `powers_w`: every state by riding the
    /// intervals in order, recovery powers max(0, CP − P) (the model's step).
    pub fn consistent_point(&self, powers_w: &[f64]) -> Result<Point, SimError> {
        let recovery_w = self.limits.w_prime.map(|wp| powers_w.iter().map(|p| (wp.cp_w - p).max(0.0)).collect()).unwrap_or_default();
        self.ridden(powers_w, recovery_w)
    }

    /// Every state ridden from these powers and recovery powers (one each
    /// per interval; the latter empty without CP/W′).
    fn ridden(&self, powers_w: &[f64], recovery_w: Vec<f64>) -> Result<Point, SimError> {
        let k = self.intervals;
        let (mut speeds_mps, mut times_s, mut work_j) = (vec![self.start_speed_mps], vec![0.0], vec![0.0]);
        let mut balances_j = self.limits.w_prime.map(|wp| vec![wp.w_prime_j]).unwrap_or_default();
        let mut v = self.start_speed_mps;
        for (i, &p) in powers_w.iter().enumerate() {
            let (end, tau) = self.shooter.interval_end(i, v, p)?;
            v = end;
            if i + 1 < k {
                speeds_mps.push(v);
            }
            times_s.push(times_s[i] + tau);
            work_j.push(work_j[i] + p * tau);
            if let Some(wp) = &self.limits.w_prime {
                balances_j.push(balance_step(wp, balances_j[i], p, recovery_w[i], tau).value);
            }
        }
        let mut point =
            Point { powers_w: powers_w.to_vec(), speeds_mps, times_s, work_j, balances_j, np_integral_w4s: Vec::new(), recovery_w };
        if self.limits.normalized_power_w.is_some() {
            let mut np_integral_w4s = vec![0.0];
            for i in 0..k {
                np_integral_w4s.push(np_integral_w4s[i] + interval_integral(&point, i).value);
            }
            point.np_integral_w4s = np_integral_w4s;
        }
        if !self.has_work {
            point.work_j.clear();
        }
        Ok(point)
    }

    /// Row scale: rows read in seconds, 100 W, m/s or kJ.
    fn row_scale(&self, row: Row) -> f64 {
        match row {
            Row::NpStep(_) | Row::NormalizedPower => self.np_scale(),
            Row::Speed(_) | Row::Clock(_) | Row::SpeedFloor(_) => 1.0,
            Row::WorkLink(_) | Row::WorkLimit => WORK_SCALE_J,
            Row::Balance(_) | Row::BalanceFloor(_) => BALANCE_SCALE_J,
            Row::MeanPower => 1.0,
            Row::MinPower(_)
            | Row::MaxPower(_)
            | Row::StepUp(_)
            | Row::StepDown(_)
            | Row::PeakFrom(_)
            | Row::PeakTo(_)
            | Row::RecoveryFloor(_)
            | Row::RecoveryCover(_)
            | Row::Branch(_) => POWER_SCALE_W,
        }
    }

    /// A row's terms at `point` given the interval maps.
    fn row_terms(&self, row: Row, pt: &Point, maps: &[IntervalMap]) -> Terms {
        use Var::{Balance, Power, Recovery, Speed, Time, Work};
        let k = self.intervals;
        let l = &self.limits;
        match row {
            Row::SpeedFloor(i) => {
                let m = &maps[i];
                Terms::new(self.speed_floors_mps[i] - m.lowest_speed_mps)
                    .d(Power(i), -m.d_lowest_speed[1])
                    .d(Speed(i), -m.d_lowest_speed[0])
            }
            Row::Speed(i) => {
                let m = &maps[i];
                Terms::new(m.end_speed_mps - pt.speeds_mps[i + 1])
                    .d(Power(i), m.d_end_speed[1])
                    .d(Speed(i), m.d_end_speed[0])
                    .d(Speed(i + 1), -1.0)
            }
            Row::Clock(i) => {
                let m = &maps[i];
                Terms::new(pt.times_s[i] + m.duration_s - pt.times_s[i + 1])
                    .d(Time(i), 1.0)
                    .d(Time(i + 1), -1.0)
                    .d(Power(i), m.d_duration[1])
                    .d(Speed(i), m.d_duration[0])
            }
            Row::WorkLink(i) => {
                let (m, p) = (&maps[i], pt.powers_w[i]);
                Terms::new(pt.work_j[i] + p * m.duration_s - pt.work_j[i + 1])
                    .d(Work(i), 1.0)
                    .d(Work(i + 1), -1.0)
                    .d(Power(i), m.duration_s + p * m.d_duration[1])
                    .d(Speed(i), p * m.d_duration[0])
            }
            Row::Balance(i) => self.balance_row(pt, i),
            Row::MeanPower => {
                let m = l.mean_power_w.unwrap_or(0.0);
                Terms::new((pt.work_j[k] - m * pt.times_s[k]) / m).d(Work(k), 1.0 / m).d(Time(k), -1.0)
            }
            Row::WorkLimit => Terms::new(pt.work_j[k] - l.work_j.unwrap_or(0.0)).d(Work(k), 1.0),
            Row::MinPower(i) => Terms::new(l.min_power_w - pt.powers_w[i]).d(Power(i), -1.0),
            Row::MaxPower(i) => Terms::new(pt.powers_w[i] - l.max_power_w.unwrap_or(0.0)).d(Power(i), 1.0),
            Row::StepUp(i) | Row::StepDown(i) => {
                let sign = if matches!(row, Row::StepUp(_)) { 1.0 } else { -1.0 };
                Terms::new(sign * (pt.powers_w[i] - pt.powers_w[i - 1]) - l.max_step_w.unwrap_or(0.0))
                    .d(Power(i), sign)
                    .d(Power(i - 1), -sign)
            }
            Row::BalanceFloor(n) => Terms::new(-pt.balances_j[n]).d(Balance(n), -1.0),
            Row::NpStep(i) => {
                let inc = interval_integral(pt, i);
                let mut terms =
                    Terms::new(pt.np_integral_w4s[i] + inc.value - pt.np_integral_w4s[i + 1]).d(Var::Np(i), 1.0).d(Var::Np(i + 1), -1.0);
                terms.grad.extend(inc.grad);
                terms.hess.extend(inc.hess);
                terms
            }
            Row::RecoveryFloor(i) => Terms::new(-pt.recovery_w[i]).d(Recovery(i), -1.0),
            Row::Branch(i) => {
                let cp = l.w_prime.map_or(0.0, |wp| wp.cp_w);
                match self.branches[i] {
                    Branch::Depletion => Terms::new(cp - pt.powers_w[i]).d(Power(i), -1.0),
                    Branch::Recovery => Terms::new(pt.powers_w[i] - cp).d(Power(i), 1.0),
                }
            }
            Row::RecoveryCover(i) => {
                let cp = l.w_prime.map_or(0.0, |wp| wp.cp_w);
                Terms::new(cp - pt.powers_w[i] - pt.recovery_w[i]).d(Power(i), -1.0).d(Recovery(i), -1.0)
            }
            Row::NormalizedPower => {
                let n4 = self.np_scale();
                Terms::new(pt.np_integral_w4s[k] - n4 * pt.times_s[k]).d(Var::Np(k), 1.0).d(Time(k), -n4)
            }
            Row::PeakFrom(n) | Row::PeakTo(n) => {
                let limit = l.peak_30s_w.unwrap_or(0.0);
                let (end, start) = self.layout.get(n).copied().unwrap_or_else(|| Self::window_layout(pt, n));
                let window = if matches!(row, Row::PeakFrom(_)) { window_from_in(pt, n, end) } else { window_to_in(pt, n, start) };
                match window {
                    Some(mut terms) => {
                        terms.value -= limit;
                        terms
                    }
                    // A window that does not fit in the ride: covered by the one at the finish.
                    None => Terms::new(-limit),
                }
            }
        }
    }

    /// Values and derivatives at `x`; `None` where the rider stalls.
    fn evaluate(&mut self, x: &[f64]) -> Option<(Values, Derivatives)> {
        let pt = self.unpack(x);
        let mut maps = Vec::with_capacity(self.intervals);
        for i in 0..self.intervals {
            let (v, p) = (pt.speeds_mps[i], pt.powers_w[i]);
            // The QP keeps a power floor of 0 W only to its own tolerance: a
            // coasting interval may be stepped to −10⁻⁹ W, which the model
            // rides as it would 0 W (the floor's row does the rest).
            if !(v.is_finite() && p.is_finite()) || p < -POWER_FLOOR_SLACK_W {
                return None;
            }
            maps.push(self.shooter.ride_interval(i, v, p).ok()?);
        }
        if std::mem::take(&mut self.fit_floors) {
            for (floor, map) in self.speed_floors_mps.iter_mut().zip(&maps) {
                *floor = SPEED_FLOOR_MPS.min(map.lowest_speed_mps - FLOOR_MARGIN_MPS);
            }
        }
        let mut constraints = Vec::with_capacity(self.rows.len());
        let mut jacobian = Triplets::default();
        let mut second = Vec::new();
        for (r, &row) in self.rows.iter().enumerate() {
            let terms = self.row_terms(row, &pt, &maps);
            let scale = self.row_scale(row);
            constraints.push(terms.value / scale);
            for (var, partial) in terms.grad {
                if let Some(c) = self.col(var) {
                    jacobian.push(r, c, partial * self.unit(var) / scale);
                }
            }
            for (a, b, partial) in terms.hess {
                if let (Some(ca), Some(cb)) = (self.col(a), self.col(b)) {
                    second.push((r, ca, cb, partial * self.unit(a) * self.unit(b) / scale));
                }
            }
        }
        let values = Values { objective: pt.times_s[self.intervals], constraints };
        let mut gradient = vec![0.0; self.dimension()];
        if let Some(c) = self.col(Var::Time(self.intervals)) {
            gradient[c] = 1.0;
        }
        self.maps = maps;
        self.second = second;
        Some((values, Derivatives { gradient, jacobian }))
    }
}

impl Nlp for PacingNlp<'_> {
    fn dimension(&self) -> usize {
        let k = self.intervals;
        // With CP/W′: balances and recovery powers.
        let optional = [self.has_work, self.limits.w_prime.is_some(), self.smooth, self.limits.normalized_power_w.is_some()];
        3 * k - 1 + k * optional.iter().filter(|&&on| on).count()
    }

    fn equality_count(&self) -> usize {
        self.n_eq
    }

    fn inequality_count(&self) -> usize {
        self.rows.len() - self.n_eq
    }

    /// Trial points are evaluated with derivatives: most full steps are
    /// accepted, and then [`Nlp::derivatives`] finds them ready.
    fn values(&mut self, x: &[f64]) -> Option<Values> {
        let (values, derivs) = self.evaluate(x)?;
        self.last = Some((x.to_vec(), values.clone(), derivs));
        Some(values)
    }

    /// Clock rows start at 1: each second of an interval is a second of the
    /// finish time (the exact multipliers when no limit binds).
    fn initial_multipliers(&self) -> Vec<f64> {
        if let Some(z) = &self.warm_multipliers {
            return z.clone();
        }
        self.rows.iter().map(|r| if matches!(r, Row::Clock(_)) { 1.0 } else { 0.0 }).collect()
    }

    fn derivatives(&mut self, x: &[f64]) -> Option<(Values, Derivatives)> {
        if let Some((at, values, derivs)) = self.last.take() {
            if at == x {
                return Some((values, derivs));
            }
        }
        self.evaluate(x)
    }

    /// With a settling start ([`PacingNlp::settle_start`]), the start speed
    /// for the mean power at `x`, if it moved by `SETTLE_STEP_MPS` or more
    /// (each move costs the point's derivatives again). The states at `x`
    /// then miss the new start by a little, which the next step's equality
    /// rows take up.
    fn refresh(&mut self, x: &[f64]) {
        if !self.settle {
            return;
        }
        let start = self.shooter.flat_steady_speed_mps(self.unpack(x).mean_power_w());
        if start.is_finite() && (start - self.start_speed_mps).abs() >= SETTLE_STEP_MPS {
            self.set_start_speed(start);
        }
    }

    fn local_row(&self, row: usize) -> bool {
        !matches!(self.rows[row], Row::MeanPower | Row::WorkLimit | Row::NormalizedPower)
    }

    /// Speed floors bind rarely, and an interval's lowest speed moves a lot
    /// from step to step.
    fn screened_by_slack(&self, row: usize) -> bool {
        matches!(self.rows[row], Row::SpeedFloor(_))
    }

    fn row_label(&self, row: usize) -> String {
        format!("{:?}", self.rows[row])
    }

    fn var_label(&self, col: usize) -> String {
        let k = self.intervals;
        let vars =
            (0..=k).flat_map(|n| [Var::Power(n), Var::Speed(n), Var::Time(n), Var::Work(n), Var::Balance(n), Var::Np(n), Var::Recovery(n)]);
        vars.filter(|v| !matches!(v, Var::Power(n) | Var::Recovery(n) if *n == k))
            .find(|&v| self.col(v) == Some(col))
            .map_or_else(|| format!("x{col}"), |v| format!("{v:?}"))
    }

    /// The states ridden from the powers (and recovery powers) of `x`;
    /// with branches, the balance by the model's step.
    fn corrected(&mut self, x: &[f64]) -> Option<Vec<f64>> {
        let trial = self.unpack(x);
        let point = if self.smooth { self.ridden(&trial.powers_w, trial.recovery_w) } else { self.consistent_point(&trial.powers_w) };
        Some(self.pack(&point.ok()?))
    }

    /// Interleaved by boundary: P_k, v_k, t_k, e_k, b_k, r_k.
    fn band_position(&self) -> Vec<usize> {
        let k = self.intervals;
        let mut key = vec![0; self.dimension()];
        for n in 0..=k {
            let mut vars = vec![Var::Time(n)];
            if n < k {
                vars.extend([Var::Power(n), Var::Speed(n)]);
            }
            if self.has_work {
                vars.push(Var::Work(n));
            }
            if self.limits.w_prime.is_some() {
                vars.push(Var::Balance(n));
            }
            if self.smooth && n < k {
                vars.push(Var::Recovery(n));
            }
            if self.limits.normalized_power_w.is_some() {
                vars.push(Var::Np(n));
            }
            for var in vars {
                if let Some(c) = self.col(var) {
                    let slot = match var {
                        Var::Power(_) => 0,
                        Var::Speed(_) => 1,
                        Var::Time(_) => 2,
                        Var::Work(_) => 3,
                        Var::Balance(_) => 4,
                        Var::Recovery(_) => 5,
                        Var::Np(_) => 6,
                    };
                    key[c] = 7 * n + slot;
                }
            }
        }
        let mut order: Vec<usize> = (0..key.len()).collect();
        order.sort_by_key(|&v| key[v]);
        let mut position = vec![0; key.len()];
        for (place, &v) in order.iter().enumerate() {
            position[v] = place;
        }
        position
    }

    fn hessian(&mut self, x: &[f64], multipliers: &[f64]) -> Triplets {
        self.exact_hessian(x, multipliers)
    }

    /// The last Hessian's interval blocks as they are, with each row's own
    /// curvature through its positive semidefinite part.
    fn partly_convex(&mut self, multipliers: &[f64]) -> Option<Triplets> {
        let blocks = self.blocks.clone();
        Some(self.with_rows_psd(blocks, multipliers))
    }

    /// The last Hessian's interval blocks with their eigenvalues lifted to a
    /// floor, a floor on the states, and each row's own curvature through
    /// its positive semidefinite part (a balance step's is indefinite in b,
    /// P and τ, a window's in P and t).
    fn stand_in(&mut self, multipliers: &[f64]) -> Triplets {
        let convex = self.stand_in.clone();
        self.with_rows_psd(convex, multipliers)
    }
}
