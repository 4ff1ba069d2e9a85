//! `velopace plan` against an independent implementation of docs/model.md
//! (tools/reference/reference_model.py): within 0.05 % in finishing time on
//! courses with hills, wind, corners, standing starts and weather.

use std::path::Path;

fn plan_time(path: &Path) -> f64 {
    let text = std::fs::read_to_string(path).unwrap();
    let problem = velopace::request::parse(&text).unwrap().into_problem(&|_| Err("no files".into())).unwrap();
    velopace::strategy::plan(&problem).unwrap().predicted_time_s
}

#[test]
fn finishing_times_agree_with_the_independent_model_to_five_hundredths_of_a_percent() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let table = std::fs::read_to_string(dir.join("reference-times.txt")).unwrap();
    let mut checked = 0;
    for line in table.lines().filter(|l| !l.starts_with('#') && !l.trim().is_empty()) {
        let (name, expected) = line.split_once(' ').unwrap();
        let expected: f64 = expected.trim().parse().unwrap();
        let ours = plan_time(&dir.join("reference").join(name));
        let rel = (ours - expected).abs() / expected;
        assert!(rel < 5e-4, "{name}: {ours} s vs reference {expected} s ({:.4} %)", rel * 100.0);
        checked += 1;
    }
    assert_eq!(checked, 6);
}
