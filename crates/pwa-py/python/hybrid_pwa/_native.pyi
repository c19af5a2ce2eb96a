"""Type stubs of the extension module ``hybrid_pwa._native`` (Rust, crates/pwa-py/src).

Arrays are numpy float64 arrays unless marked int64. Arrays passed in are checked: a value that
is not a numpy array, or not float64, is a ``TypeError``; a wrong number of dimensions, a wrong
shape or a non-finite value is a ``ValueError``. Library errors are ``ValueError`` with the
library's message. Long calls release the GIL.
"""

from os import PathLike
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
Path = Union[str, PathLike[str]]

__version__: str
FORMAT_VERSION: int

class Model:
    """An identified PWA model in either form; its JSON is the command line's."""

    @staticmethod
    def from_json(text: str) -> Model:
        """Parse a model from JSON text (``ValueError`` for invalid JSON or another format version)."""
    def to_json(self) -> str:
        """The model as pretty-printed JSON (floats round-trip exactly)."""
    @staticmethod
    def load(path: Path) -> Model:
        """Read a model from a JSON file (errors name the file)."""
    def save(self, path: Path) -> None:
        """Write the model as JSON."""
    @property
    def kind(self) -> str:
        """``"pwarx"`` or ``"state_space"``."""
    @property
    def n_modes(self) -> int: ...
    @property
    def n_inputs(self) -> int: ...
    @property
    def n_outputs(self) -> int: ...
    @property
    def partition_weights(self) -> F64:
        """W (s x d): region(x) = argmax_i (W[i] . x + b[i])."""
    @property
    def partition_biases(self) -> F64:
        """b (s)."""
    def parameters(self) -> Dict[str, Any]:
        """PWARX: ``na``, ``nb``, ``nk``, ``thetas`` (list of (m+1) x q, last row affine). State
        space: ``submodels`` (list of dicts ``a``, ``b``, ``c``, ``d``, ``g``, ``h``) and
        ``partition_domain`` (``"state_input"`` or ``"state_only"``)."""
    def regions(self, points: F64) -> I64:
        """The region of each row of ``points`` (N x d) under the partition."""
    @property
    def data(self) -> Optional[Dict[str, Any]]:
        """The recorded description of the data (``inputs``, ``outputs``, ``trial``, ``time``,
        ``dt``), or None."""
    def with_data(self, columns_json: str, dt: float) -> Model:
        """The model with the column names (JSON of ``inputs``, ``outputs``, ``trial``,
        ``time``) and the sample period recorded."""
    def predict_one_step(
        self, inputs: Sequence[F64], outputs: Sequence[F64], window: Optional[int] = None
    ) -> Tuple[F64, I64, I64]:
        """One-step-ahead prediction from measured outputs over trials, either form (``pwa
        predict``): ``(outputs (N, q), modes (N,), origin (N, 2) of (trial, t))``. ``window``
        (state space only) overrides the recorded output window of the state estimate."""
    def classify(
        self, inputs: Sequence[F64], outputs: Sequence[F64], window: Optional[int] = None
    ) -> Tuple[I64, I64]:
        """The mode of every sample the model can classify (``pwa classify``): ``(modes (N,),
        origin (N, 2))``; regressor rows (PWARX) or every sample (state space, by the state
        estimated from the outputs)."""
    def estimate_states(
        self, inputs: Sequence[F64], outputs: Sequence[F64], window: Optional[int] = None
    ) -> Tuple[F64, I64, I64, int]:
        """State space: ``(states (N, n), modes (N,), origin (N, 2), window)`` estimated from
        the measured outputs of every sample."""
    def simulate_trial(
        self, u: F64, y: F64, window: Optional[int] = None
    ) -> Tuple[F64, F64, I64]:
        """State space: free run from the state estimated on the first ``w`` outputs of one trial
        (``pwa predict --simulate``): ``(states (T+1, n), outputs (T, q), modes (T,))``."""
    def simulate(self, u: F64, y_init: F64) -> Tuple[F64, I64, int]:
        """PWARX free run under ``u`` (T x p) from the initial outputs ``y_init`` (at least
        max(na, nk + nb) rows): ``(outputs (T, q), modes (T - first_time,), first_time)``."""
    def simulate_states(self, x0: F64, u: F64) -> Tuple[F64, F64, I64]:
        """State-space free run from ``x0`` (n) under ``u`` (T x p): ``(states (T+1, n),
        outputs (T, q), modes (T,))``."""
    def modes_of_states(self, states: F64, u: F64) -> I64:
        """State space: the mode of each sample from its state (T x n) and input (T x p)."""
    def __eq__(self, other: object) -> bool: ...
    def __reduce__(self) -> Tuple[Any, Tuple[str]]: ...

def identify_arx(
    inputs: Sequence[F64],
    outputs: Sequence[F64],
    dt: float,
    config_json: str,
    modes: Optional[Sequence[Optional[Sequence[int]]]] = None,
    columns_json: Optional[str] = None,
) -> Tuple[Model, Dict[str, Any]]:
    """``pwa_ident::arx::identify`` on the trials; ``config_json`` is an ``ArxConfig`` as JSON;
    ``columns_json`` (column names) is recorded in the model as ``pwa identify`` does.
    Returns the model and the library's report as a dict."""

def identify_ss(
    inputs: Sequence[F64],
    outputs: Sequence[F64],
    dt: float,
    config_json: str,
    modes: Optional[Sequence[Optional[Sequence[int]]]] = None,
    columns_json: Optional[str] = None,
) -> Tuple[Model, Dict[str, Any]]:
    """``pwa_ident::ss::identify_ss``; ``config_json`` is an ``SsConfig`` as JSON."""

def load_csv(path: Path, spec_json: str) -> Dict[str, Any]:
    """``pwa_core::load_csv``; ``spec_json`` is a ``CsvSpec`` as JSON. Returns ``inputs``,
    ``outputs`` (lists of arrays), ``modes`` (list of int64 arrays or None), ``dt`` and
    ``columns`` (``inputs``, ``outputs``, ``trial``, ``time``)."""

def select(loss: F64, config_json: str) -> Dict[str, Any]:
    """``pwa_select::select`` on ``loss`` (N x T, C or Fortran order, read in place);
    ``config_json`` is a ``SelectConfig`` as JSON. ``selected`` and ``assignment`` (``-1`` =
    outlier) are int64 arrays."""

class HybridSystem:
    """The continuous-time PWA hybrid system of a state-space model (``discrete_to_hybrid``)."""

    @staticmethod
    def from_model(model: Model, dt: float, u_ref: Optional[F64] = None) -> HybridSystem:
        """Modes by the matrix logarithm (sample period ``dt``), guards from the partition (a
        state-input partition frozen at the input ``u_ref``, default 0), resets that keep the
        output continuous. ``ValueError`` for a PWARX model, a mode without a real logarithm or
        a C without full column rank."""
    @property
    def n_modes(self) -> int: ...
    @property
    def n_states(self) -> int: ...
    @property
    def n_inputs(self) -> int: ...
    @property
    def dt(self) -> float: ...
    def mode_of(self, x: F64) -> int:
        """The mode of state ``x`` by the partition (at ``u_ref``)."""
    def affine_modes(self) -> List[Dict[str, F64]]:
        """Per mode ``{"a", "b", "c"}`` of ``x' = A x + B u + c``."""
    def guards(self, mode: int) -> List[Dict[str, Any]]:
        """Guards of ``mode``: ``normal``, ``offset`` (inside where ``normal . x + offset >= 0``),
        ``target``, ``reset_matrix``, ``reset_offset``."""
    def simulate(
        self,
        x0: F64,
        t_end: float,
        inputs: F64,
        knots: Optional[F64] = None,
        t0: float = 0.0,
        mode: Optional[int] = None,
        integrator: str = "exact",
        samples: int = 201,
        rtol: float = 1e-8,
        atol: float = 1e-10,
    ) -> Dict[str, Any]:
        """Simulate from ``x0`` at ``t0`` to ``t_end`` under piecewise-constant ``inputs``
        (K x p; piece k starts at ``knots[k]``, default K equal pieces). ``mode`` defaults to
        the partition's mode of ``x0``; ``integrator`` is ``"exact"`` (matrix exponentials) or
        ``"rk45"`` (``rtol``, ``atol``). Returns ``t`` (samples), ``x`` (samples x n), ``mode``
        (int64), and the events ``event_t``, ``event_mode_before``, ``event_mode_after``,
        ``event_x_minus``, ``event_x_plus``."""
    def extremize_final(
        self,
        x0: F64,
        t_end: float,
        inputs: F64,
        weights: F64,
        knots: Optional[F64] = None,
        t0: float = 0.0,
        mode: Optional[int] = None,
    ) -> ControlProblem:
        """Minimize ``weights . x(t_end)`` over the piece values (``weights = -e_i`` maximizes
        state ``i``), starting from ``inputs``."""
    def track(
        self,
        x0: F64,
        t_end: float,
        inputs: F64,
        times: F64,
        reference: F64,
        rho: float = 0.0,
        knots: Optional[F64] = None,
        t0: float = 0.0,
        mode: Optional[int] = None,
    ) -> ControlProblem:
        """Minimize ``sum_k w_k (|x(t_k) - reference[k]|^2 + rho |u(t_k)|^2)`` (trapezoid
        weights over ``times``, increasing within ``[t0, t_end]``)."""

class ControlProblem:
    """A ready control problem over piecewise-constant inputs, simulated by the exact flow."""

    @property
    def shape(self) -> Tuple[int, int]:
        """(K pieces, p inputs)."""
    def initial(self) -> F64:
        """The piece values the problem was made with."""
    def cost(self, inputs: F64) -> float: ...
    def gradient(self, inputs: F64) -> Dict[str, Any]:
        """``cost``, ``d_inputs`` (K x p, by the costate through the transitions), ``d_x0``,
        ``transitions``, ``events_on_knots``, ``grazes``."""
    def optimize(
        self,
        lower: Union[float, F64, None] = None,
        upper: Union[float, F64, None] = None,
        start: Optional[F64] = None,
        solver: str = "lbfgsb",
        max_iters: int = 200,
        grad_tol: float = 1e-6,
        memory: int = 10,
    ) -> Dict[str, Any]:
        """Minimize within ``lower <= u <= upper`` (numbers or K x p arrays) with L-BFGS-B
        (``"lbfgsb"``) or L-BFGS with a change of variables (``"lbfgs"``). Returns ``inputs``
        (the optimum), ``cost``, ``cost_before``, ``cost_history``, ``grad_norms``,
        ``iterations``, ``evaluations``, ``status``."""
    def simulate(self, inputs: F64, samples: int = 201) -> Dict[str, Any]:
        """The execution at ``inputs``, as ``HybridSystem.simulate``."""
