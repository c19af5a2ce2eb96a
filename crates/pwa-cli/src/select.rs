//! `pwa select`: the selection program (k-median LP relaxation) for a loss matrix from a file.

use std::path::PathBuf;

use anyhow::Context;
use pwa_select::{SelectConfig, SolverChoice};

use crate::identify::{IntegerLimits, select_flag};
use crate::output;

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
    #[arg(long, value_name = "rho", allow_negative_numbers = true)]
    pub outlier_cost: Option<f64>,
    /// Requested relative gap between the primal and the dual bound.
    #[arg(long, default_value_t = 1e-6, allow_negative_numbers = true)]
    pub gap: f64,
    /// Solver: auto (exact for N*T <= 5000, dedicated above), exact (Clarabel on the full LP),
    /// dedicated (column generation).
    #[arg(long, default_value = "auto", value_parser = ["auto", "exact", "dedicated"])]
    pub solver: String,
    /// The branch-and-bound limits.
    #[command(flatten)]
    pub limits: IntegerLimits,
    /// Write the selection (with its certificate) as JSON to this file. Default: not written.
    #[arg(short = 'o', long, value_name = "selection.json")]
    pub output: Option<PathBuf>,
}

/// Runs `pwa select`: every option and the output path are checked before the loss file is
/// read, so that a mistake costs no computation and never overwrites the input.
pub fn run(args: SelectArgs) -> anyhow::Result<usize> {
    let mut config = SelectConfig {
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
    args.limits.apply(&mut config);
    config.validate().map_err(|e| match e {
        pwa_select::SelectError::InvalidConfig { parameter, reason } => {
            let flag = select_flag(parameter).unwrap_or(parameter);
            anyhow::anyhow!("invalid {flag}: {reason}")
        }
        other => other.into(),
    })?;
    if let Some(out) = &args.output {
        output::check(&[("-o", out)], &[("--loss", &args.loss)])?;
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
        output::write_all(&[("-o", out, json.as_bytes())])?;
    }
    Ok(0)
}
