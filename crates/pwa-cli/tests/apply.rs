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
