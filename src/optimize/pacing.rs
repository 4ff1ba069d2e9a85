//! The pacing problem of SPEC §4 as an NLP in multiple-shooting form.
//!
//! Variables: the power of every cue interval (in units of 100 W), the speed
//! at every interior cue boundary, and — with a CP/W′ pair — the W′ balance
//! at every boundary (kJ). Each interval is ridden on its own by the
//! [`Shooter`]; continuity of speed and of W′ balance are equality rows, so
//! every Jacobian row touches a few neighbouring intervals and the QPs are
//! sparse and banded. Time-trace limits (mean power, work, 30 s peaks) are
//! functions of the interval durations τ_k and powers P_k.

use super::qp::Triplets;
use super::sqp::{Derivatives, Nlp, Values};
use crate::request::Limits;
use crate::sim::metrics::WINDOW_S;
use crate::sim::{IntervalMap, Shooter, SimError, WPrime};

/// Power variables are in units of this many watts.
pub const POWER_SCALE_W: f64 = 100.0;
/// W′ balance variables are in kJ.
const BALANCE_SCALE_J: f64 = 1000.0;
/// The work row is divided by this power (W), so it reads in seconds.
const WORK_SCALE_W: f64 = 300.0;
/// Smallest curvature kept in each interval's Hessian block (scaled units).
const MIN_CURVATURE: f64 = 1e-4;
/// Finite-difference steps for the second derivatives of an interval map.
const HESSIAN_STEP_MPS: f64 = 1e-5;
const HESSIAN_STEP_W: f64 = 1e-3;

/// Which limit a constraint row stands for, and where (interval or boundary index).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Row {
    /// Speed at boundary k + 1 equals the end speed of interval k.
    Continuity(usize),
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
}

/// How one trace row depends on interval m: ∂/∂τ_m, ∂/∂P_m and ∂²/∂τ_m∂P_m.
#[derive(Debug, Clone, Copy)]
struct Partial {
    interval: usize,
    d_tau: f64,
    d_power: f64,
    d_tau_power: f64,
}

/// The pacing NLP for one problem and one start speed.
pub struct PacingNlp<'a> {
    shooter: &'a Shooter,
    intervals: usize,
    start_speed_mps: f64,
    limits: Limits,
    rows: Vec<Row>,
    n_eq: usize,
    /// Interval maps at the last point whose derivatives were taken.
    maps: Vec<IntervalMap>,
    /// Trace partials at that point, per row (already divided by the row's scale).
    partials: Vec<(usize, Partial)>,
}

/// A point of the NLP in physical units.
#[derive(Debug, Clone)]
pub struct Point {
    pub powers_w: Vec<f64>,
    /// Speed at every boundary 0..K−1 (the start speed first).
    pub speeds_mps: Vec<f64>,
    /// W′ balance at boundaries 1..K (empty without CP/W′).
    pub balances_j: Vec<f64>,
}

impl<'a> PacingNlp<'a> {
    pub fn new(shooter: &'a Shooter, start_speed_mps: f64, limits: Limits) -> Self {
        let k = shooter.interval_count();
        let mut rows: Vec<Row> = (0..k.saturating_sub(1)).map(Row::Continuity).collect();
        if limits.w_prime.is_some() {
            rows.extend((0..k).map(Row::Balance));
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
        }
        if limits.peak_30s_w.is_some() {
            rows.extend((0..k).map(Row::PeakFrom));
            rows.extend((1..=k).map(Row::PeakTo));
        }
        Self { shooter, intervals: k, start_speed_mps, limits, rows, n_eq, maps: Vec::new(), partials: Vec::new() }
    }

    /// What each constraint row stands for.
    pub fn rows(&self) -> &[Row] {
        &self.rows
    }

    fn v_col(&self, k: usize) -> usize {
        self.intervals + k - 1
    }

    fn b_col(&self, k: usize) -> usize {
        2 * self.intervals - 1 + k - 1
    }

    /// The variable vector of a point.
    pub fn pack(&self, point: &Point) -> Vec<f64> {
        let mut x: Vec<f64> = point.powers_w.iter().map(|p| p / POWER_SCALE_W).collect();
        x.extend_from_slice(&point.speeds_mps[1..]);
        x.extend(point.balances_j.iter().map(|b| b / BALANCE_SCALE_J));
        x
    }

    /// The point of a variable vector.
    pub fn unpack(&self, x: &[f64]) -> Point {
        let k = self.intervals;
        let mut speeds_mps = vec![self.start_speed_mps];
        speeds_mps.extend_from_slice(&x[k..2 * k - 1]);
        Point {
            powers_w: x[..k].iter().map(|p| p * POWER_SCALE_W).collect(),
            speeds_mps,
            balances_j: x[2 * k - 1..].iter().map(|b| b * BALANCE_SCALE_J).collect(),
        }
    }

    /// A consistent point for `powers_w`: speeds and balances by riding the
    /// intervals in order.
    pub fn consistent_point(&self, powers_w: &[f64]) -> Result<Point, SimError> {
        let mut speeds_mps = vec![self.start_speed_mps];
        let mut taus = Vec::with_capacity(self.intervals);
        for (k, &p) in powers_w.iter().enumerate() {
            let (v, tau) = self.shooter.interval_end(k, speeds_mps[k], p)?;
            taus.push(tau);
            if k + 1 < self.intervals {
                speeds_mps.push(v);
            }
        }
        let balances_j = match &self.limits.w_prime {
            Some(wp) => {
                let mut b = wp.w_prime_j;
                powers_w
                    .iter()
                    .zip(&taus)
                    .map(|(&p, &tau)| {
                        b = wp.step(b, p, tau);
                        b
                    })
                    .collect()
            }
            None => Vec::new(),
        };
        Ok(Point { powers_w: powers_w.to_vec(), speeds_mps, balances_j })
    }

    /// Values (and with `track`, derivatives) at `x`; `None` where the rider stalls.
    fn evaluate(&mut self, x: &[f64], track: bool) -> Option<(Values, Option<Derivatives>)> {
        let point = self.unpack(x);
        let k = self.intervals;
        let mut maps = Vec::with_capacity(k);
        for i in 0..k {
            let (v, p) = (point.speeds_mps[i], point.powers_w[i]);
            if !(v.is_finite() && p.is_finite()) || p < 0.0 {
                return None;
            }
            let map = if track {
                self.shooter.ride_interval(i, v, p).ok()?
            } else {
                let (end_speed_mps, duration_s) = self.shooter.interval_end(i, v, p).ok()?;
                IntervalMap { end_speed_mps, duration_s, d_end_speed: [0.0; 2], d_duration: [0.0; 2] }
            };
            maps.push(map);
        }
        let tau: Vec<f64> = maps.iter().map(|m| m.duration_s).collect();
        let objective: f64 = tau.iter().sum();
        let mut constraints = Vec::with_capacity(self.rows.len());
        let mut jacobian = Triplets::default();
        let mut partials = Vec::new();
        let node_times = cumulative(&tau);
        for (r, row) in self.rows.iter().enumerate() {
            let (value, trace) = match *row {
                Row::Continuity(i) => {
                    if track {
                        let m = &maps[i];
                        jacobian.push(r, i, m.d_end_speed[1] * POWER_SCALE_W);
                        if i > 0 {
                            jacobian.push(r, self.v_col(i), m.d_end_speed[0]);
                        }
                        jacobian.push(r, self.v_col(i + 1), -1.0);
                    }
                    (maps[i].end_speed_mps - point.speeds_mps[i + 1], Vec::new())
                }
                Row::Balance(i) => {
                    let wp = self.limits.w_prime.as_ref().copied()?;
                    let b0 = if i == 0 { wp.w_prime_j } else { point.balances_j[i - 1] };
                    let (value, d_b, partial) = balance_step(&wp, b0, point.powers_w[i], tau[i], i);
                    if track && i > 0 {
                        jacobian.push(r, self.b_col(i), d_b);
                    }
                    if track {
                        jacobian.push(r, self.b_col(i + 1), -1.0);
                    }
                    ((value - point.balances_j[i]) / BALANCE_SCALE_J, vec![scaled(partial, BALANCE_SCALE_J)])
                }
                Row::MeanPower => {
                    let m = self.limits.mean_power_w?;
                    let value = point.powers_w.iter().zip(&tau).map(|(p, t)| (p / m - 1.0) * t).sum();
                    let parts = (0..k)
                        .map(|i| Partial { interval: i, d_tau: point.powers_w[i] / m - 1.0, d_power: tau[i] / m, d_tau_power: 1.0 / m })
                        .collect();
                    (value, parts)
                }
                Row::Work => {
                    let w = self.limits.work_j?;
                    let value = (point.powers_w.iter().zip(&tau).map(|(p, t)| p * t).sum::<f64>() - w) / WORK_SCALE_W;
                    let parts = (0..k)
                        .map(|i| Partial {
                            interval: i,
                            d_tau: point.powers_w[i] / WORK_SCALE_W,
                            d_power: tau[i] / WORK_SCALE_W,
                            d_tau_power: 1.0 / WORK_SCALE_W,
                        })
                        .collect();
                    (value, parts)
                }
                Row::MinPower(i) => {
                    jacobian.push(r, i, -1.0);
                    ((self.limits.min_power_w - point.powers_w[i]) / POWER_SCALE_W, Vec::new())
                }
                Row::MaxPower(i) => {
                    jacobian.push(r, i, 1.0);
                    ((point.powers_w[i] - self.limits.max_power_w?) / POWER_SCALE_W, Vec::new())
                }
                Row::StepUp(i) | Row::StepDown(i) => {
                    let sign = if matches!(row, Row::StepUp(_)) { 1.0 } else { -1.0 };
                    jacobian.push(r, i, sign);
                    jacobian.push(r, i - 1, -sign);
                    ((sign * (point.powers_w[i] - point.powers_w[i - 1]) - self.limits.max_step_w?) / POWER_SCALE_W, Vec::new())
                }
                Row::BalanceFloor(i) => {
                    jacobian.push(r, self.b_col(i), -1.0);
                    (-point.balances_j[i - 1] / BALANCE_SCALE_J, Vec::new())
                }
                Row::PeakFrom(i) | Row::PeakTo(i) => {
                    let limit = self.limits.peak_30s_w?;
                    let (mean_w, parts) = if matches!(row, Row::PeakFrom(_)) {
                        window_from(&node_times, &tau, &point.powers_w, i)
                    } else {
                        window_to(&node_times, &tau, &point.powers_w, i)
                    };
                    ((mean_w - limit) / POWER_SCALE_W, parts.into_iter().map(|p| scaled(p, POWER_SCALE_W)).collect())
                }
            };
            constraints.push(value);
            if track {
                for p in trace {
                    let m = &maps[p.interval];
                    jacobian.push(r, p.interval, (p.d_power + p.d_tau * m.d_duration[1]) * POWER_SCALE_W);
                    if p.interval > 0 {
                        jacobian.push(r, self.v_col(p.interval), p.d_tau * m.d_duration[0]);
                    }
                    partials.push((r, p));
                }
            }
        }
        let values = Values { objective, constraints };
        if !track {
            return Some((values, None));
        }
        let mut gradient = vec![0.0; self.dimension()];
        for (i, m) in maps.iter().enumerate() {
            gradient[i] = m.d_duration[1] * POWER_SCALE_W;
            if i > 0 {
                gradient[self.v_col(i)] = m.d_duration[0];
            }
        }
        self.maps = maps;
        self.partials = partials;
        Some((values, Some(Derivatives { gradient, jacobian })))
    }
}

/// A trace partial divided by the row's scale.
fn scaled(p: Partial, scale: f64) -> Partial {
    Partial { d_tau: p.d_tau / scale, d_power: p.d_power / scale, d_tau_power: p.d_tau_power / scale, ..p }
}

/// Boundary times t_0 = 0, t_1, …, t_K.
fn cumulative(tau: &[f64]) -> Vec<f64> {
    let mut t = Vec::with_capacity(tau.len() + 1);
    t.push(0.0);
    let mut acc = 0.0;
    for &x in tau {
        acc += x;
        t.push(acc);
    }
    t
}

/// The W′ balance after interval `i` from `b0`: the value, ∂/∂b0, and the
/// partial in τ and P (SPEC §4: linear above CP, exact exponential below).
fn balance_step(wp: &WPrime, b0: f64, p: f64, tau: f64, i: usize) -> (f64, f64, Partial) {
    if p > wp.cp_w {
        let value = b0 - (p - wp.cp_w) * tau;
        (value, 1.0, Partial { interval: i, d_tau: -(p - wp.cp_w), d_power: -tau, d_tau_power: -1.0 })
    } else {
        let deficit = wp.w_prime_j - b0;
        let rate = (wp.cp_w - p) / wp.w_prime_j;
        let e = (-rate * tau).exp();
        let value = wp.w_prime_j - deficit * e;
        let partial = Partial {
            interval: i,
            d_tau: deficit * e * rate,
            d_power: -deficit * e * tau / wp.w_prime_j,
            d_tau_power: deficit / wp.w_prime_j * e * (rate * tau - 1.0),
        };
        (value, e, partial)
    }
}

/// Mean power over [t_i, t_i + 30 s] and its partials. A window that would
/// run past the finish reads 0 W: the window ending at the finish covers it.
fn window_from(t: &[f64], tau: &[f64], p: &[f64], i: usize) -> (f64, Vec<Partial>) {
    let k = tau.len();
    let end = t[i] + WINDOW_S;
    if end > t[k] {
        return (0.0, Vec::new());
    }
    // j: the interval in which the window ends.
    let j = (t.partition_point(|&x| x <= end) - 1).min(k - 1);
    let covered: f64 = tau[i..j].iter().sum();
    let mut work = p[j] * (WINDOW_S - covered);
    let mut parts = Vec::with_capacity(j - i + 1);
    for m in i..j {
        work += p[m] * tau[m];
        parts.push(Partial { interval: m, d_tau: (p[m] - p[j]) / WINDOW_S, d_power: tau[m] / WINDOW_S, d_tau_power: 1.0 / WINDOW_S });
    }
    parts.push(Partial { interval: j, d_tau: 0.0, d_power: (WINDOW_S - covered) / WINDOW_S, d_tau_power: 0.0 });
    (work / WINDOW_S, parts)
}

/// Mean power over [t_j − 30 s, t_j] and its partials (0 W before 30 s of riding).
fn window_to(t: &[f64], tau: &[f64], p: &[f64], j: usize) -> (f64, Vec<Partial>) {
    let start = t[j] - WINDOW_S;
    if start < 0.0 {
        return (0.0, Vec::new());
    }
    // i: the interval in which the window starts.
    let i = (t.partition_point(|&x| x <= start) - 1).min(j - 1);
    let covered: f64 = tau[i + 1..j].iter().sum();
    let mut work = p[i] * (WINDOW_S - covered);
    let mut parts = Vec::with_capacity(j - i);
    parts.push(Partial { interval: i, d_tau: 0.0, d_power: (WINDOW_S - covered) / WINDOW_S, d_tau_power: 0.0 });
    for m in i + 1..j {
        work += p[m] * tau[m];
        parts.push(Partial { interval: m, d_tau: (p[m] - p[i]) / WINDOW_S, d_power: tau[m] / WINDOW_S, d_tau_power: 1.0 / WINDOW_S });
    }
    (work / WINDOW_S, parts)
}

impl Nlp for PacingNlp<'_> {
    fn dimension(&self) -> usize {
        2 * self.intervals - 1 + if self.limits.w_prime.is_some() { self.intervals } else { 0 }
    }

    fn equality_count(&self) -> usize {
        self.n_eq
    }

    fn inequality_count(&self) -> usize {
        self.rows.len() - self.n_eq
    }

    fn values(&mut self, x: &[f64]) -> Option<Values> {
        self.evaluate(x, false).map(|(v, _)| v)
    }

    fn derivatives(&mut self, x: &[f64]) -> Option<(Values, Derivatives)> {
        let (values, derivs) = self.evaluate(x, true)?;
        Some((values, derivs?))
    }

    /// Per interval, the exact Hessian of the Lagrangian in (v_k, P_k) from
    /// the second derivatives of τ_k and of the end speed (forward
    /// differences of the exact first derivatives) and the trace rows' own
    /// τ–P curvature; couplings between intervals through the 30 s windows
    /// are left out. Each 2×2 block is made positive definite by lifting its
    /// eigenvalues to a small floor.
    fn hessian(&mut self, x: &[f64], multipliers: &[f64]) -> Triplets {
        let k = self.intervals;
        let point = self.unpack(x);
        let mut w_tau = vec![1.0; k];
        let mut w_speed = vec![0.0; k];
        let mut w_cross = vec![0.0; k];
        for (r, row) in self.rows.iter().enumerate() {
            if let Row::Continuity(i) = row {
                w_speed[*i] = multipliers[r];
            }
        }
        for (r, p) in &self.partials {
            w_tau[p.interval] += multipliers[*r] * p.d_tau;
            w_cross[p.interval] += multipliers[*r] * p.d_tau_power;
        }
        let mut h = Triplets::default();
        for i in 0..k {
            let (v, p) = (point.speeds_mps[i], point.powers_w[i]);
            let base = self.maps[i];
            let by_power = self.shooter.ride_interval(i, v, p + HESSIAN_STEP_W).unwrap_or(base);
            let by_speed = if i > 0 { self.shooter.ride_interval(i, v + HESSIAN_STEP_MPS, p).unwrap_or(base) } else { base };
            // Second derivatives of τ and of the end speed, [vv, vP, PP].
            let second = |f: fn(&IntervalMap) -> [f64; 2]| {
                let (g, gp, gv) = (f(&base), f(&by_power), f(&by_speed));
                let vv = (gv[0] - g[0]) / HESSIAN_STEP_MPS;
                let pp = (gp[1] - g[1]) / HESSIAN_STEP_W;
                let vp = 0.5 * ((gp[0] - g[0]) / HESSIAN_STEP_W + (gv[1] - g[1]) / HESSIAN_STEP_MPS);
                [vv, vp, pp]
            };
            let (tau2, speed2) = (second(|m| m.d_duration), second(|m| m.d_end_speed));
            let g = base.d_duration;
            let mut block = [0.0; 3];
            for (n, b) in block.iter_mut().enumerate() {
                *b = w_tau[i] * tau2[n] + w_speed[i] * speed2[n];
            }
            // w_cross · (∇τ e_Pᵀ + e_P ∇τᵀ).
            block[1] += w_cross[i] * g[0];
            block[2] += 2.0 * w_cross[i] * g[1];
            // To scaled variables (v in m/s, P in units of 100 W).
            let (vv, vp, pp) = (block[0], block[1] * POWER_SCALE_W, block[2] * POWER_SCALE_W * POWER_SCALE_W);
            if i == 0 {
                h.push(i, i, pp.max(MIN_CURVATURE));
                continue;
            }
            let [a, b, c] = lift_eigenvalues(vv, vp, pp, MIN_CURVATURE);
            let (pc, vc) = (i, self.v_col(i));
            h.push(pc.min(vc), pc.max(vc), b);
            h.push(pc, pc, c);
            h.push(vc, vc, a);
        }
        for i in 1..=k {
            if self.limits.w_prime.is_some() {
                h.push(self.b_col(i), self.b_col(i), MIN_CURVATURE);
            }
        }
        h
    }
}

/// The symmetric 2×2 [[a, b], [b, c]] with eigenvalues below `floor` raised to it.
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

    #[test]
    fn window_partials_match_finite_differences() {
        let tau = vec![7.0, 9.0, 6.0, 8.5, 12.0, 5.0];
        let p = vec![300.0, 250.0, 400.0, 200.0, 350.0, 280.0];
        let h = 1e-6;
        for (which, index) in [(0, 0), (0, 1), (0, 2), (1, 5), (1, 6), (1, 4)] {
            let f = |tau: &[f64], p: &[f64]| {
                let t = cumulative(tau);
                if which == 0 { window_from(&t, tau, p, index) } else { window_to(&t, tau, p, index) }
            };
            let (_, parts) = f(&tau, &p);
            for part in parts {
                let m = part.interval;
                let mut tu = tau.clone();
                tu[m] += h;
                let mut td = tau.clone();
                td[m] -= h;
                let mut pu = p.clone();
                pu[m] += h;
                let mut pd = p.clone();
                pd[m] -= h;
                let dt = (f(&tu, &p).0 - f(&td, &p).0) / (2.0 * h);
                let dp = (f(&tau, &pu).0 - f(&tau, &pd).0) / (2.0 * h);
                assert!((dt - part.d_tau).abs() < 1e-5, "window {which}/{index} ∂τ_{m}: {} vs {dt}", part.d_tau);
                assert!((dp - part.d_power).abs() < 1e-5, "window {which}/{index} ∂P_{m}: {} vs {dp}", part.d_power);
            }
        }
    }

    #[test]
    fn balance_partials_match_finite_differences() {
        let wp = WPrime { cp_w: 280.0, w_prime_j: 18_000.0 };
        let h = 1e-6;
        for &(b0, p, tau) in &[(15_000.0, 350.0, 8.0), (9_000.0, 200.0, 12.0)] {
            let (_, d_b, part) = balance_step(&wp, b0, p, tau, 0);
            let f = |b0: f64, p: f64, tau: f64| balance_step(&wp, b0, p, tau, 0).0;
            assert!((d_b - (f(b0 + h, p, tau) - f(b0 - h, p, tau)) / (2.0 * h)).abs() < 1e-5);
            assert!((part.d_power - (f(b0, p + h, tau) - f(b0, p - h, tau)) / (2.0 * h)).abs() < 1e-4);
            assert!((part.d_tau - (f(b0, p, tau + h) - f(b0, p, tau - h)) / (2.0 * h)).abs() < 1e-4);
            let cross = (balance_step(&wp, b0, p + h, tau, 0).2.d_tau - balance_step(&wp, b0, p - h, tau, 0).2.d_tau) / (2.0 * h);
            assert!((part.d_tau_power - cross).abs() < 1e-5, "{} vs {cross}", part.d_tau_power);
        }
    }
}
