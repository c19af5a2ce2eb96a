//! Issue 15 through the binary: absurd sizes refused with a limit on the option, outputs never
//! overwrite an input and are all-or-nothing, warnings for degenerate results (and `--strict`),
//! messages that name the file, row, column or option.

mod common;

use std::path::{Path, PathBuf};

use common::{fails_with_all, fixture, ok, pwa, scratch};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `pwa identify --form ss` on `data` (columns of the state-space fixture: p = 1, q = 2) with
/// extra arguments (`--modes 2` unless given).
fn identify_ss(data: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "identify",
        "--form",
        "ss",
        "--data",
        s(data),
        "--inputs",
        "u",
        "--outputs",
        "y1,y2",
        "--trial-column",
        "trial",
        "-o",
        s(out),
    ];
    if !extra.contains(&"--modes") {
        args.extend(["--modes", "2"]);
    }
    args.extend(extra);
    pwa(&args)
}

/// `pwa identify` (io form) on `data` with columns u, y and extra arguments.
fn identify_io(data: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "identify",
        "--data",
        s(data),
        "--inputs",
        "u",
        "--outputs",
        "y",
    ];
    args.extend(extra);
    pwa(&args)
}

/// The state-space fixture with cell (row, column) of the file replaced by `value` (row 1 is
/// the header).
fn ss_with_cell(dir: &Path, name: &str, row: usize, col: usize, value: &str) -> PathBuf {
    let text = std::fs::read_to_string(fixture("ss", "two_mode.csv")).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut cells: Vec<&str> = lines[row - 1].split(',').collect();
    cells[col] = value;
    lines[row - 1] = cells.join(",");
    let path = dir.join(name);
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    path
}

#[test]
fn huge_ground_truth_modes_are_refused_naming_the_cell() {
    let dir = scratch("hard-mode");
    let out = dir.join("m.json");
    for value in ["18446744073709551615", "1000000000"] {
        let data = ss_with_cell(&dir, "d.csv", 5, 4, value);
        fails_with_all(
            identify_ss(&data, &out, &["--order", "2", "--mode-column", "mode"]),
            &[
                "d.csv",
                "row 5",
                "column \"mode\"",
                value,
                "0-based mode index",
            ],
        );
        assert!(!out.exists());
    }
}

#[test]
fn state_space_sizes_are_limited_before_any_work() {
    let dir = scratch("hard-ss-sizes");
    let out = dir.join("m.json");
    let data = fixture("ss", "two_mode.csv");
    for w in ["149", "1000", "1000000", "18446744073709551615"] {
        fails_with_all(
            identify_ss(&data, &out, &["--order", "2", "--window", w]),
            &["invalid --window", &format!("w = {w}"), "segment K = 20"],
        );
    }
    // The default window (1 here) fits; a window equal to the segment is allowed.
    // Absurd orders: the segment length they need saturates instead of wrapping around.
    fails_with_all(
        identify_ss(&data, &out, &["--order", "18446744073709551615"]),
        &[
            "invalid --segment",
            "too short for order 18446744073709551615",
        ],
    );
    // More modes than segments (4 trials x (150 - 20 + 1) = 524): refused like the io form.
    fails_with_all(
        identify_ss(&data, &out, &["--order", "2", "--modes", "100000"]),
        &["invalid --modes", "s = 100000", "N = 524"],
    );
    assert!(!out.exists());
}

#[test]
fn a_stride_past_every_trial_gives_one_segment_per_trial() {
    let dir = scratch("hard-stride");
    let out = dir.join("m.json");
    let report = dir.join("r.json");
    let o = identify_ss(
        &fixture("ss", "two_mode.csv"),
        &out,
        &[
            "--order",
            "2",
            "--stride",
            "18446744073709551615",
            "--report",
            s(&report),
        ],
    );
    ok(&o);
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let segments =
        rep["n_candidates"].as_u64().unwrap() + rep["skipped_segments"].as_u64().unwrap();
    assert_eq!(segments, 4);
}

#[test]
fn outputs_never_name_an_input_or_each_other() {
    let dir = scratch("hard-same");
    let data = dir.join("d.csv");
    let text = std::fs::read_to_string(fixture("pwarx", "pwarx_1d.csv")).unwrap();
    std::fs::write(&data, &text).unwrap();
    let link = dir.join("link.csv");
    let _ = std::fs::remove_file(&link);
    #[cfg(unix)]
    std::os::unix::fs::symlink(&data, &link).unwrap();
    #[cfg(not(unix))]
    std::fs::copy(&data, &link).unwrap();
    let model = dir.join("m.json");
    let cols = ["--trial-column", "trial", "--nk", "1", "--modes", "2"];
    // A model to apply.
    let mut args = cols.to_vec();
    args.extend(["-o", s(&model)]);
    ok(&identify_io(&data, &args));
    let model_text = std::fs::read_to_string(&model).unwrap();
    let other = dir.join("other.json");
    for flag in ["--report", "--assignment"] {
        let mut args = cols.to_vec();
        args.extend(["-o", s(&other), flag, s(&link)]);
        fails_with_all(
            identify_io(&data, &args),
            &[flag, "link.csv", "--data", "refusing to overwrite an input"],
        );
        let mut args = cols.to_vec();
        args.extend(["-o", s(&other), flag, s(&other)]);
        fails_with_all(identify_io(&data, &args), &[flag, "also given with -o"]);
    }
    for cmd in ["predict", "classify"] {
        for (out, input) in [(&model, "--model"), (&link, "--data"), (&data, "--data")] {
            fails_with_all(
                pwa(&[cmd, "--model", s(&model), "--data", s(&data), "-o", s(out)]),
                &["-o", input, "refusing to overwrite an input"],
            );
        }
    }
    assert_eq!(std::fs::read_to_string(&data).unwrap(), text);
    assert_eq!(std::fs::read_to_string(&model).unwrap(), model_text);
    assert!(!other.exists());
}

#[test]
fn an_unwritable_output_is_found_before_the_work_and_nothing_is_written() {
    let dir = scratch("hard-unwritable");
    let model = dir.join("m.json");
    let _ = std::fs::remove_file(&model);
    let data = fixture("pwarx", "pwarx_1d.csv");
    // A file cannot be a directory (also for root, who may write anywhere else).
    let blocker = dir.join("file");
    std::fs::write(&blocker, "x").unwrap();
    let bad = blocker.join("r.json");
    for flag in ["--report", "--assignment"] {
        let o = identify_io(
            &data,
            &[
                "--trial-column",
                "trial",
                "--modes",
                "2",
                "-o",
                s(&model),
                flag,
                s(&bad),
            ],
        );
        // The summary line of a finished identification is not printed: no work was done.
        fails_with_all(o, &[flag, "cannot be written"]);
        assert!(
            !model.exists(),
            "the model is not written when {flag} fails"
        );
    }
    for cmd in ["predict", "classify"] {
        fails_with_all(
            pwa(&[
                cmd,
                "--model",
                "no-such-model.json",
                "--data",
                s(&data),
                "-o",
                s(&bad),
            ]),
            &["-o", "cannot be written"],
        );
    }
    // No temporary file is left behind by a successful run either.
    ok(&identify_io(
        &data,
        &[
            "--trial-column",
            "trial",
            "--nk",
            "1",
            "--modes",
            "2",
            "-o",
            s(&model),
        ],
    ));
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.ends_with(".tmp")), "{names:?}");
}

/// A one-mode PWARX model y(t) = 1e10 y(t-1) (na = 1, nb = 0, nk = 0, one input u) and data of
/// 60 samples with y = 1: its free run overflows.
fn diverging(dir: &Path) -> (PathBuf, PathBuf) {
    use ndarray::array;
    use pwa_core::{ArxSubmodel, Partition, PwaModel, PwarxModel, RegressorSpec};
    let sub = ArxSubmodel::new(array![[1e10], [0.0], [0.0]]).unwrap();
    let m = PwarxModel::new(
        RegressorSpec::new(1, 0, 0),
        1,
        1,
        vec![sub],
        Partition::single(2),
    )
    .unwrap();
    let model = dir.join("div.json");
    PwaModel::Arx(m).save_json(&model).unwrap();
    let data = dir.join("div.csv");
    let mut csv = String::from("u,y\n");
    for _ in 0..60 {
        csv.push_str("0,1\n");
    }
    std::fs::write(&data, csv).unwrap();
    (model, data)
}

#[test]
fn non_finite_predictions_are_warned_about_and_strict_fails() {
    let dir = scratch("hard-nonfinite");
    let (model, data) = diverging(&dir);
    let out = dir.join("p.csv");
    // The first t with 1e10^t beyond f64::MAX, counted independently.
    let (mut v, mut first) = (1.0f64, 0usize);
    while v.is_finite() {
        v *= 1e10;
        first += 1;
    }
    let args = [
        "predict",
        "--model",
        s(&model),
        "--data",
        s(&data),
        "--inputs",
        "u",
        "--outputs",
        "y",
        "--simulate",
        "-o",
        s(&out),
    ];
    let o = pwa(&args);
    ok(&o);
    let err = String::from_utf8_lossy(&o.stderr);
    // Rows t = 1 .. 59 are predicted; those from `first` on are infinite (or NaN).
    let bad = 60 - first;
    assert!(
        err.contains(&format!(
            "pwa: warning: {bad} of 59 predicted rows are not finite, the first at trial 0, t = \
             {first}"
        )),
        "{err}"
    );
    let rows = std::fs::read_to_string(&out).unwrap();
    assert_eq!(rows.lines().count(), 60);
    let mut strict = args.to_vec();
    strict.push("--strict");
    let o = pwa(&strict);
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(
        std::fs::read_to_string(&out).unwrap(),
        rows,
        "written as without --strict"
    );
    // One-step prediction of the same data is finite: no warning.
    let one: Vec<&str> = strict
        .iter()
        .copied()
        .filter(|a| *a != "--simulate")
        .collect();
    let o = pwa(&one);
    ok(&o);
    assert!(!String::from_utf8_lossy(&o.stderr).contains("warning"));
}

#[test]
fn degenerate_models_warn_on_stderr_and_in_the_report_and_strict_fails() {
    let dir = scratch("hard-degenerate");
    let report = dir.join("r.json");
    let model = dir.join("m.json");
    // A constant input column: the input excites nothing, and two of three modes get
    // (almost) no observation.
    let text = std::fs::read_to_string(fixture("pwarx", "pwarx_1d.csv")).unwrap();
    let mut csv = String::new();
    for (i, line) in text.lines().enumerate() {
        let mut cells: Vec<&str> = line.split(',').collect();
        if i > 0 {
            cells[2] = "1.0";
        }
        csv.push_str(&cells.join(","));
        csv.push('\n');
    }
    let data = dir.join("const.csv");
    std::fs::write(&data, csv).unwrap();
    let args = [
        "--trial-column",
        "trial",
        "--nk",
        "1",
        "--modes",
        "3",
        "-o",
        s(&model),
        "--report",
        s(&report),
    ];
    let o = identify_io(&data, &args);
    ok(&o);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    let printed: Vec<&str> = err
        .lines()
        .filter_map(|l| l.strip_prefix("pwa: warning: "))
        .collect();
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let recorded: Vec<String> = rep["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| {
            w.as_str()
                .unwrap()
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect();
    assert!(!printed.is_empty(), "{err}");
    assert_eq!(printed, recorded, "the report holds the printed warnings");
    // Every kind: unexciting input, empty modes, partition/assignment disagreement.
    for kind in [
        "not exciting",
        "ends with no observation",
        "partition disagrees",
    ] {
        assert!(
            printed.iter().any(|w| w.contains(kind)),
            "{kind}: {printed:?}"
        );
    }
    let mut strict = args.to_vec();
    strict.push("--strict");
    let o = identify_io(&data, &strict);
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(model.exists() && report.exists());
    // A well-posed run has no warning and exits 0 with --strict.
    let o = identify_ss(
        &fixture("ss", "two_mode.csv"),
        &model,
        &["--order", "2", "--strict"],
    );
    ok(&o);
    assert!(!String::from_utf8_lossy(&o.stderr).contains("warning"));
}

#[test]
fn messages_name_what_is_wrong() {
    let dir = scratch("hard-messages");
    let model = dir.join("m.json");
    let base = ["--trial-column", "trial", "--nk", "1", "-o", s(&model)];
    let with = |extra: &[&str]| {
        let mut a = base.to_vec();
        a.extend(extra);
        identify_io(&fixture("pwarx", "pwarx_1d.csv"), &a)
    };
    fails_with_all(
        with(&["--modes", "2", "--huber-delta", "2"]),
        &["--huber-delta", "--loss huber"],
    );
    fails_with_all(
        with(&["--modes", "2", "--loss", "absolute", "--huber-delta", "2"]),
        &["--huber-delta", "--loss huber"],
    );
    fails_with_all(
        with(&["--modes", "2", "--loss", "huber", "--huber-delta", "-1"]),
        &["invalid --huber-delta", "got -1"],
    );
    fails_with_all(
        with(&["--modes", "2", "--dt", "-1"]),
        &["invalid --dt", "got -1"],
    );
    fails_with_all(
        with(&["--modes", "2", "--outlier-cost", "-1"]),
        &["invalid --outlier-cost", "got -1"],
    );
    fails_with_all(
        with(&["--modes", "2", "--outputs", "y,u"]),
        &["invalid --outputs", "more than once"],
    );
    // The exact path with a tiny outlier cost.
    fails_with_all(
        with(&["--modes", "3", "--outlier-cost", "1e-20"]),
        &["--outlier-cost", "every observation", "outlier"],
    );
    fails_with_all(
        with(&["--modes", "2", "--neighbours", "18446744073709551615"]),
        &["invalid --neighbours", "the data has 297"],
    );
    // A 1e308 data cell: file, row and column of the data, not of a loss matrix.
    let text = std::fs::read_to_string(fixture("pwarx", "pwarx_1d.csv")).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[2] = "0,1,0.5,1e308,1".into();
    let big = dir.join("big.csv");
    std::fs::write(&big, lines.join("\n") + "\n").unwrap();
    let mut a = base.to_vec();
    a.extend(["--modes", "2"]);
    fails_with_all(
        identify_io(&big, &a),
        &["big.csv", "row 3", "column \"y\"", "1e308", "too large"],
    );
    // Default neighbours on too few data: the message says it is the default.
    let tiny = dir.join("tiny.csv");
    std::fs::write(&tiny, lines[..6].join("\n").replace("1e308", "0.5") + "\n").unwrap();
    let o = identify_io(
        &tiny,
        &["--na", "2", "--nb", "1", "--modes", "1", "-o", s(&model)],
    );
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    fails_with_all(
        o,
        &["default number of nearest neighbours", "give --neighbours"],
    );
    assert!(
        !err.contains("invalid --neighbours") && !err.contains("`neighbours`"),
        "{err}"
    );
    // I/O errors name the file once, with their cause once.
    let o = identify_io(&dir.join("missing.csv"), &["--modes", "1", "-o", s(&model)]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    fails_with_all(o, &["missing.csv", "os error 2"]);
    assert_eq!(err.matches("os error 2").count(), 1, "{err}");
    assert!(!model.exists());
}

#[test]
fn integer_limits_are_validated_and_reach_the_selection() {
    let dir = scratch("hard-limits");
    // A loss matrix whose LP optimum (4/3) is fractional; the k-median optimum for s = 2 is 2
    // (pwa-select's tests check it by brute force).
    let rows = [
        "0,4,1,1,1,0,1,4,0",
        "4,1,0,0,0,1,0,4,4",
        "0,0,1,4,0,0,1,1,1",
        "4,0,1,4,0,1,0,0,4",
        "4,0,0,4,0,0,4,0,4",
        "1,4,0,0,1,1,1,1,4",
        "0,4,0,0,0,1,4,0,1",
    ];
    let loss = dir.join("l.csv");
    std::fs::write(&loss, rows.join("\n") + "\n").unwrap();
    let out = dir.join("sel.json");
    let select = |extra: &[&str]| {
        let mut a = vec!["select", "--loss", s(&loss), "--modes", "2", "-o", s(&out)];
        a.extend(extra);
        let o = pwa(&a);
        ok(&o);
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        (
            v["status"].as_str().unwrap().to_string(),
            v["nodes"].as_u64().unwrap(),
        )
    };
    assert_eq!(
        select(&["--integer-time-limit", "0"]),
        ("LpOptimal".into(), 0)
    );
    let (status, nodes) = select(&[]);
    assert_eq!(status, "Optimal");
    assert!(nodes >= 1);
    let (_, nodes) = select(&["--max-nodes", "1"]);
    assert!(nodes <= 1);
    for (flag, value) in [
        ("--integer-time-limit", "-1"),
        ("--integer-time-limit", "inf"),
        ("--max-nodes", "0"),
    ] {
        fails_with_all(
            pwa(&["select", "--loss", s(&loss), "--modes", "2", flag, value]),
            &[&format!("invalid {flag}")],
        );
        fails_with_all(
            identify_io(
                &fixture("pwarx", "pwarx_1d.csv"),
                &["--modes", "2", "-o", s(&dir.join("m.json")), flag, value],
            ),
            &[&format!("invalid {flag}")],
        );
        fails_with_all(
            identify_ss(
                &fixture("ss", "two_mode.csv"),
                &dir.join("m.json"),
                &["--order", "2", flag, value],
            ),
            &[&format!("invalid {flag}")],
        );
    }
    for cmd in ["identify", "select"] {
        let help = String::from_utf8_lossy(&pwa(&[cmd, "--help"]).stdout).into_owned();
        assert!(help.contains("--integer-time-limit <SECONDS>"), "{help}");
        assert!(help.contains("0 = off"), "{help}");
        assert!(help.contains("--max-nodes <N>"), "{help}");
    }
    let help = String::from_utf8_lossy(&pwa(&["--help"]).stdout).into_owned();
    assert!(
        help.contains("Exit codes") && help.contains("--strict"),
        "{help}"
    );
}
