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

/// The smallest FIT file header (the 14-byte one adds a CRC).
const MIN_HEADER_BYTES: usize = 12;

/// Why `bytes` cannot start a FIT file, if they cannot: the header's
/// first byte is its own size, at least 12, and all of it must be there
/// with the `.FIT` tag in bytes 8–11.
///
/// Checked here because the parser miscounts the bytes it still needs
/// when a header is cut short.
fn bad_header(bytes: &[u8]) -> Option<String> {
    let size = usize::from(*bytes.first()?);
    if size < MIN_HEADER_BYTES {
        return Some(format!("a file header of {size} bytes (at least {MIN_HEADER_BYTES})"));
    }
    if bytes.len() < size {
        return Some(format!("the file header needs {size} bytes, {} given", bytes.len()));
    }
    (&bytes[8..12] != b".FIT").then(|| "no \".FIT\" tag in the file header".to_owned())
}

/// Streams the `record` messages of a FIT file (or of chained ones) to
/// `take`, one at a time, decoding on the way the developer field
/// definitions they may need; stops at `take`'s first error.
pub(crate) fn for_each_record<E>(
    mut bytes: &[u8],
    unreadable: impl Fn(String) -> E,
    mut take: impl FnMut(&FitDataMessage) -> Result<(), E>,
) -> Result<(), E> {
    let mut processor = FitStreamProcessor::new();
    let mut at_header = true;
    while !bytes.is_empty() {
        if at_header {
            if let Some(why) = bad_header(bytes) {
                return Err(unreadable(why));
            }
            at_header = false;
        }
        let (rest, object) = processor.deserialize_next(bytes).map_err(|e| unreadable(e.to_string()))?;
        bytes = rest;
        match object {
            // The end of one FIT file of a chained stream.
            FitObject::Crc(_) => {
                processor.reset();
                at_header = true;
            }
            FitObject::DataMessage(message) => match message.global_message_number() {
                RECORD => take(&message)?,
                // Developer field definitions: needed to read the fields they define.
                FIELD_DESCRIPTION | DEVELOPER_DATA_ID => {
                    processor.decode_message(message).map_err(|e| unreadable(e.to_string()))?;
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

    /// A header cut short, or claiming fewer bytes than a header has, is
    /// refused with what is wrong (the parser itself overflowed on these).
    #[test]
    fn a_short_or_undersized_header_is_unreadable() {
        for bytes in [&[0u8, 0][..], &[14, 0x20, 0, 0][..], &[3, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12][..]] {
            match read(bytes, 10) {
                Err(CourseError::Unreadable(why)) => assert!(why.contains("header"), "{why}"),
                other => panic!("{bytes:?}: {other:?}"),
            }
        }
    }
}
