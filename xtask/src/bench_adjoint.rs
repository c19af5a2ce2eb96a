//! `cargo xtask bench-adjoint`: adjoint gradients against forward simulation on the hopper.
//!
//! 1. One gradient (forward simulation + costate pass) over one forward simulation, both
//!    through hybrid-sim's exact flow, on the hopper's 100 ms window from maximum compression
//!    with 20 piecewise-constant inputs (targets: ratio <= 2, gradient <= 30 us).
//! 2. One optimization (maximize the height at 100 ms under input bounds) with argmin's
//!    L-BFGS (sine change of variables) and basin's L-BFGS-B, side by side.
//! 3. Why the jump term matters: the gradient without the saltation correction (DR only).

use std::time::Instant;

use hopper_model::{GROUND, HopperParams, true_system};
use hybrid_adjoint::{
    Adjoint, BoundMap, BoxBounds, ExtremizeFinal, Gradient, Objective, OptimSettings, Solver,
    Window,
};
use hybrid_sim::{
    ExactFlow, Execution, InputSignal, Integrator, PiecewiseConstant, SimSettings, Start,
};

/// Options of this task.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Repetitions per timing batch.
    #[arg(long, default_value_t = 2000)]
    reps: usize,
    /// Timing batches (the median is reported).
    #[arg(long, default_value_t = 7)]
    batches: usize,
}

/// The hopper (`hopper_model::true_system`, mm and mm/s): 11.2 Hz natural frequency, damping
/// ratio 0.1, leg rest length 1 mm above the ground, restitution 1 (the paper's choice).
fn params() -> HopperParams {
    HopperParams {
        damping_ratio: 0.1,
        force_limit_n: 100.0,
        ..HopperParams::default()
    }
}

/// Medians over `batches` of the time per call of `f` and of `g`, timed in alternating batches
/// (so that a change of machine load affects both alike and their ratio is stable).
fn paired_median_times(
    reps: usize,
    batches: usize,
    mut f: impl FnMut(),
    mut g: impl FnMut(),
) -> (f64, f64) {
    let mut tf = Vec::with_capacity(batches);
    let mut tg = Vec::with_capacity(batches);
    for _ in 0..batches {
        for (times, h) in [(&mut tf, &mut f as &mut dyn FnMut()), (&mut tg, &mut g)] {
            let t = Instant::now();
            for _ in 0..reps {
                h();
            }
            times.push(t.elapsed().as_secs_f64() / reps as f64);
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() / 2]
    };
    (median(&mut tf), median(&mut tg))
}

fn median_time<F: FnMut()>(reps: usize, batches: usize, mut f: F) -> f64 {
    let mut v: Vec<f64> = (0..batches)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..reps {
                f();
            }
            t.elapsed().as_secs_f64() / reps as f64
        })
        .collect();
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Runs the task.
pub fn run(args: Args) -> anyhow::Result<()> {
    let p = params();
    let sys = true_system(&p)?;
    // Maximum compression: ground mode, zero velocity, 8 mm below the rest length.
    let x0 = vec![p.rest_length_mm - 8.0, 0.0];
    let (t0, tf) = (0.0, 0.1);
    let nominal = 1.5 * p.weight_n();
    let input = PiecewiseConstant::uniform(1, t0, (tf - t0) / 20.0, vec![nominal; 20])?;
    let start = Start::new(GROUND, t0, &x0);

    // --- 1. gradient vs forward ---
    let mut flow = ExactFlow::new(SimSettings::default())?;
    let mut exec = Execution::default();
    flow.simulate_into(&sys, &input, &start, tf, &mut exec)?;
    println!(
        "hopper window: {} transitions ({} segments), 20 piecewise-constant inputs",
        exec.events.len(),
        exec.segments.len()
    );
    let mut adjoint = Adjoint::default();
    let mut g = Gradient::default();
    let dphi = [-1.0, 0.0];
    let t_back = median_time(args.reps, args.batches, || {
        adjoint
            .gradient(&sys, &exec, &input, &dphi, &[], &mut g)
            .unwrap();
    });
    let window = Window {
        start: start.clone(),
        t_end: tf,
        input: input.clone(),
    };
    let prob = ExtremizeFinal::maximize_component(
        sys.clone(),
        ExactFlow::new(SimSettings::default())?,
        window,
        0,
    )?;
    let theta = input.params().to_vec();
    let mut grad = vec![0.0; 20];
    let mut exec2 = Execution::default();
    let (t_fwd, t_grad) = paired_median_times(
        args.reps,
        args.batches,
        || {
            flow.simulate_into(&sys, &input, &start, tf, &mut exec2)
                .unwrap();
        },
        || {
            prob.cost_gradient(&theta, &mut grad).unwrap();
        },
    );
    println!();
    println!("| measurement | time | target |");
    println!("|---|---|---|");
    println!(
        "| forward simulation (ExactFlow::simulate_into) | {:.2} us | |",
        t_fwd * 1e6
    );
    println!(
        "| costate pass only (Adjoint::gradient on the execution) | {:.2} us | |",
        t_back * 1e6
    );
    println!(
        "| one gradient (ExtremizeFinal::cost_gradient = forward + costate) | {:.2} us | <= 30 us |",
        t_grad * 1e6
    );
    println!(
        "| ratio gradient / forward simulation | {:.2} | <= 2 |",
        t_grad / t_fwd
    );

    // --- 2. optimization, both solvers ---
    println!();
    println!(
        "| solver | time per optimization | iterations | evaluations | height before (mm) | height after (mm) | status |"
    );
    println!("|---|---|---|---|---|---|---|");
    let bounds_sine = BoxBounds::uniform(20, 0.0, 3.0 * p.weight_n(), BoundMap::Sine)?;
    for solver in [Solver::Lbfgs, Solver::LbfgsB] {
        let s = OptimSettings {
            solver,
            grad_tol: 1e-6,
            max_iters: 200,
            ..OptimSettings::default()
        };
        let mut last = None;
        let reps = (args.reps / 100).max(3);
        let t = median_time(reps, 3, || {
            last = Some(prob.solve(None, Some(&bounds_sine), &s).unwrap());
        });
        let r = last.expect("ran");
        println!(
            "| {solver:?} | {:.2} ms | {} | {} | {:.4} | {:.4} | {:?} |",
            t * 1e3,
            r.optim.iterations,
            r.optim.evaluations,
            -r.cost_before,
            -r.cost_after,
            r.optim.status
        );
    }

    // --- 3. dropping the jump correction ---
    flow.simulate_into(&sys, &input, &start, tf, &mut exec)?;
    adjoint.gradient(&sys, &exec, &input, &dphi, &[], &mut g)?;
    let right = g.d_input.clone();
    let mut wrong = exec.clone();
    for e in &mut wrong.events {
        // F+ := DR F- zeroes the saltation correction: lambda- = lambda+ DR.
        let n = e.f_minus.len();
        for i in 0..e.f_plus.len() {
            e.f_plus[i] = (0..n)
                .map(|j| e.reset_jacobian[i * n + j] * e.f_minus[j])
                .sum();
        }
    }
    adjoint.gradient(&sys, &wrong, &input, &dphi, &[], &mut g)?;
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let diff: Vec<f64> = right.iter().zip(&g.d_input).map(|(a, b)| a - b).collect();
    println!();
    println!(
        "without the saltation correction (lambda- = lambda+ DR): relative gradient error {:.1}% over {} transitions",
        100.0 * norm(&diff) / norm(&right),
        exec.events.len()
    );
    Ok(())
}
