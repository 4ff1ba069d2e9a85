//! Timestamps of recorded rides as UTC seconds since 1970: RFC 3339 text
//! (GPX, TCX; any offset, normalised to UTC) and FIT's own epoch.

/// Seconds from 1970-01-01T00:00:00Z to FIT's epoch, 1989-12-31T00:00:00Z.
pub(crate) const FIT_EPOCH_UNIX_S: f64 = 631_065_600.0;

/// Days from 1970-01-01 to the civil date (proleptic Gregorian).
fn days_from_civil(year: i64, month: i64, day: i64) -> i64 {
    let y = if month <= 2 { year - 1 } else { year };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (month + 9) % 12;
    let doy = (153 * mp + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// `YYYY-MM-DDTHH:MM:SS[.fraction](Z|±HH:MM)` as UTC seconds since 1970; a
/// time without an offset is taken as UTC (as GPX requires).
pub(crate) fn parse_rfc3339(text: &str) -> Option<f64> {
    let text = text.trim();
    let b = text.as_bytes();
    if b.len() < 19 || b[4] != b'-' || b[7] != b'-' || !matches!(b[10], b'T' | b't' | b' ') || b[13] != b':' || b[16] != b':' {
        return None;
    }
    let int = |range: std::ops::Range<usize>| -> Option<i64> {
        let s = text.get(range)?;
        s.bytes().all(|c| c.is_ascii_digit()).then(|| s.parse().ok())?
    };
    let (year, month, day) = (int(0..4)?, int(5..7)?, int(8..10)?);
    let (hour, minute, second) = (int(11..13)?, int(14..16)?, int(17..19)?);
    if !(1..=12).contains(&month) || !(1..=31).contains(&day) || hour > 23 || minute > 59 || second > 60 {
        return None;
    }
    let mut rest = &text[19..];
    let mut fraction = 0.0;
    if let Some(after) = rest.strip_prefix('.') {
        let digits = after.bytes().take_while(u8::is_ascii_digit).count();
        if digits == 0 {
            return None;
        }
        fraction = format!("0.{}", &after[..digits]).parse().ok()?;
        rest = &after[digits..];
    }
    let offset_s = match rest {
        "" | "Z" | "z" => 0,
        _ => {
            let sign = match rest.as_bytes()[0] {
                b'+' => 1,
                b'-' => -1,
                _ => return None,
            };
            let (h, m) = rest[1..].split_once(':')?;
            let (h, m): (i64, i64) = (h.parse().ok()?, m.parse().ok()?);
            if h > 23 || m > 59 || rest.len() != 6 {
                return None;
            }
            sign * (h * 3600 + m * 60)
        }
    };
    let seconds = days_from_civil(year, month, day) * 86_400 + hour * 3600 + minute * 60 + second - offset_s;
    Some(seconds as f64 + fraction)
}

/// UTC seconds since 1970 as RFC 3339 text with milliseconds.
pub(crate) fn format_utc(unix_s: f64) -> String {
    let millis = (unix_s * 1000.0).round() as i64;
    let (days, ms_of_day) = (millis.div_euclid(86_400_000), millis.rem_euclid(86_400_000));
    // Civil date from days since 1970 (the inverse of `days_from_civil`).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    let (h, m, s, ms) = (ms_of_day / 3_600_000, ms_of_day / 60_000 % 60, ms_of_day / 1000 % 60, ms_of_day % 1000);
    format!("{year:04}-{month:02}-{day:02}T{h:02}:{m:02}:{s:02}.{ms:03}Z")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_with_offsets_are_utc() {
        assert_eq!(parse_rfc3339("1970-01-01T00:00:00Z"), Some(0.0));
        assert_eq!(parse_rfc3339("2019-04-18T14:12:19.000Z"), Some(1_555_596_739.0));
        assert_eq!(parse_rfc3339("2019-04-18T16:12:19+02:00"), Some(1_555_596_739.0));
        assert_eq!(parse_rfc3339("2019-04-18T09:12:19.5-05:00"), Some(1_555_596_739.5));
        assert_eq!(parse_rfc3339("2000-03-01T00:00:00"), Some(951_868_800.0));
        for bad in ["", "2019-04-18", "2019-13-01T00:00:00Z", "2019-04-18T25:00:00Z", "2019-04-18T10:00:00+2", "yyyy-04-18T10:00:00Z"] {
            assert_eq!(parse_rfc3339(bad), None, "{bad:?}");
        }
        assert_eq!(format_utc(FIT_EPOCH_UNIX_S), "1989-12-31T00:00:00.000Z");
        assert_eq!(format_utc(1_555_596_739.25), "2019-04-18T14:12:19.250Z");
        assert_eq!(format_utc(951_782_400.0), "2000-02-29T00:00:00.000Z");
    }
}
