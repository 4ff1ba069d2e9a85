//! Sequential quadratic programming for a smooth NLP
//! min f(x) s.t. c_E(x) = 0, c_I(x) ≤ 0: each iteration linearises the
//! constraints, takes the step of a convex QP (solved by clarabel) and
//! globalises it with a backtracking line search on the weighted ℓ1 merit
//! function f + Σ ρ_r·|c_r| (equalities) + Σ ρ_r·max(0, c_r) (inequalities),
//! each weight ρ_r above its own row's multiplier, trying a rejected full
//! step once more after the NLP's second-order correction.

use super::convexify;
use super::qp::{self, QpFailure, Triplets};
use clarabel::solver::SolverStatus;

/// An NLP as the SQP sees it. Constraints come equality rows first, then
/// inequality rows (≤ 0).
pub(crate) trait Nlp {
    fn dimension(&self) -> usize;
    fn equality_count(&self) -> usize;
    fn inequality_count(&self) -> usize;
    /// Objective and constraint values at `x`; `None` outside the model's
    /// domain (a trial point where the rider would stall).
    fn values(&mut self, x: &[f64]) -> Option<Values>;
    /// Values at `x` where they will probably not be needed with
    /// derivatives (a step longer than the QP's): the SQP takes few of them.
    fn probe(&mut self, x: &[f64]) -> Option<Values> {
        self.values(x)
    }
    /// Values with first derivatives at `x`.
    fn derivatives(&mut self, x: &[f64]) -> Option<(Values, Derivatives)>;
    /// Multiplier estimates to start from (the first Hessian uses them).
    fn initial_multipliers(&self) -> Vec<f64> {
        vec![0.0; self.equality_count() + self.inequality_count()]
    }
    /// The Hessian of the Lagrangian f + zᵀc at `x`, z = `multipliers`
    /// (upper triangle; possibly indefinite — [`convexify::Envelope::augment`] makes
    /// it convex when it can).
    fn hessian(&mut self, x: &[f64], multipliers: &[f64]) -> Triplets;
    /// A positive-definite stand-in for the Hessian last returned by
    /// [`Nlp::hessian`] (with the same `multipliers`), for when no
    /// augmentation makes that one convex (built only then: it is the
    /// dearer of the two).
    fn stand_in(&mut self, multipliers: &[f64]) -> Triplets;
    /// The Hessian last returned by [`Nlp::hessian`] with only the
    /// constraint rows' own curvature made convex (through its positive
    /// semidefinite part), for when no augmentation makes the exact one
    /// convex, shifted on the [`Nlp::controls`] or not: the augmentation is
    /// tried on it before the stand-in.
    /// `None`: no such middle ground.
    fn partly_convex(&mut self, _multipliers: &[f64]) -> Option<Triplets> {
        None
    }
    /// The columns of the controls: the variables that, given the start,
    /// fix all the others through the equality rows (see
    /// [`convexify::Envelope::augment_shifted`]). Empty: no shift is tried.
    fn controls(&self) -> Vec<usize> {
        Vec::new()
    }
    /// Each variable's place in an ordering that makes the Hessian and the
    /// equality rows banded.
    fn band_position(&self) -> Vec<usize>;
    /// A second-order correction of the trial point `x`: a point nearby
    /// that satisfies the equality rows. A full step the line search rejects
    /// is tried once more from there (against the Maratos effect, where the
    /// curvature of the equalities makes an excellent step look bad).
    fn corrected(&mut self, _x: &[f64]) -> Option<Vec<f64>> {
        None
    }
    /// Updates the problem's parameters that follow the solution, at an
    /// accepted point `x` whose multipliers the step's QP estimates as
    /// `multipliers` (the SQP then asks for the values and derivatives at
    /// `x`, which must be those of the updated problem).
    fn refresh(&mut self, _x: &[f64], _multipliers: &[f64]) {}
    /// Whether inequality row `row` is local — it bounds a few neighbouring
    /// variables — so that leaving it out of a QP while it has slack cannot
    /// free the whole step (see `screened_qp`). Whole-ride rows are not.
    fn local_row(&self, _row: usize) -> bool {
        false
    }
    /// Whether local row `row` is left out of a QP by its slack alone, not
    /// also kept for how far the last step moved it: for rows that bind
    /// rarely and move a lot (the screened QP takes a row in again the
    /// moment a step would break it, so this costs at most a re-solve).
    fn screened_by_slack(&self, _row: usize) -> bool {
        false
    }
    /// A name for constraint row `row` in the iteration trace.
    fn row_label(&self, row: usize) -> String {
        row.to_string()
    }
    /// A name for variable `col` in the iteration trace.
    fn var_label(&self, col: usize) -> String {
        format!("x{col}")
    }
}

/// Objective and constraint values.
#[derive(Debug, Clone)]
pub(crate) struct Values {
    pub(crate) objective: f64,
    pub(crate) constraints: Vec<f64>,
}

/// First derivatives: ∇f and the constraint Jacobian.
#[derive(Debug, Clone)]
pub(crate) struct Derivatives {
    pub(crate) gradient: Vec<f64>,
    pub(crate) jacobian: Triplets,
}

/// SQP controls.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Settings {
    pub(crate) max_iterations: usize,
    /// Stop when the KKT residual (see [`kkt_residual`]) falls below this.
    pub(crate) tolerance: f64,
    /// When no step can improve the merit function any more (its decrease
    /// is lost in rounding), a residual below this still counts as converged.
    pub(crate) acceptable_tolerance: f64,
    /// Whether `x0` lies near the answer (a re-run after a small change of
    /// the model or its data): the first QP then leaves out rows on their
    /// slack alone, as later ones do, instead of taking in every row.
    pub(crate) warm_start: bool,
}

impl Settings {
    /// How a run that can make no more progress ends at `residual`:
    /// converged below the acceptable tolerance, stalled above it.
    fn stalled_at(&self, residual: f64) -> Status {
        if residual < self.acceptable_tolerance { Status::Converged } else { Status::LineSearchStalled }
    }
}

impl Default for Settings {
    fn default() -> Self {
        Self { max_iterations: 200, tolerance: 1e-6, acceptable_tolerance: 1e-5, warm_start: false }
    }
}

/// Why the SQP stopped: one named termination per way out of its loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Status {
    /// The KKT residual is below the tolerance (or below the acceptable
    /// one where no step can improve the merit function any more).
    Converged,
    /// The linearised constraints admit no step: the limits cannot be met
    /// from here (the QP solver proved its subproblem infeasible).
    Inconsistent,
    /// `max_iterations` ran out first.
    IterationLimit,
    /// No step along the QP's direction decreased the merit function.
    LineSearchStalled,
    /// Clarabel stopped on a subproblem for a reason of its own.
    QpFailed(SolverStatus),
    /// An accepted point could not be ridden again (the model's domain left:
    /// a stall, or a numerical failure of the interval maps).
    LeftDomain,
    /// The thread's deadline ([`super::cancel`]) passed.
    Cancelled,
}

/// The SQP's answer and the facts about how it was reached.
#[derive(Debug, Clone)]
pub(crate) struct Outcome {
    pub(crate) status: Status,
    pub(crate) x: Vec<f64>,
    pub(crate) multipliers: Vec<f64>,
    /// Constraint values at `x`.
    pub(crate) constraints: Vec<f64>,
    pub(crate) iterations: usize,
    pub(crate) qp_iterations: u32,
    pub(crate) kkt_residual: f64,
    /// The fastest iterate that met every row to `FEASIBLE_ITERATE` (the
    /// start included), for a run that stops short of an optimum.
    pub(crate) best_feasible: Option<Vec<f64>>,
}

/// The first-order optimality measure: the largest of the Lagrangian's
/// gradient ‖∇f + Jᵀz‖∞, the constraint violation and the complementarity
/// max |z_i·c_i| over the inequalities, all in the NLP's own scaling.
pub(crate) fn kkt_residual(n_eq: usize, values: &Values, derivatives: &Derivatives, multipliers: &[f64]) -> f64 {
    let stationarity = lagrangian_gradient(derivatives, multipliers).iter().fold(0.0_f64, |m, g| m.max(g.abs()));
    feasibility_violation(n_eq, &values.constraints)
        .max(stationarity)
        .max(values.constraints[n_eq..].iter().zip(&multipliers[n_eq..]).fold(0.0_f64, |m, (c, z)| m.max((c * z.max(0.0)).abs())))
}

/// Where the KKT residual is largest, for the trace: the variable whose
/// Lagrangian gradient is largest and by how much, and the inequality row
/// with the largest complementarity product and its size.
fn kkt_worst(n_eq: usize, values: &Values, derivatives: &Derivatives, multipliers: &[f64]) -> ((usize, f64), (usize, f64)) {
    let grad = lagrangian_gradient(derivatives, multipliers);
    let largest = |worst: (usize, f64), (i, v): (usize, f64)| if v > worst.1 { (i, v) } else { worst };
    let stationary = grad.iter().map(|g| g.abs()).enumerate().fold((0, 0.0), largest);
    let products = values.constraints.iter().zip(multipliers).enumerate().skip(n_eq).map(|(r, (c, z))| (r, (c * z.max(0.0)).abs()));
    (stationary, products.fold((n_eq, 0.0), largest))
}

/// ∇f + Jᵀz.
fn lagrangian_gradient(derivatives: &Derivatives, multipliers: &[f64]) -> Vec<f64> {
    let mut grad = derivatives.gradient.clone();
    derivatives.jacobian.mul_transpose_add(multipliers, &mut grad);
    grad
}

/// Largest violation of any constraint.
pub(crate) fn feasibility_violation(n_eq: usize, constraints: &[f64]) -> f64 {
    worst_violation(n_eq, constraints).1.max(0.0)
}

/// The row that is violated most (|c| for equalities, c for inequalities)
/// and by how much; negative when every inequality holds with slack.
pub(crate) fn worst_violation(n_eq: usize, constraints: &[f64]) -> (usize, f64) {
    constraints
        .iter()
        .enumerate()
        .map(|(r, &c)| (r, if r < n_eq { c.abs() } else { c }))
        .fold((0, f64::NEG_INFINITY), |worst, row| if row.1 > worst.1 { row } else { worst })
}

/// Sum of the rows' violations, each times its weight.
fn weighted_violation(n_eq: usize, weights: &[f64], constraints: &[f64]) -> f64 {
    constraints.iter().zip(weights).enumerate().map(|(r, (c, w))| w * if r < n_eq { c.abs() } else { c.max(0.0) }).sum()
}

/// ℓ1 sum of violations.
fn violation_l1(n_eq: usize, constraints: &[f64]) -> f64 {
    constraints[..n_eq].iter().map(|c| c.abs()).sum::<f64>() + constraints[n_eq..].iter().map(|c| c.max(0.0)).sum::<f64>()
}

/// An inequality counts as active for the Hessian model when its multiplier
/// exceeds this and its value lies within `ACTIVE_SLACK` of zero.
const ACTIVE_MULTIPLIER: f64 = 1e-8;
const ACTIVE_SLACK: f64 = 1e-3;
/// QP solves per iteration at most (the first, and again without rows the
/// step left; see [`rows_left`]).
const AUGMENT_ATTEMPTS: usize = 3;
/// An augmented inequality whose linearisation the step leaves by more than
/// this no longer counts as active.
const LEFT_SLACK: f64 = 1e-7;
/// Rows the step left matter once ρ times their slack exceeds this multiple
/// of the KKT residual (milder pulls the second-order correction absorbs).
const LEFT_DISTORTION: f64 = 10.0;
/// A local inequality row is left out of the QP while its slack exceeds
/// both this (scaled units: 20 W, 0.2 kJ) and `SCREEN_MARGIN` times the
/// change the last step made to it — unless the step would break it.
const SCREEN_SLACK: f64 = 0.2;
const SCREEN_MARGIN: f64 = 30.0;
/// The proximal weights (scaled units) added in turn to the definite
/// stand-in Hessian for a QP clarabel fails on, or whose step makes no
/// progress: first the stand-in alone, then ever shorter steps.
const RESCUE: [f64; 4] = [0.0, 1e-2, 1.0, 1e2];
/// Armijo constant of the line search.
const ARMIJO: f64 = 1e-4;
/// Relative size of rounding in the merit function (integrated times).
const MERIT_NOISE: f64 = 1e-11;
/// An iterate whose largest row violation (scaled units) is below this
/// counts as feasible, for the best point a run that stops short returns.
const FEASIBLE_ITERATE: f64 = 1e-9;
/// Below this step length the line search counts as stalled.
const STALLED_STEP: f64 = 1e-8;
/// Smallest step length tried.
const MIN_STEP: f64 = 1e-10;
/// A full step that gains this fraction of its predicted first-order
/// decrease (a true quadratic model's would gain half) shows a model that
/// overstates the curvature: [`expanded`] tries it longer.
const EXPAND: f64 = 0.5;
/// The longest multiple of a full step [`expanded`] tries.
const MAX_EXPANSION: f64 = 64.0;

/// A run is stuck when at least `STUCK_TINY` of its last `STUCK_WINDOW`
/// steps were cut below `TINY_STEP` of the QP's step and its KKT residual
/// made no new low (by half) in that time: the line search is feeling its
/// way along a kink the QP does not see, and each such step gains nothing.
/// It stops as stalled, so that the driver can start again from its point.
const STUCK_WINDOW: usize = 20;
const STUCK_TINY: usize = 15;
const TINY_STEP: f64 = 1e-4;

/// Whether a run whose residual at each iteration was `residuals` and whose
/// accepted step lengths were `steps` is stuck (see [`STUCK_WINDOW`]).
fn stuck(residuals: &[f64], steps: &[f64]) -> bool {
    let Some(split) = residuals.len().checked_sub(STUCK_WINDOW).filter(|&s| s > 0) else {
        return false;
    };
    let low = |r: &[f64]| r.iter().fold(f64::INFINITY, |m, &v| m.min(v));
    let tiny = steps[steps.len().saturating_sub(STUCK_WINDOW)..].iter().filter(|&&a| a < TINY_STEP).count();
    tiny >= STUCK_TINY && low(&residuals[split..]) > 0.5 * low(&residuals[..split])
}

/// Runs the SQP from `x0`, which must lie in the model's domain.
pub(crate) fn solve(nlp: &mut impl Nlp, x0: Vec<f64>, settings: &Settings) -> Option<Outcome> {
    let (n, n_eq) = (nlp.dimension(), nlp.equality_count());
    let m = n_eq + nlp.inequality_count();
    let mut x = x0;
    let mut multipliers = nlp.initial_multipliers();
    // The merit function's weight on each row's violation: above the size
    // of the row's multiplier, row by row (one weight for all would charge
    // rows with small multipliers, like the many links of an integral,
    // for their second-order error as if each were the dearest row).
    let mut weights = vec![0.0_f64; m];
    // Where the search for the augmentation's ρ starts (its last value).
    let mut rho_hint = 0.0;
    // Where the search for the controls' shift starts (its last value).
    let mut shift_hint = 0.0;
    let controls = nlp.controls();
    let mut qp_iterations = 0;
    let (mut values, mut derivs) = nlp.derivatives(&x)?;
    let position = nlp.band_position();
    // The last step's change to each row (unknown before the first step:
    // every row may move far, unless the start is warm).
    let mut last_change = vec![if settings.warm_start { 0.0 } else { f64::INFINITY }; m];
    let local: Vec<bool> = (0..m).map(|r| r >= n_eq && nlp.local_row(r)).collect();
    let by_slack: Vec<bool> = (0..m).map(|r| local[r] && nlp.screened_by_slack(r)).collect();
    // The fastest feasible iterate so far: objective and point.
    let mut best: Option<(f64, Vec<f64>)> = None;
    // Each iteration's KKT residual and accepted step length, for [`stuck`].
    let (mut residuals, mut steps) = (Vec::new(), Vec::new());
    let outcome =
        |status, x: Vec<f64>, multipliers, values: Values, iterations, qp_iterations, kkt_residual, best: Option<(f64, Vec<f64>)>| {
            Outcome {
                status,
                x,
                multipliers,
                constraints: values.constraints,
                iterations,
                qp_iterations,
                kkt_residual,
                best_feasible: best.map(|b| b.1),
            }
        };
    for iteration in 0..settings.max_iterations {
        let residual = kkt_residual(n_eq, &values, &derivs, &multipliers);
        if feasibility_violation(n_eq, &values.constraints) < FEASIBLE_ITERATE && best.as_ref().is_none_or(|b| values.objective < b.0) {
            best = Some((values.objective, x.clone()));
        }
        if super::cancel::expired() {
            return Some(outcome(Status::Cancelled, x, multipliers, values, iteration, qp_iterations, residual, best));
        }
        // With a warm start the multipliers are the last run's, so a small
        // residual certifies the point as it stands; a cold start's zeros
        // certify nothing before a first QP has estimated them.
        if (iteration > 0 || settings.warm_start) && residual < settings.tolerance {
            return Some(outcome(Status::Converged, x, multipliers, values, iteration, qp_iterations, residual, best));
        }
        residuals.push(residual);
        if stuck(&residuals, &steps) {
            tracing::debug!(target: "velopace::sqp", iteration, "stuck: steps cut to nothing, no new residual low");
            return Some(outcome(settings.stalled_at(residual), x, multipliers, values, iteration, qp_iterations, residual, best));
        }
        let exact = nlp.hessian(&x, &multipliers);
        let mut stand_in: Option<Triplets> = None;
        let rhs: Vec<f64> = values.constraints.iter().map(|c| -c).collect();
        // Rows whose linearisation the step is expected to keep: equalities,
        // and inequalities active now — near zero, with a multiplier that is
        // not just an interior-point echo of the row's slack (z·s ≈ μ).
        let mut augmented: Vec<bool> = (0..m)
            .map(|r| {
                let (c, z) = (values.constraints[r], multipliers[r]);
                r < n_eq || (z > ACTIVE_MULTIPLIER && c > -ACTIVE_SLACK && z > c.abs())
            })
            .collect();
        // Inequalities far from their bounds are left out of the QP until a
        // step would break one (see `screened_qp`).
        // How far down `RESCUE` this iteration's QP is (0: not rescued), once
        // clarabel has failed on it or its step made no progress.
        let mut rescue = 0;
        // Whether a QP of this iteration took the stand-in Hessian (the trace's).
        let mut used_stand_in = false;
        // Whether it took the partly convex Hessian (the trace's).
        let mut partly = false;
        // The shift on the controls its QP took (the trace's; 0: none).
        let mut shift = 0.0;
        let (next, qp, taken) = 'attempt: loop {
            let mut kept: Vec<bool> = (0..m)
                .map(|r| {
                    let margin = if by_slack[r] { SCREEN_SLACK } else { SCREEN_SLACK.max(SCREEN_MARGIN * last_change[r]) };
                    r < n_eq || !local[r] || values.constraints[r] > -margin
                })
                .collect();
            let mut attempts = 0;
            let (mut qp, rho, hessian) = loop {
                let (hessian, rho) = if rescue > 0 {
                    let mut damped = stand_in.get_or_insert_with(|| nlp.stand_in(&multipliers)).clone();
                    for c in 0..n {
                        damped.push(c, c, RESCUE[rescue - 1]);
                    }
                    (damped, 0.0)
                } else {
                    let gram = convexify::gram(&derivs.jacobian, &augmented);
                    let envelope = convexify::Envelope::new(n, &exact, &gram, &controls, &position);
                    let found = envelope
                        .augment(rho_hint)
                        .or_else(|| {
                            // The exact Hessian curves down on the dynamics: shift the controls.
                            let aug = envelope.augment_shifted((rho_hint, shift_hint))?;
                            (shift, shift_hint) = (aug.shift, aug.shift);
                            Some(aug)
                        })
                        .or_else(|| {
                            let mixed = nlp.partly_convex(&multipliers)?;
                            let aug = convexify::Envelope::new(n, &mixed, &gram, &[], &position).augment(rho_hint);
                            partly = aug.is_some();
                            aug
                        });
                    match found {
                        Some(aug) => {
                            rho_hint = aug.rho;
                            (aug.upper, aug.rho)
                        }
                        None => {
                            used_stand_in = true;
                            (stand_in.get_or_insert_with(|| nlp.stand_in(&multipliers)).clone(), 0.0)
                        }
                    }
                };
                let qp = match screened_qp(n, &hessian, &derivs, &rhs, n_eq, &mut kept) {
                    Ok(qp) => qp,
                    Err(QpFailure::Infeasible) => {
                        tracing::debug!(target: "velopace::sqp", iteration, "linearised rows inconsistent");
                        return Some(outcome(Status::Inconsistent, x, multipliers, values, iteration, qp_iterations, residual, best));
                    }
                    Err(QpFailure::Other(status)) if rescue < RESCUE.len() => {
                        // An ill-conditioned subproblem: solve it again with the
                        // definite stand-in, then with a growing proximal term,
                        // which shortens the step as a trust region would.
                        rescue += 1;
                        tracing::debug!(target: "velopace::sqp", iteration, ?status, proximal = RESCUE[rescue - 1], "qp failed; solving again with the stand-in");
                        continue;
                    }
                    Err(QpFailure::Other(status)) => {
                        tracing::debug!(target: "velopace::sqp", iteration, ?status, "qp failed");
                        return Some(outcome(Status::QpFailed(status), x, multipliers, values, iteration, qp_iterations, residual, best));
                    }
                };
                qp_iterations += qp.iterations;
                attempts += 1;
                // ρ·J_AᵀJ_A leaves the step alone only if every augmented row stays
                // active; one the step leaves is pulled back by ρ·|J_r d + c_r|,
                // which stalls the SQP once that outweighs the residual. Such
                // rows are dropped and the QP solved again.
                let left = if rho > 0.0 && attempts < AUGMENT_ATTEMPTS {
                    rows_left(n_eq, &values, &derivs, &qp.step, &augmented, rho, residual)
                } else {
                    Vec::new()
                };
                if left.is_empty() {
                    break (qp, rho, hessian);
                }
                for r in left {
                    augmented[r] = false;
                }
            };
            // Each row's change under the step, J·d: what the next QP screens
            // by, and what the augmentation shifts multipliers by.
            let mut jd = vec![0.0; m];
            derivs.jacobian.mul_add(&qp.step, &mut jd);
            for (last, change) in last_change.iter_mut().zip(&jd) {
                *last = change.abs();
            }
            // The augmentation shifts an augmented row's multiplier by ρ·(J d)_r.
            if rho > 0.0 {
                for r in (0..m).filter(|&r| augmented[r]) {
                    qp.multipliers[r] += rho * jd[r];
                    if r >= n_eq {
                        qp.multipliers[r] = qp.multipliers[r].max(0.0);
                    }
                }
            }
            for (w, z) in weights.iter_mut().zip(&qp.multipliers) {
                *w = w.max(1.5 * z.abs() + 1e-6);
            }
            let penalty = weights.iter().fold(0.0_f64, |a, &b| a.max(b));
            let merit = |v: &Values| v.objective + weighted_violation(n_eq, &weights, &v.constraints);
            let here = merit(&values);
            let slope = dot(&derivs.gradient, &qp.step) - weighted_violation(n_eq, &weights, &values.constraints);
            // Near the answer the predicted decrease falls below the merit
            // function's rounding: a full step (or its correction) that does not
            // add to the violation is taken on the model's word.
            let in_noise = |v: &Values| {
                slope.abs() < MERIT_NOISE * (1.0 + here.abs())
                    && violation_l1(n_eq, &v.constraints) <= 2.0 * violation_l1(n_eq, &values.constraints) + 1e-10
            };
            // A step whose predicted gain is lost in rounding improves nothing
            // any more: a residual below the acceptable one is converged
            // (taking more such steps only creeps).
            if slope.abs() < MERIT_NOISE * (1.0 + here.abs()) {
                let at_qp = kkt_residual(n_eq, &values, &derivs, &qp.multipliers);
                if at_qp.min(residual) < settings.acceptable_tolerance {
                    let (residual, multipliers) = if at_qp < residual { (at_qp, qp.multipliers) } else { (residual, multipliers) };
                    return Some(outcome(Status::Converged, x, multipliers, values, iteration, qp_iterations, residual, best));
                }
            }
            let mut alpha = 1.0;
            // How many full steps an accepted full step was stretched to.
            let mut stretch = 1.0;
            // The rows' values at the full step, for its second-order correction.
            let mut at_full: Option<Vec<f64>> = None;
            let accepted = loop {
                let trial: Vec<f64> = x.iter().zip(&qp.step).map(|(xi, di)| xi + alpha * di).collect();
                if let Some(v) = nlp.values(&trial) {
                    if alpha == 1.0 {
                        at_full = Some(v.constraints.clone());
                    }
                    let at_trial = merit(&v);
                    let (worst, by) = worst_violation(n_eq, &v.constraints);
                    tracing::trace!(
                        target: "velopace::sqp",
                        alpha,
                        gain = v.objective - values.objective,
                        violation = violation_l1(n_eq, &v.constraints),
                        worst = %nlp.row_label(worst),
                        by,
                        merit = at_trial - here,
                        "trial step"
                    );
                    if alpha == 1.0 && (partly || used_stand_in) && !in_noise(&v) && at_trial <= here + EXPAND * slope.min(0.0) {
                        // The rows' last change (what the next QP screens by)
                        // stays the unit step's: the next step is its own QP's.
                        let (point, longer) = expanded(nlp, &x, &qp.step, trial, at_trial, &merit);
                        stretch = longer;
                        break Some(point);
                    }
                    // Near the answer the predicted decrease falls below the merit
                    // function's rounding: a full step that does not add to the
                    // violation is taken on the model's word.
                    if (alpha == 1.0 && in_noise(&v)) || at_trial <= here + ARMIJO * alpha * slope.min(0.0) {
                        break Some(trial);
                    }
                }
                if alpha == 1.0 {
                    // A corrected full step is taken on the full step's own test.
                    let sufficient = |v: &Values| in_noise(v) || merit(v) <= here + ARMIJO * slope.min(0.0);
                    let corrected = nlp.corrected(&trial).filter(|c| nlp.values(c).is_some_and(|v| sufficient(&v)));
                    if corrected.is_some() {
                        break corrected;
                    }
                    // The full step's second-order correction, as it is and, only
                    // if that fails, re-ridden.
                    let soc = at_full
                        .take()
                        .and_then(|full| second_order_correction(n, &hessian, &derivs, &full, &jd, n_eq, &kept))
                        .and_then(|qp| {
                            qp_iterations += qp.iterations;
                            let point: Vec<f64> = x.iter().zip(&qp.step).map(|(xi, di)| xi + di).collect();
                            let takes = |nlp: &mut _, point: &[f64]| {
                                Nlp::values(nlp, point).is_some_and(|v| {
                                    let (worst, by) = worst_violation(n_eq, &v.constraints);
                                    tracing::trace!(
                                        target: "velopace::sqp",
                                        gain = v.objective - values.objective,
                                        violation = violation_l1(n_eq, &v.constraints),
                                        worst = %Nlp::row_label(nlp, worst),
                                        by,
                                        merit = merit(&v) - here,
                                        "second-order correction"
                                    );
                                    sufficient(&v)
                                })
                            };
                            if takes(nlp, &point) {
                                return Some(point);
                            }
                            nlp.corrected(&point).filter(|reridden| takes(nlp, reridden))
                        });
                    if soc.is_some() {
                        break soc;
                    }
                }
                alpha *= 0.5;
                if alpha < MIN_STEP {
                    break None;
                }
            };
            // A step cut below `STALLED_STEP` makes no progress: stop, converged
            // if the residual is at the numerical floor.
            let stalled = alpha < STALLED_STEP;
            // Where the residual lies, named only when the trace is on.
            let kkt_at = if tracing::enabled!(target: "velopace::sqp", tracing::Level::DEBUG) {
                let ((col, g), (row, p)) = kkt_worst(n_eq, &values, &derivs, &multipliers);
                let complementary = if row < m { nlp.row_label(row) } else { "-".to_owned() };
                format!("{} {g:.1e}, {complementary} {p:.1e}", nlp.var_label(col))
            } else {
                String::new()
            };
            tracing::debug!(
                target: "velopace::sqp",
                iteration,
                objective = values.objective,
                kkt = residual,
                violation = feasibility_violation(n_eq, &values.constraints),
                worst = %nlp.row_label(worst_violation(n_eq, &values.constraints).0),
                kkt_at = %kkt_at,
                penalty,
                rho,
                shift,
                stand_in = used_stand_in,
                partly,
                step = qp.step.iter().fold(0.0_f64, |m, d| m.max(d.abs())),
                step_at = %nlp.var_label(qp.step.iter().enumerate().fold((0, 0.0_f64), |m, (i, d)| if d.abs() > m.1 { (i, d.abs()) } else { m }).0),
                proximal = if rescue > 0 { RESCUE[rescue - 1] } else { f64::NAN },
                alpha,
                stretch,
                qp_iterations = qp.iterations,
                kept = kept.iter().filter(|&&k| k).count(),
                augmented = augmented.iter().filter(|&&k| k).count(),
                accepted = accepted.is_some() && !stalled,
                "sqp iteration"
            );
            let taken = alpha;
            let Some(next) = accepted.filter(|_| !stalled) else {
                // No progress from here: judge the point by the better of the
                // multiplier estimates, the old ones and this QP's (after a
                // restart the old ones are only a guess).
                let at_qp = kkt_residual(n_eq, &values, &derivs, &qp.multipliers);
                if at_qp.min(residual) >= settings.acceptable_tolerance && rescue < RESCUE.len() {
                    // Far from an answer, the model misled the step: try again
                    // with a shorter, damped one.
                    rescue += 1;
                    tracing::debug!(target: "velopace::sqp", iteration, proximal = RESCUE[rescue - 1], "no progress; solving again with the stand-in");
                    continue 'attempt;
                }
                let (residual, multipliers) = if at_qp < residual { (at_qp, qp.multipliers) } else { (residual, multipliers) };
                return Some(outcome(settings.stalled_at(residual), x, multipliers, values, iteration, qp_iterations, residual, best));
            };
            break (next, qp, taken);
        };
        steps.push(taken);
        nlp.refresh(&next, &qp.multipliers);
        let Some(evaluated) = nlp.derivatives(&next) else {
            tracing::debug!(target: "velopace::sqp", iteration, "accepted point left the model's domain");
            return Some(outcome(Status::LeftDomain, x, multipliers, values, iteration, qp_iterations, residual, best));
        };
        x = next;
        // The QP's multipliers belong to its whole step: after a step cut to
        // α they can be worse than the old ones moved by α towards them
        // (a run can then alternate between a good and a bad estimate).
        // The new point keeps whichever of the two fits it better.
        let moved: Vec<f64> = multipliers.iter().zip(&qp.multipliers).map(|(z, z_qp)| z + taken * (z_qp - z)).collect();
        multipliers = if taken < 1.0
            && kkt_residual(n_eq, &evaluated.0, &evaluated.1, &moved) < kkt_residual(n_eq, &evaluated.0, &evaluated.1, &qp.multipliers)
        {
            moved
        } else {
            qp.multipliers
        };
        (values, derivs) = evaluated;
    }
    let residual = kkt_residual(n_eq, &values, &derivs, &multipliers);
    let status = if residual < settings.tolerance { Status::Converged } else { Status::IterationLimit };
    Some(outcome(status, x, multipliers, values, settings.max_iterations, qp_iterations, residual, best))
}

/// A full step `trial` (merit `at_one`) doubled while the merit keeps
/// falling: where a convexified Hessian overstates the curvature (a nearly
/// flat valley, as W′ spent on a steady climb), each full step covers a
/// small part of the way, and a longer one is cheaper than another QP.
/// Each longer step is also tried corrected ([`Nlp::corrected`]): the rows'
/// second-order error grows with the square of its length. Answers the
/// point and the multiple of the step it took.
fn expanded(nlp: &mut impl Nlp, x: &[f64], step: &[f64], trial: Vec<f64>, at_one: f64, merit: &impl Fn(&Values) -> f64) -> (Vec<f64>, f64) {
    let (mut best, mut best_merit, mut stretch) = (trial, at_one, 1.0);
    let mut alpha = 1.0;
    while alpha < MAX_EXPANSION {
        alpha *= 2.0;
        let longer: Vec<f64> = x.iter().zip(step).map(|(xi, di)| xi + alpha * di).collect();
        let Some((longer, m)) = [nlp.corrected(&longer), Some(longer)]
            .into_iter()
            .flatten()
            .filter_map(|p| {
                nlp.probe(&p).map(|v| {
                    let m = merit(&v);
                    (p, m)
                })
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
        else {
            break;
        };
        tracing::trace!(target: "velopace::sqp", alpha, merit = m - at_one, "expanded step");
        if m >= best_merit {
            break;
        }
        (best, best_merit, stretch) = (longer, m, alpha);
    }
    (best, stretch)
}

/// The full step's second-order correction: the same QP with each row's
/// value at `x` replaced by its value at the full step less the step's
/// linear change (`full` − `jd`), so that the corrected step also makes up
/// the rows' curvature along the step. Re-riding the states from the new
/// powers ([`Nlp::corrected`]) restores the dynamics but can leave active
/// inequalities slack (a W′ balance floor: W′ left unspent, a loss the
/// merit function sees in full); the corrected QP moves the powers to take
/// them up again. `None` where the QP gives no step.
fn second_order_correction(
    n: usize,
    hessian: &Triplets,
    derivs: &Derivatives,
    full: &[f64],
    jd: &[f64],
    n_eq: usize,
    kept: &[bool],
) -> Option<qp::QpSolution> {
    let rhs: Vec<f64> = full.iter().zip(jd).map(|(c, j)| j - c).collect();
    screened_qp(n, hessian, derivs, &rhs, n_eq, &mut kept.to_vec()).ok()
}

/// The augmented inequality rows a QP step leaves (its linearisation more
/// than `LEFT_SLACK` inside), if the pull of ρ·J_rᵀJ_r on them distorts the
/// step by more than `LEFT_DISTORTION` times the KKT residual; empty otherwise.
fn rows_left(n_eq: usize, values: &Values, derivs: &Derivatives, step: &[f64], augmented: &[bool], rho: f64, residual: f64) -> Vec<usize> {
    let mut linear = values.constraints.clone();
    derivs.jacobian.mul_add(step, &mut linear);
    let left: Vec<usize> = (n_eq..linear.len()).filter(|&r| augmented[r] && linear[r] < -LEFT_SLACK).collect();
    let distortion = left.iter().fold(0.0_f64, |d, &r| d.max(-rho * linear[r]));
    if distortion < LEFT_DISTORTION * residual { Vec::new() } else { left }
}

/// The QP of the rows marked in `kept` (equalities always): solved, its
/// step checked against the linearisations of the rows left out, and solved
/// again with the rows it would break until it breaks none. Its minimiser
/// then satisfies every row, so it is the full QP's own (the full QP's
/// feasible set is a subset), with zero multipliers on the rows left out.
fn screened_qp(
    n: usize,
    hessian: &Triplets,
    derivs: &Derivatives,
    rhs: &[f64],
    n_eq: usize,
    kept: &mut [bool],
) -> Result<qp::QpSolution, QpFailure> {
    let m = rhs.len();
    let mut iterations = 0;
    loop {
        let mut place = vec![usize::MAX; m];
        let mut rows = Vec::with_capacity(m);
        for r in (0..m).filter(|&r| kept[r]) {
            place[r] = rows.len();
            rows.push(r);
        }
        let jacobian: Triplets = derivs.jacobian.entries().filter(|e| kept[e.0]).map(|(r, c, v)| (place[r], c, v)).collect();
        let reduced_rhs: Vec<f64> = rows.iter().map(|&r| rhs[r]).collect();
        let solution = qp::solve(n, hessian, &derivs.gradient, &jacobian, &reduced_rhs, n_eq)?;
        iterations += solution.iterations;
        let mut linear: Vec<f64> = rhs.iter().map(|b| -b).collect();
        derivs.jacobian.mul_add(&solution.step, &mut linear);
        if (n_eq..m).all(|r| kept[r] || linear[r] <= 0.0) {
            let mut multipliers = vec![0.0; m];
            for (z, &r) in solution.multipliers.iter().zip(&rows) {
                multipliers[r] = *z;
            }
            return Ok(qp::QpSolution { step: solution.step, multipliers, iterations });
        }
        // With the rows it breaks, those it comes close to (the next QP's
        // step moves them too).
        let close: Vec<usize> = (n_eq..m).filter(|&r| !kept[r] && linear[r] > -SCREEN_SLACK).collect();
        for r in close {
            kept[r] = true;
        }
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rosenbrock-like: min (1 − x)² + 10(y − x²)² s.t. x² + y² ≤ 1.
    /// Optimum on the circle, by a fine scan of the arc: x = 0.788742, y = 0.614724.
    #[derive(Default)]
    struct Disk {
        convex: Triplets,
        /// Multipliers to start from (a warm start); none: zeros.
        warm: Option<Vec<f64>>,
    }

    impl Nlp for Disk {
        fn dimension(&self) -> usize {
            2
        }
        fn equality_count(&self) -> usize {
            0
        }
        fn inequality_count(&self) -> usize {
            1
        }
        fn initial_multipliers(&self) -> Vec<f64> {
            self.warm.clone().unwrap_or(vec![0.0])
        }
        fn values(&mut self, x: &[f64]) -> Option<Values> {
            Some(Values {
                objective: (1.0 - x[0]).powi(2) + 10.0 * (x[1] - x[0] * x[0]).powi(2),
                constraints: vec![x[0] * x[0] + x[1] * x[1] - 1.0],
            })
        }
        fn derivatives(&mut self, x: &[f64]) -> Option<(Values, Derivatives)> {
            let r = x[1] - x[0] * x[0];
            let gradient = vec![-2.0 * (1.0 - x[0]) - 40.0 * x[0] * r, 20.0 * r];
            let jacobian = [(0, 0, 2.0 * x[0]), (0, 1, 2.0 * x[1])].into_iter().collect();
            Some((self.values(x)?, Derivatives { gradient, jacobian }))
        }
        fn band_position(&self) -> Vec<usize> {
            vec![0, 1]
        }
        fn stand_in(&mut self, _multipliers: &[f64]) -> Triplets {
            self.convex.clone()
        }
        fn hessian(&mut self, x: &[f64], z: &[f64]) -> Triplets {
            let r = x[1] - x[0] * x[0];
            let (hxx, hxy, hyy) = (2.0 - 40.0 * r + 80.0 * x[0] * x[0] + 2.0 * z[0], -40.0 * x[0], 20.0 + 2.0 * z[0]);
            // Convexify by shifting the diagonal when the 2×2 block is indefinite.
            let trace_half = 0.5 * (hxx + hyy);
            let lowest = trace_half - (0.25 * (hxx - hyy).powi(2) + hxy * hxy).sqrt();
            let shift = if lowest < 1e-3 { 1e-3 - lowest } else { 0.0 };
            self.convex = [(0, 0, hxx + shift), (0, 1, hxy), (1, 1, hyy + shift)].into_iter().collect();
            [(0, 0, hxx), (0, 1, hxy), (1, 1, hyy)].into_iter().collect()
        }
    }

    /// A row the step leaves counts once ρ times its slack outweighs the
    /// residual; rows it keeps never do.
    #[test]
    fn rows_a_step_leaves_are_found_when_their_pull_matters() {
        // Rows: one equality, then x₀ ≤ 0 (kept by the step) and x₁ ≤ 0 (left by 10⁻³).
        let values = Values { objective: 0.0, constraints: vec![0.0, 0.0, 0.0] };
        let jacobian = [(0, 0, 1.0), (0, 1, 1.0), (1, 0, 1.0), (2, 1, 1.0)].into_iter().collect();
        let derivs = Derivatives { gradient: vec![0.0, 0.0], jacobian };
        let step = [0.0, -1e-3];
        let augmented = [true, true, true];
        assert_eq!(rows_left(1, &values, &derivs, &step, &augmented, 10.0, 1e-6), vec![2]);
        // The same pull is small against a large residual, and nothing is left unaugmented.
        assert!(rows_left(1, &values, &derivs, &step, &augmented, 10.0, 1.0).is_empty());
        assert!(rows_left(1, &values, &derivs, &step, &[true, true, false], 10.0, 1e-6).is_empty());
    }

    /// A QP with its rows left out answers as the full QP does: the row the
    /// first step breaks is taken in, the one it keeps stays out (zero multiplier).
    #[test]
    fn a_screened_qp_is_the_full_qp() {
        // min ½(x² + y²) − 3x − y  s.t.  x ≤ 1, y ≤ 10: x = 1 (multiplier 2), y = 1.
        let hessian: Triplets = [(0, 0, 1.0), (1, 1, 1.0)].into_iter().collect();
        let jacobian = [(0, 0, 1.0), (1, 1, 1.0)].into_iter().collect();
        let derivs = Derivatives { gradient: vec![-3.0, -1.0], jacobian };
        let rhs = [1.0, 10.0];
        let full = qp::solve(2, &hessian, &derivs.gradient, &derivs.jacobian, &rhs, 0).expect("full");
        let mut kept = [false, false];
        let screened = screened_qp(2, &hessian, &derivs, &rhs, 0, &mut kept).expect("screened");
        assert_eq!(kept, [true, false]);
        for (a, b) in screened.step.iter().chain(&screened.multipliers).zip(full.step.iter().chain(&full.multipliers)) {
            assert!((a - b).abs() < 1e-6, "{screened:?} vs {full:?}");
        }
        assert!((screened.step[0] - 1.0).abs() < 1e-6 && (screened.multipliers[0] - 2.0).abs() < 1e-6);
    }

    /// f(x) = −x + x²/40 for x ≤ `edge`, outside the model's domain beyond.
    struct Valley {
        edge: f64,
    }

    impl Nlp for Valley {
        fn dimension(&self) -> usize {
            1
        }
        fn equality_count(&self) -> usize {
            0
        }
        fn inequality_count(&self) -> usize {
            0
        }
        fn values(&mut self, x: &[f64]) -> Option<Values> {
            (x[0] <= self.edge).then(|| Values { objective: -x[0] + x[0] * x[0] / 40.0, constraints: Vec::new() })
        }
        fn derivatives(&mut self, x: &[f64]) -> Option<(Values, Derivatives)> {
            let gradient = vec![-1.0 + x[0] / 20.0];
            Some((self.values(x)?, Derivatives { gradient, jacobian: Triplets::default() }))
        }
        fn band_position(&self) -> Vec<usize> {
            vec![0]
        }
        fn stand_in(&mut self, _multipliers: &[f64]) -> Triplets {
            [(0, 0, 1.0)].into_iter().collect()
        }
        fn hessian(&mut self, _x: &[f64], _z: &[f64]) -> Triplets {
            [(0, 0, 0.05)].into_iter().collect()
        }
    }

    /// A full step of a model 20× too stiff is doubled while the merit
    /// falls, and never past the model's domain.
    #[test]
    fn a_step_too_short_is_stretched() {
        let merit = |v: &Values| v.objective;
        let mut valley = Valley { edge: f64::INFINITY };
        let at_one = valley.values(&[1.0]).expect("inside").objective;
        // f(16) = −9.6 beats f(8) = −6.4 and f(32) = −6.4: the minimum is at 20.
        assert_eq!(expanded(&mut valley, &[0.0], &[1.0], vec![1.0], at_one, &merit), (vec![16.0], 16.0));
        let mut walled = Valley { edge: 10.0 };
        assert_eq!(expanded(&mut walled, &[0.0], &[1.0], vec![1.0], at_one, &merit), (vec![8.0], 8.0));
    }

    #[test]
    fn finds_the_constrained_minimum() {
        let out = solve(&mut Disk::default(), vec![0.0, 0.0], &Settings::default()).expect("domain");
        assert_eq!(out.status, Status::Converged, "{out:?}");
        assert!((out.x[0] - 0.788742).abs() < 1e-5 && (out.x[1] - 0.614724).abs() < 1e-5, "{:?}", out.x);
        assert!(out.multipliers[0] > 0.0);
        assert!(out.kkt_residual < 1e-6);
    }

    /// The Maratos example (Nocedal & Wright, Example 15.4): min
    /// 2(x² + y² − 1) − x on the unit circle, optimum (1, 0) with multiplier
    /// −3/2, where the Lagrangian's Hessian is the identity. From a point on
    /// the circle the full Newton step gains and yet raises the merit
    /// function (the circle's curvature adds violation of the step's square);
    /// its second-order correction is taken, and so every step is full.
    struct Circle;

    impl Nlp for Circle {
        fn dimension(&self) -> usize {
            2
        }
        fn equality_count(&self) -> usize {
            1
        }
        fn inequality_count(&self) -> usize {
            0
        }
        fn initial_multipliers(&self) -> Vec<f64> {
            vec![-1.5]
        }
        fn values(&mut self, x: &[f64]) -> Option<Values> {
            let c = x[0] * x[0] + x[1] * x[1] - 1.0;
            Some(Values { objective: 2.0 * c - x[0], constraints: vec![c] })
        }
        fn derivatives(&mut self, x: &[f64]) -> Option<(Values, Derivatives)> {
            let gradient = vec![4.0 * x[0] - 1.0, 4.0 * x[1]];
            let jacobian = [(0, 0, 2.0 * x[0]), (0, 1, 2.0 * x[1])].into_iter().collect();
            Some((self.values(x)?, Derivatives { gradient, jacobian }))
        }
        fn band_position(&self) -> Vec<usize> {
            vec![0, 1]
        }
        fn stand_in(&mut self, _multipliers: &[f64]) -> Triplets {
            [(0, 0, 1.0), (1, 1, 1.0)].into_iter().collect()
        }
        fn hessian(&mut self, _x: &[f64], z: &[f64]) -> Triplets {
            let h = 4.0 + 2.0 * z[0];
            [(0, 0, h), (1, 1, h)].into_iter().collect()
        }
    }

    #[test]
    fn a_full_step_the_merit_function_refuses_is_taken_corrected() {
        let start = vec![0.8_f64.cos(), 0.8_f64.sin()];
        let mut circle = Circle;
        // The full step from the start: it gains, and the merit function, at any
        // weight on the circle's row, still rises.
        let (values, derivs) = circle.derivatives(&start).expect("domain");
        let hessian = circle.hessian(&start, &[-1.5]);
        let qp = qp::solve(2, &hessian, &derivs.gradient, &derivs.jacobian, &[-values.constraints[0]], 1).expect("qp");
        let full: Vec<f64> = start.iter().zip(&qp.step).map(|(x, d)| x + d).collect();
        let at_full = circle.values(&full).expect("domain");
        assert!(at_full.objective > values.objective && at_full.constraints[0] > 1e-2, "{at_full:?}");
        // Corrected, it is taken: Newton's quadratic convergence, one step an iteration.
        let out = solve(&mut circle, start, &Settings::default()).expect("domain");
        assert_eq!(out.status, Status::Converged, "{out:?}");
        assert!((out.x[0] - 1.0).abs() < 1e-7 && out.x[1].abs() < 1e-7, "{:?}", out.x);
        assert!(out.iterations <= 6, "{} iterations", out.iterations);
    }

    /// A warm start at a KKT point is an answer as it stands: a step from
    /// there could only land on a kink's other side. A cold start at the
    /// same point (zero multipliers) takes its steps to find them.
    #[test]
    fn a_warm_start_at_an_optimum_converges_without_a_step() {
        let settings = Settings::default();
        let out = solve(&mut Disk::default(), vec![0.0, 0.0], &settings).expect("domain");
        assert!(out.kkt_residual < settings.tolerance, "{out:?}");
        let mut again = Disk { warm: Some(out.multipliers.clone()), ..Disk::default() };
        let warm = solve(&mut again, out.x.clone(), &Settings { warm_start: true, ..settings }).expect("domain");
        assert_eq!((warm.status, warm.iterations, &warm.x), (Status::Converged, 0, &out.x));
        let cold = solve(&mut Disk::default(), out.x.clone(), &settings).expect("domain");
        assert_eq!(cold.status, Status::Converged);
        assert!(cold.iterations > 0);
    }

    /// Stuck: 15 of the last 20 steps cut below 10⁻⁴ and no residual low by
    /// half in that time. Full steps, a new low, or too short a run are not.
    #[test]
    fn a_run_is_stuck_only_when_its_steps_are_cut_to_nothing_and_its_residual_stays() {
        let flat = vec![1e-2; 30];
        let tiny = [vec![1.0; 10], vec![1e-9; 20]].concat();
        assert!(stuck(&flat, &tiny));
        let full = [vec![1.0; 10], vec![1e-9; 14], vec![1.0; 6]].concat();
        assert!(!stuck(&flat, &full), "14 of 20 cut");
        let falling = [vec![1e-2; 10], vec![4e-3; 20]].concat();
        assert!(!stuck(&falling, &tiny), "a new low by more than half");
        assert!(!stuck(&flat[..20], &tiny[..20]), "nothing before the window to compare with");
    }
}
