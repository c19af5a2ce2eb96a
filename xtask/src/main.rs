//! Project tasks, run as `cargo xtask <task>` (built in release, see `.cargo/config.toml`).
//!
//! - `reproduce [--quick]`: the paper's Section 4, end to end, into `target/reproduce/`.
//! - `bench-select`, `bench-sim`, `bench-adjoint`: side-by-side benchmarks that print ratios.
//! - `bench-ident`: identification scored on generated test splits, worst case over seeds.
//! - `bench-structure`: how often the path over the number of modes chooses the true s.
//! - `bench-candidates`: the PWARX pipeline at many samples, candidate settings side by side.

use clap::{Parser, Subcommand};

mod bench_adjoint;
mod bench_candidates;
mod bench_ident;
mod bench_select;
mod bench_sim;
mod bench_structure;
mod pmedian;
mod reproduce;

#[derive(Parser, Debug)]
#[command(name = "xtask", about = "hybrid-pwa project tasks")]
struct Cli {
    #[command(subcommand)]
    task: Task,
}

#[derive(Subcommand, Debug)]
enum Task {
    /// Reproduce the figures and numbers of the paper's Section 4 into target/reproduce/.
    Reproduce(reproduce::Args),
    /// Benchmark the selection solvers side by side (dedicated vs Clarabel).
    BenchSelect(Box<bench_select::Args>),
    /// Benchmark exact affine flow against Runge-Kutta on hopper trajectories.
    BenchSim(bench_sim::Args),
    /// Benchmark adjoint gradients against forward simulation.
    BenchAdjoint(bench_adjoint::Args),
    /// Score identification on generated data it was not fitted on (test splits, 5 seeds).
    BenchIdent(bench_ident::Args),
    /// How often the path over the number of modes chooses the true s, and its time.
    BenchStructure(bench_structure::Args),
    /// The PWARX pipeline at many samples: candidate settings side by side (time, memory, model).
    BenchCandidates(bench_candidates::Args),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().task {
        Task::Reproduce(a) => reproduce::run(a),
        Task::BenchSelect(a) => bench_select::run(*a),
        Task::BenchSim(a) => bench_sim::run(a),
        Task::BenchAdjoint(a) => bench_adjoint::run(a),
        Task::BenchIdent(a) => bench_ident::run(a),
        Task::BenchStructure(a) => bench_structure::run(a),
        Task::BenchCandidates(a) => bench_candidates::run(a),
    }
}
