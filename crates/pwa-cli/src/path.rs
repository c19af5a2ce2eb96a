//! `pwa identify --modes auto[:MAX]` and `pwa path`: the number of modes from data
//! ([`pwa_ident::structure::modes_path`]): the certified selection cost, the held-out one-step
//! error and the criterion at every `s = 1..=MAX`, and the suggested `s`.

use std::fmt::Write as _;
use std::path::Path;
use std::str::FromStr;

use anyhow::{Context, bail};
use pwa_core::{DataColumns, Dataset};
use pwa_ident::IdentError;
use pwa_ident::order::{Order, OrderChoice, order_path};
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

/// `--order`, `--na`, `--nb`: an order, or `auto[:MAX]` (chosen from data at a fixed number
/// of modes; the default MAX is the option's).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OrderArg {
    /// Exactly this order.
    Fixed(usize),
    /// Chosen from data, at most MAX when given.
    Auto(Option<usize>),
}

impl OrderArg {
    /// Whether the order is chosen from data.
    pub fn is_auto(self) -> bool {
        matches!(self, OrderArg::Auto(_))
    }

    /// The fixed order, or 0 for `auto` (the settings are then checked at the least order).
    pub fn least(self) -> usize {
        match self {
            OrderArg::Fixed(n) => n,
            OrderArg::Auto(_) => 0,
        }
    }

    /// The largest order to try: the fixed one, MAX, or `default` for `auto`.
    pub fn max_or(self, default: usize) -> usize {
        match self {
            OrderArg::Fixed(n) => n,
            OrderArg::Auto(max) => max.unwrap_or(default),
        }
    }

    /// Whether order `n` is one to try.
    pub fn admits(self, n: usize) -> bool {
        match self {
            OrderArg::Fixed(f) => n == f,
            OrderArg::Auto(_) => true,
        }
    }
}

impl FromStr for OrderArg {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        let number = |t: &str, what: &str| -> Result<usize, String> {
            t.parse::<usize>().map_err(|_| {
                format!(
                    "{what} must be a whole number >= 0, got {t:?} (use a number, `auto` or \
                     `auto:MAX`)"
                )
            })
        };
        match text.strip_prefix("auto") {
            Some("") => Ok(OrderArg::Auto(None)),
            Some(rest) => match rest.strip_prefix(':') {
                Some(max) => number(max, "MAX of auto:MAX").map(|m| OrderArg::Auto(Some(m))),
                None => Err(format!("expected `auto` or `auto:MAX`, got {text:?}")),
            },
            None => number(text, "the order").map(OrderArg::Fixed),
        }
    }
}

/// Where `pwa path` writes its table (and plot), instead of a model.
#[derive(Clone, Debug, Default)]
pub struct TableOutput {
    /// Write the path's table (JSON) to `-o` instead of the model.
    pub table: bool,
    /// Also draw cost and validation error against `s` (PNG) here.
    pub plot: Option<std::path::PathBuf>,
}

/// Arguments of `pwa path`: those of `pwa identify` (`--modes auto[:MAX]` or a number, read as
/// MAX), with `-o` the path's table (JSON).
#[derive(clap::Args, Debug)]
pub struct PathArgs {
    #[command(flatten)]
    pub identify: crate::identify::IdentifyArgs,
    /// Also draw the certified cost and the held-out error against s (PNG) [default: none].
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<std::path::PathBuf>,
}

/// Runs `pwa path`: `pwa identify` with `--modes auto:MAX`, writing the table to `-o`.
pub fn run(args: PathArgs) -> anyhow::Result<usize> {
    let mut id = args.identify;
    if let ModesArg::Fixed(max) = id.modes {
        id.modes = ModesArg::Auto(max);
    }
    if id.assignment.is_some() {
        bail!("--assignment: `pwa path` writes no model; use `pwa identify --modes auto`");
    }
    if let Some(p) = &args.plot
        && p.extension().and_then(|e| e.to_str()) != Some("png")
    {
        bail!(
            "--plot {}: the plot is a PNG file, name it *.png",
            p.display()
        );
    }
    id.table = TableOutput {
        table: true,
        plot: args.plot,
    };
    crate::identify::run(id)
}

/// The validation settings of the command line (`--switch-intervals`, `--validation-loss`,
/// `--se-tolerance`), defaults otherwise.
fn structure_config(args: &crate::identify::IdentifyArgs) -> StructureConfig {
    let defaults = StructureConfig::default();
    StructureConfig {
        switch_intervals: args
            .ss
            .switch_intervals
            .map_or(defaults.switch_intervals, |w| w.setting()),
        validation_loss: args.validation_loss.or(defaults.validation_loss),
        tolerance: args.se_tolerance.or(defaults.tolerance),
        ..defaults
    }
}

/// The path over `s = 1..=max` for `pipeline`, then the model at the chosen `s` written to
/// `-o` (or, for `pwa path`, the table and the plot), the report with the path, and the table
/// printed. Every output is written all or nothing (`crate::output`). Returns the number of
/// warnings printed.
pub fn identify_auto(
    args: &crate::identify::IdentifyArgs,
    data: &Dataset,
    pipeline: Pipeline,
    max: usize,
    columns: DataColumns,
) -> anyhow::Result<usize> {
    // `pwa path` writes the whole table: every s validated and fitted on all the data (its
    // criterion); `pwa identify --modes auto` stops the validation early and fits on all the
    // data at s = 1 and the chosen s only (`StructureConfig::patience`, `fit_every_s`).
    let whole = args.table.table;
    let defaults = structure_config(args);
    let config = StructureConfig {
        max_modes: max,
        patience: if whole { 0 } else { defaults.patience },
        fit_every_s: whole,
        ..defaults
    };
    let ModesChoice {
        path,
        model,
        report,
    } = modes_path(data, &pipeline, &config).map_err(|e| match e {
        IdentError::InvalidSetting {
            name: "max_modes", ..
        } => anyhow::anyhow!("--modes auto:MAX: {e}"),
        e => e.into(),
    })?;
    let table = print_table(&path);
    eprint!("{table}");
    let main = if args.table.table {
        serde_json::to_string_pretty(&path)?
    } else {
        model.with_data(columns)?.to_json_string()
    };
    let files = output_files(
        args,
        main,
        serde_json::json!({ "modes_path": &path, "report": &report }),
        &report,
    )?;
    // The plot is drawn to a temporary PNG beside its target (plotters writes a file) and
    // renamed after the other outputs are in place.
    let plot = match &args.table.plot {
        Some(p) if args.table.table => {
            let tmp = p.with_file_name(format!(
                ".{}.pwa-{}.tmp.png",
                p.file_name().map_or("plot".into(), |n| n.to_string_lossy()),
                std::process::id()
            ));
            if let Err(e) = draw(&path, &tmp) {
                let _ = std::fs::remove_file(&tmp);
                return Err(e.context(format!("--plot {}: drawing", p.display())));
            }
            Some((tmp, p))
        }
        _ => None,
    };
    if let Err(e) = write_files(&files) {
        if let Some((tmp, _)) = &plot {
            let _ = std::fs::remove_file(tmp);
        }
        return Err(e);
    }
    if let Some((tmp, p)) = plot {
        std::fs::rename(&tmp, p).with_context(|| format!("--plot {}: writing", p.display()))?;
    }
    let warnings = print_warnings(&path.warnings, &report);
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
    Ok(warnings)
}

/// The orders `orders` at the pipeline's number of modes, then the model at the chosen order
/// written to `-o`, the report (`{"order_path": ..., "report": ...}`) and the assignment, all
/// or nothing; the table printed. Returns the number of warnings printed.
pub fn identify_order(
    args: &crate::identify::IdentifyArgs,
    data: &Dataset,
    pipeline: Pipeline,
    orders: &[Order],
    columns: DataColumns,
) -> anyhow::Result<usize> {
    if orders.is_empty() {
        bail!("no order to try: auto:MAX with MAX below the least order (--order auto:0?)");
    }
    let OrderChoice {
        path,
        model,
        report,
    } = order_path(data, &pipeline, orders, &structure_config(args))?;
    let mut table =
        String::from("  order            validation (se)        BIC           parameters\n");
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4e}"));
    for p in &path.points {
        let mark = if p.order == path.chosen { "*" } else { " " };
        let _ = writeln!(
            table,
            "{mark} {:<15}  {} ({})  {}  {}{}",
            p.order.to_string(),
            opt(p.validation_error),
            opt(p.validation_se),
            opt(p.criterion),
            p.parameters.map_or("-".into(), |k| k.to_string()),
            if p.failures.is_empty() {
                String::new()
            } else {
                format!("  ({} failed fits: {})", p.failures.len(), p.failures[0])
            }
        );
    }
    eprint!("{table}");
    let main = model.with_data(columns)?.to_json_string();
    let files = output_files(
        args,
        main,
        serde_json::json!({ "order_path": &path, "report": &report }),
        &report,
    )?;
    write_files(&files)?;
    let warnings = print_warnings(&path.warnings, &report);
    eprintln!(
        "pwa identify: chose {} at s = {} ({}, {} folds{}; {:.2} s)",
        path.chosen,
        path.modes,
        match path.rule {
            pwa_ident::structure::ChoiceRule::OneStandardError => "one-standard-error rule",
            pwa_ident::structure::ChoiceRule::Criterion => "least BIC: one trial",
        },
        path.folds,
        path.gap_order.map_or(String::new(), |n| format!(
            "; singular-value gap at n = {n}"
        )),
        path.seconds
    );
    Ok(warnings)
}

/// The outputs of an identification with a path: `-o` (`main`), `--report` (`report_json`)
/// and `--assignment` (from `report`), as the options ask.
fn output_files<'a>(
    args: &'a crate::identify::IdentifyArgs,
    main: String,
    report_json: serde_json::Value,
    report: &PipelineReport,
) -> anyhow::Result<Vec<(&'static str, &'a Path, Vec<u8>)>> {
    let mut files = vec![("-o", args.output.as_path(), main.into_bytes())];
    if let Some(p) = &args.report {
        let json = serde_json::to_string_pretty(&report_json)?;
        files.push(("--report", p.as_path(), json.into_bytes()));
    }
    if let Some(p) = &args.assignment {
        files.push((
            "--assignment",
            p.as_path(),
            assignment_of(report)?.into_bytes(),
        ));
    }
    Ok(files)
}

/// [`crate::output::write_all`] on owned contents.
fn write_files(files: &[(&'static str, &Path, Vec<u8>)]) -> anyhow::Result<()> {
    let refs: Vec<(&'static str, &Path, &[u8])> = files
        .iter()
        .map(|(f, p, b)| (*f, *p, b.as_slice()))
        .collect();
    crate::output::write_all(&refs)
}

/// Prints the path's warnings and the identification's; returns how many.
fn print_warnings(path: &[String], report: &PipelineReport) -> usize {
    crate::warn(path)
        + crate::warn(match report {
            PipelineReport::Arx(r) => &r.warnings,
            PipelineReport::Ss(r) => &r.warnings,
        })
}

/// The assignment CSV of a pipeline report.
fn assignment_of(report: &PipelineReport) -> anyhow::Result<String> {
    match report {
        PipelineReport::Arx(r) => {
            crate::identify::assignment_csv(&r.origin, &r.assignment, &r.assignment_loss, &r.modes)
        }
        PipelineReport::Ss(r) => crate::identify::assignment_csv(
            &r.observations,
            &r.selection.assignment,
            &r.assignment_loss,
            &r.labels,
        ),
    }
}

/// The table printed to stderr: one line per `s`.
fn print_table(path: &ModesPath) -> String {
    let mut out = String::from(concat!(
        "   s  lambda range            cost          bound         validation (se)        ",
        "BIC           all intervals (se)     switches\n"
    ));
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
            "{mark}{:>3}  {range:<22}  {:<12.6e}  {:<12.6e}  {} ({})  {:<12}  {} ({})  {}",
            p.modes,
            p.cost,
            p.bound,
            opt(p.validation_error),
            opt(p.validation_se),
            opt(p.criterion),
            opt(p.all_intervals_error),
            opt(p.all_intervals_se),
            p.switch_intervals
        );
    }
    out
}

/// Two panels against `s`: the certified cost with its bound, and the held-out error with one
/// standard error; the chosen `s` marked. Logarithmic axes (costs span decades).
fn draw(path: &ModesPath, file: &Path) -> anyhow::Result<()> {
    use plotters::prelude::*;
    plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
        .map_err(|_| anyhow::anyhow!("could not register the DejaVu Sans font"))?;
    let root = BitMapBackend::new(file, (1200, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(600);
    let smax = path.points.len() as f64 + 0.5;
    let positive = |v: f64| v.is_finite() && v > 0.0;
    let range = |vals: Vec<f64>| {
        let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = vals.iter().copied().fold(0.0, f64::max);
        if lo.is_finite() && hi > 0.0 {
            (lo / 2.0, hi * 2.0)
        } else {
            (1e-12, 1.0)
        }
    };
    let costs: Vec<(f64, f64, f64)> = path
        .points
        .iter()
        .map(|p| (p.modes as f64, p.cost, p.bound))
        .collect();
    let (c0, c1) = range(
        costs
            .iter()
            .flat_map(|c| [c.1, c.2])
            .filter(|&v| positive(v))
            .collect(),
    );
    let mut ch = ChartBuilder::on(&left)
        .caption("Certified selection cost C(s)", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.5..smax, (c0..c1).log_scale())?;
    ch.configure_mesh()
        .x_desc("s (modes)")
        .y_desc("cost")
        .label_style(("sans-serif", 14))
        .draw()?;
    ch.draw_series(LineSeries::new(
        costs.iter().filter(|c| positive(c.1)).map(|c| (c.0, c.1)),
        BLUE.stroke_width(2),
    ))?
    .label("integer cost")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    ch.draw_series(
        costs
            .iter()
            .filter(|c| positive(c.2))
            .map(|c| Cross::new((c.0, c.2), 5, RED.stroke_width(1))),
    )?
    .label("proved bound")
    .legend(|(x, y)| Cross::new((x, y), 5, RED));
    ch.configure_series_labels().border_style(BLACK).draw()?;
    let errs: Vec<(f64, f64, f64)> = path
        .points
        .iter()
        .filter_map(|p| Some((p.modes as f64, p.validation_error?, p.validation_se?)))
        .filter(|e| positive(e.1))
        .collect();
    let (e0, e1) = range(errs.iter().flat_map(|e| [e.1, e.1 + e.2]).collect());
    let title = if errs.is_empty() {
        "Held-out error (none: one trial)"
    } else {
        "Held-out one-step error (normalized MSE)"
    };
    let mut ch = ChartBuilder::on(&right)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.5..smax, (e0..e1).log_scale())?;
    ch.configure_mesh()
        .x_desc("s (modes)")
        .y_desc("error")
        .label_style(("sans-serif", 14))
        .draw()?;
    ch.draw_series(LineSeries::new(
        errs.iter().map(|e| (e.0, e.1)),
        BLUE.stroke_width(2),
    ))?;
    ch.draw_series(errs.iter().map(|e| {
        let lo = (e.1 - e.2).max(e0);
        PathElement::new(vec![(e.0, lo), (e.0, e.1 + e.2)], BLACK)
    }))?;
    ch.draw_series(
        errs.iter()
            .filter(|e| e.0 as usize == path.chosen)
            .map(|e| Circle::new((e.0, e.1), 7, GREEN.stroke_width(3))),
    )?;
    root.present()?;
    Ok(())
}
