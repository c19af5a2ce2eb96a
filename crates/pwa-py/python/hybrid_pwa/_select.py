"""``select``: the selection program (paper eq. 8) for any loss matrix, with its certificate."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields
from typing import Any, Dict, Optional

import numpy as np

from . import _native


def settings_json(settings: Dict[str, Any]) -> str:
    """Keyword settings as the JSON the library parses (numpy scalars become numbers).

    A non-finite float cannot travel through JSON: it is a ``ValueError`` naming the setting.
    """

    def plain(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, np.generic):
            v = v.item()
        return v

    out = {k: plain(v) for k, v in settings.items()}

    def check(prefix: str, v: Any) -> None:
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"invalid setting `{prefix}`: must be finite, got {v}")
        if isinstance(v, dict):
            for k, x in v.items():
                check(k, x)

    for k, v in out.items():
        check(k, v)
    return json.dumps(out)


@dataclass(frozen=True)
class Selection:
    """The answer of the selection program, with its certificate (``pwa_select::Selection``).

    ``selected`` are the chosen candidate (row) indices, sorted; ``assignment[t]`` is the index
    into ``selected`` of the candidate explaining observation ``t`` best, or ``-1`` for an outlier.
    ``integer_cost >= integer_bound`` and ``lp_objective >= lower_bound`` hold by weak duality;
    ``gap`` is the relative gap of the integer solution; ``status`` is one of ``"Optimal"``,
    ``"LpOptimal"``, ``"IntegerLimit"``, ``"GapNotReached"``.
    """

    selected: np.ndarray
    assignment: np.ndarray
    integer_cost: float
    lp_objective: float
    lower_bound: float
    integer_bound: float
    gap: float
    lp_gap: float
    lp_fractional: bool
    status: str
    solver: str
    iterations: int
    passes: int
    active_candidates: int
    nodes: int
    seconds: float

    @property
    def outliers(self) -> np.ndarray:
        """Observations taken by the outlier cost (``assignment == -1``), ascending."""
        return np.flatnonzero(self.assignment < 0)

    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "Selection":
        """From the library's selection as a dict (the native result or a report's entry)."""
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        for key in ("selected", "assignment"):
            v = kw[key]
            if not isinstance(v, np.ndarray):
                v = np.array([-1 if a is None else a for a in v], dtype=np.int64)
            kw[key] = v
        return cls(**kw)


def select(
    loss: np.ndarray,
    s: int,
    *,
    gap: float = 1e-6,
    outlier_cost: Optional[float] = None,
    solver: str = "auto",
    **settings: Any,
) -> Selection:
    """Solve the selection program for a loss matrix and return the selection and certificate.

    ``loss`` is an ``N x T`` float64 ``numpy.ndarray`` (row ``k`` a candidate, column ``t`` an
    observation) in C or Fortran order; it is read in place, never copied. At most ``s``
    candidates are selected (``s >= 1``); ``outlier_cost`` (``rho > 0``) adds a virtual candidate
    of constant loss that does not count toward ``s``; ``gap`` is the requested relative gap;
    ``solver`` is ``"auto"``, ``"exact"`` (Clarabel on the full LP) or ``"dedicated"`` (column
    generation). Further keywords are fields of the library's ``SelectConfig``
    (``max_iterations``, ``local_search``, ``integer_time_limit``, ``max_nodes``, ...).

    Raises ``TypeError`` if ``loss`` is not a float64 ndarray (convert with
    ``.astype(numpy.float64)``), ``ValueError`` for another dimension, an empty matrix, a
    non-finite loss (naming its row and column) or an invalid setting. The GIL is released
    during the solve.
    """
    config = {"modes": s, "gap_tolerance": gap, "outlier_cost": outlier_cost, "solver": solver}
    config.update(settings)
    return Selection.from_dict(_native.select(loss, settings_json(config)))
