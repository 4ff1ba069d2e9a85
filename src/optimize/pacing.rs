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

use super::np::interval_integral;
use super::qp::Triplets;
use super::sqp::{Derivatives, Nlp, Values};
use crate::problem::Limits;
use crate::sim::metrics::WINDOW_S;
use crate::sim::{IntervalMap, Shooter, SimError, WPrime};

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
/// Smallest curvature kept in the positive-definite stand-in Hessian.
const MIN_CURVATURE: f64 = 1e-4;
/// Smallest move of a settling start speed (m/s): a plan ridden from a
/// start this far off its fixed point moves its finish by ~10⁻⁹ s and a
/// binding W′ floor by ~10⁻⁷ J.
const SETTLE_STEP_MPS: f64 = 1e-8;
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

/// How the NLP models the Skiba step's kink at CP.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kink {
    /// Each interval on one side of CP, its [`Branch`], held there by a
    /// [`Row::Branch`] row; the driver flips branches between SQP runs. No
    /// extra variables, and the reduced Hessian stays definite, but an
    /// optimum that trades W′ between intervals at CP can be out of reach.
    Branches,
    /// A recovery power per interval ([`Var::Recovery`]): smooth and exact
    /// across CP, at the price of variables whose free directions make the
    /// SQP's model indefinite far from an optimum.
    Smooth,
}

/// Which side of CP an interval's W′ balance is modelled on with
/// [`Kink::Branches`]: the Skiba model is linear above CP and exponential
/// below. Each interval keeps one branch per SQP run, held by a
/// [`Row::Branch`] row; the driver flips the branch of an interval that
/// presses against CP and runs again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Branch {
    /// P ≥ CP: W′ falls linearly (recovery power 0).
    Depletion,
    /// P ≤ CP: W′ recovers exponentially (recovery power CP − P).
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
    /// Interval k's recovery power r ≥ max(0, CP − P) ([`Kink::Smooth`];
    /// with branches r is 0 or CP − P by the branch), in the smooth form
    /// of the Skiba step (see [`balance_step`]): W′ recovers at the rate of
    /// r and falls at the rate of P − CP + r. With r = max(0, CP − P) that is
    /// the model's step; any larger r only lowers the balance, so the
    /// constraint set in the powers is exactly the model's, without its kink.
    Recovery(usize),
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

    /// How this NLP models the W′ kink.
    pub fn kink(&self) -> Kink {
        if self.smooth { Kink::Smooth } else { Kink::Branches }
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
    /// exceeds `floor` plus the kink's allowance. Each comes as (interval,
    /// its branch row).
    ///
    /// Across CP the balance step's slope in P jumps from −τ (depletion) to
    /// −τ·(W′ − b)/W′ (recovery), so the Lagrangian's slope in P_i jumps by
    /// τ·|z|·b/W′, z the balance row's multiplier. A branch row pressing by
    /// less than that marks a kink optimum (0 lies between the one-sided
    /// slopes): the interval stays at CP on either branch.
    pub fn pressing_branches(&self, x: &[f64], constraints: &[f64], multipliers: &[f64], active: f64, floor: f64) -> Vec<(usize, usize)> {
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
                    (multipliers[r] > floor + balance_multiplier[i].abs() * jump).then_some((i, r))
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

    /// Where the 30 s windows at boundary n end and start: the interval the
    /// window from n ends in, and the one the window to n starts in (0 at n = 0).
    fn window_layout(pt: &Point, n: usize) -> (usize, usize) {
        (window_end_interval(pt, n), if n == 0 { 0 } else { window_start_interval(pt, n) })
    }

    /// Fixes, for the SQP runs to come, the interval each 30 s window's far
    /// end is read in, to where it lies at `x`; whether that changed it. A
    /// window's mean is continuous as its end crosses a cue boundary but its
    /// slope in the times jumps there (from one interval's power to the
    /// next's), and an optimum puts window ends on boundaries: with the
    /// layout fixed every row is smooth, and the driver runs again from an
    /// answer whose windows have moved into other intervals. At an answer
    /// whose layout holds, the rows are the windows' exact means.
    pub fn relayout(&mut self, x: &[f64]) -> bool {
        if self.limits.peak_30s_w.is_none() || self.windows_free {
            return false;
        }
        let pt = self.unpack(x);
        let layout: Vec<(usize, usize)> = (0..=self.intervals).map(|n| Self::window_layout(&pt, n)).collect();
        let changed = layout != self.layout;
        self.layout = layout;
        self.last = None;
        changed
    }

    /// From now on reads every 30 s window where it lies at each point: the
    /// exact rows, kinks and all, for a driver whose layouts keep moving
    /// (windows that end on cue boundaries at the answer).
    pub fn free_windows(&mut self) {
        self.windows_free = true;
        self.layout.clear();
        self.last = None;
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
    fn row_terms(&self, row: Row, pt: &Point, maps: &[IntervalMap]) -> RowTerms {
        use Var::{Balance, Power, Recovery, Speed, Time, Work};
        let k = self.intervals;
        let l = &self.limits;
        match row {
            Row::SpeedFloor(i) => {
                let m = &maps[i];
                RowTerms::new(self.speed_floors_mps[i] - m.lowest_speed_mps)
                    .d(Power(i), -m.d_lowest_speed[1])
                    .d(Speed(i), -m.d_lowest_speed[0])
            }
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
            Row::WorkLink(i) => {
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
                let mut s = balance_step(&wp, pt.balances_j[i], pt.powers_w[i], pt.recovery_w[i], tau);
                if self.branches.get(i) == Some(&Branch::Recovery) {
                    s = s.with_recovery_tied_to_power();
                }
                RowTerms::new(s.value - pt.balances_j[i + 1])
                    .d(Balance(i), s.d_balance)
                    .d(Balance(i + 1), -1.0)
                    .d(Power(i), s.d_power)
                    .d(Recovery(i), s.d_recovery)
                    .d(Time(i + 1), s.d_tau)
                    .d(Time(i), -s.d_tau)
                    .dd(Power(i), Time(i + 1), s.d_power_tau)
                    .dd(Power(i), Time(i), -s.d_power_tau)
                    .dd(Balance(i), Power(i), s.d_balance_power)
                    .dd(Power(i), Power(i), s.d_power_power)
                    .dd(Balance(i), Recovery(i), s.d_balance_recovery)
                    .dd(Balance(i), Time(i + 1), s.d_balance_tau)
                    .dd(Balance(i), Time(i), -s.d_balance_tau)
                    .dd(Recovery(i), Recovery(i), s.d_recovery_recovery)
                    .dd(Recovery(i), Time(i + 1), s.d_recovery_tau)
                    .dd(Recovery(i), Time(i), -s.d_recovery_tau)
                    .dd(Time(i + 1), Time(i + 1), s.d_tau_tau)
                    .dd(Time(i), Time(i), s.d_tau_tau)
                    .dd(Time(i), Time(i + 1), -s.d_tau_tau)
            }
            Row::MeanPower => {
                let m = l.mean_power_w.unwrap_or(0.0);
                RowTerms::new((pt.work_j[k] - m * pt.times_s[k]) / m).d(Work(k), 1.0 / m).d(Time(k), -1.0)
            }
            Row::WorkLimit => RowTerms::new(pt.work_j[k] - l.work_j.unwrap_or(0.0)).d(Work(k), 1.0),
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
                let mut terms =
                    RowTerms::new(pt.np_integral_w4s[i] + inc.value - pt.np_integral_w4s[i + 1]).d(Var::Np(i), 1.0).d(Var::Np(i + 1), -1.0);
                terms.first.extend(inc.grad);
                // Ordered contributions to a symmetric Hessian: each off-diagonal pair comes twice.
                terms.second.extend(inc.hess.into_iter().map(|(a, b, v)| (a, b, if a == b { v } else { 0.5 * v })));
                terms
            }
            Row::RecoveryFloor(i) => RowTerms::new(-pt.recovery_w[i]).d(Recovery(i), -1.0),
            Row::Branch(i) => {
                let cp = l.w_prime.map_or(0.0, |wp| wp.cp_w);
                match self.branches[i] {
                    Branch::Depletion => RowTerms::new(cp - pt.powers_w[i]).d(Power(i), -1.0),
                    Branch::Recovery => RowTerms::new(pt.powers_w[i] - cp).d(Power(i), 1.0),
                }
            }
            Row::RecoveryCover(i) => {
                let cp = l.w_prime.map_or(0.0, |wp| wp.cp_w);
                RowTerms::new(cp - pt.powers_w[i] - pt.recovery_w[i]).d(Power(i), -1.0).d(Recovery(i), -1.0)
            }
            Row::NormalizedPower => {
                let n4 = self.np_scale();
                RowTerms::new(pt.np_integral_w4s[k] - n4 * pt.times_s[k]).d(Var::Np(k), 1.0).d(Time(k), -n4)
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
/// the start balance b, the power P, the recovery power r and the duration τ.
#[derive(Debug, Clone, Copy, Default)]
struct BalanceStep {
    value: f64,
    d_balance: f64,
    d_power: f64,
    d_recovery: f64,
    d_tau: f64,
    d_power_tau: f64,
    d_balance_power: f64,
    d_power_power: f64,
    d_balance_recovery: f64,
    d_balance_tau: f64,
    d_recovery_recovery: f64,
    d_recovery_tau: f64,
    d_tau_tau: f64,
}

/// The W′ balance after `tau` s at `p` W from `b0`, recovering at the rate
/// of `r` W and depleting at that of P − CP + r: first the exact
/// exponential recovery W′ − (W′ − b)·exp(−r·τ/W′), then the linear drop
/// (P − CP + r)·τ. With r = max(0, CP − P) this is the model's step on either
/// side of CP; for b ≥ 0 every larger r gives less (exp(−x) ≥ 1 − x), and
/// the step grows with b, so over a ride this balance never exceeds the
/// the model's — a plan feasible here is feasible there, and the model's own
/// balance is this one at r = max(0, CP − P). Smooth in all four.
fn balance_step(wp: &WPrime, b0: f64, p: f64, r: f64, tau: f64) -> BalanceStep {
    let w = wp.w_prime_j;
    let deficit = w - b0;
    let e = (-r * tau / w).exp();
    let drop = p - wp.cp_w + r;
    let de = deficit * e;
    BalanceStep {
        value: w - de - drop * tau,
        d_balance: e,
        d_power: -tau,
        d_recovery: de * tau / w - tau,
        d_tau: de * r / w - drop,
        d_power_tau: -1.0,
        d_balance_power: 0.0,
        d_power_power: 0.0,
        d_balance_recovery: -e * tau / w,
        d_balance_tau: -e * r / w,
        d_recovery_recovery: -de * (tau / w).powi(2),
        d_recovery_tau: de / w * (1.0 - r * tau / w) - 1.0,
        d_tau_tau: -de * (r / w).powi(2),
    }
}

impl BalanceStep {
    /// The same step with r = CP − P (a [`Branch::Recovery`] interval): the
    /// partials in r folded into those in P by the chain rule, and zeroed.
    fn with_recovery_tied_to_power(self) -> Self {
        BalanceStep {
            d_power: self.d_power - self.d_recovery,
            d_recovery: 0.0,
            d_power_tau: self.d_power_tau - self.d_recovery_tau,
            d_recovery_tau: 0.0,
            d_balance_power: -self.d_balance_recovery,
            d_balance_recovery: 0.0,
            d_power_power: self.d_recovery_recovery,
            d_recovery_recovery: 0.0,
            ..self
        }
    }
}

/// The interval the 30 s window from boundary n ends in.
fn window_end_interval(pt: &Point, n: usize) -> usize {
    let k = pt.powers_w.len();
    (pt.times_s.partition_point(|&t| t <= pt.times_s[n] + WINDOW_S) - 1).max(n).min(k - 1)
}

/// The interval the 30 s window to boundary n (≥ 1) starts in.
fn window_start_interval(pt: &Point, n: usize) -> usize {
    (pt.times_s.partition_point(|&t| t <= pt.times_s[n] - WINDOW_S).max(1) - 1).min(n - 1)
}

/// Mean power over [t_n, t_n + 30 s] as [`window_from_in`] reads it in the
/// interval the window ends in now.
#[cfg(test)]
fn window_from(pt: &Point, n: usize) -> Option<RowTerms> {
    window_from_in(pt, n, window_end_interval(pt, n))
}

/// Mean power over [t_n, t_n + 30 s]: (e_j + P_j·(t_n + 30 − t_j) − e_n)/30,
/// read in interval j (exact when the window ends there, and smooth in the
/// states for a fixed j: see [`PacingNlp::relayout`]). `None` past the finish.
fn window_from_in(pt: &Point, n: usize, j: usize) -> Option<RowTerms> {
    use Var::{Power, Time, Work};
    let k = pt.powers_w.len();
    let end = pt.times_s[n] + WINDOW_S;
    if end > pt.times_s[k] {
        return None;
    }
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

/// Mean power over [t_n − 30 s, t_n] as [`window_to_in`] reads it in the
/// interval the window starts in now.
#[cfg(test)]
fn window_to(pt: &Point, n: usize) -> Option<RowTerms> {
    if n == 0 {
        return None;
    }
    window_to_in(pt, n, window_start_interval(pt, n))
}

/// Mean power over [t_n − 30 s, t_n]: (e_n − e_i − P_i·(t_n − 30 − t_i))/30,
/// read in interval i (as [`window_from_in`]). `None` before 30 s of riding.
fn window_to_in(pt: &Point, n: usize, i: usize) -> Option<RowTerms> {
    use Var::{Power, Time, Work};
    let start = pt.times_s[n] - WINDOW_S;
    if start < 0.0 || n == 0 {
        return None;
    }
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
    lowest_speed: [f64; 3],
}

/// An interval's curvature is taken again once its start speed or power has
/// moved this far since it was last taken; closer, the old one serves.
const CURVATURE_REUSE_MPS: f64 = 1e-3;
const CURVATURE_REUSE_W: f64 = 0.05;

impl PacingNlp<'_> {
    /// Forward differences of the exact first derivatives of interval `i` at (v, P).
    fn map_curvature(&self, i: usize, v: f64, p: f64, base: &IntervalMap) -> Curvature {
        let by_power = self.shooter.ride_interval(i, v, p + HESSIAN_STEP_W).unwrap_or(*base);
        // A start speed at the braking envelope is differenced from below:
        // above it the start is capped, and the map flat in it.
        let hv = if v + HESSIAN_STEP_MPS > self.shooter.start_cap_mps(i) { -HESSIAN_STEP_MPS } else { HESSIAN_STEP_MPS };
        let by_speed = if i > 0 { self.shooter.ride_interval(i, v + hv, p).unwrap_or(*base) } else { *base };
        let second = |f: fn(&IntervalMap) -> [f64; 2]| {
            let (g, gp, gv) = (f(base), f(&by_power), f(&by_speed));
            let vv = (gv[0] - g[0]) / hv;
            let pp = (gp[1] - g[1]) / HESSIAN_STEP_W;
            let vp = if i > 0 { 0.5 * ((gp[0] - g[0]) / HESSIAN_STEP_W + (gv[1] - g[1]) / hv) } else { 0.0 };
            [vv, vp, pp]
        };
        Curvature {
            speed_mps: v,
            power_w: p,
            tau: second(|m| m.d_duration),
            end_speed: second(|m| m.d_end_speed),
            lowest_speed: second(|m| m.d_lowest_speed),
        }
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

    /// The exact Hessian of the Lagrangian: per interval, the second
    /// derivatives of end speed and duration (forward differences of the
    /// exact first derivatives) weighted by the multipliers of the Speed,
    /// Clock and work-link rows, plus the rows' explicit bilinear terms.
    fn hessian(&mut self, x: &[f64], multipliers: &[f64]) -> Triplets {
        let k = self.intervals;
        let pt = self.unpack(x);
        let (mut z_speed, mut z_clock, mut z_energy, mut z_floor) = (vec![0.0; k], vec![0.0; k], vec![0.0; k], vec![0.0; k]);
        for (r, row) in self.rows.iter().enumerate() {
            match *row {
                Row::Speed(i) => z_speed[i] = multipliers[r],
                Row::SpeedFloor(i) => z_floor[i] = multipliers[r],
                Row::Clock(i) => z_clock[i] = multipliers[r],
                Row::WorkLink(i) => z_energy[i] = multipliers[r] / WORK_SCALE_J,
                _ => {}
            }
        }
        let (mut blocks, mut convex) = (Triplets::default(), Triplets::default());
        for i in 0..k {
            let (v, p) = (pt.speeds_mps[i], pt.powers_w[i]);
            let base = self.maps[i];
            let c = match self.curvature[i] {
                Some(c) if (c.speed_mps - v).abs() < CURVATURE_REUSE_MPS && (c.power_w - p).abs() < CURVATURE_REUSE_W => c,
                _ => {
                    let c = self.map_curvature(i, v, p, &base);
                    self.curvature[i] = Some(c);
                    c
                }
            };
            // Weight on ∇²τ: Clock plus WorkLink (P·τ); WorkLink adds P–τ cross terms.
            let w_tau = z_clock[i] + z_energy[i] * p;
            let mut block = [0.0; 3];
            for (n, b) in block.iter_mut().enumerate() {
                *b = w_tau * c.tau[n] + z_speed[i] * c.end_speed[n] - z_floor[i] * c.lowest_speed[n];
            }
            block[1] += z_energy[i] * base.d_duration[0];
            block[2] += 2.0 * z_energy[i] * base.d_duration[1];
            let (vv, vp, pp) = (block[0], block[1] * POWER_SCALE_W, block[2] * POWER_SCALE_W * POWER_SCALE_W);
            let pc = i;
            let Some(vc) = self.col(Var::Speed(i)) else {
                blocks.push(pc, pc, pp);
                convex.push(pc, pc, pp.max(MIN_CURVATURE));
                continue;
            };
            let [a, b, c] = lift_eigenvalues(vv, vp, pp, MIN_CURVATURE);
            for (h, [a, b, c]) in [(&mut blocks, [vv, vp, pp]), (&mut convex, [a, b, c])] {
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
        // A recovery power whose balance no floor downstream presses on is
        // free along r (P fixed): the same floor in the model itself damps
        // that drift (a proximal term; it leaves the NLP's answer alone).
        if self.smooth {
            for i in 0..k {
                if let Some(c) = self.col(Var::Recovery(i)) {
                    blocks.push(c, c, MIN_CURVATURE);
                }
            }
        }
        let mut exact = Triplets::default();
        for &(r, a, b, v) in &self.second {
            // Each partial is one entry of the symmetric Hessian, kept in the upper triangle.
            exact.push(a.min(b), a.max(b), multipliers[r] * v);
        }
        for (r, c, v) in blocks.entries() {
            exact.push(r, c, v);
        }
        self.stand_in = convex;
        self.blocks = blocks;
        self.rows_psd = None;
        exact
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

impl PacingNlp<'_> {
    /// `base` plus the positive semidefinite part of each row's own
    /// curvature under `multipliers` (those of the last Hessian), taken
    /// once per Hessian.
    fn with_rows_psd(&mut self, mut base: Triplets, multipliers: &[f64]) -> Triplets {
        let second = &self.second;
        let psd = self
            .rows_psd
            .get_or_insert_with(|| second.chunk_by(|x, y| x.0 == y.0).flat_map(|group| psd_block(group, multipliers)).collect());
        for (a, b, v) in psd.entries() {
            base.push(a, b, v);
        }
        base
    }
}

/// The positive semidefinite part of one row's curvature (its explicit
/// second partials `group`, weighted by the row's multiplier), as
/// upper-triangle entries.
fn psd_block(group: &[(usize, usize, usize, f64)], multipliers: &[f64]) -> Vec<(usize, usize, f64)> {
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
    let mut entries = Vec::with_capacity(n * (n + 1) / 2);
    for i in 0..n {
        for j in i..n {
            entries.push((cols[i], cols[j], psd[i * n + j]));
        }
    }
    entries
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
        let mut nlp = PacingNlp::new(&shooter, 10.0, limits, Kink::Branches);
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
            let intervals: Vec<usize> =
                nlp.pressing_branches(&x, &values.constraints, &multipliers, 1e-6, 1e-6).into_iter().map(|(i, _)| i).collect();
            (intervals, jump, b1)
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

    /// The smooth step's partials in b, P, r and τ — and, with r tied to
    /// CP − P (a recovery branch), in b, P and τ — match central differences.
    #[test]
    fn balance_partials_match_finite_differences() {
        let wp = WPrime { cp_w: 280.0, w_prime_j: 18_000.0 };
        let h = 1e-4;
        for &(b0, p, r, tau) in &[(15_000.0, 350.0, 0.0, 8.0), (9_000.0, 200.0, 80.0, 12.0), (4_000.0, 300.0, 45.0, 6.0)] {
            let s = balance_step(&wp, b0, p, r, tau);
            // Variables in order b, P, r, τ; first partials and the Hessian.
            let at = |x: [f64; 4]| balance_step(&wp, x[0], x[1], x[2], x[3]);
            let first = |s: &BalanceStep| [s.d_balance, s.d_power, s.d_recovery, s.d_tau];
            let hess = [
                [0.0, s.d_balance_power, s.d_balance_recovery, s.d_balance_tau],
                [s.d_balance_power, s.d_power_power, 0.0, s.d_power_tau],
                [s.d_balance_recovery, 0.0, s.d_recovery_recovery, s.d_recovery_tau],
                [s.d_balance_tau, s.d_power_tau, s.d_recovery_tau, s.d_tau_tau],
            ];
            let x0 = [b0, p, r, tau];
            for j in 0..4 {
                let (mut up, mut down) = (x0, x0);
                up[j] += h;
                down[j] -= h;
                let fd = (at(up).value - at(down).value) / (2.0 * h);
                assert!((first(&s)[j] - fd).abs() < 1e-6 * (1.0 + fd.abs()), "d/d{j}: {} vs {fd}", first(&s)[j]);
                let (f_up, f_down) = (first(&at(up)), first(&at(down)));
                for (i, row) in hess.iter().enumerate() {
                    let fd = (f_up[i] - f_down[i]) / (2.0 * h);
                    assert!((row[j] - fd).abs() < 1e-6 * (1.0 + fd.abs()), "d²/d{i}d{j}: {} vs {fd}", row[j]);
                }
            }
            // Tied to CP − P: partials of b' (b, P, CP − P, τ) in b, P and τ.
            let tied = |b0: f64, p: f64, tau: f64| balance_step(&wp, b0, p, wp.cp_w - p, tau);
            let t = tied(b0, p, tau).with_recovery_tied_to_power();
            let fd_p = (tied(b0, p + h, tau).value - tied(b0, p - h, tau).value) / (2.0 * h);
            assert!((t.d_power - fd_p).abs() < 1e-6 * (1.0 + fd_p.abs()), "{} vs {fd_p}", t.d_power);
            let tied_first = |b0: f64, p: f64, tau: f64| {
                let s = tied(b0, p, tau).with_recovery_tied_to_power();
                [s.d_balance, s.d_power, s.d_tau]
            };
            let checks = [
                (t.d_balance_power, (tied_first(b0, p + h, tau)[0] - tied_first(b0, p - h, tau)[0]) / (2.0 * h)),
                (t.d_power_power, (tied_first(b0, p + h, tau)[1] - tied_first(b0, p - h, tau)[1]) / (2.0 * h)),
                (t.d_power_tau, (tied_first(b0, p + h, tau)[2] - tied_first(b0, p - h, tau)[2]) / (2.0 * h)),
            ];
            for (exact, fd) in checks {
                assert!((exact - fd).abs() < 1e-6 * (1.0 + fd.abs()), "tied: {exact} vs {fd}");
            }
        }
    }

    /// At r = max(0, CP − P) the smooth step is the model's, on either side of
    /// CP; any larger r leaves less W′ (for b ≥ 0), so the smooth model's
    /// feasible powers are the model's.
    #[test]
    fn the_smooth_step_is_the_skiba_step_or_less() {
        let wp = WPrime { cp_w: 280.0, w_prime_j: 18_000.0 };
        for &b0 in &[0.0, 500.0, 9_000.0, 18_000.0] {
            for &p in &[0.0, 150.0, 279.0, 280.0, 281.0, 420.0] {
                for &tau in &[0.5, 8.0, 30.0] {
                    let spec = wp.step(b0, p, tau);
                    let least = (wp.cp_w - p).max(0.0);
                    assert!((balance_step(&wp, b0, p, least, tau).value - spec).abs() < 1e-9, "b {b0} P {p} τ {tau}");
                    for extra in [1e-3, 1.0, 50.0, 400.0] {
                        assert!(balance_step(&wp, b0, p, least + extra, tau).value <= spec + 1e-9, "b {b0} P {p} τ {tau} +{extra}");
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod lagrangian_tests {
    use super::*;
    use crate::course::{Course, SegmentSpec};
    use crate::physics::{Rider, Wind};
    use crate::sim::SimOptions;

    /// The Hessian the SQP is given is the Lagrangian's: central differences
    /// of ∇f + Jᵀz, at a point off the dynamics, for every kind of row.
    #[test]
    fn the_hessian_is_the_lagrangians() {
        let seg = |length_m: f64, grade: f64| SegmentSpec { length_m, grade, heading_deg: Some(30.0), crr: None, corner_radius_m: None };
        let course = Course::from_segments(&[seg(300.0, 0.02), seg(250.0, -0.03), seg(330.0, 0.05)]).expect("course");
        let rider = Rider::with_defaults(75.0, 0.26);
        let env = crate::physics::Environment { air_density_kg_m3: 1.2, wind: Wind::constant(3.0, 250.0) };
        let cues: Vec<f64> = (1..11).map(|i| 80.0 * i as f64).collect();
        let shooter = Shooter::new(&course, &rider, &env, &cues, &SimOptions::with_start_speed(9.0));
        let limits = Limits {
            mean_power_w: None,
            work_j: None,
            normalized_power_w: Some(240.0),
            max_power_w: Some(500.0),
            min_power_w: 0.0,
            peak_30s_w: Some(330.0),
            w_prime: Some(WPrime { cp_w: 250.0, w_prime_j: 15_000.0 }),
            max_step_w: None,
        };
        let mut nlp = PacingNlp::new(&shooter, 9.0, limits, Kink::Smooth);
        let powers: Vec<f64> = (0..nlp.intervals).map(|i| 200.0 + 40.0 * ((i as f64) * 1.3).sin()).collect();
        let point = nlp.consistent_point(&powers).expect("ride");
        let mut x = nlp.pack(&point);
        for (i, xi) in x.iter_mut().enumerate() {
            *xi += 1e-3 * ((i as f64) * 0.7).cos();
        }
        let m = nlp.rows().len();
        let z: Vec<f64> = (0..m).map(|r| 0.3 + 0.5 * ((r as f64) * 1.1).sin()).collect();
        let n = nlp.dimension();
        let lagrangian_gradient = |nlp: &mut PacingNlp, x: &[f64]| {
            let (_, d) = nlp.evaluate(x).expect("domain");
            let mut g = d.gradient.clone();
            d.jacobian.mul_transpose_add(&z, &mut g);
            g
        };
        nlp.evaluate(&x).expect("domain");
        let upper = nlp.hessian(&x, &z);
        let mut exact = vec![0.0; n * n];
        for (r, c, v) in upper.entries() {
            exact[r * n + c] += v;
            if r != c {
                exact[c * n + r] += v;
            }
        }
        // The proximal floor on the recovery powers is the model's own (see `hessian`).
        for i in 0..nlp.intervals {
            if let Some(c) = nlp.col(Var::Recovery(i)) {
                exact[c * n + c] -= MIN_CURVATURE;
            }
        }
        let h = 1e-6;
        let mut worst = (0.0_f64, 0, 0, 0.0, 0.0);
        for j in 0..n {
            let (mut up, mut down) = (x.clone(), x.clone());
            up[j] += h;
            down[j] -= h;
            let (gu, gd) = (lagrangian_gradient(&mut nlp, &up), lagrangian_gradient(&mut nlp, &down));
            for i in 0..n {
                let fd = (gu[i] - gd[i]) / (2.0 * h);
                let err = (fd - exact[i * n + j]).abs() / (1.0 + fd.abs());
                if err > worst.0 {
                    worst = (err, i, j, exact[i * n + j], fd);
                }
            }
        }
        assert!(worst.0 < 1e-4, "H[{}][{}] = {} vs {} by differences", worst.1, worst.2, worst.3, worst.4);
    }
}
