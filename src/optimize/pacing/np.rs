//! The normalized-power integral ∫ Pbar30(t)⁴ dt of docs/model.md as a function of
//! the NLP's boundary states, with exact first and second derivatives: the
//! increment over one cue interval, for the NP state rows of the pacing NLP.
//!
//! Over interval i the work done is W(t) = e_i + P_i·(t − t_i). Past 30 s,
//! Pbar30(t) = (W(t) − W(t − 30))/30 is linear between the knots t_j + 30,
//! so each piece integrates exactly as L·(y₀⁴ + y₀³y₁ + y₀²y₁² + y₀y₁³ + y₁⁴)/5.
//! In the first 30 s, Pbar30(t) = W(t)/t, integrated by 5-point
//! Gauss–Legendre on pieces of at most 1 s (as the plan's figures are).

use super::terms::Terms;
use super::{Point, Var};
use crate::sim::metrics::WINDOW_S;

/// ∫ over one piece where Pbar runs linearly from y₀ to y₁ over length L.
fn linear_piece(y0: &Terms, y1: &Terms, length: &Terms) -> Terms {
    let (a, b, l) = (y0.value, y1.value, length.value);
    let q = (a.powi(4) + a.powi(3) * b + a * a * b * b + a * b.powi(3) + b.powi(4)) / 5.0;
    let qa = (4.0 * a.powi(3) + 3.0 * a * a * b + 2.0 * a * b * b + b.powi(3)) / 5.0;
    let qb = (a.powi(3) + 2.0 * a * a * b + 3.0 * a * b * b + 4.0 * b.powi(3)) / 5.0;
    let qaa = (12.0 * a * a + 6.0 * a * b + 2.0 * b * b) / 5.0;
    let qab = (3.0 * a * a + 4.0 * a * b + 3.0 * b * b) / 5.0;
    let qbb = (2.0 * a * a + 6.0 * a * b + 12.0 * b * b) / 5.0;
    Terms::compose([y0, y1, length], l * q, [l * qa, l * qb, q], [[l * qaa, l * qab, qa], [l * qab, l * qbb, qb], [qa, qb, 0.0]])
}

/// The boundary states of the point as functions.
struct States<'a> {
    pt: &'a Point,
}

impl States<'_> {
    fn t(&self, n: usize) -> Terms {
        Terms::var(Var::Time(n), self.pt.times_s[n])
    }
    fn e(&self, n: usize) -> Terms {
        Terms::var(Var::Work(n), self.pt.work_j[n])
    }
    fn p(&self, n: usize) -> Terms {
        Terms::var(Var::Power(n), self.pt.powers_w[n])
    }
    /// Work done by time `s` (a function of the states) within interval j.
    fn work_in(&self, j: usize, s: &Terms) -> Terms {
        self.e(j).sum(&self.p(j).mul(&s.clone().difference(&self.t(j))))
    }
}

/// ∫ over [t_i, t_{i+1}] of Pbar30(t)⁴ dt.
pub(super) fn interval_integral(pt: &Point, i: usize) -> Terms {
    let st = States { pt };
    let (t0, t1) = (pt.times_s[i], pt.times_s[i + 1]);
    let mut total = Terms::new(0.0);
    // The first 30 s: Pbar = W(t)/t, in the local variables (e_i, P_i, t_i, b).
    if t0 < WINDOW_S {
        let end = if t1 <= WINDOW_S { st.t(i + 1) } else { Terms::new(WINDOW_S) };
        let head = head_integral(pt.work_j[i], pt.powers_w[i], t0, end.value);
        let (e, p, t) = (st.e(i), st.p(i), st.t(i));
        total = total.sum(&Terms::compose([&e, &p, &t, &end], head.v, head.g, head.h));
    }
    // Full windows: pieces between the knots t_j + 30 inside [max(t_i, 30), t_{i+1}].
    if t1 > WINDOW_S {
        let mut cuts: Vec<(f64, Terms)> = vec![if t0 >= WINDOW_S { (t0, st.t(i)) } else { (WINDOW_S, Terms::new(WINDOW_S)) }];
        // Knots t_j + 30 inside the piece come from the boundaries 30 s back.
        for j in pt.times_s.partition_point(|&t| t + WINDOW_S <= cuts[0].0)..=i {
            let knot = pt.times_s[j] + WINDOW_S;
            if knot > cuts[0].0 && knot < t1 {
                cuts.push((knot, st.t(j).sum(&Terms::new(WINDOW_S))));
            }
        }
        cuts.push((t1, st.t(i + 1)));
        cuts.sort_by(|x, y| x.0.total_cmp(&y.0));
        for w in cuts.windows(2) {
            let ((av, a), (bv, b)) = (&w[0], &w[1]);
            if bv - av <= 0.0 {
                continue;
            }
            // The interval j that t − 30 lies in across this piece.
            let lag_mid = 0.5 * (av + bv) - WINDOW_S;
            let j = (pt.times_s.partition_point(|&x| x <= lag_mid) - 1).min(i);
            let pbar = |s: &Terms| {
                let lagged = s.clone().difference(&Terms::new(WINDOW_S));
                st.work_in(i, s).difference(&st.work_in(j, &lagged)).scaled(1.0 / WINDOW_S)
            };
            let (y0, y1, length) = (pbar(a).compact(), pbar(b).compact(), b.clone().difference(a).compact());
            total = total.sum(&linear_piece(&y0, &y1, &length));
        }
    }
    total.compact()
}

/// A number with its gradient and Hessian in four local variables.
#[derive(Debug, Clone, Copy)]
struct Dual4 {
    v: f64,
    g: [f64; 4],
    h: [[f64; 4]; 4],
}

impl Dual4 {
    fn constant(v: f64) -> Self {
        Self { v, g: [0.0; 4], h: [[0.0; 4]; 4] }
    }
    fn var(k: usize, v: f64) -> Self {
        let mut d = Self::constant(v);
        d.g[k] = 1.0;
        d
    }
    fn add(self, o: Self) -> Self {
        let mut r = self;
        r.v += o.v;
        for k in 0..4 {
            r.g[k] += o.g[k];
            for l in 0..4 {
                r.h[k][l] += o.h[k][l];
            }
        }
        r
    }
    fn scale(self, c: f64) -> Self {
        let mut r = self;
        r.v *= c;
        for k in 0..4 {
            r.g[k] *= c;
            for l in 0..4 {
                r.h[k][l] *= c;
            }
        }
        r
    }
    fn mul(self, o: Self) -> Self {
        let mut r = Self::constant(self.v * o.v);
        for k in 0..4 {
            r.g[k] = self.v * o.g[k] + o.v * self.g[k];
            for l in 0..4 {
                r.h[k][l] = self.v * o.h[k][l] + o.v * self.h[k][l] + self.g[k] * o.g[l] + o.g[k] * self.g[l];
            }
        }
        r
    }
    /// f(self) for a scalar f with derivatives f′ and f″.
    fn map(self, f: f64, df: f64, d2f: f64) -> Self {
        let mut r = Self::constant(f);
        for k in 0..4 {
            r.g[k] = df * self.g[k];
            for l in 0..4 {
                r.h[k][l] = df * self.h[k][l] + d2f * self.g[k] * self.g[l];
            }
        }
        r
    }
}

/// ∫ from a to b of ((e + P·(t − a))/t)⁴ dt by 5-point Gauss–Legendre on
/// pieces of at most 1 s, with derivatives in (e, P, a, b).
fn head_integral(e: f64, p: f64, a: f64, b: f64) -> Dual4 {
    let (e, p, a, b) = (Dual4::var(0, e), Dual4::var(1, p), Dual4::var(2, a), Dual4::var(3, b));
    let span = b.add(a.scale(-1.0));
    let chunks = (span.v.ceil() as usize).max(1);
    let mut total = Dual4::constant(0.0);
    for c in 0..chunks {
        let (f0, f1) = (c as f64 / chunks as f64, (c + 1) as f64 / chunks as f64);
        for (x, w) in GAUSS_5 {
            let phi = 0.5 * (f0 + f1) + 0.5 * x * (f1 - f0);
            let into = span.scale(phi);
            let t = a.add(into);
            let work = e.add(p.mul(into));
            let inv_t = t.map(1.0 / t.v, -1.0 / (t.v * t.v), 2.0 / t.v.powi(3));
            let r = work.mul(inv_t);
            let r4 = r.map(r.v.powi(4), 4.0 * r.v.powi(3), 12.0 * r.v * r.v);
            total = total.add(r4.mul(span).scale(0.5 * w * (f1 - f0)));
        }
    }
    total
}

/// 5-point Gauss–Legendre nodes and weights on [−1, 1].
const GAUSS_5: [(f64, f64); 5] = [
    (0.0, 0.568_888_888_888_888_9),
    (-0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (-0.906_179_845_938_664, 0.236_926_885_056_189_1),
    (0.906_179_845_938_664, 0.236_926_885_056_189_1),
];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::PowerTrace;

    /// The increments add up to the NP integral the plan's figures use.
    #[test]
    fn increments_add_up_to_the_normalized_power_integral() {
        let tau = [7.0, 9.0, 6.0, 8.5, 12.0, 5.0, 14.0, 6.5, 9.5];
        let p = [300.0, 250.0, 400.0, 200.0, 350.0, 280.0, 310.0, 150.0, 390.0];
        let pt = Point::of_trace(&tau, &p);
        let total: f64 = (0..tau.len()).map(|i| interval_integral(&pt, i).value).sum();
        let trace = PowerTrace::from_pieces(tau.iter().copied().zip(p.iter().copied()));
        let np = (total / trace.duration_s()).powf(0.25);
        assert!((np - trace.normalized_power_w()).abs() < 1e-9, "{np} vs {}", trace.normalized_power_w());
    }

    /// Gradient and Hessian of each increment against central differences of
    /// the value and of the gradient, in every state it depends on.
    #[test]
    fn increment_derivatives_match_finite_differences() {
        let tau = [7.0, 9.0, 6.0, 8.5, 12.0, 5.0, 14.0];
        let p = [300.0, 250.0, 400.0, 200.0, 350.0, 280.0, 310.0];
        let base = Point::of_trace(&tau, &p);
        for i in [0, 3, 4, 6] {
            let f = interval_integral(&base, i);
            // The start states t₀ = e₀ = 0 are fixed, not variables.
            let mut vars: Vec<Var> = f.grad.iter().map(|g| g.0).filter(|v| !matches!(v, Var::Time(0) | Var::Work(0))).collect();
            vars.sort_by_key(|v| format!("{v:?}"));
            vars.dedup();
            for &a in &vars {
                let h = match a {
                    Var::Power(_) => 1e-2,
                    Var::Work(_) => 1e-1,
                    _ => 1e-4,
                };
                let up = interval_integral(&base.nudged(a, h), i);
                let down = interval_integral(&base.nudged(a, -h), i);
                let fd = (up.value - down.value) / (2.0 * h);
                let g = f.first_partial(a);
                assert!((g - fd).abs() < 1e-6 * (1.0 + fd.abs()), "interval {i} ∂/∂{a:?}: {g} vs {fd}");
                for &b in &vars {
                    let fd2 = (up.first_partial(b) - down.first_partial(b)) / (2.0 * h);
                    let h2 = f.second_partial(a, b);
                    // Differences of gradients near 1e10 carry rounding of about 1e-16·|∇|/h.
                    let noise = 1e-14 * f.grad.iter().fold(0.0_f64, |m, g| m.max(g.1.abs())) / h;
                    assert!((h2 - fd2).abs() < 1e-4 * (1.0 + fd2.abs()) + noise, "interval {i} ∂²/∂{a:?}∂{b:?}: {h2} vs {fd2}");
                }
            }
        }
    }
}
