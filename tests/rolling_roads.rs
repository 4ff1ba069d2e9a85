//! Property: on any rolling road — bends, U-turns, grades to ±15 %, wind —
//! under any feasible set of limits, with the corners taken at the practical
//! limit or lean-limited, the optimiser converges to a plan that keeps every
//! limit and beats both baselines (all but `UNCERTIFIED_AT_MOST` of the
//! sample, which must say so and keep the limits all the same).

use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use proptest::test_runner::TestCaseError;
use std::collections::BTreeSet;
use std::sync::Mutex;
use velopace::request::parse;
use velopace::strategy::{PlanError, plan};

/// A segment: length, grade, heading change and, for some, a bend radius
/// at its end (U-turns among them).
fn segments() -> impl Strategy<Value = Vec<(f64, f64, f64, Option<f64>)>> {
    prop::collection::vec(
        (80.0..900.0f64, -0.15..0.15f64, prop_oneof![Just(0.0), -60.0..60.0f64, Just(180.0)], prop::option::weighted(0.4, 3.0..40.0f64)),
        4..14,
    )
}

/// A mean-power limit (or none, with CP/W′) and, optionally, a max, a 30 s
/// peak and CP with W′.
#[derive(Debug, Clone, Copy)]
struct LimitSet {
    mean_w: Option<f64>,
    max_w: Option<f64>,
    peak_30s_w: Option<f64>,
    cp_w_prime: Option<(f64, f64)>,
}

fn limits() -> impl Strategy<Value = LimitSet> {
    (
        170.0..300.0f64,
        prop::option::of(60.0..250.0f64),
        prop::option::of(30.0..120.0f64),
        prop::option::of((0.95..1.15f64, 6_000.0..25_000.0f64)),
    )
        .prop_map(|(mean_w, max, peak, wp)| LimitSet {
            mean_w: Some(mean_w),
            max_w: max.map(|m| mean_w + m),
            peak_30s_w: peak.map(|p| mean_w + p),
            cp_w_prime: wp.map(|(cp, w)| (cp * mean_w, w)),
        })
}

/// The request; `lean_limited` takes the bends at the 40° lean (8.2 m/s²)
/// instead of the practical default of 1.27 m/s².
fn request(segs: &[(f64, f64, f64, Option<f64>)], set: LimitSet, wind: f64, lean_limited: bool) -> String {
    let mut heading = 0.0;
    let course: Vec<String> = segs
        .iter()
        .map(|&(length_m, grade, turn, corner)| {
            heading = (heading + turn + 360.0) % 360.0;
            let corner = corner.map_or(String::new(), |r| format!(r#", "corner_radius_m": {r}"#));
            format!(r#"{{"length_m": {length_m}, "grade": {grade}, "heading_deg": {heading}{corner}}}"#)
        })
        .collect();
    let mut limits: Vec<String> = set.mean_w.map(|m| format!(r#""mean_power_w": {m}"#)).into_iter().collect();
    limits.extend(set.max_w.map(|m| format!(r#""max_power_w": {m}"#)));
    limits.extend(set.peak_30s_w.map(|p| format!(r#""peak_30s_w": {p}"#)));
    limits.extend(set.cp_w_prime.map(|(cp, w)| format!(r#""cp_w": {cp}, "w_prime_j": {w}"#)));
    let corners = if lean_limited { r#", "max_lateral_accel_mps2": 20"# } else { "" };
    format!(
        r#"{{"rider": {{"mass_kg": 76, "cda_m2": 0.27{corners}}}, "course": {{"segments": [{}]}},
            "environment": {{"air_density_kg_m3": 1.2, "wind_speed_mps": {wind}, "wind_from_deg": 250}},
            "limits": {{{}}}, "options": {{"include_profile": false}}}}"#,
        course.join(", "),
        limits.join(", ")
    )
}

/// The roads of the sample whose plan the optimiser could not certify.
/// One of the 48 is a CP/W′ road whose W′ branch optimum is not the
/// optimum — the smooth polish rides a feasible plan 12.5 s (1.4 %) faster
/// than it — and whose polish stalls short of certifying its own
/// (docs/real-roads.md, "Still open"): it answers that faster plan,
/// uncertified. A second fails the test.
static UNCERTIFIED: Mutex<BTreeSet<String>> = Mutex::new(BTreeSet::new());
const UNCERTIFIED_AT_MOST: usize = 1;

/// The plan for `doc` converges, keeps every limit and beats both baselines
/// (or, for at most `allowed` roads counted in `uncertified`, says it is no
/// certified optimum and keeps the limits all the same).
fn plan_holds(doc: &str, uncertified: &Mutex<BTreeSet<String>>, allowed: usize) -> Result<(), TestCaseError> {
    let problem = parse(doc).unwrap().into_problem(&|_| Err("no files".into())).unwrap();
    let plan = match plan(&problem) {
        // Limits no plan can keep (a climb too steep for the ceiling, W′
        // too small for the course) are the rider's, not the solver's.
        Err(PlanError::Infeasible { .. }) => return Ok(()),
        other => other.unwrap_or_else(|e| panic!("{doc}: {e}")),
    };
    let solver = plan.solver.as_ref().unwrap();
    if !solver.converged {
        // Counted by road: proptest may run a road more than once.
        let count = {
            let mut roads = uncertified.lock().unwrap();
            roads.insert(doc.to_owned());
            roads.len()
        };
        prop_assert!(count <= allowed, "{doc}: {solver:?}");
        prop_assert!(plan.warnings.iter().any(|w| w.contains("not a certified optimum")), "{doc}: {:?}", plan.warnings);
    }
    for check in &plan.limits {
        prop_assert!(check.satisfied, "{doc}: {check:?}");
    }
    for baseline in &plan.baselines {
        prop_assert!(baseline.time_saved_s >= -1e-9 * plan.predicted_time_s, "{doc}: {baseline:?}");
    }
    Ok(())
}

/// CP/W′ as the only budget: CP, W′ and, optionally, a max and a 30 s peak
/// above CP (the optimiser's start is then the steady-speed plan).
fn w_prime_limits() -> impl Strategy<Value = LimitSet> {
    (150.0..300.0f64, 6_000.0..25_000.0f64, prop::option::of(60.0..250.0f64), prop::option::of(30.0..120.0f64)).prop_map(
        |(cp_w, w_prime_j, max, peak)| LimitSet {
            mean_w: None,
            max_w: max.map(|m| cp_w + m),
            peak_30s_w: peak.map(|p| cp_w + p),
            cp_w_prime: Some((cp_w, w_prime_j)),
        },
    )
}

static UNCERTIFIED_W_PRIME_ALONE: Mutex<BTreeSet<String>> = Mutex::new(BTreeSet::new());

proptest! {
    // A fixed sample (the same 48 roads every run), so that CI is
    // deterministic; docs/real-roads.md says what random samples find. A
    // failing road is reported as generated, not shrunk.
    #![proptest_config(ProptestConfig { cases: 48, rng_seed: RngSeed::Fixed(2026), max_shrink_iters: 0, ..ProptestConfig::default() })]

    #[test]
    fn any_rolling_road_converges(segs in segments(), limits in limits(), wind in 0.0..6.0f64, lean_limited in prop::bool::weighted(0.25)) {
        plan_holds(&request(&segs, limits, wind, lean_limited), &UNCERTIFIED, UNCERTIFIED_AT_MOST)?;
    }
}

proptest! {
    // A fixed sample of 24 roads, as above.
    #![proptest_config(ProptestConfig { cases: 24, rng_seed: RngSeed::Fixed(2026), max_shrink_iters: 0, ..ProptestConfig::default() })]

    #[test]
    fn any_rolling_road_converges_under_cp_w_prime_alone(
        segs in segments(), limits in w_prime_limits(), wind in 0.0..6.0f64, lean_limited in prop::bool::weighted(0.25),
    ) {
        plan_holds(&request(&segs, limits, wind, lean_limited), &UNCERTIFIED_W_PRIME_ALONE, 0)?;
    }
}
