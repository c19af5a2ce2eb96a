//! Fuzz harnesses: what is checked on one input by the fuzz targets (`fuzz/`, cargo-fuzz) and
//! by the corpus regression test (`tests/corpus.rs`, in CI, over the inputs of `corpus/`).
//!
//! Each harness feeds its bytes to one reader (or to the `pwa select` path) and panics only if
//! a property that must hold is broken: a reader returns `Ok` with a valid value or an `Err`
//! with a message naming where the input is wrong, and never panics itself. Run for an hour:
//! see `docs/hardening.md`.
//!
//! ```
//! // A CSV of trials, a model JSON, a .npy file, a loss matrix with selection settings:
//! pwa_fuzz::data_csv(b"u,y\n1,2\n3,4\n");
//! pwa_fuzz::model_json(b"{\"format_version\": 1, \"model\": 3}");
//! pwa_fuzz::npy(b"\x93NUMPY\x01\x00");
//! pwa_fuzz::select(b"\x02\x00\x01\x00\x001,2\n3,0\n");
//! ```

use ndarray::{Array1, Array2, ArrayView2};
use pwa_core::io::{read_matrix_csv, read_npy};
use pwa_core::{CsvSpec, Dataset, PwaModel, RegressorSpec, Trial, load_csv_reader};
use pwa_select::{RestrictedSolver, SelectConfig, SelectError, Selection, SolverChoice};

/// A harness: checks one input (panics only on a broken property).
pub type Harness = fn(&[u8]);

/// The fuzz targets, by name (as in `fuzz/fuzz_targets/` and the corpus directories).
pub const TARGETS: [(&str, Harness); 5] = [
    ("data_csv", data_csv),
    ("matrix_csv", matrix_csv),
    ("model_json", model_json),
    ("npy", npy),
    ("select", select),
];

/// Column specs the CSV harness reads with (the first byte picks one): plain, with trial and
/// mode columns, with a time column to infer `dt` from, and two inputs and outputs.
fn csv_spec(pick: u8) -> CsvSpec {
    let mut s = CsvSpec::new(&["u"], &["y"], 0.1);
    match pick % 4 {
        0 => {}
        1 => {
            s.trial = Some("trial".into());
            s.mode = Some("mode".into());
        }
        2 => {
            s.time = Some("time".into());
            s.dt = None;
        }
        _ => {
            s = CsvSpec::new(&["u", "v"], &["y", "z"], 0.01);
            s.trial = Some("trial".into());
            s.time = Some("time".into());
        }
    }
    s
}

/// The trial CSV reader ([`load_csv_reader`]): the first byte picks the column spec, the rest
/// is the file. On success the dataset is consistent and regressors can be asked of it.
pub fn data_csv(data: &[u8]) {
    let Some((&pick, text)) = data.split_first() else {
        return;
    };
    let spec = csv_spec(pick);
    match load_csv_reader(text, "fuzz.csv", &spec) {
        Ok(set) => {
            assert!(!set.trials().is_empty());
            for tr in set.trials() {
                assert!(!tr.is_empty());
                assert_eq!(tr.n_inputs(), spec.inputs.len());
                assert_eq!(tr.n_outputs(), spec.outputs.len());
                assert!(tr.u().iter().chain(tr.y().iter()).all(|x| x.is_finite()));
            }
            for reg in [RegressorSpec::new(1, 0, 0), RegressorSpec::new(2, 1, 1)] {
                if let Ok(r) = set.regressors(&reg) {
                    assert_eq!(r.dim(), reg.dim(spec.inputs.len(), spec.outputs.len()));
                }
            }
        }
        Err(e) => assert_message(&e.to_string(), "fuzz.csv"),
    }
}

/// The headerless matrix CSV reader ([`read_matrix_csv`]).
pub fn matrix_csv(data: &[u8]) {
    match read_matrix_csv(data, "fuzz.csv") {
        Ok(m) => check_matrix(&m),
        Err(e) => assert_message(&e.to_string(), "fuzz.csv"),
    }
}

/// The `.npy` reader ([`read_npy`]): on success the matrix is finite and its shape is the
/// header's (the data length was checked against it).
pub fn npy(data: &[u8]) {
    match read_npy(data, "fuzz.npy") {
        Ok(m) => check_matrix(&m),
        Err(e) => assert_message(&e.to_string(), "fuzz.npy"),
    }
}

/// The model JSON reader ([`PwaModel::from_json_str`]): on success the model round-trips
/// exactly through JSON, and one-step prediction and free-run simulation on a short trial of
/// its sizes return (a result or an error) without panicking.
pub fn model_json(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let model = match PwaModel::from_json_str(text) {
        Ok(m) => m,
        Err(e) => {
            assert!(!e.to_string().is_empty());
            return;
        }
    };
    let again = PwaModel::from_json_str(&model.to_json_string()).expect("a model re-reads");
    assert_eq!(again, model);
    assert!(model.n_modes() >= 1);
    match &model {
        PwaModel::Arx(m) => {
            let (p, q, t0) = (m.n_inputs, m.n_outputs, m.spec.first_time());
            // Sizes from the file: only exercise models whose trial is small.
            if p > 64 || q > 64 || t0 > 64 {
                return;
            }
            let t_len = t0 + 3;
            let u = Array2::from_shape_fn((t_len, p), |(t, j)| (t + j) as f64 * 0.5 - 1.0);
            let y = Array2::from_shape_fn((t_len, q), |(t, j)| (t * j) as f64 * 0.25);
            let trial = Trial::new(u, y, 0.1, None).expect("finite data");
            let set = Dataset::new(vec![trial.clone()]).expect("one trial");
            if let Ok(pred) = m.predict_one_step(&set) {
                assert!(pred.modes.iter().all(|&i| i < m.n_modes()));
            }
            if let Ok(sim) = m.simulate_trial(&trial) {
                assert_eq!(sim.outputs.dim(), (t_len, q));
                assert!(sim.modes.iter().all(|&i| i < m.n_modes()));
            }
        }
        PwaModel::StateSpace(m) => {
            let (n, p) = (m.n_states(), m.n_inputs());
            if n > 64 || p > 64 {
                return;
            }
            let u = Array2::from_shape_fn((4, p), |(t, j)| (t + j) as f64 - 1.5);
            if let Ok(sim) = m.simulate(Array1::zeros(n).view(), u.view()) {
                assert_eq!(sim.states.nrows(), 5);
                assert!(sim.modes.iter().all(|&i| i < m.n_modes()));
            }
        }
    }
}

/// The `pwa select` path: five bytes of settings (modes, outlier cost, solver, restricted
/// solver, matrix format), then the loss matrix as `.npy`, CSV, or raw little-endian f64
/// (rows of `1 + format / 3 % 8` columns). Settings are validated, the matrix read, and the
/// selection solved: it must be valid ([`check_selection`]) or an error that the input calls
/// for.
pub fn select(data: &[u8]) {
    if data.len() < 5 {
        return;
    }
    let (head, body) = data.split_at(5);
    const RHOS: [Option<f64>; 8] = [
        None,
        Some(1e-20),
        Some(0.5),
        Some(3.0),
        Some(1e308),
        Some(0.0),
        Some(f64::NAN),
        Some(5e-324),
    ];
    let mut cfg = SelectConfig::new(usize::from(head[0] % 8));
    cfg.outlier_cost = RHOS[usize::from(head[1] % 8)];
    cfg.solver = [
        SolverChoice::Auto,
        SolverChoice::Exact,
        SolverChoice::Dedicated,
    ][usize::from(head[2] % 3)];
    cfg.restricted_solver = [
        RestrictedSolver::CuttingPlane,
        RestrictedSolver::InteriorPoint,
        RestrictedSolver::Clarabel,
    ][usize::from(head[3] % 3)];
    // Deterministic limits (nodes, not seconds), so that a fuzz input replays the same way.
    cfg.integer_time_limit = 10.0;
    cfg.max_nodes = 200;
    let valid = cfg.validate().is_ok();
    let loss = match head[4] % 3 {
        0 => read_npy(body, "fuzz.npy"),
        1 => read_matrix_csv(body, "fuzz.csv"),
        _ => {
            let cols = 1 + usize::from(head[4] / 3 % 8);
            let values: Vec<f64> = body
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
                .collect();
            let rows = values.len() / cols;
            Ok(
                Array2::from_shape_vec((rows, cols), values[..rows * cols].to_vec())
                    .expect("rows x cols values"),
            )
        }
    };
    let Ok(loss) = loss else {
        return;
    };
    // Keep one run short: the solvers' cost grows with the matrix.
    if loss.len() > 600 {
        return;
    }
    let result = pwa_select::select(loss.view(), &cfg);
    check_outcome(loss.view(), &cfg, valid, result);
}

/// Checks the outcome of [`pwa_select::select`] on `loss` with `cfg` (`valid`: whether `cfg`
/// validates): a valid selection, or the error the input calls for. Clarabel may fail only on
/// a badly scaled matrix (finite losses spanning more than 25 decades), and only when it was
/// asked for explicitly (under `Auto` the dedicated solver takes over).
pub fn check_outcome(
    loss: ArrayView2<'_, f64>,
    cfg: &SelectConfig,
    valid: bool,
    result: Result<Selection, SelectError>,
) {
    let first_bad = loss
        .indexed_iter()
        .find(|(_, x)| !x.is_finite())
        .map(|(i, &x)| (i, x));
    match result {
        Ok(sel) => {
            assert!(valid, "accepted invalid settings {cfg:?}");
            assert!(first_bad.is_none(), "accepted a non-finite loss: {sel:?}");
            check_selection(loss, &sel, cfg.modes, cfg.outlier_cost);
        }
        Err(e) => {
            let msg = e.to_string();
            match e {
                SelectError::InvalidConfig { .. } => assert!(!valid, "{msg}"),
                SelectError::Empty { rows, cols } => {
                    assert!(valid && (rows == 0 || cols == 0), "{msg}");
                }
                SelectError::NonFiniteLoss { row, col, value } => {
                    assert!(valid, "{msg}");
                    let ((r0, c0), v0) = first_bad.expect("a non-finite loss");
                    // The first one in row-major order is named, with its row and column.
                    assert_eq!((row, col), (r0, c0), "{msg}");
                    assert_eq!(value.to_bits(), v0.to_bits());
                    assert!(msg.contains(&format!("row {row}, column {col}")), "{msg}");
                }
                SelectError::Solver(_) => {
                    assert!(valid && first_bad.is_none(), "{msg}");
                    assert_ne!(cfg.solver, SolverChoice::Auto, "Auto must fall back: {msg}");
                    let nz = loss
                        .iter()
                        .chain(cfg.outlier_cost.iter())
                        .map(|x| x.abs())
                        .filter(|&x| x > 0.0);
                    let (lo, hi) =
                        nz.fold((f64::INFINITY, 0.0f64), |(l, h), x| (l.min(x), h.max(x)));
                    assert!(hi / lo > 1e25, "solver failed on a tame matrix: {msg}");
                }
                other => panic!("unexpected error {other}"),
            }
        }
    }
}

/// A selection is valid: at most `s` distinct candidates, the eq. 9 assignment (ties with the
/// outlier cost are outliers), its cost recomputed here, and a certificate in order (bound <=
/// LP value <= integer cost up to rounding at the magnitude of the losses summed, gaps >= 0).
pub fn check_selection(loss: ArrayView2<'_, f64>, sel: &Selection, s: usize, rho: Option<f64>) {
    let (n, t) = loss.dim();
    assert!(sel.selected.len() <= s, "{sel:?}");
    assert!(sel.selected.windows(2).all(|w| w[0] < w[1]), "{sel:?}");
    assert!(sel.selected.iter().all(|&k| k < n), "{sel:?}");
    assert_eq!(sel.assignment.len(), t);
    let mut cost = 0.0;
    for j in 0..t {
        let best = sel
            .selected
            .iter()
            .map(|&k| loss[(k, j)])
            .fold(f64::INFINITY, f64::min);
        match sel.assignment[j] {
            Some(i) => {
                assert_eq!(loss[(sel.selected[i], j)], best, "{sel:?}");
                assert!(rho.is_none_or(|r| best < r), "{sel:?}");
                cost += best;
            }
            None => {
                let r = rho.expect("outliers only with an outlier cost");
                assert!(r <= best, "{sel:?}");
                cost += r;
            }
        }
    }
    // Rounding is relative to the magnitudes summed, not to the sum (losses may be negative).
    let magnitude: f64 = (0..t)
        .map(|j| {
            let col = loss.column(j).fold(0.0, |m: f64, x| m.max(x.abs()));
            col.max(rho.unwrap_or(0.0))
        })
        .sum();
    let slack = 1e-9 * magnitude;
    if cost.is_finite() {
        assert!(
            (cost - sel.integer_cost).abs() <= slack,
            "cost {cost}: {sel:?}"
        );
    } else {
        // The sum overflows f64: so does the reported cost.
        assert_eq!(sel.integer_cost, f64::INFINITY, "{sel:?}");
    }
    assert!(
        !sel.lower_bound.is_nan() && !sel.integer_bound.is_nan(),
        "{sel:?}"
    );
    assert!(sel.gap >= 0.0 && sel.lp_gap >= 0.0, "{sel:?}");
    assert!(sel.integer_bound <= sel.integer_cost, "{sel:?}");
    assert!(sel.lower_bound <= sel.integer_bound + slack, "{sel:?}");
    assert!(sel.lp_objective <= sel.integer_cost + slack, "{sel:?}");
}

/// A matrix read successfully is finite.
fn check_matrix(m: &Array2<f64>) {
    assert!(m.iter().all(|x| x.is_finite()));
}

/// An error message names the input (the file label).
fn assert_message(msg: &str, label: &str) {
    assert!(msg.contains(label), "error without the file name: {msg}");
}

/// A `.npy` version-`version` file with the given header values and data bytes.
pub fn npy_bytes(version: u8, descr: &str, fortran: bool, shape: &str, data: &[u8]) -> Vec<u8> {
    let mut header = format!(
        "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape}, }}",
        if fortran { "True" } else { "False" }
    );
    let pre = if version == 1 { 10 } else { 12 };
    while !(pre + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY".to_vec();
    out.extend_from_slice(&[version, 0]);
    if version == 1 {
        out.extend_from_slice(
            &u16::try_from(header.len())
                .unwrap_or(u16::MAX)
                .to_le_bytes(),
        );
    } else {
        out.extend_from_slice(
            &u32::try_from(header.len())
                .unwrap_or(u32::MAX)
                .to_le_bytes(),
        );
    }
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

fn f64_bytes(values: &[f64]) -> Vec<u8> {
    values.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// The seed inputs of every target, by target name: well-formed files of each kind and the
/// edge cases of issue 15 (huge and tiny numbers, absurd sizes and shapes, blank lines, bad
/// encodings). Deterministic; written by `examples/write_corpus.rs` to `corpus/`, where the
/// corpus regression test reads them (and checks that they are as generated) and a fuzzing run
/// starts from them.
pub fn seeds() -> Vec<(&'static str, String, Vec<u8>)> {
    let mut out: Vec<(&'static str, String, Vec<u8>)> = Vec::new();
    let mut add = |target: &'static str, name: &str, bytes: Vec<u8>| {
        out.push((target, name.to_string(), bytes));
    };
    // Trial CSV: the first byte picks the spec (see `csv_spec`).
    let csvs: [(&str, u8, &str); 16] = [
        ("plain", 0, "u,y\n1,2\n3,4\n5,6\n"),
        (
            "trial_mode",
            1,
            "trial,u,y,mode\na,1,2,0\na,2,3,1\nb,1,1,0\nb,0,2,1\n",
        ),
        (
            "time",
            2,
            "time,u,y\n0,1,2\n0.1,2,3\n0.2,3,4\n1.0,1,1\n1.1,2,2\n",
        ),
        (
            "two_by_two",
            3,
            "trial,time,u,v,y,z\n0,0,1,2,3,4\n0,0.01,1,2,3,4\n1,5,1,1,1,1\n",
        ),
        ("blank_lines", 0, "u,y\n1,2\n\n\n3,oops\n"),
        ("crlf", 0, "u,y\r\n1,2\r\n\r\n3,4\r\n"),
        ("cr_only", 0, "u,y\r1,2\r3,x\r"),
        ("ragged", 0, "u,y\n1\n"),
        ("nan", 0, "u,y\n1,NaN\n"),
        ("huge", 0, "u,y\n1e308,1e308\n-1e308,1e308\n"),
        (
            "mode_max",
            1,
            "trial,u,y,mode\na,1,2,18446744073709551615\na,1,2,1000000000\n",
        ),
        ("time_back", 2, "time,u,y\n0,1,2\n0.1,1,2\n0.05,1,2\n"),
        ("dup_header", 0, "u,u,y\n1,2,3\n"),
        ("header_only", 0, "u,y\n"),
        (
            "quoted",
            1,
            "trial,u,y,mode\n\"a\nb\",1,2,0\n\"a\nb\",1,x,0\n",
        ),
        (
            "trial_again",
            1,
            "trial,u,y,mode\na,1,2,0\nb,1,2,0\na,1,2,0\n",
        ),
    ];
    for (name, pick, text) in csvs {
        let mut b = vec![pick];
        b.extend_from_slice(text.as_bytes());
        add("data_csv", name, b);
    }
    add("data_csv", "bad_utf8", b"\x00u,y\n1,\xff\n".to_vec());
    // Matrix CSV.
    for (name, text) in [
        ("plain", "1,2,3\n4,5,6\n"),
        ("blank_lines", "1,2\n\n3,x\n"),
        ("ragged", "1,2\n3\n"),
        ("inf", "1,inf\n"),
        ("huge", "1e308,1e308,1e308\n1e308,1e308,1e308\n"),
        ("subnormal", "5e-324,0,-0\n"),
        ("empty", ""),
        ("spaces", " 1 , 2 \n 3 , 4 \n"),
    ] {
        add("matrix_csv", name, text.as_bytes().to_vec());
    }
    add("matrix_csv", "bad_utf8", b"1,\xff\n".to_vec());
    // Model JSON: a valid model of each form, and broken variants.
    let arx = arx_model();
    let json = arx.to_json_string();
    add("model_json", "arx", json.clone().into_bytes());
    add("model_json", "ss", ss_model().to_json_string().into_bytes());
    add(
        "model_json",
        "na_max",
        json.replacen("\"na\": 1", &format!("\"na\": {}", u64::MAX), 1)
            .into_bytes(),
    );
    add(
        "model_json",
        "nb_max",
        json.replacen("\"nb\": 0", &format!("\"nb\": {}", u64::MAX), 1)
            .into_bytes(),
    );
    add(
        "model_json",
        "version_2",
        json.replacen("\"format_version\": 1", "\"format_version\": 2", 1)
            .into_bytes(),
    );
    add(
        "model_json",
        "dim_mismatch",
        json.replacen("\"dim\": [\n", "\"dim\": [\n7,", 1)
            .into_bytes(),
    );
    add(
        "model_json",
        "not_a_model",
        b"{\"format_version\": 1, \"model\": 3}".to_vec(),
    );
    add("model_json", "empty", Vec::new());
    // .npy.
    let m = f64_bytes(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    let be: Vec<u8> = [1.0f64, 2.0].iter().flat_map(|x| x.to_be_bytes()).collect();
    add("npy", "v1_c", npy_bytes(1, "<f8", false, "(2, 3)", &m));
    add("npy", "v2_f", npy_bytes(2, "<f8", true, "(3, 2)", &m));
    add("npy", "v3_be", npy_bytes(3, ">f8", false, "(1, 2)", &be));
    add(
        "npy",
        "shape_2p62",
        npy_bytes(1, "<f8", false, "(4611686018427387904, 2)", &m),
    );
    add(
        "npy",
        "shape_max",
        npy_bytes(1, "<f8", false, "(18446744073709551615, 1)", &m),
    );
    add(
        "npy",
        "three_d",
        npy_bytes(1, "<f8", false, "(1, 2, 3)", &m),
    );
    add("npy", "int", npy_bytes(1, "<i4", false, "(2, 3)", &m));
    add("npy", "short", npy_bytes(1, "<f8", false, "(2, 4)", &m));
    add(
        "npy",
        "nan",
        npy_bytes(1, "<f8", true, "(1, 1)", &f64_bytes(&[f64::NAN])),
    );
    add(
        "npy",
        "truncated",
        b"\x93NUMPY\x02\x00\xff\xff\xff\xff{".to_vec(),
    );
    add("npy", "junk", b"hello".to_vec());
    // `pwa select`: settings bytes (modes, rho, solver, restricted, format), then the matrix.
    let huge = "1e308,1e308,1e308\n1e308,1e308,1e308\n";
    for (name, head, body) in [
        (
            "huge_dedicated",
            [1u8, 0, 2, 0, 1],
            huge.as_bytes().to_vec(),
        ),
        ("huge_exact", [1, 0, 1, 0, 1], huge.as_bytes().to_vec()),
        // (Fewer modes than candidates: s >= N is solved without the LP.)
        (
            "tiny_rho",
            [2, 1, 2, 0, 1],
            b"1,2,3\n4,5,6\n7,8,9\n".to_vec(),
        ),
        (
            "tiny_rho_exact",
            [2, 1, 1, 0, 1],
            b"1,2,3\n4,5,6\n7,8,9\n".to_vec(),
        ),
        (
            "subnormal_rho",
            [2, 7, 0, 1, 1],
            b"1e308,2\n3,1e-300\n".to_vec(),
        ),
        ("modes_zero", [0, 0, 0, 0, 1], b"1,2\n".to_vec()),
        (
            "npy",
            [2, 2, 0, 2, 0],
            npy_bytes(1, "<f8", false, "(2, 3)", &m),
        ),
        (
            "raw_specials",
            [2, 3, 2, 0, 2 + 3 * 2],
            f64_bytes(&[0.0, 1e308, 5e-324, -3.0, f64::MAX, 1.0, 2.0, 1e-20, 7.0]),
        ),
        (
            "raw_nan",
            [1, 0, 0, 0, 2 + 3],
            f64_bytes(&[1.0, f64::NAN, 2.0, 3.0]),
        ),
        (
            "range_300_decades",
            [1, 0, 0, 0, 1],
            b"1e300,2,1e300\n1e300,1e300,3\n1,1e300,1e300\n".to_vec(),
        ),
    ] {
        let mut b = head.to_vec();
        b.extend(body);
        add("select", name, b);
    }
    out
}

/// A small two-mode PWARX model (na = 1, nb = 0, nk = 0, one input and output).
fn arx_model() -> PwaModel {
    use pwa_core::{ArxSubmodel, Partition, PwarxModel};
    let theta =
        |a: f64, b: f64, c: f64| ArxSubmodel::new(ndarray::array![[a], [b], [c]]).expect("finite");
    let partition = Partition::new(
        ndarray::array![[0.0, 0.0], [1.0, 0.0]],
        ndarray::array![0.0, -1.0],
    )
    .expect("finite");
    PwarxModel::new(
        RegressorSpec::new(1, 0, 0),
        1,
        1,
        vec![theta(0.5, 1.0, 0.0), theta(-0.5, 0.2, 1.0)],
        partition,
    )
    .expect("consistent")
    .into()
}

/// A small two-mode state-space model (n = 2, p = 1, q = 1).
fn ss_model() -> PwaModel {
    use ndarray::array;
    use pwa_core::{Partition, PartitionDomain, PwaStateSpaceModel, StateSpaceSubmodel};
    let sub = |a: f64| {
        StateSpaceSubmodel::new(
            array![[a, 0.1], [0.0, 0.5]],
            array![[1.0], [0.0]],
            array![[1.0, 0.0]],
            array![[0.0]],
            array![0.0, 0.1],
            array![0.0],
        )
        .expect("consistent")
    };
    let partition =
        Partition::new(array![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], array![0.0, 0.0]).expect("finite");
    PwaStateSpaceModel::new(
        vec![sub(0.9), sub(-0.3)],
        partition,
        PartitionDomain::StateInput,
    )
    .expect("consistent")
    .into()
}
