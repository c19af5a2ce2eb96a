//! State estimation of state-space submodels from measured outputs: the one estimator of the
//! workspace (identification's loss, classification, one-step prediction and the initial
//! state of a free run all use it).
//!
//! A [`WindowObserver`] estimates the state x(t) of one submodel from the outputs of a window
//! of `w` samples `y(t), .., y(t+w-1)` by weighted least squares, assuming the submodel holds
//! over the window:
//!
//! 1. run the submodel from the zero state over the window with the measured inputs (this
//!    accounts for `B u`, `D u`, `g`, `h`): residuals `r_j = W (y(t+j) - y0(t+j))`;
//! 2. `x(t) = O_w^+ [r_0; ..; r_(w-1)]` with `O_w = W [C; C A; ..; C A^(w-1)]` (its
//!    pseudo-inverse is computed once per submodel, by a thin SVD);
//! 3. the misfit `|| [r_0; ..] - O x(t) ||^2`, over the window and optionally the next sample
//!    `y(t+w)` (the loss of the identification).
//!
//! `W = diag(weights)` weighs the outputs (1 / scale). With `w = 1` and C of full column rank
//! the estimate is `C^+ (y(t) - D u(t) - h)`. The shortest window that can observe n states
//! from q outputs is `ceil(n / q)` ([`min_window`]). Nothing is allocated per estimate.
//!
//! For a PWA model, [`crate::PwaStateSpaceModel::estimate_state`] picks, among its submodels,
//! the one whose estimate the partition agrees with (see there).

use ndarray::{Array1, Array2, ArrayView1, ArrayView2};

use crate::error::{CoreError, Result};
use crate::submodel::StateSpaceSubmodel;

/// The shortest output window that can observe `n` states from `q` outputs: `ceil(n / q)`.
pub fn min_window(n_states: usize, n_outputs: usize) -> usize {
    n_states.div_ceil(n_outputs.max(1)).max(1)
}

/// Weighted least-squares state estimate of one submodel over an output window (module docs).
#[derive(Clone, Debug)]
pub struct WindowObserver {
    n: usize,
    p: usize,
    q: usize,
    window: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: Vec<f64>,
    g: Vec<f64>,
    h: Vec<f64>,
    wy: Vec<f64>,
    /// Weighted observability matrix over w + 1 samples, q (w + 1) x n, row-major.
    obs: Vec<f64>,
    /// Pseudo-inverse of its first q w rows, n x q w, row-major.
    pinv: Vec<f64>,
    rank: usize,
}

/// Pseudo-inverse of the observability matrix ([`crate::dense::pseudo_inverse`]).
fn pseudo_inverse(m: ArrayView2<f64>, tol: f64) -> Result<(Array2<f64>, usize)> {
    crate::dense::pseudo_inverse(m, tol).map_err(|e| CoreError::Degenerate {
        what: "observability matrix".into(),
        reason: e.reason,
    })
}

impl WindowObserver {
    /// The observer of `sub` over `window` samples with per-output weights (length q; use 1.0
    /// for none). Errors if the window is 0, the weights have the wrong length or are not
    /// finite and positive, or the SVD fails.
    pub fn new(sub: &StateSpaceSubmodel, window: usize, weights: &[f64]) -> Result<Self> {
        Self::from_parts(
            sub.a.view(),
            sub.b.view(),
            sub.c.view(),
            sub.d.view(),
            sub.g.view(),
            sub.h.view(),
            window,
            weights,
        )
    }

    /// As [`WindowObserver::new`] from the matrices `(A, B, C, D, g, h)` (shapes as in
    /// [`StateSpaceSubmodel`]; not re-checked beyond their consistency).
    pub fn from_parts(
        a: ArrayView2<f64>,
        b: ArrayView2<f64>,
        c: ArrayView2<f64>,
        d: ArrayView2<f64>,
        g: ArrayView1<f64>,
        h: ArrayView1<f64>,
        window: usize,
        weights: &[f64],
    ) -> Result<Self> {
        let (n, p, q) = (a.nrows(), b.ncols(), c.nrows());
        if window == 0 {
            return Err(CoreError::invalid("window", "must be at least 1"));
        }
        if a.ncols() != n || b.nrows() != n || c.ncols() != n || d.dim() != (q, p) {
            return Err(CoreError::shape(
                "submodel",
                "A n x n, B n x p, C q x n, D q x p".to_string(),
                format!(
                    "A {:?}, B {:?}, C {:?}, D {:?}",
                    a.dim(),
                    b.dim(),
                    c.dim(),
                    d.dim()
                ),
            ));
        }
        if g.len() != n || h.len() != q {
            return Err(CoreError::shape(
                "submodel",
                format!("g of {n} and h of {q} entries"),
                format!("{} and {}", g.len(), h.len()),
            ));
        }
        if weights.len() != q {
            return Err(CoreError::shape(
                "weights",
                format!("{q} entries (one per output)"),
                format!("{}", weights.len()),
            ));
        }
        if weights.iter().any(|w| !(w.is_finite() && *w > 0.0)) {
            return Err(CoreError::invalid(
                "weights",
                "output weights must be finite and > 0",
            ));
        }
        let Some(rows) = window.checked_add(1).and_then(|w1| w1.checked_mul(q)) else {
            return Err(CoreError::invalid(
                "window",
                format!("w = {window} is too large: q (w + 1) rows overflow"),
            ));
        };
        let mut obs = Array2::<f64>::zeros((rows, n));
        let mut cak = c.to_owned();
        for j in 0..=window {
            for r in 0..q {
                for k in 0..n {
                    obs[(j * q + r, k)] = cak[(r, k)] * weights[r];
                }
            }
            cak = cak.dot(&a);
        }
        let top = obs.slice_axis(ndarray::Axis(0), ndarray::Slice::from(..q * window));
        let (pinv, rank) = pseudo_inverse(top, 1e-12)?;
        let flat = |m: ArrayView2<f64>| m.iter().copied().collect::<Vec<f64>>();
        Ok(Self {
            n,
            p,
            q,
            window,
            a: flat(a),
            b: flat(b),
            c: flat(c),
            d: flat(d),
            g: g.to_vec(),
            h: h.to_vec(),
            wy: weights.to_vec(),
            obs: flat(obs.view()),
            pinv: pinv.iter().copied().collect(),
            rank,
        })
    }

    /// The window w.
    pub fn window(&self) -> usize {
        self.window
    }

    /// State dimension n.
    pub fn n_states(&self) -> usize {
        self.n
    }

    /// Whether the window observes the state (the observability matrix has rank n).
    pub fn observable(&self) -> bool {
        self.rank == self.n
    }

    /// Length of the scratch buffer [`WindowObserver::eval`] needs.
    pub fn scratch_len(&self) -> usize {
        2 * self.n + self.q * (self.window + 1) + self.n
    }

    /// Estimates x(t) from samples `t .. t + w - 1` of `(u, y)` and returns the squared misfit
    /// over those samples and, if `with_next`, the sample `t + w` as well (the identification's
    /// loss). The estimate is left in the last n entries of `scratch` (see
    /// [`WindowObserver::state_in`]), whose length is [`WindowObserver::scratch_len`].
    ///
    /// # Panics
    /// If the samples needed are not in `u`/`y`, the widths are not (p, q), or `scratch` is
    /// short (programmer errors).
    pub fn eval(
        &self,
        u: ArrayView2<'_, f64>,
        y: ArrayView2<'_, f64>,
        t: usize,
        with_next: bool,
        scratch: &mut [f64],
    ) -> f64 {
        let (n, p, q, window) = (self.n, self.p, self.q, self.window);
        let last = if with_next { window } else { window - 1 };
        let (xf, rest) = scratch.split_at_mut(n);
        let (xn, rest) = rest.split_at_mut(n);
        let (res, xhat) = rest.split_at_mut(q * (window + 1));
        xf.fill(0.0);
        for j in 0..=last {
            let ut = u.row(t + j);
            let yt = y.row(t + j);
            for r in 0..q {
                let mut v = self.h[r];
                for k in 0..n {
                    v += self.c[r * n + k] * xf[k];
                }
                for k in 0..p {
                    v += self.d[r * p + k] * ut[k];
                }
                res[j * q + r] = (yt[r] - v) * self.wy[r];
            }
            if j < window {
                for r in 0..n {
                    let mut v = self.g[r];
                    for k in 0..n {
                        v += self.a[r * n + k] * xf[k];
                    }
                    for k in 0..p {
                        v += self.b[r * p + k] * ut[k];
                    }
                    xn[r] = v;
                }
                xf.copy_from_slice(xn);
            }
        }
        let qw = q * window;
        for r in 0..n {
            let mut v = 0.0;
            for k in 0..qw {
                v += self.pinv[r * qw + k] * res[k];
            }
            xhat[r] = v;
        }
        let mut loss = 0.0;
        for row in 0..q * (last + 1) {
            let mut v = res[row];
            for k in 0..n {
                v -= self.obs[row * n + k] * xhat[k];
            }
            loss += v * v;
        }
        loss
    }

    /// The state estimate [`WindowObserver::eval`] left in `scratch`.
    pub fn state_in<'s>(&self, scratch: &'s [f64]) -> &'s [f64] {
        &scratch[scratch.len() - self.n..]
    }

    /// Convenience: the estimate x(t) and the misfit over the window (allocates).
    ///
    /// # Panics
    /// As [`WindowObserver::eval`].
    pub fn estimate(
        &self,
        u: ArrayView2<'_, f64>,
        y: ArrayView2<'_, f64>,
        t: usize,
    ) -> (Array1<f64>, f64) {
        let mut scratch = vec![0.0; self.scratch_len()];
        let misfit = self.eval(u, y, t, false, &mut scratch);
        (Array1::from(self.state_in(&scratch).to_vec()), misfit)
    }
}

/// States estimated from measured outputs at every sample of a dataset, with the mode the
/// partition gives there.
#[derive(Clone, Debug, PartialEq)]
pub struct StateEstimates {
    /// `(trial, t)` of each row.
    pub origin: Vec<(usize, usize)>,
    /// Estimated x(t), one row per sample (N x n).
    pub states: Array2<f64>,
    /// The partition's mode at `(x(t), u(t))` for each row.
    pub modes: Vec<usize>,
    /// The output window w used.
    pub window: usize,
}

/// Per-output weights 1 / standard deviation over a dataset (1 for a constant output).
pub fn output_weights(data: &crate::Dataset) -> Vec<f64> {
    let q = data.n_outputs();
    let (mut s1, mut s2, mut cnt) = (vec![0.0; q], vec![0.0; q], 0.0);
    for tr in data.trials() {
        for row in tr.y().rows() {
            for r in 0..q {
                s1[r] += row[r];
                s2[r] += row[r] * row[r];
            }
            cnt += 1.0;
        }
    }
    (0..q)
        .map(|r| {
            let m = s1[r] / cnt;
            let v = (s2[r] / cnt - m * m).max(0.0).sqrt();
            if v > 1e-300 { 1.0 / v } else { 1.0 }
        })
        .collect()
}

impl crate::PwaStateSpaceModel {
    /// One [`WindowObserver`] per submodel over `window` samples with the given output weights.
    pub fn observers(&self, window: usize, weights: &[f64]) -> Result<Vec<WindowObserver>> {
        self.validate()?;
        self.submodels
            .iter()
            .map(|s| WindowObserver::new(s, window, weights))
            .collect()
    }

    /// The state at sample `target` of one trial `(u, y)`, estimated on the window starting at
    /// `start` (`start <= target < start + w`), and the mode there.
    ///
    /// Each submodel i (whose window observes the state) gives an estimate assuming it holds on
    /// the window, propagated through its own dynamics; the one kept is the submodel with the
    /// smallest output misfit among those the partition agrees with at every sample of the window
    /// (the smallest misfit overall when none agrees). The mode returned is the partition's at
    /// `(x(target), u(target))`. `observers` come from [`Self::observers`]. Errors if the window
    /// does not fit in the trial, or no submodel observes the state.
    pub fn estimate_state(
        &self,
        observers: &[WindowObserver],
        u: ArrayView2<f64>,
        y: ArrayView2<f64>,
        start: usize,
        target: usize,
    ) -> Result<(usize, Array1<f64>)> {
        self.validate()?;
        if observers.len() != self.n_modes() {
            return Err(CoreError::shape(
                "observers",
                format!("{} (one per submodel)", self.n_modes()),
                format!("{}", observers.len()),
            ));
        }
        self.estimate_checked(observers, u, y, start, target)
    }

    /// [`Self::estimate_state`] on a model and observers already checked.
    fn estimate_checked(
        &self,
        observers: &[WindowObserver],
        u: ArrayView2<f64>,
        y: ArrayView2<f64>,
        start: usize,
        target: usize,
    ) -> Result<(usize, Array1<f64>)> {
        let (_, _, x) = self.best_on_window(observers, u, y, start, target)?;
        let x = checked_state(x, target)?;
        Ok((self.mode(x.view(), u.row(target)), x))
    }

    /// The rule of [`Self::estimate_state`] on one window: (whether the partition agrees with
    /// the submodel kept over the whole window, its misfit, its state at `target`).
    fn best_on_window(
        &self,
        observers: &[WindowObserver],
        u: ArrayView2<f64>,
        y: ArrayView2<f64>,
        start: usize,
        target: usize,
    ) -> Result<(bool, f64, Array1<f64>)> {
        let w = observers.first().map_or(1, WindowObserver::window);
        let end = start.saturating_add(w);
        if end > y.nrows() || end > u.nrows() || target < start || target >= end {
            return Err(CoreError::shape(
                "trial",
                format!("samples {start}..{} for the window of w = {w}", start + w),
                format!("{} samples (target {target})", y.nrows()),
            ));
        }
        let mut best: Option<(bool, f64, Array1<f64>)> = None;
        let mut scratch = Vec::new();
        for (i, ob) in observers.iter().enumerate() {
            if !ob.observable() {
                continue;
            }
            scratch.resize(ob.scratch_len(), 0.0);
            let misfit = ob.eval(u, y, start, false, &mut scratch);
            let mut x = Array1::from(ob.state_in(&scratch).to_vec());
            let sub = &self.submodels[i];
            let mut agrees = true;
            let mut at_target = x.clone();
            for tau in start..start + w {
                agrees &= self.mode(x.view(), u.row(tau)) == i;
                if tau == target {
                    at_target = x.clone();
                }
                if tau + 1 < start + w {
                    x = sub.step(x.view(), u.row(tau));
                }
            }
            let better = match &best {
                None => true,
                Some((a, m, _)) => (agrees && !a) || (agrees == *a && misfit < *m),
            };
            if better {
                best = Some((agrees, misfit, at_target));
            }
        }
        best.ok_or_else(|| CoreError::Degenerate {
            what: "state estimate".into(),
            reason: format!(
                "no submodel observes its {} states from {w} output sample(s): use a longer \
                 window",
                self.n_states()
            ),
        })
    }

    fn window_for(&self, window: Option<usize>) -> Result<usize> {
        self.validate()?;
        let min = min_window(self.n_states(), self.n_outputs());
        let w = window.or(self.estimate_window).unwrap_or(min);
        if w < min {
            return Err(CoreError::invalid(
                "window",
                format!(
                    "w = {w} cannot observe {} states from {} outputs: need w >= {min}",
                    self.n_states(),
                    self.n_outputs()
                ),
            ));
        }
        Ok(w)
    }

    fn check_dataset(&self, data: &crate::Dataset, w: usize) -> Result<()> {
        if data.n_inputs() != self.n_inputs() || data.n_outputs() != self.n_outputs() {
            return Err(CoreError::shape(
                "dataset",
                format!(
                    "{} inputs and {} outputs (as the model)",
                    self.n_inputs(),
                    self.n_outputs()
                ),
                format!(
                    "{} inputs and {} outputs",
                    data.n_inputs(),
                    data.n_outputs()
                ),
            ));
        }
        for (k, tr) in data.trials().iter().enumerate() {
            if tr.len() <= w {
                let whence = tr.source().map_or(String::new(), |s| format!(" ({s})"));
                return Err(CoreError::shape(
                    format!("trials[{k}]{whence}"),
                    format!("at least w + 1 = {} samples (output window w = {w})", w + 1),
                    format!("{} samples", tr.len()),
                ));
            }
        }
        Ok(())
    }

    /// The state and mode at every sample of every trial of `data`, estimated from its
    /// outputs (the classification of new data), with outputs weighted by 1 / their standard
    /// deviation over `data`. `window` defaults to the recorded
    /// [`Self::estimate_window`](crate::PwaStateSpaceModel::estimate_window), else `ceil(n / q)`.
    ///
    /// When the window has more output samples than states (`q w > n`, so that a misfit can
    /// tell a window that straddles a switch), sample t uses, of the windows that contain it
    /// (starts `t - w + 1 ..= t` within the trial), the one whose estimate is best by the rule
    /// of [`Self::estimate_state`]: a submodel the partition agrees with over the whole
    /// window first, then the smallest misfit (ties keep the window starting at
    /// `min(t, T - w)`). A window that starts at t straddles the next switch on w - 1 samples
    /// before it; some window holding t lies in one mode unless a mode lasts less than w
    /// samples. With `q w = n` every window fits exactly and sample t uses the window
    /// starting at `min(t, T - w)`.
    ///
    /// Errors on a p/q mismatch, a window too short to observe the state, a trial with at most
    /// w samples, or an unobservable model.
    pub fn estimate_states(
        &self,
        data: &crate::Dataset,
        window: Option<usize>,
    ) -> Result<StateEstimates> {
        let w = self.window_for(window)?;
        self.check_dataset(data, w)?;
        let obs = self.observers(w, &output_weights(data))?;
        let total = data.n_samples();
        let mut states = Array2::zeros((total, self.n_states()));
        let mut origin = Vec::with_capacity(total);
        let mut modes = Vec::with_capacity(total);
        let search = self.n_outputs() * w > self.n_states();
        for (k, tr) in data.trials().iter().enumerate() {
            let t_len = tr.len();
            for t in 0..t_len {
                let first = t.min(t_len - w);
                let mut best = self.best_on_window(&obs, tr.u(), tr.y(), first, t)?;
                if search {
                    for start in t.saturating_sub(w - 1)..=first {
                        if start == first {
                            continue;
                        }
                        let other = self.best_on_window(&obs, tr.u(), tr.y(), start, t)?;
                        if (other.0 && !best.0) || (other.0 == best.0 && other.1 < best.1) {
                            best = other;
                        }
                    }
                }
                let x = checked_state(best.2, t)?;
                let m = self.mode(x.view(), tr.u().row(t));
                states.row_mut(origin.len()).assign(&x);
                origin.push((k, t));
                modes.push(m);
            }
        }
        Ok(StateEstimates {
            origin,
            states,
            modes,
            window: w,
        })
    }

    /// One-step-ahead prediction from measured outputs: for t = w-1 .. T-2 of every trial, the
    /// state x(t) is estimated from y(t-w+1) .. y(t) only (causal, [`Self::estimate_state`]),
    /// stepped through the mode the partition gives at `(x(t), u(t))`, and y(t+1) is predicted
    /// in the partition's mode at `(x(t+1), u(t+1))`. Row k of the result is sample
    /// `origin[k] = (trial, t+1)` with that mode. Errors as [`Self::estimate_states`].
    pub fn predict_one_step(
        &self,
        data: &crate::Dataset,
        window: Option<usize>,
    ) -> Result<crate::OneStepPrediction> {
        let w = self.window_for(window)?;
        self.check_dataset(data, w)?;
        let obs = self.observers(w, &output_weights(data))?;
        let q = self.n_outputs();
        let rows: usize = data.trials().iter().map(|t| t.len() - w).sum();
        let mut outputs = Array2::zeros((rows, q));
        let mut targets = Array2::zeros((rows, q));
        let mut modes = Vec::with_capacity(rows);
        let mut origin = Vec::with_capacity(rows);
        for (k, tr) in data.trials().iter().enumerate() {
            let (u, y) = (tr.u(), tr.y());
            for t in (w - 1)..(tr.len() - 1) {
                let (i, x) = self.estimate_checked(&obs, u, y, t + 1 - w, t)?;
                let x1 = self.submodels[i].step(x.view(), u.row(t));
                let j = self.mode(x1.view(), u.row(t + 1));
                let yhat = self.submodels[j].output(x1.view(), u.row(t + 1));
                if yhat.iter().any(|v| !v.is_finite()) {
                    return Err(CoreError::Degenerate {
                        what: format!("one-step prediction of trial {k}, sample {}", t + 1),
                        reason: "non-finite".into(),
                    });
                }
                let r = origin.len();
                outputs.row_mut(r).assign(&yhat);
                targets.row_mut(r).assign(&y.row(t + 1));
                modes.push(j);
                origin.push((k, t + 1));
            }
        }
        Ok(crate::OneStepPrediction {
            outputs,
            targets,
            modes,
            origin,
        })
    }

    /// Free-run simulation of a trial from its inputs, started at the state estimated from its
    /// first w outputs ([`Self::estimate_state`] at t = 0, outputs weighted by 1 / their standard
    /// deviation over the trial). Row t of the outputs is the model's y(t).
    pub fn simulate_trial(
        &self,
        trial: &crate::Trial,
        window: Option<usize>,
    ) -> Result<crate::SsSimulation> {
        let w = self.window_for(window)?;
        let data = crate::Dataset::new(vec![trial.clone()])?;
        self.check_dataset(&data, w)?;
        let obs = self.observers(w, &output_weights(&data))?;
        let (_, x0) = self.estimate_checked(&obs, trial.u(), trial.y(), 0, 0)?;
        self.simulate(x0.view(), trial.u())
    }
}

/// `x`, or the error that a state estimate at sample `target` is not finite.
fn checked_state(x: Array1<f64>, target: usize) -> Result<Array1<f64>> {
    if x.iter().any(|v| !v.is_finite()) {
        return Err(CoreError::Degenerate {
            what: format!("state estimate at sample {target}"),
            reason: "non-finite".into(),
        });
    }
    Ok(x)
}
