//! `cargo xtask bench-sim`: the exact affine flow against Dormand-Prince 5(4), side by side, on
//! hopper trajectories (Section 4 of the paper) from maximum compression with inputs piecewise
//! constant on short pieces, each compared with the closed-form per-mode solution.
//!
//! Hopper (`hopper_model::true_system`): mm and mm/s, mass 1 kg, natural frequency 11.2 Hz,
//! damping 5 N s/m, leg length (ground height) 1 mm, restitution 1. Trajectory i starts at rest
//! at a height drawn in [-8, -3] mm (ground mode); its force on each piece is drawn in
//! [0, 0.6 m g] N. Seeded ChaCha8, so every run sees the same
//! trajectories. Times are the best of `--repeats` passes over all trajectories, single thread:
//! wall time, and the thread's own CPU time from `/proc/thread-self/schedstat` (Linux), which
//! excludes time spent descheduled when the machine is shared.

use std::time::Instant;

use hopper_model::reference::closed_form;
use hopper_model::{GROUND, HopperParams, true_system};
use hybrid_sim::{ExactFlow, Execution, Integrator, PiecewiseConstant, Rk45, SimSettings, Start};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Options of this task.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Number of trajectories.
    #[arg(long, default_value_t = 1000)]
    trajectories: usize,
    /// Horizon of each trajectory, in ms.
    #[arg(long, default_value_t = 200.0)]
    horizon_ms: f64,
    /// Length of the input pieces, in ms.
    #[arg(long, default_value_t = 5.0)]
    piece_ms: f64,
    /// Runge-Kutta relative tolerances (comma separated); atol = 1e-3 rtol (mm, mm/s).
    #[arg(long, value_delimiter = ',', default_value = "1e-6,1e-10")]
    rtol: Vec<f64>,
    /// Timed passes over all trajectories (the best is reported).
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Keep dense output in the timed runs (as a user sampling the execution would).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    dense: bool,
    /// Seed of the generator.
    #[arg(long, default_value_t = 11)]
    seed: u64,
}

struct Case {
    x0: [f64; 2],
    input: PiecewiseConstant,
    ref_events: Vec<f64>,
    ref_mode: usize,
    ref_final: [f64; 2],
}

/// Relative error with floors of 1 mm and 100 mm/s.
fn state_err(a: &[f64], b: &[f64]) -> f64 {
    let e0 = (a[0] - b[0]).abs() / b[0].abs().max(1.0);
    let e1 = (a[1] - b[1]).abs() / b[1].abs().max(100.0);
    e0.max(e1)
}

/// CPU time of this thread in seconds (Linux), if available.
fn thread_cpu_seconds() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// Best wall and CPU time (seconds) of `repeats` runs of `pass`.
/// Each timed run repeats the pass for at least 0.2 s of wall time: the thread's CPU clock in
/// `schedstat` advances at scheduler ticks, so a run of a few ms would read 0.
fn time_best(repeats: usize, mut pass: impl FnMut()) -> (f64, f64) {
    let (mut wall, mut cpu) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..repeats {
        let c0 = thread_cpu_seconds();
        let start = Instant::now();
        let mut count = 0u32;
        while count == 0 || start.elapsed().as_secs_f64() < 0.2 {
            pass();
            count += 1;
        }
        wall = wall.min(start.elapsed().as_secs_f64() / count as f64);
        if let (Some(a), Some(b)) = (c0, thread_cpu_seconds()) {
            cpu = cpu.min((b - a) / count as f64);
        }
    }
    (wall, cpu)
}

#[derive(Default)]
struct Report {
    us_per_traj: f64,
    cpu_us_per_traj: f64,
    max_state_err: f64,
    max_time_err: f64,
    wrong_count: usize,
    failures: usize,
    steps: f64,
    events: f64,
}

fn score(cases: &[Case], runs: &[Result<Execution, String>]) -> Report {
    let mut r = Report::default();
    for (c, e) in cases.iter().zip(runs) {
        let Ok(e) = e else {
            r.failures += 1;
            continue;
        };
        r.steps += e.stats.steps as f64;
        r.events += e.events.len() as f64;
        if e.events.len() != c.ref_events.len() {
            r.wrong_count += 1;
            continue;
        }
        for (ev, t) in e.events.iter().zip(&c.ref_events) {
            r.max_time_err = r.max_time_err.max((ev.t - t).abs());
        }
        let (m, x) = e.final_state().expect("non-empty execution");
        if m != c.ref_mode {
            r.wrong_count += 1;
            continue;
        }
        r.max_state_err = r.max_state_err.max(state_err(x, &c.ref_final));
    }
    let ok = (cases.len() - r.failures).max(1) as f64;
    r.steps /= ok;
    r.events /= ok;
    r
}

/// Runs the task.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.trajectories > 0 && args.repeats > 0,
        "need trajectories and repeats > 0"
    );
    anyhow::ensure!(
        args.horizon_ms > 0.0 && args.piece_ms > 0.0,
        "need positive horizon and piece"
    );
    let d = HopperParams::default();
    let p = HopperParams {
        damping_ratio: 5.0 / (2.0 * d.omega()),
        restitution: 1.0,
        ..d
    };
    let sys = true_system(&p)?;
    let horizon = args.horizon_ms * 1e-3;
    let piece = args.piece_ms * 1e-3;
    let pieces = (horizon / piece).ceil() as usize;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let mut cases = Vec::with_capacity(args.trajectories);
    for _ in 0..args.trajectories {
        let x0 = [rng.random_range(-8.0..-3.0), 0.0];
        let values: Vec<f64> = (0..pieces)
            .map(|_| rng.random_range(0.0..0.6 * p.weight_n()))
            .collect();
        let knots: Vec<f64> = (0..pieces).map(|k| k as f64 * piece).collect();
        let (ev, ref_mode, ref_final) = closed_form(&p, GROUND, x0, 0.0, horizon, &knots, &values);
        let input = PiecewiseConstant::new(1, knots, values)?;
        cases.push(Case {
            x0,
            input,
            ref_events: ev.iter().map(|e| e.t).collect(),
            ref_mode,
            ref_final,
        });
    }
    let settings = SimSettings {
        dense_output: args.dense,
        ..SimSettings::default()
    };

    println!(
        "bench-sim: {} hopper trajectories of {} ms from maximum compression, inputs piecewise constant on {} ms pieces",
        args.trajectories, args.horizon_ms, args.piece_ms
    );
    println!(
        "reference: closed-form per-mode solutions (hopper_model::reference::closed_form); dense output {}; best of {} passes",
        if args.dense { "on" } else { "off" },
        args.repeats
    );
    println!();
    println!(
        "{:<22} {:>12} {:>12} {:>9} {:>16} {:>16} {:>9} {:>9} {:>10}",
        "method",
        "cpu us/traj",
        "wall us/traj",
        "ratio",
        "max state err",
        "max t_i err [s]",
        "wrong #ev",
        "failed",
        "steps/traj"
    );

    // Exact flow.
    let mut exact = ExactFlow::new(settings.clone())?;
    let mut exec = Execution::new();
    let (best, cpu) = time_best(args.repeats, || {
        for c in &cases {
            let _ = exact.simulate_into(
                &sys,
                &c.input,
                &Start::new(GROUND, 0.0, &c.x0),
                horizon,
                &mut exec,
            );
        }
    });
    let runs: Vec<_> = cases
        .iter()
        .map(|c| {
            exact
                .simulate(&sys, &c.input, &Start::new(GROUND, 0.0, &c.x0), horizon)
                .map_err(|e| e.to_string())
        })
        .collect();
    let mut r = score(&cases, &runs);
    r.us_per_traj = best / cases.len() as f64 * 1e6;
    r.cpu_us_per_traj = cpu / cases.len() as f64 * 1e6;
    let exact_us = r.cpu_us_per_traj;
    print_row("exact flow", &r, exact_us);
    let mean_events = r.events;

    for &rtol in &args.rtol {
        let s = SimSettings {
            rtol,
            atol: rtol * 1e-3,
            ..settings.clone()
        };
        let mut rk = Rk45::new(s)?;
        let (best, cpu) = time_best(args.repeats, || {
            for c in &cases {
                let _ = rk.simulate_into(
                    &sys,
                    &c.input,
                    &Start::new(GROUND, 0.0, &c.x0),
                    horizon,
                    &mut exec,
                );
            }
        });
        let runs: Vec<_> = cases
            .iter()
            .map(|c| {
                rk.simulate(&sys, &c.input, &Start::new(GROUND, 0.0, &c.x0), horizon)
                    .map_err(|e| e.to_string())
            })
            .collect();
        let mut r = score(&cases, &runs);
        r.us_per_traj = best / cases.len() as f64 * 1e6;
        r.cpu_us_per_traj = cpu / cases.len() as f64 * 1e6;
        print_row(&format!("DP5(4) rtol {rtol:e}"), &r, exact_us);
    }
    println!();
    println!(
        "mean transitions per trajectory: {mean_events:.2}; ratio = CPU time / exact-flow CPU time"
    );
    println!(
        "max state err: relative, floors 1 mm and 100 mm/s, final state; max t_i err: event times (absolute)"
    );
    Ok(())
}

fn print_row(name: &str, r: &Report, exact_us: f64) {
    println!(
        "{:<22} {:>12.2} {:>12.2} {:>9.1} {:>16.2e} {:>16.2e} {:>9} {:>9} {:>10.1}",
        name,
        r.cpu_us_per_traj,
        r.us_per_traj,
        r.cpu_us_per_traj / exact_us,
        r.max_state_err,
        r.max_time_err,
        r.wrong_count,
        r.failures,
        r.steps
    );
}
