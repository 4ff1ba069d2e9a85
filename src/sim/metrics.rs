//! The figures of docs/model.md computed from a ride's steps, exactly for the
//! piecewise-constant power P(t) the steps describe:
//! mean and normalized power, max and max-30-s power, work, mean speed,
//! speed RMSE and the W′ balance (Skiba differential model).

use super::Ride;
use serde::Serialize;

/// Rolling window of normalized and peak power, s.
pub(crate) const WINDOW_S: f64 = 30.0;

/// Critical power and W′ of the rider.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WPrime {
    pub(crate) cp_w: f64,
    pub(crate) w_prime_j: f64,
}

impl WPrime {
    /// Balance after `dt_s` at `power_w` from `balance_j`: linear depletion
    /// above CP, exact exponential recovery at or below it.
    pub(crate) fn step(&self, balance_j: f64, power_w: f64, dt_s: f64) -> f64 {
        if power_w > self.cp_w {
            balance_j - (power_w - self.cp_w) * dt_s
        } else {
            self.w_prime_j - (self.w_prime_j - balance_j) * (-(self.cp_w - power_w) * dt_s / self.w_prime_j).exp()
        }
    }
}

/// Power as a piecewise-constant function of time, with cumulative work.
#[derive(Debug, Clone)]
pub struct PowerTrace {
    /// Piece boundaries t_0 = 0 < t_1 < … < t_n = T (zero-length pieces dropped).
    times_s: Vec<f64>,
    /// Work done by t_i, J.
    work_j: Vec<f64>,
    powers_w: Vec<f64>,
}

impl PowerTrace {
    pub fn from_ride(ride: &Ride) -> Self {
        Self::from_pieces(ride.steps.iter().map(|s| (s.duration_s(), s.power_w)))
    }

    /// From consecutive (duration_s, power_w) pieces.
    pub(crate) fn from_pieces(pieces: impl IntoIterator<Item = (f64, f64)>) -> Self {
        let (mut times_s, mut work_j, mut powers_w) = (vec![0.0], vec![0.0], Vec::new());
        let (mut t, mut w) = (0.0, 0.0);
        for (dt, p) in pieces {
            if dt <= 0.0 {
                continue;
            }
            t += dt;
            w += p * dt;
            times_s.push(t);
            work_j.push(w);
            powers_w.push(p);
        }
        Self { times_s, work_j, powers_w }
    }

    pub(crate) fn duration_s(&self) -> f64 {
        self.times_s[self.times_s.len() - 1]
    }

    pub(crate) fn work_j(&self) -> f64 {
        self.work_j[self.work_j.len() - 1]
    }

    /// Cumulative work at time `t`, J.
    pub(crate) fn work_at(&self, t: f64) -> f64 {
        if t <= 0.0 {
            return 0.0;
        }
        let i = self.times_s.partition_point(|&x| x <= t);
        if i >= self.times_s.len() {
            return self.work_j();
        }
        let k = i - 1;
        self.work_j[k] + self.powers_w[k] * (t - self.times_s[k])
    }

    /// Mean of P over [max(0, t − 30 s), t] (the tests' brute-force reference).
    #[cfg(test)]
    fn rolling_mean_w(&self, t: f64) -> f64 {
        let start = (t - WINDOW_S).max(0.0);
        (self.work_at(t) - self.work_at(start)) / (t - start)
    }

    /// Normalized power: ((1/T)∫ Pbar30(t)⁴ dt)^¼ with the partial window over
    /// the first 30 s. Integrated exactly where Pbar30 is piecewise linear
    /// (t ≥ 30 s) and by 5-point Gauss–Legendre on ≤ 1 s pieces before.
    pub(crate) fn normalized_power_w(&self) -> f64 {
        let total = self.duration_s();
        if total <= 0.0 {
            return 0.0;
        }
        let mut integral = 0.0;
        // Partial windows: Pbar(t) = W(t)/t, smooth between piece boundaries.
        let head_end = total.min(WINDOW_S);
        for w in self.times_s.windows(2) {
            let (a, b) = (w[0], w[1].min(head_end));
            if a >= head_end {
                break;
            }
            let chunks = ((b - a).ceil() as usize).max(1);
            let h = (b - a) / chunks as f64;
            for c in 0..chunks {
                let (lo, hi) = (a + c as f64 * h, a + (c + 1) as f64 * h);
                integral += gauss_legendre_5(lo, hi, |t| (self.work_at(t) / t).powi(4));
            }
        }
        // Full windows: Pbar is linear between the knots t_i and t_i + 30.
        if total > WINDOW_S {
            for w in self.full_window_rolling_mean().windows(2) {
                let ((t0, y0), (t1, y1)) = (w[0], w[1]);
                integral += (t1 - t0) * (y0.powi(4) + y0.powi(3) * y1 + y0 * y0 * y1 * y1 + y0 * y1.powi(3) + y1.powi(4)) / 5.0;
            }
        }
        (integral / total).powf(0.25)
    }

    /// The full-window rolling mean at its knots in [30 s, T] — the piece
    /// boundaries t_i and t_i + 30 s, between which it is linear — found by
    /// merging the two sorted knot lists and sweeping both window ends.
    fn full_window_rolling_mean(&self) -> Vec<(f64, f64)> {
        let total = self.duration_s();
        let (ts, n) = (&self.times_s, self.times_s.len());
        let (mut i, mut j) = (0, 0);
        let (mut ahead, mut behind) = (0, 0);
        let mut out: Vec<(f64, f64)> = Vec::with_capacity(2 * n + 2);
        let push = |t: f64, out: &mut Vec<(f64, f64)>, ahead: &mut usize, behind: &mut usize| {
            if t < WINDOW_S || t > total || out.last().is_some_and(|l| l.0 >= t) {
                return;
            }
            let w_end = self.work_with_cursor(t, ahead);
            let w_start = self.work_with_cursor(t - WINDOW_S, behind);
            out.push((t, (w_end - w_start) / WINDOW_S));
        };
        push(WINDOW_S, &mut out, &mut ahead, &mut behind);
        while i < n || j < n {
            let a = if i < n { ts[i] } else { f64::INFINITY };
            let b = if j < n { ts[j] + WINDOW_S } else { f64::INFINITY };
            let t = if a <= b {
                i += 1;
                a
            } else {
                j += 1;
                b
            };
            push(t, &mut out, &mut ahead, &mut behind);
        }
        push(total, &mut out, &mut ahead, &mut behind);
        out
    }

    /// Cumulative work at `t` for non-decreasing `t` across calls sharing `cursor`.
    fn work_with_cursor(&self, t: f64, cursor: &mut usize) -> f64 {
        if t <= 0.0 {
            return 0.0;
        }
        let last = self.powers_w.len();
        while *cursor < last && self.times_s[*cursor + 1] <= t {
            *cursor += 1;
        }
        if *cursor >= last {
            return self.work_j();
        }
        self.work_j[*cursor] + self.powers_w[*cursor] * (t - self.times_s[*cursor])
    }

    /// Highest mean power over any full 30 s window (the whole ride's mean
    /// when it is shorter than 30 s).
    pub(crate) fn max_30s_power_w(&self) -> f64 {
        let total = self.duration_s();
        if total <= WINDOW_S {
            return if total > 0.0 { self.work_j() / total } else { 0.0 };
        }
        self.full_window_rolling_mean().into_iter().map(|(_, y)| y).fold(f64::NEG_INFINITY, f64::max)
    }

    pub(crate) fn max_power_w(&self) -> f64 {
        self.powers_w.iter().copied().fold(0.0, f64::max)
    }

    /// W′ balance at every piece boundary (starting full), J.
    pub(crate) fn w_prime_balance_j(&self, wp: &WPrime) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.times_s.len());
        let mut balance = wp.w_prime_j;
        out.push(balance);
        for (w, &p) in self.times_s.windows(2).zip(&self.powers_w) {
            balance = wp.step(balance, p, w[1] - w[0]);
            out.push(balance);
        }
        out
    }

    /// Lowest W′ balance over the ride (at a piece boundary: within a piece
    /// of constant power the balance is monotone), J.
    pub(crate) fn lowest_w_prime_balance_j(&self, wp: &WPrime) -> f64 {
        self.w_prime_balance_j(wp).into_iter().fold(f64::INFINITY, f64::min)
    }
}

fn gauss_legendre_5(a: f64, b: f64, f: impl Fn(f64) -> f64) -> f64 {
    const NODES: [f64; 5] = [0.0, -0.538_469_310_105_683_1, 0.538_469_310_105_683_1, -0.906_179_845_938_664, 0.906_179_845_938_664];
    const WEIGHTS: [f64; 5] =
        [0.568_888_888_888_888_9, 0.478_628_670_499_366_5, 0.478_628_670_499_366_5, 0.236_926_885_056_189_1, 0.236_926_885_056_189_1];
    let (mid, half) = (0.5 * (a + b), 0.5 * (b - a));
    half * NODES.iter().zip(WEIGHTS).map(|(x, w)| w * f(mid + half * x)).sum::<f64>()
}

/// The plan's summary figures.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct RideMetrics {
    /// Finishing time, s.
    pub time_s: f64,
    pub(crate) distance_m: f64,
    /// Time-weighted mean power, W.
    pub mean_power_w: f64,
    /// Normalized power: the 4th-power mean of the 30 s rolling mean, W.
    pub normalized_power_w: f64,
    /// Highest power held over any step, W.
    pub(crate) max_power_w: f64,
    /// Highest 30 s rolling mean of power, W.
    pub max_30s_power_w: f64,
    /// Work done at the cranks, J.
    pub work_j: f64,
    /// Distance over time, m/s.
    pub(crate) mean_speed_mps: f64,
    /// Time-weighted RMS deviation of speed about the mean speed, m/s.
    pub(crate) speed_rmse_mps: f64,
    /// Lowest W′ balance over the ride, J (present when CP and W′ are given).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_w_prime_balance_j: Option<f64>,
}

impl RideMetrics {
    pub fn of(ride: &Ride, trace: &PowerTrace, w_prime: Option<&WPrime>) -> Self {
        let time_s = ride.time_s();
        let distance_m = ride.distance_m();
        let mean_speed_mps = distance_m / time_s;
        let speed_sq: f64 = ride.steps.iter().map(|s| s.speed_sq_time).sum();
        let variance = (speed_sq / time_s - mean_speed_mps * mean_speed_mps).max(0.0);
        Self {
            time_s,
            distance_m,
            mean_power_w: trace.work_j() / time_s,
            normalized_power_w: trace.normalized_power_w(),
            max_power_w: trace.max_power_w(),
            max_30s_power_w: trace.max_30s_power_w(),
            work_j: trace.work_j(),
            mean_speed_mps,
            speed_rmse_mps: variance.sqrt(),
            min_w_prime_balance_j: w_prime.map(|wp| trace.lowest_w_prime_balance_j(wp)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_power_has_equal_mean_np_and_peak() {
        let trace = PowerTrace::from_pieces((0..100).map(|_| (1.3, 250.0)));
        assert!((trace.normalized_power_w() - 250.0).abs() < 1e-9);
        assert!((trace.max_30s_power_w() - 250.0).abs() < 1e-9);
        assert!((trace.work_j() - 250.0 * 130.0).abs() < 1e-6);
    }

    #[test]
    fn np_of_a_long_square_wave_exceeds_its_mean() {
        // 10 min at 400 W then 10 min at 200 W: with long blocks NP ≈ (½·400⁴ + ½·200⁴)^¼ ≈ 340 W.
        let trace = PowerTrace::from_pieces([(600.0, 400.0), (600.0, 200.0)]);
        let np = trace.normalized_power_w();
        assert!(np > 330.0 && np < 345.0, "{np}");
        assert!((trace.max_30s_power_w() - 400.0).abs() < 1e-9);
    }

    #[test]
    fn np_matches_a_fine_numerical_integral() {
        let pieces: Vec<(f64, f64)> = (0..90).map(|i| (0.7 + (i % 7) as f64 * 0.3, 150.0 + ((i * 37) % 11) as f64 * 30.0)).collect();
        let trace = PowerTrace::from_pieces(pieces);
        let total = trace.duration_s();
        let n = 2_000_000;
        let h = total / n as f64;
        let brute: f64 = (0..n).map(|i| trace.rolling_mean_w((i as f64 + 0.5) * h).powi(4) * h).sum::<f64>();
        let np = (brute / total).powf(0.25);
        assert!((trace.normalized_power_w() - np).abs() < 1e-3, "{} vs {np}", trace.normalized_power_w());
    }

    #[test]
    fn peak_30s_finds_the_hardest_window() {
        let trace = PowerTrace::from_pieces([(100.0, 200.0), (20.0, 500.0), (100.0, 200.0)]);
        // Best window holds the 20 s at 500 W plus 10 s at 200 W.
        assert!((trace.max_30s_power_w() - (20.0 * 500.0 + 10.0 * 200.0) / 30.0).abs() < 1e-9);
    }

    #[test]
    fn w_prime_depletes_linearly_and_recovers_exponentially() {
        let wp = WPrime { cp_w: 300.0, w_prime_j: 20_000.0 };
        assert!((wp.step(20_000.0, 400.0, 60.0) - 14_000.0).abs() < 1e-9);
        let rec = wp.step(14_000.0, 200.0, 200.0);
        assert!((rec - (20_000.0 - 6_000.0 * (-1.0f64).exp())).abs() < 1e-9);
        // Recovery over two halves equals recovery over the whole.
        let halves = wp.step(wp.step(14_000.0, 200.0, 100.0), 200.0, 100.0);
        assert!((halves - rec).abs() < 1e-9);
    }
}
