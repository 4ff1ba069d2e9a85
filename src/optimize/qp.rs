//! The quadratic subproblem of the SQP, handed to clarabel:
//! min ½ dᵀHd + gᵀd  s.t.  A_eq d = b_eq,  A_in d ≤ b_in.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT};

/// A sparse matrix being assembled entry by entry; repeated entries add up.
#[derive(Debug, Clone, Default)]
pub(crate) struct Triplets {
    pub(crate) rows: Vec<usize>,
    pub(crate) cols: Vec<usize>,
    pub(crate) values: Vec<f64>,
}

impl Triplets {
    pub(crate) fn push(&mut self, row: usize, col: usize, value: f64) {
        if value != 0.0 {
            self.rows.push(row);
            self.cols.push(col);
            self.values.push(value);
        }
    }

    /// Every entry as (row, column, value), repeats included.
    pub(crate) fn entries(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        self.rows.iter().zip(&self.cols).zip(&self.values).map(|((&r, &c), &v)| (r, c, v))
    }

    /// y += M·x for the matrix these entries describe.
    pub(crate) fn mul_add(&self, x: &[f64], y: &mut [f64]) {
        for (r, c, v) in self.entries() {
            y[r] += v * x[c];
        }
    }

    /// The `rows` × `cols` matrix in compressed columns, rows sorted within
    /// each column and repeats summed in the order they were pushed (as
    /// clarabel's own `new_from_triplets` does, bit for bit). A counting sort
    /// by column, then each short column by row: a third of the cost of one
    /// sort of all the entries.
    pub(crate) fn compressed(&self, rows: usize, cols: usize) -> CscMatrix<f64> {
        let mut start = vec![0; cols + 1];
        for &c in &self.cols {
            start[c + 1] += 1;
        }
        for c in 0..cols {
            start[c + 1] += start[c];
        }
        let mut next = start.clone();
        let mut order = vec![0; self.values.len()];
        for (k, &c) in self.cols.iter().enumerate() {
            order[next[c]] = k;
            next[c] += 1;
        }
        let (mut colptr, mut rowval, mut nzval) =
            (Vec::with_capacity(cols + 1), Vec::with_capacity(order.len()), Vec::with_capacity(order.len()));
        colptr.push(0);
        for c in 0..cols {
            let column = &mut order[start[c]..start[c + 1]];
            column.sort_by_key(|&k| self.rows[k]);
            let first = rowval.len();
            for &k in column.iter() {
                let r = self.rows[k];
                debug_assert!(r < rows, "row {r} of {rows}");
                if rowval.len() > first && rowval.last() == Some(&r) {
                    *nzval.last_mut().expect("an entry") += self.values[k];
                } else {
                    rowval.push(r);
                    nzval.push(self.values[k]);
                }
            }
            colptr.push(rowval.len());
        }
        CscMatrix::new(rows, cols, colptr, rowval, nzval)
    }

    /// y += Mᵀ·x.
    pub(crate) fn mul_transpose_add(&self, x: &[f64], y: &mut [f64]) {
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
pub(crate) struct QpSolution {
    pub(crate) step: Vec<f64>,
    pub(crate) multipliers: Vec<f64>,
    pub(crate) iterations: u32,
}

/// Why a QP gave no step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum QpFailure {
    /// The linearised constraints admit no step.
    Infeasible,
    /// Clarabel stopped for another reason (iterations, numerics).
    Other(SolverStatus),
}

/// Solves the QP. `hessian` holds the upper triangle (col ≥ row) of H;
/// `constraints` has the `n_eq` equality rows first, then the inequalities.
pub(crate) fn solve(
    n: usize,
    hessian: &Triplets,
    gradient: &[f64],
    constraints: &Triplets,
    rhs: &[f64],
    n_eq: usize,
) -> Result<QpSolution, QpFailure> {
    let m = rhs.len();
    let p = hessian.compressed(n, n);
    let a = constraints.compressed(m, n);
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

    /// Columns in order, rows sorted, repeats summed: the matrix clarabel
    /// builds from the same entries.
    #[test]
    fn compresses_as_clarabel_does() {
        let t: Triplets = [(2, 1, 1.0), (0, 1, 2.0), (2, 1, 0.5), (1, 0, 3.0), (0, 3, 4.0), (2, 1, 0.25)].into_iter().collect();
        let ours = t.compressed(3, 4);
        let theirs = CscMatrix::new_from_triplets(3, 4, t.rows.clone(), t.cols.clone(), t.values.clone());
        assert_eq!((ours.colptr.clone(), ours.rowval.clone()), (vec![0, 1, 3, 3, 4], vec![1, 0, 2, 0]));
        assert_eq!(ours.nzval, vec![3.0, 2.0, 1.75, 4.0]);
        assert_eq!((ours.colptr, ours.rowval, ours.nzval), (theirs.colptr, theirs.rowval, theirs.nzval));
    }

    #[test]
    fn reports_infeasible_constraints() {
        let h = Triplets::default();
        let a: Triplets = [(0, 0, 1.0), (1, 0, -1.0)].into_iter().collect();
        // x ≤ −1 and x ≥ 1.
        assert_eq!(solve(1, &h, &[0.0], &a, &[-1.0, -1.0], 0).err(), Some(QpFailure::Infeasible));
    }
}
