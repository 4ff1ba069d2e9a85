//! Evaluating a constant-power plan on the flat 40 km out-and-back course
//! (10 m steps at most): the bare simulation, and the whole plan with its
//! figures, intervals and cues. Target: under 1 ms on one core.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use velopace::course::{Course, SegmentSpec};
use velopace::physics::{Environment, Rider, Wind};
use velopace::sim::{PowerProfile, SimOptions, simulate};

fn forty_km() -> Course {
    let leg = |heading: f64, corner: Option<f64>| SegmentSpec {
        length_m: 20_000.0,
        grade: 0.0,
        heading_deg: Some(heading),
        crr: None,
        corner_radius_m: corner,
    };
    Course::from_segments(&[leg(0.0, Some(4.0)), leg(180.0, None)]).unwrap()
}

fn bench(c: &mut Criterion) {
    let course = forty_km();
    let rider = Rider::with_defaults(80.0, 0.258);
    let env = Environment { air_density_kg_m3: 1.225, wind: Wind::constant(3.0, 30.0) };
    let power = PowerProfile::constant(300.0);
    let options = SimOptions::with_start_speed(11.5);
    c.bench_function("simulate 40 km constant power", |b| {
        b.iter(|| simulate(black_box(&course), &rider, &env, &power, &[], &options).unwrap())
    });

    let doc = r#"{"rider": {"mass_kg": 80, "cda_m2": 0.258},
        "course": {"segments": [{"length_m": 20000, "grade": 0, "heading_deg": 0, "corner_radius_m": 4},
                                {"length_m": 20000, "grade": 0, "heading_deg": 180}]},
        "environment": {"wind_speed_mps": 3, "wind_from_deg": 30},
        "power": {"constant_w": 300}, "options": {"include_profile": false}}"#;
    let problem = velopace::request::parse(doc).unwrap().into_problem(&|_| Err(String::new())).unwrap();
    c.bench_function("plan 40 km constant power (figures, 500 intervals, cues)", |b| {
        b.iter(|| velopace::strategy::plan(black_box(&problem)).unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
