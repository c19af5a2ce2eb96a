//! Affine submodels: input/output (paper eq. 3) and state-space (paper eq. 1).

use ndarray::{Array1, Array2, ArrayView1, ArrayView2, ArrayViewMut1, Axis};
use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result, check_finite};
use crate::regressor::RegressorSpec;

/// An affine input/output submodel `y(t) = theta^T [r(t); 1]` (paper eq. 3).
///
/// `theta` is `(m+1) x q`: rows `0..m` multiply the regressor entries (in the order of
/// [`crate::RegressorSpec::fill`]), the last row is the affine term.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ArxData", into = "ArxData")]
pub struct ArxSubmodel {
    theta: Array2<f64>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ArxData {
    theta: Array2<f64>,
}

impl TryFrom<ArxData> for ArxSubmodel {
    type Error = CoreError;
    fn try_from(d: ArxData) -> Result<Self> {
        ArxSubmodel::new(d.theta)
    }
}

impl From<ArxSubmodel> for ArxData {
    fn from(s: ArxSubmodel) -> Self {
        ArxData { theta: s.theta }
    }
}

impl ArxSubmodel {
    /// Builds a submodel from `theta` ((m+1) x q, last row affine); errors if it has no row
    /// or column or a non-finite entry.
    pub fn new(theta: Array2<f64>) -> Result<Self> {
        if theta.nrows() == 0 {
            return Err(CoreError::invalid(
                "theta",
                "needs m + 1 >= 1 rows (the last row is the affine term)",
            ));
        }
        if theta.ncols() == 0 {
            return Err(CoreError::invalid("theta", "needs q >= 1 columns"));
        }
        check_finite("theta", &theta)?;
        Ok(ArxSubmodel { theta })
    }

    /// The parameters theta ((m+1) x q).
    pub fn theta(&self) -> ArrayView2<'_, f64> {
        self.theta.view()
    }

    /// Regressor length m.
    pub fn dim(&self) -> usize {
        self.theta.nrows() - 1
    }

    /// Number of outputs q.
    pub fn n_outputs(&self) -> usize {
        self.theta.ncols()
    }

    /// The prediction `theta^T [r; 1]`.
    ///
    /// # Panics
    /// If `r.len() != self.dim()` (a programmer error).
    pub fn predict(&self, r: ArrayView1<f64>) -> Array1<f64> {
        let mut out = Array1::zeros(self.n_outputs());
        self.predict_into(r, out.view_mut());
        out
    }

    /// Free-run simulation of this submodel alone: the past outputs in the regressor are its
    /// own predictions.
    ///
    /// `u` is T x p; `y_init` (at least `spec.first_time()` rows, q columns) gives the outputs
    /// at `t = 0..first_time`. Returns the T x q outputs (the first `first_time` rows copied
    /// from `y_init`). Errors if the shapes do not fit `spec` and theta.
    pub fn simulate(
        &self,
        spec: &RegressorSpec,
        u: ArrayView2<f64>,
        y_init: ArrayView2<f64>,
    ) -> Result<Array2<f64>> {
        let q = self.n_outputs();
        let t0 = spec.first_time();
        if y_init.ncols() != q || y_init.nrows() < t0 {
            return Err(CoreError::shape(
                "y_init",
                format!("at least {t0} rows and {q} columns"),
                format!("{} x {}", y_init.nrows(), y_init.ncols()),
            ));
        }
        if spec.dim(u.ncols(), q) != self.dim() {
            return Err(CoreError::shape(
                "u",
                format!(
                    "columns p with q*na + p*(nb+1) = {} (theta has m + 1 rows)",
                    self.dim()
                ),
                format!("{} columns", u.ncols()),
            ));
        }
        if u.nrows() < t0 {
            return Err(CoreError::shape(
                "u",
                format!("at least {t0} rows"),
                format!("{} rows", u.nrows()),
            ));
        }
        let mut y = Array2::zeros((u.nrows(), q));
        for t in 0..t0 {
            y.row_mut(t).assign(&y_init.row(t));
        }
        let mut r = Array1::zeros(self.dim());
        for t in t0..u.nrows() {
            let (past, mut now) = y.view_mut().split_at(Axis(0), t);
            spec.fill(past.view(), u, t, r.view_mut());
            self.predict_into(r.view(), now.row_mut(0));
        }
        Ok(y)
    }

    /// Allocation-free [`ArxSubmodel::predict`] into `out` (length q).
    ///
    /// # Panics
    /// If `r.len() != self.dim()` or `out.len() != self.n_outputs()`.
    pub fn predict_into(&self, r: ArrayView1<f64>, mut out: ArrayViewMut1<f64>) {
        let m = self.dim();
        assert_eq!(
            r.len(),
            m,
            "ArxSubmodel::predict: regressor has wrong length"
        );
        assert_eq!(
            out.len(),
            self.n_outputs(),
            "ArxSubmodel::predict: wrong output length"
        );
        for j in 0..self.n_outputs() {
            let col = self.theta.column(j);
            let mut acc = col[m];
            for i in 0..m {
                acc += col[i] * r[i];
            }
            out[j] = acc;
        }
    }
}

/// An affine state-space submodel (paper eq. 1, without the noise terms):
/// `x(t+1) = A x(t) + B u(t) + g`, `y(t) = C x(t) + D u(t) + h`.
///
/// Shapes: `a` n x n, `b` n x p, `c` q x n, `d` q x p, `g` n, `h` q. Build with
/// [`StateSpaceSubmodel::new`], which checks them; the methods assume they hold.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SsData", into = "SsData")]
pub struct StateSpaceSubmodel {
    /// State matrix A (n x n).
    pub a: Array2<f64>,
    /// Input matrix B (n x p).
    pub b: Array2<f64>,
    /// Output matrix C (q x n).
    pub c: Array2<f64>,
    /// Feedthrough matrix D (q x p).
    pub d: Array2<f64>,
    /// State offset g (n).
    pub g: Array1<f64>,
    /// Output offset h (q).
    pub h: Array1<f64>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SsData {
    a: Array2<f64>,
    b: Array2<f64>,
    c: Array2<f64>,
    d: Array2<f64>,
    g: Array1<f64>,
    h: Array1<f64>,
}

impl TryFrom<SsData> for StateSpaceSubmodel {
    type Error = CoreError;
    fn try_from(s: SsData) -> Result<Self> {
        StateSpaceSubmodel::new(s.a, s.b, s.c, s.d, s.g, s.h)
    }
}

impl From<StateSpaceSubmodel> for SsData {
    fn from(s: StateSpaceSubmodel) -> Self {
        SsData {
            a: s.a,
            b: s.b,
            c: s.c,
            d: s.d,
            g: s.g,
            h: s.h,
        }
    }
}

fn check_dim2(name: &str, m: &Array2<f64>, rows: usize, cols: usize, what: &str) -> Result<()> {
    if m.dim() != (rows, cols) {
        return Err(CoreError::shape(
            name,
            format!("{rows} x {cols} ({what})"),
            format!("{} x {}", m.nrows(), m.ncols()),
        ));
    }
    Ok(())
}

impl StateSpaceSubmodel {
    /// Builds a submodel, checking shapes (n >= 1 from `a`, p from `b`, q from `c`) and that
    /// every entry is finite. p = 0 (no input) and q = 0 (no output) are allowed.
    pub fn new(
        a: Array2<f64>,
        b: Array2<f64>,
        c: Array2<f64>,
        d: Array2<f64>,
        g: Array1<f64>,
        h: Array1<f64>,
    ) -> Result<Self> {
        let s = StateSpaceSubmodel { a, b, c, d, g, h };
        s.validate()?;
        Ok(s)
    }

    /// Checks the invariants [`StateSpaceSubmodel::new`] establishes (the fields are public):
    /// n >= 1, the shapes of the matrices and offsets agree, every entry is finite.
    pub fn validate(&self) -> Result<()> {
        let StateSpaceSubmodel { a, b, c, d, g, h } = self;
        let n = a.nrows();
        if n == 0 {
            return Err(CoreError::invalid(
                "a",
                "the state dimension n must be >= 1",
            ));
        }
        check_dim2("a", a, n, n, "square")?;
        let p = b.ncols();
        check_dim2("b", b, n, p, "n x p, n from a")?;
        let q = c.nrows();
        check_dim2("c", c, q, n, "q x n, n from a")?;
        check_dim2("d", d, q, p, "q x p, q from c, p from b")?;
        if g.len() != n {
            return Err(CoreError::shape(
                "g",
                format!("{n} entries (n)"),
                format!("{}", g.len()),
            ));
        }
        if h.len() != q {
            return Err(CoreError::shape(
                "h",
                format!("{q} entries (q)"),
                format!("{}", h.len()),
            ));
        }
        for (name, m) in [("a", a), ("b", b), ("c", c), ("d", d)] {
            check_finite(name, m)?;
        }
        check_finite("g", g)?;
        check_finite("h", h)?;
        Ok(())
    }

    /// State dimension n.
    pub fn n_states(&self) -> usize {
        self.a.nrows()
    }

    /// Number of inputs p.
    pub fn n_inputs(&self) -> usize {
        self.b.ncols()
    }

    /// Number of outputs q.
    pub fn n_outputs(&self) -> usize {
        self.c.nrows()
    }

    /// The next state `A x + B u + g`.
    ///
    /// # Panics
    /// On wrong lengths of `x` or `u` (programmer errors).
    pub fn step(&self, x: ArrayView1<f64>, u: ArrayView1<f64>) -> Array1<f64> {
        self.a.dot(&x) + self.b.dot(&u) + &self.g
    }

    /// The output `C x + D u + h`.
    ///
    /// # Panics
    /// On wrong lengths of `x` or `u` (programmer errors).
    pub fn output(&self, x: ArrayView1<f64>, u: ArrayView1<f64>) -> Array1<f64> {
        self.c.dot(&x) + self.d.dot(&u) + &self.h
    }

    /// Allocation-free [`Self::step`] and [`Self::output`]: writes x(t+1) into `x_next` and
    /// y(t) into `y`.
    ///
    /// # Panics
    /// On wrong lengths (programmer errors).
    pub fn step_into(
        &self,
        x: ArrayView1<f64>,
        u: ArrayView1<f64>,
        mut x_next: ArrayViewMut1<f64>,
        mut y: ArrayViewMut1<f64>,
    ) {
        let (n, p, q) = (self.n_states(), self.n_inputs(), self.n_outputs());
        assert_eq!(x.len(), n, "StateSpaceSubmodel: state has wrong length");
        assert_eq!(u.len(), p, "StateSpaceSubmodel: input has wrong length");
        assert_eq!(
            x_next.len(),
            n,
            "StateSpaceSubmodel: x_next has wrong length"
        );
        assert_eq!(y.len(), q, "StateSpaceSubmodel: y has wrong length");
        for i in 0..n {
            let mut acc = self.g[i];
            for j in 0..n {
                acc += self.a[[i, j]] * x[j];
            }
            for j in 0..p {
                acc += self.b[[i, j]] * u[j];
            }
            x_next[i] = acc;
        }
        for i in 0..q {
            let mut acc = self.h[i];
            for j in 0..n {
                acc += self.c[[i, j]] * x[j];
            }
            for j in 0..p {
                acc += self.d[[i, j]] * u[j];
            }
            y[i] = acc;
        }
    }

    /// Free-run simulation from `x0` under inputs `u` (T x p).
    ///
    /// Returns `(states, outputs)`: `states` is (T+1) x n with row t = x(t) (row 0 = x0, row T
    /// the state after the last input), `outputs` is T x q with row t = y(t).
    ///
    /// # Panics
    /// If `x0.len() != n` or `u.ncols() != p` (programmer errors).
    pub fn simulate(&self, x0: ArrayView1<f64>, u: ArrayView2<f64>) -> (Array2<f64>, Array2<f64>) {
        let t_len = u.nrows();
        let mut states = Array2::zeros((t_len + 1, self.n_states()));
        let mut outputs = Array2::zeros((t_len, self.n_outputs()));
        states.row_mut(0).assign(&x0);
        for t in 0..t_len {
            let (head, mut tail) = states.view_mut().split_at(ndarray::Axis(0), t + 1);
            self.step_into(head.row(t), u.row(t), tail.row_mut(0), outputs.row_mut(t));
        }
        (states, outputs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn shapes_are_checked() {
        let e = StateSpaceSubmodel::new(
            array![[1.0]],
            array![[1.0]],
            array![[1.0, 0.0]],
            array![[0.0]],
            array![0.0],
            array![0.0],
        )
        .unwrap_err();
        assert!(matches!(e, CoreError::Shape { ref parameter, .. } if parameter == "c"));
        assert!(ArxSubmodel::new(Array2::zeros((0, 1))).is_err());
    }

    #[test]
    fn scalar_state_space_matches_closed_form() {
        // x+ = 0.5 x + u + 1, y = 2 x + 3 u - 1; from x0 = 2 with u = 1, 0.
        let s = StateSpaceSubmodel::new(
            array![[0.5]],
            array![[1.0]],
            array![[2.0]],
            array![[3.0]],
            array![1.0],
            array![-1.0],
        )
        .unwrap();
        let (x, y) = s.simulate(array![2.0].view(), array![[1.0], [0.0]].view());
        // x1 = 1 + 1 + 1 = 3, x2 = 1.5 + 0 + 1 = 2.5; y0 = 4 + 3 - 1 = 6, y1 = 6 + 0 - 1 = 5.
        assert_eq!(x, array![[2.0], [3.0], [2.5]]);
        assert_eq!(y, array![[6.0], [5.0]]);
        assert_eq!(s.step(array![2.0].view(), array![1.0].view()), array![3.0]);
        assert_eq!(
            s.output(array![2.0].view(), array![1.0].view()),
            array![6.0]
        );
    }

    #[test]
    fn arx_predict_uses_affine_last_row() {
        let s = ArxSubmodel::new(array![[2.0], [-1.0], [0.5]]).unwrap();
        assert_eq!(s.predict(array![1.0, 3.0].view()), array![2.0 - 3.0 + 0.5]);
    }
}
