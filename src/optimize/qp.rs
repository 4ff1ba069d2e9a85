//! The quadratic subproblem of the SQP, handed to clarabel:
//! min ½ dᵀHd + gᵀd  s.t.  A_eq d = b_eq,  A_in d ≤ b_in.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT};

/// A sparse matrix being assembled entry by entry; repeated entries add up.
#[derive(Debug, Clone, Default)]
pub struct Triplets {
    pub rows: Vec<usize>,
    pub cols: Vec<usize>,
    pub values: Vec<f64>,
}

impl Triplets {
    pub fn push(&mut self, row: usize, col: usize, value: f64) {
        if value != 0.0 {
            self.rows.push(row);
            self.cols.push(col);
            self.values.push(value);
        }
    }

    /// Every entry as (row, column, value), repeats included.
    pub fn entries(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        self.rows.iter().zip(&self.cols).zip(&self.values).map(|((&r, &c), &v)| (r, c, v))
    }

    /// y += M·x for the matrix these entries describe.
    pub fn mul_add(&self, x: &[f64], y: &mut [f64]) {
        for (r, c, v) in self.entries() {
            y[r] += v * x[c];
        }
    }

    /// y += Mᵀ·x.
    pub fn mul_transpose_add(&self, x: &[f64], y: &mut [f64]) {
        for (r, c, v) in self.entries() {
            y[c] += v * x[r];
        }
    }
}

/// A matrix from its (row, column, value) entries, as [`Triplets::push`] takes them.
impl FromIterator<(usize, usize, f64)> for Triplets {
    fn from_iter<I: IntoIterator<Item = (usize, usize, f64)>>(entries: I) -> Self {
        let mut t = Triplets::default();
        for (r, c, v) in entries {
            t.push(r, c, v);
        }
        t
    }
}

/// The QP's answer: the step and the multipliers of the equality rows, then
/// of the inequality rows (≥ 0), in the sign convention ∇f + Aᵀz = 0.
#[derive(Debug, Clone)]
pub struct QpSolution {
    pub step: Vec<f64>,
    pub multipliers: Vec<f64>,
    pub iterations: u32,
}

/// Why a QP gave no step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpFailure {
    /// The linearised constraints admit no step.
    Infeasible,
    /// Clarabel stopped for another reason (iterations, numerics).
    Other(SolverStatus),
}

/// Solves the QP. `hessian` holds the upper triangle (col ≥ row) of H;
/// `constraints` has the `n_eq` equality rows first, then the inequalities.
pub fn solve(
    n: usize,
    hessian: &Triplets,
    gradient: &[f64],
    constraints: &Triplets,
    rhs: &[f64],
    n_eq: usize,
) -> Result<QpSolution, QpFailure> {
    let m = rhs.len();
    let p = CscMatrix::new_from_triplets(n, n, hessian.rows.clone(), hessian.cols.clone(), hessian.values.clone());
    let a = CscMatrix::new_from_triplets(m, n, constraints.rows.clone(), constraints.cols.clone(), constraints.values.clone());
    let cones = [ZeroConeT(n_eq), NonnegativeConeT(m - n_eq)];
    // Without iterative refinement the KKT solves are a third cheaper and
    // accurate enough for these well-scaled QPs; should clarabel stop short
    // without it, the QP is solved again with it.
    let attempt = |refine: bool| {
        let settings = DefaultSettings { verbose: false, max_iter: 100, iterative_refinement_enable: refine, ..DefaultSettings::default() };
        let mut solver =
            DefaultSolver::new(&p, gradient, &a, rhs, &cones, settings).map_err(|_| QpFailure::Other(SolverStatus::NumericalError))?;
        solver.solve();
        Ok(solver.solution)
    };
    let first = attempt(false)?;
    if matches!(first.status, SolverStatus::Solved | SolverStatus::PrimalInfeasible) {
        return answer(&first);
    }
    answer(&attempt(true)?)
}

/// The QP's answer from a solution clarabel finished with.
fn answer(solution: &clarabel::solver::DefaultSolution<f64>) -> Result<QpSolution, QpFailure> {
    match solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            Ok(QpSolution { step: solution.x.clone(), multipliers: solution.z.clone(), iterations: solution.iterations })
        }
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => Err(QpFailure::Infeasible),
        other => Err(QpFailure::Other(other)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// min ½(3x² + 2y²) − x − y  s.t.  x + y = 1, x ≤ 0.3: the bound is active.
    #[test]
    fn solves_a_small_qp_with_its_multipliers() {
        let h: Triplets = [(0, 0, 3.0), (1, 1, 2.0)].into_iter().collect();
        let a: Triplets = [(0, 0, 1.0), (0, 1, 1.0), (1, 0, 1.0)].into_iter().collect();
        let sol = solve(2, &h, &[-1.0, -1.0], &a, &[1.0, 0.3], 1).expect("solved");
        assert!((sol.step[0] - 0.3).abs() < 1e-7 && (sol.step[1] - 0.7).abs() < 1e-7, "{:?}", sol.step);
        // Stationarity: 2·0.7 − 1 + λ = 0 → λ = −0.4; 3·0.3 − 1 + λ + μ = 0 → μ = 0.5.
        assert!((sol.multipliers[0] + 0.4).abs() < 1e-6 && (sol.multipliers[1] - 0.5).abs() < 1e-6, "{:?}", sol.multipliers);
    }

    #[test]
    fn reports_infeasible_constraints() {
        let h = Triplets::default();
        let a: Triplets = [(0, 0, 1.0), (1, 0, -1.0)].into_iter().collect();
        // x ≤ −1 and x ≥ 1.
        assert_eq!(solve(1, &h, &[0.0], &a, &[-1.0, -1.0], 0).err(), Some(QpFailure::Infeasible));
    }
}
