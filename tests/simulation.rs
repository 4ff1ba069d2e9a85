//! The simulator against closed-form physics (docs/model.md).

use velopace::G_MPS2;
use velopace::course::{Course, SegmentSpec};
use velopace::physics::{Environment, ForceModel, Rider, RoadConditions, Wind, WindVector};
use velopace::sim::{PowerProfile, SimError, SimOptions, simulate};

fn seg(length_m: f64, grade: f64, heading_deg: f64) -> SegmentSpec {
    SegmentSpec { length_m, grade, heading_deg: Some(heading_deg), crr: None, corner_radius_m: None }
}

fn course(segments: &[SegmentSpec]) -> Course {
    Course::from_segments(segments).unwrap()
}

fn rider() -> Rider {
    Rider::with_defaults(80.0, 0.258)
}

fn ride_time(course: &Course, rider: &Rider, env: &Environment, power_w: f64, v0: f64) -> f64 {
    simulate(course, rider, env, &PowerProfile::constant(power_w), &[], &SimOptions::with_start_speed(v0)).unwrap().time_s()
}

#[test]
fn steady_speed_on_a_flat_road_holds_exactly() {
    let r = rider();
    let env = Environment::default();
    let model = ForceModel::new(&r, env.air_density_kg_m3);
    let v = model.steady_speed_mps(300.0, &RoadConditions::new(0.0, r.crr, None, WindVector::CALM));
    let flat = course(&[seg(5000.0, 0.0, 0.0)]);
    let ride = simulate(&flat, &r, &env, &PowerProfile::constant(300.0), &[], &SimOptions::with_start_speed(v)).unwrap();
    assert!((ride.time_s() - 5000.0 / v).abs() < 1e-6, "{} vs {}", ride.time_s(), 5000.0 / v);
    assert!(ride.steps.iter().all(|s| (s.end_speed_mps - v).abs() < 1e-6));
}

#[test]
fn a_coasting_descent_tends_to_its_terminal_speed() {
    let r = rider();
    let env = Environment::default();
    let model = ForceModel::new(&r, env.air_density_kg_m3);
    let road = RoadConditions::new(-0.06, r.crr, Some(0.0), WindVector::CALM);
    // Terminal speed: gravity down the slope balances drag, rolling and bearings.
    let terminal = {
        let (mut lo, mut hi) = (0.0, 50.0);
        for _ in 0..200 {
            let mid: f64 = 0.5 * (lo + hi);
            if model.resistance(mid, &road).total_n() < 0.0 { lo = mid } else { hi = mid }
        }
        lo
    };
    let descent = course(&[seg(4000.0, -0.06, 0.0)]);
    let ride = simulate(&descent, &r, &env, &PowerProfile::constant(0.0), &[], &SimOptions::with_start_speed(5.0)).unwrap();
    let end = ride.steps.last().unwrap().end_speed_mps;
    assert!((end - terminal).abs() < 1e-3, "{end} vs {terminal}");
    // Approached from below, never overshot.
    assert!(ride.steps.iter().all(|s| s.end_speed_mps <= terminal + 1e-9));
}

#[test]
fn without_losses_potential_energy_becomes_kinetic_energy_exactly() {
    let mut r = rider();
    r.drag = velopace::physics::DragModel::Constant { cda_m2: 0.0 };
    r.crr = 0.0;
    r.bearing_losses = false;
    let env = Environment::default();
    let descent = course(&[seg(1000.0, -0.08, 0.0)]);
    let v0: f64 = 3.0;
    let ride = simulate(&descent, &r, &env, &PowerProfile::constant(0.0), &[], &SimOptions::with_start_speed(v0)).unwrap();
    let v1 = ride.steps.last().unwrap().end_speed_mps;
    let drop_m = 1000.0 * 0.08f64.atan().sin();
    let kinetic = 0.5 * r.effective_mass_kg() * (v1 * v1 - v0 * v0);
    let potential = r.mass_kg * G_MPS2 * drop_m;
    assert!((kinetic - potential).abs() < 1e-6 * potential, "{kinetic} vs {potential}");
}

#[test]
fn halving_the_step_changes_the_time_by_less_than_a_hundredth_of_a_percent() {
    let r = rider();
    let env = Environment { air_density_kg_m3: 1.2, wind: Wind::constant(4.0, 45.0) };
    let hilly = course(&[
        seg(800.0, 0.08, 0.0),
        seg(500.0, -0.12, 90.0),
        SegmentSpec { corner_radius_m: Some(6.0), ..seg(700.0, -0.03, 180.0) },
        seg(1200.0, 0.16, 270.0),
        seg(900.0, 0.0, 0.0),
    ]);
    let power = PowerProfile::ByDistance(vec![(0.0, 320.0), (1300.0, 150.0), (2000.0, 380.0), (3200.0, 260.0)]);
    let run = |h: f64, dt: f64| {
        let o = SimOptions { max_step_m: h, max_step_s: dt, ..SimOptions::with_start_speed(0.0) };
        simulate(&hilly, &r, &env, &power, &[], &o).unwrap().time_s()
    };
    let coarse = run(10.0, 0.5);
    let fine = run(5.0, 0.25);
    let finest = run(1.25, 0.0625);
    assert!((coarse - fine).abs() / fine < 1e-4, "{coarse} vs {fine}");
    assert!((fine - finest).abs() / finest < 1e-4, "{fine} vs {finest}");
}

#[test]
fn headwind_slows_and_tailwind_speeds_the_rider() {
    let r = rider();
    let north = course(&[seg(10_000.0, 0.0, 0.0)]);
    let with = |w: Wind| ride_time(&north, &r, &Environment { air_density_kg_m3: 1.225, wind: w }, 250.0, 10.0);
    let calm = with(Wind::calm());
    let head = with(Wind::constant(4.0, 0.0));
    let tail = with(Wind::constant(4.0, 180.0));
    let cross = with(Wind::constant(4.0, 90.0));
    assert!(head > calm && tail < calm, "{head} {calm} {tail}");
    // A pure crosswind does nothing with a yaw-independent CdA.
    assert!((cross - calm).abs() < 1e-9);
    // Steady state into the wind: η·P = v·(½ρCdA(v+w)² + Crr·m·g + 0.091 + 0.0087 v).
    let model = ForceModel::new(&r, 1.225);
    let v_head = model.steady_speed_mps(250.0, &RoadConditions::new(0.0, r.crr, Some(0.0), WindVector { speed_mps: 4.0, from_deg: 0.0 }));
    let residual =
        0.976 * 250.0 - v_head * (0.5 * 1.225 * 0.258 * (v_head + 4.0).powi(2) + 0.004 * 80.0 * G_MPS2 + 0.091 + 0.0087 * v_head);
    assert!(residual.abs() < 1e-6);
    let long_head = ride_time(&north, &r, &Environment { air_density_kg_m3: 1.225, wind: Wind::constant(4.0, 0.0) }, 250.0, v_head);
    assert!((long_head - 10_000.0 / v_head).abs() < 1e-6);
}

#[test]
fn a_u_turn_costs_time_through_braking_and_reacceleration() {
    let r = rider();
    let env = Environment::default();
    let straight = course(&[seg(5000.0, 0.0, 0.0), seg(5000.0, 0.0, 0.0)]);
    let u_turn = course(&[SegmentSpec { corner_radius_m: Some(4.0), ..seg(5000.0, 0.0, 0.0) }, seg(5000.0, 0.0, 180.0)]);
    let v0 = 11.0;
    let opts = SimOptions::with_start_speed(v0);
    let p = PowerProfile::constant(280.0);
    let plain = simulate(&straight, &r, &env, &p, &[], &opts).unwrap();
    let turned = simulate(&u_turn, &r, &env, &p, &[], &opts).unwrap();
    assert!(turned.time_s() > plain.time_s() + 2.0, "{} vs {}", turned.time_s(), plain.time_s());
    // At the apex the speed is the corner limit, reached by braking at 4 m/s².
    let limit = r.corner_speed_limit_mps(4.0);
    let apex = turned.steps.iter().find(|s| (s.end_m - 5000.0).abs() < 1e-9).unwrap();
    assert!((apex.end_speed_mps - limit).abs() < 1e-9, "{} vs {limit}", apex.end_speed_mps);
    let braking: Vec<_> = turned.steps.iter().filter(|s| s.braking).collect();
    let first = braking.first().unwrap();
    // The rider brakes at 4 m/s² to arrive at the limit.
    let expected_start = 5000.0 - (0.5 * first.start_speed_mps.powi(2) - 0.5 * limit * limit) / 4.0;
    assert!((first.start_m - expected_start).abs() < 1e-6, "{} vs {expected_start}", first.start_m);
    // Time on the braking envelope: (v_entry − v_limit) / a.
    let t_brake: f64 = braking.iter().map(|s| s.duration_s()).sum();
    assert!((t_brake - (first.start_speed_mps - limit) / 4.0).abs() < 1e-6);
}

#[test]
fn a_climb_too_steep_for_the_power_is_a_stall_naming_the_distance() {
    let r = rider();
    let wall = course(&[seg(500.0, 0.0, 0.0), seg(2000.0, 0.25, 0.0)]);
    let err =
        simulate(&wall, &r, &Environment::default(), &PowerProfile::constant(100.0), &[], &SimOptions::with_start_speed(8.0)).unwrap_err();
    match err {
        SimError::Stall { distance_m, .. } => assert!(distance_m > 500.0 && distance_m < 700.0, "{distance_m}"),
        other => panic!("expected a stall, got {other:?}"),
    }
}

#[test]
fn a_standing_start_is_slower_than_a_rolling_one_and_accelerates_sensibly() {
    let r = rider();
    let env = Environment::default();
    let flat = course(&[seg(2000.0, 0.0, 0.0)]);
    let standing = ride_time(&flat, &r, &env, 300.0, 0.0);
    let rolling = ride_time(&flat, &r, &env, 300.0, 11.0);
    assert!(standing > rolling + 3.0 && standing < rolling + 15.0, "{standing} {rolling}");
    // The first metre from standstill at the 1 m/s cap: a = (η·P − F_res(0)) / m_eff.
    let ride = simulate(&flat, &r, &env, &PowerProfile::constant(300.0), &[], &SimOptions::with_start_speed(0.0)).unwrap();
    assert!(ride.steps[0].start_speed_mps == 0.0 && ride.steps[0].end_speed_mps > 0.0);
}

#[test]
fn power_by_time_switches_at_the_given_elapsed_times() {
    let r = rider();
    let env = Environment::default();
    let flat = course(&[seg(3000.0, 0.0, 0.0)]);
    let power = PowerProfile::ByTime(vec![(0.0, 200.0), (60.0, 400.0), (120.0, 150.0)]);
    let ride = simulate(&flat, &r, &env, &power, &[], &SimOptions::with_start_speed(9.0)).unwrap();
    for s in &ride.steps {
        let expected = if s.start_s < 60.0 - 1e-9 {
            200.0
        } else if s.start_s < 120.0 - 1e-9 {
            400.0
        } else {
            150.0
        };
        assert_eq!(s.power_w, expected, "step at {} s", s.start_s);
        assert!(!(s.start_s < 60.0 - 1e-9 && s.end_s > 60.0 + 1e-9), "a step crosses 60 s");
    }
}

#[test]
fn more_mass_is_slower_uphill_and_faster_downhill_when_coasting() {
    let env = Environment::default();
    let up = course(&[seg(2000.0, 0.06, 0.0)]);
    let down = course(&[seg(2000.0, -0.06, 0.0)]);
    let (light, heavy) = (Rider::with_defaults(70.0, 0.25), Rider::with_defaults(90.0, 0.25));
    assert!(ride_time(&up, &heavy, &env, 300.0, 6.0) > ride_time(&up, &light, &env, 300.0, 6.0));
    assert!(ride_time(&down, &heavy, &env, 0.0, 10.0) < ride_time(&down, &light, &env, 0.0, 10.0));
}
