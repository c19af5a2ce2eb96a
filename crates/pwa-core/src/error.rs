//! The single error type of pwa-core.
//!
//! CSV errors name the file, the 1-based row (the header line is row 1, so the first data
//! line is row 2) and the column, as a spreadsheet would show them. Shape and parameter errors
//! name the parameter that is wrong.

use std::fmt;

/// Where a trial came from in a CSV file, used to point errors at the user's data.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TrialSource {
    /// The file the trial was read from (as given to the loader, or a caller-chosen label).
    pub file: String,
    /// 1-based row of the trial's first sample (the header is row 1).
    pub first_row: usize,
    /// 1-based row of the trial's last sample.
    pub last_row: usize,
    /// Name of the column that split the trials (the trial-id or time column), if any.
    pub column: Option<String>,
    /// The value of the trial-id cell, if trials were split by a trial-id column.
    pub trial_id: Option<String>,
}

impl fmt::Display for TrialSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "file {}, rows {}..={}",
            self.file, self.first_row, self.last_row
        )?;
        if let Some(c) = &self.column {
            write!(f, ", column {c:?}")?;
        }
        if let Some(id) = &self.trial_id {
            write!(f, " = {id:?}")?;
        }
        Ok(())
    }
}

/// Renders an optional [`TrialSource`] as a suffix for error messages.
fn source_suffix(source: &Option<Box<TrialSource>>) -> String {
    match source {
        Some(s) => format!(" ({s})"),
        None => String::new(),
    }
}

/// Renders an optional file name as a prefix for error messages.
fn file_prefix(file: &Option<String>) -> String {
    match file {
        Some(f) => format!("{f}: "),
        None => String::new(),
    }
}

/// Every error pwa-core reports.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CoreError {
    /// The CSV file (or reader) has no header line at all.
    #[error("{file}: the CSV file is empty (no header row)")]
    CsvEmpty {
        /// The file.
        file: String,
    },
    /// The CSV file has a header but no data rows.
    #[error("{file}: the CSV file has a header (row 1) but no data rows")]
    CsvNoData {
        /// The file.
        file: String,
    },
    /// A column requested by the [`crate::io::CsvSpec`] is not in the header.
    #[error("{file}, row 1: missing column {column:?} (header has: {available})")]
    CsvMissingColumn {
        /// The file.
        file: String,
        /// The requested column name.
        column: String,
        /// The header's column names, comma separated.
        available: String,
    },
    /// The same column name appears twice in the header, so picking by name is ambiguous.
    #[error("{file}, row 1: column {column:?} appears more than once in the header")]
    CsvDuplicateColumn {
        /// The file.
        file: String,
        /// The duplicated column name.
        column: String,
    },
    /// A row has a different number of fields than the header.
    #[error(
        "{file}, row {row}: ragged row with {found} fields, the header has {expected} (column {column:?} is {})",
        if found < expected { "missing" } else { "unexpected" }
    )]
    CsvRaggedRow {
        /// The file.
        file: String,
        /// 1-based row (header = row 1).
        row: usize,
        /// The first column that is missing (short row), or `"<extra field k>"` (long row).
        column: String,
        /// Number of fields in the header.
        expected: usize,
        /// Number of fields in this row.
        found: usize,
    },
    /// A cell that must be numeric could not be parsed as a number.
    #[error("{file}, row {row}, column {column:?}: {value:?} is not a number")]
    CsvNonNumeric {
        /// The file.
        file: String,
        /// 1-based row (header = row 1).
        row: usize,
        /// The column name.
        column: String,
        /// The cell's text.
        value: String,
    },
    /// A numeric cell is NaN or infinite.
    #[error("{file}, row {row}, column {column:?}: {value:?} is not finite (NaN or infinity)")]
    CsvNonFinite {
        /// The file.
        file: String,
        /// 1-based row (header = row 1).
        row: usize,
        /// The column name.
        column: String,
        /// The cell's text.
        value: String,
    },
    /// A mode cell is not a non-negative integer.
    #[error("{file}, row {row}, column {column:?}: mode {value:?} is not a non-negative integer")]
    CsvBadMode {
        /// The file.
        file: String,
        /// 1-based row (header = row 1).
        row: usize,
        /// The column name.
        column: String,
        /// The cell's text.
        value: String,
    },
    /// A trial id reappears after other trials (trials must be contiguous blocks of rows).
    #[error(
        "{file}, row {row}, column {column:?}: trial {value:?} appears again after other trials (rows of a trial must be contiguous)"
    )]
    CsvBadTrial {
        /// The file.
        file: String,
        /// 1-based row (header = row 1).
        row: usize,
        /// The trial column name.
        column: String,
        /// The trial id.
        value: String,
    },
    /// The time column does not increase, or a sample period cannot be determined.
    #[error("{file}, row {row}, column {column:?}: {reason}")]
    CsvBadTime {
        /// The file.
        file: String,
        /// 1-based row (header = row 1).
        row: usize,
        /// The time column name.
        column: String,
        /// What is wrong.
        reason: String,
    },
    /// The CSV parser itself failed (invalid UTF-8, unbalanced quotes, ...).
    #[error("{file}, row {row}: cannot parse CSV: {message}")]
    CsvParse {
        /// The file.
        file: String,
        /// 1-based row (header = row 1), or 0 if unknown.
        row: usize,
        /// The parser's message.
        message: String,
    },
    /// Reading or writing a file failed (the reason is the [`std::error::Error::source`]).
    #[error("{path}: cannot read or write")]
    Io {
        /// The file.
        path: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A trial has too few samples for the requested regressor.
    #[error(
        "trial {trial}{} has {len} samples, but the regressor (na = {na}, nb = {nb}, nk = {nk}) needs at least {needed}",
        source_suffix(origin)
    )]
    TrialTooShort {
        /// 0-based index of the trial in the dataset.
        trial: usize,
        /// Where the trial came from, if it was loaded from CSV.
        origin: Option<Box<TrialSource>>,
        /// Number of samples in the trial.
        len: usize,
        /// Minimum number of samples needed (`max(na, nk + nb) + 1`).
        needed: usize,
        /// The regressor's na.
        na: usize,
        /// The regressor's nb.
        nb: usize,
        /// The regressor's nk.
        nk: usize,
    },
    /// Arrays that must agree in size do not.
    #[error("{parameter}: shape mismatch, expected {expected}, found {found}")]
    Shape {
        /// The parameter whose shape is wrong.
        parameter: String,
        /// The expected shape, in words.
        expected: String,
        /// The shape that was given.
        found: String,
    },
    /// A value that must be finite is NaN or infinite.
    #[error("{parameter}: entry {index} is not finite ({value})")]
    NonFinite {
        /// The parameter holding the value.
        parameter: String,
        /// Where in the parameter (e.g. `"[3, 1]"`).
        index: String,
        /// The offending value.
        value: f64,
    },
    /// A parameter is out of its allowed range.
    #[error("{parameter}: {reason}")]
    InvalidParameter {
        /// The parameter.
        parameter: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A computation on valid input gave a degenerate result (an unobservable state, a
    /// non-finite prediction, a failed factorization); says what and why.
    #[error("{what}: {reason}")]
    Degenerate {
        /// What was being computed.
        what: String,
        /// Why the result is degenerate.
        reason: String,
    },
    /// JSON could not be parsed or does not describe a valid model (the parser's message is
    /// the [`std::error::Error::source`]).
    #[error("{}invalid model JSON", file_prefix(file))]
    Json {
        /// The file, if the JSON was read from one.
        file: Option<String>,
        /// The underlying error.
        #[source]
        source: serde_json::Error,
    },
    /// A `.npy` file cannot be read as a 2-D matrix of float64 ([`crate::io::read_npy`]).
    #[error("{file}: {reason}")]
    Npy {
        /// The file.
        file: String,
        /// What is wrong.
        reason: crate::io::NpyError,
    },
    /// A headerless CSV matrix cannot be read ([`crate::io::read_matrix_csv`]).
    #[error("{file}{}: {reason}", matrix_place(*row, *column))]
    MatrixCsv {
        /// The file.
        file: String,
        /// 1-based row (line of the file), or 0 when it does not apply.
        row: usize,
        /// 1-based column, when one cell is at fault.
        column: Option<usize>,
        /// What is wrong.
        reason: String,
    },
    /// An entry of a matrix read from a file is NaN or infinite.
    #[error(
        "{file}, row {row}, column {column} (index [{}, {}]): {value} is not finite (every entry \
         must be a finite number)",
        row - 1,
        column - 1
    )]
    MatrixNonFinite {
        /// The file.
        file: String,
        /// 1-based row.
        row: usize,
        /// 1-based column.
        column: usize,
        /// The entry.
        value: f64,
    },
    /// The JSON's `format_version` is not one this library reads.
    #[error(
        "{}unsupported format_version {found}: this version of pwa-core reads format_version {supported}",
        file_prefix(file)
    )]
    UnsupportedFormatVersion {
        /// The file, if the JSON was read from one.
        file: Option<String>,
        /// The version found in the JSON.
        found: u64,
        /// The version this library reads.
        supported: u32,
    },
}

/// Renders an optional 1-based row and column of a headerless matrix file.
fn matrix_place(row: usize, column: Option<usize>) -> String {
    match (row, column) {
        (0, _) => String::new(),
        (r, None) => format!(", row {r}"),
        (r, Some(c)) => format!(", row {r}, column {c}"),
    }
}

/// pwa-core's result type.
pub type Result<T> = std::result::Result<T, CoreError>;

impl CoreError {
    /// Shorthand for [`CoreError::InvalidParameter`].
    pub fn invalid(parameter: impl Into<String>, reason: impl Into<String>) -> Self {
        CoreError::InvalidParameter {
            parameter: parameter.into(),
            reason: reason.into(),
        }
    }

    /// Shorthand for [`CoreError::Shape`].
    pub fn shape(
        parameter: impl Into<String>,
        expected: impl Into<String>,
        found: impl Into<String>,
    ) -> Self {
        CoreError::Shape {
            parameter: parameter.into(),
            expected: expected.into(),
            found: found.into(),
        }
    }
}

/// Checks that every entry of `values` is finite; names `parameter` and the index otherwise.
pub(crate) fn check_finite<'a, D: ndarray::Dimension>(
    parameter: &str,
    values: impl Into<ndarray::ArrayView<'a, f64, D>>,
) -> Result<()> {
    let values = values.into();
    for (idx, &v) in values.indexed_iter() {
        if !v.is_finite() {
            return Err(CoreError::NonFinite {
                parameter: parameter.to_string(),
                index: format!("{idx:?}"),
                value: v,
            });
        }
    }
    Ok(())
}
