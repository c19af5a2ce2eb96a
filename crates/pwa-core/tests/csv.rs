//! CSV loading: one test per bad-input case (asserting the variant, row and column), and
//! the trial splitting rules.

use pwa_core::{CoreError, CsvSpec, RegressorSpec, load_csv, load_csv_reader};

fn spec() -> CsvSpec {
    CsvSpec::new(&["u"], &["y"], 0.1)
}

fn load(text: &str, spec: &CsvSpec) -> pwa_core::Result<pwa_core::Dataset> {
    load_csv_reader(text.as_bytes(), "mem.csv", spec)
}

/// Writes `text` to a uniquely named temp file and returns its path.
fn temp_csv(tag: &str, text: &str) -> std::path::PathBuf {
    let path = std::env::temp_dir().join(format!("pwa-core-{}-{tag}.csv", std::process::id()));
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn non_numeric_cell_names_row_and_column() {
    let path = temp_csv("nonnum", "t,u,y\n0,1,2\n1,3,abc\n");
    let err = load_csv(&path, &spec()).unwrap_err();
    std::fs::remove_file(&path).unwrap();
    match err {
        CoreError::CsvNonNumeric {
            file,
            row,
            column,
            value,
        } => {
            assert_eq!(file, path.display().to_string());
            assert_eq!((row, column.as_str(), value.as_str()), (3, "y", "abc"));
        }
        other => panic!("expected CsvNonNumeric, got {other:?}"),
    }
}

#[test]
fn empty_cell_is_non_numeric() {
    let err = load("u,y\n1,\n", &spec()).unwrap_err();
    assert!(
        matches!(err, CoreError::CsvNonNumeric { row: 2, ref column, .. } if column == "y"),
        "{err:?}"
    );
}

#[test]
fn nan_cell_names_row_and_column() {
    let err = load("u,y\n1,2\n3,4\nNaN,5\n", &spec()).unwrap_err();
    match err {
        CoreError::CsvNonFinite {
            file,
            row,
            column,
            value,
        } => {
            assert_eq!(
                (file.as_str(), row, column.as_str(), value.as_str()),
                ("mem.csv", 4, "u", "NaN")
            );
        }
        other => panic!("expected CsvNonFinite, got {other:?}"),
    }
}

#[test]
fn infinite_cell_names_row_and_column() {
    for cell in ["inf", "-Infinity", "1e999"] {
        let err = load(&format!("u,y\n1,2\n3,{cell}\n"), &spec()).unwrap_err();
        assert!(
            matches!(err, CoreError::CsvNonFinite { row: 3, ref column, ref value, .. } if column == "y" && value == cell),
            "{cell}: {err:?}"
        );
    }
}

#[test]
fn missing_column_is_named() {
    let mut s = spec();
    s.outputs = vec!["y".into(), "z".into()];
    let err = load("u,y\n1,2\n", &s).unwrap_err();
    match err {
        CoreError::CsvMissingColumn {
            column, available, ..
        } => {
            assert_eq!(column, "z");
            assert_eq!(available, "u, y");
        }
        other => panic!("expected CsvMissingColumn, got {other:?}"),
    }
    assert!(
        load("u,y\n1,2\n", &s)
            .unwrap_err()
            .to_string()
            .contains("row 1")
    );
}

#[test]
fn ragged_row_names_row_and_first_missing_column() {
    let err = load("u,y,w\n1,2,3\n4,5\n", &spec()).unwrap_err();
    match err {
        CoreError::CsvRaggedRow {
            row,
            column,
            expected,
            found,
            ..
        } => {
            assert_eq!((row, column.as_str(), expected, found), (3, "w", 3, 2));
        }
        other => panic!("expected CsvRaggedRow, got {other:?}"),
    }
    // A long row names the extra field.
    let err = load("u,y\n1,2\n4,5,6\n", &spec()).unwrap_err();
    assert!(
        matches!(err, CoreError::CsvRaggedRow { row: 3, found: 3, ref column, .. } if column == "<extra field 3>"),
        "{err:?}"
    );
}

#[test]
fn empty_file_is_reported() {
    let path = temp_csv("empty", "");
    let err = load_csv(&path, &spec()).unwrap_err();
    std::fs::remove_file(&path).unwrap();
    assert!(
        matches!(err, CoreError::CsvEmpty { ref file } if file == &path.display().to_string()),
        "{err:?}"
    );
    // A header without data rows.
    let err = load("u,y\n", &spec()).unwrap_err();
    assert!(matches!(err, CoreError::CsvNoData { .. }), "{err:?}");
}

#[test]
fn trial_too_short_names_trial_file_rows_and_column() {
    let mut s = spec();
    s.trial = Some("run".into());
    let text = "run,u,y\nA,1,2\nA,2,3\nA,3,4\nB,1,1\nC,0,0\nC,1,1\n";
    let data = load(text, &s).unwrap();
    assert_eq!(data.trials().len(), 3);
    let err = data.regressors(&RegressorSpec::new(1, 0, 0)).unwrap_err();
    match &err {
        CoreError::TrialTooShort {
            trial,
            origin,
            len,
            needed,
            ..
        } => {
            assert_eq!((*trial, *len, *needed), (1, 1, 2));
            let o = origin.as_ref().expect("CSV trials know their source");
            assert_eq!(o.file, "mem.csv");
            assert_eq!((o.first_row, o.last_row), (5, 5));
            assert_eq!(o.column.as_deref(), Some("run"));
            assert_eq!(o.trial_id.as_deref(), Some("B"));
        }
        other => panic!("expected TrialTooShort, got {other:?}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains("mem.csv") && msg.contains("rows 5..=5") && msg.contains("\"run\""),
        "{msg}"
    );
}

#[test]
fn first_error_in_reading_order_is_reported() {
    // Row 3 has a bad "u" (column 1) and a bad "y"; row 4 is ragged: row 3, column u wins.
    let err = load("y,u\n1,2\n3,x\nzz\n", &spec()).unwrap_err();
    assert!(
        matches!(err, CoreError::CsvNonNumeric { row: 3, ref column, .. } if column == "u"),
        "{err:?}"
    );
    let err = load("u,y\nq,r\n", &spec()).unwrap_err();
    assert!(
        matches!(err, CoreError::CsvNonNumeric { row: 2, ref column, .. } if column == "u"),
        "{err:?}"
    );
}

#[test]
fn quoted_multiline_cells_keep_line_numbers() {
    // Row numbers are file lines: the quoted cell spans lines 3-4, the bad cell is on line 5.
    let mut s = spec();
    s.trial = Some("note".into());
    let err = load("note,u,y\na,1,2\n\"b\nc\",1,2\nd,1,oops\n", &s).unwrap_err();
    assert!(
        matches!(err, CoreError::CsvNonNumeric { row: 5, .. }),
        "{err:?}"
    );
}

#[test]
fn missing_file_names_the_path() {
    let path = std::env::temp_dir().join(format!(
        "pwa-core-{}-does-not-exist.csv",
        std::process::id()
    ));
    let err = load_csv(&path, &spec()).unwrap_err();
    assert!(
        matches!(err, CoreError::Io { ref path, .. } if path.contains("does-not-exist")),
        "{err:?}"
    );
}

#[test]
fn columns_are_picked_by_name_with_modes() {
    let mut s = CsvSpec::new(&["u2", "u1"], &["y"], 0.5);
    s.mode = Some("mode".into());
    let data = load(" y , u1 ,mode, u2\n1, 2, 0, 3\n4, 5, 1.0, 6\n", &s).unwrap();
    let t = &data.trials()[0];
    assert_eq!(t.u(), ndarray::array![[3.0, 2.0], [6.0, 5.0]]);
    assert_eq!(t.y(), ndarray::array![[1.0], [4.0]]);
    assert_eq!(t.modes(), Some(&[0, 1][..]));
    assert_eq!(t.dt(), 0.5);
    let err = load("y,u1,mode,u2\n1,2,-1,3\n", &s).unwrap_err();
    assert!(
        matches!(err, CoreError::CsvBadMode { row: 2, ref column, .. } if column == "mode"),
        "{err:?}"
    );
}

#[test]
fn trials_split_by_time_gap_and_reset_with_inferred_dt() {
    let s = CsvSpec {
        inputs: vec!["u".into()],
        outputs: vec!["y".into()],
        time: Some("time".into()),
        ..CsvSpec::default()
    };
    // dt = 0.01 (median step); gap after row 4 (0.02 -> 0.10), reset after row 6 (0.11 -> 0.0).
    let text = "time,u,y\n0.00,1,1\n0.01,1,1\n0.02,1,1\n0.10,1,1\n0.11,1,1\n0.00,2,2\n0.01,2,2\n";
    let data = load(text, &s).unwrap();
    let lens: Vec<usize> = data.trials().iter().map(|t| t.len()).collect();
    assert_eq!(lens, vec![3, 2, 2]);
    assert!((data.dt() - 0.01).abs() < 1e-12);
    let src = data.trials()[1].source().unwrap();
    assert_eq!((src.first_row, src.last_row), (5, 6));
    // A repeated time stamp is an error naming the time column.
    let err = load("time,u,y\n0,1,1\n0.1,1,1\n0.1,1,1\n", &s).unwrap_err();
    assert!(
        matches!(err, CoreError::CsvBadTime { row: 4, ref column, .. } if column == "time"),
        "{err:?}"
    );
}

#[test]
fn reappearing_trial_id_is_an_error() {
    let mut s = spec();
    s.trial = Some("run".into());
    let err = load("run,u,y\nA,1,1\nB,1,1\nA,1,1\n", &s).unwrap_err();
    assert!(
        matches!(err, CoreError::CsvBadTrial { row: 4, ref value, .. } if value == "A"),
        "{err:?}"
    );
}

#[test]
fn invalid_spec_is_rejected_before_reading() {
    let mut s = spec();
    s.gap_factor = 1.0;
    assert!(
        matches!(load("u,y\n1,1\n", &s), Err(CoreError::InvalidParameter { ref parameter, .. }) if parameter == "gap_factor")
    );
    let s = CsvSpec {
        inputs: vec!["u".into()],
        outputs: vec!["y".into()],
        ..CsvSpec::default()
    };
    assert!(
        matches!(load("u,y\n1,1\n", &s), Err(CoreError::InvalidParameter { ref parameter, .. }) if parameter == "dt")
    );
    let s = CsvSpec::new(&["u"], &["u"], 0.1);
    assert!(matches!(
        load("u,y\n1,1\n", &s),
        Err(CoreError::InvalidParameter { .. })
    ));
}

#[test]
fn utf8_bom_and_crlf_are_accepted() {
    let data = load("\u{feff}u,y\r\n1,2\r\n3,4\r\n", &spec()).unwrap();
    assert_eq!(data.trials()[0].y(), ndarray::array![[2.0], [4.0]]);
}

#[test]
fn blank_lines_keep_line_numbers() {
    // The csv crate numbers the first record after a blank line as the blank line
    // (BurntSushi/rust-csv#208); rows here are the file's lines, with \n, \r\n and \r endings.
    for (text, row) in [
        ("u,y\n1,2\n\n\n1,oops\n", 5),
        ("u,y\r\n1,2\r\n\r\n1,oops\r\n", 4),
        ("u,y\r1,2\r\r1,oops\r", 4),
        ("u,y\n1,2\n\n1,2\n1,oops\n", 5),
        ("\nu,y\n1,oops\n", 3),
    ] {
        let err = load(text, &spec()).unwrap_err();
        assert!(
            matches!(err, CoreError::CsvNonNumeric { row: r, .. } if r == row),
            "{text:?}: {err:?}"
        );
    }
}
