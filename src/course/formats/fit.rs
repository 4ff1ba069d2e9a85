//! FIT activity and course files: the `record` messages that carry a
//! position, with `enhanced_altitude` (or `altitude`) as elevation if
//! they carry one.

use super::Recorded;
use crate::course::CourseError;
use fitparser::profile::MesgNum;
use fitparser::{FitDataRecord, Value};

/// FIT stores angles in semicircles: 2³¹ semicircles = 180°.
const DEG_PER_SEMICIRCLE: f64 = 180.0 / 2_147_483_648.0;

fn field(record: &FitDataRecord, name: &str) -> Option<f64> {
    let f = record.fields().iter().find(|f| f.name() == name)?;
    match f.value() {
        Value::SInt32(v) => Some(*v as f64),
        Value::UInt32(v) => Some(*v as f64),
        Value::UInt16(v) => Some(*v as f64),
        Value::Float32(v) => Some(*v as f64),
        Value::Float64(v) => Some(*v),
        _ => None,
    }
}

pub fn read(bytes: &[u8]) -> Result<Vec<Recorded>, CourseError> {
    let records = fitparser::from_bytes(bytes).map_err(|e| CourseError::Unreadable(format!("FIT: {e}")))?;
    Ok(records
        .iter()
        .filter(|r| r.kind() == MesgNum::Record)
        .filter_map(|r| {
            let lat = field(r, "position_lat")?;
            let lon = field(r, "position_long")?;
            let elevation_m = field(r, "enhanced_altitude").or_else(|| field(r, "altitude"));
            Some(Recorded { lat_deg: lat * DEG_PER_SEMICIRCLE, lon_deg: lon * DEG_PER_SEMICIRCLE, elevation_m })
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn garbage_is_unreadable() {
        assert!(matches!(read(b"not a fit file at all"), Err(CourseError::Unreadable(_))));
    }
}
