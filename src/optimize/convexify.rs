//! Making the SQP's Hessian model convex without changing its step.
//!
//! The per-interval blocks of the pacing Lagrangian are indefinite (a faster
//! interval end is worth less time than the power it costs, in one
//! direction) while the Hessian reduced to the linearised dynamics is
//! positive definite. Adding ρ·J_Aᵀ J_A, J_A the equality rows and the
//! inequalities expected to stay active, leaves the QP's minimiser unchanged
//! — on J_A d = −c_A the added term is the constant ρ|c_A|² — and for ρ
//! large enough makes the whole matrix positive definite, which a banded
//! Cholesky factorisation confirms.

use super::qp::Triplets;

/// The augmented Hessian (upper triangle) and the ρ used.
#[derive(Debug, Clone)]
pub struct Augmented {
    pub upper: Triplets,
    pub rho: f64,
}

/// Smallest Cholesky pivot accepted, relative to H's largest diagonal entry.
const PIVOT_FLOOR: f64 = 1e-9;

/// H + ρ·J_Aᵀ J_A for the smallest ρ in {0, 10⁻³, 10⁻², …, 10⁹} whose sum
/// factors. `upper` is H's upper triangle; J_A are the rows of `jacobian`
/// marked in `augmented` — the equalities and the inequalities expected to
/// stay active, whose linearisations the QP step keeps fixed too.
/// `position[i]` is variable i's place in an ordering that makes the matrix
/// banded. `None` when no ρ works (the reduced Hessian itself is not
/// positive definite).
pub fn augment(n: usize, upper: &Triplets, jacobian: &Triplets, augmented: &[bool], position: &[usize]) -> Option<Augmented> {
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
    let band = upper.entries().chain(gram.entries()).fold(0, |w, (r, c, _)| w.max(position[r].abs_diff(position[c])));
    // Pivots are judged against H's own scale: ρ·J_AᵀJ_A adds nothing along
    // the directions the dynamics leave free.
    let scale = diagonal_scale(n, upper);
    let rhos = std::iter::once(0.0).chain((-3..=9).map(|e| 10f64.powi(e)));
    for rho in rhos {
        let mut sum = upper.clone();
        for (r, c, v) in gram.entries() {
            sum.push(r, c, rho * v);
        }
        if band_cholesky_succeeds(n, &sum, position, band, scale) {
            return Some(Augmented { upper: sum, rho });
        }
    }
    None
}

/// Largest diagonal entry (in size) of the n×n matrix given by its upper
/// triangle, at least 1e-300.
fn diagonal_scale(n: usize, upper: &Triplets) -> f64 {
    let mut diag = vec![0.0_f64; n];
    for (r, _, v) in upper.entries().filter(|e| e.0 == e.1) {
        diag[r] += v;
    }
    diag.into_iter().fold(1e-300_f64, |m, v| m.max(v.abs()))
}

/// Whether the symmetric matrix with upper triangle `upper`, reordered by
/// `position`, has a Cholesky factor with every pivot above `PIVOT_FLOOR·scale`.
fn band_cholesky_succeeds(n: usize, upper: &Triplets, position: &[usize], band: usize, scale: f64) -> bool {
    let w = band + 1;
    // a[i][d] = M[i][i − d] in the new order, d = 0..=band (lower band).
    let mut a = vec![0.0; n * w];
    for (r, c, v) in upper.entries() {
        let (i, j) = (position[r].max(position[c]), position[r].min(position[c]));
        a[i * w + (i - j)] += v;
    }
    for i in 0..n {
        for d in (0..=band.min(i)).rev() {
            let j = i - d;
            // L[i][j] = (M[i][j] − Σ_k L[i][k]·L[j][k]) / L[j][j], k over the
            // shared band i − band ≤ k < j (so j − k ≤ band as well).
            let mut s = a[i * w + d];
            for k in i.saturating_sub(band)..j {
                s -= a[i * w + (i - k)] * a[j * w + (j - k)];
            }
            if d == 0 {
                if s <= PIVOT_FLOOR * scale {
                    return false;
                }
                a[i * w] = s.sqrt();
            } else {
                a[i * w + d] = s / a[j * w];
            }
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn upper(entries: &[(usize, usize, f64)]) -> Triplets {
        let mut t = Triplets::default();
        for &(r, c, v) in entries {
            t.push(r, c, v);
        }
        t
    }

    #[test]
    fn cholesky_tells_definite_from_indefinite() {
        let identity: Vec<usize> = (0..3).collect();
        let definite = upper(&[(0, 0, 4.0), (0, 1, 1.0), (1, 1, 3.0), (1, 2, 1.0), (2, 2, 2.0)]);
        assert!(band_cholesky_succeeds(3, &definite, &identity, 1, 4.0));
        let indefinite = upper(&[(0, 0, 1.0), (0, 1, 2.0), (1, 1, 1.0), (2, 2, 1.0)]);
        assert!(!band_cholesky_succeeds(3, &indefinite, &identity, 1, 1.0));
    }

    /// H = diag(1, −1) is indefinite but positive on the constraint x₁ = 0:
    /// adding ρ·e₁e₁ᵀ with ρ > 1 makes it definite.
    #[test]
    fn augmentation_fixes_a_hessian_that_is_definite_on_the_constraints() {
        let h = upper(&[(0, 0, 1.0), (1, 1, -1.0)]);
        let j = upper(&[(0, 1, 1.0)]);
        let aug = augment(2, &h, &j, &[true], &[0, 1]).expect("some ρ works");
        assert!(aug.rho > 1.0, "{}", aug.rho);
        // Without the constraint nothing works.
        assert!(augment(2, &h, &Triplets::default(), &[], &[0, 1]).is_none());
    }
}
