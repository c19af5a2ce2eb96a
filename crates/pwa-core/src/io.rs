//! Loading trials from CSV files, and dense matrices from `.npy` or headerless CSV files
//! ([`load_matrix`]).
//!
//! The first line is a header of column names; columns are picked by name. Rows are
//! numbered as lines of the file, 1-based, with the header as row 1 (the first data row is
//! row 2), which is what an editor or spreadsheet shows. Cells are trimmed of surrounding
//! whitespace. Every numeric cell must parse as a finite `f64`.
//!
//! Trials are split (a) where the value of the `trial` column changes, and (b) where the
//! `time` column jumps by more than `gap_factor * dt` or goes backwards (without a trial
//! column). See `docs/pwa-core.md` for the complete rules.

use std::io::Read;
use std::path::Path;

use ndarray::Array2;
use serde::{Deserialize, Serialize};

use crate::dataset::{Dataset, Trial};
use crate::error::{CoreError, Result, TrialSource};

mod matrix;
pub use matrix::{NpyError, load_matrix, read_matrix_csv, read_npy};

/// Which CSV columns hold what, and how to split and time the trials.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CsvSpec {
    /// Input column names, in the order of u's columns (p >= 1). Default: none (must be set).
    pub inputs: Vec<String>,
    /// Output column names, in the order of y's columns (q >= 1). Default: none (must be set).
    pub outputs: Vec<String>,
    /// Optional trial-id column (any text); a change of value starts a new trial.
    /// Default: `None`.
    pub trial: Option<String>,
    /// Optional ground-truth mode column (non-negative integers, 0-based). Default: `None`.
    pub mode: Option<String>,
    /// Optional time column (seconds). Default: `None`.
    pub time: Option<String>,
    /// Sample period in seconds. Default `None`: inferred from the time column as the median
    /// positive time step within trials. One of `dt` and `time` is required.
    pub dt: Option<f64>,
    /// A time step larger than `gap_factor * dt` starts a new trial; one smaller than
    /// `dt / gap_factor` is an error (irregular sampling). Must be > 1. Default 1.5.
    pub gap_factor: f64,
}

impl Default for CsvSpec {
    fn default() -> Self {
        CsvSpec {
            inputs: Vec::new(),
            outputs: Vec::new(),
            trial: None,
            mode: None,
            time: None,
            dt: None,
            gap_factor: 1.5,
        }
    }
}

impl CsvSpec {
    /// A spec with the given input and output columns and a fixed sample period.
    pub fn new(inputs: &[&str], outputs: &[&str], dt: f64) -> Self {
        CsvSpec {
            inputs: inputs.iter().map(|s| s.to_string()).collect(),
            outputs: outputs.iter().map(|s| s.to_string()).collect(),
            dt: Some(dt),
            ..CsvSpec::default()
        }
    }

    /// Checks the spec itself (before reading any data).
    pub fn validate(&self) -> Result<()> {
        if self.inputs.is_empty() {
            return Err(CoreError::invalid(
                "inputs",
                "at least one input column is required",
            ));
        }
        if self.outputs.is_empty() {
            return Err(CoreError::invalid(
                "outputs",
                "at least one output column is required",
            ));
        }
        let mut names: Vec<(&str, &str)> = Vec::new();
        for n in &self.inputs {
            names.push(("inputs", n));
        }
        for n in &self.outputs {
            names.push(("outputs", n));
        }
        for (role, n) in [
            ("trial", &self.trial),
            ("mode", &self.mode),
            ("time", &self.time),
        ] {
            if let Some(n) = n {
                names.push((role, n));
            }
        }
        for (i, (role, n)) in names.iter().enumerate() {
            if names[..i].iter().any(|(_, m)| m == n) {
                return Err(CoreError::invalid(
                    *role,
                    format!("column {n:?} is used more than once in the spec"),
                ));
            }
        }
        if let Some(dt) = self.dt
            && !(dt.is_finite() && dt > 0.0)
        {
            return Err(CoreError::invalid(
                "dt",
                format!("must be finite and > 0, got {dt}"),
            ));
        }
        if self.dt.is_none() && self.time.is_none() {
            return Err(CoreError::invalid(
                "dt",
                "give either dt or a time column to infer it from",
            ));
        }
        if !(self.gap_factor.is_finite() && self.gap_factor > 1.0) {
            return Err(CoreError::invalid(
                "gap_factor",
                format!("must be finite and > 1, got {}", self.gap_factor),
            ));
        }
        Ok(())
    }
}

/// Loads a dataset from the CSV file at `path`; errors name the file, row and column.
pub fn load_csv(path: &Path, spec: &CsvSpec) -> Result<Dataset> {
    let file = std::fs::File::open(path).map_err(|source| CoreError::Io {
        path: path.display().to_string(),
        source,
    })?;
    load_csv_reader(
        std::io::BufReader::new(file),
        &path.display().to_string(),
        spec,
    )
}

/// Loads a dataset from CSV text read from `reader`; `label` stands for the file name in
/// errors and trial sources.
pub fn load_csv_reader<R: Read>(mut reader: R, label: &str, spec: &CsvSpec) -> Result<Dataset> {
    spec.validate()?;
    let file = label.to_string();
    // Read whole, so that rows are numbered from byte offsets ([`Lines`]).
    let mut bytes = Vec::new();
    reader
        .read_to_end(&mut bytes)
        .map_err(|source| CoreError::Io {
            path: file.clone(),
            source,
        })?;
    let mut lines = Lines::new(&bytes);
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(bytes.as_slice());
    let header = rdr
        .headers()
        .map_err(|e| csv_error(&file, e, &mut lines))?
        .clone();
    if header.is_empty() || (header.len() == 1 && header[0].is_empty()) {
        return Err(CoreError::CsvEmpty { file });
    }
    let find = |name: &str| -> Result<usize> {
        let mut hits = header.iter().enumerate().filter(|(_, h)| *h == name);
        match (hits.next(), hits.next()) {
            (Some((i, _)), None) => Ok(i),
            (Some(_), Some(_)) => Err(CoreError::CsvDuplicateColumn {
                file: file.clone(),
                column: name.to_string(),
            }),
            (None, _) => Err(CoreError::CsvMissingColumn {
                file: file.clone(),
                column: name.to_string(),
                available: header.iter().collect::<Vec<_>>().join(", "),
            }),
        }
    };
    // Columns in the order the spec names them; each is (file column index, role).
    let in_cols = spec
        .inputs
        .iter()
        .map(|n| find(n))
        .collect::<Result<Vec<_>>>()?;
    let out_cols = spec
        .outputs
        .iter()
        .map(|n| find(n))
        .collect::<Result<Vec<_>>>()?;
    let trial_col = spec.trial.as_deref().map(find).transpose()?;
    let mode_col = spec.mode.as_deref().map(find).transpose()?;
    let time_col = spec.time.as_deref().map(find).transpose()?;

    // Check cells in the file's column order, so the first bad cell of a row is reported.
    #[derive(Clone, Copy)]
    enum Role {
        Input(usize),
        Output(usize),
        Mode,
        Time,
        Trial,
    }
    let mut checks: Vec<(usize, Role)> = Vec::new();
    checks.extend(
        in_cols
            .iter()
            .enumerate()
            .map(|(k, &c)| (c, Role::Input(k))),
    );
    checks.extend(
        out_cols
            .iter()
            .enumerate()
            .map(|(k, &c)| (c, Role::Output(k))),
    );
    checks.extend(mode_col.map(|c| (c, Role::Mode)));
    checks.extend(time_col.map(|c| (c, Role::Time)));
    checks.extend(trial_col.map(|c| (c, Role::Trial)));
    checks.sort_by_key(|&(c, _)| c);

    let (p, q) = (in_cols.len(), out_cols.len());
    let mut rows: Vec<Row> = Vec::new();
    // Row-major values of all rows: row k's inputs are u_all[k*p..(k+1)*p].
    let mut u_all: Vec<f64> = Vec::new();
    let mut y_all: Vec<f64> = Vec::new();
    let mut u_row = vec![0.0; p];
    let mut y_row = vec![0.0; q];
    let mut record = csv::StringRecord::new();
    loop {
        match rdr.read_record(&mut record) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => return Err(csv_error(&file, e, &mut lines)),
        }
        let row = record
            .position()
            .map_or(rows.len() + 2, |pos| lines.line_of(pos.byte()));
        if record.len() != header.len() {
            let column = if record.len() < header.len() {
                header[record.len()].to_string()
            } else {
                format!("<extra field {}>", header.len() + 1)
            };
            return Err(CoreError::CsvRaggedRow {
                file,
                row,
                column,
                expected: header.len(),
                found: record.len(),
            });
        }
        let mut mode = None;
        let mut time = None;
        let mut trial_id = None;
        for &(c, role) in &checks {
            let cell = &record[c];
            let column = || header[c].to_string();
            match role {
                Role::Input(k) => u_row[k] = parse_number(cell, &file, row, column)?,
                Role::Output(k) => y_row[k] = parse_number(cell, &file, row, column)?,
                Role::Time => time = Some(parse_number(cell, &file, row, column)?),
                Role::Mode => mode = Some(parse_mode(cell, &file, row, column)?),
                Role::Trial => trial_id = Some(cell.to_string()),
            }
        }
        u_all.extend_from_slice(&u_row);
        y_all.extend_from_slice(&y_row);
        rows.push(Row {
            line: row,
            mode,
            time,
            trial_id,
        });
    }
    if rows.is_empty() {
        return Err(CoreError::CsvNoData { file });
    }
    let dt = match spec.dt {
        Some(dt) => dt,
        None => infer_dt(&rows, &file, spec)?,
    };
    let blocks = split_trials(&rows, &file, spec, dt)?;
    let split_col = spec.trial.clone().or_else(|| spec.time.clone());
    let mut trials = Vec::with_capacity(blocks.len());
    for (start, end) in blocks {
        let block = &rows[start..end];
        let t_len = block.len();
        let u = Array2::from_shape_vec((t_len, p), u_all[start * p..end * p].to_vec())
            .expect("block of p-wide rows");
        let y = Array2::from_shape_vec((t_len, q), y_all[start * q..end * q].to_vec())
            .expect("block of q-wide rows");
        let modes = mode_col.map(|_| block.iter().map(|r| r.mode.unwrap_or(0)).collect());
        let source = TrialSource {
            file: file.clone(),
            first_row: block[0].line,
            last_row: block[t_len - 1].line,
            column: split_col.clone(),
            trial_id: block[0].trial_id.clone(),
        };
        trials.push(Trial::new(u, y, dt, modes)?.with_source(source));
    }
    Dataset::new(trials)
}

struct Row {
    line: usize,
    mode: Option<usize>,
    time: Option<f64>,
    trial_id: Option<String>,
}

/// 1-based line numbers of CSV records from their byte offsets. The csv crate's own line
/// count gives the first record after a blank line the blank's line number
/// (BurntSushi/rust-csv#208); a record's offset is where its parse began, so blank lines
/// (`\n`, `\r\n`, `\r`) there are skipped. Offsets must not decrease between calls.
pub(crate) struct Lines<'a> {
    bytes: &'a [u8],
    offset: usize,
    line: usize,
}

impl<'a> Lines<'a> {
    pub(crate) fn new(bytes: &'a [u8]) -> Self {
        Lines {
            bytes,
            offset: 0,
            line: 1,
        }
    }

    /// The line of the record whose parse began at byte `byte`.
    pub(crate) fn line_of(&mut self, byte: u64) -> usize {
        let len = self.bytes.len();
        let mut b = usize::try_from(byte).unwrap_or(len).min(len);
        while b < len && matches!(self.bytes[b], b'\n' | b'\r') {
            b += 1;
        }
        if b < self.offset {
            (self.offset, self.line) = (0, 1);
        }
        let seg = &self.bytes[self.offset..b];
        for (i, &c) in seg.iter().enumerate() {
            // "\r\n" counts once (at its "\n"), a lone "\r" once.
            if c == b'\n' || (c == b'\r' && seg.get(i + 1) != Some(&b'\n')) {
                self.line += 1;
            }
        }
        // (A "\r" at the end of the segment followed by "\n" is counted with that "\n".)
        if b > self.offset && self.bytes[b - 1] == b'\r' && self.bytes.get(b) == Some(&b'\n') {
            self.line -= 1;
        }
        self.offset = b;
        self.line
    }
}

fn csv_error(file: &str, e: csv::Error, lines: &mut Lines<'_>) -> CoreError {
    let row = e.position().map_or(0, |p| lines.line_of(p.byte()));
    if let csv::ErrorKind::Io(err) = e.kind() {
        return CoreError::Io {
            path: file.to_string(),
            source: std::io::Error::new(err.kind(), err.to_string()),
        };
    }
    CoreError::CsvParse {
        file: file.to_string(),
        row,
        message: e.to_string(),
    }
}

fn parse_number(cell: &str, file: &str, row: usize, column: impl Fn() -> String) -> Result<f64> {
    match cell.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(CoreError::CsvNonFinite {
            file: file.to_string(),
            row,
            column: column(),
            value: cell.to_string(),
        }),
        Err(_) => Err(CoreError::CsvNonNumeric {
            file: file.to_string(),
            row,
            column: column(),
            value: cell.to_string(),
        }),
    }
}

fn parse_mode(cell: &str, file: &str, row: usize, column: impl Fn() -> String) -> Result<usize> {
    if let Ok(m) = cell.parse::<usize>() {
        return Ok(m);
    }
    // Accept integral floats such as "2.0" (as written by some tools).
    match cell.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v < 1e15 => Ok(v as usize),
        _ => Err(CoreError::CsvBadMode {
            file: file.to_string(),
            row,
            column: column(),
            value: cell.to_string(),
        }),
    }
}

/// True if rows `a` and `b` (consecutive) have the same trial id (or there is no trial column).
fn same_id(a: &Row, b: &Row) -> bool {
    a.trial_id == b.trial_id
}

fn infer_dt(rows: &[Row], file: &str, spec: &CsvSpec) -> Result<f64> {
    let column = spec.time.clone().unwrap_or_default();
    let mut steps: Vec<f64> = rows
        .windows(2)
        .filter(|w| same_id(&w[0], &w[1]))
        .filter_map(|w| Some(w[1].time? - w[0].time?))
        .filter(|&s| s > 0.0)
        .collect();
    if steps.is_empty() {
        return Err(CoreError::CsvBadTime {
            file: file.to_string(),
            row: rows[0].line,
            column,
            reason:
                "cannot infer the sample period: no increasing time step within a trial (give dt)"
                    .into(),
        });
    }
    steps.sort_by(f64::total_cmp);
    let n = steps.len();
    let median = if n % 2 == 1 {
        steps[n / 2]
    } else {
        0.5 * (steps[n / 2 - 1] + steps[n / 2])
    };
    if !(median.is_finite() && median > 0.0) {
        return Err(CoreError::CsvBadTime {
            file: file.to_string(),
            row: rows[0].line,
            column,
            reason: format!("inferred sample period {median} is not finite and > 0 (give dt)"),
        });
    }
    Ok(median)
}

/// Splits rows into trials `[start, end)`; see the module docs.
fn split_trials(rows: &[Row], file: &str, spec: &CsvSpec, dt: f64) -> Result<Vec<(usize, usize)>> {
    let mut blocks = Vec::new();
    let mut start = 0;
    let mut seen: Vec<&str> = Vec::new();
    for k in 1..rows.len() {
        let (prev, cur) = (&rows[k - 1], &rows[k]);
        let mut new_trial = false;
        if !same_id(prev, cur) {
            new_trial = true;
            if let Some(id) = prev.trial_id.as_deref() {
                seen.push(id);
            }
            if let (Some(id), Some(col)) = (cur.trial_id.as_deref(), spec.trial.as_ref())
                && seen.contains(&id)
            {
                return Err(CoreError::CsvBadTrial {
                    file: file.to_string(),
                    row: cur.line,
                    column: col.clone(),
                    value: id.to_string(),
                });
            }
        } else if let (Some(t0), Some(t1), Some(col)) = (prev.time, cur.time, spec.time.as_ref()) {
            let step = t1 - t0;
            let bad = |reason: String| CoreError::CsvBadTime {
                file: file.to_string(),
                row: cur.line,
                column: col.clone(),
                reason,
            };
            if step > spec.gap_factor * dt {
                new_trial = true;
            } else if step < 0.0 && spec.trial.is_none() {
                // Time going back (e.g. restarting at 0) starts a new trial.
                new_trial = true;
            } else if step <= 0.0 {
                return Err(bad(format!(
                    "time {t1} does not increase (previous row has {t0})"
                )));
            } else if step < dt / spec.gap_factor {
                return Err(bad(format!(
                    "time step {step} is shorter than dt / gap_factor = {} (irregular sampling)",
                    dt / spec.gap_factor
                )));
            }
        }
        if new_trial {
            blocks.push((start, k));
            start = k;
        }
    }
    blocks.push((start, rows.len()));
    Ok(blocks)
}
