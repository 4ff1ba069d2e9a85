//! A function of the NLP's variables near a point — its value, gradient and
//! second partials — and the arithmetic (chain rule) that builds rows from
//! the states: the one derivative type of every row.

use super::Var;

/// Value, gradient and second partials at a point. `grad` lists
/// contributions (var, ∂f/∂var); `hess` lists contributions (a, b, v) to
/// the second partial ∂²f/∂a∂b, each unordered pair once or split between
/// its two orders. Repeated entries add up.
#[derive(Debug, Clone, Default)]
pub(crate) struct Terms {
    pub(crate) value: f64,
    pub(crate) grad: Vec<(Var, f64)>,
    pub(crate) hess: Vec<(Var, Var, f64)>,
}

impl Terms {
    /// A constant.
    pub(crate) fn new(value: f64) -> Self {
        Self { value, ..Self::default() }
    }

    /// One variable at its value (the fixed start states are dropped later,
    /// where variables become columns).
    pub(crate) fn var(var: Var, value: f64) -> Self {
        Self { value, grad: vec![(var, 1.0)], hess: Vec::new() }
    }

    /// With ∂f/∂var = `partial` added.
    pub(crate) fn d(mut self, var: Var, partial: f64) -> Self {
        self.grad.push((var, partial));
        self
    }

    /// With ∂²f/∂a∂b = `partial` added.
    pub(crate) fn dd(mut self, a: Var, b: Var, partial: f64) -> Self {
        self.hess.push((a, b, partial));
        self
    }

    pub(crate) fn scaled(mut self, c: f64) -> Self {
        self.value *= c;
        self.grad.iter_mut().for_each(|g| g.1 *= c);
        self.hess.iter_mut().for_each(|h| h.2 *= c);
        self
    }

    fn plus(mut self, other: &Self, sign: f64) -> Self {
        self.value += sign * other.value;
        self.grad.extend(other.grad.iter().map(|&(v, g)| (v, sign * g)));
        self.hess.extend(other.hess.iter().map(|&(a, b, h)| (a, b, sign * h)));
        self
    }

    pub(crate) fn sum(self, other: &Self) -> Self {
        self.plus(other, 1.0)
    }

    pub(crate) fn difference(self, other: &Self) -> Self {
        self.plus(other, -1.0)
    }

    /// f(u₁, …, u_N) from its value, gradient and Hessian in the u's (chain
    /// rule). Σ_kl h_kl ∇u_k ∇u_lᵀ lists every off-diagonal pair in both
    /// orders, so each of those contributions is halved.
    pub(crate) fn compose<const N: usize>(u: [&Self; N], value: f64, grad: [f64; N], hess: [[f64; N]; N]) -> Self {
        let mut out = Self::new(value);
        for k in 0..N {
            out.grad.extend(u[k].grad.iter().map(|&(v, g)| (v, grad[k] * g)));
            out.hess.extend(u[k].hess.iter().map(|&(a, b, h)| (a, b, grad[k] * h)));
            for l in 0..N {
                if hess[k][l] == 0.0 {
                    continue;
                }
                for &(a, ga) in &u[k].grad {
                    for &(b, gb) in &u[l].grad {
                        let v = hess[k][l] * ga * gb;
                        out.hess.push((a, b, if a == b { v } else { 0.5 * v }));
                    }
                }
            }
        }
        out
    }

    pub(crate) fn mul(&self, other: &Self) -> Self {
        Self::compose([self, other], self.value * other.value, [other.value, self.value], [[0.0, 1.0], [1.0, 0.0]])
    }

    /// The same function with repeated gradient and (ordered) Hessian entries summed.
    pub(crate) fn compact(mut self) -> Self {
        self.grad.sort_unstable_by_key(|e| e.0);
        self.grad.dedup_by(|later, kept| {
            let same = later.0 == kept.0;
            if same {
                kept.1 += later.1;
            }
            same
        });
        self.hess.sort_unstable_by_key(|e| (e.0, e.1));
        self.hess.dedup_by(|later, kept| {
            let same = later.0 == kept.0 && later.1 == kept.1;
            if same {
                kept.2 += later.2;
            }
            same
        });
        self
    }

    /// ∂f/∂var, all contributions summed.
    #[cfg(test)]
    pub(crate) fn first_partial(&self, var: Var) -> f64 {
        self.grad.iter().filter(|g| g.0 == var).map(|g| g.1).sum()
    }

    /// ∂²f/∂a∂b, all contributions (in either order) summed.
    #[cfg(test)]
    pub(crate) fn second_partial(&self, a: Var, b: Var) -> f64 {
        self.hess.iter().filter(|h| (h.0, h.1) == (a, b) || (a != b && (h.0, h.1) == (b, a))).map(|h| h.2).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// x·y and (x·y)·x at (2, 3): value, gradient and second partials.
    #[test]
    fn products_follow_the_chain_rule() {
        let (x, y) = (Terms::var(Var::Power(0), 2.0), Terms::var(Var::Time(1), 3.0));
        let xy = x.mul(&y).compact();
        assert_eq!(xy.value, 6.0);
        assert_eq!((xy.first_partial(Var::Power(0)), xy.first_partial(Var::Time(1))), (3.0, 2.0));
        assert_eq!(xy.second_partial(Var::Power(0), Var::Time(1)), 1.0);
        assert_eq!(xy.second_partial(Var::Time(1), Var::Power(0)), 1.0);
        assert_eq!(xy.second_partial(Var::Power(0), Var::Power(0)), 0.0);
        // x²y: ∂²/∂x² = 2y = 6, ∂²/∂x∂y = 2x = 4.
        let x2y = xy.mul(&x).compact();
        assert_eq!(x2y.value, 12.0);
        assert_eq!(x2y.second_partial(Var::Power(0), Var::Power(0)), 6.0);
        assert_eq!(x2y.second_partial(Var::Power(0), Var::Time(1)), 4.0);
    }
}
