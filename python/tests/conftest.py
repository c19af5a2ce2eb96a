"""Shared fixtures of the hybrid_pwa tests: paths of the repository's fixtures and the `pwa`
command line (for the interchange and bit-equality tests)."""

import itertools
import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "fixtures"


def find_cli():
    """The `pwa` binary: $PWA_CLI, else the newer of target/release/pwa and target/debug/pwa
    (a stale one would not match this checkout), else on PATH."""
    env = os.environ.get("PWA_CLI")
    if env:
        return Path(env)
    built = [ROOT / "target" / p / "pwa" for p in ("release", "debug")]
    built = [p for p in built if p.exists()]
    if built:
        return max(built, key=lambda p: p.stat().st_mtime)
    found = shutil.which("pwa")
    return Path(found) if found else None


@pytest.fixture(scope="session")
def pwa_cli():
    """Runs the command line; skips (or fails under CI=true) when it is not built."""
    cli = find_cli()
    if cli is None or not cli.exists():
        if os.environ.get("CI"):
            pytest.fail("the pwa command line is not built (set PWA_CLI)")
        pytest.skip("the pwa command line is not built (cargo build -p pwa-cli, or set PWA_CLI)")

    def run(*args):
        out = subprocess.run([str(cli), *map(str, args)], capture_output=True, text=True)
        if out.returncode != 0:
            raise AssertionError(f"pwa {' '.join(map(str, args))} failed: {out.stderr}")
        return out

    return run


def read_truth_pwarx(name):
    t = json.loads((FIXTURES / "pwarx" / f"{name}.truth.json").read_text())
    return {
        "thetas": [np.array(th, dtype=float) for th in t["thetas"]],
        "weights": np.array(t["partition_weights"], dtype=float),
        "biases": np.array(t["partition_biases"], dtype=float),
        "regressor": t["regressor"],
    }


def best_permutation(est_labels, true_labels, s):
    """The label permutation (est -> true) with the fewest disagreements, and that share."""
    est_labels = np.asarray(est_labels)
    true_labels = np.asarray(true_labels)
    best = (np.inf, None)
    for perm in itertools.permutations(range(s)):
        mapped = np.array([perm[a] if a >= 0 else -1 for a in est_labels])
        wrong = np.mean(mapped != true_labels)
        if wrong < best[0]:
            best = (wrong, perm)
    return best
