//! The one integrator interface and the one simulation loop.
//!
//! [`Integrator::simulate_into`] takes `(system, input, start, t_end, execution buffer)` for
//! every integrator. Both integrators of this crate run the same driver: it checks the
//! arguments once, walks the input's breakpoints, and turns every crossing an integrator
//! reports into a transition (event record, Assumption 1 check, reset, Zeno and count limits,
//! domain check of the new segment). An integrator only advances the state inside one mode and
//! one input piece ([`Stepper`], crate-private) and keeps its own dense output.

use crate::events::{make_event, record_event};
use crate::execution::{Dense, Segment};
use crate::{Execution, HybridSystem, InputSignal, SimError, SimSettings};

/// Where an execution starts: the mode, the time and the state (of that mode's dimension).
#[derive(Debug, Clone, PartialEq)]
pub struct Start {
    /// Initial mode.
    pub mode: usize,
    /// Initial time.
    pub t: f64,
    /// Initial state.
    pub x: Vec<f64>,
}

impl Start {
    /// `Start { mode, t, x }`.
    pub fn new(mode: usize, t: f64, x: &[f64]) -> Self {
        Self {
            mode,
            t,
            x: x.to_vec(),
        }
    }
}

/// An integrator of hybrid systems of type `S`: [`crate::Rk45`] for any [`HybridSystem`],
/// [`crate::ExactFlow`] for [`crate::PwaHybrid`].
///
/// Arguments are always `(system, input, start, t_end, execution buffer)`. The execution is
/// cleared first; on error it holds everything computed up to the failure.
pub trait Integrator<S: HybridSystem + ?Sized> {
    /// The settings (validated when the integrator was made).
    fn settings(&self) -> &SimSettings;

    /// Simulate from `start` to `t_end` into `exec`.
    fn simulate_into(
        &mut self,
        sys: &S,
        input: &dyn InputSignal,
        start: &Start,
        t_end: f64,
        exec: &mut Execution,
    ) -> Result<(), SimError>;

    /// Simulate from `start` to `t_end` into a new execution.
    fn simulate(
        &mut self,
        sys: &S,
        input: &dyn InputSignal,
        start: &Start,
        t_end: f64,
    ) -> Result<Execution, SimError> {
        let mut exec = Execution::new();
        self.simulate_into(sys, input, start, t_end, &mut exec)?;
        Ok(exec)
    }
}

/// What [`Stepper::advance`] reached.
pub(crate) enum Advance {
    /// The end of the input piece (or of the simulation), at this time.
    Reached(f64),
    /// A crossing of `guard` at `t`; the stepper's state holds `x-`.
    Crossing { guard: usize, t: f64 },
}

/// One integration method, driven by [`drive`].
pub(crate) trait Stepper<S: HybridSystem + ?Sized> {
    /// The settings.
    fn settings(&self) -> &SimSettings;
    /// Size the scratch for `sys` and `input`, check that the method applies, remember the
    /// simulated interval.
    fn prepare(
        &mut self,
        sys: &S,
        input: &dyn InputSignal,
        t0: f64,
        t_end: f64,
    ) -> Result<(), SimError>;
    /// The current state (its first `n` entries, n of the current mode).
    fn state_mut(&mut self) -> &mut [f64];
    /// Start a segment at `(mode, t, state)`: evaluate the field, push the segment
    /// ([`push_segment`]) and check the domain (`events::start_segment`).
    fn begin(
        &mut self,
        sys: &S,
        input: &dyn InputSignal,
        mode: usize,
        t: f64,
        exec: &mut Execution,
    ) -> Result<(), SimError>;
    /// Advance from `t` to `t_stop` (the next input breakpoint if `at_breakpoint`, else the
    /// final time) within `mode`, or to the earliest crossing before it.
    #[allow(clippy::too_many_arguments)]
    fn advance(
        &mut self,
        sys: &S,
        input: &dyn InputSignal,
        mode: usize,
        t: f64,
        t_stop: f64,
        at_breakpoint: bool,
        exec: &mut Execution,
    ) -> Result<Advance, SimError>;
}

/// Pushes a new segment starting (and for now ending) at `(t, x)`.
pub(crate) fn push_segment(
    exec: &mut Execution,
    settings: &SimSettings,
    mode: usize,
    t: f64,
    x: &[f64],
    dense: Dense,
) {
    exec.segments.push(Segment {
        mode,
        t_start: t,
        t_end: t,
        x_start: x.to_vec(),
        x_end: x.to_vec(),
        dense: if settings.dense_output {
            dense
        } else {
            Dense::None
        },
    });
}

/// The arguments every integrator needs to be consistent.
fn check_arguments<S: HybridSystem + ?Sized>(
    sys: &S,
    input: &dyn InputSignal,
    start: &Start,
    t_end: f64,
) -> Result<(), SimError> {
    let bad = |msg: String| Err(SimError::InvalidArgument(msg));
    let (mode0, t0, x0) = (start.mode, start.t, &start.x);
    if mode0 >= sys.n_modes() {
        return bad(format!(
            "initial mode {mode0} does not exist ({} modes)",
            sys.n_modes()
        ));
    }
    if input.dim() != sys.input_dim() {
        return bad(format!(
            "input dimension {} differs from the system's {}",
            input.dim(),
            sys.input_dim()
        ));
    }
    if !(t0.is_finite() && t_end.is_finite() && t_end >= t0) {
        return bad(format!(
            "need finite times with t_end >= t0 (t0 = {t0}, t_end = {t_end})"
        ));
    }
    if x0.len() != sys.state_dim(mode0) {
        return bad(format!(
            "initial state has {} entries, mode {mode0} has dimension {}",
            x0.len(),
            sys.state_dim(mode0)
        ));
    }
    if let Some(k) = x0.iter().position(|v| !v.is_finite()) {
        return bad(format!("initial state entry {k} is not finite"));
    }
    let bps = input.breakpoints();
    if let Some(k) = bps.windows(2).position(|w| !(w[1] >= w[0])) {
        return bad(format!("input breakpoints not sorted at index {k}"));
    }
    Ok(())
}

/// The simulation loop shared by every integrator.
pub(crate) fn drive<S: HybridSystem + ?Sized, T: Stepper<S>>(
    stepper: &mut T,
    sys: &S,
    input: &dyn InputSignal,
    start: &Start,
    t_end: f64,
    exec: &mut Execution,
) -> Result<(), SimError> {
    exec.clear();
    check_arguments(sys, input, start, t_end)?;
    stepper.prepare(sys, input, start.t, t_end)?;
    let bps = input.breakpoints();
    let (mut mode, mut t) = (start.mode, start.t);
    stepper.state_mut()[..start.x.len()].copy_from_slice(&start.x);
    stepper.begin(sys, input, mode, t, exec)?;
    while t < t_end {
        let k = bps.partition_point(|&b| b <= t);
        let (t_stop, at_breakpoint) = if k < bps.len() && bps[k] < t_end {
            (bps[k], true)
        } else {
            (t_end, false)
        };
        match stepper.advance(sys, input, mode, t, t_stop, at_breakpoint, exec)? {
            Advance::Reached(t1) => t = t1,
            Advance::Crossing { guard, t: te } => {
                let n = sys.state_dim(mode);
                let x_minus = stepper.state_mut()[..n].to_vec();
                if let Some(seg) = exec.segments.last_mut() {
                    seg.t_end = te;
                    seg.x_end.clone_from(&x_minus);
                }
                let settings = stepper.settings();
                let ev = make_event(sys, settings, input, exec, mode, guard, te, &x_minus)?;
                let target = ev.mode_after;
                stepper.state_mut()[..ev.x_plus.len()].copy_from_slice(&ev.x_plus);
                record_event(exec, stepper.settings(), ev)?;
                mode = target;
                t = te;
                stepper.begin(sys, input, mode, t, exec)?;
            }
        }
    }
    let n = sys.state_dim(mode);
    let x = stepper.state_mut()[..n].to_vec();
    if let Some(seg) = exec.segments.last_mut() {
        seg.t_end = t;
        seg.x_end = x;
    }
    Ok(())
}
