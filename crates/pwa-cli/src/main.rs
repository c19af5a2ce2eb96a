//! `pwa`: identify piecewise-affine models from CSV data, apply them, and solve selection problems.
//!
//! This binary is thin: it parses arguments, calls the library crates, and turns their errors
//! into a one-line message with exit code 2. Warnings (a degenerate model, non-finite
//! predictions) go to stderr, one line each, and with `--strict` make the exit code 1.

use clap::{Parser, Subcommand};

mod classify;
mod identify;
mod output;
mod path;
mod predict;
mod select;

/// Identify and apply piecewise-affine (PWA) models of hybrid systems.
///
/// Exit codes: 0 success; 1 with --strict, when the command wrote its outputs but printed a
/// warning (an empty or tiny mode, a partition that disagrees with the assignment, an input
/// that does not excite the model, non-finite predictions); 2 bad input or options, or a
/// failure: one line `pwa: error: ...` on stderr naming the file, row, column or option, and
/// no output written or changed. Options and output paths are checked before any data are
/// read; an output naming an input file is refused.
#[derive(Parser, Debug)]
#[command(name = "pwa", version, about, long_about)]
struct Cli {
    /// Exit with code 1 (instead of 0) when a warning was printed: for scripts that must not
    /// accept a degenerate model or prediction silently. The outputs are still written.
    #[arg(long, global = true)]
    strict: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Identify a PWA model from trials in a CSV file and write it as JSON.
    Identify(Box<identify::IdentifyArgs>),
    /// Apply a PWA model to new data: one-step predictions or free-run simulation.
    Predict(predict::PredictArgs),
    /// The mode of every sample of new data under a PWA model.
    Classify(classify::ClassifyArgs),
    /// Solve the selection program (k-median LP relaxation) for a loss matrix.
    Select(select::SelectArgs),
    /// The number of modes from data: certified selection cost, held-out one-step error and
    /// BIC at every s = 1..=MAX (the options of `identify`; -o gets the table, JSON).
    Path(Box<path::PathArgs>),
}

/// Prints warnings to stderr, one line each (`pwa: warning: ...`), and returns how many.
pub fn warn(warnings: &[String]) -> usize {
    for w in warnings {
        // One line: runs of white space (a message wrapped in the source) become one space.
        let line = w.split_whitespace().collect::<Vec<_>>().join(" ");
        eprintln!("pwa: warning: {line}");
    }
    warnings.len()
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Identify(args) => identify::run(*args),
        Command::Predict(args) => predict::run(args),
        Command::Classify(args) => classify::run(args),
        Command::Select(args) => select::run(args),
        Command::Path(args) => path::run(*args),
    };
    match result {
        Err(err) => {
            // One line: the chain of causes joined, as a user reads it in a terminal or a log.
            let msg = err
                .chain()
                .map(|e| e.to_string())
                .collect::<Vec<_>>()
                .join(": ");
            eprintln!("pwa: error: {msg}");
            std::process::exit(2);
        }
        Ok(warnings) if cli.strict && warnings > 0 => {
            eprintln!("pwa: {warnings} warning(s) with --strict: exit code 1");
            std::process::exit(1);
        }
        Ok(_) => {}
    }
}
