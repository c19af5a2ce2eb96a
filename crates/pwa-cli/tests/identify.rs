//! `pwa identify` driven as a binary: a fixture end to end, and each bad input with its message.

use std::path::PathBuf;
use std::process::Command;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/pwarx")
        .join(name)
}

fn scratch(test: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("pwa-cli-identify-{test}"));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `pwa identify` with the fixture's columns and extra arguments.
fn identify(data: &PathBuf, out: &PathBuf, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_pwa"))
        .arg("identify")
        .arg("--data")
        .arg(data)
        .args(["--trial-column", "trial", "--mode-column", "mode", "-o"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

fn fails_with(out: std::process::Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    assert!(err.starts_with("pwa: error: "), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(err.contains(needle), "expected {needle:?} in {err}");
}

const BASE: [&str; 14] = [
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
    "--candidates",
    "60",
    "--seed",
    "7",
];

#[test]
fn identifies_the_fixture_and_writes_a_model_and_report() {
    let dir = scratch("ok");
    let model = dir.join("model.json");
    let report = dir.join("report.json");
    let mut args = BASE.to_vec();
    args.extend(["--modes", "3", "--report", report.to_str().unwrap()]);
    let out = identify(&fixture("pwarx_1d.csv"), &model, &args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m = pwa_core::PwaModel::load_json(&model).unwrap();
    assert_eq!(m.n_modes(), 3);
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let counts: Vec<usize> = serde_json::from_value(r["counts"].clone()).unwrap();
    assert_eq!(counts.iter().sum::<usize>(), 297);
    assert!(r["selection"]["gap"].as_f64().unwrap() <= 1e-4);
    // The submodels are the fixture's true ones up to order (loose check; the library tests
    // measure the error precisely).
    let pwa_core::PwaModel::Arx(m) = m else {
        panic!()
    };
    let truth = [[0.5, 1.0, 0.5], [-0.6, 0.8, 0.0], [0.4, -1.0, -0.4]];
    for th in truth {
        let close = m.submodels.iter().any(|s| {
            let t = s.theta();
            (0..3).all(|k| (t[[k, 0]] - th[k]).abs() < 0.1)
        });
        assert!(close, "no submodel near {th:?}");
    }
}

#[test]
fn missing_column_is_named() {
    let dir = scratch("missing");
    let mut args = BASE.to_vec();
    args[1] = "v";
    args.extend(["--modes", "3"]);
    fails_with(
        identify(&fixture("pwarx_1d.csv"), &dir.join("m.json"), &args),
        "missing column \"v\"",
    );
}

#[test]
fn nan_cell_is_named_with_row_and_column() {
    let dir = scratch("nan");
    let data = dir.join("nan.csv");
    std::fs::write(
        &data,
        "trial,t,u,y,mode\n0,0,1,2,0\n0,1,2,NaN,0\n0,2,3,4,0\n",
    )
    .unwrap();
    let mut args = BASE.to_vec();
    args.extend(["--modes", "1"]);
    fails_with(
        identify(&data, &dir.join("m.json"), &args),
        "row 3, column \"y\"",
    );
}

#[test]
fn zero_modes_is_rejected() {
    let dir = scratch("s0");
    let mut args = BASE.to_vec();
    args.extend(["--modes", "0"]);
    fails_with(
        identify(&fixture("pwarx_1d.csv"), &dir.join("m.json"), &args),
        "invalid --modes: must be at least 1",
    );
}

#[test]
fn more_modes_than_candidates_is_rejected() {
    let dir = scratch("sbig");
    let mut args = BASE.to_vec();
    args[11] = "20";
    args.extend(["--modes", "21"]);
    fails_with(
        identify(&fixture("pwarx_1d.csv"), &dir.join("m.json"), &args),
        "s = 21 is larger than the number of candidates N = 20",
    );
}

#[test]
fn too_few_neighbours_is_rejected() {
    let dir = scratch("c");
    let mut args = BASE.to_vec();
    args.extend(["--modes", "3", "--neighbours", "2"]);
    fails_with(
        identify(&fixture("pwarx_1d.csv"), &dir.join("m.json"), &args),
        "c >= 3 is required",
    );
}

#[test]
fn help_documents_the_defaults() {
    let out = Command::new(env!("CARGO_BIN_EXE_pwa"))
        .args(["identify", "--help"])
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    for needle in [
        "--neighbours",
        "default: 2 (m + 1)",
        "--outlier-cost",
        "--trial-column",
        "--mode-column",
        "[default: io]",
        "--na",
        "[default: 1]",
    ] {
        assert!(help.contains(needle), "{needle:?} missing from --help");
    }
}

/// `--region-splits`: on data where one submodel holds two regions that no convex region holds
/// together (`pwa_ident::synth::shared_submodel_data`), `--modes 2 --region-splits 2` gives a
/// model of three regions (two submodels equal up to their refits), and two by default (off);
/// the option is refused with `--form ss`.
#[test]
fn region_splits_give_convex_regions_to_a_shared_submodel() {
    let dir = scratch("region-splits");
    let data = dir.join("three_pieces.csv");
    let set = pwa_ident::synth::shared_submodel_data(2, 150, 0.05, 0).unwrap();
    let mut csv = String::from("trial,u,y,mode\n");
    for (k, tr) in set.trials().iter().enumerate() {
        for t in 0..tr.len() {
            csv.push_str(&format!(
                "{k},{},{},{}\n",
                tr.u()[[t, 0]],
                tr.y()[[t, 0]],
                tr.modes().unwrap()[t]
            ));
        }
    }
    std::fs::write(&data, csv).unwrap();
    let model = dir.join("model.json");
    let run = |extra: &[&str]| {
        identify(
            &data,
            &model,
            &[
                &[
                    "--inputs",
                    "u",
                    "--outputs",
                    "y",
                    "--na",
                    "0",
                    "--nb",
                    "0",
                    "--nk",
                    "0",
                    "--modes",
                    "2",
                ][..],
                extra,
            ]
            .concat(),
        )
    };
    for (extra, regions) in [(&["--region-splits", "2"][..], 3), (&[][..], 2)] {
        let out = run(extra);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let m = pwa_core::PwaModel::load_json(&model).unwrap();
        assert_eq!(m.n_modes(), regions, "{extra:?}");
    }
    let out = run(&["--form", "ss", "--order", "1", "--region-splits", "1"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--region-splits"), "{err}");
    assert!(err.contains("only appl"), "{err}");
}
