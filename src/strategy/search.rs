//! The root search both baselines run: the largest value whose ride keeps
//! every limit, by regula falsi on the limit that crosses.

use crate::problem::Problem;
use crate::sim::{PowerTrace, SimError};

/// How far a ride oversteps each limit that a plan's shape does not already
/// guarantee, the ones the problem sets: the relative excess of mean, work,
/// normalized and 30 s power over their limits, and the W′ deficit as a
/// fraction of W′ (≤ 0 when kept).
fn limit_excesses(problem: &Problem, trace: &PowerTrace) -> Vec<(&'static str, f64)> {
    let l = &problem.limits;
    // Only the figures a limit asks for: NP and the 30 s peak cost more than the ride.
    let excess = [
        ("mean_power_w", l.mean_power_w.map(|v| trace.work_j() / trace.duration_s() / v - 1.0)),
        ("work_j", l.work_j.map(|v| trace.work_j() / v - 1.0)),
        ("normalized_power_w", l.normalized_power_w.map(|v| trace.normalized_power_w() / v - 1.0)),
        ("peak_30s_w", l.peak_30s_w.map(|v| trace.max_30s_power_w() / v - 1.0)),
        ("w_prime_j", l.w_prime.map(|wp| -trace.lowest_w_prime_balance_j(&wp) / wp.w_prime_j)),
    ];
    excess.into_iter().filter_map(|(name, e)| e.map(|e| (name, e))).collect()
}

/// The limit a ride's power trace oversteps most (see [`limit_excesses`])
/// and by how much; ("", −∞) when the problem sets none.
pub(super) fn worst_limit(problem: &Problem, trace: &PowerTrace) -> (&'static str, f64) {
    limit_excesses(problem, trace).into_iter().fold(("", f64::NEG_INFINITY), |w, c| if c.1 > w.1 { c } else { w })
}

/// A ride's relative excess over each limit a search keeps (> 0: broken),
/// in an order fixed for the search.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Excess(pub(super) Vec<f64>);

impl Excess {
    /// A ride's excess over each limit the problem sets ([`limit_excesses`]).
    pub(super) fn of(problem: &Problem, trace: &PowerTrace) -> Self {
        Excess(limit_excesses(problem, trace).into_iter().map(|(_, e)| e).collect())
    }

    /// The largest excess: ≤ 0 when every limit is kept (−∞ with none).
    pub(super) fn worst(&self) -> f64 {
        self.0.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    }

    /// Which limit is broken worst (`None` with none).
    pub(super) fn worst_limit(&self) -> Option<usize> {
        (0..self.0.len()).max_by(|&a, &b| self.0[a].total_cmp(&self.0[b]))
    }
}

/// Which end of the bracket the last search step moved.
#[derive(PartialEq)]
enum Moved {
    Low,
    High,
    Neither,
}

/// Finds the largest x in [lo, hi] whose worst limit excess is ≤ 0, given
/// `lo_excess` (≤ 0, or a stall: the answer lies higher) and `hi_excess`
/// (> 0; `None` when unknown). Illinois regula falsi on the excess of the
/// limit broken worst at the high end — the worst excess bends where the
/// worst limit changes, that limit's own excess does not — with bisection
/// while an end has no value; stops when the bracket is narrower than
/// `tolerance` or the low end meets its binding limit to 1e-11. Returns the
/// low end and its excess.
pub(super) fn search_largest(
    mut lo: f64,
    mut lo_excess: Result<Excess, SimError>,
    mut hi: f64,
    mut hi_excess: Option<Excess>,
    tolerance: f64,
    excess: impl Fn(f64) -> Result<Excess, SimError>,
) -> (f64, Result<Excess, SimError>) {
    // Illinois weights on the two ends' values of the limit interpolated.
    let (mut lo_weight, mut hi_weight) = (1.0, 1.0);
    let mut moved = Moved::Neither;
    let mut limit = None;
    for _ in 0..SEARCH_STEPS {
        if hi - lo <= tolerance || matches!(&lo_excess, Ok(e) if e.worst() >= -SEARCH_MET) {
            break;
        }
        let crossing = hi_excess.as_ref().and_then(Excess::worst_limit);
        if crossing != limit {
            (lo_weight, hi_weight, moved, limit) = (1.0, 1.0, Moved::Neither, crossing);
        }
        let ends = match (crossing, &lo_excess, &hi_excess) {
            (Some(j), Ok(a), Some(b)) => Some((lo_weight * a.0[j], hi_weight * b.0[j])).filter(|(a, b)| a.is_finite() && b.is_finite()),
            _ => None,
        };
        // A secant point within rounding of an end (the root sits at that
        // end) is moved half the tolerance inside: one more ride then
        // closes the bracket, where bisection would take dozens.
        let x = match ends {
            Some((a, b)) => lo + (hi - lo) * a / (a - b),
            None => f64::NAN,
        };
        let x = if x.is_finite() { x.max(lo + 0.5 * tolerance).min(hi - 0.5 * tolerance) } else { 0.5 * (lo + hi) };
        match excess(x) {
            Ok(e) if e.worst() > 0.0 => {
                hi = x;
                hi_excess = Some(e);
                if moved == Moved::High {
                    lo_weight *= 0.5;
                }
                hi_weight = 1.0;
                moved = Moved::High;
            }
            Ok(e) => {
                lo = x;
                lo_excess = Ok(e);
                if moved == Moved::Low {
                    hi_weight *= 0.5;
                }
                lo_weight = 1.0;
                moved = Moved::Low;
            }
            Err(e) => {
                lo = x;
                lo_excess = Err(e);
                moved = Moved::Neither;
            }
        }
    }
    (lo, lo_excess)
}

/// Most steps of [`search_largest`].
const SEARCH_STEPS: usize = 200;
/// Relative excess within which a binding limit counts as met exactly: the
/// start-speed fixed point settles a ride's mean power to 1e-9 W (a few
/// parts in 10¹², the finest the excess is known), so closer is noise.
const SEARCH_MET: f64 = 1e-11;

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `search_largest` on [lo, hi] for a made-up excess, counting its evaluations.
    fn searched(lo: f64, hi: f64, tolerance: f64, f: impl Fn(f64) -> Vec<f64>) -> (f64, usize) {
        let calls = std::cell::Cell::new(0);
        let excess = |x: f64| {
            calls.set(calls.get() + 1);
            Ok(Excess(f(x)))
        };
        let (lo_e, hi_e) = (excess(lo), excess(hi).ok());
        let (x, e) = search_largest(lo, lo_e, hi, hi_e, tolerance, excess);
        assert!(e.expect("no stall").worst() <= 0.0);
        (x, calls.get() - 2)
    }

    /// Two limits, one worst at the low end and the other crossing zero: the
    /// search interpolates the crossing limit and lands on its root at once,
    /// where interpolating the worst excess (bent where the worst limit
    /// changes) creeps up on it.
    #[test]
    fn the_search_follows_the_limit_that_crosses() {
        let (x, rides) = searched(0.0, 3.0, 1e-9, |x| vec![x - 2.0, 0.1 * x - 0.5]);
        assert!((x - 2.0).abs() < 1e-9, "{x}");
        assert!(rides <= 2, "{rides} rides");
    }

    /// A root within rounding of the high end: one step just inside it closes
    /// the bracket (bisection towards it takes dozens of rides).
    #[test]
    fn a_root_at_the_bracket_end_takes_one_more_ride() {
        let (x, rides) = searched(0.0, 3.0, 1e-9, |x| vec![x - 3.0 + 1e-14]);
        assert!(3.0 - x <= 1e-9, "{x}");
        assert!(rides <= 2, "{rides} rides");
    }
}
