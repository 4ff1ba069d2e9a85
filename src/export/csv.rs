//! The plan's intervals as CSV, one row each, for spreadsheets.

use super::IntervalRow;
use std::fmt::Write;

/// Header and one row per interval.
pub(super) fn intervals(rows: &[IntervalRow]) -> String {
    let mut out = String::from("index,start_m,end_m,power_w,expected_speed_mps,expected_elapsed_s,grade\n");
    for r in rows {
        let _ = writeln!(
            out,
            "{},{:.1},{:.1},{:.1},{:.3},{:.1},{:.5}",
            r.index, r.start_m, r.end_m, r.power_w, r.expected_speed_mps, r.expected_elapsed_s, r.grade
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::tests::timeline;
    use super::*;

    #[test]
    fn one_row_per_interval_under_a_header() {
        let text = intervals(&timeline().intervals);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4);
        assert_eq!(lines[0].split(',').count(), 7);
        assert_eq!(lines[2], "1,1000.0,3000.0,249.0,10.000,100.0,0.01000");
    }
}
