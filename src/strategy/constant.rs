//! The `constant` baseline: the largest constant power the limits allow.

use super::PlanError;
use super::evaluate::evaluate;
use super::search::{Excess, search_largest};
use crate::problem::{Limits, Problem};
use crate::sim::{PowerProfile, PowerTrace, SimError};

/// Search ceiling for a constant power when only work or W′ bound it, W.
const CONSTANT_SEARCH_CEILING_W: f64 = 2500.0;

/// The largest constant power the limits allow (docs/model.md `constant`).
/// Mean, normalized and peak-30-s power of a constant plan all equal the
/// power itself; work and W′ balance are monotone in it and are met by
/// regula falsi to 1e-6 W (or exactly, to 1e-11, when they bind).
pub fn constant_power_w(problem: &Problem) -> Result<f64, PlanError> {
    let l = &problem.limits;
    let direct = power_ceiling_w(&problem.limits)?;
    let needs_search = l.work_j.is_some() || l.w_prime.is_some();
    // How far a constant power oversteps the work and W′ limits (Err: stall).
    let excess = |p: f64| -> Result<Excess, SimError> {
        let (ride, _) = evaluate(problem, &PowerProfile::constant(p))?;
        let trace = PowerTrace::from_ride(&ride);
        let work = l.work_j.map(|w| trace.work_j() / w - 1.0);
        let balance = l.w_prime.map(|wp| -trace.lowest_w_prime_balance_j(&wp) / wp.w_prime_j);
        Ok(Excess(work.into_iter().chain(balance).collect()))
    };
    if !needs_search {
        return Ok(direct);
    }
    let limit = if l.work_j.is_some() { "work_j" } else { "w_prime_j" };
    let hi_cap = direct.min(CONSTANT_SEARCH_CEILING_W);
    let hi_excess = match excess(hi_cap) {
        Ok(e) if e.worst() <= 0.0 && direct.is_finite() => return Ok(direct),
        Ok(e) if e.worst() <= 0.0 => {
            return Err(PlanError::Infeasible {
                limit,
                message: format!("the limits allow more than {CONSTANT_SEARCH_CEILING_W} W; give max_power_w or mean_power_w too"),
            });
        }
        Ok(e) => Some(e),
        Err(_) => None,
    };
    // A constant CP never draws on W′: with W′ the only limit searched, the
    // search starts there, far nearer the answer than the floor power (at
    // which the rider may not even get round).
    let floor = l.min_power_w;
    let near_cp = l.w_prime.map(|wp| wp.cp_w).filter(|&cp| l.work_j.is_none() && cp > floor && cp < hi_cap);
    let (lo, lo_excess) = match near_cp.map(|cp| (cp, excess(cp))) {
        Some((cp, Ok(e))) if e.worst() <= 0.0 => (cp, Ok(e)),
        _ => (floor, excess(floor)),
    };
    let (lo, lo_excess) = match lo_excess {
        Ok(e) if e.worst() > 0.0 => (lo, Ok(e)),
        lo_excess => search_largest(lo, lo_excess, hi_cap, hi_excess, 1e-6, excess),
    };
    match lo_excess {
        Ok(e) if e.worst() <= 0.0 => Ok(lo),
        Ok(_) => Err(PlanError::Infeasible { limit, message: constant_shortfall(problem, lo) }),
        Err(e) => Err(PlanError::Ride(e)),
    }
}

/// Why even the floor power breaks the work or W′ limit, and where.
fn constant_shortfall(problem: &Problem, power_w: f64) -> String {
    let floor = format!("even the lowest allowed power ({power_w} W) does not meet it");
    let (Some(wp), Ok((ride, _))) = (problem.limits.w_prime, evaluate(problem, &PowerProfile::constant(power_w))) else {
        return floor;
    };
    let mut balance = wp.w_prime_j;
    for step in &ride.steps {
        balance = wp.step(balance, step.power_w, step.duration_s());
        if balance < 0.0 {
            return format!("{floor}: W′ runs out at {:.0} m", step.end_m);
        }
    }
    floor
}

/// The lowest of the limits that no plan's mean power can exceed (mean,
/// normalized, 30 s peak and max power) — an error naming `min_power_w` when
/// the floor lies above it, since every plan's mean is at least the floor.
pub(super) fn power_ceiling_w(l: &Limits) -> Result<f64, PlanError> {
    let ceiling = [l.mean_power_w, l.normalized_power_w, l.peak_30s_w, l.max_power_w].into_iter().flatten().fold(f64::INFINITY, f64::min);
    if l.min_power_w > ceiling {
        return Err(PlanError::Infeasible {
            limit: "min_power_w",
            message: format!("{} W is above the {ceiling} W that the power limits allow", l.min_power_w),
        });
    }
    Ok(ceiling)
}
