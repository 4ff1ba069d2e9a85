//! Garmin FIT files written by a small encoder of our own: the 14-byte
//! header, a definition message before each kind of data message,
//! little-endian fields, and the CRC-16 of the FIT protocol over header and
//! file. Two kinds: a workout (file type 5: `file_id`, `workout`, one
//! `workout_step` per cue), each step lasting its cue's distance (in cm)
//! with a custom power target in watts, which FIT encodes as watts + 1000
//! (0–1000 would be % of FTP); and a course (file type 6: `file_id`,
//! `course`, `lap`, timer `event`s, a `record` per route point timed at the
//! plan's speeds, a `course_point` where each cue is announced).

use super::gpx::{RoutePoint, at};
use super::tcx::elapsed_at;
use super::{IntervalRow, Step};
use crate::course::formats::fit::DEG_PER_SEMICIRCLE;

/// FIT protocol 2.0, profile 21.40.
const PROTOCOL_VERSION: u8 = 0x20;
const PROFILE_VERSION: u16 = 2140;
/// Watts in a custom power target are stored plus this (below it: % FTP).
const WATTS_OFFSET: u32 = 1000;
/// The target range: the cue's target ± this, W.
const TARGET_BAND_W: f64 = 5.0;
/// Bytes of a step's name and notes (UTF-8, NUL-terminated).
const NAME_BYTES: u8 = 16;
const NOTES_BYTES: u8 = 64;

/// Global message numbers and enum values of the FIT profile.
const MESG_FILE_ID: u16 = 0;
const MESG_WORKOUT: u16 = 26;
const MESG_WORKOUT_STEP: u16 = 27;
const MESG_LAP: u16 = 19;
const MESG_RECORD: u16 = 20;
const MESG_EVENT: u16 = 21;
const MESG_COURSE: u16 = 31;
const MESG_COURSE_POINT: u16 = 32;
const FILE_WORKOUT: u8 = 5;
const FILE_COURSE: u8 = 6;
const EVENT_TIMER: u8 = 0;
const EVENT_TYPE_START: u8 = 0;
const EVENT_TYPE_STOP_DISABLE_ALL: u8 = 9;
const COURSE_POINT_GENERIC: u8 = 0;
/// Seconds from the FIT epoch (1989-12-31T00:00:00Z) to the plan's start,
/// 2000-01-01T00:00:00Z (as the TCX course's).
const START_FIT_S: u32 = 315_619_200;
const MANUFACTURER_DEVELOPMENT: u16 = 255;
const SPORT_CYCLING: u8 = 2;
const DURATION_DISTANCE: u8 = 1;
const TARGET_POWER: u8 = 4;
const INTENSITY_ACTIVE: u8 = 0;

/// FIT base types (their numbers in definition messages).
#[derive(Clone, Copy)]
enum Base {
    Enum = 0x00,
    String = 0x07,
    Uint16 = 0x84,
    Sint32 = 0x85,
    Uint32 = 0x86,
}

/// A field of a definition: its number in the message, size in bytes, base type.
type FieldDef = (u8, u8, Base);

/// The `file_id` message every FIT file opens with: its type, a development
/// manufacturer, product 1; local message 0.
fn file_id(file: &mut Records, file_type: u8) {
    file.define(0, MESG_FILE_ID, &[(0, 1, Base::Enum), (1, 2, Base::Uint16), (2, 2, Base::Uint16)]);
    file.data(0, |d| {
        d.push(file_type);
        d.extend(MANUFACTURER_DEVELOPMENT.to_le_bytes());
        d.extend(1_u16.to_le_bytes());
    });
}

/// The workout file for `steps`, named `name`.
pub(super) fn write(steps: &[Step<'_>], name: &str) -> Vec<u8> {
    let mut file = Records::default();
    file_id(&mut file, FILE_WORKOUT);
    file.define(1, MESG_WORKOUT, &[(4, 1, Base::Enum), (6, 2, Base::Uint16), (8, NAME_BYTES, Base::String)]);
    let count = u16::try_from(steps.len()).unwrap_or(u16::MAX);
    file.data(1, |d| {
        d.push(SPORT_CYCLING);
        d.extend(count.to_le_bytes());
        string(d, name, NAME_BYTES);
    });
    file.define(
        2,
        MESG_WORKOUT_STEP,
        &[
            (254, 2, Base::Uint16),
            (0, NAME_BYTES, Base::String),
            (1, 1, Base::Enum),
            (2, 4, Base::Uint32),
            (3, 1, Base::Enum),
            (4, 4, Base::Uint32),
            (5, 4, Base::Uint32),
            (6, 4, Base::Uint32),
            (7, 1, Base::Enum),
            (8, NOTES_BYTES, Base::String),
        ],
    );
    for (index, step) in steps.iter().take(usize::from(count)).enumerate() {
        let watts = |w: f64| WATTS_OFFSET + w.max(0.0).round() as u32;
        let centimetres = ((step.end_m - step.start_m) * 100.0).round().max(1.0) as u32;
        file.data(2, |d| {
            d.extend((index as u16).to_le_bytes());
            string(d, &format!("{:.0} W", step.target_w), NAME_BYTES);
            d.push(DURATION_DISTANCE);
            d.extend(centimetres.to_le_bytes());
            d.push(TARGET_POWER);
            d.extend(0_u32.to_le_bytes());
            d.extend(watts(step.target_w - TARGET_BAND_W).to_le_bytes());
            d.extend(watts(step.target_w + TARGET_BAND_W).to_le_bytes());
            d.push(INTENSITY_ACTIVE);
            string(d, step.text, NOTES_BYTES);
        });
    }
    file.finish()
}

/// The course file: the route timed at the plan's speeds, the cues as course points.
pub(super) fn write_course(steps: &[Step<'_>], route: &[RoutePoint], intervals: &[IntervalRow], finish_s: f64, name: &str) -> Vec<u8> {
    let timestamp = |distance_m: f64| START_FIT_S + elapsed_at(intervals, finish_s, distance_m).round() as u32;
    let semicircles = |deg: f64| ((deg / DEG_PER_SEMICIRCLE).round() as i32).to_le_bytes();
    let (first, last) = (route[0], route[route.len() - 1]);
    let mut file = Records::default();
    file_id(&mut file, FILE_COURSE);
    file.define(1, MESG_COURSE, &[(4, 1, Base::Enum), (5, NAME_BYTES, Base::String)]);
    file.data(1, |d| {
        d.push(SPORT_CYCLING);
        string(d, name, NAME_BYTES);
    });
    file.define(
        2,
        MESG_LAP,
        &[
            (253, 4, Base::Uint32),
            (2, 4, Base::Uint32),
            (3, 4, Base::Sint32),
            (4, 4, Base::Sint32),
            (5, 4, Base::Sint32),
            (6, 4, Base::Sint32),
            (7, 4, Base::Uint32),
            (8, 4, Base::Uint32),
            (9, 4, Base::Uint32),
        ],
    );
    let millis = ((finish_s * 1000.0).round() as u32).to_le_bytes();
    file.data(2, |d| {
        d.extend(timestamp(last.distance_m).to_le_bytes());
        d.extend(START_FIT_S.to_le_bytes());
        d.extend(semicircles(first.lat_deg));
        d.extend(semicircles(first.lon_deg));
        d.extend(semicircles(last.lat_deg));
        d.extend(semicircles(last.lon_deg));
        d.extend(millis);
        d.extend(millis);
        d.extend(((last.distance_m * 100.0).round() as u32).to_le_bytes());
    });
    file.define(3, MESG_EVENT, &[(253, 4, Base::Uint32), (0, 1, Base::Enum), (1, 1, Base::Enum)]);
    let event = |file: &mut Records, time: u32, kind: u8| {
        file.data(3, |d| {
            d.extend(time.to_le_bytes());
            d.extend([EVENT_TIMER, kind]);
        })
    };
    event(&mut file, START_FIT_S, EVENT_TYPE_START);
    file.define(
        4,
        MESG_RECORD,
        &[(253, 4, Base::Uint32), (0, 4, Base::Sint32), (1, 4, Base::Sint32), (2, 2, Base::Uint16), (5, 4, Base::Uint32)],
    );
    for p in route {
        file.data(4, |d| {
            d.extend(timestamp(p.distance_m).to_le_bytes());
            d.extend(semicircles(p.lat_deg));
            d.extend(semicircles(p.lon_deg));
            // Altitude: (m + 500) · 5.
            d.extend((((p.elevation_m + 500.0) * 5.0).round().clamp(0.0, 65_534.0) as u16).to_le_bytes());
            d.extend(((p.distance_m * 100.0).round() as u32).to_le_bytes());
        });
    }
    file.define(
        5,
        MESG_COURSE_POINT,
        &[
            (254, 2, Base::Uint16),
            (1, 4, Base::Uint32),
            (2, 4, Base::Sint32),
            (3, 4, Base::Sint32),
            (4, 4, Base::Uint32),
            (5, 1, Base::Enum),
            (6, NAME_BYTES, Base::String),
        ],
    );
    for (index, s) in steps.iter().enumerate().take(usize::from(u16::MAX)) {
        let p = at(route, s.announce_at_m);
        file.data(5, |d| {
            d.extend((index as u16).to_le_bytes());
            d.extend(timestamp(p.distance_m).to_le_bytes());
            d.extend(semicircles(p.lat_deg));
            d.extend(semicircles(p.lon_deg));
            d.extend(((p.distance_m * 100.0).round() as u32).to_le_bytes());
            d.push(COURSE_POINT_GENERIC);
            string(d, &format!("P{:.0}", s.target_w), NAME_BYTES);
        });
    }
    event(&mut file, timestamp(last.distance_m), EVENT_TYPE_STOP_DISABLE_ALL);
    file.finish()
}

/// The records of a FIT file being written.
#[derive(Default)]
struct Records {
    bytes: Vec<u8>,
}

impl Records {
    /// A definition message for local type `local`: little-endian fields of `global`.
    fn define(&mut self, local: u8, global: u16, fields: &[FieldDef]) {
        self.bytes.push(0x40 | local);
        self.bytes.extend([0, 0]);
        self.bytes.extend(global.to_le_bytes());
        self.bytes.push(fields.len() as u8);
        for &(number, size, base) in fields {
            self.bytes.extend([number, size, base as u8]);
        }
    }

    /// A data message of local type `local`, its fields written by `fields`.
    fn data(&mut self, local: u8, fields: impl FnOnce(&mut Vec<u8>)) {
        self.bytes.push(local);
        fields(&mut self.bytes);
    }

    /// Header, records and the file's CRC.
    fn finish(self) -> Vec<u8> {
        let mut out = vec![14, PROTOCOL_VERSION];
        out.extend(PROFILE_VERSION.to_le_bytes());
        out.extend((self.bytes.len() as u32).to_le_bytes());
        out.extend(b".FIT");
        let header_crc = crc(&out);
        out.extend(header_crc.to_le_bytes());
        out.extend(self.bytes);
        let file_crc = crc(&out);
        out.extend(file_crc.to_le_bytes());
        out
    }
}

/// `text` in a string field of `size` bytes: UTF-8 cut at a character
/// boundary to leave room for the NUL, zero-padded.
fn string(out: &mut Vec<u8>, text: &str, size: u8) {
    let size = usize::from(size);
    let mut end = text.len().min(size - 1);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    out.extend(&text.as_bytes()[..end]);
    out.resize(out.len() + size - end, 0);
}

/// The FIT protocol's CRC-16 of `bytes` (a nibble at a time).
fn crc(bytes: &[u8]) -> u16 {
    const TABLE: [u16; 16] =
        [0x0000, 0xCC01, 0xD801, 0x1400, 0xF001, 0x3C00, 0x2800, 0xE401, 0xA001, 0x6C00, 0x7800, 0xB401, 0x5000, 0x9C01, 0x8801, 0x4400];
    bytes.iter().fold(0, |mut crc, &byte| {
        for nibble in [byte & 0x0F, byte >> 4] {
            let t = TABLE[usize::from(crc & 0x0F)];
            crc = ((crc >> 4) & 0x0FFF) ^ t ^ TABLE[usize::from(nibble)];
        }
        crc
    })
}

#[cfg(test)]
mod tests {
    use super::super::tests::timeline;
    use super::*;

    /// The CRC of a file with its CRC appended is 0 (the protocol's check).
    #[test]
    fn a_file_checks_out_against_its_own_crc() {
        let t = timeline();
        let file = write(&t.steps(), "TT");
        assert_eq!(crc(&file), 0);
        assert_eq!(crc(&file[..14]), 0);
        assert_eq!(&file[8..12], b".FIT");
    }

    /// Decoded by an independent reader (fitparser): a workout file with
    /// one step per cue, each by its cue's distance with the cue's target ± 5 W in watts.
    #[test]
    fn fitparser_reads_the_workout() {
        let t = timeline();
        let file = write(&t.steps(), "Plan ✓ with a long name");
        let records = fitparser::from_bytes(&file).expect("a valid FIT file");
        let field = |r: &fitparser::FitDataRecord, name: &str| {
            r.fields().iter().find(|f| f.name() == name).map(|f| f.value().clone()).unwrap_or_else(|| panic!("no {name}"))
        };
        use fitparser::Value::{Float64, SInt64, String as Text, UInt16};
        use fitparser::profile::MesgNum;
        assert_eq!(records.iter().map(|r| r.kind()).collect::<Vec<_>>()[..2], [MesgNum::FileId, MesgNum::Workout]);
        assert_eq!(field(&records[0], "type"), Text("workout".into()));
        assert_eq!(field(&records[1], "sport"), Text("cycling".into()));
        assert_eq!(field(&records[1], "num_valid_steps"), UInt16(3));
        assert_eq!(field(&records[1], "wkt_name"), Text("Plan ✓ with a".into()), "cut at a character within 15 bytes");
        let steps: Vec<_> = records.iter().filter(|r| r.kind() == MesgNum::WorkoutStep).collect();
        assert_eq!(steps.len(), t.cues.len());
        for (k, (step, cue)) in steps.iter().zip(&t.cues).enumerate() {
            assert_eq!(field(step, "message_index"), SInt64(k as i64));
            assert_eq!(field(step, "duration_type"), Text("distance".into()));
            assert_eq!(field(step, "duration_distance"), Float64(cue.end_m - cue.start_m));
            assert_eq!(field(step, "target_type"), Text("power".into()));
            let watts = |w: f64| SInt64(1000 + w as i64);
            assert_eq!(field(step, "custom_target_power_low"), watts(cue.target_w - 5.0));
            assert_eq!(field(step, "custom_target_power_high"), watts(cue.target_w + 5.0));
            assert_eq!(field(step, "notes"), Text(cue.text.clone()));
        }
    }

    /// The course file decoded by fitparser: a course with the route's
    /// records (positions, distances, times running forward) and a course
    /// point named by its target where each cue is announced.
    #[test]
    fn fitparser_reads_the_course() {
        let t = timeline();
        let route: Vec<RoutePoint> = (0..=12)
            .map(|k| {
                let d = 500.0 * k as f64;
                RoutePoint { distance_m: d, lat_deg: 45.0 + d / 111_195.0, lon_deg: 13.0, elevation_m: 12.0 }
            })
            .collect();
        let file = write_course(&t.steps(), &route, &t.intervals, t.predicted_time_s, "TT");
        let records = fitparser::from_bytes(&file).expect("a valid FIT file");
        use fitparser::Value::{Float64, String as Text};
        use fitparser::profile::MesgNum;
        let field = |r: &fitparser::FitDataRecord, name: &str| r.fields().iter().find(|f| f.name() == name).map(|f| f.value().clone());
        let of = |kind: MesgNum| records.iter().filter(move |r| r.kind() == kind);
        assert_eq!(field(of(MesgNum::FileId).next().unwrap(), "type"), Some(Text("course".into())));
        assert_eq!(field(of(MesgNum::Course).next().unwrap(), "name"), Some(Text("TT".into())));
        let lap = of(MesgNum::Lap).next().unwrap();
        assert_eq!(field(lap, "total_distance"), Some(Float64(6000.0)));
        assert_eq!(field(lap, "total_timer_time"), Some(Float64(600.0)));
        let events: Vec<_> = of(MesgNum::Event).map(|e| field(e, "event_type")).collect();
        assert_eq!(events, [Some(Text("start".into())), Some(Text("stop_disable_all".into()))]);
        let distances: Vec<f64> = of(MesgNum::Record)
            .map(|r| match field(r, "distance") {
                Some(Float64(d)) => d,
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(distances.len(), 13);
        assert!(distances.windows(2).all(|w| w[1] > w[0]));
        // The 16-bit altitude, which readers expand to the enhanced one.
        let first = of(MesgNum::Record).next().unwrap();
        let altitude = field(first, "altitude").or_else(|| field(first, "enhanced_altitude"));
        assert_eq!(altitude, Some(Float64(12.0)), "{:?}", first.fields().iter().map(|f| f.name()).collect::<Vec<_>>());
        let points: Vec<_> = of(MesgNum::CoursePoint).collect();
        assert_eq!(points.len(), 3);
        for (p, cue) in points.iter().zip(&t.cues) {
            assert_eq!(field(p, "name"), Some(Text(format!("P{}", cue.target_w))));
            let Some(Float64(d)) = field(p, "distance") else { panic!("a distance") };
            assert!((d - cue.announce_at_m).abs() < 0.01);
            let Some(fitparser::Value::SInt32(lat)) = field(p, "position_lat") else { panic!("a latitude") };
            assert!(((f64::from(lat) * DEG_PER_SEMICIRCLE - 45.0) * 111_195.0 - cue.announce_at_m).abs() < 0.05);
        }
    }
}
