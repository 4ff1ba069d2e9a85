//! The default start speed's tie to the plan (docs/model.md): the rider
//! starts at the flat steady speed at the plan's own mean power, so a plan
//! that spends more on average also starts faster. The NLP rides from a
//! start speed it is given; the objective puts a price on the mean power so
//! that its optimum is the optimum of the problem with the start tied in.
//!
//! With a start v₀ = g(P̄(x)), the finish time's total gradient is
//! ∇ₓL + (∂L/∂v₀)·g′(P̄)·∇ₓP̄ (L the Lagrangian, ∂L/∂v₀ through the rows of
//! the first interval). The objective is t_K + c·(P̄ − P̄_ref) with
//! c = (∂L/∂v₀)·g′ and P̄_ref the mean power where c was last priced, at
//! every accepted point: there it is the finish time, and at a KKT point of
//! it the plan is one of the tied problem. (Where a mean-power limit binds,
//! every plan's mean, and so its start, is the same: the price changes no
//! optimum, only the limit's multiplier.)

use super::layout::{Layout, Point, Var};
use crate::optimize::qp::Triplets;

/// The price on mean power, s per W (negative: more mean power, a faster
/// start), and the mean power where it was set, W.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct MeanPowerPrice {
    pub(super) s_per_w: f64,
    pub(super) reference_w: f64,
}

/// Half the power step of the central difference for g′, W.
const SLOPE_STEP_W: f64 = 0.5;

impl MeanPowerPrice {
    /// The price at a point with mean power `mean_w`, where the rows of the
    /// first interval move with the start speed by `partials` (row, ∂c/∂v₀
    /// in the rows' scaled units per m/s) under `multipliers`, and the
    /// start speed is `steady(P̄)`.
    pub(super) fn at(mean_w: f64, partials: &[(usize, f64)], multipliers: &[f64], steady: impl Fn(f64) -> f64) -> Self {
        let dl_dv0: f64 = partials.iter().map(|&(r, d)| multipliers[r] * d).sum();
        let slope = (steady(mean_w + SLOPE_STEP_W) - steady(mean_w - SLOPE_STEP_W)) / (2.0 * SLOPE_STEP_W);
        let s_per_w = dl_dv0 * slope;
        Self { s_per_w: if s_per_w.is_finite() { s_per_w } else { 0.0 }, reference_w: mean_w }
    }

    /// The objective at `pt`: its finish time, priced.
    pub(super) fn objective(&self, pt: &Point) -> f64 {
        pt.times_s[pt.times_s.len() - 1] + self.s_per_w * (pt.mean_power_w() - self.reference_w)
    }

    /// The objective's gradient at `pt`, in the layout's scaled columns:
    /// P̄ = Σ P_k (t_(k+1) − t_k) / t_K.
    pub(super) fn gradient(&self, pt: &Point, layout: &Layout) -> Vec<f64> {
        let k = pt.powers_w.len();
        let finish_s = pt.times_s[k];
        let mut gradient = vec![0.0; layout.dimension()];
        let mut add = |var: Var, partial: f64| {
            if let Some(c) = layout.col(var) {
                gradient[c] += partial * layout.unit(var);
            }
        };
        add(Var::Time(k), 1.0);
        if self.s_per_w != 0.0 {
            let c = self.s_per_w / finish_s;
            for i in 0..k {
                add(Var::Power(i), c * (pt.times_s[i + 1] - pt.times_s[i]));
                // t_i ends interval i − 1 and starts interval i.
                let before = if i == 0 { 0.0 } else { pt.powers_w[i - 1] };
                add(Var::Time(i), c * (before - pt.powers_w[i]));
            }
            add(Var::Time(k), c * (pt.powers_w[k - 1] - pt.mean_power_w()));
        }
        gradient
    }

    /// The objective's curvature at `pt`, added to the upper-triangle
    /// entries `h`: the price times ∂²P̄, ±1/t_K on each power and the two
    /// times that bound its interval, and the terms through the finish time
    /// (one dense column, last but for a few in the band order: small
    /// each, but together as large as the others along a change of every
    /// power at once).
    pub(super) fn add_hessian(&self, pt: &Point, layout: &Layout, h: &mut Triplets) {
        if self.s_per_w == 0.0 {
            return;
        }
        let k = pt.powers_w.len();
        let c = self.s_per_w / pt.times_s[k];
        for i in 0..k {
            let Some(pc) = layout.col(Var::Power(i)) else { continue };
            for (time, sign) in [(Var::Time(i), -1.0), (Var::Time(i + 1), 1.0)] {
                if let Some(tc) = layout.col(time) {
                    h.push(pc.min(tc), pc.max(tc), sign * c * layout.unit(Var::Power(i)));
                }
            }
        }
        // Through the finish time: P̄ = W/t_K.
        let Some(fc) = layout.col(Var::Time(k)) else { return };
        let d = c / pt.times_s[k];
        for i in 0..k {
            if let Some(pc) = layout.col(Var::Power(i)) {
                h.push(pc.min(fc), pc.max(fc), -d * (pt.times_s[i + 1] - pt.times_s[i]) * layout.unit(Var::Power(i)));
            }
            if let Some(tc) = layout.col(Var::Time(i)) {
                h.push(tc.min(fc), tc.max(fc), -d * (pt.powers_w[i - 1] - pt.powers_w[i]));
            }
        }
        h.push(fc, fc, -2.0 * d * (pt.powers_w[k - 1] - pt.mean_power_w()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_price_is_the_lagrangian_slope_times_the_steady_speed_slope() {
        // Two rows move with v₀ by 2 and −1; multipliers 3 and 4: ∂L/∂v₀ = 2.
        let steady = |p: f64| 0.01 * p + 5.0;
        let price = MeanPowerPrice::at(250.0, &[(0, 2.0), (2, -1.0)], &[3.0, 9.0, 4.0], steady);
        assert!((price.s_per_w - 2.0 * 0.01).abs() < 1e-12);
        assert_eq!(price.reference_w, 250.0);
    }

    #[test]
    fn the_gradient_is_the_objectives() {
        let pt = Point::of_trace(&[10.0, 20.0, 30.0], &[300.0, 200.0, 100.0]);
        let layout = Layout::new(3, 0, false, false, false, None);
        let price = MeanPowerPrice { s_per_w: -0.03, reference_w: 190.0 };
        let gradient = price.gradient(&pt, &layout);
        let h = 1e-4;
        for i in 0..3 {
            let (mut up, mut down) = (pt.clone(), pt.clone());
            up.powers_w[i] += h;
            down.powers_w[i] -= h;
            let fd = (price.objective(&up) - price.objective(&down)) / (2.0 * h) * layout.unit(Var::Power(i));
            assert!((fd - gradient[layout.col(Var::Power(i)).unwrap()]).abs() < 1e-6, "power {i}");
            let (mut up, mut down) = (pt.clone(), pt.clone());
            up.times_s[i + 1] += h;
            down.times_s[i + 1] -= h;
            let fd = (price.objective(&up) - price.objective(&down)) / (2.0 * h);
            assert!((fd - gradient[layout.col(Var::Time(i + 1)).unwrap()]).abs() < 1e-6, "time {}", i + 1);
        }
    }

    #[test]
    fn the_curvature_is_the_gradients_slope() {
        let pt = Point::of_trace(&[10.0, 20.0, 30.0], &[300.0, 200.0, 100.0]);
        let layout = Layout::new(3, 0, false, false, false, None);
        let price = MeanPowerPrice { s_per_w: -0.03, reference_w: 190.0 };
        let mut h = Triplets::default();
        price.add_hessian(&pt, &layout, &mut h);
        let entry = |a: usize, b: usize| h.entries().filter(|&(r, c, _)| (r, c) == (a.min(b), a.max(b))).map(|(_, _, v)| v).sum::<f64>();
        let step = 1e-4;
        let cols: Vec<(usize, Var)> = (0..3).map(Var::Power).chain((1..=3).map(Var::Time)).map(|v| (layout.col(v).unwrap(), v)).collect();
        for &(a, var) in &cols {
            let (mut up, mut down) = (pt.clone(), pt.clone());
            match var {
                Var::Power(i) => (up.powers_w[i] += step, down.powers_w[i] -= step),
                Var::Time(i) => (up.times_s[i] += step, down.times_s[i] -= step),
                _ => unreachable!(),
            };
            let scale = layout.unit(var) / (2.0 * step);
            let (g_up, g_down) = (price.gradient(&up, &layout), price.gradient(&down, &layout));
            for &(b, _) in &cols {
                let slope = (g_up[b] - g_down[b]) * scale;
                assert!((slope - entry(a, b)).abs() < 1e-8, "{var:?}, column {b}: {slope} against {}", entry(a, b));
            }
        }
    }

    #[test]
    fn the_priced_objective_is_the_finish_time_where_it_was_priced() {
        let pt = Point::of_trace(&[10.0, 20.0, 30.0], &[300.0, 200.0, 100.0]);
        let price = MeanPowerPrice { s_per_w: -0.03, reference_w: pt.mean_power_w() };
        assert!((price.objective(&pt) - 60.0).abs() < 1e-12);
        let lower = MeanPowerPrice { s_per_w: -0.03, reference_w: pt.mean_power_w() - 1.0 };
        assert!((lower.objective(&pt) - (60.0 - 0.03)).abs() < 1e-12);
    }
}
