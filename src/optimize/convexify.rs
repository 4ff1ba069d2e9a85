//! Making the SQP's Hessian model convex without changing its step.
//!
//! The per-interval blocks of the pacing Lagrangian are indefinite (a faster
//! interval end is worth less time than the power it costs, in one
//! direction) while the Hessian reduced to the linearised dynamics is
//! positive definite. Adding ρ·J_Aᵀ J_A, J_A the equality rows and the
//! inequalities expected to stay active, leaves the QP's minimiser unchanged
//! — on J_A d = −c_A the added term is the constant ρ|c_A|² — and for ρ
//! large enough makes the whole matrix positive definite, which a Cholesky
//! factorisation (within each row's envelope) confirms.
//!
//! Away from an optimum the reduced Hessian itself may curve down (a W′
//! balance's P·τ term, weighted by the value of W′ in time): then a
//! shift δ on the controls' diagonal alone, the smallest that makes the
//! sum factor, acts as a trust region on the controls
//! ([`Envelope::augment_shifted`]). Each QP attempt lays the matrices it
//! tests out once ([`Envelope`]), so that each ρ and δ tried costs a
//! factorisation only.

use super::qp::Triplets;

/// The augmented Hessian (upper triangle) and the ρ used.
#[derive(Debug, Clone)]
pub(crate) struct Augmented {
    pub(crate) upper: Triplets,
    pub(crate) rho: f64,
    /// The shift on the controls' diagonal ([`Envelope::augment_shifted`]; 0: none).
    pub(crate) shift: f64,
}

/// Smallest Cholesky pivot accepted, relative to H's largest diagonal entry.
const PIVOT_FLOOR: f64 = 1e-9;

/// The ρ tried, smallest first. Beyond 10⁴ (in the NLP's scaled units,
/// where H's entries are of order 1) a sum that factors is only ρ·J_AᵀJ_A
/// rounding over an indefinite H: clarabel then fails on the QP (seen at
/// 10⁹ on a 40 km NP + W′ plan), where the stand-in serves.
const RHO_LADDER: [f64; 9] = [0.0, 1e-3, 1e-2, 1e-1, 1.0, 1e1, 1e2, 1e3, 1e4];

/// The matrices H + δ·I_u + ρ·J_AᵀJ_A that one QP attempt's searches test,
/// laid out once: the envelope of their common pattern in the banded order,
/// H's values placed in it, and where each J_AᵀJ_A entry and each control's
/// diagonal goes. Each (ρ, δ) tried is then a fill and a factorisation.
/// Zeros in the envelope leave a Cholesky factor as it is, so one pattern
/// serves every rung, ρ = 0 included.
pub(crate) struct Envelope<'a> {
    upper: &'a Triplets,
    gram: &'a Triplets,
    controls: &'a [usize],
    /// Row i of the factor holds columns first[i]..=i from start[i] on.
    first: Vec<usize>,
    start: Vec<usize>,
    /// H placed in the envelope.
    base: Vec<f64>,
    /// Where each entry of `gram`, in order, and each control's diagonal goes.
    gram_slots: Vec<usize>,
    control_slots: Vec<usize>,
    /// H's diagonal, for the pivots' scale.
    diagonal: Vec<f64>,
}

impl<'a> Envelope<'a> {
    /// `upper` is H's upper triangle, `gram` J_AᵀJ_A ([`gram`]), `controls`
    /// the columns a shift may move ([`Envelope::augment_shifted`]);
    /// `position[i]` is variable i's place in an ordering that makes the
    /// matrix banded.
    pub(crate) fn new(n: usize, upper: &'a Triplets, gram: &'a Triplets, controls: &'a [usize], position: &[usize]) -> Self {
        let lower = |r: usize, c: usize| (position[r].max(position[c]), position[r].min(position[c]));
        let mut first: Vec<usize> = (0..n).collect();
        for (r, c, _) in upper.entries().chain(gram.entries()) {
            let (i, j) = lower(r, c);
            first[i] = first[i].min(j);
        }
        let mut start = Vec::with_capacity(n);
        let mut len = 0;
        for (i, &f) in first.iter().enumerate() {
            start.push(len);
            len += i - f + 1;
        }
        let slot = |r: usize, c: usize| {
            let (i, j) = lower(r, c);
            start[i] + j - first[i]
        };
        let mut base = vec![0.0; len];
        let mut diagonal = vec![0.0_f64; n];
        for (r, c, v) in upper.entries() {
            base[slot(r, c)] += v;
            if r == c {
                diagonal[r] += v;
            }
        }
        let gram_slots = gram.entries().map(|(r, c, _)| slot(r, c)).collect();
        let control_slots = controls.iter().map(|&c| slot(c, c)).collect();
        Envelope { upper, gram, controls, first, start, base, gram_slots, control_slots, diagonal }
    }

    /// H + ρ·J_AᵀJ_A for the smallest ρ of `RHO_LADDER` whose sum factors.
    /// The search starts at `hint` (the last iteration's ρ, which rarely
    /// changes) and moves down or up the ladder from there (see
    /// `ladder_search`): a sum that factors for one ρ factors for every
    /// larger one, so the answer is a scan from 0's, found with a
    /// factorisation or two. `None` when no ρ works (the reduced Hessian
    /// itself is not positive definite).
    pub(crate) fn augment(&self, hint: f64) -> Option<Augmented> {
        self.augment_at(0.0, hint)
    }

    /// H + δ·I_u + ρ·J_AᵀJ_A, I_u the identity on the controls, for the
    /// smallest δ of `SHIFT_LADDER` with which some ρ factors (and for it
    /// the smallest ρ, as [`Envelope::augment`]); the search starts at
    /// `shift_hint`. `None` also when there are no controls.
    /// For when H alone is not convex on the linearised dynamics (the
    /// problem curves down there): the controls fix the other variables
    /// through the equality rows, so δ on them alone is δ·I on the reduced
    /// Hessian, a trust region on the controls. The same δ on the states
    /// would also tie every later state to its present value, and so hold
    /// back the controls that move many of them (the powers early in a ride).
    pub(crate) fn augment_shifted(&self, (rho_hint, shift_hint): (f64, f64)) -> Option<Augmented> {
        if self.controls.is_empty() {
            return None;
        }
        ladder_search(&SHIFT_LADDER, shift_hint, |at| self.augment_at(SHIFT_LADDER[at], rho_hint))
    }

    /// The smallest ρ for the shift `shift` ([`Envelope::augment`]).
    fn augment_at(&self, shift: f64, hint: f64) -> Option<Augmented> {
        // Pivots are judged against the shifted H's own scale: ρ·J_AᵀJ_A
        // adds nothing along the directions the dynamics leave free.
        let mut diagonal = self.diagonal.clone();
        if shift != 0.0 {
            for &c in self.controls {
                diagonal[c] += shift;
            }
        }
        let scale = diagonal.into_iter().fold(1e-300_f64, |m, v| m.max(v.abs()));
        let mut l = Vec::with_capacity(self.base.len());
        let factors = |at: usize| {
            let rho = RHO_LADDER[at];
            l.clone_from(&self.base);
            if shift != 0.0 {
                for &s in &self.control_slots {
                    l[s] += shift;
                }
            }
            if rho != 0.0 {
                for (&s, v) in self.gram_slots.iter().zip(&self.gram.values) {
                    l[s] += rho * v;
                }
            }
            cholesky_in_place(&self.first, &self.start, &mut l, scale).then(|| self.assembled(shift, rho))
        };
        ladder_search(&RHO_LADDER, hint, factors)
    }

    /// H + δ·I_u + ρ·J_AᵀJ_A as triplets, for the QP.
    fn assembled(&self, shift: f64, rho: f64) -> Augmented {
        let mut sum = self.upper.clone();
        if shift != 0.0 {
            for &c in self.controls {
                sum.push(c, c, shift);
            }
        }
        for (r, c, v) in self.gram.entries() {
            sum.push(r, c, rho * v);
        }
        Augmented { upper: sum, rho, shift }
    }
}

/// The shifts δ on the controls' diagonal tried, smallest first (scaled
/// units: s per (100 W)², against interval curvatures of order 1).
const SHIFT_LADDER: [f64; 9] = [1e-3, 1e-2, 1e-1, 0.3, 1.0, 3.0, 1e1, 3e1, 1e2];

/// J_AᵀJ_A (upper triangle), J_A the rows of `jacobian` marked in
/// `augmented` — the equalities and the inequalities expected to stay
/// active, whose linearisations the QP step keeps fixed too.
pub(crate) fn gram(jacobian: &Triplets, augmented: &[bool]) -> Triplets {
    let mut by_row: Vec<Vec<(usize, f64)>> = vec![Vec::new(); augmented.len()];
    for (r, c, v) in jacobian.entries().filter(|e| augmented[e.0]) {
        by_row[r].push((c, v));
    }
    let mut gram = Triplets::default();
    for row in &by_row {
        for &(ca, va) in row {
            for &(cb, vb) in row {
                if ca <= cb {
                    gram.push(ca, cb, va * vb);
                }
            }
        }
    }
    gram
}

/// The `factors` answer for the smallest rung of `ladder` that factors,
/// given that every rung above one that factors factors too: from the
/// first rung at or above `hint`, down while the next smaller factors;
/// or, where the hint fails, the top rung says whether any does (one
/// factorisation, where the reduced Hessian curves down) and a bisection
/// between them finds the first.
fn ladder_search(ladder: &[f64], hint: f64, mut factors: impl FnMut(usize) -> Option<Augmented>) -> Option<Augmented> {
    let top = ladder.len() - 1;
    let mut at = ladder.iter().position(|&rung| rung >= hint).unwrap_or(top);
    match factors(at) {
        Some(mut found) => {
            while at > 0 {
                at -= 1;
                match factors(at) {
                    Some(smaller) => found = smaller,
                    None => break,
                }
            }
            Some(found)
        }
        None if at == top => None,
        None => {
            let mut found = factors(top)?;
            // `fails` fails and `works` factors.
            let (mut fails, mut works) = (at, top);
            while works - fails > 1 {
                let mid = (fails + works) / 2;
                match factors(mid) {
                    Some(smaller) => (found, works) = (smaller, mid),
                    None => fails = mid,
                }
            }
            Some(found)
        }
    }
}

/// Whether the symmetric matrix `l`, stored by rows within each row's
/// envelope (row i holds columns `first[i]..=i` from `start[i]` on, in the
/// banded order), has a Cholesky factor with every pivot above
/// `PIVOT_FLOOR·scale`; `l` is overwritten by the factor as far as it got.
/// The work is the sum of the squared row widths, and the few long rows
/// (30 s windows) cost only themselves.
fn cholesky_in_place(first: &[usize], start: &[usize], l: &mut [f64], scale: f64) -> bool {
    for i in 0..first.len() {
        let (fi, si) = (first[i], start[i]);
        for j in fi..=i {
            let (fj, sj) = (first[j], start[j]);
            // L[i][j] = (M[i][j] − Σ_k L[i][k]·L[j][k]) / L[j][j], k over both envelopes below j.
            let from = fi.max(fj);
            let dot: f64 = l[si + from - fi..si + j - fi].iter().zip(&l[sj + from - fj..sj + j - fj]).map(|(a, b)| a * b).sum();
            let s = l[si + j - fi] - dot;
            if j == i {
                if s <= PIVOT_FLOOR * scale {
                    return false;
                }
                l[si + j - fi] = s.sqrt();
            } else {
                l[si + j - fi] = s / l[sj + j - fj];
            }
        }
    }
    true
}

/// The positive semidefinite part of a small symmetric matrix (row-major
/// `n`×`n`, both triangles): its negative eigenvalues set to zero, the
/// eigenvectors kept. Cyclic Jacobi rotations; meant for the few-variable
/// curvature blocks of single constraint rows.
pub(crate) fn psd_part(matrix: &[f64], n: usize) -> Vec<f64> {
    let mut a = matrix.to_vec();
    let mut vectors = vec![0.0; n * n];
    for i in 0..n {
        vectors[i * n + i] = 1.0;
    }
    let scale = a.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
    if scale == 0.0 {
        return a;
    }
    for _sweep in 0..JACOBI_SWEEPS {
        let off: f64 = (0..n).flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j))).map(|(i, j)| a[i * n + j].powi(2)).sum();
        if off.sqrt() <= 1e-15 * scale {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[p * n + q];
                if apq.abs() <= 1e-300 {
                    continue;
                }
                // The rotation that zeroes a[p][q].
                let theta = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (akp, akq) = (a[k * n + p], a[k * n + q]);
                    a[k * n + p] = c * akp - s * akq;
                    a[k * n + q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (a[p * n + k], a[q * n + k]);
                    a[p * n + k] = c * apk - s * aqk;
                    a[q * n + k] = s * apk + c * aqk;
                }
                for k in 0..n {
                    let (vkp, vkq) = (vectors[k * n + p], vectors[k * n + q]);
                    vectors[k * n + p] = c * vkp - s * vkq;
                    vectors[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    // Σ max(λ, 0)·v vᵀ over the eigenpairs (columns of `vectors`).
    let mut out = vec![0.0; n * n];
    for e in 0..n {
        let lambda = a[e * n + e].max(0.0);
        if lambda == 0.0 {
            continue;
        }
        for i in 0..n {
            for j in 0..n {
                out[i * n + j] += lambda * vectors[i * n + e] * vectors[j * n + e];
            }
        }
    }
    out
}

/// Jacobi sweeps for [`psd_part`]; blocks of a handful of variables
/// converge in well under ten.
const JACOBI_SWEEPS: usize = 30;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_psd_part_drops_negative_eigenvalues_only() {
        // [[0, 1], [1, 0]] has eigenvalues ±1 with (1, ±1)/√2: its PSD part is ½[[1, 1], [1, 1]].
        let p = psd_part(&[0.0, 1.0, 1.0, 0.0], 2);
        for (got, want) in p.iter().zip([0.5, 0.5, 0.5, 0.5]) {
            assert!((got - want).abs() < 1e-12, "{p:?}");
        }
        // A definite matrix is kept.
        let m = [4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0];
        for (got, want) in psd_part(&m, 3).iter().zip(m) {
            assert!((got - want).abs() < 1e-12);
        }
        // diag(2, −3, 1) → diag(2, 0, 1).
        let d = psd_part(&[2.0, 0.0, 0.0, 0.0, -3.0, 0.0, 0.0, 0.0, 1.0], 3);
        for (got, want) in d.iter().zip([2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]) {
            assert!((got - want).abs() < 1e-12, "{d:?}");
        }
    }

    fn upper(entries: &[(usize, usize, f64)]) -> Triplets {
        entries.iter().copied().collect()
    }

    fn cholesky_succeeds(n: usize, upper: &Triplets, position: &[usize], scale: f64) -> bool {
        let none = Triplets::default();
        let envelope = Envelope::new(n, upper, &none, &[], position);
        let mut l = envelope.base.clone();
        cholesky_in_place(&envelope.first, &envelope.start, &mut l, scale)
    }

    fn augment(n: usize, h: &Triplets, gram: &Triplets, position: &[usize], hint: f64) -> Option<Augmented> {
        Envelope::new(n, h, gram, &[], position).augment(hint)
    }

    fn augment_shifted(
        n: usize,
        h: &Triplets,
        controls: &[usize],
        gram: &Triplets,
        position: &[usize],
        hints: (f64, f64),
    ) -> Option<Augmented> {
        Envelope::new(n, h, gram, controls, position).augment_shifted(hints)
    }

    #[test]
    fn cholesky_tells_definite_from_indefinite() {
        let identity: Vec<usize> = (0..3).collect();
        let definite = upper(&[(0, 0, 4.0), (0, 1, 1.0), (1, 1, 3.0), (1, 2, 1.0), (2, 2, 2.0)]);
        assert!(cholesky_succeeds(3, &definite, &identity, 4.0));
        let indefinite = upper(&[(0, 0, 1.0), (0, 1, 2.0), (1, 1, 1.0), (2, 2, 1.0)]);
        assert!(!cholesky_succeeds(3, &indefinite, &identity, 1.0));
    }

    /// H = diag(1, −1) is indefinite but positive on the constraint x₁ = 0:
    /// adding ρ·e₁e₁ᵀ with ρ > 1 makes it definite.
    #[test]
    fn augmentation_fixes_a_hessian_that_is_definite_on_the_constraints() {
        let h = upper(&[(0, 0, 1.0), (1, 1, -1.0)]);
        let j = upper(&[(0, 1, 1.0)]);
        let aug = augment(2, &h, &gram(&j, &[true]), &[0, 1], 0.0).expect("some ρ works");
        assert!(aug.rho > 1.0, "{}", aug.rho);
        // Without the constraint nothing works.
        assert!(augment(2, &h, &Triplets::default(), &[0, 1], 0.0).is_none());
    }

    /// The search from a hint finds what a scan from ρ = 0 finds, wherever
    /// it starts: diag(1, −c) + ρ·e₂e₂ᵀ is definite for ρ > c.
    #[test]
    fn the_rho_search_finds_the_smallest_rho_from_any_hint() {
        let j = upper(&[(0, 1, 1.0)]);
        for (c, smallest) in [(1.0, 10.0), (50.0, 100.0), (0.5, 1.0)] {
            let h = upper(&[(0, 0, 1.0), (1, 1, -c)]);
            for hint in RHO_LADDER.iter().copied().chain([5.0, 1e6]) {
                let aug = augment(2, &h, &gram(&j, &[true]), &[0, 1], hint).expect("some ρ works");
                assert_eq!(aug.rho, smallest, "c = {c}, hint {hint}");
            }
        }
        // Past the ladder's top: none.
        let h = upper(&[(0, 0, 1.0), (1, 1, -1e5)]);
        assert!(augment(2, &h, &gram(&j, &[true]), &[0, 1], 1.0).is_none());
    }

    /// u a control, s = u a state: H = diag(−2, 0.5) curves down along the
    /// dynamics (reduced Hessian −1.5), which no ρ fixes and a shift δ > 1.5
    /// on u alone does; the search finds the smallest such rung from any hint.
    #[test]
    fn a_shift_on_the_controls_fixes_a_hessian_that_curves_down_on_the_dynamics() {
        let h = upper(&[(0, 0, -2.0), (1, 1, 0.5)]);
        let j = upper(&[(0, 0, -1.0), (0, 1, 1.0)]);
        assert!(augment(2, &h, &gram(&j, &[true]), &[0, 1], 0.0).is_none());
        for hint in SHIFT_LADDER.iter().copied().chain([0.0, 1e6]) {
            let aug = augment_shifted(2, &h, &[0], &gram(&j, &[true]), &[0, 1], (0.0, hint)).expect("some shift works");
            assert_eq!(aug.shift, 3.0, "hint {hint}");
        }
        assert!(augment_shifted(2, &h, &[], &gram(&j, &[true]), &[0, 1], (0.0, 1.0)).is_none());
    }

    /// A long row (first and last variable coupled) inside an otherwise
    /// tridiagonal matrix, in either order: definite while the coupling is
    /// weak, not once its 2×2 minor [[4, a], [a, 4]] is indefinite.
    #[test]
    fn the_envelope_cholesky_handles_a_long_row() {
        let matrix = |a: f64| {
            let mut entries: Vec<(usize, usize, f64)> = (0..5).map(|i| (i, i, 4.0)).collect();
            entries.extend((0..4).map(|i| (i, i + 1, 1.0)));
            entries.push((0, 4, a));
            upper(&entries)
        };
        for position in [vec![0, 1, 2, 3, 4], vec![4, 3, 2, 1, 0]] {
            assert!(cholesky_succeeds(5, &matrix(1.0), &position, 4.0));
            assert!(!cholesky_succeeds(5, &matrix(10.0), &position, 4.0));
        }
    }
}
