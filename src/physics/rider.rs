//! Rider and bicycle parameters (documented defaults).

/// Default drivetrain efficiency (crank → rear wheel).
pub(crate) const DEFAULT_DRIVETRAIN_EFFICIENCY: f64 = 0.976;
/// Default rolling-resistance coefficient (23 mm clincher, smooth tarmac).
pub(crate) const DEFAULT_CRR: f64 = 0.004;
/// Default moment of inertia of both wheels, kg·m².
pub(crate) const DEFAULT_WHEEL_INERTIA_KG_M2: f64 = 0.14;
/// Default wheel radius, m.
pub(crate) const DEFAULT_WHEEL_RADIUS_M: f64 = 0.311;
/// Default largest lean angle in corners, degrees.
pub(crate) const DEFAULT_MAX_LEAN_DEG: f64 = 40.0;
/// Default practical limit on lateral acceleration in a bend, m/s²: the
/// least-squares fit of the corner model's speed to the speeds recorded
/// riders held through junctions, hairpins and U-turns (docs/corners.md;
/// `tests/corners.rs` derives it again from the rides in `tests/data`).
pub(crate) const DEFAULT_MAX_LATERAL_ACCEL_MPS2: f64 = 1.27;
/// Default largest braking deceleration before a corner, m/s².
pub(crate) const DEFAULT_MAX_BRAKE_MPS2: f64 = 4.0;

/// Aerodynamic drag area: constant, or a function of yaw angle.
#[derive(Debug, Clone, PartialEq)]
pub enum DragModel {
    /// One CdA (m²) whatever the yaw.
    Constant { cda_m2: f64 },
    /// (yaw_deg, cda_m2) pairs sorted by increasing yaw ≥ 0, linearly
    /// interpolated in |yaw| and held constant beyond the ends.
    YawTable { points: Vec<(f64, f64)> },
}

impl DragModel {
    /// CdA (m²) at the given yaw angle (degrees, sign ignored).
    pub(crate) fn cda_m2(&self, yaw_deg: f64) -> f64 {
        match self {
            DragModel::Constant { cda_m2 } => *cda_m2,
            DragModel::YawTable { points } => {
                let yaw = yaw_deg.abs();
                let idx = points.partition_point(|&(y, _)| y <= yaw);
                if idx == 0 {
                    return points[0].1;
                }
                if idx == points.len() {
                    return points[points.len() - 1].1;
                }
                let (y0, c0) = points[idx - 1];
                let (y1, c1) = points[idx];
                c0 + (c1 - c0) * (yaw - y0) / (y1 - y0)
            }
        }
    }

    /// CdA (m²) at `yaw_deg` and its slope dCdA/d(yaw_deg) (m² per degree;
    /// the slope of the piece the yaw lies in, 0 beyond the table's ends).
    pub(crate) fn cda_and_slope(&self, yaw_deg: f64) -> (f64, f64) {
        match self {
            DragModel::Constant { cda_m2 } => (*cda_m2, 0.0),
            DragModel::YawTable { points } => {
                let yaw = yaw_deg.abs();
                let idx = points.partition_point(|&(y, _)| y <= yaw);
                if idx == 0 || idx == points.len() {
                    return (self.cda_m2(yaw), 0.0);
                }
                let (y0, c0) = points[idx - 1];
                let (y1, c1) = points[idx];
                let slope = (c1 - c0) / (y1 - y0);
                (c0 + slope * (yaw - y0), slope * yaw_deg.signum())
            }
        }
    }
}

/// Everything about rider and machine the dynamics need. Built only from a
/// validated request, so every number is finite and in range.
#[derive(Debug, Clone, PartialEq)]
pub struct Rider {
    /// Rider + bicycle mass, kg.
    pub mass_kg: f64,
    pub drag: DragModel,
    pub crr: f64,
    /// Fraction of crank power reaching the rear wheel.
    pub(crate) drivetrain_efficiency: f64,
    /// Both wheels' moment of inertia, kg·m².
    pub(crate) wheel_inertia_kg_m2: f64,
    pub(crate) wheel_radius_m: f64,
    /// Whether the wheel-bearing friction term of docs/model.md is included.
    pub bearing_losses: bool,
    /// Largest lean angle in a corner, degrees: the physical bound on the
    /// lateral acceleration, g · tan φ.
    pub(crate) max_lean_deg: f64,
    /// The practical limit on lateral acceleration in a bend, m/s².
    pub(crate) max_lateral_accel_mps2: f64,
    /// Largest braking deceleration ahead of a corner, m/s².
    pub(crate) max_brake_mps2: f64,
}

impl Rider {
    /// A rider with the documented defaults for everything but mass and CdA.
    pub fn with_defaults(mass_kg: f64, cda_m2: f64) -> Self {
        Self {
            mass_kg,
            drag: DragModel::Constant { cda_m2 },
            crr: DEFAULT_CRR,
            drivetrain_efficiency: DEFAULT_DRIVETRAIN_EFFICIENCY,
            wheel_inertia_kg_m2: DEFAULT_WHEEL_INERTIA_KG_M2,
            wheel_radius_m: DEFAULT_WHEEL_RADIUS_M,
            bearing_losses: true,
            max_lean_deg: DEFAULT_MAX_LEAN_DEG,
            max_lateral_accel_mps2: DEFAULT_MAX_LATERAL_ACCEL_MPS2,
            max_brake_mps2: DEFAULT_MAX_BRAKE_MPS2,
        }
    }

    /// Share of crank power reaching the rear wheel.
    pub fn drivetrain_efficiency(&self) -> f64 {
        self.drivetrain_efficiency
    }

    /// Effective inertial mass m + I_w / r_w², kg.
    pub fn effective_mass_kg(&self) -> f64 {
        self.mass_kg + self.wheel_inertia_kg_m2 / (self.wheel_radius_m * self.wheel_radius_m)
    }

    /// The lateral acceleration a bend may ask of the rider, m/s²: the
    /// smaller of the lean angle's g · tan φ_max and the practical limit.
    pub fn lateral_accel_limit_mps2(&self) -> f64 {
        (crate::G_MPS2 * self.max_lean_deg.to_radians().tan()).min(self.max_lateral_accel_mps2)
    }

    /// Highest speed (m/s) through a bend of plan-view radius `radius_m`:
    /// v = sqrt(R · a_lat).
    pub fn corner_speed_limit_mps(&self, radius_m: f64) -> f64 {
        (radius_m * self.lateral_accel_limit_mps2()).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_table_interpolates_linearly_and_holds_at_the_ends() {
        let drag = DragModel::YawTable { points: vec![(0.0, 0.25), (10.0, 0.23), (20.0, 0.22)] };
        assert_eq!(drag.cda_m2(0.0), 0.25);
        assert!((drag.cda_m2(5.0) - 0.24).abs() < 1e-12);
        assert!((drag.cda_m2(-15.0) - 0.225).abs() < 1e-12);
        assert_eq!(drag.cda_m2(45.0), 0.22);
    }

    #[test]
    fn effective_mass_adds_wheel_inertia() {
        let r = Rider::with_defaults(80.0, 0.25);
        assert!((r.effective_mass_kg() - (80.0 + 0.14 / 0.311_f64.powi(2))).abs() < 1e-12);
    }

    #[test]
    fn corner_limit_at_40_degrees_lean() {
        let r = Rider { max_lateral_accel_mps2: 100.0, ..Rider::with_defaults(80.0, 0.25) };
        let v = r.corner_speed_limit_mps(10.0);
        assert!((v - (9.80665 * 10.0 * 40f64.to_radians().tan()).sqrt()).abs() < 1e-12);
        assert!((v - 9.0712).abs() < 1e-3);
    }

    #[test]
    fn the_smaller_of_lean_and_practical_limit_sets_the_corner_speed() {
        let r = Rider::with_defaults(80.0, 0.25);
        assert_eq!(r.lateral_accel_limit_mps2(), DEFAULT_MAX_LATERAL_ACCEL_MPS2);
        assert!((r.corner_speed_limit_mps(4.0) - (4.0 * DEFAULT_MAX_LATERAL_ACCEL_MPS2).sqrt()).abs() < 1e-12);
        let upright = Rider { max_lean_deg: 5.0, ..r };
        assert!((upright.lateral_accel_limit_mps2() - 9.80665 * 5f64.to_radians().tan()).abs() < 1e-12);
    }
}
