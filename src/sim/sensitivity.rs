//! How a ride's finishing time moves with the rider's and the day's
//! parameters, its powers held where they are ridden: the exact derivative
//! of the integration scheme on the ride's own steps (forward sensitivities
//! of the RK4 map, docs/model.md "Sensitivity"), one column per parameter.

use super::PowerProfile;
use super::Ride;
use super::integrate::{Span, TIME_DOMAIN_BELOW_MPS, build_spans, corner_exit_u};
use crate::course::Course;
use crate::physics::{DragModel, Environment, ForceModel, Rider, RoadConditions};

/// The parameters the finishing time is differentiated in. Scales multiply
/// every value they name (CdA also in a yaw table, Crr also per segment,
/// wind in every piece, every power); mass is in kg and the wind's
/// direction a rotation of every piece in radians.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Parameter {
    CdaScale,
    MassKg,
    CrrScale,
    WindScale,
    WindRotationRad,
    PowerScale,
}

impl Parameter {
    pub const ALL: [Parameter; 6] =
        [Self::CdaScale, Self::MassKg, Self::CrrScale, Self::WindScale, Self::WindRotationRad, Self::PowerScale];
}

/// The inputs of a ride with one parameter moved ([`moved`]).
pub(crate) struct Moved {
    pub(crate) rider: Rider,
    pub(crate) env: Environment,
    /// A course of its own only where the course's Crr moved.
    pub(crate) course: Option<Course>,
    pub(crate) power: PowerProfile,
}

/// The ride's inputs with `parameter` moved by `by`, in the parameter's own
/// unit: a fraction of itself for the scales, kg for mass, radians for the
/// wind's turn — what [`time_gradient`] differentiates in.
pub(crate) fn moved(parameter: Parameter, by: f64, course: &Course, rider: &Rider, env: &Environment, power: &PowerProfile) -> Moved {
    let factor = 1.0 + by;
    let mut out = Moved { rider: rider.clone(), env: env.clone(), course: None, power: power.clone() };
    match parameter {
        Parameter::CdaScale => {
            out.rider.drag = match &rider.drag {
                DragModel::Constant { cda_m2 } => DragModel::Constant { cda_m2: cda_m2 * factor },
                DragModel::YawTable { points } => DragModel::YawTable { points: points.iter().map(|&(y, c)| (y, c * factor)).collect() },
            }
        }
        Parameter::MassKg => out.rider.mass_kg += by,
        Parameter::CrrScale => {
            out.rider.crr *= factor;
            out.course = Some(course.with_crr_scaled(factor));
        }
        Parameter::WindScale => out.env.wind = env.wind.scaled(factor),
        Parameter::WindRotationRad => out.env.wind = env.wind.rotated(by.to_degrees()),
        Parameter::PowerScale => {
            let pieces = match power {
                PowerProfile::ByDistance(p) | PowerProfile::ByTime(p) => p.iter().map(|&(at, w)| (at, w * factor)).collect(),
            };
            out.power = match power {
                PowerProfile::ByDistance(_) => PowerProfile::ByDistance(pieces),
                PowerProfile::ByTime(_) => PowerProfile::ByTime(pieces),
            };
        }
    }
    out
}

const N: usize = Parameter::ALL.len();
type Columns = [f64; N];

/// The slope k = d(v²/2)/ds at (P, v) with ∂k/∂v and ∂k/∂θ for every
/// parameter θ, at the parameters' nominal values.
fn partials(model: &ForceModel, drag: &DragModel, power_w: f64, v: f64, road: &RoadConditions) -> (f64, f64, Columns) {
    let (k, dk_dv, dk_dp) = model.kinetic_slope_derivs(power_w, v, road);
    let m = model.effective_mass_kg();
    let f = model.resistance(v, road);
    let (h, c) = (road.headwind_mps, road.crosswind_mps);
    let air = v + h;
    // The drag's change with the air's direction: CdA(yaw), yaw = atan2(c, air).
    let (cda, dcda_dyaw_rad) = match drag {
        DragModel::Constant { cda_m2 } => (*cda_m2, 0.0),
        table => {
            let (cda, per_deg) = table.cda_and_slope(c.atan2(air).to_degrees());
            (cda, per_deg.to_degrees())
        }
    };
    let r2 = (air * air + c * c).max(1e-12);
    // The air speed and yaw as the wind is scaled (h, c → ω·h, ω·c) or
    // rotated (h → −c, c → h per radian).
    let d_aero = |d_air: f64, d_yaw: f64| model.half_rho() * (dcda_dyaw_rad * d_yaw * air * air.abs() + 2.0 * cda * air.abs() * d_air);
    let d_aero_scale = d_aero(h, (air * c - c * h) / r2);
    let d_aero_rotation = d_aero(-c, (air * h + c * c) / r2);
    let weight_terms = f.roll_n + f.grav_n;
    let columns = [
        -f.aero_n / m,
        -(weight_terms / model.mass_kg()) / m - k / m,
        -f.roll_n / m,
        -d_aero_scale / m,
        -d_aero_rotation / m,
        dk_dp * power_w,
    ];
    (k, dk_dv, columns)
}

fn axpy(x: Columns, a: f64, y: Columns) -> Columns {
    std::array::from_fn(|i| x[i] + a * y[i])
}

/// dT/dθ for every [`Parameter`] of `ride`, the ride of `power` over
/// `course` as [`super::simulate`] rode it.
pub fn time_gradient(course: &Course, rider: &Rider, env: &Environment, power: &PowerProfile, breaks_m: &[f64], ride: &Ride) -> Columns {
    let model = ForceModel::new(rider, env.air_density_kg_m3);
    let spans = build_spans(course, rider, env, power, breaks_m);
    let brake = rider.max_brake_mps2;
    let envelope_u = |span: &Span, s: f64| span.end_envelope_u + brake * (span.end_m - s);
    // Sensitivities of u = v²/2 and of elapsed time at the current position.
    let (mut du, mut dt): (Columns, Columns) = ([0.0; N], [0.0; N]);
    let mut rolling = false;
    let mut j = 0;
    for step in &ride.steps {
        while j + 1 < spans.len() && spans[j].end_m <= step.start_m + 1e-9 {
            j += 1;
        }
        let span = &spans[j];
        let v0 = step.start_speed_mps;
        rolling |= v0 >= TIME_DOMAIN_BELOW_MPS;
        let arrival_u = if !rolling {
            // The standing start, in time: (v, s) and their tangents over the
            // step's duration, then moved to the fixed place the step ends at.
            let h = step.end_s - step.start_s;
            let slope = |v: f64, dv: Columns| {
                let (a, da_dv, da) = partials(&model, &rider.drag, step.power_w, v, &span.road);
                (a, axpy(da, da_dv, dv))
            };
            let dv0: Columns = if v0 > 0.0 { du.map(|x| x / v0) } else { [0.0; N] };
            let (a1, e1) = slope(v0, dv0);
            let (va, dva) = (v0 + 0.5 * h * a1, axpy(dv0, 0.5 * h, e1));
            let (a2, e2) = slope(va, dva);
            let (vb, dvb) = (v0 + 0.5 * h * a2, axpy(dv0, 0.5 * h, e2));
            let (a3, e3) = slope(vb, dvb);
            let (vc, dvc) = (v0 + h * a3, axpy(dv0, h, e3));
            let (a4, e4) = slope(vc, dvc);
            let v1 = v0 + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
            let dv1: Columns = std::array::from_fn(|i| dv0[i] + h / 6.0 * (e1[i] + 2.0 * e2[i] + 2.0 * e3[i] + e4[i]));
            let ds1: Columns = std::array::from_fn(|i| h / 6.0 * (dv0[i] + 2.0 * dva[i] + 2.0 * dvb[i] + dvc[i]));
            // Where the road is constant the motion does not depend on the
            // place: arriving ds sooner at the step's end is ds / v sooner.
            let k1 = model.kinetic_slope(step.power_w, v1, &span.road);
            du = std::array::from_fn(|i| v1 * dv1[i] - k1 * ds1[i]);
            dt = std::array::from_fn(|i| dt[i] - ds1[i] / v1);
            0.5 * v1 * v1
        } else if step.braking {
            // On the braking envelope the speed is the place's alone.
            du = [0.0; N];
            0.5 * step.end_speed_mps * step.end_speed_mps
        } else {
            let h = step.end_m - step.start_m;
            let u0 = 0.5 * v0 * v0;
            let stage = |u: f64, d: Columns| {
                let v = (2.0 * u).sqrt();
                let (k, dk_dv, dk) = partials(&model, &rider.drag, step.power_w, v, &span.road);
                (k, axpy(dk, dk_dv / v, d), d.map(|x| -x / (v * v * v)))
            };
            let (k1, e1, g1) = stage(u0, du);
            let (k2, e2, g2) = stage(u0 + 0.5 * h * k1, axpy(du, 0.5 * h, e1));
            let (k3, e3, g3) = stage(u0 + 0.5 * h * k2, axpy(du, 0.5 * h, e2));
            let (k4, e4, g4) = stage(u0 + h * k3, axpy(du, h, e3));
            let u1 = u0 + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            dt = std::array::from_fn(|i| dt[i] + h / 6.0 * (g1[i] + 2.0 * g2[i] + 2.0 * g3[i] + g4[i]));
            if u1 >= envelope_u(span, step.end_m) * (1.0 - 1e-9) {
                // Met the braking envelope at the step's end: held to it.
                du = [0.0; N];
                envelope_u(span, step.end_m).min(u1)
            } else {
                du = std::array::from_fn(|i| du[i] + h / 6.0 * (e1[i] + 2.0 * e2[i] + 2.0 * e3[i] + e4[i]));
                u1
            }
        };
        if step.end_m == span.end_m && span.end_corner_u.is_finite() {
            let (_, slope) = corner_exit_u(arrival_u, span.end_corner_u);
            du = du.map(|x| x * slope);
        }
    }
    dt
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::course::SegmentSpec;
    use crate::physics::Wind;
    use crate::sim::{SimOptions, simulate};

    /// Climbs, a descent braked into a tight bend, a U-turn, wind from the side.
    fn course() -> Course {
        let seg = |length_m, grade, heading: f64, corner_radius_m| SegmentSpec {
            length_m,
            grade,
            heading_deg: Some(heading),
            crr: None,
            corner_radius_m,
        };
        Course::from_segments(&[
            seg(400.0, 0.0, 0.0, None),
            seg(300.0, 0.07, 40.0, Some(20.0)),
            seg(350.0, -0.06, 100.0, Some(6.0)),
            seg(300.0, 0.01, 100.0, Some(4.0)),
            seg(400.0, -0.01, 280.0, None),
        ])
        .unwrap()
    }

    /// Powers that change every 75 m, between 150 and 420 W.
    fn power() -> PowerProfile {
        PowerProfile::ByDistance((0..24).map(|k| (k as f64 * 75.0, 150.0 + ((k * 37) % 10) as f64 * 30.0)).collect())
    }

    fn time(course: &Course, rider: &Rider, env: &Environment, power: &PowerProfile, options: &SimOptions) -> f64 {
        simulate(course, rider, env, power, &[], options).unwrap().time_s()
    }

    /// The time with parameter `i` moved by `d` (a scale's fraction, kg, or radians).
    fn moved_time(i: usize, d: f64, course: &Course, rider: &Rider, env: &Environment, power: &PowerProfile, options: &SimOptions) -> f64 {
        let m = moved(Parameter::ALL[i], d, course, rider, env, power);
        time(m.course.as_ref().unwrap_or(course), &m.rider, &m.env, &m.power, options)
    }

    fn check(rider: Rider, env: Environment, start_speed_mps: f64) {
        let (course, power) = (course(), power());
        let options = SimOptions::with_start_speed(start_speed_mps);
        let ride = simulate(&course, &rider, &env, &power, &[], &options).unwrap();
        assert!(ride.steps.iter().any(|s| s.braking), "the case brakes for a bend");
        let exact = time_gradient(&course, &rider, &env, &power, &[], &ride);
        for i in 0..N {
            let d = if Parameter::ALL[i] == Parameter::MassKg { 1e-3 } else { 1e-5 };
            let plus = moved_time(i, d, &course, &rider, &env, &power, &options);
            let minus = moved_time(i, -d, &course, &rider, &env, &power, &options);
            let fd = (plus - minus) / (2.0 * d);
            let scale = exact.iter().map(|x| x.abs()).fold(0.0, f64::max);
            assert!((exact[i] - fd).abs() < 1e-4 * fd.abs() + 1e-6 * scale, "{:?}: exact {} fd {fd}", Parameter::ALL[i], exact[i]);
        }
    }

    #[test]
    fn the_derivatives_are_the_finite_differences_of_the_ride() {
        let env = Environment { air_density_kg_m3: 1.2, wind: Wind::constant(5.0, 70.0) };
        check(Rider::with_defaults(78.0, 0.27), env, 9.0);
    }

    #[test]
    fn with_a_yaw_table_and_a_standing_start() {
        let rider = Rider {
            drag: DragModel::YawTable { points: vec![(0.0, 0.28), (10.0, 0.26), (25.0, 0.25)] },
            ..Rider::with_defaults(72.0, 0.27)
        };
        let env = Environment { air_density_kg_m3: 1.15, wind: Wind::constant(6.0, 200.0) };
        check(rider, env, 0.0);
    }
}
