"""Files: trials from CSV (``pwa_core::load_csv``) and models from JSON."""

from __future__ import annotations

import os
from typing import Any, Dict, List, Optional, Union

from . import _native
from ._native import Model
from ._select import settings_json

PathLike = Union[str, "os.PathLike[str]"]


def load_csv(
    path: PathLike,
    inputs: List[str],
    outputs: List[str],
    *,
    trial_column: Optional[str] = None,
    mode_column: Optional[str] = None,
    time_column: Optional[str] = None,
    dt: Optional[float] = None,
    gap_factor: float = 1.5,
) -> Dict[str, Any]:
    """Read trials from a CSV file exactly as ``pwa identify`` does.

    Returns a dict with ``inputs`` and ``outputs`` (lists of ``T x p`` and ``T x q`` float64
    arrays, one per trial), ``modes`` (per trial an int64 array of ground-truth modes, or None),
    ``dt`` and ``columns`` (the column names ``inputs``, ``outputs``, ``trial``, ``time``; pass
    them to ``fit(..., columns=...)`` to record them in the model as ``pwa identify`` does). As on the command line, ``dt`` defaults to 1 without a time column. Errors name
    the file, row and column (``ValueError``).
    """
    if dt is None and time_column is None:
        dt = 1.0
    spec = {
        "inputs": list(inputs),
        "outputs": list(outputs),
        "trial": trial_column,
        "mode": mode_column,
        "time": time_column,
        "dt": dt,
        "gap_factor": gap_factor,
    }
    return _native.load_csv(os.fspath(path), settings_json(spec))


def load_model(path: PathLike) -> Model:
    """Read a model from a JSON file written by ``pwa identify`` or ``Model.save``."""
    return Model.load(os.fspath(path))
