//! ERG and MRC trainer workouts (the format TrainerRoad, GoldenCheetah,
//! PerfPRO and others read): a header, then (minutes, power) vertices — each
//! step a pair at its start and end, so a change of power is two vertices
//! at the same time. ERG gives watts, MRC per cent of FTP.

use super::Step;
use std::fmt::Write;

/// What the power column holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Units {
    Watts,
    PercentOfFtp,
}

/// The workout file for `steps`.
pub(super) fn write(steps: &[Step<'_>], name: &str, units: Units, ftp_w: Option<f64>) -> String {
    let (column, extension) = match units {
        Units::Watts => ("WATTS", "erg"),
        Units::PercentOfFtp => ("PERCENT", "mrc"),
    };
    let name = one_line(name);
    let mut out = String::from("[COURSE HEADER]\nVERSION = 2\nUNITS = ENGLISH\n");
    let _ = writeln!(out, "DESCRIPTION = {name} (velopace)");
    let _ = writeln!(out, "FILE NAME = {name}.{extension}");
    if let Some(ftp) = ftp_w {
        let _ = writeln!(out, "FTP = {ftp:.0}");
    }
    let _ = writeln!(out, "MINUTES {column}\n[END COURSE HEADER]\n[COURSE DATA]");
    for s in steps {
        let value = match (units, ftp_w) {
            (Units::PercentOfFtp, Some(ftp)) => 100.0 * s.target_w / ftp,
            _ => s.target_w,
        };
        for t in [s.start_s, s.end_s] {
            let _ = writeln!(out, "{:.5}\t{value:.2}", t / 60.0);
        }
    }
    out.push_str("[END COURSE DATA]\n");
    out
}

/// `text` on one line (the header is line-based).
fn one_line(text: &str) -> String {
    text.chars().map(|c| if c.is_control() { ' ' } else { c }).collect()
}

#[cfg(test)]
mod tests {
    use super::super::tests::timeline;
    use super::*;

    /// The vertices as a reader takes them: (minutes, value) pairs between
    /// the data markers, and the header's column names.
    fn read(text: &str) -> (String, Vec<(f64, f64)>) {
        let header = text.lines().find(|l| l.starts_with("MINUTES ")).expect("a columns line").to_owned();
        let data = text.split("[COURSE DATA]").nth(1).expect("data").split("[END COURSE DATA]").next().expect("end");
        let points = data
            .lines()
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                let mut f = l.split_whitespace().map(|x| x.parse::<f64>().expect("a number"));
                (f.next().expect("minutes"), f.next().expect("value"))
            })
            .collect();
        (header, points)
    }

    /// The ERG's work (the area under its vertices) is the cues' work, its
    /// last vertex the plan's finish, and MRC is the same at 100/FTP.
    #[test]
    fn the_workout_has_the_plans_work_and_time() {
        let t = timeline();
        let steps = t.steps();
        let work_j: f64 = steps.iter().map(|s| s.target_w * (s.end_s - s.start_s)).sum();
        let (columns, points) = read(&write(&steps, "p1", Units::Watts, None));
        assert_eq!(columns, "MINUTES WATTS");
        let area: f64 = points.windows(2).map(|w| 60.0 * (w[1].0 - w[0].0) * 0.5 * (w[0].1 + w[1].1)).sum();
        assert!((area - work_j).abs() < 1e-6 * work_j, "{area} vs {work_j}");
        assert!((points.last().unwrap().0 * 60.0 - 600.0).abs() < 1e-2);
        assert!(points.windows(2).all(|w| w[1].0 >= w[0].0), "time runs forward");
        let (columns, percent) = read(&write(&steps, "p1", Units::PercentOfFtp, Some(250.0)));
        assert_eq!(columns, "MINUTES PERCENT");
        for (w, p) in points.iter().zip(&percent) {
            assert!((p.1 - 100.0 * w.1 / 250.0).abs() < 0.01 && w.0 == p.0);
        }
    }
}
