"""hybrid_pwa: identify piecewise-affine (PWA) models of hybrid systems from numpy data, solve
the selection program on any loss matrix, and simulate and control identified models with
gradients through mode transitions. The work is done by the project's Rust library (the same
code as the ``pwa`` command line), with the GIL released during long calls.

- :class:`PwarxRegressor`, :class:`StateSpacePwa`: scikit-learn estimators.
- :func:`select`: the certified selection program (paper eq. 8) for an ``N x T`` loss matrix.
- :class:`Model`: an identified model; its JSON is the command line's (:func:`load_model`).
- :class:`HybridSystem`: the continuous-time form of a state-space model; ``simulate``,
  ``extremize_final`` and ``track`` give executions and :class:`ControlProblem` s with adjoint
  gradients and bounded L-BFGS(-B).
- :func:`load_csv`: trials from a CSV file, as ``pwa identify`` reads them.

Errors from the library are ``ValueError`` with its message; a wrong type or dtype of an array
passed to the low-level functions is a ``TypeError``. See ``docs/python.md``.
"""

from ._native import FORMAT_VERSION, ControlProblem, HybridSystem, Model
from ._native import __version__
from ._data import load_csv, load_model
from ._estimators import PwarxRegressor, StateSpacePwa
from ._select import Selection, select

__all__ = [
    "FORMAT_VERSION",
    "ControlProblem",
    "HybridSystem",
    "Model",
    "PwarxRegressor",
    "Selection",
    "StateSpacePwa",
    "__version__",
    "load_csv",
    "load_model",
    "select",
]
