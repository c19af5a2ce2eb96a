//! `cargo xtask bench-adjoint`: adjoint gradients against forward simulation on the hopper.
//!
//! 1. One gradient (forward simulation + costate pass) over one forward simulation, both
//!    through hybrid-sim's exact flow, on the hopper's 100 ms window from maximum compression
//!    with 20 piecewise-constant inputs (targets: ratio <= 3, gradient <= 60 us).
//! 2. One optimization (maximize the height at 100 ms under input bounds) with argmin's
//!    L-BFGS (sine change of variables) and basin's L-BFGS-B, side by side.
//! 3. Why the jump term matters: the gradient without the saltation correction (DR only).

use std::time::Instant;

use hybrid_adjoint::{
    BoundMap, BoxBounds, CostGradient, CostateWorkspace, ExtremizeFinal, ForwardModel, InputSignal,
    Objective, OptimSettings, PiecewiseConstant, SimExact, Solver, Trajectory, Window,
    pwa_gradient,
};
use hybrid_sim::examples::{GROUND, HopperParams, hopper};
use hybrid_sim::{ExactFlow, Execution, Integrator, SimSettings, Start};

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

/// Hopper in mm and mm/s (paper units): 11.2 Hz natural frequency, damping ratio 0.1,
/// leg rest length 1 mm above the ground, restitution 1 (the paper's choice).
fn params() -> HopperParams {
    let w = 2.0 * std::f64::consts::PI * 11.2;
    HopperParams {
        mass: 1.0,
        stiffness: w * w,
        damping: 2.0 * 0.1 * w,
        gravity: 9810.0,
        rest_length: 1.0,
        restitution: 1.0,
    }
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
    let sys = hopper(&p)?;
    // Maximum compression: ground mode, zero velocity, 8 mm below the rest length.
    let x0 = vec![p.rest_length - 8.0, 0.0];
    let (t0, tf) = (0.0, 0.1);
    let nominal = p.mass * p.gravity * 1.5;
    let input = PiecewiseConstant::uniform(1, t0, (tf - t0) / 20.0, vec![nominal; 20])?;
    let model = SimExact::new(sys.clone(), SimSettings::default())?;

    // --- 1. gradient vs forward ---
    let mut flow = ExactFlow::new(SimSettings::default())?;
    let mut exec = Execution::default();
    flow.simulate_into(&sys, &input, &Start::new(GROUND, t0, &x0), tf, &mut exec)?;
    println!(
        "hopper window: {} transitions ({} segments), 20 piecewise-constant inputs",
        exec.events.len(),
        exec.segments.len()
    );
    let t_fwd = median_time(args.reps, args.batches, || {
        flow.simulate_into(&sys, &input, &Start::new(GROUND, t0, &x0), tf, &mut exec)
            .unwrap();
    });
    let mut tr = Trajectory::default();
    let mut ws = CostateWorkspace::default();
    let mut g = CostGradient::default();
    let dphi = [-1.0, 0.0];
    model.simulate(t0, &x0, GROUND, tf, &input, &[], &mut tr)?;
    let t_back = median_time(args.reps, args.batches, || {
        pwa_gradient(model.system(), &tr, &input, &dphi, &[], &mut ws, &mut g).unwrap();
    });
    let window = Window {
        t0,
        tf,
        mode0: GROUND,
        x0: x0.clone(),
        input: input.clone(),
    };
    let prob = ExtremizeFinal::maximize_component(
        SimExact::new(sys.clone(), SimSettings::default())?,
        window,
        0,
    )?;
    let theta = input.params().to_vec();
    let mut grad = vec![0.0; 20];
    let t_grad = median_time(args.reps, args.batches, || {
        prob.cost_gradient(&theta, &mut grad).unwrap();
    });
    let t_cost = median_time(args.reps, args.batches, || {
        model
            .simulate(t0, &x0, GROUND, tf, &input, &[], &mut tr)
            .unwrap();
    });
    println!();
    println!("| measurement | time | target |");
    println!("|---|---|---|");
    println!(
        "| forward simulation (hybrid-sim ExactFlow::simulate_into) | {:.2} us | |",
        t_fwd * 1e6
    );
    println!(
        "| forward + copy to Trajectory (SimExact::simulate) | {:.2} us | |",
        t_cost * 1e6
    );
    println!(
        "| costate pass only (pwa_gradient) | {:.2} us | |",
        t_back * 1e6
    );
    println!(
        "| one gradient (ExtremizeFinal::cost_gradient = forward + costate) | {:.2} us | <= 60 us |",
        t_grad * 1e6
    );
    println!(
        "| ratio gradient / forward simulation | {:.2} | <= 3 |",
        t_grad / t_fwd
    );

    // --- 2. optimization, both solvers ---
    println!();
    println!(
        "| solver | time per optimization | iterations | evaluations | height before (mm) | height after (mm) | status |"
    );
    println!("|---|---|---|---|---|---|---|");
    let bounds_sine = BoxBounds::uniform(20, 0.0, 3.0 * p.mass * p.gravity, BoundMap::Sine)?;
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
    model.simulate(t0, &x0, GROUND, tf, &input, &[], &mut tr)?;
    pwa_gradient(model.system(), &tr, &input, &dphi, &[], &mut ws, &mut g)?;
    let right = g.d_theta.clone();
    let mut wrong_tr = tr.clone();
    for e in &mut wrong_tr.transitions {
        // F+ := DR F- zeroes the saltation correction: lambda- = lambda+ DR.
        let n = e.f_minus.len();
        for i in 0..e.f_plus.len() {
            e.f_plus[i] = (0..n)
                .map(|j| e.reset_jacobian[i * n + j] * e.f_minus[j])
                .sum();
        }
    }
    pwa_gradient(
        model.system(),
        &wrong_tr,
        &input,
        &dphi,
        &[],
        &mut ws,
        &mut g,
    )?;
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let diff: Vec<f64> = right.iter().zip(&g.d_theta).map(|(a, b)| a - b).collect();
    println!();
    println!(
        "without the saltation correction (lambda- = lambda+ DR): relative gradient error {:.1}% over {} transitions",
        100.0 * norm(&diff) / norm(&right),
        tr.transitions.len()
    );
    Ok(())
}
