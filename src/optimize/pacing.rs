//! The pacing problem of SPEC §4 as an NLP in multiple-shooting form.
//!
//! Variables: the power of every cue interval and, at every cue boundary,
//! the speed, the elapsed time, the work done, with a CP/W′ pair the W′
//! balance, and with an NP limit the integral ∫ Pbar30⁴ dt. Each interval is ridden on its own by the [`Shooter`], which
//! gives its end speed and duration with exact derivatives; the boundary
//! states are tied together by equality rows. The objective is the finish
//! time t_K and every limit is a short row in a few neighbouring boundary
//! states — mean power is e_K − M·t_K ≤ 0, a 30 s window reads e and t at
//! its two ends — so the Jacobian and the Hessian are sparse and banded.

use super::np::interval_integral;
use super::qp::Triplets;
use super::sqp::{Derivatives, Nlp, Values};
use crate::request::Limits;
use crate::sim::metrics::WINDOW_S;
use crate::sim::{IntervalMap, Shooter, SimError, WPrime};

/// Power variables are in units of this many watts.
pub const POWER_SCALE_W: f64 = 100.0;
/// W′ balance variables are in kJ.
const BALANCE_SCALE_J: f64 = 1000.0;
/// Work variables are in units of this many joules (seconds at 300 W).
const WORK_SCALE_J: f64 = 300.0;
/// Smallest curvature kept in the positive-definite stand-in Hessian.
const MIN_CURVATURE: f64 = 1e-4;
/// Finite-difference steps for the second derivatives of an interval map.
const HESSIAN_STEP_MPS: f64 = 1e-5;
const HESSIAN_STEP_W: f64 = 1e-3;

/// Which limit or link a constraint row stands for, and where (interval or boundary index).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Row {
    /// Speed at boundary k + 1 is the end speed of interval k.
    Speed(usize),
    /// Time at boundary k + 1 is the time at k plus interval k's duration.
    Clock(usize),
    /// Work at boundary k + 1 is the work at k plus interval k's.
    Energy(usize),
    /// W′ balance at boundary k + 1 follows from interval k.
    Balance(usize),
    MeanPower,
    Work,
    MinPower(usize),
    MaxPower(usize),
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
    /// Interval k's power stays on the side of CP its W′ branch models.
    Branch(usize),
}

/// Which side of CP an interval's W′ balance is modelled on: the Skiba
/// model is linear above CP and exponential below, with a kink at CP that a
/// smooth SQP cannot cross. Each interval keeps one branch per SQP run, held
/// by a [`Row::Branch`] row; the driver flips the branch of an interval that
/// presses against CP and runs again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Branch {
    /// P ≥ CP: W′ falls linearly.
    Depletion,
    /// P ≤ CP: W′ recovers exponentially.
    Recovery,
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
}

/// One row's value and first and second partial derivatives in physical
/// units, before scaling.
#[derive(Debug, Default)]
struct RowTerms {
    value: f64,
    first: Vec<(Var, f64)>,
    second: Vec<(Var, Var, f64)>,
}

impl RowTerms {
    fn new(value: f64) -> Self {
        Self { value, ..Self::default() }
    }
    fn d(mut self, var: Var, partial: f64) -> Self {
        self.first.push((var, partial));
        self
    }
    fn dd(mut self, a: Var, b: Var, partial: f64) -> Self {
        self.second.push((a, b, partial));
        self
    }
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
    /// Each interval's W′ branch (empty without CP/W′).
    branches: Vec<Branch>,
    /// Multipliers to start the SQP from (a resumed or re-run solve).
    warm_multipliers: Option<Vec<f64>>,
    /// The stand-in Hessian's interval blocks and floors at the last
    /// [`Nlp::hessian`] (the rows' part is added only when
    /// [`Nlp::stand_in`] is asked for).
    stand_in: Triplets,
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
    pub np_j: Vec<f64>,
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
        Point { powers_w: p.to_vec(), speeds_mps: vec![10.0; p.len()], times_s, work_j, balances_j: Vec::new(), np_j: Vec::new() }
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
    pub fn new(shooter: &'a Shooter, start_speed_mps: f64, limits: Limits) -> Self {
        let k = shooter.interval_count();
        let has_work =
            limits.mean_power_w.is_some() || limits.work_j.is_some() || limits.peak_30s_w.is_some() || limits.normalized_power_w.is_some();
        let mut rows: Vec<Row> = (0..k.saturating_sub(1)).map(Row::Speed).collect();
        rows.extend((0..k).map(Row::Clock));
        if has_work {
            rows.extend((0..k).map(Row::Energy));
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
            rows.push(Row::Work);
        }
        rows.extend((0..k).map(Row::MinPower));
        if limits.max_power_w.is_some() {
            rows.extend((0..k).map(Row::MaxPower));
        }
        if limits.max_step_w.is_some() {
            rows.extend((1..k).flat_map(|i| [Row::StepUp(i), Row::StepDown(i)]));
        }
        if limits.w_prime.is_some() {
            rows.extend((1..=k).map(Row::BalanceFloor));
            rows.extend((0..k).map(Row::Branch));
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
            branches: Vec::new(),
            warm_multipliers: None,
            stand_in: Triplets::default(),
        }
    }

    /// What each constraint row stands for.
    pub fn rows(&self) -> &[Row] {
        &self.rows
    }

    /// Puts every interval on the W′ branch its power lies on.
    pub fn set_branches(&mut self, powers_w: &[f64]) {
        if let Some(wp) = self.limits.w_prime {
            self.branches = powers_w.iter().map(|&p| if p > wp.cp_w { Branch::Depletion } else { Branch::Recovery }).collect();
        }
    }

    /// The intervals held at CP by their W′ branch row that would be faster
    /// on the other side, at the SQP end point `x` with `constraints` and
    /// `multipliers`: branch rows within `active` of CP whose multiplier
    /// exceeds `floor` plus the kink's allowance.
    ///
    /// Across CP the balance step's slope in P jumps from −τ (depletion) to
    /// −τ·(W′ − b)/W′ (recovery), so the Lagrangian's slope in P_i jumps by
    /// τ·|z|·b/W′, z the balance row's multiplier. A branch row pressing by
    /// less than that marks a kink optimum (0 lies between the one-sided
    /// slopes): the interval stays at CP on either branch.
    pub fn pressing_branches(&self, x: &[f64], constraints: &[f64], multipliers: &[f64], active: f64, floor: f64) -> Vec<usize> {
        let Some(wp) = self.limits.w_prime else { return Vec::new() };
        let pt = self.unpack(x);
        let mut balance_multiplier = vec![0.0; self.intervals];
        for (r, row) in self.rows.iter().enumerate() {
            if let Row::Balance(i) = *row {
                balance_multiplier[i] = multipliers[r];
            }
        }
        self.rows
            .iter()
            .enumerate()
            .filter_map(|(r, row)| match *row {
                Row::Branch(i) if constraints[r] > -active => {
                    let tau = pt.times_s[i + 1] - pt.times_s[i];
                    let jump = tau * pt.balances_j[i].max(0.0) / wp.w_prime_j * POWER_SCALE_W / BALANCE_SCALE_J;
                    (multipliers[r] > floor + balance_multiplier[i].abs() * jump).then_some(i)
                }
                _ => None,
            })
            .collect()
    }

    /// Each interval's W′ branch (empty without CP/W′).
    pub fn branches(&self) -> &[Branch] {
        &self.branches
    }

    /// Puts the intervals on these W′ branches (from an earlier solve).
    pub fn restore_branches(&mut self, branches: &[Branch]) {
        self.branches = branches.to_vec();
        self.last = None;
    }

    /// The multipliers the next SQP run starts from instead of the default guess.
    pub fn warm_multipliers(&mut self, multipliers: Vec<f64>) {
        self.warm_multipliers = Some(multipliers);
    }

    /// Moves interval `i` to the other W′ branch.
    pub fn flip_branch(&mut self, i: usize) {
        self.branches[i] = match self.branches[i] {
            Branch::Depletion => Branch::Recovery,
            Branch::Recovery => Branch::Depletion,
        };
        self.last = None;
    }

    /// Column of a variable; `None` for the fixed start states (boundary 0).
    fn col(&self, var: Var) -> Option<usize> {
        let k = self.intervals;
        let work_base = 2 * k - 1 + k;
        let balance_base = work_base + if self.has_work { k } else { 0 };
        let np_base = balance_base + if self.limits.w_prime.is_some() { k } else { 0 };
        match var {
            Var::Power(i) => Some(i),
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
            Var::Power(_) => POWER_SCALE_W,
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
        if self.limits.normalized_power_w.is_some() {
            x.extend(point.np_j[1..].iter().map(|q| q / self.np_scale()));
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
        let balances_j = match &self.limits.w_prime {
            Some(wp) => {
                at += k;
                with_start(wp.w_prime_j, &x[at - k..at], BALANCE_SCALE_J)
            }
            None => Vec::new(),
        };
        let np_j = if self.limits.normalized_power_w.is_some() { with_start(0.0, &x[at..at + k], self.np_scale()) } else { Vec::new() };
        Point { powers_w: x[..k].iter().map(|p| p * POWER_SCALE_W).collect(), speeds_mps, times_s, work_j, balances_j, np_j }
    }

    /// The consistent point for `powers_w`: every state by riding the intervals in order.
    pub fn consistent_point(&self, powers_w: &[f64]) -> Result<Point, SimError> {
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
                balances_j.push(wp.step(balances_j[i], p, tau));
            }
        }
        let mut point = Point { powers_w: powers_w.to_vec(), speeds_mps, times_s, work_j, balances_j, np_j: Vec::new() };
        if self.limits.normalized_power_w.is_some() {
            let mut np_j = vec![0.0];
            for i in 0..k {
                np_j.push(np_j[i] + interval_integral(&point, i).value);
            }
            point.np_j = np_j;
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
            Row::Speed(_) | Row::Clock(_) => 1.0,
            Row::Energy(_) | Row::Work => WORK_SCALE_J,
            Row::Balance(_) | Row::BalanceFloor(_) => BALANCE_SCALE_J,
            Row::MeanPower => 1.0,
            Row::MinPower(_)
            | Row::MaxPower(_)
            | Row::StepUp(_)
            | Row::StepDown(_)
            | Row::PeakFrom(_)
            | Row::PeakTo(_)
            | Row::Branch(_) => POWER_SCALE_W,
        }
    }

    /// A row's terms at `point` given the interval maps.
    fn row_terms(&self, row: Row, pt: &Point, maps: &[IntervalMap]) -> RowTerms {
        use Var::{Balance, Power, Speed, Time, Work};
        let k = self.intervals;
        let l = &self.limits;
        match row {
            Row::Speed(i) => {
                let m = &maps[i];
                RowTerms::new(m.end_speed_mps - pt.speeds_mps[i + 1])
                    .d(Power(i), m.d_end_speed[1])
                    .d(Speed(i), m.d_end_speed[0])
                    .d(Speed(i + 1), -1.0)
            }
            Row::Clock(i) => {
                let m = &maps[i];
                RowTerms::new(pt.times_s[i] + m.duration_s - pt.times_s[i + 1])
                    .d(Time(i), 1.0)
                    .d(Time(i + 1), -1.0)
                    .d(Power(i), m.d_duration[1])
                    .d(Speed(i), m.d_duration[0])
            }
            Row::Energy(i) => {
                let (m, p) = (&maps[i], pt.powers_w[i]);
                RowTerms::new(pt.work_j[i] + p * m.duration_s - pt.work_j[i + 1])
                    .d(Work(i), 1.0)
                    .d(Work(i + 1), -1.0)
                    .d(Power(i), m.duration_s + p * m.d_duration[1])
                    .d(Speed(i), p * m.d_duration[0])
            }
            Row::Balance(i) => {
                let wp = l.w_prime.unwrap_or(WPrime { cp_w: 0.0, w_prime_j: 1.0 });
                let tau = pt.times_s[i + 1] - pt.times_s[i];
                let s = balance_step(&wp, pt.balances_j[i], pt.powers_w[i], tau, self.branches[i]);
                RowTerms::new(s.value - pt.balances_j[i + 1])
                    .d(Balance(i), s.d_balance)
                    .d(Balance(i + 1), -1.0)
                    .d(Power(i), s.d_power)
                    .d(Time(i + 1), s.d_tau)
                    .d(Time(i), -s.d_tau)
                    .dd(Power(i), Time(i + 1), s.d_tau_power)
                    .dd(Power(i), Time(i), -s.d_tau_power)
                    .dd(Balance(i), Power(i), s.d_balance_power)
                    .dd(Balance(i), Time(i + 1), s.d_balance_tau)
                    .dd(Balance(i), Time(i), -s.d_balance_tau)
                    .dd(Power(i), Power(i), s.d_power_power)
                    .dd(Time(i + 1), Time(i + 1), s.d_tau_tau)
                    .dd(Time(i), Time(i), s.d_tau_tau)
                    .dd(Time(i), Time(i + 1), -s.d_tau_tau)
            }
            Row::MeanPower => {
                let m = l.mean_power_w.unwrap_or(0.0);
                RowTerms::new((pt.work_j[k] - m * pt.times_s[k]) / m).d(Work(k), 1.0 / m).d(Time(k), -1.0)
            }
            Row::Work => RowTerms::new(pt.work_j[k] - l.work_j.unwrap_or(0.0)).d(Work(k), 1.0),
            Row::MinPower(i) => RowTerms::new(l.min_power_w - pt.powers_w[i]).d(Power(i), -1.0),
            Row::MaxPower(i) => RowTerms::new(pt.powers_w[i] - l.max_power_w.unwrap_or(0.0)).d(Power(i), 1.0),
            Row::StepUp(i) | Row::StepDown(i) => {
                let sign = if matches!(row, Row::StepUp(_)) { 1.0 } else { -1.0 };
                RowTerms::new(sign * (pt.powers_w[i] - pt.powers_w[i - 1]) - l.max_step_w.unwrap_or(0.0))
                    .d(Power(i), sign)
                    .d(Power(i - 1), -sign)
            }
            Row::BalanceFloor(n) => RowTerms::new(-pt.balances_j[n]).d(Balance(n), -1.0),
            Row::NpStep(i) => {
                let inc = interval_integral(pt, i);
                let mut terms = RowTerms::new(pt.np_j[i] + inc.value - pt.np_j[i + 1]).d(Var::Np(i), 1.0).d(Var::Np(i + 1), -1.0);
                terms.first.extend(inc.grad);
                // Ordered contributions to a symmetric Hessian: each off-diagonal pair comes twice.
                terms.second.extend(inc.hess.into_iter().map(|(a, b, v)| (a, b, if a == b { v } else { 0.5 * v })));
                terms
            }
            Row::Branch(i) => {
                let cp = l.w_prime.map_or(0.0, |wp| wp.cp_w);
                match self.branches[i] {
                    Branch::Depletion => RowTerms::new(cp - pt.powers_w[i]).d(Power(i), -1.0),
                    Branch::Recovery => RowTerms::new(pt.powers_w[i] - cp).d(Power(i), 1.0),
                }
            }
            Row::NormalizedPower => {
                let n4 = self.np_scale();
                RowTerms::new(pt.np_j[k] - n4 * pt.times_s[k]).d(Var::Np(k), 1.0).d(Time(k), -n4)
            }
            Row::PeakFrom(n) | Row::PeakTo(n) => {
                let limit = l.peak_30s_w.unwrap_or(0.0);
                let window = if matches!(row, Row::PeakFrom(_)) { window_from(pt, n) } else { window_to(pt, n) };
                match window {
                    Some(mut terms) => {
                        terms.value -= limit;
                        terms
                    }
                    // A window that does not fit in the ride: covered by the one at the finish.
                    None => RowTerms::new(-limit),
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
            if !(v.is_finite() && p.is_finite()) || p < 0.0 {
                return None;
            }
            maps.push(self.shooter.ride_interval(i, v, p).ok()?);
        }
        let mut constraints = Vec::with_capacity(self.rows.len());
        let mut jacobian = Triplets::default();
        let mut second = Vec::new();
        for (r, &row) in self.rows.iter().enumerate() {
            let terms = self.row_terms(row, &pt, &maps);
            let scale = self.row_scale(row);
            constraints.push(terms.value / scale);
            for (var, partial) in terms.first {
                if let Some(c) = self.col(var) {
                    jacobian.push(r, c, partial * self.unit(var) / scale);
                }
            }
            for (a, b, partial) in terms.second {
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

/// The W′ balance after one interval and its first and second partials in
/// the start balance b, the power P and the duration τ.
#[derive(Debug, Clone, Copy, Default)]
struct BalanceStep {
    value: f64,
    d_balance: f64,
    d_power: f64,
    d_tau: f64,
    d_tau_power: f64,
    d_balance_power: f64,
    d_balance_tau: f64,
    d_power_power: f64,
    d_tau_tau: f64,
}

/// The W′ balance after `tau` s at `p` W from `b0` on `branch` (SPEC §4:
/// linear depletion above CP, exact exponential recovery at or below it;
/// the two agree at CP).
fn balance_step(wp: &WPrime, b0: f64, p: f64, tau: f64, branch: Branch) -> BalanceStep {
    if branch == Branch::Depletion {
        BalanceStep {
            value: b0 - (p - wp.cp_w) * tau,
            d_balance: 1.0,
            d_power: -tau,
            d_tau: -(p - wp.cp_w),
            d_tau_power: -1.0,
            ..BalanceStep::default()
        }
    } else {
        let deficit = wp.w_prime_j - b0;
        let rate = (wp.cp_w - p) / wp.w_prime_j;
        let e = (-rate * tau).exp();
        BalanceStep {
            value: wp.w_prime_j - deficit * e,
            d_balance: e,
            d_power: -deficit * e * tau / wp.w_prime_j,
            d_tau: deficit * e * rate,
            d_tau_power: deficit / wp.w_prime_j * e * (rate * tau - 1.0),
            d_balance_power: e * tau / wp.w_prime_j,
            d_balance_tau: -rate * e,
            d_power_power: -deficit * e * (tau / wp.w_prime_j).powi(2),
            d_tau_tau: -deficit * rate * rate * e,
        }
    }
}

/// Mean power over [t_n, t_n + 30 s]: (e_j + P_j·(t_n + 30 − t_j) − e_n)/30
/// with j the interval the window ends in. `None` past the finish.
fn window_from(pt: &Point, n: usize) -> Option<RowTerms> {
    use Var::{Power, Time, Work};
    let k = pt.powers_w.len();
    let end = pt.times_s[n] + WINDOW_S;
    if end > pt.times_s[k] {
        return None;
    }
    let j = (pt.times_s.partition_point(|&t| t <= end) - 1).clamp(n, k - 1);
    let (pj, into) = (pt.powers_w[j], end - pt.times_s[j]);
    let value = (pt.work_j[j] + pj * into - pt.work_j[n]) / WINDOW_S;
    Some(
        RowTerms::new(value)
            .d(Work(j), 1.0 / WINDOW_S)
            .d(Work(n), -1.0 / WINDOW_S)
            .d(Power(j), into / WINDOW_S)
            .d(Time(n), pj / WINDOW_S)
            .d(Time(j), -pj / WINDOW_S)
            .dd(Power(j), Time(n), 1.0 / WINDOW_S)
            .dd(Power(j), Time(j), -1.0 / WINDOW_S),
    )
}

/// Mean power over [t_n − 30 s, t_n]: (e_n − e_i − P_i·(t_n − 30 − t_i))/30
/// with i the interval the window starts in. `None` before 30 s of riding.
fn window_to(pt: &Point, n: usize) -> Option<RowTerms> {
    use Var::{Power, Time, Work};
    let start = pt.times_s[n] - WINDOW_S;
    if start < 0.0 || n == 0 {
        return None;
    }
    let i = (pt.times_s.partition_point(|&t| t <= start) - 1).min(n - 1);
    let (pi, into) = (pt.powers_w[i], start - pt.times_s[i]);
    let value = (pt.work_j[n] - pt.work_j[i] - pi * into) / WINDOW_S;
    Some(
        RowTerms::new(value)
            .d(Work(n), 1.0 / WINDOW_S)
            .d(Work(i), -1.0 / WINDOW_S)
            .d(Power(i), -into / WINDOW_S)
            .d(Time(n), -pi / WINDOW_S)
            .d(Time(i), pi / WINDOW_S)
            .dd(Power(i), Time(n), -1.0 / WINDOW_S)
            .dd(Power(i), Time(i), 1.0 / WINDOW_S),
    )
}

/// Second derivatives [vv, vP, PP] of an interval's duration and end speed
/// in its start speed and power, and where they were taken.
#[derive(Debug, Clone, Copy)]
struct Curvature {
    speed_mps: f64,
    power_w: f64,
    tau: [f64; 3],
    end_speed: [f64; 3],
}

/// An interval's curvature is taken again once its start speed or power has
/// moved this far since it was last taken; closer, the old one serves.
const CURVATURE_REUSE_MPS: f64 = 1e-3;
const CURVATURE_REUSE_W: f64 = 0.05;

impl PacingNlp<'_> {
    /// Forward differences of the exact first derivatives of interval `i` at (v, P).
    fn map_curvature(&self, i: usize, v: f64, p: f64, base: &IntervalMap) -> Curvature {
        let by_power = self.shooter.ride_interval(i, v, p + HESSIAN_STEP_W).unwrap_or(*base);
        let by_speed = if i > 0 { self.shooter.ride_interval(i, v + HESSIAN_STEP_MPS, p).unwrap_or(*base) } else { *base };
        let second = |f: fn(&IntervalMap) -> [f64; 2]| {
            let (g, gp, gv) = (f(base), f(&by_power), f(&by_speed));
            let vv = (gv[0] - g[0]) / HESSIAN_STEP_MPS;
            let pp = (gp[1] - g[1]) / HESSIAN_STEP_W;
            let vp = if i > 0 { 0.5 * ((gp[0] - g[0]) / HESSIAN_STEP_W + (gv[1] - g[1]) / HESSIAN_STEP_MPS) } else { 0.0 };
            [vv, vp, pp]
        };
        Curvature { speed_mps: v, power_w: p, tau: second(|m| m.d_duration), end_speed: second(|m| m.d_end_speed) }
    }
}

impl Nlp for PacingNlp<'_> {
    fn dimension(&self) -> usize {
        let k = self.intervals;
        let optional = [self.has_work, self.limits.w_prime.is_some(), self.limits.normalized_power_w.is_some()];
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

    fn local_row(&self, row: usize) -> bool {
        !matches!(self.rows[row], Row::MeanPower | Row::Work | Row::NormalizedPower)
    }

    /// The states ridden from the powers of `x`.
    fn corrected(&mut self, x: &[f64]) -> Option<Vec<f64>> {
        let powers_w: Vec<f64> = x[..self.intervals].iter().map(|p| p * POWER_SCALE_W).collect();
        let point = self.consistent_point(&powers_w).ok()?;
        Some(self.pack(&point))
    }

    /// Interleaved by boundary: P_k, v_k, t_k, e_k, b_k.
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
                        Var::Np(_) => 5,
                    };
                    key[c] = 6 * n + slot;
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

    /// The exact Hessian of the Lagrangian: per interval, the second
    /// derivatives of end speed and duration (forward differences of the
    /// exact first derivatives) weighted by the multipliers of the Speed,
    /// Clock and Energy rows, plus the rows' explicit bilinear terms.
    fn hessian(&mut self, x: &[f64], multipliers: &[f64]) -> Triplets {
        let k = self.intervals;
        let pt = self.unpack(x);
        let (mut z_speed, mut z_clock, mut z_energy) = (vec![0.0; k], vec![0.0; k], vec![0.0; k]);
        for (r, row) in self.rows.iter().enumerate() {
            match *row {
                Row::Speed(i) => z_speed[i] = multipliers[r],
                Row::Clock(i) => z_clock[i] = multipliers[r],
                Row::Energy(i) => z_energy[i] = multipliers[r] / WORK_SCALE_J,
                _ => {}
            }
        }
        let (mut exact, mut convex) = (Triplets::default(), Triplets::default());
        for &(r, a, b, v) in &self.second {
            // Each partial is one entry of the symmetric Hessian, kept in the upper triangle.
            exact.push(a.min(b), a.max(b), multipliers[r] * v);
        }
        for i in 0..k {
            let (v, p) = (pt.speeds_mps[i], pt.powers_w[i]);
            let base = self.maps[i];
            let (tau2, speed2) = match self.curvature[i] {
                Some(c) if (c.speed_mps - v).abs() < CURVATURE_REUSE_MPS && (c.power_w - p).abs() < CURVATURE_REUSE_W => {
                    (c.tau, c.end_speed)
                }
                _ => {
                    let c = self.map_curvature(i, v, p, &base);
                    self.curvature[i] = Some(c);
                    (c.tau, c.end_speed)
                }
            };
            // Weight on ∇²τ: Clock plus Energy (P·τ); Energy adds P–τ cross terms.
            let w_tau = z_clock[i] + z_energy[i] * p;
            let mut block = [0.0; 3];
            for (n, b) in block.iter_mut().enumerate() {
                *b = w_tau * tau2[n] + z_speed[i] * speed2[n];
            }
            block[1] += z_energy[i] * base.d_duration[0];
            block[2] += 2.0 * z_energy[i] * base.d_duration[1];
            let (vv, vp, pp) = (block[0], block[1] * POWER_SCALE_W, block[2] * POWER_SCALE_W * POWER_SCALE_W);
            let pc = i;
            let Some(vc) = self.col(Var::Speed(i)) else {
                exact.push(pc, pc, pp);
                convex.push(pc, pc, pp.max(MIN_CURVATURE));
                continue;
            };
            let [a, b, c] = lift_eigenvalues(vv, vp, pp, MIN_CURVATURE);
            for (h, [a, b, c]) in [(&mut exact, [vv, vp, pp]), (&mut convex, [a, b, c])] {
                h.push(pc.min(vc), pc.max(vc), b);
                h.push(pc, pc, c);
                h.push(vc, vc, a);
            }
        }
        // The time, work and balance states enter only linearly or bilinearly:
        // a small floor keeps the stand-in definite.
        for c in 2 * k - 1..self.dimension() {
            convex.push(c, c, MIN_CURVATURE);
        }
        self.stand_in = convex;
        exact
    }

    /// The last Hessian's interval blocks with their eigenvalues lifted to a
    /// floor, a floor on the states, and each row's own curvature through
    /// its positive semidefinite part (a balance step's is indefinite in b,
    /// P and τ, a window's in P and t).
    fn stand_in(&mut self, multipliers: &[f64]) -> Triplets {
        let mut convex = self.stand_in.clone();
        for group in self.second.chunk_by(|x, y| x.0 == y.0) {
            let mut cols: Vec<usize> = group.iter().flat_map(|&(_, a, b, _)| [a, b]).collect();
            cols.sort_unstable();
            cols.dedup();
            let n = cols.len();
            let at = |c: usize| cols.partition_point(|&x| x < c);
            let mut block = vec![0.0; n * n];
            for &(r, a, b, v) in group {
                let (i, j) = (at(a), at(b));
                block[i * n + j] += multipliers[r] * v;
                if i != j {
                    block[j * n + i] += multipliers[r] * v;
                }
            }
            let psd = super::convexify::psd_part(&block, n);
            for i in 0..n {
                for j in i..n {
                    convex.push(cols[i].min(cols[j]), cols[i].max(cols[j]), psd[i * n + j]);
                }
            }
        }
        convex
    }
}

/// The symmetric 2×2 [[a, b], [b, c]] with its eigenvalues below `floor`
/// raised to it (eigenvectors kept).
fn lift_eigenvalues(a: f64, b: f64, c: f64, floor: f64) -> [f64; 3] {
    let mean = 0.5 * (a + c);
    let radius = (0.25 * (a - c).powi(2) + b * b).sqrt();
    let (lo, hi) = (mean - radius, mean + radius);
    if lo >= floor {
        return [a, b, c];
    }
    if radius < 1e-300 {
        return [floor.max(a), 0.0, floor.max(c)];
    }
    // Eigenvector of hi: (b, hi − a) or (hi − c, b).
    let (ex, ey) = if (hi - a).abs() + b.abs() > (hi - c).abs() + b.abs() { (b, hi - a) } else { (hi - c, b) };
    let norm = (ex * ex + ey * ey).sqrt();
    let (ux, uy) = (ex / norm, ey / norm);
    let (l1, l2) = (hi.max(floor), lo.max(floor));
    // l1·u uᵀ + l2·(I − u uᵀ).
    [l2 + (l1 - l2) * ux * ux, (l1 - l2) * ux * uy, l2 + (l1 - l2) * uy * uy]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lifting_keeps_definite_blocks_and_fixes_indefinite_ones() {
        assert_eq!(lift_eigenvalues(2.0, 0.5, 1.0, 1e-3), [2.0, 0.5, 1.0]);
        let [a, b, c] = lift_eigenvalues(1.0, 2.0, 1.0, 0.1);
        // Eigenvalues of the original: 3 and −1 → 3 and 0.1.
        let (mean, radius) = (0.5 * (a + c), (0.25 * (a - c).powi(2) + b * b).sqrt());
        assert!((mean + radius - 3.0).abs() < 1e-12 && (mean - radius - 0.1).abs() < 1e-12);
    }

    fn point(tau: &[f64], p: &[f64]) -> Point {
        Point::of_trace(tau, p)
    }

    /// Window means agree with the brute-force mean of the trace, and their
    /// first partials with central differences in the boundary states.
    #[test]
    fn windows_read_the_trace_and_have_the_right_partials() {
        let tau = [7.0, 9.0, 6.0, 8.5, 12.0, 5.0];
        let p = [300.0, 250.0, 400.0, 200.0, 350.0, 280.0];
        let pt = point(&tau, &p);
        let work_at = |t: f64| {
            let i = (pt.times_s.partition_point(|&x| x <= t) - 1).min(p.len() - 1);
            pt.work_j[i] + p[i] * (t - pt.times_s[i])
        };
        for n in 0..=6 {
            if let Some(w) = window_from(&pt, n) {
                let t = pt.times_s[n];
                assert!((w.value - (work_at(t + 30.0) - work_at(t)) / 30.0).abs() < 1e-9, "from {n}");
            }
            if let Some(w) = window_to(&pt, n) {
                let t = pt.times_s[n];
                assert!((w.value - (work_at(t) - work_at(t - 30.0)) / 30.0).abs() < 1e-9, "to {n}");
            }
        }
        let h = 1e-6;
        for (from, n) in [(true, 0), (true, 1), (true, 2), (false, 5), (false, 6), (false, 4)] {
            let eval = |pt: &Point| if from { window_from(pt, n) } else { window_to(pt, n) }.expect("window").value;
            for (var, partial) in if from { window_from(&pt, n) } else { window_to(&pt, n) }.expect("window").first {
                let nudge = |d: f64| eval(&pt.nudged(var, d));
                let fd = (nudge(h) - nudge(-h)) / (2.0 * h);
                assert!((fd - partial).abs() < 1e-5, "window {from}/{n} {var:?}: {partial} vs {fd}");
            }
        }
    }

    /// An interval at CP with W′ left is a kink optimum while its branch row
    /// presses by less than τ·|z|·b/W′ — and wants across beyond that; with
    /// W′ empty any push counts.
    #[test]
    fn a_branch_row_presses_only_beyond_the_kink() {
        use crate::course::{Course, SegmentSpec};
        use crate::physics::{Rider, Wind};
        use crate::sim::SimOptions;
        let seg = SegmentSpec { length_m: 240.0, grade: 0.0, heading_deg: Some(0.0), crr: None, corner_radius_m: None };
        let course = Course::from_segments(&[seg]).expect("course");
        let rider = Rider::with_defaults(75.0, 0.26);
        let env = crate::physics::Environment { air_density_kg_m3: 1.2, wind: Wind::constant(0.0, 0.0) };
        let shooter = Shooter::new(&course, &rider, &env, &[80.0, 160.0], &SimOptions::with_start_speed(10.0));
        let wp = WPrime { cp_w: 280.0, w_prime_j: 20_000.0 };
        let limits = Limits {
            mean_power_w: None,
            work_j: None,
            normalized_power_w: None,
            max_power_w: None,
            min_power_w: 0.0,
            peak_30s_w: None,
            w_prime: Some(wp),
            max_step_w: None,
        };
        let mut nlp = PacingNlp::new(&shooter, 10.0, limits);
        let z = 0.8;
        // The first interval is ridden at `first_w`, the second holds CP on the
        // depletion side with its branch row pressing by `mu`: which intervals
        // want across, and the kink's allowance for the second.
        let mut pressing = |first_w: f64, mu: f64| {
            let powers = [first_w, 280.0, 280.0];
            nlp.set_branches(&powers);
            let point = nlp.consistent_point(&powers).expect("ride");
            let x = nlp.pack(&point);
            let (values, _) = nlp.evaluate(&x).expect("values");
            let (b1, tau1) = (point.balances_j[1], point.times_s[2] - point.times_s[1]);
            let jump = z * tau1 * b1.max(0.0) / wp.w_prime_j * POWER_SCALE_W / BALANCE_SCALE_J;
            let row = |wanted: Row| nlp.rows().iter().position(|r| *r == wanted).expect("row");
            let mut multipliers = vec![0.0; nlp.rows().len()];
            multipliers[row(Row::Balance(1))] = -z;
            multipliers[row(Row::Branch(1))] = mu;
            (nlp.pressing_branches(&x, &values.constraints, &multipliers, 1e-6, 1e-6), jump, b1)
        };
        // W′ left: a kink, pressed below and beyond its allowance.
        let (_, jump, b1) = pressing(1_500.0, 0.0);
        assert!(b1 > 1_000.0 && b1 < 19_000.0 && jump > 1e-3, "{b1} J, {jump}");
        assert!(pressing(1_500.0, 0.9 * jump).0.is_empty(), "a kink optimum was flipped");
        assert_eq!(pressing(1_500.0, 1.1 * jump).0, vec![1]);
        // W′ all but spent (the first power found by a few fixed-point
        // steps): the branches agree to first order, any push counts.
        let mut first_w = 1_500.0;
        for _ in 0..20 {
            let (_, _, b1) = pressing(first_w, 0.0);
            first_w += b1 / 6.0;
        }
        let (_, jump, b1) = pressing(first_w, 0.0);
        assert!(b1.abs() < 1.0 && jump < 1e-4, "{b1} J, {jump}");
        assert_eq!(pressing(first_w, 1e-3).0, vec![1]);
    }

    #[test]
    fn balance_partials_match_finite_differences() {
        let wp = WPrime { cp_w: 280.0, w_prime_j: 18_000.0 };
        let h = 1e-6;
        for &(b0, p, tau) in &[(15_000.0, 350.0, 8.0), (9_000.0, 200.0, 12.0)] {
            let branch = if p > wp.cp_w { Branch::Depletion } else { Branch::Recovery };
            let s = balance_step(&wp, b0, p, tau, branch);
            let f = |b0: f64, p: f64, tau: f64| balance_step(&wp, b0, p, tau, branch).value;
            assert!((s.d_balance - (f(b0 + h, p, tau) - f(b0 - h, p, tau)) / (2.0 * h)).abs() < 1e-5);
            assert!((s.d_power - (f(b0, p + h, tau) - f(b0, p - h, tau)) / (2.0 * h)).abs() < 1e-4);
            assert!((s.d_tau - (f(b0, p, tau + h) - f(b0, p, tau - h)) / (2.0 * h)).abs() < 1e-4);
            let cross = (balance_step(&wp, b0, p + h, tau, branch).d_tau - balance_step(&wp, b0, p - h, tau, branch).d_tau) / (2.0 * h);
            assert!((s.d_tau_power - cross).abs() < 1e-5, "{} vs {cross}", s.d_tau_power);
            let at = |b0: f64, p: f64, tau: f64| balance_step(&wp, b0, p, tau, branch);
            let checks = [
                (s.d_balance_power, (at(b0, p + h, tau).d_balance - at(b0, p - h, tau).d_balance) / (2.0 * h)),
                (s.d_balance_tau, (at(b0, p, tau + h).d_balance - at(b0, p, tau - h).d_balance) / (2.0 * h)),
                (s.d_power_power, (at(b0, p + h, tau).d_power - at(b0, p - h, tau).d_power) / (2.0 * h)),
                (s.d_tau_tau, (at(b0, p, tau + h).d_tau - at(b0, p, tau - h).d_tau) / (2.0 * h)),
            ];
            for (exact, fd) in checks {
                assert!((exact - fd).abs() < 1e-6 * (1.0 + fd.abs()), "{exact} vs {fd}");
            }
        }
    }
}
