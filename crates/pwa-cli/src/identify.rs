//! `pwa identify`: CSV of trials in, PWA model (JSON) out.
//!
//! `--form io` (the default) runs the PWARX pipeline ([`pwa_ident::arx::identify`]);
//! `--form ss` runs the state-space pipeline ([`pwa_ident::ss::identify_ss`]). Both write the
//! same JSON model family ([`pwa_core::PwaModel`]). Options of one form given with the other
//! are rejected (exit 2) rather than silently ignored, so their defaults are applied here,
//! not by clap.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::bail;
use pwa_core::{
    CoreError, CsvSpec, DataColumns, Dataset, PartitionDomain, PwaModel, RegressorSpec, load_csv,
};
use pwa_ident::IdentError;
use pwa_select::{SelectConfig, SelectError};

use crate::output;
use pwa_ident::arx::{ArxConfig, identify};
use pwa_ident::candidates::Sampling;
use pwa_ident::loss::LossKind;
use pwa_ident::order::Order;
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

/// Which sample intervals the held-out error of `--modes auto` / `--order auto` scores
/// (`pwa_ident::structure::SwitchIntervals`, docs/structure.md).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Switches {
    /// Leave out the intervals holding a switch when the partition is on the state only.
    Auto,
    /// Leave out the intervals holding a switch of any state-space partition.
    Exclude,
    /// Score every interval.
    Include,
}

impl Switches {
    /// The library's setting.
    pub fn setting(self) -> pwa_ident::structure::SwitchIntervals {
        match self {
            Switches::Auto => pwa_ident::structure::SwitchIntervals::Auto,
            Switches::Exclude => pwa_ident::structure::SwitchIntervals::Exclude,
            Switches::Include => pwa_ident::structure::SwitchIntervals::Include,
        }
    }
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
    /// [io] Number of past outputs in the regressor: y(t-1) .. y(t-na); or `auto[:MAX]`: chosen
    /// from data among 0..=MAX (default 2) with a fixed --modes (docs/structure.md) [default: 1].
    #[arg(long, value_name = "NA|auto[:MAX]")]
    pub na: Option<crate::path::OrderArg>,
    /// [io] Input terms u(t-nk) .. u(t-nk-nb) in the regressor (nb + 1 of them); or
    /// `auto[:MAX]`: chosen from data among 0..=MAX (default 2) [default: 0].
    #[arg(long, value_name = "NB|auto[:MAX]")]
    pub nb: Option<crate::path::OrderArg>,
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
    /// With --modes auto: how a held-out trial's one-step errors make its validation error:
    /// `mean` (the mean squared error), `median-capped:F` (each interval's error capped at F
    /// times the trial's median) or `one-mode-capped:F` (capped at F times the trial's error
    /// at s = 1) [default: median-capped:20 with --form io, mean with --form ss]
    /// (docs/structure.md, "Validation loss").
    #[arg(long, value_name = "LOSS")]
    pub validation_loss: Option<pwa_ident::structure::ValidationLoss>,
    /// With --modes auto: which standard error sets the one-standard-error rule's tolerance:
    /// `best-se` (the least error's) or `difference-se` (that of the difference between a
    /// candidate's error and the least) [default: difference-se with --form io, best-se with
    /// --form ss] (docs/structure.md, "The tolerance of the rule").
    #[arg(long, value_name = "RULE")]
    pub se_tolerance: Option<pwa_ident::structure::Tolerance>,
    /// [io] Nearest neighbours c of each local least-squares candidate [default: 2 (m + 1)].
    #[arg(long, value_name = "C")]
    pub neighbours: Option<usize>,
    /// [io] Use a seeded random subset of this many regressors as candidate centres
    /// [default: every regressor a candidate; above 2000 regressors most loss rows are left
    /// out and priced by the LP's duals, with the same certified optimum (docs/pwarx.md)].
    #[arg(long, value_name = "N")]
    pub candidates: Option<usize>,
    /// [io] Seed of the random candidate subset [default: 0].
    #[arg(long, value_name = "SEED")]
    pub seed: Option<u64>,
    /// [io] Regions that share a submodel: at most this many times, split a mode that no
    /// convex region holds into two convex pieces (e.g. 2; docs/pwarx.md) [default: 0, off].
    #[arg(long, value_name = "N")]
    pub region_splits: Option<usize>,
    /// Outlier cost rho, in loss units (with --form ss: of the per-output normalized loss):
    /// observations no submodel explains below it are outliers [default: none].
    #[arg(long, value_name = "RHO", allow_negative_numbers = true)]
    pub outlier_cost: Option<f64>,
    /// The selection's branch-and-bound limits (as `pwa select`).
    #[command(flatten)]
    pub limits: IntegerLimits,
    /// [io] Loss of the selection and of the refit [default: squared]. (The ss loss is the
    /// squared, per-output normalized, window residual.)
    #[arg(long, value_enum, value_name = "LOSS")]
    pub loss: Option<Loss>,
    /// [io] Huber threshold in output units (only with --loss huber) [default: 1].
    #[arg(long, value_name = "DELTA", allow_negative_numbers = true)]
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
    #[arg(long, allow_negative_numbers = true)]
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

/// The limits of the selection's branch-and-bound, shared by `pwa identify` and `pwa select`.
#[derive(clap::Args, Debug)]
pub struct IntegerLimits {
    /// Seconds the selection's branch-and-bound may spend proving the integer optimum when the
    /// LP relaxation is fractional (0 = off: the LP's rounded solution, status LpOptimal); at
    /// the limit the best integer solution is kept with its proved bound (status IntegerLimit)
    /// [default: 5].
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub integer_time_limit: Option<f64>,
    /// Node limit of the selection's branch-and-bound (>= 1; a deterministic limit)
    /// [default: 100000].
    #[arg(long, value_name = "N")]
    pub max_nodes: Option<usize>,
}

impl IntegerLimits {
    /// The limits given, over `config`.
    pub fn apply(&self, config: &mut SelectConfig) {
        if let Some(t) = self.integer_time_limit {
            config.integer_time_limit = t;
        }
        if let Some(n) = self.max_nodes {
            config.max_nodes = n;
        }
    }
}

/// The command-line option of a setting of the selection, if it has one.
pub fn select_flag(parameter: &str) -> Option<&'static str> {
    Some(match parameter {
        "modes" => "--modes",
        "outlier_cost" => "--outlier-cost",
        "gap_tolerance" => "--gap",
        "integer_time_limit" => "--integer-time-limit",
        "max_nodes" => "--max-nodes",
        _ => return None,
    })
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

/// The assignment CSV (see `--assignment`).
pub(crate) fn assignment_csv(
    origin: &[(usize, usize)],
    assignment: &[Option<usize>],
    loss: &[f64],
    final_mode: &[Option<usize>],
) -> anyhow::Result<String> {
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
    Ok(csv)
}

/// The options of `pwa identify` that only `--form ss` uses (marked [ss] in --help).
#[derive(clap::Args, Debug)]
pub struct SsArgs {
    /// [ss] State dimension n, at least 1 (required with --form ss); or `auto[:MAX]`: chosen
    /// from data among 1..=MAX (default 4) with a fixed --modes (docs/structure.md).
    #[arg(long, value_name = "N|auto[:MAX]")]
    pub order: Option<crate::path::OrderArg>,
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
    /// [ss] Half-width H of a moving average along time of every candidate's selection loss
    /// within each trial: the selection and the assignment see at sample t the mean loss over
    /// t - H ..= t + H (0: the per-sample loss of eq. 8; see docs/subspace.md, "Smoothed
    /// selection loss") [default: 0].
    #[arg(long, value_name = "H")]
    pub loss_smoothing: Option<usize>,
    /// [ss] Domain of the partition: state-input ([x; u], eq. 2) or state-only (x)
    /// [default: state-input].
    #[arg(long, value_enum, value_name = "DOMAIN")]
    pub partition_domain: Option<Domain>,
    /// [ss] With --modes auto or --order auto: leave out of the held-out error the sample
    /// intervals whose two end states lie in different regions (a guard crossed between
    /// samples): auto (only for a state-only partition), exclude, include [default: auto].
    #[arg(long, value_enum, value_name = "WHICH")]
    pub switch_intervals: Option<Switches>,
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

/// Checks the CSV spec before any data are read, naming the option of a bad setting.
pub fn check_spec(spec: &CsvSpec) -> anyhow::Result<()> {
    spec.validate().map_err(|e| match &e {
        CoreError::InvalidParameter { parameter, reason } => {
            let flag = match parameter.as_str() {
                "inputs" => "--inputs",
                "outputs" => "--outputs",
                "trial" => "--trial-column",
                "mode" => "--mode-column",
                "time" => "--time-column",
                "dt" => "--dt",
                _ => return e.into(),
            };
            anyhow::anyhow!("invalid {flag}: {reason}")
        }
        _ => e.into(),
    })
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
            given(args.region_splits.is_some(), "--region-splits"),
        ],
        Form::Io => [
            given(args.ss.order.is_some(), "--order"),
            given(args.ss.segment.is_some(), "--segment"),
            given(args.ss.stride.is_some(), "--stride"),
            given(args.ss.window.is_some(), "--window"),
            given(args.ss.partition_domain.is_some(), "--partition-domain"),
            given(args.ss.switch_intervals.is_some(), "--switch-intervals"),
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
        "n_outputs" => "--outputs",
        "neighbours" => "--neighbours",
        "sampling.count" => "--candidates",
        "loss.delta" => "--huber-delta",
        other => return select_flag(other),
    })
}

/// [`name_option`] for an error that may hold an [`IdentError`].
fn name_any(err: anyhow::Error, args: &IdentifyArgs) -> anyhow::Error {
    match err.downcast::<IdentError>() {
        Ok(e) => name_option(e, args),
        Err(e) => e,
    }
}

/// Names the option an identification error is about, when there is one: `invalid --modes:
/// ...`. `args` tells which options were given: an error about a default the user did not
/// set says so instead of naming the setting as if it had been passed.
fn name_option(err: IdentError, args: &IdentifyArgs) -> anyhow::Error {
    match &err {
        IdentError::InvalidSetting { name, reason }
        | IdentError::Select(SelectError::InvalidConfig {
            parameter: name,
            reason,
        }) => match flag_of(name) {
            Some("--neighbours") if args.neighbours.is_none() => anyhow::anyhow!(
                "the default number of nearest neighbours 2 (m + 1) (m = the regressor length) \
                 does not fit these data: {reason}; give --neighbours, fewer regressor terms \
                 (--na, --nb) or more data"
            ),
            Some(flag) => anyhow::anyhow!("invalid {flag}: {reason}"),
            None => err.into(),
        },
        IdentError::TrialTooShort { setting, .. } => match flag_of(setting) {
            Some(flag) => anyhow::Error::new(err).context(flag),
            None => err.into(),
        },
        _ => err.into(),
    }
}

/// The largest magnitude of a data value: beyond it, squares and sums of squares of the
/// identification's residuals and regressors can overflow to infinity.
const MAX_DATA_MAGNITUDE: f64 = 1e100;

/// Refuses data values too large to identify with (see [`MAX_DATA_MAGNITUDE`]) and
/// ground-truth modes that cannot be 0-based mode indices of these data (at least the number
/// of samples), naming the file, row and column.
fn check_data(data: &Dataset, args: &IdentifyArgs, path: &Path) -> anyhow::Result<()> {
    let total = data.n_samples();
    for (k, tr) in data.trials().iter().enumerate() {
        // The file row of sample t, when the trial's rows are contiguous.
        let row = |t: usize| match tr.source() {
            Some(s) if s.last_row + 1 - s.first_row == tr.len() => {
                format!("row {} (trial {k}, sample {t})", s.first_row + t)
            }
            Some(s) => format!("trial {k} ({s}), sample {t}"),
            None => format!("trial {k}, sample {t}"),
        };
        for (values, names) in [(tr.u(), &args.inputs), (tr.y(), &args.outputs)] {
            for ((t, j), v) in values.indexed_iter() {
                if v.abs() > MAX_DATA_MAGNITUDE {
                    bail!(
                        "{}: {}, column {:?}: {v:e} is too large to identify with (|value| > \
                         {MAX_DATA_MAGNITUDE:e}: squared residuals would overflow); rescale the \
                         column",
                        path.display(),
                        row(t),
                        names[j]
                    );
                }
            }
        }
        if let (Some(modes), Some(col)) = (tr.modes(), &args.mode_column)
            && let Some((t, m)) = modes.iter().enumerate().find(|&(_, &m)| m >= total)
        {
            bail!(
                "{}: {}, column {col:?} (--mode-column): ground-truth mode {m} is not a 0-based \
                 mode index of these data (at most {} for {total} samples)",
                path.display(),
                row(t),
                total - 1
            );
        }
    }
    Ok(())
}

/// Runs `pwa identify`; returns the number of warnings printed.
pub fn run(args: IdentifyArgs) -> anyhow::Result<usize> {
    if args.validation_loss.is_some() && !matches!(args.modes, crate::path::ModesArg::Auto(_)) {
        bail!(
            "--validation-loss: it chooses the held-out error of --modes auto; without it \
             there is none (--order, --na and --nb auto keep the mean)"
        );
    }
    if args.se_tolerance.is_some() && !matches!(args.modes, crate::path::ModesArg::Auto(_)) {
        bail!(
            "--se-tolerance: it sets the rule that chooses s under --modes auto; without it \
             there is no choice of s (--order, --na and --nb auto keep best-se)"
        );
    }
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
    let order_auto = [args.na, args.nb, args.ss.order]
        .iter()
        .any(|o| o.is_some_and(|o| o.is_auto()));
    if order_auto && matches!(args.modes, crate::path::ModesArg::Auto(_)) {
        bail!(
            "--modes auto with an order auto (--na, --nb or --order): choose one at a time, the \
             order at a fixed --modes S, then --modes auto at the chosen order"
        );
    }
    if args.huber_delta.is_some() && args.loss != Some(Loss::Huber) {
        bail!("--huber-delta is the threshold of --loss huber: give --loss huber, or drop it");
    }
    let spec = csv_spec(
        &args.inputs,
        &args.outputs,
        &args.trial_column,
        &args.mode_column,
        &args.time_column,
        args.dt,
    );
    check_spec(&spec)?;
    output::check(&outputs(&args), &[("--data", args.data.as_path())])?;
    if args.form == Form::Ss {
        return run_ss(&args, &spec);
    }
    let na = args.na.unwrap_or(crate::path::OrderArg::Fixed(1));
    let nb = args.nb.unwrap_or(crate::path::OrderArg::Fixed(0));
    let regressors = RegressorSpec::new(na.least(), nb.least(), args.nk.unwrap_or(0));
    let mut config = ArxConfig::new(regressors, args.modes.count());
    config.candidates.neighbours = args.neighbours;
    if let Some(n) = args.region_splits {
        config.max_region_splits = n;
    }
    if let Some(count) = args.candidates {
        config.candidates.sampling = Sampling::Random {
            count,
            seed: args.seed.unwrap_or(0),
        };
    }
    config.select.outlier_cost = args.outlier_cost;
    args.limits.apply(&mut config.select);
    config.loss = match args.loss.unwrap_or(Loss::Squared) {
        Loss::Squared => LossKind::Squared,
        Loss::Absolute => LossKind::Absolute,
        Loss::Huber => LossKind::Huber {
            delta: args.huber_delta.unwrap_or(1.0),
        },
    };
    config.validate().map_err(|e| name_option(e, &args))?;
    let data = load_csv(&args.data, &spec)?;
    check_data(&data, &args, &args.data)?;
    if na.is_auto() || nb.is_auto() {
        let (na_max, nb_max) = (na.max_or(2), nb.max_or(2));
        let mut orders: Vec<Order> = (0..=na_max)
            .flat_map(|a| (0..=nb_max).map(move |b| Order::Arx { na: a, nb: b }))
            .filter(|o| match o {
                Order::Arx { na: a, nb: b } => na.admits(*a) && nb.admits(*b),
                Order::State(_) => false,
            })
            .collect();
        orders.sort_by_key(|o| match o {
            Order::Arx { na, nb } => (na + nb, *na),
            Order::State(n) => (*n, 0),
        });
        let columns = data_columns(&args, data.dt());
        return crate::path::identify_order(&args, &data, Pipeline::Arx(config), &orders, columns)
            .map_err(|e| name_any(e, &args));
    }
    if let crate::path::ModesArg::Auto(max) = args.modes {
        let columns = data_columns(&args, data.dt());
        return crate::path::identify_auto(&args, &data, Pipeline::Arx(config), max, columns)
            .map_err(|e| name_any(e, &args));
    }
    let (model, report) = identify(&data, &config).map_err(|e| name_option(e, &args))?;
    let model = model.with_data(data_columns(&args, data.dt()))?;
    let assignment = match &args.assignment {
        Some(_) => Some(assignment_csv(
            &report.origin,
            &report.assignment,
            &report.assignment_loss,
            &report.modes,
        )?),
        None => None,
    };
    write_outputs(
        &args,
        &model,
        serde_json::to_string_pretty(&report)?,
        assignment,
    )?;
    let warnings = crate::warn(&report.warnings);
    eprintln!(
        "pwa identify: {} modes, counts {:?}, {} outliers, {} candidates, integer cost {:.6e}, gap {:.2e}",
        model.n_modes(),
        report.counts,
        report.outliers.len(),
        report.n_candidates,
        report.selection.integer_cost,
        report.selection.gap
    );
    Ok(warnings)
}

/// The output files of `pwa identify`, with their options.
fn outputs(args: &IdentifyArgs) -> Vec<output::Named<'_>> {
    let mut out = vec![("-o", args.output.as_path())];
    out.extend(args.report.as_deref().map(|p| ("--report", p)));
    out.extend(args.assignment.as_deref().map(|p| ("--assignment", p)));
    out.extend(args.table.plot.as_deref().map(|p| ("--plot", p)));
    out
}

/// Writes the model, and the report and assignment when asked for, all or nothing.
fn write_outputs(
    args: &IdentifyArgs,
    model: &PwaModel,
    report: String,
    assignment: Option<String>,
) -> anyhow::Result<()> {
    let model = model.to_json_string();
    let mut files = vec![("-o", args.output.as_path(), model.as_bytes())];
    if let Some(p) = &args.report {
        files.push(("--report", p.as_path(), report.as_bytes()));
    }
    if let (Some(p), Some(a)) = (&args.assignment, &assignment) {
        files.push(("--assignment", p.as_path(), a.as_bytes()));
    }
    output::write_all(&files)
}

/// `pwa identify --form ss`: settings checked (against p and q from the column lists) before
/// the data are read, then [`identify_ss`].
fn run_ss(args: &IdentifyArgs, spec: &CsvSpec) -> anyhow::Result<usize> {
    let Some(order_arg) = args.ss.order else {
        bail!("--order: the state dimension n is required with --form ss");
    };
    // With auto the settings are checked at n = 1, the least order tried.
    let order = if order_arg.is_auto() {
        1
    } else {
        order_arg.least()
    };
    let defaults = SsConfig::default();
    let mut select = SelectConfig::default();
    args.limits.apply(&mut select);
    let config = SsConfig {
        order,
        segment: args.ss.segment.unwrap_or(defaults.segment),
        stride: args.ss.stride.unwrap_or(defaults.stride),
        window: args.ss.window,
        loss_smoothing: args.ss.loss_smoothing.unwrap_or(defaults.loss_smoothing),
        modes: args.modes.count(),
        outlier_cost: args.outlier_cost,
        integer_time_limit: select.integer_time_limit,
        max_nodes: select.max_nodes,
        partition_domain: match args.ss.partition_domain.unwrap_or(Domain::StateInput) {
            Domain::StateInput => PartitionDomain::StateInput,
            Domain::StateOnly => PartitionDomain::StateOnly,
        },
        ..defaults
    };
    config
        .validate(args.inputs.len(), args.outputs.len())
        .map_err(|e| name_option(e, args))?;
    if args.ss.switch_intervals.is_some()
        && !order_arg.is_auto()
        && !matches!(args.modes, crate::path::ModesArg::Auto(_))
    {
        bail!(
            "--switch-intervals: it chooses what the held-out error of --modes auto or --order \
             auto scores; with a fixed --modes and --order there is no held-out error"
        );
    }
    let data = load_csv(&args.data, spec)?;
    check_data(&data, args, &args.data)?;
    if order_arg.is_auto() {
        let orders: Vec<Order> = (1..=order_arg.max_or(4)).map(Order::State).collect();
        let columns = data_columns(args, data.dt());
        return crate::path::identify_order(args, &data, Pipeline::Ss(config), &orders, columns)
            .map_err(|e| name_any(e, args));
    }
    if let crate::path::ModesArg::Auto(max) = args.modes {
        let columns = data_columns(args, data.dt());
        return crate::path::identify_auto(args, &data, Pipeline::Ss(config), max, columns)
            .map_err(|e| name_any(e, args));
    }
    let (model, report) = identify_ss(&data, &config).map_err(|e| name_option(e, args))?;
    let n_modes = model.n_modes();
    let model = PwaModel::StateSpace(model).with_data(data_columns(args, data.dt()))?;
    let assignment = match &args.assignment {
        Some(_) => Some(assignment_csv(
            &report.observations,
            &report.selection.assignment,
            &report.assignment_loss,
            &report.labels,
        )?),
        None => None,
    };
    write_outputs(
        args,
        &model,
        serde_json::to_string_pretty(&report)?,
        assignment,
    )?;
    let warnings = crate::warn(&report.warnings);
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
    Ok(warnings)
}
