//! The `optimal` strategy on real roads, end to end (baselines, SQP, final
//! ride, plan): the 90 km Poreč GPS course under mean + max + 30 s + CP/W′
//! (target < 2 s); a 34 km hill climb with bends under CP/W′ alone (target
//! < 0.5 s; `data/hill-climb-34km.json`, segments of 3–9 % written for this
//! benchmark); and the six limit sets of `tests/real_roads.rs` on the 41 km
//! Edge 810 ride, in a wind (target: median < 0.3 s).

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::path::Path;
use velopace::problem::Problem;
use velopace::request::parse;
use velopace::strategy::plan;

const WINDY: &str = r#"{"temperature_c": 20, "wind_speed_mps": 3, "wind_from_deg": 250}"#;

fn problem(rider: &str, course: &str, environment: &str, limits: &str) -> Problem {
    let doc = format!(
        r#"{{"rider": {rider}, "course": {course}, "environment": {environment}, "limits": {limits}, "options": {{"include_profile": false}}}}"#
    );
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    parse(&doc).unwrap().into_problem(&|name: &str| std::fs::read(root.join(name)).map_err(|e| e.to_string())).unwrap()
}

fn bench(c: &mut Criterion) {
    let rider = r#"{"mass_kg": 78, "cda_m2": 0.27}"#;
    let porec = problem(
        rider,
        r#"{"file": "courses/porec-70.3-bike.gpx"}"#,
        WINDY,
        r#"{"mean_power_w": 230, "max_power_w": 450, "peak_30s_w": 350, "cp_w": 240, "w_prime_j": 18000}"#,
    );
    let climb = problem(
        r#"{"mass_kg": 72, "cda_m2": 0.3}"#,
        include_str!("data/hill-climb-34km.json"),
        r#"{"temperature_c": 15}"#,
        r#"{"cp_w": 260, "w_prime_j": 20000, "max_power_w": 450}"#,
    );
    let edge = |limits: &str| problem(rider, r#"{"file": "tests/data/edge810-vector-2013-08-16.fit"}"#, WINDY, limits);
    let sets = [
        ("mean", r#"{"mean_power_w": 230}"#),
        ("mean + max", r#"{"mean_power_w": 230, "max_power_w": 400}"#),
        ("+ 30 s", r#"{"mean_power_w": 230, "max_power_w": 450, "peak_30s_w": 350}"#),
        ("+ CP/W′", r#"{"mean_power_w": 230, "max_power_w": 450, "peak_30s_w": 350, "cp_w": 240, "w_prime_j": 18000}"#),
        ("NP + max", r#"{"normalized_power_w": 235, "max_power_w": 400}"#),
        ("mean within 150–320 W", r#"{"mean_power_w": 230, "min_power_w": 150, "max_power_w": 320}"#),
    ];
    let mut group = c.benchmark_group("real roads");
    group.sample_size(10);
    group.bench_function("Poreč 90 km, mean + max + 30 s + CP/W′", |b| b.iter(|| plan(black_box(&porec)).unwrap()));
    group.bench_function("hill climb 34 km, CP/W′", |b| b.iter(|| plan(black_box(&climb)).unwrap()));
    for (name, limits) in sets {
        let p = edge(limits);
        group.bench_function(format!("Edge 810 41 km, {name}"), |b| b.iter(|| plan(black_box(&p)).unwrap()));
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
