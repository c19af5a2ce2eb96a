//! `pwa identify --modes auto[:MAX]` and `pwa path` on the 3-mode PWARX and the 2-mode
//! state-space fixtures, and their bad inputs.

mod common;

use std::process::Output;

use common::{fixture, pwa};

fn scratch(test: &str) -> std::path::PathBuf {
    common::scratch(&format!("path-{test}"))
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The PWARX fixture's arguments (3 modes, 3 trials of 100).
fn arx_args<'a>(data: &'a str, out: &'a str, trials: bool) -> Vec<&'a str> {
    let mut a = vec![
        "--data",
        data,
        "--inputs",
        "u",
        "--outputs",
        "y",
        "--na",
        "1",
        "--nb",
        "0",
        "--nk",
        "1",
        "-o",
        out,
    ];
    if trials {
        a.extend(["--trial-column", "trial"]);
    }
    a
}

#[test]
fn identify_auto_chooses_three_on_the_three_mode_fixture() {
    let dir = scratch("auto3");
    let data = fixture("pwarx", "pwarx_1d.csv");
    let (model, report) = (dir.join("model.json"), dir.join("report.json"));
    let mut args = vec!["identify"];
    args.extend(arx_args(
        data.to_str().unwrap(),
        model.to_str().unwrap(),
        true,
    ));
    args.extend(["--modes", "auto:4", "--report", report.to_str().unwrap()]);
    let out = pwa(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stderr(&out).contains("chose s = 3"), "{}", stderr(&out));
    let m = pwa_core::PwaModel::load_json(&model).unwrap();
    assert_eq!(m.n_modes(), 3);
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["modes_path"]["chosen"], 3);
    assert_eq!(r["modes_path"]["rule"], "one-standard-error");
    assert_eq!(r["modes_path"]["points"].as_array().unwrap().len(), 4);
    assert_eq!(r["report"]["Arx"]["counts"].as_array().unwrap().len(), 3);
}

#[test]
fn path_table_on_the_two_mode_state_space_fixture() {
    let dir = scratch("ss2");
    let table = dir.join("path.json");
    let plot = dir.join("path.png");
    let _ = std::fs::remove_file(&plot);
    let out = ss_path(&table, "3", &["--plot", plot.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&table).unwrap()).unwrap();
    assert_eq!(t["chosen"], 2, "{t:#}");
    let points = t["points"].as_array().unwrap();
    assert_eq!(points.len(), 3);
    let mut last = f64::INFINITY;
    for p in points {
        let (cost, bound) = (p["cost"].as_f64().unwrap(), p["bound"].as_f64().unwrap());
        assert!(bound <= cost && cost <= last, "{p:#}");
        last = cost;
        assert!(p["validation_error"].as_f64().is_some());
        assert!(p["criterion"].as_f64().is_some());
    }
    // s = 1 is reached for the largest prices: the range's upper end is unbounded (null).
    assert!(points[0]["lambda_range"][1].is_null());
    // No model written by `pwa path`: the table is the only output besides the plot.
    assert!(pwa_core::PwaModel::load_json(&table).is_err());
    // The plot is a PNG of 1200 x 500 pixels (signature and IHDR chunk), and no temporary
    // file is left beside it.
    let png = std::fs::read(&plot).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(&png[12..16], b"IHDR");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    assert_eq!((be(&png[16..20]), be(&png[20..24])), (1200, 500));
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn bad_plot_paths_are_refused_before_any_work() {
    let dir = scratch("badplot");
    let data = fixture("pwarx", "pwarx_1d.csv");
    let table = dir.join("path.json");
    let (d, t) = (data.to_str().unwrap(), table.to_str().unwrap());
    let before = std::fs::read(&data).unwrap();
    let txt = dir.join("plot.txt");
    // A link to the data file, named *.png, and an -o named *.png given as the plot too.
    let link = dir.join("data.png");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(&data, &link).unwrap();
    let table_png = dir.join("table.png");
    for (plot, table, needle) in [
        (link.to_str().unwrap(), t, "is the file given with --data"),
        (
            table_png.to_str().unwrap(),
            table_png.to_str().unwrap(),
            "is also given with -o",
        ),
        (txt.to_str().unwrap(), t, "the plot is a PNG file"),
    ] {
        let table = std::path::Path::new(table);
        let _ = std::fs::remove_file(table);
        let mut args = vec!["path", "--plot", plot];
        args.extend(arx_args(d, table.to_str().unwrap(), true));
        args.extend(["--modes", "3"]);
        let out = pwa(&args);
        assert_eq!(out.status.code(), Some(2), "{plot}: {}", stderr(&out));
        assert!(stderr(&out).contains(needle), "{plot}: {}", stderr(&out));
        assert!(!table.exists(), "{plot}: no table written on an error");
    }
    assert_eq!(
        std::fs::read(&data).unwrap(),
        before,
        "the data file is intact"
    );
}

#[test]
fn bad_modes_are_named() {
    let dir = scratch("bad");
    let data = fixture("pwarx", "pwarx_1d.csv");
    let model = dir.join("model.json");
    let (d, m) = (data.to_str().unwrap(), model.to_str().unwrap());
    for (modes, needle) in [
        ("auto:0", "MAX of auto:MAX must be at least 1, got 0"),
        ("auto:x", "MAX of auto:MAX must be a whole number"),
        ("two", "the number of modes must be a whole number"),
        ("automatic", "expected `auto` or `auto:MAX`"),
    ] {
        let mut args = vec!["identify"];
        args.extend(arx_args(d, m, true));
        args.extend(["--modes", modes]);
        let out = pwa(&args);
        assert_eq!(out.status.code(), Some(2), "{modes}: {}", stderr(&out));
        assert!(stderr(&out).contains(needle), "{modes}: {}", stderr(&out));
    }
    // MAX above the number of candidates (3 random centres).
    let mut args = vec!["identify"];
    args.extend(arx_args(d, m, true));
    args.extend(["--candidates", "3", "--modes", "auto:5"]);
    let out = pwa(&args);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(err.starts_with("pwa: error: --modes auto:MAX"), "{err}");
    assert!(
        err.contains("5 modes asked for, but there are only 3 candidates"),
        "{err}"
    );
    assert!(!model.exists(), "no model written on an error");
}

#[test]
fn one_trial_falls_back_to_the_criterion_with_a_warning() {
    let dir = scratch("one");
    let data = fixture("pwarx", "pwarx_1d.csv");
    let model = dir.join("model.json");
    let mut args = vec!["identify"];
    // No --trial-column: the file is one trial.
    args.extend(arx_args(
        data.to_str().unwrap(),
        model.to_str().unwrap(),
        false,
    ));
    args.extend(["--modes", "auto:3"]);
    let out = pwa(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(err.contains("pwa: warning: one trial"), "{err}");
    assert!(err.contains("least BIC: one trial"), "{err}");
    assert!(pwa_core::PwaModel::load_json(&model).is_ok());
}

#[test]
fn na_auto_chooses_the_fixture_regressor_orders() {
    let dir = scratch("na-auto");
    let data = fixture("pwarx", "pwarx_1d.csv");
    let (model, report) = (dir.join("model.json"), dir.join("report.json"));
    let mut args = vec!["identify", "--report", report.to_str().unwrap()];
    let a = arx_args(data.to_str().unwrap(), model.to_str().unwrap(), true);
    // The fixture's own orders are na = 1, nb = 0: replace them by auto.
    let a: Vec<&str> = a
        .chunks(2)
        .flat_map(|kv| match kv[0] {
            "--na" => vec!["--na", "auto:2"],
            "--nb" => vec!["--nb", "auto:1"],
            _ => kv.to_vec(),
        })
        .collect();
    args.extend(a);
    args.extend(["--modes", "3"]);
    let out = pwa(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(err.contains("chose na = 1, nb = 0 at s = 3"), "{err}");
    let pwa_core::PwaModel::Arx(m) = pwa_core::PwaModel::load_json(&model).unwrap() else {
        panic!("a PWARX model")
    };
    assert_eq!((m.spec.na, m.spec.nb, m.spec.nk), (1, 0, 1));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let points = r["order_path"]["points"].as_array().unwrap();
    assert_eq!(points.len(), 6, "na 0..=2 x nb 0..=1");
    assert_eq!(
        r["order_path"]["chosen"]["arx"]["na"], 1,
        "{:#}",
        r["order_path"]
    );
}

#[test]
fn bad_order_arguments_are_named() {
    let dir = scratch("bad-order");
    let data = fixture("pwarx", "pwarx_1d.csv");
    let model = dir.join("model.json");
    let (d, m) = (data.to_str().unwrap(), model.to_str().unwrap());
    let base = [
        "identify",
        "--data",
        d,
        "--inputs",
        "u",
        "--outputs",
        "y",
        "-o",
        m,
    ];
    for (extra, needle) in [
        (
            &["--na", "auto", "--modes", "auto"][..],
            "choose one at a time",
        ),
        (
            &["--na", "autox", "--modes", "2"][..],
            "expected `auto` or `auto:MAX`",
        ),
        (
            &["--form", "ss", "--order", "auto:0", "--modes", "2"][..],
            "no order to try",
        ),
    ] {
        let _ = std::fs::remove_file(&model);
        let mut args = base.to_vec();
        args.extend(extra);
        let out = pwa(&args);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(needle), "{extra:?}: {}", stderr(&out));
        assert!(!model.exists());
    }
}

/// `pwa path` on the 2-mode state-space fixture with `--modes MODES`, plus `extra`.
fn ss_path(table: &std::path::Path, modes: &str, extra: &[&str]) -> Output {
    ss_run("path", table, modes, extra)
}

/// `pwa COMMAND` on the 2-mode state-space fixture with `--modes MODES`, plus `extra`.
fn ss_run(command: &str, out: &std::path::Path, modes: &str, extra: &[&str]) -> Output {
    let data = fixture("ss", "two_mode.csv");
    let mut a = vec![
        command,
        "--data",
        data.to_str().unwrap(),
        "--inputs",
        "u",
        "--outputs",
        "y1,y2",
        "--trial-column",
        "trial",
        "--form",
        "ss",
        "--order",
        "2",
        "--segment",
        "15",
        "--stride",
        "3",
        "--modes",
        modes,
        "-o",
        out.to_str().unwrap(),
    ];
    a.extend_from_slice(extra);
    pwa(&a)
}

/// The number of intervals each point of a written path left out of its held-out error.
fn left_out(table: &std::path::Path) -> Vec<u64> {
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(table).unwrap()).unwrap();
    t["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["switch_intervals"].as_u64().unwrap())
        .collect()
}

#[test]
fn switch_intervals_reach_the_held_out_error() {
    let dir = scratch("switches");
    // The fixture's partition is on [x; u]: by default (auto) every interval is scored.
    let table = dir.join("auto.json");
    let out = ss_path(&table, "2", &[]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(left_out(&table), vec![0, 0]);
    // exclude leaves out, at s = 2, the intervals whose end states lie in different regions
    // (the fixture switches about 20 times per trial); at s = 1 there is one region.
    let table = dir.join("exclude.json");
    let out = ss_path(&table, "2", &["--switch-intervals", "exclude"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let n = left_out(&table);
    assert_eq!(n[0], 0);
    assert!(n[1] > 0, "{n:?}");
    // Without a path there is no held-out error to choose for.
    let model = dir.join("model.json");
    let out = ss_run("identify", &model, "2", &["--switch-intervals", "include"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("--switch-intervals"),
        "{}",
        stderr(&out)
    );
    assert!(!model.exists());
    // A bad value is named by the parser.
    let out = ss_path(
        &dir.join("bad.json"),
        "2",
        &["--switch-intervals", "sometimes"],
    );
    assert!(!out.status.success());
    assert!(stderr(&out).contains("sometimes"), "{}", stderr(&out));
}

#[test]
fn validation_loss_reaches_the_path() {
    let dir = scratch("loss");
    let data = fixture("pwarx", "pwarx_1d.csv");
    let (model, report) = (dir.join("model.json"), dir.join("report.json"));
    let run = |extra: &[&str]| {
        let mut args = vec!["identify"];
        args.extend(arx_args(
            data.to_str().unwrap(),
            model.to_str().unwrap(),
            true,
        ));
        args.extend(extra);
        pwa(&args)
    };
    let out = run(&[
        "--modes",
        "auto:4",
        "--validation-loss",
        "median-capped:20",
        "--report",
        report.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stderr(&out).contains("chose s = 3"), "{}", stderr(&out));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(
        r["modes_path"]["config"]["validation_loss"]["median-capped"],
        20.0
    );
    // The PWARX default tolerance is recorded; --se-tolerance overrides it.
    assert_eq!(r["modes_path"]["config"]["tolerance"], "difference-se");
    let out = run(&[
        "--modes",
        "auto:4",
        "--se-tolerance",
        "best-se",
        "--report",
        report.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["modes_path"]["config"]["tolerance"], "best-se");
    let out = run(&["--modes", "auto:4", "--se-tolerance", "widest"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("widest"), "{}", stderr(&out));
    // A bad factor is named by the parser; without --modes auto there is no held-out error.
    let out = run(&["--modes", "auto:4", "--validation-loss", "median-capped:0"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("factor"), "{}", stderr(&out));
    std::fs::remove_file(&model).unwrap();
    let out = run(&["--modes", "3", "--validation-loss", "mean"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("--validation-loss"),
        "{}",
        stderr(&out)
    );
    assert!(!model.exists());
    let out = run(&["--modes", "3", "--se-tolerance", "best-se"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("--se-tolerance"), "{}", stderr(&out));
    assert!(!model.exists());
}
