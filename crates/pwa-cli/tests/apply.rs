//! The user-facing results of an identification through the binary: the assignment file,
//! one-step prediction and classification of state-space models from the columns recorded in
//! the model, old model files without recorded columns, and bad input.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use common::{fixture, ok, pwa};
use pwa_core::{CsvSpec, PwaModel, load_csv};

fn scratch(test: &str) -> PathBuf {
    common::scratch(&format!("apply-{test}"))
}

fn fails_with(out: Output, needles: &[&str]) {
    common::fails_with_all(out, needles)
}

/// The rows of a CSV file written by the binary, split into fields (header dropped).
fn read_rows(path: &Path) -> (String, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().to_string();
    (
        header,
        lines
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect(),
    )
}

/// `pwa identify --form ss` on the two-mode fixture, with the assignment file.
fn identify_ss(dir: &Path) -> (PathBuf, PathBuf) {
    let model = dir.join("model.json");
    let assignment = dir.join("assignment.csv");
    let data = fixture("ss", "two_mode.csv");
    ok(&pwa(&[
        "identify",
        "--form",
        "ss",
        "--data",
        data.to_str().unwrap(),
        "--inputs",
        "u",
        "--outputs",
        "y1,y2",
        "--trial-column",
        "trial",
        "--order",
        "2",
        "--segment",
        "15",
        "--modes",
        "2",
        "--assignment",
        assignment.to_str().unwrap(),
        "-o",
        model.to_str().unwrap(),
    ]));
    (model, assignment)
}

fn fixture_data() -> pwa_core::Dataset {
    let spec = CsvSpec {
        trial: Some("trial".into()),
        mode: Some("mode".into()),
        ..CsvSpec::new(&["u"], &["y1", "y2"], 1.0)
    };
    load_csv(&fixture("ss", "two_mode.csv"), &spec).unwrap()
}

/// Share of rows (trial, t, mode in column 2) whose mode differs from the fixture's true
/// mode under the better of the two labellings.
fn misclassification(rows: &[Vec<String>], data: &pwa_core::Dataset) -> f64 {
    let mut wrong = [0usize; 2];
    for r in rows {
        let (k, t): (usize, usize) = (r[0].parse().unwrap(), r[1].parse().unwrap());
        let m: usize = r[2].parse().unwrap();
        let truth = data.trials()[k].modes().unwrap()[t];
        wrong[0] += usize::from(m != truth);
        wrong[1] += usize::from(m != 1 - truth);
    }
    wrong[0].min(wrong[1]) as f64 / rows.len() as f64
}

#[test]
fn assignment_file_lists_every_observation() {
    let dir = scratch("assignment");
    let (model, assignment) = identify_ss(&dir);
    let (header, rows) = read_rows(&assignment);
    assert_eq!(header, "trial,t,mode,loss,outlier,final_mode");
    // 4 trials of 150 samples; w = 1: every sample but the last of each trial.
    assert_eq!(rows.len(), 4 * 149);
    for r in &rows {
        let loss: f64 = r[3].parse().unwrap();
        assert!(loss.is_finite() && loss >= 0.0, "{r:?}");
        assert_eq!(r[4], "0", "no outlier cost, no outlier: {r:?}");
        assert!(r[2] == "0" || r[2] == "1", "{r:?}");
    }
    let mis = misclassification(&rows, &fixture_data());
    assert!(mis <= 0.05, "assignment misclassification {mis}");
    // The model records the columns and the sample period it was identified from.
    let m = PwaModel::load_json(&model).unwrap();
    let cols = m.data().expect("columns recorded");
    assert_eq!(cols.inputs, vec!["u"]);
    assert_eq!(cols.outputs, vec!["y1", "y2"]);
    assert_eq!(cols.trial.as_deref(), Some("trial"));
    assert_eq!(cols.dt, 1.0);
}

#[test]
fn one_step_prediction_and_classification_from_recorded_columns() {
    let dir = scratch("one-step");
    let (model, _) = identify_ss(&dir);
    let data = fixture("ss", "two_mode.csv");
    let pred = dir.join("pred.csv");
    // No --inputs/--outputs/--trial-column: the model's recorded ones.
    ok(&pwa(&[
        "predict",
        "--model",
        model.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "-o",
        pred.to_str().unwrap(),
    ]));
    let (header, rows) = read_rows(&pred);
    assert_eq!(header, "trial,t,mode,y1,y2");
    let ds = fixture_data();
    // The binary only calls the library: the same predictions, bit for bit.
    let PwaModel::StateSpace(m) = PwaModel::load_json(&model).unwrap() else {
        panic!("not a state-space model")
    };
    let lib = m.predict_one_step(&ds, None).unwrap();
    assert_eq!(rows.len(), lib.origin.len());
    let mut errs = Vec::new();
    for (r, (k, &(tr, t))) in rows.iter().zip(lib.origin.iter().enumerate()) {
        assert_eq!(
            (
                r[0].parse::<usize>().unwrap(),
                r[1].parse::<usize>().unwrap()
            ),
            (tr, t)
        );
        assert_eq!(r[2].parse::<usize>().unwrap(), lib.modes[k]);
        let mut e2 = 0.0;
        for j in 0..2 {
            let v: f64 = r[3 + j].parse().unwrap();
            assert_eq!(v.to_bits(), lib.outputs[(k, j)].to_bits());
            e2 += (v - ds.trials()[tr].y()[(t, j)]).powi(2);
        }
        errs.push(e2.sqrt());
    }
    // Noise sd 0.01 per output: the one-step error is noise-level (y(t+1)'s noise plus y(t)'s
    // propagated through A, about 0.02 for both outputs together), except at the few samples
    // next to a switch that the partition puts in the other mode.
    errs.sort_by(f64::total_cmp);
    let median = errs[errs.len() / 2];
    let q90 = errs[errs.len() * 9 / 10];
    assert!(
        median < 0.025 && q90 < 0.05,
        "one-step errors: median {median}, 90 % {q90}"
    );
    assert!(misclassification(&rows, &ds) <= 0.05);

    let modes = dir.join("modes.csv");
    ok(&pwa(&[
        "classify",
        "--model",
        model.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "-o",
        modes.to_str().unwrap(),
    ]));
    let (header, rows) = read_rows(&modes);
    assert_eq!(header, "trial,t,mode");
    assert_eq!(rows.len(), 4 * 150, "every sample gets a mode");
    let mis = misclassification(&rows, &ds);
    assert!(mis <= 0.05, "classification misclassification {mis}");
}

#[test]
fn model_without_recorded_columns_still_loads_and_asks_for_them() {
    // Written before models recorded their columns.
    let old = fixture("ss", "two_mode_truth.json");
    let m = PwaModel::load_json(&old).unwrap();
    assert!(m.data().is_none());
    let dir = scratch("old-model");
    let pred = dir.join("pred.csv");
    let data = fixture("ss", "two_mode.csv");
    fails_with(
        pwa(&[
            "predict",
            "--model",
            old.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
            "-o",
            pred.to_str().unwrap(),
        ]),
        &["records no column names", "--inputs"],
    );
    // With the columns given it predicts.
    ok(&pwa(&[
        "predict",
        "--model",
        old.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--inputs",
        "u",
        "--outputs",
        "y1,y2",
        "--trial-column",
        "trial",
        "-o",
        pred.to_str().unwrap(),
    ]));
}

#[test]
fn bad_input_names_what_is_wrong() {
    let dir = scratch("bad");
    // --assignment equal to --data: refused, the data file untouched.
    let data = dir.join("data.csv");
    std::fs::copy(fixture("pwarx", "pwarx_1d.csv"), &data).unwrap();
    let before = std::fs::read(&data).unwrap();
    let model = dir.join("io-model.json");
    let _ = std::fs::remove_file(&model);
    fails_with(
        pwa(&[
            "identify",
            "--data",
            data.to_str().unwrap(),
            "--inputs",
            "u",
            "--outputs",
            "y",
            "--modes",
            "3",
            "--assignment",
            data.to_str().unwrap(),
            "-o",
            model.to_str().unwrap(),
        ]),
        &["--assignment", "refusing to overwrite"],
    );
    assert_eq!(std::fs::read(&data).unwrap(), before);
    assert!(!model.exists());

    // A data file without a column the model recorded.
    let (ss_model, _) = identify_ss(&dir);
    let renamed = dir.join("renamed.csv");
    let text = std::fs::read_to_string(fixture("ss", "two_mode.csv")).unwrap();
    std::fs::write(&renamed, text.replacen("y2", "z2", 1)).unwrap();
    let pred = dir.join("pred.csv");
    let _ = std::fs::remove_file(&pred);
    fails_with(
        pwa(&[
            "predict",
            "--model",
            ss_model.to_str().unwrap(),
            "--data",
            renamed.to_str().unwrap(),
            "-o",
            pred.to_str().unwrap(),
        ]),
        &["\"y2\"", "recorded in the model", "row 1"],
    );
    assert!(!pred.exists());
    // Flags override the recorded columns.
    ok(&pwa(&[
        "predict",
        "--model",
        ss_model.to_str().unwrap(),
        "--data",
        renamed.to_str().unwrap(),
        "--outputs",
        "y1,z2",
        "-o",
        pred.to_str().unwrap(),
    ]));
}

/// The input/output form's assignment file on the fixture with 5 % gross outliers: one row per
/// regressor row, the outlier flag on exactly the rows the outlier cost takes (loss = rho
/// there), every true outlier flagged, and the modes of the other rows those of the truth.
#[test]
fn pwarx_assignment_file_flags_the_outliers() {
    let dir = scratch("pwarx-assignment");
    let data = fixture("pwarx", "pwarx_1d_outliers.csv");
    let (model, assignment) = (dir.join("model.json"), dir.join("assignment.csv"));
    // rho = (6 sigma)^2 with the fixture's noise sd 0.0174 (docs/pwarx.md).
    let rho = (6.0f64 * 0.017_356_098_997_982_35).powi(2);
    ok(&pwa(&[
        "identify",
        "--data",
        data.to_str().unwrap(),
        "--inputs",
        "u",
        "--outputs",
        "y",
        "--trial-column",
        "trial",
        "--na",
        "1",
        "--nb",
        "0",
        "--nk",
        "1",
        "--modes",
        "3",
        "--seed",
        "7",
        "--outlier-cost",
        &rho.to_string(),
        "--assignment",
        assignment.to_str().unwrap(),
        "-o",
        model.to_str().unwrap(),
    ]));
    let (header, rows) = read_rows(&assignment);
    assert_eq!(header, "trial,t,mode,loss,outlier,final_mode");
    // 3 trials of 100 samples, one lag: rows t = 1..99.
    assert_eq!(rows.len(), 3 * 99);
    let spec = CsvSpec {
        trial: Some("trial".into()),
        mode: Some("mode".into()),
        ..CsvSpec::new(&["u"], &["y"], 1.0)
    };
    let ds = load_csv(&data, &spec).unwrap();
    // The fixture's outlier column, read directly.
    let text = std::fs::read_to_string(&data).unwrap();
    let true_outlier: std::collections::HashSet<(usize, usize)> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[5] == "1").then(|| (f[0].parse().unwrap(), f[1].parse().unwrap()))
        })
        .collect();
    let (mut flagged, mut confusion) = (0usize, [[0usize; 3]; 3]);
    for r in &rows {
        let (tr, t): (usize, usize) = (r[0].parse().unwrap(), r[1].parse().unwrap());
        let loss: f64 = r[3].parse().unwrap();
        if r[4] == "1" {
            flagged += 1;
            assert!(r[2].is_empty(), "an outlier has no mode: {r:?}");
            assert_eq!(loss, rho, "an outlier's loss is the outlier cost: {r:?}");
        } else {
            assert!(loss.is_finite() && loss >= 0.0 && loss <= rho, "{r:?}");
            assert!(
                !true_outlier.contains(&(tr, t)),
                "true outlier ({tr}, {t}) not flagged: {r:?}"
            );
            let m: usize = r[2].parse().unwrap();
            confusion[m][ds.trials()[tr].modes().unwrap()[t]] += 1;
        }
    }
    let true_rows = true_outlier.iter().filter(|&&(_, t)| t >= 1).count();
    assert!(
        flagged >= true_rows && flagged <= 3 * true_rows,
        "{flagged} rows flagged for {true_rows} true outliers"
    );
    // Each learned mode is mostly one true mode, and the modes are distinct.
    let mut matched = [false; 3];
    let mut wrong = 0;
    for row in &confusion {
        let (best, &n) = row.iter().enumerate().max_by_key(|&(_, n)| *n).unwrap();
        assert!(
            !matched[best],
            "two modes match true mode {best}: {confusion:?}"
        );
        matched[best] = true;
        wrong += row.iter().sum::<usize>() - n;
    }
    let kept = rows.len() - flagged;
    assert!(
        wrong as f64 <= 0.05 * kept as f64,
        "assignment confusion {confusion:?}"
    );
}
