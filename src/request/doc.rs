//! Serde shapes of the request document. Plain data: every check beyond
//! JSON types lives in `validate`. Their doc comments are the API document's
//! field descriptions (`openapi/openapi.json` is generated from them).

pub(crate) use crate::problem::StrategyName;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// One plan request: rider, course, weather, limits, options, and either a
/// power plan to evaluate or (by default) a strategy to compute.
#[derive(Debug, Clone, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlanRequest {
    /// The rider and the bicycle.
    pub(crate) rider: RiderDoc,
    /// The road: exactly one of its forms.
    pub(crate) course: CourseDoc,
    /// Air and wind (default: 1.225 kg/m³, no wind).
    #[serde(default)]
    pub(crate) environment: EnvironmentDoc,
    /// What the rider can sustain; required unless `power` is given (then
    /// each limit only adds a check to the plan).
    pub(crate) limits: Option<LimitsDoc>,
    #[serde(default)]
    pub(crate) options: OptionsDoc,
    /// A power plan to evaluate instead of a strategy to compute.
    pub(crate) power: Option<PowerDoc>,
}

#[derive(Debug, Clone, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct RiderDoc {
    /// Rider + bicycle mass, kg.
    #[schemars(range(min = 10.0, max = 500.0))]
    pub(crate) mass_kg: f64,
    /// Drag area, m² (give this or `cda_yaw_table`).
    #[schemars(range(max = 2.0), extend("exclusiveMinimum" = 0.0))]
    pub(crate) cda_m2: Option<f64>,
    /// CdA against yaw angle, linearly interpolated; replaces `cda_m2`.
    pub(crate) cda_yaw_table: Option<Vec<YawPointDoc>>,
    /// Rolling-resistance coefficient (default 0.004).
    #[schemars(range(min = 0.0, max = 0.1))]
    pub(crate) crr: Option<f64>,
    /// Share of crank power reaching the rear wheel (default 0.976).
    #[schemars(range(max = 1.0), extend("exclusiveMinimum" = 0.5))]
    pub(crate) drivetrain_efficiency: Option<f64>,
    /// Moment of inertia of both wheels, kg·m² (default 0.14).
    #[schemars(range(min = 0.0, max = 2.0))]
    pub(crate) wheel_inertia_kg_m2: Option<f64>,
    /// Wheel radius, m (default 0.311).
    #[schemars(range(min = 0.1, max = 1.0))]
    pub(crate) wheel_radius_m: Option<f64>,
    /// Whether wheel-bearing friction is modelled (default true).
    pub(crate) bearing_losses: Option<bool>,
    /// Steepest lean in a bend, degrees (default 40): the physical bound on
    /// corner speeds, g · tan(lean).
    #[schemars(range(max = 60.0), extend("exclusiveMinimum" = 0.0))]
    pub(crate) max_lean_deg: Option<f64>,
    /// Practical limit on lateral acceleration in a bend, m/s² (default
    /// 1.27, fitted on recorded rides); the smaller of it and the lean's
    /// bound sets corner speeds.
    #[schemars(range(max = 20.0), extend("exclusiveMinimum" = 0.0))]
    pub(crate) max_lateral_accel_mps2: Option<f64>,
    /// Hardest braking before a bend, m/s² (default 4).
    #[schemars(range(max = 10.0), extend("exclusiveMinimum" = 0.0))]
    pub(crate) max_brake_mps2: Option<f64>,
}

#[derive(Debug, Clone, Copy, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct YawPointDoc {
    /// Yaw angle of the apparent wind, degrees.
    #[schemars(range(min = 0.0, max = 180.0))]
    pub(crate) yaw_deg: f64,
    /// Drag area at that yaw, m².
    #[schemars(range(max = 2.0), extend("exclusiveMinimum" = 0.0))]
    pub(crate) cda_m2: f64,
}

/// Exactly one of the course forms, plus processing options for GPS tracks.
#[derive(Debug, Clone, Default, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct CourseDoc {
    /// Straight pieces of given length and grade, taken as given.
    pub(crate) segments: Option<Vec<SegmentDoc>>,
    /// Elevation by distance, taken as given.
    pub(crate) profile: Option<Vec<ProfilePointDoc>>,
    /// Track points by position (resampled and smoothed like a GPS file).
    pub(crate) points: Option<Vec<PointDoc>>,
    /// A GPX document, as a string.
    pub(crate) gpx: Option<String>,
    /// A TCX document, as a string.
    pub(crate) tcx: Option<String>,
    /// A course file (.gpx, .tcx, .fit or a .json course document), relative
    /// to the request file. Command line only.
    pub(crate) file: Option<String>,
    /// Resampling step for GPS tracks, m (default 10).
    #[schemars(range(min = 1.0, max = 100.0))]
    pub(crate) resample_m: Option<f64>,
    /// Gaussian elevation smoothing σ for GPS tracks, m (default 50; 0 = off).
    #[schemars(range(min = 0.0, max = 1000.0))]
    pub(crate) smoothing_sigma_m: Option<f64>,
}

#[derive(Debug, Clone, Copy, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct SegmentDoc {
    #[schemars(range(max = 1e6), extend("exclusiveMinimum" = 0.0))]
    pub(crate) length_m: f64,
    /// Rise over run (0.05 is 5 %).
    #[schemars(range(min = -0.3, max = 0.3))]
    pub(crate) grade: f64,
    /// Direction of travel, degrees clockwise from north (turns the wind).
    #[schemars(range(min = 0.0, max = 360.0))]
    pub(crate) heading_deg: Option<f64>,
    /// This segment's rolling-resistance coefficient (default: the rider's).
    #[schemars(range(min = 0.0, max = 0.1))]
    pub(crate) crr: Option<f64>,
    /// Radius of the bend at the segment's end.
    #[schemars(range(max = 1e5), extend("exclusiveMinimum" = 0.0))]
    pub(crate) corner_radius_m: Option<f64>,
}

#[derive(Debug, Clone, Copy, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct ProfilePointDoc {
    /// Distance from the start, m (increasing).
    #[schemars(range(min = 0.0, max = 1e6))]
    pub(crate) distance_m: f64,
    #[schemars(range(min = -500.0, max = 9000.0))]
    pub(crate) elevation_m: f64,
    /// Direction of travel from this point, degrees clockwise from north.
    #[schemars(range(min = 0.0, max = 360.0))]
    pub(crate) heading_deg: Option<f64>,
}

#[derive(Debug, Clone, Copy, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct PointDoc {
    /// Latitude, degrees.
    #[schemars(range(min = -90.0, max = 90.0))]
    pub(crate) lat: f64,
    /// Longitude, degrees.
    #[schemars(range(min = -180.0, max = 180.0))]
    pub(crate) lon: f64,
    /// Elevation, m.
    pub(crate) ele_m: f64,
}

#[derive(Debug, Clone, Default, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct EnvironmentDoc {
    /// Air density, kg/m³; or give the conditions below (default 1.225).
    #[schemars(range(max = 1.6), extend("exclusiveMinimum" = 0.3))]
    pub(crate) air_density_kg_m3: Option<f64>,
    /// Air temperature, °C (for the density; default 15).
    #[schemars(range(min = -40.0, max = 50.0))]
    pub(crate) temperature_c: Option<f64>,
    /// Station (not sea-level) pressure.
    #[schemars(range(min = 300.0, max = 1100.0))]
    pub(crate) pressure_hpa: Option<f64>,
    /// Relative humidity, % (for the density; default 0).
    #[schemars(range(min = 0.0, max = 100.0))]
    pub(crate) relative_humidity_pct: Option<f64>,
    /// Altitude for the ICAO pressure when `pressure_hpa` is absent
    /// (default: the course's mean elevation).
    #[schemars(range(min = -500.0, max = 9000.0))]
    pub(crate) altitude_m: Option<f64>,
    /// Constant wind speed, m/s.
    #[schemars(range(min = 0.0, max = 50.0))]
    pub(crate) wind_speed_mps: Option<f64>,
    /// Where the constant wind blows from, degrees clockwise from north.
    #[schemars(range(min = 0.0, max = 360.0))]
    pub(crate) wind_from_deg: Option<f64>,
    /// Wind changing along the course; replaces the constant wind.
    pub(crate) wind_by_distance: Option<Vec<WindPieceDoc>>,
}

#[derive(Debug, Clone, Copy, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct WindPieceDoc {
    /// Where this wind begins, m from the start.
    #[schemars(range(min = 0.0, max = 1e6))]
    pub(crate) start_m: f64,
    #[schemars(range(min = 0.0, max = 50.0))]
    pub(crate) wind_speed_mps: f64,
    #[schemars(range(min = 0.0, max = 360.0))]
    pub(crate) wind_from_deg: f64,
}

#[derive(Debug, Clone, Copy, Default, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct LimitsDoc {
    /// Time-weighted mean power over the ride at most this, W.
    #[schemars(range(max = 3000.0), extend("exclusiveMinimum" = 0.0))]
    pub(crate) mean_power_w: Option<f64>,
    /// Total work at most this, J.
    #[schemars(range(max = 1e9), extend("exclusiveMinimum" = 0.0))]
    pub(crate) work_j: Option<f64>,
    /// Normalized power at most this, W.
    #[schemars(range(max = 3000.0), extend("exclusiveMinimum" = 0.0))]
    pub(crate) normalized_power_w: Option<f64>,
    /// Every cue's target at most this, W.
    #[schemars(range(max = 3000.0), extend("exclusiveMinimum" = 0.0))]
    pub(crate) max_power_w: Option<f64>,
    /// Every cue's target at least this, W (default 0).
    #[schemars(range(min = 0.0, max = 3000.0))]
    pub(crate) min_power_w: Option<f64>,
    /// Every 30 s rolling mean of power at most this, W.
    #[schemars(range(max = 3000.0), extend("exclusiveMinimum" = 0.0))]
    pub(crate) peak_30s_w: Option<f64>,
    /// Critical power, W (with `w_prime_j`: the W′ balance never below 0).
    #[schemars(range(max = 3000.0), extend("exclusiveMinimum" = 0.0))]
    pub(crate) cp_w: Option<f64>,
    /// Work capacity above critical power, J.
    #[schemars(range(max = 1e6), extend("exclusiveMinimum" = 0.0))]
    pub(crate) w_prime_j: Option<f64>,
    /// Largest change of target from one cue interval to the next, W.
    #[schemars(range(max = 3000.0), extend("exclusiveMinimum" = 0.0))]
    pub(crate) max_step_w: Option<f64>,
}

#[derive(Debug, Clone, Copy, Default, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct OptionsDoc {
    /// Length of a cue interval, m (default 80; the last may be shorter).
    #[schemars(range(min = 10.0, max = 10000.0))]
    pub(crate) cue_interval_m: Option<f64>,
    /// Speed at the start line; 0 is a standing start (default: the steady
    /// flat-road speed at the plan's mean power).
    #[schemars(range(min = 0.0, max = 30.0))]
    pub(crate) start_speed_mps: Option<f64>,
    /// Default `optimal`; not with `power`.
    pub(crate) strategy: Option<StrategyName>,
    /// Longest integration step, m (default and maximum 10).
    #[schemars(range(max = 10.0), extend("exclusiveMinimum" = 0.01))]
    pub(crate) max_step_m: Option<f64>,
    /// Whether the plan carries the per-step profile (default true).
    pub(crate) include_profile: Option<bool>,
    /// Whether the plan reports how its time moves with CdA, mass, Crr,
    /// wind and power, its powers held (default false).
    pub(crate) sensitivity: Option<bool>,
}

/// Exactly one way of giving the power to evaluate.
#[derive(Debug, Clone, Default, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct PowerDoc {
    /// One power for the whole course, W.
    #[schemars(range(min = 0.0, max = 3000.0))]
    pub(crate) constant_w: Option<f64>,
    /// One power per cue interval, W.
    #[schemars(inner(range(min = 0.0, max = 3000.0)))]
    pub(crate) per_interval_w: Option<Vec<f64>>,
    /// [distance_m, power_w] pairs; each power holds from its distance on.
    #[schemars(schema_with = "power_pairs")]
    pub(crate) by_distance_w: Option<Vec<[f64; 2]>>,
    /// [elapsed_s, power_w] pairs; each power holds from its time on.
    #[schemars(schema_with = "power_pairs")]
    pub(crate) by_time_w: Option<Vec<[f64; 2]>>,
}

/// The schema of `[start, power_w]` pairs with each element's own bounds
/// (a start from 0, a power of 0–3000 W), which a plain `[f64; 2]` cannot say.
fn power_pairs(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
    schemars::json_schema!({
        "type": ["array", "null"],
        "items": {
            "type": "array",
            "prefixItems": [
                {"type": "number", "format": "double", "minimum": 0.0},
                {"type": "number", "format": "double", "minimum": 0.0, "maximum": 3000.0}
            ],
            "minItems": 2,
            "maxItems": 2
        }
    })
}
