//! `pwa predict`: apply a model to new data.
//!
//! Both model forms: one-step prediction from measured outputs (the default) or free-run
//! simulation (`--simulate`), by the library calls [`pwa_core::PwaModel::predict_one_step`],
//! [`pwa_core::PwarxModel::simulate_trial`] and
//! [`pwa_core::PwaStateSpaceModel::simulate_trial`]. For a state-space model the state is
//! estimated from a window of measured outputs (pwa-core's one estimator, with the window
//! recorded in the model): for one-step prediction from y(t-w+1) .. y(t), for the free run
//! from the first w outputs of each trial.
//!
//! The data's columns and sample period default to those recorded in the model at
//! identification; `--inputs`, `--outputs`, `--trial-column`, `--time-column` and `--dt`
//! override them (and are required for a model file that records none).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use pwa_core::{CoreError, CsvSpec, Dataset, PwaModel, load_csv};

use crate::identify::{check_spec, csv_spec};
use crate::output;

/// The data options shared by `pwa predict` and `pwa classify`.
#[derive(clap::Args, Debug)]
pub struct DataArgs {
    /// Model written by `pwa identify` (JSON).
    #[arg(long, value_name = "FILE")]
    pub model: PathBuf,
    /// CSV file of trials; the first line names the columns.
    #[arg(long, value_name = "FILE")]
    pub data: PathBuf,
    /// Input column(s), comma-separated, in the model's input order [default: the columns
    /// recorded in the model].
    #[arg(long, value_delimiter = ',', value_name = "COLS")]
    pub inputs: Option<Vec<String>>,
    /// Output column(s), comma-separated, in the model's output order [default: the columns
    /// recorded in the model].
    #[arg(long, value_delimiter = ',', value_name = "COLS")]
    pub outputs: Option<Vec<String>>,
    /// Column holding the trial id [default: the one recorded in the model, else one trial].
    #[arg(long, value_name = "COL")]
    pub trial_column: Option<String>,
    /// Column holding time in seconds [default: the one recorded in the model, else none].
    #[arg(long, value_name = "COL")]
    pub time_column: Option<String>,
    /// Sample period in seconds [default: the model's, else 1 or inferred from the time
    /// column].
    #[arg(long, allow_negative_numbers = true)]
    pub dt: Option<f64>,
}

/// Arguments of `pwa predict`.
#[derive(clap::Args, Debug)]
pub struct PredictArgs {
    /// The model and the data.
    #[command(flatten)]
    pub data: DataArgs,
    /// Free-run simulation from each trial's first outputs instead of one-step prediction
    /// (a state-space model starts from the state estimated on the first w outputs).
    #[arg(long)]
    pub simulate: bool,
    /// Where to write the predictions: CSV with columns trial, t, mode and one per output.
    #[arg(short = 'o', long, value_name = "FILE")]
    pub output: PathBuf,
}

/// The model and its data, with the output column names used.
pub struct Loaded {
    /// The model.
    pub model: PwaModel,
    /// The data, checked against the model's p and q.
    pub data: Dataset,
    /// The output column names (for the header of predictions).
    pub outputs: Vec<String>,
}

/// Loads the model and the data of `args` (module docs for the column defaults).
pub fn load(args: &DataArgs) -> anyhow::Result<Loaded> {
    let model = PwaModel::load_json(&args.model)?;
    let recorded = model.data().cloned();
    let (p, q) = (model.n_inputs(), model.n_outputs());
    let pick =
        |given: &Option<Vec<String>>, rec: Option<&Vec<String>>, what: &str| match (given, rec) {
            (Some(g), _) => Ok(g.clone()),
            (None, Some(r)) => Ok(r.clone()),
            (None, None) => Err(anyhow::anyhow!(
                "{}: the model records no column names (written by an older version): give \
                 --{what}",
                args.model.display()
            )),
        };
    let inputs = pick(&args.inputs, recorded.as_ref().map(|r| &r.inputs), "inputs")?;
    let outputs = pick(
        &args.outputs,
        recorded.as_ref().map(|r| &r.outputs),
        "outputs",
    )?;
    let or_rec = |given: &Option<String>, rec: Option<&String>| given.clone().or(rec.cloned());
    let trial = or_rec(
        &args.trial_column,
        recorded.as_ref().and_then(|r| r.trial.as_ref()),
    );
    let time = or_rec(
        &args.time_column,
        recorded.as_ref().and_then(|r| r.time.as_ref()),
    );
    let dt = args.dt.or(recorded.as_ref().map(|r| r.dt));
    let spec: CsvSpec = csv_spec(&inputs, &outputs, &trial, &None, &time, dt);
    check_spec(&spec)?;
    let data = load_csv(&args.data, &spec).map_err(|e| {
        let missing = match (&e, &recorded) {
            (CoreError::CsvMissingColumn { column, .. }, Some(_)) => Some(column.clone()),
            _ => None,
        };
        match missing {
            Some(column) => anyhow::Error::new(e).context(format!(
                "column {column:?} is recorded in the model {} (override with --inputs, \
                 --outputs, --trial-column or --time-column)",
                args.model.display()
            )),
            None => e.into(),
        }
    })?;
    if data.n_inputs() != p || data.n_outputs() != q {
        bail!(
            "the model has {p} input(s) and {q} output(s), the columns name {} and {}",
            data.n_inputs(),
            data.n_outputs()
        );
    }
    Ok(Loaded {
        model,
        data,
        outputs,
    })
}

/// Checks the output file of `pwa predict` or `pwa classify` against the model and the data
/// (before either is read).
pub fn check_output(args: &DataArgs, out: &Path) -> anyhow::Result<()> {
    output::check(
        &[("-o", out)],
        &[
            ("--data", args.data.as_path()),
            ("--model", args.model.as_path()),
        ],
    )
}

/// Counts the non-finite predictions: the warning naming the first one, if any.
#[derive(Default)]
struct NonFinite {
    rows: usize,
    first: Option<(usize, usize)>,
}

impl NonFinite {
    fn see(&mut self, trial: usize, t: usize, y: impl IntoIterator<Item = f64>) {
        if y.into_iter().any(|v| !v.is_finite()) {
            self.rows += 1;
            self.first.get_or_insert((trial, t));
        }
    }

    fn warning(&self, total: usize, simulate: bool) -> Option<String> {
        let (k, t) = self.first?;
        Some(format!(
            "{} of {total} predicted rows are not finite, the first at trial {k}, t = {t}{}",
            self.rows,
            if simulate {
                ": the model diverges in free run"
            } else {
                ""
            }
        ))
    }
}

/// Runs `pwa predict`; returns the number of warnings printed.
pub fn run(args: PredictArgs) -> anyhow::Result<usize> {
    check_output(&args.data, &args.output)?;
    let Loaded {
        model,
        data,
        outputs,
    } = load(&args.data)?;
    let mut csv = String::from("trial,t,mode");
    for name in &outputs {
        write!(csv, ",{name}")?;
    }
    csv.push('\n');
    let mut bad = NonFinite::default();
    let mut total = 0;
    if args.simulate {
        for (k, trial) in data.trials().iter().enumerate() {
            let (first, modes, y) = match &model {
                PwaModel::Arx(m) => {
                    let sim = m.simulate_trial(trial)?;
                    (sim.first_time, sim.modes, sim.outputs)
                }
                PwaModel::StateSpace(m) => {
                    let sim = m
                        .simulate_trial(trial, None)
                        .with_context(|| format!("trial {k}"))?;
                    (0, sim.modes, sim.outputs)
                }
            };
            for (i, mode) in modes.iter().enumerate() {
                let t = first + i;
                bad.see(k, t, y.row(t).iter().copied());
                total += 1;
                write!(csv, "{k},{t},{mode}")?;
                for v in y.row(t) {
                    write!(csv, ",{v:?}")?;
                }
                csv.push('\n');
            }
        }
    } else {
        let pred = model.predict_one_step(&data)?;
        for (row, &(k, t)) in pred.origin.iter().enumerate() {
            bad.see(k, t, pred.outputs.row(row).iter().copied());
            total += 1;
            write!(csv, "{k},{t},{}", pred.modes[row])?;
            for v in pred.outputs.row(row) {
                write!(csv, ",{v:?}")?;
            }
            csv.push('\n');
        }
    }
    output::write_all(&[("-o", &args.output, csv.as_bytes())])?;
    let warnings: Vec<String> = bad.warning(total, args.simulate).into_iter().collect();
    Ok(crate::warn(&warnings))
}
