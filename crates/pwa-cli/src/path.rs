//! `pwa identify --modes auto[:MAX]` and `pwa path`: the number of modes from data
//! ([`pwa_ident::structure::modes_path`]): the certified selection cost, the held-out one-step
//! error and the criterion at every `s = 1..=MAX`, and the suggested `s`.

use std::fmt::Write as _;
use std::path::Path;
use std::str::FromStr;

use anyhow::{Context, bail};
use pwa_core::{DataColumns, Dataset};
use pwa_ident::IdentError;
use pwa_ident::structure::{
    ModesChoice, ModesPath, Pipeline, PipelineReport, StructureConfig, modes_path,
};

/// `--modes`: a number of modes, or `auto[:MAX]` (chosen from data among `1..=MAX`, default
/// MAX 8).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModesArg {
    /// Exactly this many modes.
    Fixed(usize),
    /// Chosen from data, at most this many.
    Auto(usize),
}

impl ModesArg {
    /// The fixed number, or 1 for `auto` (the settings are then checked at s = 1).
    pub fn count(self) -> usize {
        match self {
            ModesArg::Fixed(s) => s,
            ModesArg::Auto(_) => 1,
        }
    }
}

impl FromStr for ModesArg {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        let number = |t: &str, what: &str| -> Result<usize, String> {
            match t.parse::<usize>() {
                Ok(0) => Err(format!("{what} must be at least 1, got 0")),
                Ok(n) => Ok(n),
                Err(_) => Err(format!(
                    "{what} must be a whole number >= 1, got {t:?} (use a number of modes, \
                     `auto` or `auto:MAX`)"
                )),
            }
        };
        match text.strip_prefix("auto") {
            Some("") => Ok(ModesArg::Auto(StructureConfig::default().max_modes)),
            Some(rest) => match rest.strip_prefix(':') {
                Some(max) => number(max, "MAX of auto:MAX").map(ModesArg::Auto),
                None => Err(format!("expected `auto` or `auto:MAX`, got {text:?}")),
            },
            // A fixed 0 is the library's to reject (its message names the setting `modes`).
            None if text == "0" => Ok(ModesArg::Fixed(0)),
            None => number(text, "the number of modes").map(ModesArg::Fixed),
        }
    }
}

/// Where `pwa path` writes its table (and plot), instead of a model.
#[derive(Clone, Debug, Default)]
pub struct TableOutput {
    /// Write the path's table (JSON) to `-o` instead of the model.
    pub table: bool,
}

/// Arguments of `pwa path`: those of `pwa identify` (`--modes auto[:MAX]` or a number, read as
/// MAX), with `-o` the path's table (JSON).
#[derive(clap::Args, Debug)]
pub struct PathArgs {
    #[command(flatten)]
    pub identify: crate::identify::IdentifyArgs,
}

/// Runs `pwa path`: `pwa identify` with `--modes auto:MAX`, writing the table to `-o`.
pub fn run(args: PathArgs) -> anyhow::Result<()> {
    let mut id = args.identify;
    if let ModesArg::Fixed(max) = id.modes {
        id.modes = ModesArg::Auto(max);
    }
    if id.assignment.is_some() {
        bail!("--assignment: `pwa path` writes no model; use `pwa identify --modes auto`");
    }
    id.table = TableOutput { table: true };
    crate::identify::run(id)
}

/// The path over `s = 1..=max` for `pipeline`, then the model at the chosen `s` written to
/// `-o` (or, for `pwa path`, the table), the report with the path, and the table printed.
pub fn identify_auto(
    args: &crate::identify::IdentifyArgs,
    data: &Dataset,
    pipeline: Pipeline,
    max: usize,
    columns: DataColumns,
) -> anyhow::Result<()> {
    let config = StructureConfig {
        max_modes: max,
        ..StructureConfig::default()
    };
    let ModesChoice {
        path,
        model,
        report,
    } = modes_path(data, &pipeline, &config).map_err(|e| match e {
        IdentError::InvalidSetting {
            name: "max_modes", ..
        } => anyhow::Error::new(e).context("--modes auto:MAX"),
        e => e.into(),
    })?;
    let table = print_table(&path);
    eprint!("{table}");
    for w in &path.warnings {
        eprintln!("pwa: warning: {w}");
    }
    if args.table.table {
        write_json(&args.output, &path)?;
    } else {
        model.with_data(columns)?.save_json(&args.output)?;
    }
    if let Some(p) = &args.report {
        let json = serde_json::json!({ "modes_path": &path, "report": &report });
        write_json(p, &json)?;
    }
    if let Some(p) = &args.assignment {
        match &report {
            PipelineReport::Arx(r) => crate::identify::write_assignment(
                p,
                &r.origin,
                &r.assignment,
                &r.assignment_loss,
                &r.modes,
            )?,
            PipelineReport::Ss(r) => crate::identify::write_assignment(
                p,
                &r.observations,
                &r.selection.assignment,
                &r.assignment_loss,
                &r.labels,
            )?,
        }
    }
    eprintln!(
        "pwa identify: --modes auto:{max} chose s = {} ({}, {} folds, {} candidates; path \
         {:.2} s)",
        path.chosen,
        match path.rule {
            pwa_ident::structure::ChoiceRule::OneStandardError => "one-standard-error rule",
            pwa_ident::structure::ChoiceRule::Criterion => "least BIC: one trial",
        },
        path.folds,
        path.n_candidates,
        path.seconds
    );
    Ok(())
}

fn write_json(path: &Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(value)?;
    std::fs::write(path, json).with_context(|| format!("writing {}", path.display()))
}

/// The table printed to stderr: one line per `s`.
fn print_table(path: &ModesPath) -> String {
    let mut out = String::from(
        "   s  lambda range            cost          bound         validation (se)        BIC\n",
    );
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4e}"));
    for p in &path.points {
        let range = p
            .lambda_range
            .map_or("(not reached)".to_string(), |(lo, hi)| {
                format!("[{lo:.3e}, {hi:.3e}]")
            });
        let mark = if p.modes == path.chosen { "*" } else { " " };
        let _ = writeln!(
            out,
            "{mark}{:>3}  {range:<22}  {:<12.6e}  {:<12.6e}  {} ({})  {}",
            p.modes,
            p.cost,
            p.bound,
            opt(p.validation_error),
            opt(p.validation_se),
            opt(p.criterion)
        );
    }
    out
}
