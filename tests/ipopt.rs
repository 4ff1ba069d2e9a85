//! velopace's optimiser against an independent NLP solver (docs/model.md): IPOPT,
//! through CasADi, given the same problem (tools/reference/ipopt_check.py;
//! its answers are committed in tests/data/ipopt/*.ipopt.json). IPOPT must
//! not find a plan more than 0.05 % faster — here the two agree to 10⁻⁵ —
//! and IPOPT's own plan, ridden in velopace's engine, is no faster than ours.
//! The research and rolling CP/W′ problems are ones where W′ is traded at
//! CP: on `rolling-wind-w-prime` the branch model alone stopped 1.1 % slower
//! than IPOPT, which is what the smooth polish in `optimize` is for. Two
//! problems limit NP and the 30 s peak, and seven are a real road: the
//! first 12 km of the Poreč GPS course, smoothed, as 10 m segments, under
//! mean + max, a 30 s peak, NP, CP/W′ alone (where the plan started from
//! constant power stopped 0.35 % slower than IPOPT, at a local optimum
//! that holds CP and spends W′ only on the last climb), CP/W′ with a 30 s
//! peak (there 0.24 % slower), CP/W′ with a mean limit, and every limit at
//! once; an eighth, hillier (−7 % to +11 %), is km 20–32 of the Ardennes
//! ride under CP/W′ alone.

use std::path::Path;
use velopace::request::parse;
use velopace::sim::PowerProfile;
use velopace::strategy::{evaluate, plan};

#[test]
fn ipopt_finds_no_faster_plan() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/ipopt");
    let mut checked = 0;
    let names = [
        "research-mean-bounds",
        "rolling-wind-mean-max",
        "undulating-work-only",
        "research-w-prime",
        "rolling-wind-w-prime",
        "research-np",
        "research-peak-30s",
        "porec-12km-segments-mean-max",
        "porec-12km-segments-peak-30s",
        "porec-12km-segments-np",
        "porec-12km-segments-w-prime",
        "porec-12km-segments-w-prime-30s",
        "porec-12km-segments-w-prime-mean",
        "porec-12km-segments-every-limit",
        "ardennes-km20-32-segments-w-prime",
    ];
    for name in names {
        let text = std::fs::read_to_string(dir.join(format!("{name}.json"))).unwrap();
        let problem = parse(&text).unwrap().into_problem(&|_| Err("no files".into())).unwrap();
        let ours = plan(&problem).unwrap();
        assert_eq!(ours.strategy, "optimal");
        let oracle: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join(format!("{name}.ipopt.json"))).unwrap()).unwrap();
        let ipopt_s = oracle["predicted_time_s"].as_f64().unwrap();
        let t = ours.predicted_time_s;
        assert!(t <= ipopt_s * (1.0 + 5e-4), "{name}: IPOPT {ipopt_s} s beats velopace {t} s by more than 0.05 %");
        assert!((t - ipopt_s).abs() < 1e-5 * ipopt_s, "{name}: velopace {t} s vs IPOPT {ipopt_s} s");

        // IPOPT's powers (interior-point answers sit a hair outside their
        // bounds: clamp them) ridden by velopace's engine.
        let (lo, hi) = problem.limits.power_bounds_w();
        let powers: Vec<f64> = oracle["per_interval_w"].as_array().unwrap().iter().map(|p| p.as_f64().unwrap().clamp(lo, hi)).collect();
        let (ride, _) = evaluate(&problem, &PowerProfile::per_interval(problem.options.cue_interval_m, &powers)).unwrap();
        assert!(
            ride.time_s() >= t * (1.0 - 1e-6),
            "{name}: IPOPT's plan rides {} s in velopace, faster than its optimum {t} s",
            ride.time_s()
        );
        checked += 1;
    }
    assert_eq!(checked, names.len());
}
