//! Runs `xtask reproduce --quick` (the real binary) twice with one seed and checks the
//! report's structure and invariants, that the figures are PNG files, and that the report
//! is the same both times.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

fn run(out: &Path, seed: u64) -> Value {
    let status = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(["reproduce", "--quick", "--seed", &seed.to_string(), "--out"])
        .arg(out)
        .status()
        .expect("xtask runs");
    assert!(status.success(), "xtask reproduce --quick failed: {status}");
    let text = std::fs::read_to_string(out.join("report.json")).expect("report.json written");
    serde_json::from_str(&text).expect("report.json is JSON")
}

fn num(v: &Value, path: &[&str]) -> f64 {
    let mut cur = v;
    for p in path {
        cur = cur
            .get(p)
            .unwrap_or_else(|| panic!("report.json has no {}", path.join(".")));
    }
    cur.as_f64()
        .unwrap_or_else(|| panic!("{} is not a number: {cur}", path.join(".")))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "hybrid-pwa-reproduce-{name}-{}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn quick_reproduction_is_consistent_and_deterministic() {
    let (a, b) = (tmp("a"), tmp("b"));
    let ra = run(&a, 7);
    // Counts add up.
    let n_obs = num(&ra, &["identification", "n_observations"]);
    let ng = num(&ra, &["identification", "n_ground"]);
    let na = num(&ra, &["identification", "n_aerial"]);
    assert!(n_obs > 0.0 && ng > 0.0 && na > 0.0);
    assert_eq!(ng + na, n_obs);
    assert_eq!(
        num(&ra, &["data", "n_ground"]) + num(&ra, &["data", "n_aerial"]),
        num(&ra, &["data", "n_observations"])
    );
    assert!(n_obs <= num(&ra, &["data", "n_observations"]));
    // Rates are rates.
    for key in ["misclassification", "partition_misclassification"] {
        let m = num(&ra, &["identification", key]);
        assert!((0.0..=1.0).contains(&m), "{key} = {m}");
    }
    let share = num(&ra, &["control", "improved_share_true"]);
    assert!((0.0..=1.0).contains(&share));
    // Segments: used <= found, failures <= used, and something was controlled.
    let (found, used, failed) = (
        num(&ra, &["control", "n_segments"]),
        num(&ra, &["control", "n_used"]),
        num(&ra, &["control", "n_failed"]),
    );
    assert!(used <= found && failed < used && used > 0.0);
    // Optimized on the identified model from the nominal input: never worse there.
    let min_i = num(&ra, &["control", "improvement_identified_mm", "min"]);
    assert!(min_i >= 0.0, "identified-model improvement {min_i} < 0");
    let f = |k| num(&ra, &["control", "improvement_identified_mm", k]);
    assert!(
        f("min") <= f("q1")
            && f("q1") <= f("median")
            && f("median") <= f("q3")
            && f("q3") <= f("max")
    );
    // The paper's column is present.
    assert_eq!(num(&ra, &["paper", "n_segments"]), 213.0);
    // Figures are PNG files; the Markdown report has the table.
    for fig in ["fig2.png", "fig3.png"] {
        let bytes = std::fs::read(a.join(fig)).expect("figure written");
        assert!(
            bytes.len() > 1000 && bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
            "{fig} is not a PNG"
        );
    }
    // The data, as `pwa identify` reads them: one row per sample with its true mode.
    let csv = std::fs::read_to_string(a.join("hopper_data.csv")).expect("data written");
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("trial,t,u,h,hdot,mode"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().expect("a number")).collect())
        .collect();
    assert!(rows.len() as f64 >= num(&ra, &["data", "n_observations"]));
    assert!(
        rows.iter()
            .all(|r| r.len() == 6 && (r[5] == 0.0 || r[5] == 1.0))
    );
    let trials = rows.last().map_or(0.0, |r| r[0] + 1.0);
    assert_eq!(trials, num(&ra, &["data", "n_trials"]));
    let md = std::fs::read_to_string(a.join("report.md")).unwrap();
    assert!(md.contains("| quantity | this run | paper |"));
    // Same seed, same report.
    let rb = run(&b, 7);
    assert_eq!(ra, rb, "same seed gave different reports");
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}
