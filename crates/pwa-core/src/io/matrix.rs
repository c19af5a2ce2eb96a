//! Reading a dense matrix of finite `f64` (a loss matrix, for `pwa select`) from a `.npy` file
//! or a headerless CSV file.
//!
//! `.npy` (NumPy's format, versions 1, 2 and 3): a 2-D array of little- or big-endian float64
//! (`<f8`, `>f8`), C or Fortran order. CSV: numbers only, no header, one matrix row per line,
//! every line with the same number of fields; blank lines are skipped. Either way every entry
//! must be finite; errors name the file, and the row and column (1-based, as an editor shows
//! them; `.npy` errors also give the 0-based index).

use std::path::Path;

use ndarray::{Array2, ShapeBuilder};

use crate::error::{CoreError, Result};

/// Why a `.npy` file cannot be read as a 2-D matrix of `f64`; carried by [`CoreError::Npy`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum NpyError {
    /// The file does not start with the `\x93NUMPY` magic string.
    #[error("not a .npy file (missing the \\x93NUMPY magic)")]
    NotNpy,
    /// A format version other than 1, 2 or 3.
    #[error("unsupported .npy format version {0} (1, 2 and 3 are read)")]
    UnsupportedVersion(u8),
    /// The file ends inside its preamble or header.
    #[error(".npy header truncated: it needs {needed} bytes, the file has {found}")]
    Truncated {
        /// Bytes the preamble and header need.
        needed: usize,
        /// Bytes in the file.
        found: usize,
    },
    /// The header is not ASCII/UTF-8 text.
    #[error(".npy header is not text")]
    HeaderNotText,
    /// A key of the header dictionary is missing.
    #[error(".npy header has no '{0}' key")]
    MissingKey(&'static str),
    /// A value of the header dictionary cannot be read.
    #[error(".npy header: unreadable {key} {text:?}")]
    BadValue {
        /// The key (`descr`, `fortran_order` or `shape`).
        key: &'static str,
        /// The text after the key.
        text: String,
    },
    /// The array's dtype is not float64.
    #[error(".npy dtype is '{0}', expected float64 ('<f8' or '>f8')")]
    Dtype(String),
    /// The array is not 2-D.
    #[error(".npy array has {} dimensions (shape {dims:?}), expected a 2-D matrix", dims.len())]
    NotMatrix {
        /// Its shape.
        dims: Vec<u64>,
    },
    /// The shape's size in bytes does not fit in memory's address space.
    #[error(".npy shape ({rows}, {cols}) of float64 is too large: its size overflows 2^63 bytes")]
    TooLarge {
        /// Rows of the shape.
        rows: u64,
        /// Columns of the shape.
        cols: u64,
    },
    /// The data after the header is not the size the shape needs.
    #[error(".npy data has {found} bytes, shape ({rows}, {cols}) of float64 needs {needed}")]
    DataLength {
        /// Rows of the shape.
        rows: usize,
        /// Columns of the shape.
        cols: usize,
        /// Bytes the shape needs (`rows * cols * 8`).
        needed: usize,
        /// Bytes of data present.
        found: usize,
    },
}

/// Reads a matrix from `path`: `.npy` if its extension is `npy` (any case), CSV otherwise.
pub fn load_matrix(path: &Path) -> Result<Array2<f64>> {
    let label = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| CoreError::Io {
        path: label.clone(),
        source,
    })?;
    let is_npy = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("npy"));
    if is_npy {
        read_npy(&bytes, &label)
    } else {
        read_matrix_csv(&bytes, &label)
    }
}

/// Parses the bytes of a `.npy` file holding a 2-D float64 array; `label` names the file in
/// errors ([`CoreError::Npy`], or [`CoreError::MatrixNonFinite`] for a NaN or infinite entry).
pub fn read_npy(bytes: &[u8], label: &str) -> Result<Array2<f64>> {
    let err = |reason| CoreError::Npy {
        file: label.to_string(),
        reason,
    };
    let (rows, cols, fortran, big_endian, data) = parse_npy(bytes).map_err(err)?;
    let values: Vec<f64> = data
        .chunks_exact(8)
        .map(|c| {
            let b: [u8; 8] = [c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]];
            if big_endian {
                f64::from_be_bytes(b)
            } else {
                f64::from_le_bytes(b)
            }
        })
        .collect();
    if let Some(i) = values.iter().position(|x| !x.is_finite()) {
        // Storage order: C is row-major, Fortran column-major.
        let (r, c) = if fortran {
            (i % rows, i / rows)
        } else {
            (i / cols, i % cols)
        };
        return Err(CoreError::MatrixNonFinite {
            file: label.to_string(),
            row: r + 1,
            column: c + 1,
            value: values[i],
        });
    }
    let shape = if fortran {
        (rows, cols).f()
    } else {
        (rows, cols).into_shape_with_order()
    };
    Ok(Array2::from_shape_vec(shape, values).expect("length checked against the shape"))
}

/// Rows, columns, Fortran order, big-endian, and the data bytes of a `.npy` file.
fn parse_npy(bytes: &[u8]) -> std::result::Result<(usize, usize, bool, bool, &[u8]), NpyError> {
    if bytes.len() < 8 || &bytes[..6] != b"\x93NUMPY" {
        return Err(NpyError::NotNpy);
    }
    let truncated = |needed| NpyError::Truncated {
        needed,
        found: bytes.len(),
    };
    let (hlen, start): (usize, usize) = match bytes[6] {
        1 => {
            let b = bytes.get(8..10).ok_or(truncated(10))?;
            (usize::from(u16::from_le_bytes([b[0], b[1]])), 10)
        }
        2 | 3 => {
            let b = bytes.get(8..12).ok_or(truncated(12))?;
            let len = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            (usize::try_from(len).map_err(|_| truncated(usize::MAX))?, 12)
        }
        v => return Err(NpyError::UnsupportedVersion(v)),
    };
    let end = start.checked_add(hlen).ok_or(truncated(usize::MAX))?;
    let header = bytes.get(start..end).ok_or(truncated(end))?;
    let header = std::str::from_utf8(header).map_err(|_| NpyError::HeaderNotText)?;
    let value = |key: &'static str| -> std::result::Result<&str, NpyError> {
        let quoted = [format!("'{key}'"), format!("\"{key}\"")];
        let (i, k) = quoted
            .iter()
            .find_map(|q| header.find(q.as_str()).map(|i| (i, q.len())))
            .ok_or(NpyError::MissingKey(key))?;
        let rest = header[i + k..].trim_start();
        rest.strip_prefix(':')
            .map(str::trim_start)
            .ok_or_else(|| NpyError::BadValue {
                key,
                text: rest.chars().take(40).collect(),
            })
    };
    let bad = |key: &'static str, text: &str| NpyError::BadValue {
        key,
        text: text.chars().take(40).collect(),
    };
    let descr_text = value("descr")?;
    let descr = descr_text
        .split(['\'', '"'])
        .nth(1)
        .ok_or_else(|| bad("descr", descr_text))?;
    let big_endian = match descr {
        "<f8" | "f8" | "=f8" => false,
        ">f8" => true,
        other => return Err(NpyError::Dtype(other.chars().take(40).collect())),
    };
    let fortran_text = value("fortran_order")?;
    let fortran = if fortran_text.starts_with("True") {
        true
    } else if fortran_text.starts_with("False") {
        false
    } else {
        return Err(bad("fortran_order", fortran_text));
    };
    let shape_text = value("shape")?;
    let inner = shape_text
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| bad("shape", shape_text))?;
    let dims: Vec<u64> = inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<u64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| bad("shape", shape_text))?;
    let &[rows, cols] = dims.as_slice() else {
        return Err(NpyError::NotMatrix { dims });
    };
    let too_large = NpyError::TooLarge { rows, cols };
    let (r, c) = (
        usize::try_from(rows).map_err(|_| too_large.clone())?,
        usize::try_from(cols).map_err(|_| too_large.clone())?,
    );
    let needed = r
        .checked_mul(c)
        .and_then(|e| e.checked_mul(8))
        .filter(|&b| b <= isize::MAX as usize)
        .ok_or(too_large)?;
    let data = &bytes[end..];
    if data.len() != needed {
        return Err(NpyError::DataLength {
            rows: r,
            cols: c,
            needed,
            found: data.len(),
        });
    }
    Ok((r, c, fortran, big_endian, data))
}

/// Parses a headerless CSV of numbers: one matrix row per line, the same number of fields on
/// every line, every entry finite; blank lines are skipped. `label` names the file in errors
/// ([`CoreError::MatrixCsv`], [`CoreError::MatrixNonFinite`]); rows count the file's lines.
pub fn read_matrix_csv(bytes: &[u8], label: &str) -> Result<Array2<f64>> {
    let err = |row: usize, column: Option<usize>, reason: String| CoreError::MatrixCsv {
        file: label.to_string(),
        row,
        column,
        reason,
    };
    let mut lines = super::Lines::new(bytes);
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(bytes);
    let mut values = Vec::new();
    let mut first: Option<(usize, usize)> = None;
    let mut rows = 0usize;
    let mut record = csv::StringRecord::new();
    loop {
        match reader.read_record(&mut record) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => {
                let row = e.position().map_or(0, |p| lines.line_of(p.byte()));
                return Err(err(row, None, format!("cannot parse CSV: {e}")));
            }
        }
        let line = record
            .position()
            .map_or(rows + 1, |p| lines.line_of(p.byte()));
        if record.len() == 1 && record[0].is_empty() {
            continue;
        }
        match first {
            None => first = Some((line, record.len())),
            Some((l0, c)) if c != record.len() => {
                return Err(err(
                    line,
                    None,
                    format!("{} fields, row {l0} has {c}", record.len()),
                ));
            }
            _ => {}
        }
        for (j, field) in record.iter().enumerate() {
            let x: f64 = field
                .parse()
                .map_err(|_| err(line, Some(j + 1), format!("{field:?} is not a number")))?;
            if !x.is_finite() {
                return Err(CoreError::MatrixNonFinite {
                    file: label.to_string(),
                    row: line,
                    column: j + 1,
                    value: x,
                });
            }
            values.push(x);
        }
        rows += 1;
    }
    let Some((_, cols)) = first else {
        return Err(err(0, None, "the CSV file has no rows".into()));
    };
    Ok(Array2::from_shape_vec((rows, cols), values).expect("rows of equal length"))
}
