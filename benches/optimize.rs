//! The `optimal` strategy end to end (baselines, SQP, final ride, plan):
//! the 10 km research course (125 intervals; target < 30 ms) and the flat
//! 40 km out-and-back with wind (500 intervals) under mean + max power
//! (target < 200 ms) and with a 30 s peak limit and a CP/W′ pair as well
//! (target < 500 ms).

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use velopace::problem::Problem;
use velopace::request::parse;
use velopace::strategy::plan;

fn problem(rider: &str, course: &str, environment: &str, limits: &str) -> Problem {
    let doc = format!(
        r#"{{"rider": {rider}, "course": {course}, "environment": {environment}, "limits": {limits}, "options": {{"include_profile": false}}}}"#
    );
    parse(&doc).unwrap().into_problem(&|_| Err(String::new())).unwrap()
}

fn bench(c: &mut Criterion) {
    let research = problem(
        r#"{"mass_kg": 80, "cda_m2": 0.258, "crr": 0.004, "drivetrain_efficiency": 1.0, "bearing_losses": false}"#,
        include_str!("../courses/research-10km.json"),
        r#"{"air_density_kg_m3": 1.22}"#,
        r#"{"mean_power_w": 289, "max_power_w": 318, "min_power_w": 260}"#,
    );
    let forty = |limits: &str| {
        problem(
            r#"{"mass_kg": 78, "cda_m2": 0.24}"#,
            include_str!("../courses/flat-40km-out-and-back.json"),
            r#"{"air_density_kg_m3": 1.2, "wind_speed_mps": 3, "wind_from_deg": 30}"#,
            limits,
        )
    };
    let mean_max = forty(r#"{"mean_power_w": 300, "max_power_w": 400}"#);
    let with_peak = forty(r#"{"mean_power_w": 300, "max_power_w": 400, "peak_30s_w": 340}"#);
    let with_peak_and_w_prime = forty(r#"{"mean_power_w": 300, "max_power_w": 400, "peak_30s_w": 340, "cp_w": 290, "w_prime_j": 20000}"#);
    let mut group = c.benchmark_group("optimal");
    group.sample_size(10);
    group.bench_function("research 10 km, mean + bounds", |b| b.iter(|| plan(black_box(&research)).unwrap()));
    group.bench_function("40 km, 500 intervals, mean + max", |b| b.iter(|| plan(black_box(&mean_max)).unwrap()));
    group.bench_function("40 km, 500 intervals, mean + max + peak 30 s", |b| b.iter(|| plan(black_box(&with_peak)).unwrap()));
    group.bench_function("40 km, 500 intervals, mean + max + peak 30 s + CP/W′", |b| {
        b.iter(|| plan(black_box(&with_peak_and_w_prime)).unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
