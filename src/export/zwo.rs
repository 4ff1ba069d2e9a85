//! Zwift workouts (`.zwo`, XML): one `SteadyState` step per cue, its power a
//! fraction of FTP, the cue's text as a text event at its start. Zwift reads
//! whole seconds: the steps' ends are the plan's times rounded, so that the
//! durations add up to the plan's finish.

use super::Step;
use super::xml::escaped;
use std::fmt::Write;

/// The workout file for `steps` at `ftp_w`.
pub(super) fn write(steps: &[Step<'_>], name: &str, ftp_w: f64) -> String {
    let mut out = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<workout_file>\n");
    let _ = writeln!(out, "  <author>velopace</author>\n  <name>{}</name>", escaped(name));
    let _ = writeln!(out, "  <description>{} (velopace), at FTP {ftp_w:.0} W</description>", escaped(name));
    out.push_str("  <sportType>bike</sportType>\n  <tags/>\n  <workout>\n");
    for s in steps {
        let duration_s = s.end_s.round() - s.start_s.round();
        if duration_s < 1.0 {
            continue;
        }
        let _ = writeln!(out, "    <SteadyState Duration=\"{duration_s:.0}\" Power=\"{:.4}\">", s.target_w / ftp_w);
        let _ = writeln!(out, "      <textevent timeoffset=\"0\" message=\"{}\"/>", escaped(s.text));
        out.push_str("    </SteadyState>\n");
    }
    out.push_str("  </workout>\n</workout_file>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::super::tests::timeline;
    use super::*;

    /// Parsed as XML: one step per cue with the cue's power over FTP and its
    /// text, the durations adding up to the plan's finish.
    #[test]
    fn the_workout_parses_with_the_plans_steps() {
        let t = timeline();
        let text = write(&t.steps(), "plan <1>", 250.0);
        let doc = roxmltree::Document::parse(&text).expect("well-formed XML");
        let root = doc.root_element();
        assert_eq!(root.tag_name().name(), "workout_file");
        let workout = root.children().find(|n| n.has_tag_name("workout")).expect("workout");
        let steps: Vec<_> = workout.children().filter(|n| n.has_tag_name("SteadyState")).collect();
        assert_eq!(steps.len(), 3);
        let total: f64 = steps.iter().map(|s| s.attribute("Duration").unwrap().parse::<f64>().unwrap()).sum();
        assert_eq!(total, 600.0);
        for (s, cue) in steps.iter().zip(&t.cues) {
            let power: f64 = s.attribute("Power").unwrap().parse().unwrap();
            assert!((power * 250.0 - cue.target_w).abs() < 0.05);
            let message = s.children().find(|n| n.has_tag_name("textevent")).unwrap().attribute("message").unwrap();
            assert_eq!(message, cue.text);
        }
    }
}
