//! JSON storage of models: exact round trip, version check, file errors.

mod common;

use proptest::prelude::*;
use pwa_core::{CoreError, Partition, PwaModel};

/// Every f64 of a model, in a fixed order, as bits.
fn bits(m: &PwaModel) -> Vec<u64> {
    let mut out = Vec::new();
    let mut push = |a: ndarray::ArrayViewD<f64>| out.extend(a.iter().map(|x| x.to_bits()));
    let part = |p: &Partition, push: &mut dyn FnMut(ndarray::ArrayViewD<f64>)| {
        push(p.weights().into_dyn());
        push(p.biases().into_dyn());
    };
    match m {
        PwaModel::Arx(m) => {
            for s in &m.submodels {
                push(s.theta().into_dyn());
            }
            part(&m.partition, &mut push);
        }
        PwaModel::StateSpace(m) => {
            for s in &m.submodels {
                for a in [&s.a, &s.b, &s.c, &s.d] {
                    push(a.view().into_dyn());
                }
                push(s.g.view().into_dyn());
                push(s.h.view().into_dyn());
            }
            part(&m.partition, &mut push);
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn pwarx_json_round_trip_is_exact(seed in any::<u64>(), s in 1usize..4) {
        let model = PwaModel::Arx(common::random_pwarx(seed, s, true));
        let json = model.to_json_string();
        let back = PwaModel::from_json_str(&json).unwrap();
        prop_assert_eq!(bits(&back), bits(&model));
        prop_assert_eq!(&back, &model);
        prop_assert_eq!(back.to_json_string(), json);
    }

    #[test]
    fn state_space_json_round_trip_is_exact(seed in any::<u64>(), s in 1usize..4) {
        let model = PwaModel::StateSpace(common::random_pwa_ss(seed, s, true));
        let json = model.to_json_string();
        let back = PwaModel::from_json_str(&json).unwrap();
        prop_assert_eq!(bits(&back), bits(&model));
        prop_assert_eq!(&back, &model);
    }
}

#[test]
fn json_carries_the_format_version() {
    let model = PwaModel::Arx(common::random_pwarx(1, 2, false));
    let v: serde_json::Value = serde_json::from_str(&model.to_json_string()).unwrap();
    assert_eq!(v["format_version"], 1);
    assert!(v["model"]["pwarx"].is_object());
}

#[test]
fn unknown_format_version_is_rejected() {
    let model = PwaModel::StateSpace(common::random_pwa_ss(2, 2, false));
    let json = model
        .to_json_string()
        .replace("\"format_version\": 1", "\"format_version\": 7");
    match PwaModel::from_json_str(&json) {
        Err(CoreError::UnsupportedFormatVersion {
            found, supported, ..
        }) => {
            assert_eq!((found, supported), (7, 1));
        }
        other => panic!("expected UnsupportedFormatVersion, got {other:?}"),
    }
    let json = model.to_json_string().replace("\"format_version\": 1,", "");
    assert!(matches!(
        PwaModel::from_json_str(&json),
        Err(CoreError::Json { .. })
    ));
}

#[test]
fn invalid_content_is_rejected_not_panicking() {
    // A partition with the wrong number of regions for its submodels.
    let mut model = common::random_pwarx(3, 2, false);
    let m = model.regressor_dim();
    model.partition = Partition::single(m);
    let json = PwaModel::Arx(model).to_json_string();
    let err = PwaModel::from_json_str(&json).unwrap_err();
    assert!(matches!(err, CoreError::Json { .. }), "{err:?}");
    // The parser's message is the error's source (not repeated in its own message).
    let cause = std::error::Error::source(&err).unwrap().to_string();
    assert!(cause.contains("partition"), "{cause}");
    assert!(!err.to_string().contains(&cause), "{err}");
}

#[test]
fn file_round_trip_and_errors_name_the_file() {
    let dir = std::env::temp_dir();
    let path = dir.join(format!(
        "pwa-core-json-{}-{}.json",
        std::process::id(),
        line!()
    ));
    let model = PwaModel::Arx(common::random_pwarx(4, 3, false));
    model.save_json(&path).unwrap();
    assert_eq!(PwaModel::load_json(&path).unwrap(), model);
    std::fs::write(&path, "{\"format_version\": 1, \"model\": 3}").unwrap();
    let err = PwaModel::load_json(&path).unwrap_err();
    assert!(
        matches!(err, CoreError::Json { file: Some(ref f), .. } if f == &path.display().to_string())
    );
    std::fs::remove_file(&path).unwrap();
    let err = PwaModel::load_json(&path).unwrap_err();
    assert!(matches!(err, CoreError::Io { ref path, .. } if path.contains("pwa-core-json")));
}

#[test]
fn partition_json_round_trip_and_version() {
    let model = common::random_pwarx(9, 3, true);
    let json = model.partition.to_json_string();
    assert_eq!(Partition::from_json_str(&json).unwrap(), model.partition);
    let bad = json.replace("\"format_version\": 1", "\"format_version\": 2");
    assert!(matches!(
        Partition::from_json_str(&bad),
        Err(CoreError::UnsupportedFormatVersion { found: 2, .. })
    ));
}

/// The recorded data columns and estimate window round-trip; files without them (written
/// before they existed, like `fixtures/ss/two_mode_truth.json`) still load; a description that
/// does not fit the model is rejected with the field named.
#[test]
fn recorded_data_columns_round_trip_and_old_files_load() {
    let old = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/ss/two_mode_truth.json");
    let model = PwaModel::load_json(&old).unwrap();
    assert!(model.data().is_none());
    let PwaModel::StateSpace(ss) = &model else {
        panic!("a state-space model")
    };
    assert_eq!(ss.estimate_window, None);
    let cols = pwa_core::DataColumns {
        inputs: vec!["u".into()],
        outputs: vec!["y1".into(), "y2".into()],
        trial: Some("trial".into()),
        time: None,
        dt: 0.005,
    };
    let with = PwaModel::StateSpace(ss.clone().with_estimate_window(3).unwrap())
        .with_data(cols.clone())
        .unwrap();
    let json = with.to_json_string();
    assert!(json.contains("\"inputs\"") && json.contains("\"estimate_window\": 3"));
    let back = PwaModel::from_json_str(&json).unwrap();
    assert_eq!(back, with);
    assert_eq!(back.data(), Some(&cols));
    // Without them the JSON is exactly what older versions wrote.
    assert!(!model.to_json_string().contains("\"inputs\""));
    let bad = pwa_core::DataColumns {
        outputs: vec!["y1".into()],
        ..cols.clone()
    };
    assert!(matches!(
        model.clone().with_data(bad),
        Err(CoreError::Shape { ref parameter, .. }) if parameter == "data.outputs"
    ));
    let bad_dt = pwa_core::DataColumns { dt: 0.0, ..cols };
    assert!(matches!(
        model.clone().with_data(bad_dt),
        Err(CoreError::InvalidParameter { ref parameter, .. }) if parameter == "data.dt"
    ));
    // An estimate window that cannot observe the state.
    let PwaModel::StateSpace(ss) = model else {
        unreachable!()
    };
    assert!(ss.with_estimate_window(0).is_err());
}

#[test]
fn absurd_orders_are_an_error_not_an_overflow() {
    // na = 2^64 - 1: m + 1 overflowed (a panic in debug builds, "expected 0 x 1" in release).
    let model = PwaModel::Arx(common::random_pwarx(2, 2, false));
    let json = model.to_json_string();
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let na = &v["model"]["pwarx"]["spec"]["na"];
    assert!(na.is_u64(), "{v}");
    let json = json.replacen(
        &format!("\"na\": {na}"),
        &format!("\"na\": {}", u64::MAX),
        1,
    );
    let err = PwaModel::from_json_str(&json).unwrap_err();
    let cause = std::error::Error::source(&err).unwrap().to_string();
    assert!(cause.contains("overflows"), "{cause}");
}
