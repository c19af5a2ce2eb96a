//! `pwa identify`: CSV of trials in, PWA model (JSON) out.
//!
//! `--form io` (the default) runs the PWARX pipeline ([`pwa_ident::arx::identify`]);
//! `--form ss` runs the state-space pipeline ([`pwa_ident::ss::identify_ss`]). Both write the
//! same JSON model family ([`pwa_core::PwaModel`]). Options of one form given with the other
//! are rejected (exit 2) rather than silently ignored, so their defaults are applied here,
//! not by clap.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use pwa_core::{CsvSpec, DataColumns, PartitionDomain, PwaModel, RegressorSpec, load_csv};
use pwa_ident::IdentError;
use pwa_ident::arx::{ArxConfig, identify};
use pwa_ident::candidates::Sampling;
use pwa_ident::loss::LossKind;
use pwa_ident::ss::{SsConfig, identify_ss};
use pwa_ident::structure::Pipeline;

/// Model form.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Form {
    /// Input/output (PWARX) model, paper eq. 3-5.
    Io,
    /// State-space model, paper eq. 1-2 (subspace identification of segments).
    Ss,
}

/// Domain of the partition of a state-space model.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Domain {
    /// Regions of `[x; u]`, as the paper's eq. 2.
    StateInput,
    /// Regions of `x` only (the input does not switch modes).
    StateOnly,
}

/// Loss of the selection and of the refit.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Loss {
    /// Squared one-step residual (the paper's).
    Squared,
    /// Absolute one-step residual.
    Absolute,
    /// Huber loss with threshold --huber-delta.
    Huber,
}

/// Arguments of `pwa identify`.
#[derive(clap::Args, Debug)]
pub struct IdentifyArgs {
    /// CSV file of trials; the first line names the columns.
    #[arg(long, value_name = "FILE")]
    pub data: PathBuf,
    /// Input column(s), comma-separated (e.g. u1,u2).
    #[arg(long, value_delimiter = ',', required = true, value_name = "COLS")]
    pub inputs: Vec<String>,
    /// Output column(s), comma-separated (e.g. y1,y2).
    #[arg(long, value_delimiter = ',', required = true, value_name = "COLS")]
    pub outputs: Vec<String>,
    /// Model form: io (PWARX, options marked [io]) or ss (state space, options marked [ss]).
    #[arg(long, value_enum, default_value_t = Form::Io)]
    pub form: Form,
    /// [io] Number of past outputs in the regressor: y(t-1) .. y(t-na) [default: 1].
    #[arg(long, value_name = "NA")]
    pub na: Option<usize>,
    /// [io] Input terms u(t-nk) .. u(t-nk-nb) in the regressor (nb + 1 of them) [default: 0].
    #[arg(long, value_name = "NB")]
    pub nb: Option<usize>,
    /// [io] Input delay: the most recent input term is u(t-nk) (0 = the paper's eq. 4)
    /// [default: 0].
    #[arg(long, value_name = "NK")]
    pub nk: Option<usize>,
    /// The state-space options (boxed: keeps the subcommand enum small).
    #[command(flatten)]
    pub ss: Box<SsArgs>,
    /// Number of modes (submodels) s, at least 1; or `auto[:MAX]`: chosen from data among
    /// 1..=MAX (default 8) by trial-wise held-out one-step error (see docs/structure.md).
    #[arg(long, value_name = "S|auto[:MAX]")]
    pub modes: crate::path::ModesArg,
    /// [io] Nearest neighbours c of each local least-squares candidate [default: 2 (m + 1)].
    #[arg(long, value_name = "C")]
    pub neighbours: Option<usize>,
    /// [io] Use a seeded random subset of this many regressors as candidate centres
    /// [default: every regressor].
    #[arg(long, value_name = "N")]
    pub candidates: Option<usize>,
    /// [io] Seed of the random candidate subset [default: 0].
    #[arg(long, value_name = "SEED")]
    pub seed: Option<u64>,
    /// Outlier cost rho, in loss units (with --form ss: of the per-output normalized loss):
    /// observations no submodel explains below it are outliers [default: none].
    #[arg(long, value_name = "RHO")]
    pub outlier_cost: Option<f64>,
    /// [io] Loss of the selection and of the refit [default: squared]. (The ss loss is the
    /// squared, per-output normalized, window residual.)
    #[arg(long, value_enum, value_name = "LOSS")]
    pub loss: Option<Loss>,
    /// [io] Huber threshold in output units (with --loss huber) [default: 1].
    #[arg(long, value_name = "DELTA")]
    pub huber_delta: Option<f64>,
    /// Column holding the trial id; a change of value starts a new trial [default: one trial].
    #[arg(long, value_name = "COL")]
    pub trial_column: Option<String>,
    /// Column holding ground-truth modes (0-based), used only for the report [default: none].
    #[arg(long, value_name = "COL")]
    pub mode_column: Option<String>,
    /// Column holding time in seconds [default: none, samples are --dt apart].
    #[arg(long, value_name = "COL")]
    pub time_column: Option<String>,
    /// Sample period in seconds [default: 1, or inferred from --time-column].
    #[arg(long)]
    pub dt: Option<f64>,
    /// Where to write the model (JSON).
    #[arg(short = 'o', long, value_name = "FILE")]
    pub output: PathBuf,
    /// Also write the identification report (selection certificate, counts, outliers, timings)
    /// as JSON [default: none].
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,
    /// Also write the assignment of every observation (eq. 9) as CSV: columns trial, t, mode
    /// (the selected submodel explaining it; empty for an outlier), loss (its loss under that
    /// submodel, the outlier cost for an outlier), outlier (0/1), final_mode (the mode after
    /// the refit and partition) [default: none].
    #[arg(long, value_name = "FILE")]
    pub assignment: Option<PathBuf>,
    /// Set by `pwa path`: `-o` gets the path's table instead of a model.
    #[arg(skip)]
    pub table: crate::path::TableOutput,
}

/// Whether two paths name the same file (existing files compared after resolving links).
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(x), Ok(y)) => x == y,
        _ => a == b,
    }
}

/// Refuses outputs that would overwrite the data file (`what` names the option).
pub fn check_outputs(data: &Path, outputs: &[(&str, Option<&Path>)]) -> anyhow::Result<()> {
    for (what, path) in outputs {
        if let Some(p) = path
            && same_file(data, p)
        {
            bail!(
                "{what} {} is the data file given with --data: refusing to overwrite the input",
                p.display()
            );
        }
    }
    Ok(())
}

/// The description of the data recorded in the model.
fn data_columns(args: &IdentifyArgs, dt: f64) -> DataColumns {
    DataColumns {
        inputs: args.inputs.clone(),
        outputs: args.outputs.clone(),
        trial: args.trial_column.clone(),
        time: args.time_column.clone(),
        dt,
    }
}

/// Writes the assignment CSV (see `--assignment`).
pub(crate) fn write_assignment(
    path: &Path,
    origin: &[(usize, usize)],
    assignment: &[Option<usize>],
    loss: &[f64],
    final_mode: &[Option<usize>],
) -> anyhow::Result<()> {
    let mut csv = String::from("trial,t,mode,loss,outlier,final_mode\n");
    for (k, &(tr, t)) in origin.iter().enumerate() {
        let opt = |v: Option<usize>| v.map_or(String::new(), |v| v.to_string());
        writeln!(
            csv,
            "{tr},{t},{},{:?},{},{}",
            opt(assignment[k]),
            loss[k],
            u8::from(assignment[k].is_none()),
            opt(final_mode[k])
        )?;
    }
    std::fs::write(path, csv).with_context(|| format!("writing {}", path.display()))
}

/// Prints the library's warnings, one line each.
fn warn(warnings: &[String]) {
    for w in warnings {
        eprintln!("pwa: warning: {w}");
    }
}

/// The options of `pwa identify` that only `--form ss` uses (marked [ss] in --help).
#[derive(clap::Args, Debug)]
pub struct SsArgs {
    /// [ss] State dimension n, at least 1 (required with --form ss).
    #[arg(long, value_name = "N")]
    pub order: Option<usize>,
    /// [ss] Segment length K of the candidates: every K consecutive samples of a trial give
    /// one subspace model; K >= (2p + q + 2) (ceil(n / q) + 1) [default: 20].
    #[arg(long, value_name = "K")]
    pub segment: Option<usize>,
    /// [ss] Step between the starts of consecutive segments [default: 1].
    #[arg(long, value_name = "J")]
    pub stride: Option<usize>,
    /// [ss] Output window w of the state estimate in the loss (least squares through the
    /// candidate's observability matrix; w = 1 is C's pseudo-inverse); recorded in the model as
    /// the window that `pwa predict` and `pwa classify` estimate states with
    /// [default: ceil(n / q), the shortest that observes the state, when q >= n; 3 ceil(n / q)
    /// when q < n].
    #[arg(long, value_name = "W")]
    pub window: Option<usize>,
    /// [ss] Domain of the partition: state-input ([x; u], eq. 2) or state-only (x)
    /// [default: state-input].
    #[arg(long, value_enum, value_name = "DOMAIN")]
    pub partition_domain: Option<Domain>,
}

/// Builds the CSV spec shared by `identify` and `predict`.
pub fn csv_spec(
    inputs: &[String],
    outputs: &[String],
    trial: &Option<String>,
    mode: &Option<String>,
    time: &Option<String>,
    dt: Option<f64>,
) -> CsvSpec {
    CsvSpec {
        inputs: inputs.to_vec(),
        outputs: outputs.to_vec(),
        trial: trial.clone(),
        mode: mode.clone(),
        time: time.clone(),
        dt: dt.or(if time.is_none() { Some(1.0) } else { None }),
        ..CsvSpec::default()
    }
}

/// The options given on the command line that the other form does not use.
fn misplaced(args: &IdentifyArgs) -> Vec<&'static str> {
    let given = |present: bool, flag: &'static str| present.then_some(flag);
    match args.form {
        Form::Ss => [
            given(args.na.is_some(), "--na"),
            given(args.nb.is_some(), "--nb"),
            given(args.nk.is_some(), "--nk"),
            given(args.neighbours.is_some(), "--neighbours"),
            given(args.candidates.is_some(), "--candidates"),
            given(args.seed.is_some(), "--seed"),
            given(args.loss.is_some(), "--loss"),
            given(args.huber_delta.is_some(), "--huber-delta"),
        ],
        Form::Io => [
            given(args.ss.order.is_some(), "--order"),
            given(args.ss.segment.is_some(), "--segment"),
            given(args.ss.stride.is_some(), "--stride"),
            given(args.ss.window.is_some(), "--window"),
            given(args.ss.partition_domain.is_some(), "--partition-domain"),
            None,
            None,
            None,
        ],
    }
    .into_iter()
    .flatten()
    .collect()
}

/// The command-line option of a setting named by [`IdentError`], if it has one.
fn flag_of(setting: &str) -> Option<&'static str> {
    Some(match setting {
        "order" => "--order",
        "segment" => "--segment",
        "stride" => "--stride",
        "window" => "--window",
        "modes" => "--modes",
        "outlier_cost" => "--outlier-cost",
        "n_outputs" => "--outputs",
        _ => return None,
    })
}

/// Prefixes an identification error with the option it is about, when there is one.
fn name_option(err: IdentError) -> anyhow::Error {
    let flag = match &err {
        IdentError::InvalidSetting { name, .. } => flag_of(name),
        IdentError::TrialTooShort { setting, .. } => flag_of(setting),
        _ => None,
    };
    match flag {
        Some(flag) => anyhow::Error::new(err).context(flag),
        None => err.into(),
    }
}

/// Runs `pwa identify`.
pub fn run(args: IdentifyArgs) -> anyhow::Result<()> {
    let wrong = misplaced(&args);
    if !wrong.is_empty() {
        let (form, other) = match args.form {
            Form::Io => ("io", "ss"),
            Form::Ss => ("ss", "io"),
        };
        bail!(
            "{} only appl{} to --form {other}, not to --form {form}",
            wrong.join(", "),
            if wrong.len() == 1 { "ies" } else { "y" }
        );
    }
    check_outputs(
        &args.data,
        &[
            ("-o", Some(args.output.as_path())),
            ("--report", args.report.as_deref()),
            ("--assignment", args.assignment.as_deref()),
        ],
    )?;
    let spec = csv_spec(
        &args.inputs,
        &args.outputs,
        &args.trial_column,
        &args.mode_column,
        &args.time_column,
        args.dt,
    );
    if args.form == Form::Ss {
        return run_ss(&args, &spec);
    }
    let data = load_csv(&args.data, &spec)?;
    let regressors = RegressorSpec::new(
        args.na.unwrap_or(1),
        args.nb.unwrap_or(0),
        args.nk.unwrap_or(0),
    );
    let mut config = ArxConfig::new(regressors, args.modes.count());
    config.candidates.neighbours = args.neighbours;
    if let Some(count) = args.candidates {
        config.candidates.sampling = Sampling::Random {
            count,
            seed: args.seed.unwrap_or(0),
        };
    }
    config.select.outlier_cost = args.outlier_cost;
    config.loss = match args.loss.unwrap_or(Loss::Squared) {
        Loss::Squared => LossKind::Squared,
        Loss::Absolute => LossKind::Absolute,
        Loss::Huber => LossKind::Huber {
            delta: args.huber_delta.unwrap_or(1.0),
        },
    };
    if let crate::path::ModesArg::Auto(max) = args.modes {
        let columns = data_columns(&args, data.dt());
        return crate::path::identify_auto(&args, &data, Pipeline::Arx(config), max, columns);
    }
    let (model, report) = identify(&data, &config)?;
    let model = model.with_data(data_columns(&args, data.dt()))?;
    model.save_json(&args.output)?;
    if let Some(path) = &args.report {
        write_report(path, &report)?;
    }
    if let Some(path) = &args.assignment {
        write_assignment(
            path,
            &report.origin,
            &report.assignment,
            &report.assignment_loss,
            &report.modes,
        )?;
    }
    warn(&report.warnings);
    eprintln!(
        "pwa identify: {} modes, counts {:?}, {} outliers, {} candidates, integer cost {:.6e}, gap {:.2e}",
        model.n_modes(),
        report.counts,
        report.outliers.len(),
        report.n_candidates,
        report.selection.integer_cost,
        report.selection.gap
    );
    Ok(())
}

/// `pwa identify --form ss`: settings checked (against p and q from the column lists) before
/// the data are read, then [`identify_ss`].
fn run_ss(args: &IdentifyArgs, spec: &CsvSpec) -> anyhow::Result<()> {
    let Some(order) = args.ss.order else {
        bail!("--order: the state dimension n is required with --form ss");
    };
    let defaults = SsConfig::default();
    let config = SsConfig {
        order,
        segment: args.ss.segment.unwrap_or(defaults.segment),
        stride: args.ss.stride.unwrap_or(defaults.stride),
        window: args.ss.window,
        modes: args.modes.count(),
        outlier_cost: args.outlier_cost,
        partition_domain: match args.ss.partition_domain.unwrap_or(Domain::StateInput) {
            Domain::StateInput => PartitionDomain::StateInput,
            Domain::StateOnly => PartitionDomain::StateOnly,
        },
        ..defaults
    };
    config
        .validate(args.inputs.len(), args.outputs.len())
        .map_err(name_option)?;
    let data = load_csv(&args.data, spec)?;
    if let crate::path::ModesArg::Auto(max) = args.modes {
        let columns = data_columns(args, data.dt());
        return crate::path::identify_auto(args, &data, Pipeline::Ss(config), max, columns)
            .map_err(|e| match e.downcast::<IdentError>() {
                Ok(e) => name_option(e),
                Err(e) => e,
            });
    }
    let (model, report) = identify_ss(&data, &config).map_err(name_option)?;
    let n_modes = model.n_modes();
    PwaModel::StateSpace(model)
        .with_data(data_columns(args, data.dt()))?
        .save_json(&args.output)?;
    if let Some(path) = &args.report {
        write_report(path, &report)?;
    }
    if let Some(path) = &args.assignment {
        write_assignment(
            path,
            &report.observations,
            &report.selection.assignment,
            &report.assignment_loss,
            &report.labels,
        )?;
    }
    warn(&report.warnings);
    let mut counts = vec![0usize; n_modes];
    for &i in report.selection.assignment.iter().flatten() {
        counts[i] += 1;
    }
    let outliers = report.selection.assignment.len() - counts.iter().sum::<usize>();
    let truth = report
        .misclassification
        .map_or(String::new(), |m| format!(", misclassification {m:.4}"));
    eprintln!(
        "pwa identify: {n_modes} state-space modes, counts {counts:?}, {outliers} outliers, {} \
         candidates ({} segments skipped), window {}, integer cost {:.6e}, gap {:.2e}{truth}",
        report.n_candidates,
        report.skipped_segments,
        report.window,
        report.selection.integer_cost,
        report.selection.gap
    );
    Ok(())
}

fn write_report(path: &PathBuf, report: &impl serde::Serialize) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(report)?;
    std::fs::write(path, json).with_context(|| format!("writing {}", path.display()))
}
