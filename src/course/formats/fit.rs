//! FIT activity and course files: the `record` messages that carry a
//! position, with `enhanced_altitude` (or `altitude`) as elevation if
//! they carry one.
//!
//! The file is read one message at a time and only the three fields kept
//! from each record are looked at, so memory grows with the points kept,
//! not with the fields a file may pack into each message, and a file past
//! the point limit is refused as soon as it gets there.

use super::Recorded;
use crate::course::CourseError;
use fitparser::Value;
use fitparser::de::{FitDataMessage, FitObject, FitStreamProcessor};

/// FIT stores angles in semicircles: 2³¹ semicircles = 180°.
/// (This way round the constant is exact.)
pub(crate) const DEG_PER_SEMICIRCLE: f64 = 180.0 / 2_147_483_648.0;

/// Global message numbers of the FIT profile read here.
const RECORD: u16 = 20;
const FIELD_DESCRIPTION: u16 = 206;
const DEVELOPER_DATA_ID: u16 = 207;

/// Field numbers of `record` (FIT profile): positions in semicircles,
/// altitudes as (raw / 5) − 500 m.
const POSITION_LAT: u8 = 0;
const POSITION_LONG: u8 = 1;
const ALTITUDE: u8 = 2;
const ENHANCED_ALTITUDE: u8 = 78;

/// A field's raw value as a number (the parser has already dropped the
/// FIT "invalid" values).
pub(crate) fn raw(message: &FitDataMessage, field: u8) -> Option<f64> {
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

/// The position (and elevation) of a `record` message that has one.
fn position(message: &FitDataMessage) -> Option<Recorded> {
    let lat = raw(message, POSITION_LAT)?;
    let lon = raw(message, POSITION_LONG)?;
    let elevation_m = raw(message, ENHANCED_ALTITUDE).or_else(|| raw(message, ALTITUDE)).map(|a| a / 5.0 - 500.0);
    Some(Recorded { lat_deg: lat * DEG_PER_SEMICIRCLE, lon_deg: lon * DEG_PER_SEMICIRCLE, elevation_m })
}

/// Streams the `record` messages of a FIT file (or of chained ones) to
/// `take`, one at a time, decoding on the way the developer field
/// definitions they may need; stops at `take`'s first error.
pub(crate) fn for_each_record<E>(
    mut bytes: &[u8],
    unreadable: impl Fn(fitparser::Error) -> E,
    mut take: impl FnMut(&FitDataMessage) -> Result<(), E>,
) -> Result<(), E> {
    let mut processor = FitStreamProcessor::new();
    while !bytes.is_empty() {
        let (rest, object) = processor.deserialize_next(bytes).map_err(&unreadable)?;
        bytes = rest;
        match object {
            // The end of one FIT file of a chained stream.
            FitObject::Crc(_) => processor.reset(),
            FitObject::DataMessage(message) => match message.global_message_number() {
                RECORD => take(&message)?,
                // Developer field definitions: needed to read the fields they define.
                FIELD_DESCRIPTION | DEVELOPER_DATA_ID => {
                    processor.decode_message(message).map_err(&unreadable)?;
                }
                _ => {}
            },
            FitObject::Header(_) | FitObject::DefinitionMessage(_) => {}
        }
    }
    Ok(())
}

/// The positioned records, or an error past `max_points` of them.
pub(crate) fn read(bytes: &[u8], max_points: usize) -> Result<Vec<Recorded>, CourseError> {
    let mut points = Vec::new();
    for_each_record(
        bytes,
        |e| CourseError::Unreadable(format!("FIT: {e}")),
        |message| {
            if let Some(p) = position(message) {
                if points.len() == max_points {
                    return Err(CourseError::TooManyPoints { limit: max_points });
                }
                points.push(p);
            }
            Ok(())
        },
    )?;
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn garbage_is_unreadable() {
        assert!(matches!(read(b"not a fit file at all", 10), Err(CourseError::Unreadable(_))));
    }
}
