//! `pwa identify --form ss` and `pwa predict --simulate` of state-space models, driven as a
//! binary: the two-mode fixture against its known truth, noise-free free runs against the
//! library's simulation, and each bad input with its one-line message.

mod common;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Output;

use common::pwa;

use ndarray::{Array1, Array2, ArrayView2, array};
use pwa_core::{PartitionDomain, PwaModel, PwaStateSpaceModel, StateSpaceSubmodel};

fn fixture(name: &str) -> PathBuf {
    common::fixture("ss", name)
}

fn scratch(test: &str) -> PathBuf {
    common::scratch(&format!("ss-{test}"))
}

/// `pwa identify` on the fixture (columns trial, u, y1, y2, mode) with extra arguments.
fn identify(out: &Path, extra: &[&str]) -> Output {
    let data = fixture("two_mode.csv");
    let mut args = vec![
        "identify",
        "--data",
        data.to_str().unwrap(),
        "--inputs",
        "u",
        "--outputs",
        "y1,y2",
        "--trial-column",
        "trial",
        "--mode-column",
        "mode",
        "--modes",
        "2",
        "-o",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    pwa(&args)
}

fn fails_with(out: Output, needle: &str) {
    common::fails_with_all(out, &[needle]);
}

fn load_ss(path: &Path) -> PwaStateSpaceModel {
    match PwaModel::load_json(path).unwrap() {
        PwaModel::StateSpace(m) => m,
        other => panic!("{} is not a state-space model: {other:?}", path.display()),
    }
}

/// Eigenvalues (re, im) of a 2 x 2 matrix from its trace and determinant.
fn eig2(a: ArrayView2<f64>) -> [(f64, f64); 2] {
    let tr = a[(0, 0)] + a[(1, 1)];
    let det = a[(0, 0)] * a[(1, 1)] - a[(0, 1)] * a[(1, 0)];
    let disc = tr * tr / 4.0 - det;
    if disc >= 0.0 {
        let s = disc.sqrt();
        [(tr / 2.0 + s, 0.0), (tr / 2.0 - s, 0.0)]
    } else {
        let s = (-disc).sqrt();
        [(tr / 2.0, s), (tr / 2.0, -s)]
    }
}

/// Largest relative error between two eigenvalue pairs, under the better pairing.
fn eig_error(est: [(f64, f64); 2], tru: [(f64, f64); 2]) -> f64 {
    let d = |a: (f64, f64), b: (f64, f64)| {
        ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt() / (b.0 * b.0 + b.1 * b.1).sqrt()
    };
    let same = d(est[0], tru[0]).max(d(est[1], tru[1]));
    let swapped = d(est[0], tru[1]).max(d(est[1], tru[0]));
    same.min(swapped)
}

/// Two modes whose A eigenvalues match the truth's within 2% under the best matching of
/// mode labels.
fn check_eigenvalues(model: &PwaStateSpaceModel) {
    let truth = load_ss(&fixture("two_mode_truth.json"));
    assert_eq!(model.n_modes(), 2);
    assert_eq!(
        (model.n_states(), model.n_inputs(), model.n_outputs()),
        (2, 1, 2)
    );
    let est: Vec<_> = model.submodels.iter().map(|s| eig2(s.a.view())).collect();
    let tru: Vec<_> = truth.submodels.iter().map(|s| eig2(s.a.view())).collect();
    let direct = eig_error(est[0], tru[0]).max(eig_error(est[1], tru[1]));
    let crossed = eig_error(est[0], tru[1]).max(eig_error(est[1], tru[0]));
    let err = direct.min(crossed);
    assert!(
        err <= 0.02,
        "eigenvalues {est:?} vs true {tru:?}: relative error {err}"
    );
}

#[test]
fn identifies_the_fixture_in_state_space_form() {
    let dir = scratch("ok");
    let model = dir.join("model.json");
    let report = dir.join("report.json");
    let out = identify(
        &model,
        &[
            "--form",
            "ss",
            "--order",
            "2",
            "--segment",
            "15",
            "--report",
            report.to_str().unwrap(),
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m = load_ss(&model);
    check_eigenvalues(&m);
    assert_eq!(m.partition_domain, PartitionDomain::StateInput);
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let mis = rep["misclassification"].as_f64().unwrap();
    assert!(mis <= 0.05, "misclassification {mis}");
    assert_eq!(rep["window"].as_u64(), Some(1), "default w = ceil(n / q)");
}

#[test]
fn state_only_partition_stride_and_window_reach_the_library() {
    let dir = scratch("options");
    let model = dir.join("model.json");
    let report = dir.join("report.json");
    let out = identify(
        &model,
        &[
            "--form",
            "ss",
            "--order",
            "2",
            "--segment",
            "15",
            "--stride",
            "2",
            "--window",
            "2",
            "--partition-domain",
            "state-only",
            "--report",
            report.to_str().unwrap(),
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m = load_ss(&model);
    check_eigenvalues(&m);
    assert_eq!(m.partition_domain, PartitionDomain::StateOnly);
    assert_eq!(m.partition.dim(), 2);
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(rep["window"].as_u64(), Some(2));
    // 4 trials of 150 samples, K = 15, stride 2: 68 segments each.
    let segments =
        rep["n_candidates"].as_u64().unwrap() + rep["skipped_segments"].as_u64().unwrap();
    assert_eq!(segments, 4 * 68);
}

#[test]
fn bad_state_space_options_exit_2_naming_the_option() {
    let dir = scratch("bad");
    let model = dir.join("model.json");
    fails_with(
        identify(&model, &["--form", "ss", "--order", "0"]),
        "--order",
    );
    fails_with(identify(&model, &["--form", "ss"]), "--order");
    // n = 2, p = 1, q = 2: K >= (2p + q + 2) (ceil(n / q) + 1) = 12.
    fails_with(
        identify(&model, &["--form", "ss", "--order", "2", "--segment", "11"]),
        "--segment",
    );
    // Longer than the fixture's trials of 150 samples.
    fails_with(
        identify(
            &model,
            &["--form", "ss", "--order", "2", "--segment", "151"],
        ),
        "--segment",
    );
    fails_with(
        identify(&model, &["--form", "ss", "--order", "2", "--window", "0"]),
        "--window",
    );
    fails_with(
        identify(&model, &["--form", "ss", "--order", "2", "--na", "2"]),
        "--na",
    );
    fails_with(
        identify(&model, &["--form", "ss", "--order", "2", "--loss", "huber"]),
        "--loss",
    );
    fails_with(identify(&model, &["--order", "2"]), "--order");
    fails_with(
        identify(
            &model,
            &["--form", "io", "--partition-domain", "state-only"],
        ),
        "--partition-domain",
    );
    assert!(!model.exists(), "no model is written on bad input");
}

/// A CSV of one trial per entry (columns trial, u, y1.., one row per sample).
fn write_csv(path: &Path, trials: &[(Array2<f64>, Array2<f64>)]) -> Vec<String> {
    let q = trials[0].1.ncols();
    let names: Vec<String> = (0..q).map(|r| format!("y{}", r + 1)).collect();
    let mut csv = format!("trial,u,{}\n", names.join(","));
    for (k, (u, y)) in trials.iter().enumerate() {
        for t in 0..u.nrows() {
            write!(csv, "{k},{:?}", u[(t, 0)]).unwrap();
            for v in y.row(t) {
                write!(csv, ",{v:?}").unwrap();
            }
            csv.push('\n');
        }
    }
    std::fs::write(path, csv).unwrap();
    names
}

/// Reads `pwa predict` output: rows (trial, t, mode, outputs).
fn read_predictions(path: &Path) -> Vec<(usize, usize, usize, Vec<f64>)> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            (
                f[0].parse().unwrap(),
                f[1].parse().unwrap(),
                f[2].parse().unwrap(),
                f[3..].iter().map(|v| v.parse().unwrap()).collect(),
            )
        })
        .collect()
}

/// Noise-free trials of `model` from known initial states are reproduced by
/// `pwa predict --simulate`, which sees only inputs and outputs: the initial state estimate
/// (C's pseudo-inverse for q = n, a two-sample observability window for q = 1 < n) and the
/// free run agree with the library's simulation from the true initial state.
fn free_run_reproduces_noise_free_data(model: &PwaStateSpaceModel, test: &str) {
    let dir = scratch(test);
    let model_path = dir.join("model.json");
    PwaModel::StateSpace(model.clone())
        .save_json(&model_path)
        .unwrap();
    let t_len = 40;
    let starts = [array![1.5, 0.3], array![-1.0, -0.8]];
    let mut trials = Vec::new();
    let mut sims = Vec::new();
    for (k, x0) in starts.iter().enumerate() {
        let u = Array2::from_shape_fn((t_len, 1), |(t, _)| {
            0.3 * (0.7 * t as f64 + 0.1 * (t * t) as f64 + k as f64).sin()
        });
        let sim = model.simulate(x0.view(), u.view()).unwrap();
        // The window of the estimate (2 samples for q = 1) stays in one mode.
        assert_eq!(sim.modes[0], sim.modes[1], "test set-up");
        trials.push((u, sim.outputs.clone()));
        sims.push(sim);
    }
    let data = dir.join("data.csv");
    let names = write_csv(&data, &trials);
    let pred = dir.join("pred.csv");
    let out = pwa(&[
        "predict",
        "--model",
        model_path.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--inputs",
        "u",
        "--outputs",
        &names.join(","),
        "--trial-column",
        "trial",
        "--simulate",
        "-o",
        pred.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows = read_predictions(&pred);
    assert_eq!(rows.len(), 2 * t_len);
    let scale = sims
        .iter()
        .flat_map(|s| s.outputs.iter())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    for (k, t, mode, y) in rows {
        assert_eq!(mode, sims[k].modes[t], "trial {k}, t {t}");
        for (r, v) in y.iter().enumerate() {
            let want = sims[k].outputs[(t, r)];
            assert!(
                (v - want).abs() <= 1e-9 * scale,
                "trial {k}, t {t}, output {r}: {v} vs {want}"
            );
        }
    }
}

#[test]
fn free_run_of_the_truth_with_full_state_outputs() {
    free_run_reproduces_noise_free_data(&load_ss(&fixture("two_mode_truth.json")), "free-q2");
}

#[test]
fn free_run_with_one_output_for_two_states() {
    let truth = load_ss(&fixture("two_mode_truth.json"));
    // Measure only the first state, with an output offset and feedthrough, so that the
    // estimate needs the two-sample window and must account for D and h.
    let submodels = truth
        .submodels
        .iter()
        .map(|s| {
            StateSpaceSubmodel::new(
                s.a.clone(),
                s.b.clone(),
                array![[1.0, 0.5]],
                array![[0.2]],
                s.g.clone(),
                Array1::from(vec![0.7]),
            )
            .unwrap()
        })
        .collect();
    let model = PwaStateSpaceModel::new(submodels, truth.partition.clone(), truth.partition_domain)
        .unwrap();
    free_run_reproduces_noise_free_data(&model, "free-q1");
}

/// One-step prediction of noise-free data by the model that generated it is exact: the state
/// estimated from y(t) (C's pseudo-inverse, q = n) stepped once gives y(t+1).
#[test]
fn one_step_prediction_of_noise_free_data_is_exact() {
    let truth = load_ss(&fixture("two_mode_truth.json"));
    let dir = scratch("one-step");
    let model_path = dir.join("model.json");
    PwaModel::StateSpace(truth.clone())
        .save_json(&model_path)
        .unwrap();
    let t_len = 30;
    let u = Array2::from_shape_fn((t_len, 1), |(t, _)| 0.2 * (0.9 * t as f64).sin());
    let sim = truth.simulate(array![1.2, -0.4].view(), u.view()).unwrap();
    let data = dir.join("data.csv");
    let names = write_csv(&data, &[(u, sim.outputs.clone())]);
    let pred = dir.join("pred.csv");
    let out = pwa(&[
        "predict",
        "--model",
        model_path.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--inputs",
        "u",
        "--outputs",
        &names.join(","),
        "--trial-column",
        "trial",
        "-o",
        pred.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows = read_predictions(&pred);
    assert_eq!(rows.len(), t_len - 1, "y(1) .. y(T-1) are predicted");
    for (k, t, mode, y) in rows {
        assert_eq!((k, mode), (0, sim.modes[t]), "t {t}");
        for (r, v) in y.iter().enumerate() {
            assert!(
                (v - sim.outputs[(t, r)]).abs() <= 1e-10,
                "t {t}, output {r}"
            );
        }
    }
}

#[test]
fn help_documents_the_state_space_options_and_defaults() {
    let out = pwa(&["identify", "--help"]);
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout).replace('\n', " ");
    let help = help.split_whitespace().collect::<Vec<_>>().join(" ");
    for needle in [
        "--order <N|auto[:MAX]>",
        "required with --form ss",
        "--segment <K>",
        "[default: 20]",
        "--stride <J>",
        "[default: 1]",
        "--window <W>",
        "[default: ceil(n / q), the shortest that observes the state, when q >= n",
        "--partition-domain <DOMAIN>",
        "[default: state-input]",
        "state-only",
    ] {
        assert!(help.contains(needle), "{needle:?} missing from: {help}");
    }
}

#[test]
fn loss_smoothing_reaches_the_library() {
    let dir = scratch("smoothing");
    let run = |h: &str| {
        let model = dir.join(format!("model{h}.json"));
        let assignment = dir.join(format!("assignment{h}.csv"));
        let out = identify(
            &model,
            &[
                "--form",
                "ss",
                "--order",
                "2",
                "--loss-smoothing",
                h,
                "--assignment",
                assignment.to_str().unwrap(),
            ],
        );
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        check_eigenvalues(&load_ss(&model));
        std::fs::read_to_string(&assignment).unwrap()
    };
    // The eq.-9 assignment is that of the smoothed loss: it differs from the plain one.
    assert_ne!(run("0"), run("3"));
}
