//! Force terms of docs/model.md and the distance-domain equation of motion
//! m_eff · v · dv/ds = η·P/v − F_aero − F_roll − F_grav − F_bearing − F_brake.

use super::rider::{DragModel, Rider};
use crate::G_MPS2;

/// Below this ground speed the propulsive force is capped at η·P / (1 m/s).
pub(crate) const LOW_SPEED_CAP_MPS: f64 = 1.0;

/// Road and wind at one place on the course, constant over an integration span.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadConditions {
    /// sin(atan G), G the gradient (positive uphill).
    pub(crate) sin_slope: f64,
    /// cos(atan G).
    pub(crate) cos_slope: f64,
    pub(crate) crr: f64,
    /// Wind component against the rider, m/s: w·cos(θ_from − ψ_heading).
    pub(crate) headwind_mps: f64,
    /// Wind component across the rider, m/s: w·sin(θ_from − ψ_heading).
    pub(crate) crosswind_mps: f64,
}

/// A wind at one place: its speed and where it blows from.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WindVector {
    pub speed_mps: f64,
    /// Degrees clockwise from north, where the wind comes from.
    pub from_deg: f64,
}

impl WindVector {
    /// No wind.
    pub const CALM: Self = Self { speed_mps: 0.0, from_deg: 0.0 };
}

impl RoadConditions {
    /// Conditions for `grade` (fraction) and rolling resistance `crr`, in
    /// `wind`, riding towards `heading_deg` (no heading: wind ignored).
    pub fn new(grade: f64, crr: f64, heading_deg: Option<f64>, wind: WindVector) -> Self {
        let slope = grade.atan();
        let (headwind_mps, crosswind_mps) = match heading_deg {
            Some(heading) if wind.speed_mps != 0.0 => {
                let rel = (wind.from_deg - heading).to_radians();
                (wind.speed_mps * rel.cos(), wind.speed_mps * rel.sin())
            }
            _ => (0.0, 0.0),
        };
        Self { sin_slope: slope.sin(), cos_slope: slope.cos(), crr, headwind_mps, crosswind_mps }
    }
}

/// The resistive forces (N) at one speed, each term of docs/model.md separately.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceBreakdown {
    pub(crate) aero_n: f64,
    pub(crate) roll_n: f64,
    pub(crate) grav_n: f64,
    pub(crate) bearing_n: f64,
}

impl ForceBreakdown {
    /// Sum of all resistive terms, N.
    pub fn total_n(&self) -> f64 {
        self.aero_n + self.roll_n + self.grav_n + self.bearing_n
    }
}

/// A rider in a given air density, ready to evaluate forces quickly.
#[derive(Debug, Clone)]
pub struct ForceModel {
    half_rho: f64,
    mass_kg: f64,
    effective_mass_kg: f64,
    efficiency: f64,
    bearing_losses: bool,
    drag: DragModel,
}

impl ForceModel {
    pub fn new(rider: &Rider, air_density_kg_m3: f64) -> Self {
        Self {
            half_rho: 0.5 * air_density_kg_m3,
            mass_kg: rider.mass_kg,
            effective_mass_kg: rider.effective_mass_kg(),
            efficiency: rider.drivetrain_efficiency,
            bearing_losses: rider.bearing_losses,
            drag: rider.drag.clone(),
        }
    }

    /// m + I_w / r_w², kg.
    pub(crate) fn effective_mass_kg(&self) -> f64 {
        self.effective_mass_kg
    }

    /// Rider + bicycle mass, kg.
    pub(crate) fn mass_kg(&self) -> f64 {
        self.mass_kg
    }

    /// ½ρ, kg/m³.
    pub(crate) fn half_rho(&self) -> f64 {
        self.half_rho
    }

    /// Every resistive force at ground speed `v_mps` in `road`.
    #[inline]
    pub fn resistance(&self, v_mps: f64, road: &RoadConditions) -> ForceBreakdown {
        let air_mps = v_mps + road.headwind_mps;
        let cda = match &self.drag {
            DragModel::Constant { cda_m2 } => *cda_m2,
            table => table.cda_m2(road.crosswind_mps.atan2(air_mps).to_degrees()),
        };
        let weight_n = self.mass_kg * G_MPS2;
        ForceBreakdown {
            aero_n: self.half_rho * cda * air_mps * air_mps.abs(),
            roll_n: road.crr * weight_n * road.cos_slope,
            grav_n: weight_n * road.sin_slope,
            bearing_n: if self.bearing_losses { 0.091 + 0.0087 * v_mps } else { 0.0 },
        }
    }

    /// Propulsive force at the wheel, η·P / max(v, 1 m/s), N.
    #[inline]
    pub(crate) fn propulsion_n(&self, power_w: f64, v_mps: f64) -> f64 {
        self.efficiency * power_w / v_mps.max(LOW_SPEED_CAP_MPS)
    }

    /// Net accelerating force (N) with crank power `power_w`, before braking.
    #[inline]
    pub(crate) fn net_force_n(&self, power_w: f64, v_mps: f64, road: &RoadConditions) -> f64 {
        self.propulsion_n(power_w, v_mps) - self.resistance(v_mps, road).total_n()
    }

    /// d(v²/2)/ds = net force / m_eff, m/s² — the distance-domain ODE.
    #[inline]
    pub(crate) fn kinetic_slope(&self, power_w: f64, v_mps: f64, road: &RoadConditions) -> f64 {
        self.net_force_n(power_w, v_mps, road) / self.effective_mass_kg
    }

    /// The distance-domain slope f = d(v²/2)/ds with its partial
    /// derivatives (f, ∂f/∂v, ∂f/∂P) — for the optimiser's exact sensitivities.
    #[inline]
    pub(crate) fn kinetic_slope_derivs(&self, power_w: f64, v_mps: f64, road: &RoadConditions) -> (f64, f64, f64) {
        let air_mps = v_mps + road.headwind_mps;
        let (cda, d_cda_dv) = match &self.drag {
            DragModel::Constant { cda_m2 } => (*cda_m2, 0.0),
            table => {
                let (cda, slope_per_deg) = table.cda_and_slope(road.crosswind_mps.atan2(air_mps).to_degrees());
                let d_yaw_dv = -road.crosswind_mps / (air_mps * air_mps + road.crosswind_mps * road.crosswind_mps).max(1e-12);
                (cda, slope_per_deg * d_yaw_dv.to_degrees())
            }
        };
        // Only aero, bearings and propulsion change with speed.
        let d_aero = self.half_rho * (d_cda_dv * air_mps * air_mps.abs() + 2.0 * cda * air_mps.abs());
        let d_bearing = if self.bearing_losses { 0.0087 } else { 0.0 };
        let d_drive = if v_mps > LOW_SPEED_CAP_MPS { -self.efficiency * power_w / (v_mps * v_mps) } else { 0.0 };
        let m = self.effective_mass_kg;
        (self.kinetic_slope(power_w, v_mps, road), (d_drive - d_aero - d_bearing) / m, self.efficiency / v_mps.max(LOW_SPEED_CAP_MPS) / m)
    }

    /// Crank power (W) that holds ground speed `v_mps` in `road` while
    /// changing kinetic energy at `kinetic_power_w` (W): (F·v + P_KE) / η.
    pub(crate) fn crank_power_w(&self, v_mps: f64, road: &RoadConditions, kinetic_power_w: f64) -> f64 {
        (self.resistance(v_mps, road).total_n() * v_mps + kinetic_power_w) / self.efficiency
    }

    /// Steady speed (m/s) at `power_w` on a flat, windless road with rolling
    /// resistance `crr` — the default rolling-start speed ("critical
    /// speed") of docs/model.md.
    pub(crate) fn flat_steady_speed_mps(&self, power_w: f64, crr: f64) -> f64 {
        self.steady_speed_mps(power_w, &RoadConditions::new(0.0, crr, None, WindVector::CALM))
    }

    /// Steady ground speed (m/s) at crank power `power_w` in `road`: the root
    /// of η·P/max(v,1) = F(v). Zero when the power cannot overcome the
    /// resistance at standstill (e.g. a climb too steep).
    pub fn steady_speed_mps(&self, power_w: f64, road: &RoadConditions) -> f64 {
        // The net force falls monotonically with speed whenever air moves
        // against the rider, so bisection on [0, 200] m/s is robust.
        let net = |v: f64| self.net_force_n(power_w, v, road);
        if net(0.0) <= 0.0 {
            return 0.0;
        }
        let (mut lo, mut hi) = (0.0_f64, 200.0_f64);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if net(mid) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
            if hi - lo < 1e-13 {
                break;
            }
        }
        0.5 * (lo + hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Martin et al. (1998), worked example quoted in docs/model.md.
    #[test]
    fn martin_1998_worked_example_needs_213_w() {
        let mut rider = Rider::with_defaults(90.0, 0.2565 + 0.0044);
        rider.crr = 0.0032;
        let model = ForceModel::new(&rider, 1.2234);
        let road = RoadConditions::new(0.003, rider.crr, Some(340.0), WindVector { speed_mps: 2.94, from_deg: 310.0 });
        let v = 8.36;
        let f = model.resistance(v, &road);
        let kinetic_w = 0.5 * rider.effective_mass_kg() * (8.45_f64.powi(2) - 8.28_f64.powi(2)) / 56.42;
        assert!((f.aero_n * v - 158.8).abs() < 0.15, "aero {}", f.aero_n * v);
        assert!((f.roll_n * v - 23.6).abs() < 0.05, "roll {}", f.roll_n * v);
        assert!((f.bearing_n * v - 1.37).abs() < 0.01, "bearing {}", f.bearing_n * v);
        assert!((f.grav_n * v - 22.1).abs() < 0.05, "grav {}", f.grav_n * v);
        assert!((kinetic_w - 2.305).abs() < 0.005, "ke {kinetic_w}");
        let crank = model.crank_power_w(v, &road, kinetic_w);
        assert!((crank - 213.0).abs() < 1.0, "crank {crank}");
    }

    /// On a flat windless road steady speed solves the cubic
    /// ½ρCdA·v³ + 0.0087·v² + (Crr·m·g + 0.091)·v − η·P = 0.
    #[test]
    fn steady_flat_speed_is_the_root_of_the_power_cubic() {
        let rider = Rider::with_defaults(80.0, 0.258);
        let model = ForceModel::new(&rider, 1.225);
        let road = RoadConditions::new(0.0, rider.crr, None, WindVector::CALM);
        let v = model.steady_speed_mps(289.0, &road);
        // Closed form (Cardano) for a·v³ + b·v² + c·v + d = 0 with one real root.
        let (a, b, c, d) = (0.5 * 1.225 * 0.258, 0.0087, 0.004 * 80.0 * G_MPS2 + 0.091, -0.976 * 289.0);
        let (p, q) = ((3.0 * a * c - b * b) / (3.0 * a * a), (2.0 * b.powi(3) - 9.0 * a * b * c + 27.0 * a * a * d) / (27.0 * a.powi(3)));
        let disc = (q * q / 4.0 + p.powi(3) / 27.0).sqrt();
        let root = (-q / 2.0 + disc).cbrt() + (-q / 2.0 - disc).cbrt() - b / (3.0 * a);
        assert!((v - root).abs() < 1e-6, "{v} vs {root}");
    }

    #[test]
    fn headwind_raises_and_tailwind_lowers_aero_drag() {
        let model = ForceModel::new(&Rider::with_defaults(80.0, 0.25), 1.225);
        let calm = RoadConditions::new(0.0, 0.004, Some(0.0), WindVector::CALM);
        let head = RoadConditions::new(0.0, 0.004, Some(0.0), WindVector { speed_mps: 3.0, from_deg: 0.0 });
        let tail = RoadConditions::new(0.0, 0.004, Some(0.0), WindVector { speed_mps: 3.0, from_deg: 180.0 });
        let a = |r| model.resistance(10.0, &r).aero_n;
        assert!(a(head) > a(calm) && a(calm) > a(tail));
        assert!((a(head) - 0.5 * 1.225 * 0.25 * 169.0).abs() < 1e-9);
    }

    #[test]
    fn tailwind_faster_than_rider_pushes() {
        let model = ForceModel::new(&Rider::with_defaults(80.0, 0.25), 1.225);
        let tail = RoadConditions::new(0.0, 0.004, Some(0.0), WindVector { speed_mps: 8.0, from_deg: 180.0 });
        assert!(model.resistance(5.0, &tail).aero_n < 0.0);
    }

    #[test]
    fn propulsion_is_capped_below_one_metre_per_second() {
        let model = ForceModel::new(&Rider::with_defaults(80.0, 0.25), 1.225);
        assert_eq!(model.propulsion_n(300.0, 0.2), model.propulsion_n(300.0, 1.0));
        assert!((model.propulsion_n(300.0, 2.0) - 0.976 * 150.0).abs() < 1e-12);
    }

    /// The analytic partial derivatives match central differences, with a
    /// yaw table, a quartering wind and bearing losses.
    #[test]
    fn slope_derivatives_match_finite_differences() {
        let mut rider = Rider::with_defaults(78.0, 0.25);
        rider.drag = DragModel::YawTable { points: vec![(0.0, 0.25), (10.0, 0.235), (20.0, 0.23)] };
        let model = ForceModel::new(&rider, 1.2);
        let road = RoadConditions::new(0.03, 0.004, Some(90.0), WindVector { speed_mps: 4.0, from_deg: 130.0 });
        for &(p, v) in &[(280.0, 9.0), (150.0, 4.5), (0.0, 15.0), (300.0, 0.8)] {
            let (f, dv, dp) = model.kinetic_slope_derivs(p, v, &road);
            assert!((f - model.kinetic_slope(p, v, &road)).abs() < 1e-12);
            let h = 1e-6;
            let fd_v = (model.kinetic_slope(p, v + h, &road) - model.kinetic_slope(p, v - h, &road)) / (2.0 * h);
            let fd_p = (model.kinetic_slope(p + h, v, &road) - model.kinetic_slope(p - h, v, &road)) / (2.0 * h);
            assert!((dv - fd_v).abs() < 1e-6 * (1.0 + fd_v.abs()), "∂f/∂v {dv} vs {fd_v} at {p} W, {v} m/s");
            assert!((dp - fd_p).abs() < 1e-8, "∂f/∂P {dp} vs {fd_p}");
        }
    }
}
