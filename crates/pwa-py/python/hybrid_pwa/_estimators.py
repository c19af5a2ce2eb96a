"""scikit-learn estimators on the identification pipelines: ``PwarxRegressor``, ``StateSpacePwa``.

Both follow scikit-learn's conventions: the constructor stores hyperparameters only, ``fit``
returns ``self``, fitted attributes end in ``_``, ``get_params``/``set_params`` come from
``BaseEstimator``. Data are trials of a dynamical system: ``X`` holds the inputs ``u`` (``T x p``)
and ``y`` the outputs (``T`` or ``T x q``) of one trial, or ``X`` and ``y`` are lists of such
arrays, one per trial (regressors never straddle two trials). The work is done by the library
(``pwa_ident::arx::identify``, ``pwa_ident::ss::identify_ss``), the same calls ``pwa identify``
makes, with the GIL released.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.metrics import r2_score
from sklearn.utils.validation import check_array, check_is_fitted, validate_data

from . import _native
from ._native import HybridSystem, Model
from ._select import Selection, settings_json

ArrayLike = Any
Trials = Union[ArrayLike, Sequence[np.ndarray]]


def _is_trial_list(X: Any) -> bool:
    """A list or tuple of ndarrays (or an empty one) is a list of trials; anything else is one
    array-like (a list of rows is one trial)."""
    return isinstance(X, (list, tuple)) and (len(X) == 0 or isinstance(X[0], np.ndarray))


def _as_2d(a: Any, name: str) -> np.ndarray:
    a = check_array(a, dtype=np.float64, ensure_all_finite=False, ensure_2d=True, input_name=name)
    return np.ascontiguousarray(a)


def _outputs_2d(y: Any, name: str) -> Tuple[np.ndarray, bool]:
    y = check_array(
        y, dtype=np.float64, ensure_all_finite=False, ensure_2d=False, input_name=name
    )
    if y.ndim == 1:
        return np.ascontiguousarray(y.reshape(-1, 1)), True
    if y.ndim != 2:
        raise ValueError(f"{name}: expected a 1-D or 2-D array, got shape {y.shape}")
    return np.ascontiguousarray(y), False


def _trials(
    est: BaseEstimator, X: Trials, y: Any, *, reset: bool, need_y: bool = True
) -> Tuple[List[np.ndarray], Optional[List[np.ndarray]], bool, bool]:
    """Validated trials ``(us, ys, was_list, y_1d)``; sets or checks ``n_features_in_``."""
    if _is_trial_list(X):
        if need_y and (y is None or not isinstance(y, (list, tuple)) or len(y) != len(X)):
            raise ValueError(
                f"X is a list of {len(X)} trials, so y must be a list of as many output arrays"
            )
        us = [_as_2d(x, f"X[{k}]") for k, x in enumerate(X)]
        if us:
            p = us[0].shape[1]
            for k, u in enumerate(us):
                if u.shape[1] != p:
                    raise ValueError(
                        f"X[{k}] has {u.shape[1]} features, X[0] has {p} (every trial has the same inputs)"
                    )
            if reset:
                est.n_features_in_ = p
            elif p != est.n_features_in_:
                raise ValueError(
                    f"X has {p} features, but {type(est).__name__} is expecting "
                    f"{est.n_features_in_} features as input."
                )
        ys = None
        one_d = False
        if y is not None:
            pairs = [_outputs_2d(v, f"y[{k}]") for k, v in enumerate(y)]
            ys = [v for v, _ in pairs]
            one_d = bool(pairs) and all(d for _, d in pairs)
        return us, ys, True, one_d
    # NaN and inf go to the library, whose message names the trial, row and column.
    kw: Dict[str, Any] = dict(
        dtype=np.float64, ensure_all_finite=False, ensure_min_samples=2 if reset else 1
    )
    if need_y:
        X, y = validate_data(est, X, y, reset=reset, multi_output=True, y_numeric=True, **kw)
    else:
        X = validate_data(est, X, reset=reset, **kw)
    us = [np.ascontiguousarray(X)]
    if y is None:
        return us, None, False, False
    y2, one_d = _outputs_2d(y, "y")
    if y2.shape[0] != us[0].shape[0]:
        raise ValueError(f"X has {us[0].shape[0]} samples but y has {y2.shape[0]}")
    return us, [y2], False, one_d


def _shape_back(outs: List[np.ndarray], was_list: bool, one_d: bool) -> Any:
    outs = [o[:, 0] if one_d else o for o in outs]
    return outs if was_list else outs[0]


def _scatter(
    values: np.ndarray, origin: np.ndarray, lengths: Sequence[int], fill: Any
) -> List[np.ndarray]:
    """Per trial ``k``, an array of ``lengths[k]`` rows holding ``values[r]`` at row ``t`` for
    every ``origin[r] = (k, t)`` and ``fill`` elsewhere (``fill`` may be a list of arrays, one
    per trial, to start from)."""
    outs = []
    for k, n in enumerate(lengths):
        if isinstance(fill, list):
            o = fill[k].copy()
        else:
            o = np.full((n,) + values.shape[1:], fill, dtype=values.dtype)
        rows = origin[:, 0] == k
        o[origin[rows, 1]] = values[rows]
        outs.append(o)
    return outs


def _columns(columns: Optional[Dict[str, Any]]) -> Optional[str]:
    """The column names to record in the model, as JSON for the binding (``None``: none)."""
    if columns is None:
        return None
    keys = ("inputs", "outputs", "trial", "time")
    unknown = set(columns) - set(keys)
    if unknown:
        raise ValueError(f"columns: unknown keys {sorted(unknown)} (expected {list(keys)})")
    return settings_json({k: columns.get(k) for k in keys})


def _labels(v: Sequence[Optional[int]]) -> np.ndarray:
    return np.array([-1 if a is None else a for a in v], dtype=np.int64)


class _ModelEstimator(BaseEstimator):
    """What both estimators share: the fitted model's common attributes, ``save`` and
    ``from_model``."""

    _kind = ""

    def _set_common(self, model: Model, report: Optional[Dict[str, Any]], q: int, one_d: bool) -> Dict[str, Any]:
        self.model_ = model
        self.n_outputs_ = q
        self.y_1d_ = one_d
        self.n_modes_ = model.n_modes
        self.partition_weights_ = model.partition_weights
        self.partition_biases_ = model.partition_biases
        self.report_ = report
        return model.parameters()

    def _set_fitted(self, model: Model, report: Optional[Dict[str, Any]], q: int, one_d: bool) -> None:
        raise NotImplementedError

    @classmethod
    def _hyper_from(cls, model: Model) -> Dict[str, Any]:
        raise NotImplementedError

    @classmethod
    def from_model(cls, model: Union[Model, str], dt: float = 1.0) -> Any:
        """A fitted estimator from a model (a :class:`Model` or the path of a JSON file written
        by ``pwa identify`` or :meth:`save`). Hyperparameters that the model fixes are the
        model's; report attributes (``assignment_``, ``selection_``, ...) are absent."""
        if not isinstance(model, Model):
            model = Model.load(str(model))
        if model.kind != cls._kind:
            raise ValueError(f"the model is a {model.kind} model, not a {cls._kind} model")
        est = cls(dt=dt, **cls._hyper_from(model))
        est.n_features_in_ = model.n_inputs
        est._set_fitted(model, None, model.n_outputs, False)
        return est

    def save(self, path: str) -> None:
        """Write the fitted model as JSON (readable by ``pwa predict`` and :meth:`from_model`)."""
        check_is_fitted(self)
        self.model_.save(str(path))


class PwarxRegressor(RegressorMixin, _ModelEstimator):
    """Piecewise-affine ARX regression (paper eqs. 3-5, Section 2.2-2.3).

    ``y(t) = theta_i^T [r(t); 1]`` in region ``i`` of a polyhedral partition of the regressor
    ``r(t) = [y(t-1) .. y(t-na); u(t-nk) .. u(t-nk-nb)]``; ``na = 0`` is a static
    piecewise-affine regression of ``y`` on ``X``. ``fit`` runs the library's pipeline:
    local least-squares candidates (``neighbours`` nearest regressors each), the certified
    selection of at most ``modes`` of them (``outlier_cost`` rho makes observations no submodel
    explains below rho outliers), a multi-class linear SVM partition and a refit.

    Parameters mirror ``pwa identify``'s options: ``loss`` is ``"squared"``, ``"absolute"`` or
    ``"huber"`` (threshold ``huber_delta``); ``candidates`` (with ``seed``) uses a random subset
    of that many regressors as candidate centres; ``dt`` is the sample period (seconds);
    ``gap`` and ``solver`` go to the selection; ``refine_passes``, ``relabel_by_partition`` and
    ``region_splits`` (``--region-splits``: at most that many modes that no convex region holds
    are split into convex pieces, so ``n_modes_`` can exceed ``modes``; default 0 = off) to the pipeline
    (``pwa_ident::arx::ArxConfig``).

    Fitted attributes: ``model_`` (:class:`Model`, JSON-compatible with the command line),
    ``n_features_in_`` (p), ``n_outputs_`` (q), ``n_modes_``, ``thetas_`` (``s x (m+1) x q``,
    last row affine), ``partition_weights_`` and ``partition_biases_`` (region ``i`` maximizes
    ``W[i] . r + b[i]``), ``assignment_`` (per regressor row, the selection's mode, ``-1`` =
    outlier), ``modes_`` (final labels), ``origin_`` (``(trial, t)`` of each row), ``counts_``,
    ``outliers_``, ``selection_`` (:class:`Selection`: cost, bound, gap, status) and ``report_``
    (the library's report as a dict).
    """

    def __init__(
        self,
        modes: int = 2,
        na: int = 1,
        nb: int = 0,
        nk: int = 0,
        neighbours: Optional[int] = None,
        loss: str = "squared",
        huber_delta: float = 1.0,
        outlier_cost: Optional[float] = None,
        candidates: Optional[int] = None,
        seed: int = 0,
        dt: float = 1.0,
        gap: float = 1e-6,
        solver: str = "auto",
        refine_passes: int = 1,
        relabel_by_partition: bool = True,
        region_splits: int = 0,
    ) -> None:
        self.modes = modes
        self.na = na
        self.nb = nb
        self.nk = nk
        self.neighbours = neighbours
        self.loss = loss
        self.huber_delta = huber_delta
        self.outlier_cost = outlier_cost
        self.candidates = candidates
        self.seed = seed
        self.dt = dt
        self.gap = gap
        self.solver = solver
        self.refine_passes = refine_passes
        self.relabel_by_partition = relabel_by_partition
        self.region_splits = region_splits

    def _config(self) -> Dict[str, Any]:
        """The library's ``ArxConfig`` (as ``pwa identify`` builds it from the same options)."""
        if self.loss == "huber":
            loss: Any = {"huber": {"delta": self.huber_delta}}
        else:
            loss = self.loss
        sampling: Any = "all"
        if self.candidates is not None:
            sampling = {"random": {"count": self.candidates, "seed": self.seed}}
        return {
            "regressor": {"na": self.na, "nb": self.nb, "nk": self.nk},
            "candidates": {"neighbours": self.neighbours, "sampling": sampling},
            "loss": loss,
            "select": {
                "modes": self.modes,
                "outlier_cost": self.outlier_cost,
                "gap_tolerance": self.gap,
                "solver": self.solver,
            },
            "refine_passes": self.refine_passes,
            "relabel_by_partition": self.relabel_by_partition,
            "max_region_splits": self.region_splits,
        }

    def fit(self, X: Trials, y: Any, columns: Optional[Dict[str, Any]] = None) -> "PwarxRegressor":
        """Identify the model from inputs ``X`` and outputs ``y`` (one trial or lists of trials).

        ``columns`` (the data's column names, e.g. ``load_csv(...)["columns"]``: ``inputs``,
        ``outputs``, ``trial``, ``time``) are recorded in the model with ``dt``, as ``pwa
        identify`` records them, so that ``pwa predict`` / ``pwa classify`` need no column options
        (and the JSON is the command line's to the byte).

        Raises ``ValueError`` with the library's message for bad data (NaN, too short trials,
        mismatched shapes, an empty list of trials) or settings (``modes = 0``, ...).
        """
        us, ys, _, one_d = _trials(self, X, y, reset=True)
        assert ys is not None
        model, report = _native.identify_arx(
            us, ys, float(self.dt), settings_json(self._config()), None, _columns(columns)
        )
        self._set_fitted(model, report, ys[0].shape[1] if ys else 1, one_d)
        return self

    _kind = "pwarx"

    def _set_fitted(self, model: Model, report: Optional[Dict[str, Any]], q: int, one_d: bool) -> None:
        params = self._set_common(model, report, q, one_d)
        self.thetas_ = np.stack(params["thetas"])
        self.first_time_ = max(params["na"], params["nk"] + params["nb"])
        if report is not None:
            self.assignment_ = _labels(report["assignment"])
            self.modes_ = _labels(report["modes"])
            self.origin_ = np.array(report["origin"], dtype=np.int64).reshape(-1, 2)
            self.counts_ = np.array(report["counts"], dtype=np.int64)
            self.outliers_ = np.array(report["outliers"], dtype=np.int64)
            self.selection_ = Selection.from_dict(report["selection"])

    @classmethod
    def _hyper_from(cls, model: Model) -> Dict[str, Any]:
        p = model.parameters()
        return {"modes": model.n_modes, "na": p["na"], "nb": p["nb"], "nk": p["nk"]}

    def predict(self, X: Trials, y: Any = None, y_init: Any = None) -> Any:
        """Outputs for inputs ``X`` (one trial or a list of trials), same shape as the fitted ``y``.

        With measured outputs ``y``: one-step-ahead prediction (the regressor holds measured past
        outputs). Without: free-run simulation, the past outputs being the model's own, started
        from ``y_init`` (``max(na, nk + nb)`` rows; default zeros). Rows before that first time
        repeat the measured (or initial) outputs, which the regressor needs.
        """
        check_is_fitted(self)
        us, ys, was_list, _ = _trials(self, X, y, reset=False, need_y=y is not None)
        t0 = self.first_time_
        outs = []
        if ys is not None:
            preds, _, origin = self.model_.predict_one_step(us, ys)
            outs = _scatter(preds, origin, [len(u) for u in us], ys)
        else:
            inits = y_init if isinstance(y_init, (list, tuple)) else [y_init] * len(us)
            for u, yi in zip(us, inits):
                if yi is None:
                    yi = np.zeros((t0, self.n_outputs_))
                else:
                    yi, _ = _outputs_2d(yi, "y_init")
                outs.append(self.model_.simulate(u, yi)[0])
        return _shape_back(outs, was_list, self.y_1d_)

    def score(self, X: Trials, y: Any, sample_weight: Any = None) -> float:
        """R^2 of the one-step-ahead prediction (``predict(X, y)``) over the predicted rows."""
        check_is_fitted(self)
        pred = self.predict(X, y)
        if not isinstance(pred, list):
            pred, y = [pred], [y]
        t0 = self.first_time_
        yt = np.concatenate([np.asarray(v, dtype=np.float64)[t0:] for v in y])
        yp = np.concatenate([np.asarray(v)[t0:] for v in pred])
        return float(r2_score(yt, yp, sample_weight=sample_weight))

    def classify(self, X: Trials, y: Any) -> Any:
        """The mode (region of the partition) of every regressor row of the data, per trial
        (int64, ``-1`` before the first time ``max(na, nk + nb)``): the library's
        ``PwarxModel::classify``, the call of ``pwa classify``."""
        check_is_fitted(self)
        us, ys, was_list, _ = _trials(self, X, y, reset=False)
        modes, origin = self.model_.classify(us, ys)
        outs = _scatter(modes, origin, [len(u) for u in us], -1)
        return outs if was_list else outs[0]

    def __sklearn_tags__(self):  # type: ignore[no-untyped-def]
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = True
        return tags


class StateSpacePwa(RegressorMixin, _ModelEstimator):
    """State-space PWA identification (paper eqs. 1-2): modes ``x(t+1) = A_i x + B_i u + g_i``,
    ``y = C_i x + D_i u + h_i``, switched by a polyhedral partition of ``[x; u]``
    (``partition_domain="state_input"``) or ``x`` (``"state_only"``).

    ``fit`` runs the library's pipeline: subspace identification (order ``order``) of every
    segment of ``segment`` samples (every ``stride``), the certified selection of at most
    ``modes`` of them, a common state basis, the refit and the SVM partition
    (``pwa_ident::ss::SsConfig``; ``window`` is the output window of the state estimate).

    Fitted attributes: ``model_``, ``n_features_in_`` (p), ``n_outputs_`` (q), ``n_modes_``,
    ``submodels_`` (list of dicts ``a, b, c, d, g, h``), ``partition_weights_``,
    ``partition_biases_``, ``assignment_`` (per observation, ``-1`` = outlier), ``observations_``
    (``(trial, t)``), ``states_`` (estimated states, NaN rows for outliers), ``selection_``,
    ``misclassification_`` (against ``true_modes`` given to ``fit``, else None), ``report_``.
    """

    def __init__(
        self,
        modes: int = 2,
        order: int = 2,
        segment: int = 20,
        stride: int = 1,
        window: Optional[int] = None,
        outlier_cost: Optional[float] = None,
        partition_domain: str = "state_input",
        dt: float = 1.0,
        gap: float = 1e-6,
        solver: str = "auto",
        refit: bool = True,
        normalize_outputs: bool = True,
    ) -> None:
        self.modes = modes
        self.order = order
        self.segment = segment
        self.stride = stride
        self.window = window
        self.outlier_cost = outlier_cost
        self.partition_domain = partition_domain
        self.dt = dt
        self.gap = gap
        self.solver = solver
        self.refit = refit
        self.normalize_outputs = normalize_outputs

    def _config(self) -> Dict[str, Any]:
        """The library's ``SsConfig`` (as ``pwa identify --form ss`` builds it)."""
        return {
            "order": self.order,
            "segment": self.segment,
            "stride": self.stride,
            "window": self.window,
            "modes": self.modes,
            "outlier_cost": self.outlier_cost,
            "partition_domain": self.partition_domain,
            "normalize_outputs": self.normalize_outputs,
            "refit": self.refit,
            "solver": self.solver,
            "gap_tolerance": self.gap,
        }

    def fit(
        self, X: Trials, y: Any, true_modes: Any = None, columns: Optional[Dict[str, Any]] = None
    ) -> "StateSpacePwa":
        """Identify the model from inputs ``X`` and outputs ``y`` (one trial or lists); optional
        ``true_modes`` (int array per trial) only score the result (``misclassification_``);
        ``columns`` are recorded in the model as by :meth:`PwarxRegressor.fit`."""
        us, ys, was_list, one_d = _trials(self, X, y, reset=True)
        assert ys is not None
        truth = None
        if true_modes is not None:
            tm = true_modes if was_list else [true_modes]
            truth = [None if m is None else [int(v) for v in np.asarray(m).ravel()] for m in tm]
        model, report = _native.identify_ss(
            us, ys, float(self.dt), settings_json(self._config()), truth, _columns(columns)
        )
        self._set_fitted(model, report, ys[0].shape[1] if ys else 1, one_d)
        return self

    _kind = "state_space"

    def _set_fitted(self, model: Model, report: Optional[Dict[str, Any]], q: int, one_d: bool) -> None:
        params = self._set_common(model, report, q, one_d)
        self.submodels_ = params["submodels"]
        if report is not None:
            sel = Selection.from_dict(report["selection"])
            self.selection_ = sel
            self.assignment_ = sel.assignment
            self.observations_ = np.array(report["observations"], dtype=np.int64).reshape(-1, 2)
            n = self.submodels_[0]["a"].shape[0]
            self.states_ = np.array(
                [[np.nan] * n if s is None else s for s in report["states"]], dtype=np.float64
            ).reshape(-1, n)
            self.misclassification_ = report.get("misclassification")

    @classmethod
    def _hyper_from(cls, model: Model) -> Dict[str, Any]:
        p = model.parameters()
        order = p["submodels"][0]["a"].shape[0]
        return {"modes": model.n_modes, "order": order, "partition_domain": p["partition_domain"]}

    def simulate(self, X: Trials, x0: Any = None, y: Any = None) -> Dict[str, Any]:
        """Free run of one trial under inputs ``X`` (T x p): from the state ``x0`` (n), or, with
        measured outputs ``y`` instead, from the state estimated on the first ``w`` of them
        (``PwaStateSpaceModel::simulate_trial``, the call of ``pwa predict --simulate``). A dict
        with ``states`` (``(T+1) x n``), ``outputs`` (``T x q``) and ``modes`` (T)."""
        check_is_fitted(self)
        if (x0 is None) == (y is None):
            raise ValueError("simulate: give exactly one of x0 (the initial state) and y "
                             "(measured outputs to estimate it from)")
        if x0 is not None:
            u = _trials(self, X, None, reset=False, need_y=False)[0][0]
            states, outputs, modes = self.model_.simulate_states(
                np.ascontiguousarray(np.asarray(x0, dtype=np.float64)), u
            )
        else:
            us, ys, _, _ = _trials(self, X, y, reset=False)
            assert ys is not None
            states, outputs, modes = self.model_.simulate_trial(us[0], ys[0], None)
        return {"states": states, "outputs": outputs, "modes": modes}

    def predict(self, X: Trials, y: Any = None, x0: Any = None, simulate: bool = False) -> Any:
        """Outputs for inputs ``X`` (one trial or a list of trials), the shape of the fitted ``y``.

        - ``predict(X, y)``: one-step-ahead prediction from the measured outputs ``y``
          (``PwaStateSpaceModel::predict_one_step``, the call of ``pwa predict``): y(t+1) from
          the state estimated on y(t-w+1) .. y(t), for t + 1 >= w; rows ``t < w`` repeat the
          measurement.
        - ``predict(X, y, simulate=True)``: free run of each trial from the state estimated on
          its first ``w`` outputs (``pwa predict --simulate``).
        - ``predict(X, x0=x0)``: free run of one trial from the state ``x0``.

        ``w`` is the output window of the state estimate recorded in the model (the fit's
        ``window``, by default ``ceil(n / q)``), as for the command line.
        """
        check_is_fitted(self)
        if x0 is not None:
            if y is not None or simulate:
                raise ValueError("predict: x0 starts a free run; do not give y or simulate too")
            out = self.simulate(X, x0=x0)["outputs"]
            return out[:, 0] if self.y_1d_ else out
        if y is None:
            raise ValueError("predict: give the measured outputs y (one-step prediction, or "
                             "simulate=True) or an initial state x0")
        us, ys, was_list, _ = _trials(self, X, y, reset=False)
        assert ys is not None
        if simulate:
            outs = [self.model_.simulate_trial(u, yk, None)[1] for u, yk in zip(us, ys)]
        else:
            preds, _, origin = self.model_.predict_one_step(us, ys, None)
            outs = _scatter(preds, origin, [len(u) for u in us], ys)
        return _shape_back(outs, was_list, self.y_1d_)

    def estimate_states(self, X: Trials, y: Any) -> Any:
        """The state at every sample estimated from the measured outputs ``y``
        (``PwaStateSpaceModel::estimate_states``: sample t uses the window of ``w`` outputs
        starting at ``min(t, T - w)``, outputs weighted by 1 / their standard deviation over all
        the trials given): ``T x n`` per trial."""
        check_is_fitted(self)
        us, ys, was_list, _ = _trials(self, X, y, reset=False)
        states, _, origin, _ = self.model_.estimate_states(us, ys, None)
        outs = _scatter(states, origin, [len(u) for u in us], np.nan)
        return outs if was_list else outs[0]

    def classify(self, X: Trials, y: Any = None, states: Any = None) -> Any:
        """The mode of every sample (int64), per trial.

        From measured outputs ``y``: the partition at the states estimated from them (as
        :meth:`estimate_states`), the library's classification of new data (the call of
        ``pwa classify``). From given ``states`` (T x n) of one trial: the partition at
        ``[x; u]`` (or ``x``), ``PwaStateSpaceModel::mode``."""
        check_is_fitted(self)
        if (y is None) == (states is None):
            raise ValueError("classify: give exactly one of y (measured outputs) and states")
        if states is not None:
            u = _trials(self, X, None, reset=False, need_y=False)[0][0]
            x = np.ascontiguousarray(np.asarray(states, dtype=np.float64))
            return self.model_.modes_of_states(x, u)
        us, ys, was_list, _ = _trials(self, X, y, reset=False)
        modes, origin = self.model_.classify(us, ys, None)
        outs = _scatter(modes, origin, [len(u) for u in us], -1)
        return outs if was_list else outs[0]

    def score(self, X: Trials, y: Any, sample_weight: Any = None) -> float:
        """R^2 of the one-step-ahead prediction (``predict(X, y)``) over the predicted rows
        (``t >= w`` of every trial)."""
        check_is_fitted(self)
        us, ys, _, _ = _trials(self, X, y, reset=False)
        assert ys is not None
        preds, _, origin = self.model_.predict_one_step(us, ys, None)
        target = np.stack([ys[k][t] for k, t in origin]) if len(origin) else preds
        return float(r2_score(target, preds, sample_weight=sample_weight))

    def to_hybrid(self, u_ref: Any = None) -> HybridSystem:
        """The continuous-time PWA hybrid system of the fitted model (sampled every ``dt``):
        ``hybrid_sim::discrete_to_hybrid``; a state-input partition is frozen at ``u_ref``."""
        check_is_fitted(self)
        u = None if u_ref is None else np.asarray(u_ref, dtype=np.float64).ravel()
        return HybridSystem.from_model(self.model_, float(self.dt), u)
