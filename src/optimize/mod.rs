//! The `optimal` strategy of docs/model.md: the cue-interval powers that minimise
//! the finishing time under the rider's limits, by SQP on a
//! multiple-shooting formulation ([`pacing`]) whose QPs clarabel solves.

pub(crate) mod cancel;
pub(crate) mod convexify;
pub mod pacing;
pub(crate) mod qp;
pub(crate) mod sqp;

use crate::problem::Limits;
use crate::sim::{Shooter, SimError};
use pacing::{Kink, PacingNlp, Row};
use serde::Serialize;
use thiserror::Error;

/// KKT residual (scaled units: seconds, 100 W, m/s, kJ) at which the SQP stops.
pub(crate) const KKT_TOLERANCE: f64 = 1e-7;
/// A W′ branch row counts as pressing when within this of CP (in 100 W)
/// with a multiplier above `BRANCH_MULTIPLIER`.
const BRANCH_ACTIVE: f64 = 1e-6;
const BRANCH_MULTIPLIER: f64 = 1e-6;
/// KKT residual accepted when the line search can make no further progress
/// (the merit function's decrease is below its rounding).
pub(crate) const KKT_ACCEPTABLE: f64 = 1e-6;
/// How often one interval's W′ branch may be flipped in one optimisation.
const MAX_FLIPS: u8 = 2;
/// SQP iterations of the smooth model that probe a branch optimum whose
/// intervals still press across CP; the polish goes on only if, by then, the
/// finish time has improved by more than `POLISH_GAIN` of itself (or the
/// iterate is not yet within `POLISH_FEASIBLE` of feasible). One iteration
/// tells the cases apart: on the rolling W′ problem of `tests/ipopt.rs` it
/// gains 0.66 s, 650 times its threshold of 1·10⁻³ s.
const POLISH_PROBE: usize = 1;
const POLISH_GAIN: f64 = 1e-6;
const POLISH_FEASIBLE: f64 = 1e-4;
/// KKT residual at which a W′ branch run stops to flip the branches that
/// press across CP: the rounds before the last need not converge fully
/// (the last one, with no branch left to flip, does).
const FLIP_TOLERANCE: f64 = 1e-2;
/// After the first (loose) W′ branch round, when more than this share of
/// the intervals press across CP, the smooth model takes over from there
/// ([`smooth_from`]): the optimum trades W′ at CP over much of the ride,
/// which flips reach only round by round (and the branch optimum then
/// needs the smooth polish all the same).
const SMOOTH_EARLY_SHARE: f64 = 0.5;
/// How often one optimisation re-reads its 30 s windows where they lie
/// ([`PacingNlp::relayout`]); past that it reads them where they lie at
/// every point ([`PacingNlp::free_windows`]) for a last run from there.
const MAX_RELAYOUTS: usize = 10;
/// Most SQP iterations before giving up.
pub(crate) const MAX_ITERATIONS: usize = 300;

/// How the optimiser reached its answer (the plan's solver facts).
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct SolverReport {
    /// Always "sqp": SQP over multiple shooting, QPs by clarabel.
    pub(crate) method: &'static str,
    /// SQP iterations over every W′ branch round (and, in a plan, every
    /// start-speed round).
    pub iterations: usize,
    pub converged: bool,
    /// Why the last SQP run stopped.
    pub(crate) termination: Termination,
    /// Clarabel's own status, when a QP stopped the run (`qp_failed`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) qp_status: Option<String>,
    /// First-order optimality measure at the answer: the largest of the
    /// Lagrangian gradient, the constraint violation and the
    /// complementarity, in scaled units (s, 100 W, m/s, kJ).
    pub kkt_residual: f64,
    /// Interior-point iterations of clarabel over all QPs.
    pub(crate) qp_iterations: u32,
    pub(crate) variables: usize,
    pub(crate) constraints: usize,
}

/// Why the optimiser stopped, as the plan's solver facts name it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Termination {
    /// A KKT point: the plan is an optimum.
    Converged,
    /// Out of SQP iterations.
    IterationLimit,
    /// No step decreased the merit function.
    LineSearchStalled,
    /// Clarabel failed on a subproblem (`qp_status` says how).
    QpFailed,
    /// The linearised limits admitted no step at an iterate.
    InconsistentLinearisation,
    /// An iterate could not be ridden (a stall or a numerical failure).
    LeftDomain,
    /// The time limit passed.
    Cancelled,
    /// The default start speed (the flat steady speed at the plan's own
    /// mean power) did not settle within its rounds.
    StartSpeedUnsettled,
    /// The answer, ridden, breaks a limit the NLP held (a model mismatch).
    LimitBroken,
}

impl Termination {
    /// The termination and clarabel's status behind an SQP status.
    fn of(status: sqp::Status) -> (Self, Option<String>) {
        match status {
            sqp::Status::Converged => (Self::Converged, None),
            sqp::Status::IterationLimit => (Self::IterationLimit, None),
            sqp::Status::LineSearchStalled => (Self::LineSearchStalled, None),
            sqp::Status::QpFailed(qp) => (Self::QpFailed, Some(format!("{qp:?}"))),
            sqp::Status::Inconsistent => (Self::InconsistentLinearisation, None),
            sqp::Status::LeftDomain => (Self::LeftDomain, None),
            sqp::Status::Cancelled => (Self::Cancelled, None),
        }
    }

    /// In words, as a clause ("the optimiser stopped because …"), for a
    /// plan's warnings and the logs.
    pub(crate) fn describe(self) -> &'static str {
        match self {
            Self::Converged => "it converged",
            Self::IterationLimit => "it ran out of iterations",
            Self::LineSearchStalled => "its line search stalled",
            Self::QpFailed => "the QP solver failed on a subproblem",
            Self::InconsistentLinearisation => "its linearised limits admitted no step",
            Self::LeftDomain => "an iterate could not be ridden",
            Self::Cancelled => "it ran past its time limit",
            Self::StartSpeedUnsettled => "the default start speed did not settle",
            Self::LimitBroken => "its answer, ridden, broke a limit",
        }
    }
}

/// An SQP that stopped short of an optimum: its facts, and the powers worth
/// trying as a plan (the fastest feasible iterate, if any, then the last).
#[derive(Debug, Clone, PartialEq)]
pub struct Unfinished {
    pub(crate) report: SolverReport,
    pub(crate) candidates_w: Vec<Vec<f64>>,
}

/// The optimal powers for one start speed.
#[derive(Debug, Clone)]
pub struct Optimum {
    pub powers_w: Vec<f64>,
    /// The start speed they are optimal for (see [`StartSpeed`]).
    pub(crate) start_speed_mps: f64,
    pub report: SolverReport,
    /// Where the SQP ended, to resume from for a nearby problem.
    pub resume: Resume,
}

/// An SQP end point: variables, multipliers and W′ branches.
#[derive(Debug, Clone)]
pub struct Resume {
    /// How the solve modelled the W′ kink (the layout of `x`).
    kink: Kink,
    x: Vec<f64>,
    multipliers: Vec<f64>,
    branch: BranchState,
    /// The speed floors the solve kept ([`PacingNlp::fit_speed_floors`]).
    speed_floors_mps: Vec<f64>,
}

/// Where the W′ branch rounds of a solve ended (empty for a smooth answer).
#[derive(Debug, Clone, Default)]
struct BranchState {
    branches: Vec<pacing::Branch>,
    /// How often each interval's branch was flipped.
    flips: Vec<u8>,
    /// Whether a smooth probe already found this branch optimum not worth
    /// polishing (a resumed solve then does not probe again).
    declined: bool,
}

/// The speed the rider starts the first interval at.
#[derive(Clone, Copy)]
pub enum StartSpeed {
    /// This speed throughout.
    Fixed(f64),
    /// From `initial`, following the plan to the model's default start, the
    /// flat steady speed at the plan's own mean power (a fixed point;
    /// [`Shooter::flat_steady_speed_mps`]). With CP/W′ the start
    /// moves to it at the end of each early (loose) W′ branch round and,
    /// from the first on, along every accepted step of the branch rounds
    /// (a smooth polish keeps the start it is given), so that the caller
    /// need not solve again at a corrected start. Without CP/W′ it stays at
    /// `initial`: the caller's guess, the steady speed at the best constant
    /// power, is usually the fixed point already (a binding mean-power
    /// limit), and following the iterates' means there, which wander off
    /// and back, costs the research and 30 s plans an SQP iteration.
    Settling { initial: f64 },
}

impl StartSpeed {
    fn initial(&self) -> f64 {
        match *self {
            StartSpeed::Fixed(v) | StartSpeed::Settling { initial: v } => v,
        }
    }
}

/// Where an optimisation starts.
#[derive(Debug, Clone, Copy)]
pub enum Start<'a> {
    /// From these powers (one per interval, a plan that rides without
    /// stalling; feasibility is not required), states ridden from them.
    Powers(&'a [f64]),
    /// From `powers_w`, as [`Start::Powers`], but with each interval's W′
    /// branch on the side of CP that `branch_powers_w` (another plan's
    /// powers) puts it: a start near the optimum in time can be far from it
    /// in which intervals lie above CP.
    Seeded { powers_w: &'a [f64], branch_powers_w: &'a [f64] },
    /// From the end of an earlier solve with the same shooter and limits
    /// (at another start speed): its variables, multipliers, W′ branches
    /// and flip counts.
    Resume(&'a Resume),
}

/// Why the optimiser gave no plan.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum OptimizeError {
    #[error(transparent)]
    Start(#[from] SimError),
    /// The limits cannot all be met; `row` is the worst-violated one at the
    /// closest point the optimiser found.
    /// `unfinished` is where the SQP stood: the limits may yet be feasible
    /// (a linearisation far from the answer can be inconsistent).
    #[error("the limits cannot all be met ({row:?} violated)")]
    Infeasible { row: Row, interval: usize, unfinished: Box<Unfinished> },
    #[error("the optimiser stopped short of an optimum ({}, after {} iterations, KKT residual {:.1e})", .0.report.termination.describe(), .0.report.iterations, .0.report.kkt_residual)]
    NotConverged(Box<Unfinished>),
    /// The caller's deadline ([`cancel`]) passed first.
    #[error("the optimiser ran past its time limit")]
    Cancelled,
}

/// Minimises the finishing time, starting `from` a plan's powers or from
/// an earlier solve's end point (same shooter and limits, another start speed).
///
/// With CP/W′ the W′ kink is first handled by branches (fast); an answer
/// that still has intervals pressing across CP when their flips run out may
/// not be an optimum of the model's problem, and is polished by the smooth model
/// ([`Kink::Smooth`]) from there — kept only if that converges.
pub fn optimize(shooter: &Shooter, start_speed: StartSpeed, limits: &Limits, from: Start<'_>) -> Result<Optimum, OptimizeError> {
    let start_speed_mps = start_speed.initial();
    let tied = matches!(start_speed, StartSpeed::Settling { .. });
    if let Start::Resume(resume) = from {
        if resume.kink == Kink::Smooth {
            let mut nlp = PacingNlp::new(shooter, start_speed_mps, *limits, Kink::Smooth);
            if tied {
                nlp.tie_start();
            }
            nlp.set_speed_floors(&resume.speed_floors_mps);
            nlp.warm_multipliers(resume.multipliers.clone());
            nlp.relayout(&resume.x);
            let outcome = run(&mut nlp, resume.x.clone(), MAX_ITERATIONS, 0, true)?;
            return finish(&nlp, outcome, BranchState::default(), (0, 0));
        }
    }
    let mut nlp = PacingNlp::new(shooter, start_speed_mps, *limits, Kink::Branches);
    if tied {
        nlp.tie_start();
    }
    let mut flips = vec![0_u8; shooter.interval_count()];
    let mut declined = false;
    let mut x = match from {
        Start::Powers(powers_w) | Start::Seeded { powers_w, .. } => {
            let start = nlp.pack(&nlp.consistent_point(powers_w)?);
            nlp.set_branches(if let Start::Seeded { branch_powers_w, .. } = from { branch_powers_w } else { powers_w });
            nlp.fit_speed_floors();
            start
        }
        Start::Resume(resume) => {
            nlp.set_speed_floors(&resume.speed_floors_mps);
            nlp.restore_branches(&resume.branch.branches);
            nlp.warm_multipliers(resume.multipliers.clone());
            flips.clone_from(&resume.branch.flips);
            declined = resume.branch.declined;
            resume.x.clone()
        }
    };
    nlp.relayout(&x);
    let mut relayouts = 0;
    let (mut iterations, mut qp_iterations) = (0, 0);
    // Flipped branches and resumed solves start next to the answer.
    let mut warm = matches!(from, Start::Resume(_));
    // Branch rounds stop early to flip, but a resumed solve's branches are
    // an optimum's already.
    let mut loose = limits.w_prime.is_some() && !warm;
    let mut first_round = true;
    let (outcome, stuck) = loop {
        let tolerance = if loose { FLIP_TOLERANCE } else { KKT_TOLERANCE };
        let outcome = run_to(&mut nlp, x, MAX_ITERATIONS, iterations, warm, tolerance)?;
        iterations += outcome.iterations;
        qp_iterations += outcome.qp_iterations;
        if outcome.status != sqp::Status::Converged {
            break (outcome, false);
        }
        // Intervals held at CP by their W′ branch that would be faster across
        // it, kink optima aside: flip them, each at most `MAX_FLIPS` times.
        let pressing = nlp.pressing_branches(&outcome.x, &outcome.constraints, &outcome.multipliers, BRANCH_ACTIVE, BRANCH_MULTIPLIER);
        let flippable: Vec<(usize, usize)> = pressing.iter().copied().filter(|&(i, _)| flips[i] < MAX_FLIPS).collect();
        if let (true, StartSpeed::Settling { .. }) = (loose, start_speed) {
            // A loose round's answer is near enough to move a settling start
            // to its fixed point; later rounds follow it step by step.
            nlp.set_start_speed(shooter.flat_steady_speed_mps(nlp.unpack(&outcome.x).mean_power_w()));
            nlp.settle_start();
        }
        let most_press = pressing.len() as f64 > SMOOTH_EARLY_SHARE * shooter.interval_count() as f64;
        if std::mem::take(&mut first_round) && loose && most_press {
            match smooth_from(shooter, &nlp, limits, &outcome, (iterations, qp_iterations))? {
                Ok(optimum) => return Ok(optimum),
                // It stopped short: the branch rounds go on, its iterations counted.
                Err(spent) => (iterations, qp_iterations) = (iterations + spent.0, qp_iterations + spent.1),
            }
        }
        // 30 s windows whose ends have moved into other intervals: run again
        // with them read where they lie now.
        let relaid = windows_moved(&mut nlp, &outcome.x, &mut relayouts);
        if flippable.is_empty() && !relaid {
            if !loose {
                break (outcome, !pressing.is_empty());
            }
            // Nothing to flip at the loose tolerance: run on to the full one.
            loose = false;
        }
        // The next round starts from this one's multipliers, but a flipped
        // branch row bounds P from the other side: its multiplier starts at 0.
        let mut multipliers = outcome.multipliers;
        for (i, row) in flippable {
            nlp.flip_branch(i);
            flips[i] += 1;
            multipliers[row] = 0.0;
        }
        nlp.warm_multipliers(multipliers);
        x = outcome.x;
        warm = true;
    };
    let before = (iterations - outcome.iterations, qp_iterations - outcome.qp_iterations);
    // The branch optimum, with `extra` (SQP, QP) iterations of a polish that did not replace it.
    let branched = |outcome, extra: (usize, u32), declined| {
        let branch = BranchState { branches: nlp.branches().to_vec(), flips: flips.clone(), declined };
        finish(&nlp, outcome, branch, (before.0 + extra.0, before.1 + extra.1))
    };
    if !stuck || declined {
        return branched(outcome, (0, 0), declined);
    }
    // Intervals that keep wanting across CP: the optimum may trade W′
    // between intervals at CP, which branches cannot reach. The smooth
    // model can: a few of its iterations show whether that is worth much.
    let branch_point = nlp.unpack(&outcome.x);
    let branch_time_s = branch_point.times_s[shooter.interval_count()];
    let (mut smooth, start) = smooth_model(shooter, &nlp, limits, &branch_point.powers_w)?;
    let probe = match run(&mut smooth, start, POLISH_PROBE, iterations, true) {
        Ok(probe) => probe,
        Err(OptimizeError::Cancelled) => return Err(OptimizeError::Cancelled),
        Err(_) => return branched(outcome, (0, 0), true),
    };
    let mut polish_before = (iterations, qp_iterations);
    let polished = match probe.status {
        sqp::Status::IterationLimit if probe.iterations == POLISH_PROBE => {
            let gain_s = branch_time_s - smooth.unpack(&probe.x).times_s[shooter.interval_count()];
            let feasible = sqp::feasibility_violation(sqp::Nlp::equality_count(&smooth), &probe.constraints) < POLISH_FEASIBLE;
            if feasible && gain_s < POLISH_GAIN * branch_time_s {
                // Worth less than rounding the cues: the branch optimum stands.
                return branched(outcome, (probe.iterations, probe.qp_iterations), true);
            }
            polish_before = (iterations + probe.iterations, qp_iterations + probe.qp_iterations);
            smooth.warm_multipliers(probe.multipliers);
            match run(&mut smooth, probe.x, MAX_ITERATIONS, polish_before.0, true) {
                Ok(polished) => polished,
                Err(OptimizeError::Cancelled) => return Err(OptimizeError::Cancelled),
                Err(_) => return branched(outcome, (probe.iterations, probe.qp_iterations), true),
            }
        }
        _ => probe,
    };
    let slower = smooth.unpack(&polished.x).times_s[shooter.interval_count()] > branch_time_s;
    if polished.status != sqp::Status::Converged {
        // A polish that stops short but rode a plan that keeps every limit
        // and is faster than the branch optimum shows that optimum is none
        // of the model's problem: it is not to be handed out as one. The
        // faster plan, uncertified, is the answer's candidate.
        let faster = polished
            .best_feasible
            .as_ref()
            .map(|x| smooth.unpack(x))
            .filter(|pt| pt.times_s[shooter.interval_count()] < branch_time_s - POLISH_GAIN * branch_time_s);
        if let Some(pt) = faster {
            let totals = (polish_before.0 + polished.iterations, polish_before.1 + polished.qp_iterations);
            let report = report(&smooth, polished.status, totals, polished.kkt_residual);
            // Where the polish stood goes last: a rerun with more bends as
            // nodes starts there ([`Unfinished`]).
            let candidates_w = vec![pt.powers_w, branch_point.powers_w, smooth.unpack(&polished.x).powers_w];
            return Err(OptimizeError::NotConverged(Box::new(Unfinished { report, candidates_w })));
        }
    }
    if polished.status != sqp::Status::Converged || slower {
        // The smooth model's SQP can stall far from an optimum (its free
        // recovery directions), its linearised rows can look inconsistent
        // there, or it can end at another, slower local optimum; the branch
        // optimum, feasible and converged, is then the answer.
        let spent = (polish_before.0 - iterations + polished.iterations, polish_before.1 - qp_iterations + polished.qp_iterations);
        return branched(outcome, spent, true);
    }
    finish(&smooth, polished, BranchState::default(), polish_before)
}

/// The smooth model ([`Kink::Smooth`]) of `branch`'s problem, at its start
/// speed and speed floors, and its point for `powers_w` (states ridden).
fn smooth_model<'a>(
    shooter: &'a Shooter,
    branch: &PacingNlp<'_>,
    limits: &Limits,
    powers_w: &[f64],
) -> Result<(PacingNlp<'a>, Vec<f64>), OptimizeError> {
    let mut smooth = PacingNlp::new(shooter, branch.start_speed_mps(), *limits, Kink::Smooth);
    smooth.set_speed_floors(branch.speed_floors_mps());
    smooth.tie_start_as(branch);
    let start = smooth.pack(&smooth.consistent_point(powers_w)?);
    smooth.relayout(&start);
    Ok((smooth, start))
}

/// The smooth model's optimum from the point where a branch run (of
/// `branch`) ended, if that SQP converges; `before` (SQP, QP) iterations
/// went first. Otherwise the (SQP, QP) iterations it spent (none counted
/// for a run that left the model's domain, as the polish does).
fn smooth_from(
    shooter: &Shooter,
    branch: &PacingNlp<'_>,
    limits: &Limits,
    outcome: &sqp::Outcome,
    before: (usize, u32),
) -> Result<Result<Optimum, (usize, u32)>, OptimizeError> {
    let (mut smooth, start) = smooth_model(shooter, branch, limits, &branch.unpack(&outcome.x).powers_w)?;
    match run(&mut smooth, start, MAX_ITERATIONS, before.0, true) {
        Ok(polished) if polished.status == sqp::Status::Converged => finish(&smooth, polished, BranchState::default(), before).map(Ok),
        Ok(stopped) => Ok(Err((stopped.iterations, stopped.qp_iterations))),
        Err(OptimizeError::Cancelled) => Err(OptimizeError::Cancelled),
        Err(_) => Ok(Err((0, 0))),
    }
}

/// One SQP run of at most `max_iterations`, `warm` if `x` lies near the
/// answer; `done` iterations went before (for the error).
/// A converged run whose 30 s windows have moved into other intervals runs
/// again, warm, with them read where they lie ([`PacingNlp::relayout`]).
fn run(nlp: &mut PacingNlp<'_>, x: Vec<f64>, max_iterations: usize, done: usize, warm: bool) -> Result<sqp::Outcome, OptimizeError> {
    let mut outcome = run_to(nlp, x, max_iterations, done, warm, KKT_TOLERANCE)?;
    let mut relayouts = 0;
    while outcome.status == sqp::Status::Converged && windows_moved(nlp, &outcome.x, &mut relayouts) {
        nlp.warm_multipliers(outcome.multipliers.clone());
        let (iterations, qp_iterations) = (outcome.iterations, outcome.qp_iterations);
        let mut next = run_to(nlp, outcome.x, max_iterations, done + iterations, true, KKT_TOLERANCE)?;
        next.iterations += iterations;
        next.qp_iterations += qp_iterations;
        outcome = next;
    }
    Ok(outcome)
}

/// Whether the 30 s windows at `x` have moved since the layout was fixed
/// (fixing it anew, [`PacingNlp::relayout`]), counted in `relayouts`; past
/// `MAX_RELAYOUTS` the windows are read where they lie from then on.
fn windows_moved(nlp: &mut PacingNlp<'_>, x: &[f64], relayouts: &mut usize) -> bool {
    let moved = nlp.relayout(x);
    *relayouts += usize::from(moved);
    if *relayouts > MAX_RELAYOUTS {
        nlp.free_windows();
    }
    moved
}

/// [`run`], stopping at a KKT residual of `tolerance` (a stall then counts
/// as converged below the larger of it and `KKT_ACCEPTABLE`).
fn run_to(
    nlp: &mut PacingNlp<'_>,
    x: Vec<f64>,
    max_iterations: usize,
    done: usize,
    warm: bool,
    tolerance: f64,
) -> Result<sqp::Outcome, OptimizeError> {
    let settings = sqp::Settings { max_iterations, tolerance, acceptable_tolerance: KKT_ACCEPTABLE.max(tolerance), warm_start: warm };
    // The SQP leaves the model's domain only if an accepted point cannot be
    // ridden again: a numerical failure, reported as such.
    let Some(outcome) = sqp::solve(nlp, x, &settings) else {
        let report = report(nlp, sqp::Status::LeftDomain, (done, 0), f64::NAN);
        return Err(OptimizeError::NotConverged(Box::new(Unfinished { report, candidates_w: Vec::new() })));
    };
    if outcome.status == sqp::Status::Cancelled {
        return Err(OptimizeError::Cancelled);
    }
    Ok(outcome)
}

/// The optimum (or the error) at the end of the last SQP run, with where
/// its branch rounds ended and the iterations of the runs before it
/// (`before`: SQP, QP).
fn finish(nlp: &PacingNlp<'_>, outcome: sqp::Outcome, branch: BranchState, before: (usize, u32)) -> Result<Optimum, OptimizeError> {
    let report = report(nlp, outcome.status, (before.0 + outcome.iterations, before.1 + outcome.qp_iterations), outcome.kkt_residual);
    match outcome.status {
        sqp::Status::Converged => Ok(Optimum {
            // A coasting interval the QP left a rounding below 0 W coasts.
            powers_w: nlp.unpack(&outcome.x).powers_w.into_iter().map(|p| p.max(0.0)).collect(),
            start_speed_mps: nlp.start_speed_mps(),
            report,
            resume: Resume {
                kink: nlp.kink(),
                x: outcome.x,
                multipliers: outcome.multipliers,
                branch,
                speed_floors_mps: nlp.speed_floors_mps().to_vec(),
            },
        }),
        sqp::Status::Inconsistent => {
            let (worst, _) = sqp::worst_violation(sqp::Nlp::equality_count(nlp), &outcome.constraints);
            let row = nlp.rows()[worst];
            Err(OptimizeError::Infeasible { row, interval: row.interval(), unfinished: Box::new(unfinished(nlp, &outcome, report)) })
        }
        sqp::Status::Cancelled => Err(OptimizeError::Cancelled),
        _ => Err(OptimizeError::NotConverged(Box::new(unfinished(nlp, &outcome, report)))),
    }
}

/// The solver facts of a run of `nlp` that ended with `status` after
/// `(SQP, QP)` iterations in all.
fn report(nlp: &PacingNlp<'_>, status: sqp::Status, (iterations, qp_iterations): (usize, u32), kkt_residual: f64) -> SolverReport {
    let (termination, qp_status) = Termination::of(status);
    SolverReport {
        method: "sqp",
        iterations,
        converged: status == sqp::Status::Converged,
        termination,
        qp_status,
        kkt_residual,
        qp_iterations,
        variables: sqp::Nlp::dimension(nlp),
        constraints: nlp.rows().len(),
    }
}

/// A run that stopped short: its facts and the powers worth trying as a plan.
fn unfinished(nlp: &PacingNlp<'_>, outcome: &sqp::Outcome, report: SolverReport) -> Unfinished {
    let mut candidates_w: Vec<Vec<f64>> = outcome.best_feasible.iter().map(|x| nlp.unpack(x).powers_w).collect();
    candidates_w.push(nlp.unpack(&outcome.x).powers_w);
    Unfinished { report, candidates_w }
}
