//! `pwa`: identify piecewise-affine models from CSV data, apply them, and solve selection problems.
//!
//! This binary is thin: it parses arguments, calls the library crates, and turns their errors
//! into a one-line message with exit code 2.

use clap::{Parser, Subcommand};

mod classify;
mod identify;
mod path;
mod predict;
mod select;

/// Identify and apply piecewise-affine (PWA) models of hybrid systems.
#[derive(Parser, Debug)]
#[command(name = "pwa", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Identify a PWA model from trials in a CSV file and write it as JSON.
    Identify(identify::IdentifyArgs),
    /// Apply a PWA model to new data: one-step predictions or free-run simulation.
    Predict(predict::PredictArgs),
    /// The mode of every sample of new data under a PWA model.
    Classify(classify::ClassifyArgs),
    /// Solve the selection program (k-median LP relaxation) for a loss matrix.
    Select(select::SelectArgs),
    /// The number of modes from data: certified selection cost, held-out one-step error and
    /// BIC at every s = 1..=MAX (the options of `identify`; -o gets the table, JSON).
    Path(path::PathArgs),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Identify(args) => identify::run(args),
        Command::Predict(args) => predict::run(args),
        Command::Classify(args) => classify::run(args),
        Command::Select(args) => select::run(args),
        Command::Path(args) => path::run(args),
    };
    if let Err(err) = result {
        // One line: the chain of causes joined, as a user reads it in a terminal or a log.
        let msg = err
            .chain()
            .map(|e| e.to_string())
            .collect::<Vec<_>>()
            .join(": ");
        eprintln!("pwa: error: {msg}");
        std::process::exit(2);
    }
}
