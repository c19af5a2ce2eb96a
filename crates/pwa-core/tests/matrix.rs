//! Matrix readers (`.npy`, headerless CSV): round trips against an independent writer, and one
//! test per kind of bad input, each a typed error naming the file and place.

use ndarray::Array2;
use proptest::prelude::*;
use pwa_core::io::{NpyError, read_matrix_csv, read_npy};
use pwa_core::{CoreError, load_matrix};

/// A `.npy` file of `values` (in storage order) with header fields as given.
fn npy(version: u8, descr: &str, fortran: bool, shape: &str, data: &[u8]) -> Vec<u8> {
    let mut header = format!(
        "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape}, }}",
        if fortran { "True" } else { "False" }
    );
    let pre = if version == 1 { 10 } else { 12 };
    while (pre + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY".to_vec();
    out.extend_from_slice(&[version, 0]);
    if version == 1 {
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    } else {
        out.extend_from_slice(&(header.len() as u32).to_le_bytes());
    }
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

fn bytes_of(m: &Array2<f64>, fortran: bool, big: bool) -> Vec<u8> {
    let (r, c) = m.dim();
    let mut out = Vec::new();
    let mut push = |x: f64| {
        out.extend(if big {
            x.to_be_bytes()
        } else {
            x.to_le_bytes()
        })
    };
    if fortran {
        for j in 0..c {
            for i in 0..r {
                push(m[(i, j)]);
            }
        }
    } else {
        for i in 0..r {
            for j in 0..c {
                push(m[(i, j)]);
            }
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Any finite matrix written as `.npy` (every version, C or Fortran order, either byte
    /// order) or as CSV (shortest round-trip text) reads back bit for bit.
    #[test]
    fn round_trips(r in 1usize..6, c in 1usize..6, seed in proptest::collection::vec(-1e300f64..1e300, 36),
                   version in 1u8..4, fortran in any::<bool>(), big in any::<bool>()) {
        let m = Array2::from_shape_fn((r, c), |(i, j)| seed[i * 6 + j] * 10f64.powi(-(j as i32) * 50));
        let file = npy(version, if big { ">f8" } else { "<f8" }, fortran, &format!("({r}, {c})"), &bytes_of(&m, fortran, big));
        let back = read_npy(&file, "m.npy").unwrap();
        prop_assert_eq!(&back, &m);
        let text: String = m.rows().into_iter()
            .map(|row| row.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(", ") + "\n")
            .collect();
        prop_assert_eq!(read_matrix_csv(text.as_bytes(), "m.csv").unwrap(), m);
    }
}

fn npy_err(bytes: &[u8]) -> NpyError {
    match read_npy(bytes, "x.npy") {
        Err(CoreError::Npy { file, reason }) => {
            assert_eq!(file, "x.npy");
            reason
        }
        other => panic!("expected an Npy error, got {other:?}"),
    }
}

#[test]
fn bad_npy_files_give_typed_errors() {
    let one = 1.0f64.to_le_bytes();
    assert_eq!(npy_err(b"hello"), NpyError::NotNpy);
    assert_eq!(npy_err(b""), NpyError::NotNpy);
    assert_eq!(
        npy_err(b"\x93NUMPY\x04\x00\x00\x00"),
        NpyError::UnsupportedVersion(4)
    );
    assert_eq!(
        npy_err(b"\x93NUMPY\x01\x00\x10"),
        NpyError::Truncated {
            needed: 10,
            found: 9
        }
    );
    assert_eq!(
        npy_err(b"\x93NUMPY\x02\x00\xff\xff\xff\xff{"),
        NpyError::Truncated {
            needed: 12 + 0xffff_ffff,
            found: 13
        }
    );
    let good = npy(1, "<f8", false, "(1, 1)", &one);
    let mut not_text = good.clone();
    not_text[12] = 0xff;
    assert_eq!(npy_err(&not_text), NpyError::HeaderNotText);
    assert_eq!(
        npy_err(&npy(1, "<i4", false, "(1, 1)", &one)),
        NpyError::Dtype("<i4".into())
    );
    assert_eq!(
        npy_err(&npy(1, "<f8", false, "(1, 1, 1)", &one)),
        NpyError::NotMatrix {
            dims: vec![1, 1, 1]
        }
    );
    assert!(matches!(
        npy_err(&npy(1, "<f8", false, "(-1, 1)", &one)),
        NpyError::BadValue { key: "shape", .. }
    ));
    assert!(matches!(
        npy_err(&npy(1, "<f8", false, "[1, 1]", &one)),
        NpyError::BadValue { key: "shape", .. }
    ));
    // The size of shape (2^62, 2) overflows: said so, not "needs 0" (issue 15).
    let e = npy_err(&npy(1, "<f8", false, "(4611686018427387904, 2)", &one));
    assert_eq!(
        e,
        NpyError::TooLarge {
            rows: 1 << 62,
            cols: 2
        }
    );
    assert!(e.to_string().contains("too large"), "{e}");
    let e = npy_err(&npy(
        3,
        "<f8",
        false,
        "(18446744073709551615, 18446744073709551615)",
        &one,
    ));
    assert!(matches!(e, NpyError::TooLarge { .. }), "{e}");
    assert_eq!(
        npy_err(&npy(2, "<f8", true, "(2, 2)", &one)),
        NpyError::DataLength {
            rows: 2,
            cols: 2,
            needed: 32,
            found: 8
        }
    );
    let no_key = {
        let mut b = npy(1, "<f8", false, "(1, 1)", &one);
        let i = b.windows(7).position(|w| w == b"'shape'").unwrap();
        b[i + 1] = b'x';
        b
    };
    assert_eq!(npy_err(&no_key), NpyError::MissingKey("shape"));
    // A non-finite entry: file, 1-based row and column, and 0-based index (Fortran order).
    let m = ndarray::array![[1.0, 2.0, 3.0], [4.0, 5.0, f64::NAN]];
    let e = read_npy(
        &npy(1, "<f8", true, "(2, 3)", &bytes_of(&m, true, false)),
        "x.npy",
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            CoreError::MatrixNonFinite {
                row: 2,
                column: 3,
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string()
            .contains("x.npy, row 2, column 3 (index [1, 2])"),
        "{e}"
    );
}

#[test]
fn bad_csv_matrices_name_file_row_and_column() {
    let err = |text: &str| {
        read_matrix_csv(text.as_bytes(), "l.csv")
            .unwrap_err()
            .to_string()
    };
    assert_eq!(err(""), "l.csv: the CSV file has no rows");
    assert_eq!(err("\n\n"), "l.csv: the CSV file has no rows");
    assert_eq!(err("1,2\n3\n"), "l.csv, row 2: 1 fields, row 1 has 2");
    assert_eq!(
        err("1,2\n\n3,x\n"),
        "l.csv, row 3, column 2: \"x\" is not a number"
    );
    assert!(err("1,inf\n").starts_with("l.csv, row 1, column 2 (index [0, 1]): inf is not finite"));
    assert!(err("1,\u{0}\n").contains("is not a number"));
    let bad_utf8 = read_matrix_csv(b"1,\xff\n", "l.csv")
        .unwrap_err()
        .to_string();
    assert!(bad_utf8.starts_with("l.csv, row 1"), "{bad_utf8}");
    // Blank lines skipped, rows count lines of the file.
    assert_eq!(
        read_matrix_csv(b"\n1, 2\n\n3 ,4\n", "l.csv").unwrap(),
        ndarray::array![[1.0, 2.0], [3.0, 4.0]]
    );
}

#[test]
fn load_matrix_dispatches_on_the_extension_and_names_missing_files() {
    let d = std::env::temp_dir().join(format!("pwa-core-matrix-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let m = ndarray::array![[1.5, -2.0], [0.0, 3.25]];
    std::fs::write(
        d.join("m.NPY"),
        npy(1, "<f8", false, "(2, 2)", &bytes_of(&m, false, false)),
    )
    .unwrap();
    std::fs::write(d.join("m.txt"), "1.5,-2\n0,3.25\n").unwrap();
    assert_eq!(load_matrix(&d.join("m.NPY")).unwrap(), m);
    assert_eq!(load_matrix(&d.join("m.txt")).unwrap(), m);
    let e = load_matrix(&d.join("none.npy")).unwrap_err();
    assert!(matches!(e, CoreError::Io { .. }), "{e}");
    // The cause is the error's source, not repeated in its message.
    let source = std::error::Error::source(&e).unwrap().to_string();
    assert!(!e.to_string().contains(&source), "{e}");
}
