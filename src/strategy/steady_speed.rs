//! The `steady_speed` baseline (the research's heuristic): the highest
//! target speed whose plan — the power that holds it on every stretch —
//! keeps the limits, found from an estimate without inertia.

use super::PlanError;
use super::constant::power_ceiling_w;
use super::evaluate::{evaluate, evaluate_near, evaluate_within, flat_steady_speed_mps};
use super::search::{Excess, search_largest, worst_limit};
use crate::physics::{ForceModel, RoadConditions};
use crate::problem::Problem;
use crate::sim::{PowerProfile, PowerTrace, SimError, road_pieces};

/// The steady-speed search's trials meet it to this, W, first: 10⁻⁶ W in
/// the mean moves the start by ~10⁻⁸ m/s and a limit's relative excess by
/// ~10⁻¹², so it matters only within `STEADY_TRIAL_REFINE` of a limit,
/// where the trial is refined to `START_FIXED_POINT_W`. (The fixed point
/// contracts by ~5·10⁻⁴ a step: this spares the third ride of most trials.)
const STEADY_TRIAL_W: f64 = 1e-6;
const STEADY_TRIAL_REFINE: f64 = 1e-6;

/// The `steady_speed` plan for `target_mps` (docs/model.md, the research's
/// heuristic): in every stretch of constant road and wind, the crank power
/// that holds the target speed there, clipped to [min_power_w, max_power_w];
/// each cue interval gets the distance-weighted mean of its stretches.
pub(crate) fn steady_speed_profile(problem: &Problem, target_mps: f64) -> PowerProfile {
    PowerProfile::per_interval(problem.options.cue_interval_m, &steady_speed_powers(problem, target_mps))
}

/// The per-interval powers of [`steady_speed_profile`].
pub(crate) fn steady_speed_powers(problem: &Problem, target_mps: f64) -> Vec<f64> {
    SteadyPlanner::new(problem).powers_w(target_mps)
}

/// The road pieces of a problem, ready to price steady-speed plans.
struct SteadyPlanner<'a> {
    problem: &'a Problem,
    model: ForceModel,
    /// (interval, length, road) of every piece.
    pieces: Vec<(usize, f64, RoadConditions)>,
}

impl<'a> SteadyPlanner<'a> {
    fn new(problem: &'a Problem) -> Self {
        let distance_m = problem.course.distance_m();
        let breaks = problem.options.interval_breaks_m(distance_m);
        let pieces = road_pieces(&problem.course, &problem.rider, &problem.environment, &breaks)
            .into_iter()
            .map(|piece| {
                let k = problem.options.interval_index(0.5 * (piece.start_m + piece.end_m), distance_m);
                (k, piece.end_m - piece.start_m, piece.road)
            })
            .collect();
        Self { problem, model: ForceModel::new(&problem.rider, problem.environment.air_density_kg_m3), pieces }
    }

    /// Each interval's distance-weighted mean of the clipped powers that hold `target_mps`.
    fn powers_w(&self, target_mps: f64) -> Vec<f64> {
        let (p, distance_m) = (self.problem, self.problem.course.distance_m());
        let (lo, hi) = p.limits.power_bounds_w();
        let mut energy = vec![0.0; p.options.interval_count(distance_m)];
        for (k, length_m, road) in &self.pieces {
            energy[*k] += self.model.crank_power_w(target_mps, road, 0.0).clamp(lo, hi) * length_m;
        }
        energy
            .iter()
            .enumerate()
            .map(|(k, e)| {
                let (start, end) = p.options.interval_bounds_m(k, distance_m);
                e / (end - start)
            })
            .collect()
    }

    /// [`ForceModel::steady_speed_mps`] by a few Newton steps from `guess_mps`
    /// (enough for an estimate), falling back to its bisection.
    fn quick_steady_speed_mps(&self, power_w: f64, road: &RoadConditions, guess_mps: f64) -> f64 {
        let net = |v: f64| self.model.net_force_n(power_w, v, road);
        let mut v = guess_mps;
        for _ in 0..8 {
            let f = net(v);
            let slope = (net(v + 1e-6) - f) / 1e-6;
            let next = v - f / slope;
            if !(next.is_finite() && next > 1.0) {
                break;
            }
            if (next - v).abs() < 1e-7 {
                return next;
            }
            v = next;
        }
        self.model.steady_speed_mps(power_w, road)
    }

    /// The highest target in [floor, ceiling] whose plan ridden without
    /// inertia keeps the limits (mean, work, NP, 30 s and W′ alike; to
    /// 1e-5 m/s), with the slope there of the excess of the limit it meets
    /// (relative excess per m/s); `None` unless the floor keeps them and the
    /// ceiling does not. It costs no ride. At the lowest targets a climb's
    /// power can be just what holds the rider at a standstill, where the
    /// ride without inertia never gets going: the floor doubles until it can.
    fn estimated_target(&self, floor: f64, ceiling: f64) -> Option<(f64, f64)> {
        let mut floor = floor;
        let lo = loop {
            match self.quasi_steady_excess(floor) {
                Some(e) => break e,
                None if 2.0 * floor < ceiling => floor *= 2.0,
                None => return None,
            }
        };
        // Above the floor, a piece that cannot be held breaks the limits.
        let quasi = |v: f64| self.quasi_steady_excess(v).unwrap_or_else(|| Excess(vec![f64::INFINITY]));
        let hi = quasi(ceiling);
        if !(lo.worst() <= 0.0 && hi.worst() > 0.0) {
            return None;
        }
        let v = search_largest(floor, Ok(lo), ceiling, Some(hi), 1e-5, |v| Ok(quasi(v))).0;
        let h = 1e-4 * v;
        let (at, above) = (quasi(v), quasi(v + h));
        let j = above.worst_limit()?;
        let slope = (above.0[j] - at.0.get(j)?) / h;
        slope.is_finite().then_some((v, slope))
    }

    /// The limits' excesses ([`limit_excesses`]) of the plan for
    /// `target_mps` ridden without inertia; `None` where a piece cannot be
    /// held. A cheap guide to where the search should start.
    fn quasi_steady_excess(&self, target_mps: f64) -> Option<Excess> {
        Some(Excess::of(self.problem, &PowerTrace::from_pieces(self.quasi_steady_pieces(target_mps)?)))
    }

    /// The time-weighted mean power of the plan for `target_mps` ridden
    /// without inertia (NaN where a piece cannot be held). A cheap guide to
    /// a ride's mean power.
    fn quasi_steady_mean_w(&self, target_mps: f64) -> f64 {
        let Some(pieces) = self.quasi_steady_pieces(target_mps) else { return f64::NAN };
        let (work_j, time_s) = pieces.iter().fold((0.0, 0.0), |(w, t), (dt, p)| (w + p * dt, t + dt));
        work_j / time_s
    }

    /// The plan for `target_mps` ridden without inertia, as (duration,
    /// power) pieces: each piece at the steady speed of its interval's
    /// power; `None` where that speed is 0 (the power cannot hold the rider
    /// on the piece's gradient).
    fn quasi_steady_pieces(&self, target_mps: f64) -> Option<Vec<(f64, f64)>> {
        let powers = self.powers_w(target_mps);
        self.pieces
            .iter()
            .map(|(k, length_m, road)| {
                let v = self.quick_steady_speed_mps(powers[*k], road, target_mps);
                (v > 0.0).then(|| (length_m / v, powers[*k]))
            })
            .collect()
    }
}

/// Factor between the first two target speeds while bracketing from a
/// flat-road guess (it squares at every further step).
const BRACKET_STEP: f64 = 1.1;
/// Lowest and highest target speeds searched by `steady_speed`, m/s.
const STEADY_SPEED_RANGE_MPS: (f64, f64) = (1.0, 30.0);

/// The highest target speed whose `steady_speed` plan keeps the limits, to
/// 1e-9 m/s or with a binding limit met to 1e-11, with the mean power of
/// its ride (which seeds that ride's start-speed search again). The search
/// starts from where the limits are met without inertia (else the flat
/// steady speed at the tightest power ceiling), brackets the answer in
/// growing steps, then closes in by regula falsi.
pub(super) fn steady_speed_search(problem: &Problem) -> Result<(f64, Option<f64>), PlanError> {
    // The rides so far, (target, mean power, that mean less the mean without
    // inertia): the difference at the two nearest targets, added to the new
    // target's mean without inertia, predicts its ride's mean, which seeds
    // its start-speed search (the difference varies far more slowly with
    // the target than the mean does); the means themselves where there is
    // no mean without inertia (a piece the rider cannot hold).
    let rides = std::cell::RefCell::new(Vec::<(f64, f64, f64)>::new());
    let planner = SteadyPlanner::new(problem);
    let excess = |v: f64| -> Result<Excess, SimError> {
        let profile = PowerProfile::per_interval(problem.options.cue_interval_m, &planner.powers_w(v));
        let quasi_w = planner.quasi_steady_mean_w(v);
        let inertia: Vec<(f64, f64)> = rides.borrow().iter().filter(|r| r.2.is_finite()).map(|&(target, _, d)| (target, d)).collect();
        let means: Vec<(f64, f64)> = rides.borrow().iter().map(|&(target, mean, _)| (target, mean)).collect();
        let predicted = match predicted_w(&inertia, v) {
            Some(d) if quasi_w.is_finite() => Some(quasi_w + d),
            _ => predicted_w(&means, v),
        };
        let guess = predicted.unwrap_or_else(|| profile.nominal_mean_w(problem.course.distance_m()));
        let (ride, _) = evaluate_within(problem, &profile, guess, STEADY_TRIAL_W)?;
        let mut trace = PowerTrace::from_ride(&ride);
        let mut excess = Excess::of(problem, &trace);
        if excess.0.iter().any(|e| e.abs() < STEADY_TRIAL_REFINE) {
            let (ride, _) = evaluate_near(problem, &profile, trace.work_j() / trace.duration_s())?;
            trace = PowerTrace::from_ride(&ride);
            excess = Excess::of(problem, &trace);
        }
        let mean_w = trace.work_j() / trace.duration_s();
        rides.borrow_mut().push((v, mean_w, mean_w - quasi_w));
        Ok(excess)
    };
    let (floor, ceiling) = STEADY_SPEED_RANGE_MPS;
    let tightest = power_ceiling_w(&problem.limits).unwrap_or(f64::INFINITY);
    let flat_guess = if tightest.is_finite() { flat_steady_speed_mps(problem, tightest) } else { 10.0 }.clamp(floor, ceiling);
    // The ride without inertia says closely where the answer lies: start
    // there and bracket in small, growing steps.
    let estimate = planner.estimated_target(floor, ceiling);
    let guess = estimate.map_or(flat_guess, |(v, _)| v);
    let fits = |e: &Result<Excess, SimError>| !matches!(e, Ok(x) if x.worst() > 0.0);
    let (mut lo, mut lo_excess) = (guess, excess(guess));
    // From the estimate, the first step is Newton's with the estimate's
    // slope, a fifth longer so that it brackets; then the steps double.
    let mut step = match (estimate, &lo_excess) {
        (Some((v, slope)), Ok(e)) if slope > 0.0 => 1.0 + (1.2 * e.worst().abs() / (slope * v)).clamp(1e-6, BRACKET_STEP - 1.0),
        _ => BRACKET_STEP,
    };
    let mut hi = guess;
    let mut hi_excess: Option<Excess>;
    if fits(&lo_excess) {
        loop {
            if lo >= ceiling {
                return Ok((ceiling, None));
            }
            let up = (lo * step).min(ceiling);
            step = step * step;
            match excess(up) {
                Ok(e) if e.worst() > 0.0 => {
                    (hi, hi_excess) = (up, Some(e));
                    break;
                }
                other => (lo, lo_excess) = (up, other),
            }
        }
    } else {
        hi_excess = lo_excess.clone().ok();
        loop {
            if lo <= floor {
                let (ride, _) = evaluate(problem, &steady_speed_profile(problem, floor))?;
                let (limit, _) = worst_limit(problem, &PowerTrace::from_ride(&ride));
                return Err(PlanError::Infeasible { limit, message: format!("even holding {floor} m/s breaks it") });
            }
            let down = (lo / step).max(floor);
            step = step * step;
            let e = excess(down);
            if fits(&e) {
                (lo, lo_excess) = (down, e);
                break;
            }
            (hi, hi_excess) = (down, e.ok());
            lo = down;
        }
    }
    let (lo, lo_excess) = search_largest(lo, lo_excess, hi, hi_excess, 1e-9, excess);
    match lo_excess {
        Ok(_) => Ok((lo, rides.borrow().iter().find(|r| r.0 == lo).map(|r| r.1))),
        Err(e) => Err(PlanError::Ride(e)),
    }
}

/// A ride's figure (W: its mean power, or that mean's excess over the
/// mean without inertia) at target `v`, from (target, figure) pairs of the
/// rides so far: by linear interpolation (or extrapolation) between the two
/// with the nearest targets; the only one's alone.
fn predicted_w(rides: &[(f64, f64)], v: f64) -> Option<f64> {
    let mut near: Vec<&(f64, f64)> = rides.iter().collect();
    near.sort_by(|a, b| (a.0 - v).abs().total_cmp(&(b.0 - v).abs()));
    match near.as_slice() {
        [] => None,
        [(_, m)] => Some(*m),
        [(v0, m0), (v1, m1), ..] if (v1 - v0).abs() > 1e-12 => Some(m0 + (m1 - m0) * (v - v0) / (v1 - v0)),
        [(_, m0), ..] => Some(*m0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::WindVector;
    use crate::strategy::test_problem as problem;

    #[test]
    fn a_new_ride_is_predicted_from_the_nearest_two() {
        assert_eq!(predicted_w(&[], 5.0), None);
        assert_eq!(predicted_w(&[(6.0, 280.0)], 5.0), Some(280.0));
        let rides = [(6.0, 280.0), (9.0, 400.0), (6.5, 290.0)];
        // Nearest to 6.2: 6.0 and 6.5 → 280 + 10·0.2/0.5.
        assert!((predicted_w(&rides, 6.2).unwrap() - 284.0).abs() < 1e-12);
    }

    /// Newton's steady speed agrees with the bisection's, uphill, downhill
    /// and into wind, from a poor first guess.
    #[test]
    fn the_quick_steady_speed_is_the_steady_speed() {
        let p = problem(r#"{"segments": [{"length_m": 1000, "grade": 0.0}]}"#, r#"{"mean_power_w": 250}"#);
        let planner = SteadyPlanner::new(&p);
        for (grade, wind) in [(0.0, 0.0), (0.06, 0.0), (-0.04, 0.0), (0.0, 6.0)] {
            let road = RoadConditions::new(grade, 0.004, Some(0.0), WindVector { speed_mps: wind, from_deg: 0.0 });
            for power in [50.0, 250.0, 600.0] {
                let exact = planner.model.steady_speed_mps(power, &road);
                let quick = planner.quick_steady_speed_mps(power, &road, 25.0);
                assert!((quick - exact).abs() < 1e-6, "{grade} {wind} {power}: {quick} vs {exact}");
            }
        }
    }

    /// On a flat windless course without bounds the steady-speed plan is one
    /// constant power, so the estimate without inertia is that power.
    #[test]
    fn without_inertia_a_flat_steady_plan_averages_its_power() {
        let p = problem(r#"{"segments": [{"length_m": 4000, "grade": 0.0}]}"#, r#"{"mean_power_w": 250}"#);
        let planner = SteadyPlanner::new(&p);
        let v = flat_steady_speed_mps(&p, 250.0);
        assert!((planner.quasi_steady_mean_w(v) - 250.0).abs() < 1e-6);
        assert!((steady_speed_search(&p).unwrap().0 - v).abs() < 1e-6);
    }

    /// With a CP/W′ pair binding on a rolling course the estimate without
    /// inertia sees the W′ limit, not just the mean (which it would meet at
    /// a far higher target): it lies within 0.5 % of the target found.
    #[test]
    fn the_estimate_without_inertia_sees_a_binding_w_prime_limit() {
        let course = r#"{"segments": [{"length_m": 1500, "grade": 0.0}, {"length_m": 1000, "grade": 0.04}, {"length_m": 1000, "grade": -0.04}, {"length_m": 1500, "grade": 0.0}]}"#;
        let p = problem(course, r#"{"mean_power_w": 300, "max_power_w": 450, "cp_w": 250, "w_prime_j": 8000}"#);
        let planner = SteadyPlanner::new(&p);
        let (estimate, slope) = planner.estimated_target(1.0, 30.0).expect("an estimate");
        let target = steady_speed_search(&p).unwrap().0;
        assert!(slope > 0.0 && (estimate / target - 1.0).abs() < 5e-3, "estimate {estimate}, target {target}");
        let found = PowerTrace::from_ride(&evaluate(&p, &steady_speed_profile(&p, target)).unwrap().0);
        let mean_only = planner.quasi_steady_mean_w(target * 1.02);
        assert!(found.lowest_w_prime_balance_j(&p.limits.w_prime.unwrap()).abs() < 1.0 && mean_only < 300.0, "the W′ limit binds");
    }
}
