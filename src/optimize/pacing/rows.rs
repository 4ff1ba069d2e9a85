//! The constraint rows of the pacing NLP: which there are for a problem,
//! what each stands for, its scale, and its value and partials at a point.

use super::np::interval_integral;
use super::terms::Terms;
use super::windows::{window_from_in, window_to_in};
use super::{BALANCE_SCALE_J, Branch, POWER_SCALE_W, PacingNlp, Point, Var, WORK_SCALE_J};
use crate::problem::Limits;
use crate::sim::IntervalMap;

/// Which limit or link a constraint row stands for, and where (interval or boundary index).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Row {
    /// Speed at boundary k + 1 is the end speed of interval k.
    Speed(usize),
    /// Speed at boundary k + 1, a node, is at most interval k's unbraked end speed.
    SpeedBelow(usize),
    /// Speed at boundary k + 1, a node, is at most the braking cap there.
    SpeedCap(usize),
    /// The speed after bend j of interval k (k, j) is at most its unbraked arrival.
    Exit(usize, usize),
    /// The speed after bend j of interval k (k, j) is at most the braking cap there.
    ExitCap(usize, usize),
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

impl Row {
    /// The interval the row is about (0 for whole-ride rows).
    pub(crate) fn interval(self) -> usize {
        match self {
            Row::Speed(i)
            | Row::SpeedBelow(i)
            | Row::SpeedCap(i)
            | Row::Exit(i, _)
            | Row::ExitCap(i, _)
            | Row::Clock(i)
            | Row::WorkLink(i)
            | Row::Balance(i)
            | Row::MinPower(i)
            | Row::MaxPower(i)
            | Row::SpeedFloor(i)
            | Row::StepUp(i)
            | Row::StepDown(i)
            | Row::PeakFrom(i)
            | Row::NpStep(i)
            | Row::RecoveryFloor(i)
            | Row::RecoveryCover(i)
            | Row::Branch(i) => i,
            Row::BalanceFloor(i) | Row::PeakTo(i) => i.saturating_sub(1),
            Row::MeanPower | Row::WorkLimit | Row::NormalizedPower => 0,
        }
    }

    /// The request's limit field a row that cannot be met is reported as
    /// (the links of the dynamics break when the power ceiling is too low).
    pub(crate) fn limit_field(self) -> &'static str {
        match self {
            Row::MeanPower => "mean_power_w",
            Row::WorkLimit => "work_j",
            Row::MinPower(_) => "min_power_w",
            Row::MaxPower(_)
            | Row::Speed(_)
            | Row::SpeedBelow(_)
            | Row::SpeedCap(_)
            | Row::Exit(..)
            | Row::ExitCap(..)
            | Row::Clock(_)
            | Row::WorkLink(_)
            | Row::SpeedFloor(_) => "max_power_w",
            Row::StepUp(_) | Row::StepDown(_) => "max_step_w",
            Row::Balance(_) | Row::BalanceFloor(_) | Row::RecoveryFloor(_) | Row::RecoveryCover(_) | Row::Branch(_) => "w_prime_j",
            Row::PeakFrom(_) | Row::PeakTo(_) => "peak_30s_w",
            Row::NpStep(_) | Row::NormalizedPower => "normalized_power_w",
        }
    }

    /// Whether the row reads a few neighbouring states only (not the whole ride).
    pub(super) fn is_local(self) -> bool {
        !matches!(self, Row::MeanPower | Row::WorkLimit | Row::NormalizedPower)
    }

    /// The row's unit: rows read in seconds, 100 W, m/s or kJ; the NP rows
    /// in units of N⁴·s (`np_scale`).
    pub(super) fn scale(self, np_scale: f64) -> f64 {
        match self {
            Row::NpStep(_) | Row::NormalizedPower => np_scale,
            Row::Speed(_)
            | Row::SpeedBelow(_)
            | Row::SpeedCap(_)
            | Row::Exit(..)
            | Row::ExitCap(..)
            | Row::Clock(_)
            | Row::SpeedFloor(_) => 1.0,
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
}

/// The rows of a problem over `k` intervals — the equality rows (links of
/// the dynamics and the states) first — and how many of them are equalities.
/// `node_boundaries[i]` says whether boundary i + 1 is a node (its speed
/// bounded, not linked); `exit_intervals` holds each bend speed's interval.
pub(super) fn rows_for(k: usize, limits: &Limits, smooth: bool, node_boundaries: &[bool], exit_intervals: &[usize]) -> (Vec<Row>, usize) {
    let has_work = limits.needs_work_states();
    let mut rows: Vec<Row> = (0..k.saturating_sub(1)).filter(|&i| !node_boundaries[i]).map(Row::Speed).collect();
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
    let nodes = || (0..k.saturating_sub(1)).filter(|&i| node_boundaries[i]);
    rows.extend(nodes().map(Row::SpeedBelow));
    rows.extend(nodes().map(Row::SpeedCap));
    rows.extend(exit_intervals.iter().enumerate().map(|(j, &i)| Row::Exit(i, j)));
    rows.extend(exit_intervals.iter().enumerate().map(|(j, &i)| Row::ExitCap(i, j)));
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
    (rows, n_eq)
}

impl PacingNlp<'_> {
    /// A row's terms at `point` given the piece maps.
    pub(super) fn row_terms(&self, row: Row, pt: &Point, maps: &[IntervalMap]) -> Terms {
        use Var::{Balance, Power, Recovery, Speed, Time, Work};
        let k = self.intervals;
        let l = &self.limits;
        let last_piece = |i: usize| self.shooter.pieces_of(i).end - 1;
        match row {
            Row::SpeedFloor(i) => {
                let p = self.lowest_piece[i];
                let m = &maps[p];
                Terms::new(self.speed_floors_mps[i] - m.lowest_speed_mps)
                    .d(Power(i), -m.d_lowest_speed[1])
                    .d(self.entry_var(p), -m.d_lowest_speed[0])
            }
            Row::Speed(i) => {
                let p = last_piece(i);
                let m = &maps[p];
                Terms::new(m.end_speed_mps - pt.speeds_mps[i + 1])
                    .d(Power(i), m.d_end_speed[1])
                    .d(self.entry_var(p), m.d_end_speed[0])
                    .d(Speed(i + 1), -1.0)
            }
            Row::SpeedBelow(i) => {
                let p = last_piece(i);
                let m = &maps[p];
                Terms::new(pt.speeds_mps[i + 1] - m.end_speed_mps)
                    .d(Power(i), -m.d_end_speed[1])
                    .d(self.entry_var(p), -m.d_end_speed[0])
                    .d(Speed(i + 1), 1.0)
            }
            Row::SpeedCap(i) => Terms::new(pt.speeds_mps[i + 1] - self.shooter.pieces()[last_piece(i)].end_cap_mps).d(Speed(i + 1), 1.0),
            Row::Exit(i, j) => {
                let p = self.exit_pieces[j];
                let m = &maps[p];
                Terms::new(pt.exits_mps[j] - m.end_speed_mps)
                    .d(Power(i), -m.d_end_speed[1])
                    .d(self.entry_var(p), -m.d_end_speed[0])
                    .d(Var::Exit(j), 1.0)
            }
            Row::ExitCap(_, j) => Terms::new(pt.exits_mps[j] - self.shooter.pieces()[self.exit_pieces[j]].end_cap_mps).d(Var::Exit(j), 1.0),
            Row::Clock(i) => {
                let mut terms = Terms::new(pt.times_s[i] - pt.times_s[i + 1]).d(Time(i), 1.0).d(Time(i + 1), -1.0);
                for p in self.shooter.pieces_of(i) {
                    let m = &maps[p];
                    terms.value += m.duration_s;
                    terms = terms.d(Power(i), m.d_duration[1]).d(self.entry_var(p), m.d_duration[0]);
                }
                terms
            }
            Row::WorkLink(i) => {
                let p = pt.powers_w[i];
                let mut terms = Terms::new(pt.work_j[i] - pt.work_j[i + 1]).d(Work(i), 1.0).d(Work(i + 1), -1.0);
                for piece in self.shooter.pieces_of(i) {
                    let m = &maps[piece];
                    terms.value += p * m.duration_s;
                    terms = terms.d(Power(i), m.duration_s + p * m.d_duration[1]).d(self.entry_var(piece), p * m.d_duration[0]);
                }
                terms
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
                let n4 = self.layout.np_scale();
                Terms::new(pt.np_integral_w4s[k] - n4 * pt.times_s[k]).d(Var::Np(k), 1.0).d(Time(k), -n4)
            }
            Row::PeakFrom(n) | Row::PeakTo(n) => {
                let limit = l.peak_30s_w.unwrap_or(0.0);
                let (end, start) = self.window_intervals.get(n).copied().unwrap_or_else(|| Self::window_layout(pt, n));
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
}
