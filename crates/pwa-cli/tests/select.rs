//! `pwa select` driven as a binary: .npy and CSV input, JSON output, and each bad-input case.

use std::path::PathBuf;
use std::process::Command;

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pwa-select-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A `.npy` v1 file of a 2-D f64 array; `values` in the order the header declares.
fn npy(shape: (usize, usize), fortran: bool, values: &[f64], descr: &str) -> Vec<u8> {
    let mut header = format!(
        "{{'descr': '{descr}', 'fortran_order': {}, 'shape': ({}, {}), }}",
        if fortran { "True" } else { "False" },
        shape.0,
        shape.1
    );
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

fn pwa(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pwa"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

// Candidates 0 and 2 explain observations {0, 1} and {2, 3}; candidate 1 is mediocre.
const ROWS: [[f64; 4]; 3] = [
    [0.0, 0.1, 5.0, 5.0],
    [1.0, 1.0, 1.0, 1.0],
    [5.0, 5.0, 0.2, 0.0],
];

#[test]
fn npy_c_and_fortran_and_csv_give_the_same_selection() {
    let d = dir("ok");
    let c: Vec<f64> = ROWS.iter().flatten().copied().collect();
    let f: Vec<f64> = (0..4)
        .flat_map(|j| (0..3).map(move |i| ROWS[i][j]))
        .collect();
    std::fs::write(d.join("c.npy"), npy((3, 4), false, &c, "<f8")).unwrap();
    std::fs::write(d.join("f.npy"), npy((3, 4), true, &f, "<f8")).unwrap();
    let csv: String = ROWS
        .iter()
        .map(|r| {
            r.iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(", ")
                + "\n"
        })
        .collect();
    std::fs::write(d.join("l.csv"), csv).unwrap();
    for (input, solver) in [
        ("c.npy", "exact"),
        ("f.npy", "dedicated"),
        ("l.csv", "auto"),
    ] {
        let out = d.join(format!("{input}.json"));
        let (code, stdout, stderr) = pwa(&[
            "select",
            "--loss",
            d.join(input).to_str().unwrap(),
            "--modes",
            "2",
            "--solver",
            solver,
            "-o",
            out.to_str().unwrap(),
        ]);
        assert_eq!(code, 0, "{stderr}");
        assert!(stdout.contains("selected rows: [0, 2]"), "{stdout}");
        assert!(stdout.contains("dual bound"), "{stdout}");
        let sel: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        assert_eq!(sel["selected"], serde_json::json!([0, 2]));
        assert_eq!(sel["assignment"], serde_json::json!([0, 0, 1, 1]));
        let cost = sel["integer_cost"].as_f64().unwrap();
        assert!((cost - 0.3).abs() < 1e-12);
        assert!(sel["lower_bound"].as_f64().unwrap() <= cost + 1e-12);
    }
    // With an outlier cost below every loss of observation 2 under candidate 0 alone (s = 1).
    let (code, stdout, _) = pwa(&[
        "select",
        "--loss",
        d.join("l.csv").to_str().unwrap(),
        "--modes",
        "1",
        "--outlier-cost",
        "0.5",
    ]);
    assert_eq!(code, 0);
    assert!(stdout.contains("outliers:      2"), "{stdout}");
}

fn expect_error(args: &[&str], needle: &str) {
    let (code, _, stderr) = pwa(args);
    assert_eq!(code, 2, "{stderr}");
    assert_eq!(
        stderr.trim().lines().count(),
        1,
        "one line expected: {stderr}"
    );
    assert!(stderr.contains(needle), "expected '{needle}' in: {stderr}");
}

#[test]
fn bad_inputs_exit_2_with_one_line() {
    let d = dir("bad");
    let p = |n: &str| d.join(n).to_str().unwrap().to_string();
    std::fs::write(d.join("nan.csv"), "1,2,3\n4,nan,6\n").unwrap();
    std::fs::write(d.join("text.csv"), "1,2,3\n4,x,6\n").unwrap();
    std::fs::write(d.join("ragged.csv"), "1,2,3\n4,5\n").unwrap();
    std::fs::write(d.join("ok.csv"), "1,2,3\n4,5,6\n").unwrap();
    std::fs::write(d.join("i4.npy"), npy((1, 2), false, &[1.0], "<i4")).unwrap();
    std::fs::write(d.join("short.npy"), npy((2, 2), false, &[1.0, 2.0], "<f8")).unwrap();
    let mut nan_npy = vec![1.0; 6];
    nan_npy[4] = f64::INFINITY;
    std::fs::write(d.join("inf.npy"), npy((2, 3), false, &nan_npy, "<f8")).unwrap();
    std::fs::write(d.join("junk.npy"), b"hello").unwrap();
    let s = |f: &str, m: &str| {
        vec![
            "select".to_string(),
            "--loss".to_string(),
            p(f),
            "--modes".to_string(),
            m.to_string(),
        ]
    };
    let run = |args: Vec<String>, needle: &str| {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        expect_error(&a, needle);
    };
    run(s("nan.csv", "1"), "row 2, column 2");
    run(s("text.csv", "1"), "row 2, column 2: \"x\" is not a number");
    run(s("ragged.csv", "1"), "row 2: 2 fields, row 1 has 3");
    run(
        s("missing.csv", "1"),
        "missing.csv: cannot read or write: No such file",
    );
    run(s("ok.csv", "0"), "modes");
    run(s("i4.npy", "1"), "dtype is '<i4'");
    run(s("short.npy", "1"), "needs 32");
    run(
        s("inf.npy", "1"),
        "row 2, column 2 (index [1, 1]): inf is not finite",
    );
    run(s("junk.npy", "1"), "not a .npy file");
    let mut neg = s("ok.csv", "1");
    neg.push("--outlier-cost=-1".to_string());
    run(neg, "invalid --outlier-cost: must be finite and > 0");
    // s larger than the number of candidates is fine.
    let (code, stdout, stderr) = pwa(&["select", "--loss", &p("ok.csv"), "--modes", "5"]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("selected rows: [0, 1]") || stdout.contains("selected rows: [0]"));
}

#[test]
fn help_documents_defaults() {
    let (code, stdout, _) = pwa(&["select", "--help"]);
    assert_eq!(code, 0);
    for needle in [
        "--loss",
        "--modes",
        "--outlier-cost",
        "--gap",
        "default: 0.000001",
        "auto",
    ] {
        assert!(stdout.contains(needle), "missing {needle} in {stdout}");
    }
}

/// `-o` naming the loss file (directly, through `./`, a symbolic or a hard link) is refused
/// before any work, and the file is left as it was.
#[test]
fn output_equal_to_the_input_is_refused() {
    let d = dir("same");
    let loss = d.join("l.csv");
    let text = "1,2,3\n4,5,6\n";
    std::fs::write(&loss, text).unwrap();
    let loss_s = loss.to_str().unwrap();
    let dotted = d.join(".").join("l.csv");
    let mut outs = vec![loss.clone(), dotted];
    #[cfg(unix)]
    {
        let link = d.join("link.json");
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(&loss, &link).unwrap();
        outs.push(link);
        let hard = d.join("hard.csv");
        let _ = std::fs::remove_file(&hard);
        std::fs::hard_link(&loss, &hard).unwrap();
        outs.push(hard);
    }
    for out in outs {
        let args = ["select", "--loss", loss_s, "--modes", "1", "-o"];
        let mut args: Vec<&str> = args.to_vec();
        args.push(out.to_str().unwrap());
        expect_error(
            &args,
            "is the file given with --loss: refusing to overwrite an input",
        );
        assert_eq!(std::fs::read_to_string(&loss).unwrap(), text);
    }
}

/// Options and the output are checked before the loss file is read: with a bad loss file and
/// a bad option (or an unwritable output), the option is what the error names.
#[test]
fn options_and_output_are_checked_before_the_data() {
    let d = dir("first");
    let bad = d.join("bad.csv");
    std::fs::write(&bad, "1,x\n").unwrap();
    let bad = bad.to_str().unwrap();
    expect_error(
        &["select", "--loss", bad, "--modes", "0"],
        "invalid --modes: must be at least 1",
    );
    expect_error(
        &["select", "--loss", bad, "--modes", "1", "--gap", "NaN"],
        "invalid --gap: must be finite and >= 0",
    );
    expect_error(
        &[
            "select",
            "--loss",
            bad,
            "--modes",
            "1",
            "--outlier-cost",
            "inf",
        ],
        "invalid --outlier-cost",
    );
    let nowhere = d.join("no-such-dir").join("sel.json");
    expect_error(
        &["select", "--loss", bad, "--modes", "1", "-o"]
            .into_iter()
            .chain([nowhere.to_str().unwrap()])
            .collect::<Vec<_>>(),
        "cannot be written",
    );
    assert!(!nowhere.exists());
    expect_error(
        &[
            "select",
            "--loss",
            bad,
            "--modes",
            "1",
            "-o",
            d.to_str().unwrap(),
        ],
        "is a directory",
    );
    // A writable new output is not left behind when the data are bad.
    let fresh = d.join("fresh.json");
    expect_error(
        &[
            "select",
            "--loss",
            bad,
            "--modes",
            "1",
            "-o",
            fresh.to_str().unwrap(),
        ],
        "\"x\" is not a number",
    );
    assert!(!fresh.exists());
}

/// The crashes of issue 15 through the binary: huge losses, a tiny outlier cost, an absurd
/// `.npy` shape.
#[test]
fn huge_losses_tiny_outlier_cost_and_absurd_shapes() {
    let d = dir("edge");
    let huge = d.join("huge.csv");
    std::fs::write(&huge, "1e308,1e308,1e308\n1e308,1e308,1e308\n").unwrap();
    let out = d.join("sel.json");
    for solver in ["dedicated", "exact", "auto"] {
        let (code, stdout, stderr) = pwa(&[
            "select",
            "--loss",
            huge.to_str().unwrap(),
            "--modes",
            "1",
            "--solver",
            solver,
            "-o",
            out.to_str().unwrap(),
        ]);
        assert_eq!(code, 0, "{stderr}");
        assert!(stdout.contains("selected rows: [0]"), "{stdout}");
        // 3e308 overflows f64: the cost is inf (null in JSON), the gap is proved 0.
        assert!(stdout.contains("integer cost:  inf"), "{stdout}");
        assert!(stdout.contains("status:        Optimal"), "{stdout}");
        let sel: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        assert_eq!(sel["gap"], serde_json::json!(0.0));
    }
    let ok = d.join("ok.csv");
    std::fs::write(&ok, "1,2,3\n4,5,6\n").unwrap();
    let (code, stdout, stderr) = pwa(&[
        "select",
        "--loss",
        ok.to_str().unwrap(),
        "--modes",
        "2",
        "--outlier-cost",
        "1e-20",
        "--solver",
        "dedicated",
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("selected rows: []"), "{stdout}");
    assert!(stdout.contains("outliers:      3"), "{stdout}");
    // Shape (2^62, 2): its size overflows, and the message says so (it said "needs 0").
    let big = d.join("big.npy");
    std::fs::write(&big, npy((1 << 62, 2), false, &[1.0], "<f8")).unwrap();
    expect_error(
        &["select", "--loss", big.to_str().unwrap(), "--modes", "1"],
        "shape (4611686018427387904, 2) of float64 is too large",
    );
}
