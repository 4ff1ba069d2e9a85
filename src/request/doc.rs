//! Serde shapes of the request document (SPEC §7). Plain data: every check
//! beyond JSON types lives in `validate`.

use serde::{Deserialize, Serialize};

/// One plan request: rider, course, weather, limits, options, and either a
/// power plan to evaluate or (by default) a strategy to compute.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlanRequest {
    pub rider: RiderDoc,
    pub course: CourseDoc,
    #[serde(default)]
    pub environment: EnvironmentDoc,
    pub limits: Option<LimitsDoc>,
    #[serde(default)]
    pub options: OptionsDoc,
    pub power: Option<PowerDoc>,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RiderDoc {
    /// Rider + bicycle mass.
    pub mass_kg: f64,
    pub cda_m2: Option<f64>,
    /// CdA against yaw; replaces `cda_m2`.
    pub cda_yaw_table: Option<Vec<YawPointDoc>>,
    pub crr: Option<f64>,
    pub drivetrain_efficiency: Option<f64>,
    pub wheel_inertia_kg_m2: Option<f64>,
    pub wheel_radius_m: Option<f64>,
    pub bearing_losses: Option<bool>,
    pub max_lean_deg: Option<f64>,
    pub max_brake_mps2: Option<f64>,
}

#[derive(Debug, Clone, Copy, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct YawPointDoc {
    pub yaw_deg: f64,
    pub cda_m2: f64,
}

/// Exactly one of the course forms, plus processing options for GPS tracks.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CourseDoc {
    pub segments: Option<Vec<SegmentDoc>>,
    pub profile: Option<Vec<ProfilePointDoc>>,
    pub points: Option<Vec<PointDoc>>,
    /// A GPX document, as a string.
    pub gpx: Option<String>,
    /// A TCX document, as a string.
    pub tcx: Option<String>,
    /// A course file (.gpx, .tcx, .fit or a .json course document), relative
    /// to the request file. Command line only.
    pub file: Option<String>,
    /// Resampling step for GPS tracks, m (default 10).
    pub resample_m: Option<f64>,
    /// Gaussian elevation smoothing σ for GPS tracks, m (default 50; 0 = off).
    pub smoothing_sigma_m: Option<f64>,
}

#[derive(Debug, Clone, Copy, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentDoc {
    pub length_m: f64,
    pub grade: f64,
    pub heading_deg: Option<f64>,
    pub crr: Option<f64>,
    /// Radius of the bend at the segment's end.
    pub corner_radius_m: Option<f64>,
}

#[derive(Debug, Clone, Copy, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ProfilePointDoc {
    pub distance_m: f64,
    pub elevation_m: f64,
    pub heading_deg: Option<f64>,
}

#[derive(Debug, Clone, Copy, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PointDoc {
    pub lat: f64,
    pub lon: f64,
    pub ele_m: f64,
}

#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentDoc {
    pub air_density_kg_m3: Option<f64>,
    pub temperature_c: Option<f64>,
    /// Station (not sea-level) pressure.
    pub pressure_hpa: Option<f64>,
    pub relative_humidity_pct: Option<f64>,
    /// Altitude for the ICAO pressure when `pressure_hpa` is absent
    /// (default: the course's mean elevation).
    pub altitude_m: Option<f64>,
    pub wind_speed_mps: Option<f64>,
    pub wind_from_deg: Option<f64>,
    pub wind_by_distance: Option<Vec<WindPieceDoc>>,
}

#[derive(Debug, Clone, Copy, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct WindPieceDoc {
    pub start_m: f64,
    pub wind_speed_mps: f64,
    pub wind_from_deg: f64,
}

#[derive(Debug, Clone, Copy, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsDoc {
    pub mean_power_w: Option<f64>,
    pub work_j: Option<f64>,
    pub normalized_power_w: Option<f64>,
    pub max_power_w: Option<f64>,
    pub min_power_w: Option<f64>,
    pub peak_30s_w: Option<f64>,
    pub cp_w: Option<f64>,
    pub w_prime_j: Option<f64>,
    pub max_step_w: Option<f64>,
}

/// The strategies of SPEC §4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StrategyName {
    Optimal,
    SteadySpeed,
    Constant,
}

#[derive(Debug, Clone, Copy, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct OptionsDoc {
    pub cue_interval_m: Option<f64>,
    /// Speed at the start line; 0 is a standing start (default: the steady
    /// flat-road speed at the plan's mean power).
    pub start_speed_mps: Option<f64>,
    pub strategy: Option<StrategyName>,
    /// Longest integration step, m (default and maximum 10).
    pub max_step_m: Option<f64>,
    /// Whether the plan carries the per-step profile (default true).
    pub include_profile: Option<bool>,
}

/// Exactly one way of giving the power to evaluate.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PowerDoc {
    pub constant_w: Option<f64>,
    pub per_interval_w: Option<Vec<f64>>,
    /// [distance_m, power_w] pairs; each power holds from its distance on.
    pub by_distance_w: Option<Vec<[f64; 2]>>,
    /// [elapsed_s, power_w] pairs; each power holds from its time on.
    pub by_time_w: Option<Vec<[f64; 2]>>,
}
