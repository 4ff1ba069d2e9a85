//! The W′ balance rows of the pacing NLP: the Skiba step in a smooth form
//! with its partials, and the branches that model its kink at CP.

use super::terms::Terms;
use super::{BALANCE_SCALE_J, POWER_SCALE_W, PacingNlp, Point, Row, Var};
use crate::sim::WPrime;

/// How the NLP models the Skiba step's kink at CP.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kink {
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
pub(crate) enum Branch {
    /// P ≥ CP: W′ falls linearly (recovery power 0).
    Depletion,
    /// P ≤ CP: W′ recovers exponentially (recovery power CP − P).
    Recovery,
}

/// The W′ balance after one interval and its first and second partials in
/// the start balance b, the power P, the recovery power r and the duration τ.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct BalanceStep {
    pub(super) value: f64,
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
pub(super) fn balance_step(wp: &WPrime, b0: f64, p: f64, r: f64, tau: f64) -> BalanceStep {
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

impl PacingNlp<'_> {
    /// Row [`Row::Balance`] of interval `i`: the balance at boundary i + 1
    /// is the step from boundary i ([`balance_step`], its recovery power
    /// tied to CP − P on a recovery branch).
    pub(super) fn balance_row(&self, pt: &Point, i: usize) -> Terms {
        use Var::{Balance, Power, Recovery, Time};
        let wp = self.limits.w_prime.unwrap_or(WPrime { cp_w: 0.0, w_prime_j: 1.0 });
        let tau = pt.times_s[i + 1] - pt.times_s[i];
        let mut s = balance_step(&wp, pt.balances_j[i], pt.powers_w[i], pt.recovery_w[i], tau);
        if self.branches.get(i) == Some(&Branch::Recovery) {
            s = s.with_recovery_tied_to_power();
        }
        Terms::new(s.value - pt.balances_j[i + 1])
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

    /// How this NLP models the W′ kink.
    pub(crate) fn kink(&self) -> Kink {
        if self.smooth { Kink::Smooth } else { Kink::Branches }
    }

    /// Puts every interval on the W′ branch its power lies on.
    pub(crate) fn set_branches(&mut self, powers_w: &[f64]) {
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
    pub(crate) fn pressing_branches(
        &self,
        x: &[f64],
        constraints: &[f64],
        multipliers: &[f64],
        active: f64,
        floor: f64,
    ) -> Vec<(usize, usize)> {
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
    pub(crate) fn branches(&self) -> &[Branch] {
        &self.branches
    }

    /// Puts the intervals on these W′ branches (from an earlier solve).
    pub(crate) fn restore_branches(&mut self, branches: &[Branch]) {
        self.branches = branches.to_vec();
        self.last = None;
    }

    /// Moves interval `i` to the other W′ branch.
    pub(crate) fn flip_branch(&mut self, i: usize) {
        self.branches[i] = match self.branches[i] {
            Branch::Depletion => Branch::Recovery,
            Branch::Recovery => Branch::Depletion,
        };
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problem::Limits;
    use crate::sim::Shooter;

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
