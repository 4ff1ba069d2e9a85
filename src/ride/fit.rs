//! FIT activity files: the `record` messages, each a sample of the ride
//! (time, position, altitude, distance, speed, power, cadence, heart rate,
//! temperature). Streamed message by message, only these fields kept.

use super::{RideError, Sample, time::FIT_EPOCH_UNIX_S};
use crate::course::formats::fit::{DEG_PER_SEMICIRCLE, for_each_record, raw};
use fitparser::de::FitDataMessage;

/// Field numbers of `record` in the FIT profile, with their scales:
/// altitude (raw / 5) − 500 m, distance cm, speed mm/s.
const TIMESTAMP: u8 = 253;
const POSITION_LAT: u8 = 0;
const POSITION_LONG: u8 = 1;
const ALTITUDE: u8 = 2;
const HEART_RATE: u8 = 3;
const CADENCE: u8 = 4;
const DISTANCE: u8 = 5;
const SPEED: u8 = 6;
const POWER: u8 = 7;
const TEMPERATURE: u8 = 13;
const ENHANCED_SPEED: u8 = 73;
const ENHANCED_ALTITUDE: u8 = 78;

fn sample(message: &FitDataMessage) -> Option<Sample> {
    let time_unix_s = raw(message, TIMESTAMP)? + FIT_EPOCH_UNIX_S;
    let position =
        raw(message, POSITION_LAT).zip(raw(message, POSITION_LONG)).map(|(lat, lon)| (lat * DEG_PER_SEMICIRCLE, lon * DEG_PER_SEMICIRCLE));
    Some(Sample {
        time_unix_s,
        position_deg: position,
        altitude_m: raw(message, ENHANCED_ALTITUDE).or_else(|| raw(message, ALTITUDE)).map(|a| a / 5.0 - 500.0),
        distance_m: raw(message, DISTANCE).map(|d| d / 100.0),
        speed_mps: raw(message, ENHANCED_SPEED).or_else(|| raw(message, SPEED)).map(|s| s / 1000.0),
        power_w: raw(message, POWER),
        cadence_rpm: raw(message, CADENCE),
        heart_rate_bpm: raw(message, HEART_RATE),
        temperature_c: raw(message, TEMPERATURE),
    })
}

/// The samples, or an error past `max_samples` of them.
pub(crate) fn read(bytes: &[u8], max_samples: usize) -> Result<Vec<Sample>, RideError> {
    let mut samples = Vec::new();
    for_each_record(
        bytes,
        |e| RideError::Unreadable(format!("FIT: {e}")),
        |message| {
            if let Some(s) = sample(message) {
                if samples.len() == max_samples {
                    return Err(RideError::TooManySamples { limit: max_samples });
                }
                samples.push(s);
            }
            Ok(())
        },
    )?;
    Ok(samples)
}
