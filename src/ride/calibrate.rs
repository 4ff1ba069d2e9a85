//! CdA and Crr from recorded rides by virtual elevation (Chung): over each
//! step between samples the energy balance of docs/model.md gives the
//! height gained, linear in CdA and Crr; summed along the ride it is a
//! virtual elevation profile, and the CdA and Crr that make it follow the
//! recorded elevation best (least squares, one free offset per stretch) are
//! the estimates. Uncertainty by a block bootstrap; a ride whose speed
//! hardly varies cannot tell drag from rolling resistance, and then Crr is
//! held at its prior. Optionally a constant wind too: the air speed along
//! each step is then the ground speed plus the wind's component against the
//! step's heading, and the wind is the one whose best fit leaves the least
//! squared elevation error (a grid search refined twice, with Crr at its
//! prior), each bootstrap replicate searching again near it.

use super::Recording;
use super::analysis::{PAUSE_GAP_S, STOP_SPEED_MPS};
use crate::G_MPS2;
use crate::course::geo::initial_bearing_deg;
use crate::physics::air::{icao_pressure_pa, moist_air_density_kg_m3};
use serde::Serialize;

/// A stretch of usable steps shorter than this is dropped, s.
pub const MIN_STRETCH_S: f64 = 30.0;
/// Power above this multiple of the ride's mean power is a sprint.
pub const SPRINT_FACTOR: f64 = 2.0;
/// Deceleration beyond coasting's by more than this, at under 10 W, is braking, m/s².
pub const BRAKING_MARGIN_MPS2: f64 = 0.3;
/// The CdA that coasting's deceleration is judged with (braking detection only), m².
const COASTING_CDA_M2: f64 = 0.3;
/// Crr is told apart from CdA when its bootstrap standard deviation is
/// below this share of it and it lies in `CRR_RANGE`, the range of
/// bicycle tyres on roads; otherwise it is held at its prior.
pub const CRR_MAX_RELATIVE_SD: f64 = 0.25;
pub const CRR_RANGE: (f64, f64) = (0.0015, 0.015);
/// The Crr a calibration may hold, and the air density it may be given,
/// kg/m³ (what the CLI and the API accept).
pub const CRR_PRIOR_RANGE: (f64, f64) = (0.0005, 0.05);
pub const AIR_DENSITY_RANGE_KG_M3: (f64, f64) = (0.5, 1.5);
/// Bootstrap: replicates and block length (steps).
const REPLICATES: usize = 200;
const BLOCK_STEPS: usize = 60;
/// The wind search: speeds up to this, m/s, on a 0.5 m/s × 10° grid, then
/// refined twice (±0.5 m/s, ±10° by 0.1 m/s, 2°; then ±0.1 m/s, ±2° by
/// 0.02 m/s, 0.4°). Each bootstrap replicate searches ±2 m/s, ±40° of the
/// estimate by 0.5 m/s, 10°, and then ±0.5 m/s, ±10° by 0.25 m/s, 5°.
pub const MAX_WIND_MPS: f64 = 12.0;

/// What the rider and the day were.
#[derive(Debug, Clone)]
pub struct CalibrationInputs {
    /// Rider + bike, kg.
    pub mass_kg: f64,
    pub drivetrain_efficiency: f64,
    /// Both wheels' inertia over radius², kg (m_eff − m).
    pub wheel_inertia_mass_kg: f64,
    pub bearing_losses: bool,
    /// The Crr held when the rides cannot tell it from CdA (and the prior of braking detection).
    pub crr_prior: f64,
    /// Given: every ride's air density; else from each ride's temperature and altitude.
    pub air_density_kg_m3: Option<f64>,
    /// Where a given density came from (default "given").
    pub air_density_from: Option<String>,
    /// Without a given density: the day's temperature (°C) and relative
    /// humidity (0–1), taken at each ride's own mean altitude instead of
    /// the temperature the ride recorded.
    pub weather: Option<(f64, f64)>,
    /// Whether a constant wind is estimated too.
    pub fit_wind: bool,
    /// Otherwise, a known constant wind: speed (m/s) and where it blows from
    /// (degrees); none is still air.
    pub known_wind: Option<(f64, f64)>,
}

impl CalibrationInputs {
    /// The inputs for `rider` (mass, drivetrain, wheels, bearings) holding
    /// `crr_prior`, in still air of each ride's own density, no wind fitted.
    pub fn for_rider(rider: &crate::physics::Rider, crr_prior: f64) -> Self {
        Self {
            mass_kg: rider.mass_kg,
            drivetrain_efficiency: rider.drivetrain_efficiency(),
            wheel_inertia_mass_kg: rider.effective_mass_kg() - rider.mass_kg,
            bearing_losses: rider.bearing_losses,
            crr_prior,
            air_density_kg_m3: None,
            air_density_from: None,
            weather: None,
            fit_wind: false,
            known_wind: None,
        }
    }
}

/// A constant wind: its speed and where it blows from (degrees clockwise from north).
#[derive(Debug, Clone, Copy, PartialEq)]
struct WindGuess {
    speed_mps: f64,
    from_deg: f64,
}

const CALM: WindGuess = WindGuess { speed_mps: 0.0, from_deg: 0.0 };

/// One step of a ride between consecutive samples, in the linear form
/// Δh = a − CdA·b(wind) − Crr·c.
#[derive(Debug, Clone, Copy)]
struct Step {
    a: f64,
    /// ½ρ·ds / (m·g): b is this times the mean of (v + h)·|v + h| at the
    /// step's two ends, h the wind against the rider.
    air: f64,
    v0: f64,
    v1: f64,
    /// Direction of travel (none where the positions do not say: no wind).
    heading_deg: Option<f64>,
    c: f64,
    /// The recorded elevation change.
    dh: f64,
}

impl Step {
    fn b(&self, wind: WindGuess) -> f64 {
        let h = match self.heading_deg {
            Some(heading) if wind.speed_mps != 0.0 => wind.speed_mps * (wind.from_deg - heading).to_radians().cos(),
            _ => 0.0,
        };
        let (a0, a1) = (self.v0 + h, self.v1 + h);
        self.air * 0.5 * (a0 * a0.abs() + a1 * a1.abs())
    }
}

/// Why steps were left out, in seconds of ride.
#[derive(Debug, Clone, Copy, Default, Serialize, schemars::JsonSchema)]
pub struct Excluded {
    pub pauses_s: f64,
    pub stopped_s: f64,
    pub braking_s: f64,
    pub sprints_s: f64,
    /// Steps lacking power, speed or elevation.
    pub missing_data_s: f64,
    /// Usable steps in stretches shorter than `MIN_STRETCH_S`.
    pub short_stretches_s: f64,
}

/// One ride's part in a calibration.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct RideUse {
    pub air_density_kg_m3: f64,
    /// Where the density came from: `given`, or the ride's temperature (or 15 °C) and altitude.
    pub air_density_from: String,
    pub used_s: f64,
    pub stretches: usize,
    pub excluded: Excluded,
    /// The fit seen: per sample, time from the ride's start, recorded and
    /// virtual elevation (null outside the stretches used).
    pub trace: Trace,
}

#[derive(Debug, Clone, Default, Serialize, schemars::JsonSchema)]
pub struct Trace {
    pub time_s: Vec<f64>,
    pub distance_m: Vec<Option<f64>>,
    pub recorded_elevation_m: Vec<Option<f64>>,
    pub virtual_elevation_m: Vec<Option<f64>>,
}

/// The estimates.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Calibration {
    pub cda_m2: f64,
    /// Standard deviation over the bootstrap replicates.
    pub cda_sd_m2: f64,
    pub crr: f64,
    /// Null when Crr was held.
    pub crr_sd: Option<f64>,
    /// Whether the rides could tell CdA from Crr; when not, Crr is `crr_prior`.
    pub separable: bool,
    /// The constant wind estimated with them (when asked for).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wind: Option<WindEstimate>,
    /// Root mean square of recorded − virtual elevation, m.
    pub rms_elevation_error_m: f64,
    pub notes: Vec<String>,
    pub rides: Vec<RideUse>,
}

/// A constant wind estimated from the rides, with its bootstrap spread.
#[derive(Debug, Clone, Copy, Serialize, schemars::JsonSchema)]
pub struct WindEstimate {
    pub wind_speed_mps: f64,
    pub wind_speed_sd_mps: f64,
    /// Where it blows from, degrees clockwise from north.
    pub wind_from_deg: f64,
    /// The replicates' spread of direction about the estimate, degrees.
    pub wind_from_sd_deg: f64,
}

/// Why a calibration cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// The ride at index `ride` of those given cannot be used.
    #[error("ride {ride}: {what}")]
    Unusable { ride: usize, what: String },
    #[error("the rides leave fewer than {MIN_STRETCH_S} s of steady riding with power, speed and elevation to fit")]
    TooLittle,
}

/// The air density of a ride: from its mean temperature (15 °C without one)
/// and the pressure at its mean altitude (ICAO), dry air; and where it came from.
pub fn air_density(recording: &Recording) -> (f64, String) {
    air_density_in(recording, None)
}

/// [`air_density`], or with `weather` (temperature °C, relative humidity
/// 0–1) in place of the ride's recorded temperature, at its mean altitude.
pub fn air_density_in(recording: &Recording, weather: Option<(f64, f64)>) -> (f64, String) {
    let mean = |f: &dyn Fn(&super::Sample) -> Option<f64>| {
        let values: Vec<f64> = recording.samples.iter().filter_map(f).collect();
        (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
    };
    let altitude = mean(&|s| s.altitude_m).unwrap_or(0.0);
    if let Some((t, rh)) = weather {
        let from = format!("the given temperature {t:.1} °C and humidity {:.0} % at the ride's mean altitude {altitude:.0} m", rh * 100.0);
        return (moist_air_density_kg_m3(t, icao_pressure_pa(altitude), rh), from);
    }
    let temperature = mean(&|s| s.temperature_c);
    let t = temperature.unwrap_or(15.0);
    let from = match temperature {
        Some(t) => format!("the ride's mean temperature {t:.1} °C at its mean altitude {altitude:.0} m"),
        None => format!("15 °C (the ride records no temperature) at its mean altitude {altitude:.0} m"),
    };
    (moist_air_density_kg_m3(t, icao_pressure_pa(altitude), 0.0), from)
}

/// The steps of one ride, split into stretches of usable ones, and what was left out.
fn stretches(recording: &Recording, inputs: &CalibrationInputs, rho: f64) -> (Vec<Vec<(usize, Step)>>, Excluded) {
    let s = &recording.samples;
    let m = inputs.mass_kg;
    let m_eff = m + inputs.wheel_inertia_mass_kg;
    let weight = m * G_MPS2;
    let powers: Vec<f64> = s.iter().filter_map(|x| x.power_w).collect();
    let mean_power = if powers.is_empty() { 0.0 } else { powers.iter().sum::<f64>() / powers.len() as f64 };
    let mut excluded = Excluded::default();
    let mut out: Vec<Vec<(usize, Step)>> = Vec::new();
    let mut current: Vec<(usize, Step)> = Vec::new();
    let close = |current: &mut Vec<(usize, Step)>, out: &mut Vec<Vec<(usize, Step)>>, excluded: &mut Excluded| {
        let span: f64 = current.iter().map(|(k, _)| s[k + 1].time_unix_s - s[*k].time_unix_s).sum();
        if span >= MIN_STRETCH_S {
            out.push(std::mem::take(current));
        } else {
            excluded.short_stretches_s += span;
            current.clear();
        }
    };
    // The recorded grade over ±5 samples, for telling braking from a climb.
    let grade = |k: usize| {
        let (a, b) = (k.saturating_sub(5), (k + 6).min(s.len() - 1));
        match (s[a].altitude_m, s[b].altitude_m, s[a].distance_m, s[b].distance_m) {
            (Some(ha), Some(hb), Some(da), Some(db)) if db - da > 5.0 => (hb - ha) / (db - da),
            _ => 0.0,
        }
    };
    // The last heading seen (a rider standing still keeps it).
    let mut heading: Option<f64> = None;
    for k in 0..s.len().saturating_sub(1) {
        let (x, y) = (&s[k], &s[k + 1]);
        let dt = y.time_unix_s - x.time_unix_s;
        let reason: Option<&mut f64> = if dt > PAUSE_GAP_S {
            Some(&mut excluded.pauses_s)
        } else {
            match (x.power_w, x.speed_mps, y.speed_mps, x.altitude_m, y.altitude_m) {
                (Some(p), Some(v0), Some(v1), Some(h0), Some(h1)) => {
                    let v = 0.5 * (v0 + v1);
                    let accel = (v1 - v0) / dt;
                    let coasting = -(G_MPS2 * (inputs.crr_prior + grade(k)) + 0.5 * rho * COASTING_CDA_M2 * v * v / m_eff);
                    if v0 < STOP_SPEED_MPS || v1 < STOP_SPEED_MPS {
                        Some(&mut excluded.stopped_s)
                    } else if p < 10.0 && accel < coasting - BRAKING_MARGIN_MPS2 {
                        Some(&mut excluded.braking_s)
                    } else if p > SPRINT_FACTOR * mean_power {
                        Some(&mut excluded.sprints_s)
                    } else {
                        let ds = match (x.distance_m, y.distance_m) {
                            (Some(d0), Some(d1)) if d1 >= d0 => d1 - d0,
                            _ => v * dt,
                        };
                        let bearing = if inputs.bearing_losses { (0.091 + 0.0087 * v) * ds } else { 0.0 };
                        let kinetic = 0.5 * m_eff * (v1 * v1 - v0 * v0);
                        if let (Some(a), Some(b)) = (x.position_deg, y.position_deg) {
                            if a != b {
                                heading = Some(initial_bearing_deg(a.0, a.1, b.0, b.1));
                            }
                        }
                        let step = Step {
                            a: (inputs.drivetrain_efficiency * p * dt - kinetic - bearing) / weight,
                            air: 0.5 * rho * ds / weight,
                            v0,
                            v1,
                            heading_deg: heading,
                            c: ds,
                            dh: h1 - h0,
                        };
                        current.push((k, step));
                        None
                    }
                }
                _ => Some(&mut excluded.missing_data_s),
            }
        };
        if let Some(seconds) = reason {
            *seconds += dt;
            close(&mut current, &mut out, &mut excluded);
        }
    }
    close(&mut current, &mut out, &mut excluded);
    (out, excluded)
}

/// Per stretch, at every sample from its start: the recorded elevation
/// change and the cumulative a, b, c terms, each demeaned over the
/// stretch (the free offset), in `wind`.
fn columns(stretch: &[Step], wind: WindGuess) -> Vec<[f64; 4]> {
    let mut rows = Vec::with_capacity(stretch.len() + 1);
    let mut acc = [0.0; 4];
    rows.push(acc);
    for st in stretch {
        acc = [acc[0] + st.dh, acc[1] + st.a, acc[2] + st.b(wind), acc[3] + st.c];
        rows.push(acc);
    }
    let n = rows.len() as f64;
    let mean: Vec<f64> = (0..4).map(|j| rows.iter().map(|r| r[j]).sum::<f64>() / n).collect();
    rows.iter().map(|r| [r[0] - mean[0], r[1] - mean[1], r[2] - mean[2], r[3] - mean[3]]).collect()
}

/// Least squares of y = h − A on x1 = −B, x2 = −C over the demeaned rows:
/// (CdA, Crr), or CdA alone with Crr held at `held_crr`.
fn fit(rows: &[[f64; 4]], held_crr: Option<f64>) -> (f64, f64) {
    let f = fit_with_residual(rows, held_crr);
    (f.0, f.1)
}

/// [`fit`] and the sum of squared elevation residuals it leaves, m².
fn fit_with_residual(rows: &[[f64; 4]], held_crr: Option<f64>) -> (f64, f64, f64) {
    let (mut s11, mut s12, mut s22, mut s1y, mut s2y, mut syy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for r in rows {
        let (x1, x2) = (-r[2], -r[3]);
        let y = r[0] - r[1] - held_crr.map_or(0.0, |c| c * x2);
        s11 += x1 * x1;
        s12 += x1 * x2;
        s22 += x2 * x2;
        s1y += x1 * y;
        s2y += x2 * y;
        syy += y * y;
    }
    match held_crr {
        Some(crr) => {
            let cda = if s11 > 0.0 { s1y / s11 } else { f64::NAN };
            (cda, crr, syy - cda * s1y)
        }
        None => {
            let det = s11 * s22 - s12 * s12;
            let (cda, crr) = ((s22 * s1y - s12 * s2y) / det, (s11 * s2y - s12 * s1y) / det);
            (cda, crr, syy - cda * s1y - crr * s2y)
        }
    }
}

/// The wind, among `speeds` × `directions`, whose fit with Crr held at
/// `crr` leaves the least residual over `stretches`.
fn best_wind(stretches: &[Vec<Step>], crr: f64, speeds: &[f64], directions: &[f64]) -> WindGuess {
    let mut best = (f64::INFINITY, CALM);
    for &speed_mps in speeds.iter().filter(|&&v| (0.0..=MAX_WIND_MPS).contains(&v)) {
        // Still air has one direction.
        let dirs: &[f64] = if speed_mps == 0.0 { &[0.0] } else { directions };
        for &from_deg in dirs {
            let wind = WindGuess { speed_mps, from_deg: from_deg.rem_euclid(360.0) };
            let rows: Vec<[f64; 4]> = stretches.iter().flat_map(|st| columns(st, wind)).collect();
            let (_, _, rss) = fit_with_residual(&rows, Some(crr));
            if rss < best.0 {
                best = (rss, wind);
            }
        }
    }
    best.1
}

/// `centre` ± `half` in steps of `step`.
fn around(centre: f64, half: f64, step: f64) -> Vec<f64> {
    let n = (half / step).round() as i64;
    (-n..=n).map(|k| centre + k as f64 * step).collect()
}

/// The wind searched on ever finer grids from `start` (see [`MAX_WIND_MPS`]).
fn search_wind(stretches: &[Vec<Step>], crr: f64, start: Option<WindGuess>) -> WindGuess {
    let passes: &[(f64, f64, f64, f64)] = match start {
        None => &[(6.0, 6.0, 0.5, 10.0), (0.5, 10.0, 0.1, 2.0), (0.1, 2.0, 0.02, 0.4)],
        Some(_) => &[(2.0, 40.0, 0.5, 10.0), (0.5, 10.0, 0.25, 5.0)],
    };
    let mut wind = start.unwrap_or(WindGuess { speed_mps: 6.0, from_deg: 180.0 });
    for (i, &(half_speed, half_deg, speed_step, deg_step)) in passes.iter().enumerate() {
        let directions: Vec<f64> = if i == 0 && start.is_none() {
            (0..36).map(|k| f64::from(k) * 10.0).collect()
        } else {
            around(wind.from_deg, half_deg, deg_step)
        };
        wind = best_wind(stretches, crr, &around(wind.speed_mps, half_speed, speed_step), &directions);
    }
    wind
}

/// A small deterministic generator for the bootstrap (xorshift64*), so that
/// the same rides give the same uncertainties.
struct Draws(u64);

impl Draws {
    fn below(&mut self, n: usize) -> usize {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as usize) % n
    }
}

/// The bootstrap replicates' estimates.
#[derive(Default)]
struct Replicates {
    cda: Vec<f64>,
    crr: Vec<f64>,
    wind: Vec<WindGuess>,
}

/// Block bootstrap over the steps: blocks of consecutive steps drawn with
/// replacement, strung into stretches of the original lengths, refitted
/// in `wind` (or, with `search` = Some(crr prior), in the wind each
/// replicate finds near it); the replicates' estimates.
fn bootstrap(stretches: &[Vec<Step>], held_crr: Option<f64>, wind: WindGuess, search: Option<f64>) -> Replicates {
    let blocks: Vec<&[Step]> = stretches.iter().flat_map(|st| st.chunks(BLOCK_STEPS)).collect();
    let mut draws = Draws(0x9E37_79B9_7F4A_7C15);
    let mut out = Replicates::default();
    for _ in 0..REPLICATES {
        let mut sample: Vec<Vec<Step>> = Vec::with_capacity(stretches.len());
        for st in stretches {
            let mut steps: Vec<Step> = Vec::with_capacity(st.len() + BLOCK_STEPS);
            while steps.len() < st.len() {
                steps.extend_from_slice(blocks[draws.below(blocks.len())]);
            }
            steps.truncate(st.len());
            sample.push(steps);
        }
        let w = search.map_or(wind, |crr| search_wind(&sample, crr, Some(wind)));
        let rows: Vec<[f64; 4]> = sample.iter().flat_map(|st| columns(st, w)).collect();
        let (c, r) = fit(&rows, held_crr);
        out.cda.push(c);
        out.crr.push(r);
        out.wind.push(w);
    }
    out
}

/// Calibrates CdA and Crr on `recordings` for the rider and day of `inputs`.
pub fn calibrate(recordings: &[Recording], inputs: &CalibrationInputs) -> Result<Calibration, CalibrationError> {
    let mut all_stretches: Vec<Vec<Step>> = Vec::new();
    let mut uses = Vec::new();
    let mut kept: Vec<Vec<Vec<usize>>> = Vec::new();
    for (ride, recording) in recordings.iter().enumerate() {
        if recording.samples.iter().all(|s| s.power_w.is_none()) {
            return Err(CalibrationError::Unusable { ride, what: "it records no power".into() });
        }
        if recording.samples.iter().all(|s| s.altitude_m.is_none()) {
            return Err(CalibrationError::Unusable { ride, what: "it records no elevation".into() });
        }
        let (rho, from) = match inputs.air_density_kg_m3 {
            Some(rho) => (rho, inputs.air_density_from.clone().unwrap_or_else(|| "given".to_owned())),
            None => air_density_in(recording, inputs.weather),
        };
        let (found, excluded) = stretches(recording, inputs, rho);
        let used_s: f64 =
            found.iter().flatten().map(|(k, _)| recording.samples[k + 1].time_unix_s - recording.samples[*k].time_unix_s).sum();
        kept.push(found.iter().map(|st| st.iter().map(|(k, _)| *k).collect()).collect());
        uses.push(RideUse {
            air_density_kg_m3: rho,
            air_density_from: from,
            used_s,
            stretches: found.len(),
            excluded,
            trace: Trace::default(),
        });
        all_stretches.extend(found.into_iter().map(|st| st.into_iter().map(|(_, step)| step).collect()));
    }
    if all_stretches.is_empty() {
        return Err(CalibrationError::TooLittle);
    }
    let wind = match (inputs.fit_wind, inputs.known_wind) {
        (true, _) => search_wind(&all_stretches, inputs.crr_prior, None),
        (false, Some((speed_mps, from_deg))) => WindGuess { speed_mps, from_deg },
        (false, None) => CALM,
    };
    let search = inputs.fit_wind.then_some(inputs.crr_prior);
    let rows: Vec<[f64; 4]> = all_stretches.iter().flat_map(|st| columns(st, wind)).collect();
    let sd = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
    };
    let (cda, crr) = fit(&rows, None);
    let replicates = bootstrap(&all_stretches, None, wind, search);
    let (cdas, crrs) = (replicates.cda, replicates.crr);
    let crr_sd = sd(&crrs);
    let separable = crr.is_finite() && (CRR_RANGE.0..=CRR_RANGE.1).contains(&crr) && crr_sd < CRR_MAX_RELATIVE_SD * crr;
    let mut notes = Vec::new();
    if inputs.fit_wind && wind.speed_mps >= MAX_WIND_MPS - 1e-9 {
        notes.push(format!(
            "the wind search stopped at its {MAX_WIND_MPS} m/s bound: no constant wind explains these rides, and the estimates are doubtful"
        ));
    }
    let (cda, crr, cdas, winds, held) = if separable {
        (cda, crr, cdas, replicates.wind, None)
    } else {
        notes.push(format!(
            "the rides cannot tell CdA from Crr (fitted together: CdA {cda:.4} m², Crr {crr:.5} ± {crr_sd:.5}, outside {}–{} or not within ±{:.0} %): Crr is held at {} and only CdA is fitted",
            CRR_RANGE.0,
            CRR_RANGE.1,
            CRR_MAX_RELATIVE_SD * 100.0,
            inputs.crr_prior
        ));
        let held = Some(inputs.crr_prior);
        let (cda, _) = fit(&rows, held);
        let replicates = bootstrap(&all_stretches, held, wind, search);
        (cda, inputs.crr_prior, replicates.cda, replicates.wind, held)
    };
    let wind_estimate = inputs.fit_wind.then(|| {
        let speeds: Vec<f64> = winds.iter().map(|w| w.speed_mps).collect();
        let turns: Vec<f64> = winds.iter().map(|w| (w.from_deg - wind.from_deg + 180.0).rem_euclid(360.0) - 180.0).collect();
        let spread = (turns.iter().map(|t| t * t).sum::<f64>() / (turns.len() - 1) as f64).sqrt();
        WindEstimate {
            wind_speed_mps: wind.speed_mps,
            wind_speed_sd_mps: sd(&speeds),
            wind_from_deg: wind.from_deg,
            wind_from_sd_deg: spread,
        }
    });
    // The trace: virtual elevation along each stretch, offset to the recorded mean.
    let mut squares = (0.0, 0usize);
    let mut stretch_index = 0;
    for ((recording, use_), kept) in recordings.iter().zip(&mut uses).zip(&kept) {
        let s = &recording.samples;
        let t0 = s[0].time_unix_s;
        let mut virtual_m = vec![None; s.len()];
        for indices in kept {
            let st = &all_stretches[stretch_index];
            stretch_index += 1;
            let mut h = 0.0;
            let mut points = vec![(indices[0], 0.0)];
            for (k, step) in indices.iter().zip(st) {
                h += step.a - cda * step.b(wind) - crr * step.c;
                points.push((k + 1, h));
            }
            let recorded_mean = points.iter().map(|(k, _)| s[*k].altitude_m.unwrap_or_default()).sum::<f64>() / points.len() as f64;
            let virtual_mean = points.iter().map(|(_, h)| h).sum::<f64>() / points.len() as f64;
            for (k, h) in points {
                let ve = h - virtual_mean + recorded_mean;
                let error = s[k].altitude_m.unwrap_or_default() - ve;
                squares = (squares.0 + error * error, squares.1 + 1);
                virtual_m[k] = Some(ve);
            }
        }
        use_.trace = Trace {
            time_s: s.iter().map(|x| ((x.time_unix_s - t0) * 1e3).round() / 1e3).collect(),
            distance_m: s.iter().map(|x| x.distance_m).collect(),
            recorded_elevation_m: s.iter().map(|x| x.altitude_m).collect(),
            virtual_elevation_m: virtual_m,
        };
    }
    Ok(Calibration {
        cda_m2: cda,
        cda_sd_m2: sd(&cdas),
        crr,
        crr_sd: held.is_none().then_some(crr_sd),
        separable,
        wind: wind_estimate,
        rms_elevation_error_m: (squares.0 / squares.1.max(1) as f64).sqrt(),
        notes,
        rides: uses,
    })
}
