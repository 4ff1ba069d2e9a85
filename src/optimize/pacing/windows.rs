//! The 30 s peak-power rows: each window's mean read in the interval its far
//! end lies in, and the layout that fixes those intervals between SQP runs.

use super::terms::Terms;
use super::{PacingNlp, Point, Var};
use crate::sim::metrics::WINDOW_S;

impl PacingNlp<'_> {
    /// Where the 30 s windows at boundary n end and start: the interval the
    /// window from n ends in, and the one the window to n starts in (0 at n = 0).
    pub(super) fn window_layout(pt: &Point, n: usize) -> (usize, usize) {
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
    pub(crate) fn relayout(&mut self, x: &[f64]) -> bool {
        if self.limits.peak_30s_w.is_none() || self.windows_free {
            return false;
        }
        let pt = self.unpack(x);
        let window_intervals: Vec<(usize, usize)> = (0..=self.intervals).map(|n| Self::window_layout(&pt, n)).collect();
        let changed = window_intervals != self.window_intervals;
        self.window_intervals = window_intervals;
        self.last = None;
        changed
    }

    /// From now on reads every 30 s window where it lies at each point: the
    /// exact rows, kinks and all, for a driver whose layouts keep moving
    /// (windows that end on cue boundaries at the answer).
    pub(crate) fn free_windows(&mut self) {
        self.windows_free = true;
        self.window_intervals.clear();
        self.last = None;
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
fn window_from(pt: &Point, n: usize) -> Option<Terms> {
    window_from_in(pt, n, window_end_interval(pt, n))
}

/// Mean power over [t_n, t_n + 30 s]: (e_j + P_j·(t_n + 30 − t_j) − e_n)/30,
/// read in interval j (exact when the window ends there, and smooth in the
/// states for a fixed j: see [`PacingNlp::relayout`]). `None` past the finish.
pub(super) fn window_from_in(pt: &Point, n: usize, j: usize) -> Option<Terms> {
    use Var::{Power, Time, Work};
    let k = pt.powers_w.len();
    let end = pt.times_s[n] + WINDOW_S;
    if end > pt.times_s[k] {
        return None;
    }
    let (pj, into) = (pt.powers_w[j], end - pt.times_s[j]);
    let value = (pt.work_j[j] + pj * into - pt.work_j[n]) / WINDOW_S;
    Some(
        Terms::new(value)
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
fn window_to(pt: &Point, n: usize) -> Option<Terms> {
    if n == 0 {
        return None;
    }
    window_to_in(pt, n, window_start_interval(pt, n))
}

/// Mean power over [t_n − 30 s, t_n]: (e_n − e_i − P_i·(t_n − 30 − t_i))/30,
/// read in interval i (as [`window_from_in`]). `None` before 30 s of riding.
pub(super) fn window_to_in(pt: &Point, n: usize, i: usize) -> Option<Terms> {
    use Var::{Power, Time, Work};
    let start = pt.times_s[n] - WINDOW_S;
    if start < 0.0 || n == 0 {
        return None;
    }
    let (pi, into) = (pt.powers_w[i], start - pt.times_s[i]);
    let value = (pt.work_j[n] - pt.work_j[i] - pi * into) / WINDOW_S;
    Some(
        Terms::new(value)
            .d(Work(n), 1.0 / WINDOW_S)
            .d(Work(i), -1.0 / WINDOW_S)
            .d(Power(i), -into / WINDOW_S)
            .d(Time(n), -pi / WINDOW_S)
            .d(Time(i), pi / WINDOW_S)
            .dd(Power(i), Time(n), -1.0 / WINDOW_S)
            .dd(Power(i), Time(i), 1.0 / WINDOW_S),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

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
            for (var, partial) in if from { window_from(&pt, n) } else { window_to(&pt, n) }.expect("window").grad {
                let nudge = |d: f64| eval(&pt.nudged(var, d));
                let fd = (nudge(h) - nudge(-h)) / (2.0 * h);
                assert!((fd - partial).abs() < 1e-5, "window {from}/{n} {var:?}: {partial} vs {fd}");
            }
        }
    }
}
