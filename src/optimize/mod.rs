//! The `optimal` strategy of SPEC §4: the cue-interval powers that minimise
//! the finishing time under the rider's limits, by SQP on a
//! multiple-shooting formulation ([`pacing`]) whose QPs clarabel solves.

pub mod cancel;
pub mod convexify;
pub mod np;
pub mod pacing;
pub mod qp;
pub mod sqp;

use crate::request::Limits;
use crate::sim::{Shooter, SimError};
use pacing::{PacingNlp, Row};
use serde::Serialize;
use thiserror::Error;

/// KKT residual (scaled units: seconds, 100 W, m/s, kJ) at which the SQP stops.
pub const KKT_TOLERANCE: f64 = 1e-7;
/// A W′ branch row counts as pressing when within this of CP (in 100 W)
/// with a multiplier above `BRANCH_MULTIPLIER`.
const BRANCH_ACTIVE: f64 = 1e-6;
const BRANCH_MULTIPLIER: f64 = 1e-6;
/// KKT residual accepted when the line search can make no further progress
/// (the merit function's decrease is below its rounding).
pub const KKT_ACCEPTABLE: f64 = 1e-6;
/// How often one interval's W′ branch may be flipped in one optimisation.
const MAX_FLIPS: u8 = 2;
/// Most SQP iterations before giving up.
pub const MAX_ITERATIONS: usize = 300;

/// How the optimiser reached its answer (the plan's solver facts).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SolverReport {
    /// Always "sqp": SQP over multiple shooting, QPs by clarabel.
    pub method: &'static str,
    /// SQP iterations over every W′ branch round (and, in a plan, every
    /// start-speed round).
    pub iterations: usize,
    pub converged: bool,
    /// First-order optimality measure at the answer: the largest of the
    /// Lagrangian gradient, the constraint violation and the
    /// complementarity, in scaled units (s, 100 W, m/s, kJ).
    pub kkt_residual: f64,
    /// Interior-point iterations of clarabel over all QPs.
    pub qp_iterations: u32,
    pub variables: usize,
    pub constraints: usize,
}

/// The optimal powers for one start speed.
#[derive(Debug, Clone)]
pub struct Optimum {
    pub powers_w: Vec<f64>,
    pub report: SolverReport,
    /// Where the SQP ended, to resume from for a nearby problem.
    pub resume: Resume,
}

/// An SQP end point: variables, multipliers and W′ branches.
#[derive(Debug, Clone)]
pub struct Resume {
    x: Vec<f64>,
    multipliers: Vec<f64>,
    branches: Vec<pacing::Branch>,
    /// How often each interval's branch was flipped.
    flips: Vec<u8>,
}

/// Where an optimisation starts.
#[derive(Debug, Clone, Copy)]
pub enum Start<'a> {
    /// From these powers (one per interval, a plan that rides without
    /// stalling; feasibility is not required), states ridden from them.
    Powers(&'a [f64]),
    /// From the end of an earlier solve with the same shooter and limits
    /// (at another start speed): its variables, multipliers, W′ branches
    /// and flip counts.
    Resume(&'a Resume),
}

/// Why the optimiser gave no plan.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum OptimiseError {
    #[error(transparent)]
    Start(#[from] SimError),
    /// The limits cannot all be met; `row` is the worst-violated one at the
    /// closest point the optimiser found.
    #[error("the limits cannot all be met ({row:?} violated)")]
    Infeasible { row: Row, interval: usize },
    #[error("the optimiser did not converge in {iterations} iterations (KKT residual {kkt_residual:.1e})")]
    NotConverged { iterations: usize, kkt_residual: f64 },
    /// The caller's deadline ([`cancel`]) passed first.
    #[error("the optimiser ran past its time limit")]
    Cancelled,
}

/// Minimises the finishing time, starting `from` a plan's powers or from
/// an earlier solve's end point (same shooter and limits, another start speed).
pub fn optimise(shooter: &Shooter, start_speed_mps: f64, limits: &Limits, from: Start<'_>) -> Result<Optimum, OptimiseError> {
    let mut nlp = PacingNlp::new(shooter, start_speed_mps, *limits);
    let mut flips = vec![0_u8; shooter.interval_count()];
    let mut x = match from {
        Start::Powers(powers_w) => {
            let start = nlp.consistent_point(powers_w)?;
            nlp.set_branches(powers_w);
            nlp.pack(&start)
        }
        Start::Resume(resume) => {
            nlp.restore_branches(&resume.branches);
            nlp.warm_multipliers(resume.multipliers.clone());
            flips.clone_from(&resume.flips);
            resume.x.clone()
        }
    };
    let settings = sqp::Settings { max_iterations: MAX_ITERATIONS, tolerance: KKT_TOLERANCE, acceptable_tolerance: KKT_ACCEPTABLE };
    let n = x.len();
    let (mut iterations, mut qp_iterations) = (0, 0);
    // The SQP leaves the model's domain only if an accepted point cannot be
    // ridden again: a numerical failure, reported as such.
    let lost = |iterations| OptimiseError::NotConverged { iterations, kkt_residual: f64::NAN };
    let outcome = loop {
        let outcome = sqp::solve(&mut nlp, x, &settings).ok_or_else(|| lost(iterations))?;
        iterations += outcome.iterations;
        qp_iterations += outcome.qp_iterations;
        if outcome.status == sqp::Status::Cancelled {
            return Err(OptimiseError::Cancelled);
        }
        if outcome.status != sqp::Status::Converged {
            break outcome;
        }
        // Intervals held at CP by their W′ branch that would be faster across
        // it, kink optima aside: flip them, each at most `MAX_FLIPS` times (one
        // that wants back again is taken as optimal at CP).
        let pressing: Vec<usize> = nlp
            .pressing_branches(&outcome.x, &outcome.constraints, &outcome.multipliers, BRANCH_ACTIVE, BRANCH_MULTIPLIER)
            .into_iter()
            .filter(|&i| flips[i] < MAX_FLIPS)
            .collect();
        if pressing.is_empty() {
            break outcome;
        }
        for i in pressing {
            nlp.flip_branch(i);
            flips[i] += 1;
        }
        x = outcome.x;
    };
    let report = SolverReport {
        method: "sqp",
        iterations,
        converged: outcome.status == sqp::Status::Converged,
        kkt_residual: outcome.kkt_residual,
        qp_iterations,
        variables: n,
        constraints: nlp.rows().len(),
    };
    match outcome.status {
        sqp::Status::Converged => Ok(Optimum {
            powers_w: nlp.unpack(&outcome.x).powers_w,
            report,
            resume: Resume { x: outcome.x, multipliers: outcome.multipliers, branches: nlp.branches().to_vec(), flips },
        }),
        sqp::Status::Infeasible => {
            let (worst, _) = sqp::worst_violation(sqp::Nlp::equality_count(&nlp), &outcome.constraints);
            let row = nlp.rows()[worst];
            Err(OptimiseError::Infeasible { row, interval: row_interval(row) })
        }
        sqp::Status::NotConverged => Err(OptimiseError::NotConverged { iterations, kkt_residual: outcome.kkt_residual }),
        sqp::Status::Cancelled => Err(OptimiseError::Cancelled),
    }
}

/// The interval a constraint row is about (0 for whole-ride rows).
fn row_interval(row: Row) -> usize {
    match row {
        Row::Speed(i)
        | Row::Clock(i)
        | Row::Energy(i)
        | Row::Balance(i)
        | Row::MinPower(i)
        | Row::MaxPower(i)
        | Row::StepUp(i)
        | Row::StepDown(i)
        | Row::PeakFrom(i)
        | Row::NpStep(i)
        | Row::Branch(i) => i,
        Row::BalanceFloor(i) | Row::PeakTo(i) => i.saturating_sub(1),
        Row::MeanPower | Row::Work | Row::NormalizedPower => 0,
    }
}
