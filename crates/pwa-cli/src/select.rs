//! `pwa select`: the selection program (k-median LP relaxation) for a loss matrix from a file.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use pwa_select::{SelectConfig, SolverChoice};

/// Arguments of `pwa select`.
#[derive(clap::Args, Debug)]
pub struct SelectArgs {
    /// Loss matrix, N candidates (rows) x T observations (columns): `.npy` (little-endian f64,
    /// C or Fortran order) or CSV (numbers only, no header, one row per candidate).
    #[arg(long, value_name = "L.npy|L.csv")]
    pub loss: PathBuf,
    /// Maximum number of selected candidates s (>= 1).
    #[arg(long, value_name = "s")]
    pub modes: usize,
    /// Outlier cost rho (finite, > 0): a virtual candidate of constant loss, not counted in s.
    /// Default: none.
    #[arg(long, value_name = "rho")]
    pub outlier_cost: Option<f64>,
    /// Requested relative gap between the primal and the dual bound.
    #[arg(long, default_value_t = 1e-6)]
    pub gap: f64,
    /// Solver: auto (exact for N*T <= 5000, dedicated above), exact (Clarabel on the full LP),
    /// dedicated (column generation).
    #[arg(long, default_value = "auto", value_parser = ["auto", "exact", "dedicated"])]
    pub solver: String,
    /// Write the selection (with its certificate) as JSON to this file. Default: not written.
    #[arg(short = 'o', long, value_name = "selection.json")]
    pub output: Option<PathBuf>,
}

/// Runs `pwa select`: every option and the output path are checked before the loss file is
/// read, so that a mistake costs no computation and never overwrites the input.
pub fn run(args: SelectArgs) -> anyhow::Result<()> {
    let config = SelectConfig {
        modes: args.modes,
        outlier_cost: args.outlier_cost,
        gap_tolerance: args.gap,
        solver: match args.solver.as_str() {
            "exact" => SolverChoice::Exact,
            "dedicated" => SolverChoice::Dedicated,
            _ => SolverChoice::Auto,
        },
        ..SelectConfig::default()
    };
    config.validate().map_err(|e| match e {
        pwa_select::SelectError::InvalidConfig { parameter, reason } => {
            let flag = match parameter {
                "modes" => "--modes",
                "outlier_cost" => "--outlier-cost",
                "gap_tolerance" => "--gap",
                other => other,
            };
            anyhow::anyhow!("invalid {flag}: {reason}")
        }
        other => other.into(),
    })?;
    if let Some(out) = &args.output {
        check_output(out, &args.loss)?;
    }
    let loss = pwa_core::load_matrix(&args.loss)?;
    let sel = pwa_select::select(loss.view(), &config)
        .with_context(|| format!("selecting from {}", args.loss.display()))?;
    println!(
        "loss {} x {}, s = {}, solver {}",
        loss.nrows(),
        loss.ncols(),
        args.modes,
        sel.solver
    );
    println!("selected rows: {:?}", sel.selected);
    println!("integer cost:  {:.10e}", sel.integer_cost);
    println!("LP objective:  {:.10e}", sel.lp_objective);
    println!("dual bound:    {:.10e}", sel.lower_bound);
    println!("gap:           {:.3e} (LP gap {:.3e})", sel.gap, sel.lp_gap);
    println!("status:        {:?}", sel.status);
    println!("outliers:      {}", sel.outliers().len());
    println!(
        "time:          {:.3} s ({} passes, {} iterations)",
        sel.seconds, sel.passes, sel.iterations
    );
    if let Some(out) = &args.output {
        let json = serde_json::to_string_pretty(&sel)?;
        std::fs::write(out, json).with_context(|| format!("writing {}", out.display()))?;
    }
    Ok(())
}

/// Refuses an output that is the input file (also through a symbolic link) or a directory,
/// and checks that it can be written, before any work: an existing file is opened for writing
/// without truncating it, a new one is created and removed again.
fn check_output(out: &Path, input: &Path) -> anyhow::Result<()> {
    if same_file(out, input) {
        bail!(
            "-o {} is the loss file itself: refusing to overwrite an input",
            out.display()
        );
    }
    if out.is_dir() {
        bail!("-o {} is a directory, not a file", out.display());
    }
    let existed = out.exists();
    std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .open(out)
        .with_context(|| format!("-o {} cannot be written", out.display()))?;
    if !existed {
        std::fs::remove_file(out)
            .with_context(|| format!("-o {}: cannot remove the probe file", out.display()))?;
    }
    Ok(())
}

/// Whether `a` and `b` name the same file: equal canonical paths (symbolic links resolved),
/// or on Unix the same device and inode (hard links). A path that does not exist yet is
/// compared through its canonical parent directory.
fn same_file(a: &Path, b: &Path) -> bool {
    let canonical = |p: &Path| -> Option<PathBuf> {
        p.canonicalize().ok().or_else(|| {
            let parent = match p.parent() {
                Some(d) if !d.as_os_str().is_empty() => d.canonicalize().ok()?,
                _ => std::env::current_dir().ok()?,
            };
            Some(parent.join(p.file_name()?))
        })
    };
    if let (Some(x), Some(y)) = (canonical(a), canonical(b))
        && x == y
    {
        return true;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if let (Ok(x), Ok(y)) = (std::fs::metadata(a), std::fs::metadata(b)) {
            return x.dev() == y.dev() && x.ino() == y.ino();
        }
    }
    false
}
