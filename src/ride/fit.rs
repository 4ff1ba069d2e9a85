//! FIT activity files: the `record` messages, each a sample of the ride
//! (time, position, altitude, distance, speed, power, cadence, heart rate,
//! temperature). Streamed message by message, only these fields kept.

use super::{RideError, Sample, time::FIT_EPOCH_UNIX_S};
use crate::course::formats::fit::DEG_PER_SEMICIRCLE;
use fitparser::Value;
use fitparser::de::{FitDataMessage, FitObject, FitStreamProcessor};

const RECORD: u16 = 20;
const FIELD_DESCRIPTION: u16 = 206;
const DEVELOPER_DATA_ID: u16 = 207;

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

/// A field's raw value as a number (fitparser has dropped the "invalid" values).
fn raw(message: &FitDataMessage, field: u8) -> Option<f64> {
    match message.fields().get(&field)? {
        Value::SInt8(v) => Some(f64::from(*v)),
        Value::UInt8(v) => Some(f64::from(*v)),
        Value::SInt16(v) => Some(f64::from(*v)),
        Value::UInt16(v) => Some(f64::from(*v)),
        Value::SInt32(v) => Some(f64::from(*v)),
        Value::UInt32(v) => Some(f64::from(*v)),
        _ => None,
    }
}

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
pub(crate) fn read(mut bytes: &[u8], max_samples: usize) -> Result<Vec<Sample>, RideError> {
    let unreadable = |e: fitparser::Error| RideError::Unreadable(format!("FIT: {e}"));
    let mut processor = FitStreamProcessor::new();
    let mut samples = Vec::new();
    while !bytes.is_empty() {
        let (rest, object) = processor.deserialize_next(bytes).map_err(unreadable)?;
        bytes = rest;
        match object {
            FitObject::Crc(_) => processor.reset(),
            FitObject::DataMessage(message) => match message.global_message_number() {
                RECORD => {
                    if let Some(s) = sample(&message) {
                        if samples.len() == max_samples {
                            return Err(RideError::TooManySamples { limit: max_samples });
                        }
                        samples.push(s);
                    }
                }
                FIELD_DESCRIPTION | DEVELOPER_DATA_ID => {
                    processor.decode_message(message).map_err(unreadable)?;
                }
                _ => {}
            },
            FitObject::Header(_) | FitObject::DefinitionMessage(_) => {}
        }
    }
    Ok(samples)
}
