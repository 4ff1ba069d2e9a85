//! Validation of a parsed request into the core's types ([`Problem`]).
//! Every range check names its field by JSON pointer.

use super::RequestError;
use super::doc::*;
use crate::course::formats::FileFormat;
use crate::course::{Course, CourseError, MAX_POINTS, ProfilePoint, SegmentSpec, TrackOptions, TrackPoint};
use crate::physics::rider::*;
use crate::physics::{DragModel, Environment, Rider, Wind, WindPiece, air};
use crate::problem::{Limits, PlanOptions, Problem, Task};
use crate::sim::{PowerProfile, WPrime};

/// Default cue interval, m (docs/model.md).
pub(crate) const DEFAULT_CUE_INTERVAL_M: f64 = 80.0;
/// Longest course accepted, m.
pub(crate) const MAX_COURSE_M: f64 = 1_000_000.0;
/// Highest power accepted anywhere in a request, W.
pub(crate) const MAX_POWER_W: f64 = 3000.0;

/// Reads the bytes of a course file named in a request (the shell's job:
/// the CLI reads the disk, the HTTP service refuses).
pub(crate) type FileLoader<'a> = &'a dyn Fn(&str) -> Result<Vec<u8>, String>;

/// The loader where there are no files to read (the HTTP API): `course.file` is refused.
pub fn no_files(_: &str) -> Result<Vec<u8>, String> {
    Err("course files are read by the command line only; send the course itself".to_owned())
}

fn err(pointer: impl Into<String>, message: impl Into<String>) -> RequestError {
    RequestError::new(pointer, message)
}

/// `value` must lie in [lo, hi].
fn within(pointer: &str, value: f64, lo: f64, hi: f64) -> Result<f64, RequestError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(value)
    } else {
        Err(err(pointer, format!("must be between {lo} and {hi} (got {value})")))
    }
}

/// `value` must lie in (lo, hi].
fn above(pointer: &str, value: f64, lo: f64, hi: f64) -> Result<f64, RequestError> {
    if value.is_finite() && value > lo && value <= hi {
        Ok(value)
    } else {
        Err(err(pointer, format!("must be greater than {lo} and at most {hi} (got {value})")))
    }
}

fn optional(pointer: &str, value: Option<f64>, lo: f64, hi: f64, default: f64) -> Result<f64, RequestError> {
    value.map_or(Ok(default), |v| within(pointer, v, lo, hi))
}

impl PlanRequest {
    /// Validates the request and builds the problem. `files` loads a course
    /// named by `course.file`.
    pub fn into_problem(self, files: FileLoader) -> Result<Problem, RequestError> {
        let rider = rider(&self.rider)?;
        let course = course(&self.course, files, "/course")?;
        let options = options(&self.options)?;
        let environment = environment(&self.environment, &course)?;
        let limits = limits(self.limits.as_ref())?;
        let task = match (&self.power, self.options.strategy) {
            (Some(_), Some(_)) => return Err(err("/options/strategy", "give either a strategy or a power plan, not both")),
            (Some(power), None) => Task::Evaluate(power_profile(power, &course, &options)?),
            (None, strategy) => {
                if self.limits.is_none() {
                    return Err(err("/limits", "limits are required to compute a plan (or give a power plan to evaluate)"));
                }
                if limits.mean_power_w.is_none()
                    && limits.work_j.is_none()
                    && limits.normalized_power_w.is_none()
                    && limits.w_prime.is_none()
                {
                    return Err(err("/limits", "give at least one of mean_power_w, work_j, normalized_power_w or cp_w with w_prime_j"));
                }
                Task::Strategy(strategy.unwrap_or(StrategyName::Optimal))
            }
        };
        Ok(Problem { course, rider, environment, limits, options, task })
    }
}

impl RiderDoc {
    /// Validates the rider on its own (errors point under `/rider`).
    pub(crate) fn to_rider(&self) -> Result<Rider, RequestError> {
        rider(self)
    }
}

impl CourseDoc {
    /// Validates and builds the course on its own, errors pointing under
    /// `base`; a `file` course is refused (files are the command line's).
    pub(crate) fn to_course(&self, base: &str) -> Result<Course, RequestError> {
        course(self, &no_files, base)
    }

    /// The member (segments, profile or points) that has more than
    /// [`MAX_POINTS`] entries, if one has: checked before any is looked at.
    pub(crate) fn oversized_member(&self) -> Option<&'static str> {
        [
            ("segments", self.segments.as_ref().map(Vec::len)),
            ("profile", self.profile.as_ref().map(Vec::len)),
            ("points", self.points.as_ref().map(Vec::len)),
        ]
        .into_iter()
        .find(|(_, count)| count.is_some_and(|n| n > MAX_POINTS))
        .map(|(name, _)| name)
    }
}

fn rider(doc: &RiderDoc) -> Result<Rider, RequestError> {
    let drag = match (doc.cda_m2, &doc.cda_yaw_table) {
        (Some(_), Some(_)) => return Err(err("/rider/cda_yaw_table", "give cda_m2 or cda_yaw_table, not both")),
        (None, None) => return Err(err("/rider/cda_m2", "required (or give cda_yaw_table)")),
        (Some(cda), None) => DragModel::Constant { cda_m2: above("/rider/cda_m2", cda, 0.0, 2.0)? },
        (None, Some(table)) => {
            if table.is_empty() {
                return Err(err("/rider/cda_yaw_table", "needs at least one point"));
            }
            let mut points = Vec::with_capacity(table.len());
            for (i, p) in table.iter().enumerate() {
                let yaw = within(&format!("/rider/cda_yaw_table/{i}/yaw_deg"), p.yaw_deg, 0.0, 180.0)?;
                let cda = above(&format!("/rider/cda_yaw_table/{i}/cda_m2"), p.cda_m2, 0.0, 2.0)?;
                if points.last().is_some_and(|&(y, _)| yaw <= y) {
                    return Err(err(format!("/rider/cda_yaw_table/{i}/yaw_deg"), "yaw angles must increase"));
                }
                points.push((yaw, cda));
            }
            DragModel::YawTable { points }
        }
    };
    Ok(Rider {
        mass_kg: within("/rider/mass_kg", doc.mass_kg, 10.0, 500.0)?,
        drag,
        crr: optional("/rider/crr", doc.crr, 0.0, 0.1, DEFAULT_CRR)?,
        drivetrain_efficiency: match doc.drivetrain_efficiency {
            Some(e) => above("/rider/drivetrain_efficiency", e, 0.5, 1.0)?,
            None => DEFAULT_DRIVETRAIN_EFFICIENCY,
        },
        wheel_inertia_kg_m2: optional("/rider/wheel_inertia_kg_m2", doc.wheel_inertia_kg_m2, 0.0, 2.0, DEFAULT_WHEEL_INERTIA_KG_M2)?,
        wheel_radius_m: optional("/rider/wheel_radius_m", doc.wheel_radius_m, 0.1, 1.0, DEFAULT_WHEEL_RADIUS_M)?,
        bearing_losses: doc.bearing_losses.unwrap_or(true),
        max_lean_deg: match doc.max_lean_deg {
            Some(v) => above("/rider/max_lean_deg", v, 0.0, 60.0)?,
            None => DEFAULT_MAX_LEAN_DEG,
        },
        max_lateral_accel_mps2: match doc.max_lateral_accel_mps2 {
            Some(v) => above("/rider/max_lateral_accel_mps2", v, 0.0, 20.0)?,
            None => DEFAULT_MAX_LATERAL_ACCEL_MPS2,
        },
        max_brake_mps2: match doc.max_brake_mps2 {
            Some(v) => above("/rider/max_brake_mps2", v, 0.0, 10.0)?,
            None => DEFAULT_MAX_BRAKE_MPS2,
        },
    })
}

fn course_error(pointer: &str, e: CourseError) -> RequestError {
    err(pointer, e.to_string())
}

fn course(doc: &CourseDoc, files: FileLoader, base: &str) -> Result<Course, RequestError> {
    let forms =
        [doc.segments.is_some(), doc.profile.is_some(), doc.points.is_some(), doc.gpx.is_some(), doc.tcx.is_some(), doc.file.is_some()];
    match forms.iter().filter(|&&f| f).count() {
        0 => return Err(err(base, "give one of segments, profile, points, gpx, tcx or file")),
        1 => {}
        _ => return Err(err(base, "give only one of segments, profile, points, gpx, tcx or file")),
    }
    if let Some(name) = doc.oversized_member() {
        return Err(course_error(&format!("{base}/{name}"), CourseError::TooManyPoints { limit: MAX_POINTS }));
    }
    let track_options = TrackOptions {
        resample_m: optional(&format!("{base}/resample_m"), doc.resample_m, 1.0, 100.0, crate::course::track::DEFAULT_RESAMPLE_M)?,
        smoothing_sigma_m: optional(
            &format!("{base}/smoothing_sigma_m"),
            doc.smoothing_sigma_m,
            0.0,
            1000.0,
            crate::course::track::DEFAULT_SMOOTHING_SIGMA_M,
        )?,
    };
    let course = if let Some(segments) = &doc.segments {
        let specs = segments
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let p = |f: &str| format!("{base}/segments/{i}/{f}");
                Ok(SegmentSpec {
                    length_m: above(&p("length_m"), s.length_m, 0.0, MAX_COURSE_M)?,
                    grade: within(&p("grade"), s.grade, -crate::course::MAX_ABS_GRADE, crate::course::MAX_ABS_GRADE)?,
                    heading_deg: s.heading_deg.map(|h| within(&p("heading_deg"), h, 0.0, 360.0)).transpose()?,
                    crr: s.crr.map(|c| within(&p("crr"), c, 0.0, 0.1)).transpose()?,
                    corner_radius_m: s.corner_radius_m.map(|r| above(&p("corner_radius_m"), r, 0.0, 1e5)).transpose()?,
                })
            })
            .collect::<Result<Vec<_>, RequestError>>()?;
        if specs.is_empty() {
            return Err(err(format!("{base}/segments"), "needs at least one segment"));
        }
        Course::from_segments(&specs).map_err(|e| course_error(&format!("{base}/segments"), e))?
    } else if let Some(profile) = &doc.profile {
        let mut points = Vec::with_capacity(profile.len());
        for (i, p) in profile.iter().enumerate() {
            let ptr = |f: &str| format!("{base}/profile/{i}/{f}");
            let distance_m = within(&ptr("distance_m"), p.distance_m, 0.0, MAX_COURSE_M)?;
            let elevation_m = within(&ptr("elevation_m"), p.elevation_m, -500.0, 9000.0)?;
            let heading_deg = p.heading_deg.map(|h| within(&ptr("heading_deg"), h, 0.0, 360.0)).transpose()?;
            if let Some(prev) = points.last() {
                let prev: &ProfilePoint = prev;
                if distance_m <= prev.distance_m {
                    return Err(err(ptr("distance_m"), "distances must increase"));
                }
                let grade = (elevation_m - prev.elevation_m) / (distance_m - prev.distance_m);
                if grade.abs() > crate::course::MAX_ABS_GRADE {
                    return Err(err(ptr("elevation_m"), format!("makes a {:.1} % gradient; at most ±30 % is ridden", grade * 100.0)));
                }
            }
            points.push(ProfilePoint { distance_m, elevation_m, heading_deg });
        }
        Course::from_profile(&points).map_err(|e| course_error(&format!("{base}/profile"), e))?
    } else if let Some(points) = &doc.points {
        let pts: Vec<TrackPoint> = points.iter().map(|p| TrackPoint { lat_deg: p.lat, lon_deg: p.lon, elevation_m: p.ele_m }).collect();
        Course::from_track(&pts, &track_options).map_err(|e| match e {
            CourseError::BadPosition { index, .. } => err(format!("{base}/points/{index}"), e.to_string()),
            CourseError::MissingElevation { index } => err(format!("{base}/points/{index}/ele_m"), e.to_string()),
            other => course_error(&format!("{base}/points"), other),
        })?
    } else if let Some(text) = &doc.gpx {
        track_from(FileFormat::Gpx, text.as_bytes(), &track_options, &format!("{base}/gpx"))?
    } else if let Some(text) = &doc.tcx {
        track_from(FileFormat::Tcx, text.as_bytes(), &track_options, &format!("{base}/tcx"))?
    } else {
        let name = doc.file.as_deref().unwrap_or_default();
        let pointer = format!("{base}/file");
        let bytes = files(name).map_err(|e| err(&pointer, e))?;
        if name.to_ascii_lowercase().ends_with(".json") {
            let text = std::str::from_utf8(&bytes).map_err(|_| err(&pointer, "the course file is not UTF-8 text"))?;
            let inner: CourseDoc = serde_json::from_str(text).map_err(|e| err(&pointer, format!("{name}: {e}")))?;
            if inner.file.is_some() {
                return Err(err(&pointer, format!("{name}: a course file cannot name another file")));
            }
            course(&inner, files, &pointer)?
        } else {
            let format = FileFormat::from_path(name).ok_or_else(|| {
                err(&pointer, format!("{name}: unknown course format (use .gpx, .tcx, .fit, each also gzipped, or .json)"))
            })?;
            track_from(format, &bytes, &track_options, &pointer)?
        }
    };
    if course.distance_m() > MAX_COURSE_M {
        return Err(err(base, format!("the course is {:.0} m long; at most {MAX_COURSE_M} m is accepted", course.distance_m())));
    }
    Ok(course)
}

fn track_from(format: FileFormat, bytes: &[u8], options: &TrackOptions, pointer: &str) -> Result<Course, RequestError> {
    let track = format.read(bytes).map_err(|e| course_error(pointer, e))?;
    let course = Course::from_track(&track.points, options).map_err(|e| course_error(pointer, e))?;
    Ok(course.with_filled_elevations(track.filled_elevations))
}

fn environment(doc: &EnvironmentDoc, course: &Course) -> Result<Environment, RequestError> {
    let weather_given =
        doc.temperature_c.is_some() || doc.pressure_hpa.is_some() || doc.relative_humidity_pct.is_some() || doc.altitude_m.is_some();
    let air_density_kg_m3 = match (doc.air_density_kg_m3, weather_given) {
        (Some(_), true) => {
            return Err(err(
                "/environment/air_density_kg_m3",
                "give air_density_kg_m3 or the weather (temperature, pressure, humidity, altitude), not both",
            ));
        }
        (Some(rho), false) => above("/environment/air_density_kg_m3", rho, 0.3, 1.6)?,
        (None, false) => air::DEFAULT_AIR_DENSITY_KG_M3,
        (None, true) => {
            let t = optional("/environment/temperature_c", doc.temperature_c, -40.0, 50.0, 15.0)?;
            let rh = optional("/environment/relative_humidity_pct", doc.relative_humidity_pct, 0.0, 100.0, 0.0)? / 100.0;
            let pressure_pa = match doc.pressure_hpa {
                Some(p) => within("/environment/pressure_hpa", p, 300.0, 1100.0)? * 100.0,
                None => {
                    let alt = optional("/environment/altitude_m", doc.altitude_m, -500.0, 9000.0, course.mean_elevation_m())?;
                    air::icao_pressure_pa(alt)
                }
            };
            if doc.pressure_hpa.is_some() && doc.altitude_m.is_some() {
                return Err(err("/environment/altitude_m", "give pressure_hpa or altitude_m, not both"));
            }
            air::moist_air_density_kg_m3(t, pressure_pa, rh)
        }
    };
    let wind = match (&doc.wind_by_distance, doc.wind_speed_mps, doc.wind_from_deg) {
        (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
            return Err(err("/environment/wind_by_distance", "give wind_by_distance or wind_speed_mps/wind_from_deg, not both"));
        }
        (Some(pieces), None, None) => {
            let mut out: Vec<WindPiece> = Vec::with_capacity(pieces.len());
            for (i, p) in pieces.iter().enumerate() {
                let ptr = |f: &str| format!("/environment/wind_by_distance/{i}/{f}");
                let start_m = within(&ptr("start_m"), p.start_m, 0.0, MAX_COURSE_M)?;
                if i == 0 && start_m != 0.0 {
                    return Err(err(ptr("start_m"), "the first piece must start at 0"));
                }
                if out.last().is_some_and(|l| start_m <= l.start_m) {
                    return Err(err(ptr("start_m"), "starts must increase"));
                }
                out.push(WindPiece {
                    start_m,
                    speed_mps: within(&ptr("wind_speed_mps"), p.wind_speed_mps, 0.0, 50.0)?,
                    from_deg: within(&ptr("wind_from_deg"), p.wind_from_deg, 0.0, 360.0)?,
                });
            }
            if out.is_empty() {
                return Err(err("/environment/wind_by_distance", "needs at least one piece"));
            }
            Wind::by_distance(out)
        }
        (None, Some(speed), Some(from)) => Wind::constant(
            within("/environment/wind_speed_mps", speed, 0.0, 50.0)?,
            within("/environment/wind_from_deg", from, 0.0, 360.0)?,
        ),
        (None, Some(0.0), None) => Wind::calm(),
        (None, Some(_), None) => return Err(err("/environment/wind_from_deg", "required with wind_speed_mps")),
        (None, None, Some(_)) => return Err(err("/environment/wind_speed_mps", "required with wind_from_deg")),
        (None, None, None) => Wind::calm(),
    };
    if !wind.is_calm() && !course.has_headings() {
        return Err(err(
            "/course",
            "wind needs the direction of travel: give heading_deg for every segment or profile point, or a GPS course",
        ));
    }
    Ok(Environment { air_density_kg_m3, wind })
}

impl LimitsDoc {
    /// Whether these limits are valid on their own, as a request's `limits`
    /// member (errors point into `/limits`).
    pub(crate) fn check(&self) -> Result<(), RequestError> {
        limits(Some(self)).map(|_| ())
    }
}

fn limits(doc: Option<&LimitsDoc>) -> Result<Limits, RequestError> {
    let Some(doc) = doc else { return Ok(Limits::default()) };
    let power = |name: &str, v: Option<f64>| v.map(|p| above(&format!("/limits/{name}"), p, 0.0, MAX_POWER_W)).transpose();
    let limits = Limits {
        mean_power_w: power("mean_power_w", doc.mean_power_w)?,
        work_j: doc.work_j.map(|w| above("/limits/work_j", w, 0.0, 1e9)).transpose()?,
        normalized_power_w: power("normalized_power_w", doc.normalized_power_w)?,
        max_power_w: power("max_power_w", doc.max_power_w)?,
        min_power_w: optional("/limits/min_power_w", doc.min_power_w, 0.0, MAX_POWER_W, 0.0)?,
        peak_30s_w: power("peak_30s_w", doc.peak_30s_w)?,
        w_prime: match (doc.cp_w, doc.w_prime_j) {
            (Some(cp), Some(wp)) => {
                Some(WPrime { cp_w: above("/limits/cp_w", cp, 0.0, MAX_POWER_W)?, w_prime_j: above("/limits/w_prime_j", wp, 0.0, 1e6)? })
            }
            (Some(_), None) => return Err(err("/limits/w_prime_j", "required with cp_w")),
            (None, Some(_)) => return Err(err("/limits/cp_w", "required with w_prime_j")),
            (None, None) => None,
        },
        max_step_w: power("max_step_w", doc.max_step_w)?,
    };
    if let Some(max) = limits.max_power_w {
        if limits.min_power_w > max {
            return Err(err("/limits/min_power_w", format!("{} W is above max_power_w ({max} W)", limits.min_power_w)));
        }
    }
    Ok(limits)
}

fn options(doc: &OptionsDoc) -> Result<PlanOptions, RequestError> {
    Ok(PlanOptions {
        cue_interval_m: optional("/options/cue_interval_m", doc.cue_interval_m, 10.0, 10_000.0, DEFAULT_CUE_INTERVAL_M)?,
        start_speed_mps: doc.start_speed_mps.map(|v| within("/options/start_speed_mps", v, 0.0, 30.0)).transpose()?,
        max_step_m: match doc.max_step_m {
            Some(h) => above("/options/max_step_m", h, 0.01, 10.0)?,
            None => 10.0,
        },
        include_profile: doc.include_profile.unwrap_or(true),
        sensitivity: doc.sensitivity.unwrap_or(false),
    })
}

fn power_profile(doc: &PowerDoc, course: &Course, options: &PlanOptions) -> Result<PowerProfile, RequestError> {
    let given = [doc.constant_w.is_some(), doc.per_interval_w.is_some(), doc.by_distance_w.is_some(), doc.by_time_w.is_some()];
    if given.iter().filter(|&&g| g).count() != 1 {
        return Err(err("/power", "give exactly one of constant_w, per_interval_w, by_distance_w or by_time_w"));
    }
    let watts = |ptr: String, p: f64| within(&ptr, p, 0.0, MAX_POWER_W);
    if let Some(p) = doc.constant_w {
        return Ok(PowerProfile::constant(watts("/power/constant_w".into(), p)?));
    }
    if let Some(powers) = &doc.per_interval_w {
        let expected = options.interval_count(course.distance_m());
        if powers.len() != expected {
            return Err(err(
                "/power/per_interval_w",
                format!(
                    "needs one power per cue interval: {expected} for {:.0} m at {} m, got {}",
                    course.distance_m(),
                    options.cue_interval_m,
                    powers.len()
                ),
            ));
        }
        for (i, &p) in powers.iter().enumerate() {
            watts(format!("/power/per_interval_w/{i}"), p)?;
        }
        return Ok(PowerProfile::per_interval(options.cue_interval_m, powers));
    }
    let (name, pairs, end) = match (&doc.by_distance_w, &doc.by_time_w) {
        (Some(p), _) => ("by_distance_w", p, course.distance_m()),
        (None, Some(p)) => ("by_time_w", p, f64::INFINITY),
        (None, None) => return Err(err("/power", "no power plan given")),
    };
    if pairs.is_empty() {
        return Err(err(format!("/power/{name}"), "needs at least one [start, power] pair"));
    }
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(pairs.len());
    for (i, &[start, p]) in pairs.iter().enumerate() {
        let ptr = format!("/power/{name}/{i}");
        if i == 0 && start != 0.0 {
            return Err(err(format!("{ptr}/0"), "the first power must start at 0"));
        }
        if !start.is_finite() || start >= end || out.last().is_some_and(|l| start <= l.0) {
            return Err(err(format!("{ptr}/0"), "starts must increase and lie on the course"));
        }
        out.push((start, watts(format!("{ptr}/1"), p)?));
    }
    Ok(if name == "by_time_w" { PowerProfile::ByTime(out) } else { PowerProfile::ByDistance(out) })
}
