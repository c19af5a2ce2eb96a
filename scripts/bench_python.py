#!/usr/bin/env python3
"""The Python package's targets (issue 18), measured side by side in one run (not part of CI):

1. `select` call overhead at N = T = 500: wall time of `hybrid_pwa.select` minus the library's
   own solve time (`Selection.seconds`, measured inside `pwa_select::select`), over the solve,
   for C- and Fortran-ordered matrices, several seeds.
2. Fit time: `PwarxRegressor.fit` on a 4-mode, 2000-sample PWARX data set against
   `pwa identify` (release binary, the same data and settings), alternating runs; the models
   are compared bit for bit.

    python3 scripts/bench_python.py --cli target/release/pwa [--seeds 0,1,2] [--repeats 5]

Needs the package installed from a release build (`maturin develop --release -m
crates/pwa-py/Cargo.toml`) and `cargo build --release -p pwa-cli`. The data sets are made here,
seeded (`make_pwarx4`), and written to a temporary folder.
"""

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import hybrid_pwa as hp

# 4 modes of y(t) = theta^T [y(t-1); u(t-1); 1], one per quadrant of (y(t-1), u(t-1)).
THETAS = np.array([[0.5, 1.0, 0.3], [-0.6, 0.8, -0.2], [0.4, -1.0, 0.5], [-0.3, -0.7, -0.4]])
WEIGHTS = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])


def make_pwarx4(seed, trials=4, samples=500, noise=0.02):
    """A seeded 4-mode PWARX data set (na = 1, nb = 0, nk = 1): `trials x samples` rows of
    (trial, u, y, mode); the system's parameters are jittered by the seed too."""
    rng = np.random.default_rng(seed)
    thetas = THETAS + rng.normal(scale=0.05, size=THETAS.shape)
    rows = []
    for k in range(trials):
        u = rng.uniform(-1.0, 1.0, size=samples)
        y = np.zeros(samples)
        modes = np.zeros(samples, dtype=int)
        for t in range(1, samples):
            r = np.array([y[t - 1], u[t - 1]])
            m = int(np.argmax(WEIGHTS @ r))
            y[t] = thetas[m] @ np.array([r[0], r[1], 1.0]) + rng.normal(scale=noise)
            modes[t] = m
        rows += [(k, u[t], y[t], modes[t]) for t in range(samples)]
    return rows


def write_csv(rows, path):
    with open(path, "w") as f:
        f.write("trial,u,y,mode\n")
        for k, u, y, m in rows:
            f.write(f"{k},{u!r},{y!r},{m}\n")


def clustered(n, t, seed):
    """The loss of tests/test_select.py: observations in 3 clusters, candidates near them."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(scale=5.0, size=(3, 2))
    obs = centres[rng.integers(0, 3, size=t)] + rng.normal(size=(t, 2))
    cand = centres[rng.integers(0, 3, size=n)] + rng.normal(scale=0.5, size=(n, 2))
    return ((cand[:, None, :] - obs[None, :, :]) ** 2).sum(axis=2)


def bench_select(seeds, repeats):
    print("select at N = T = 500: overhead = (wall - Selection.seconds) / Selection.seconds")
    worst = 0.0
    for seed in seeds:
        base = clustered(500, 500, seed)
        for order in ("C", "F"):
            loss = np.asarray(base, order=order)
            walls, solves = [], []
            for _ in range(repeats):
                t0 = time.perf_counter()
                sel = hp.select(loss, 3)
                walls.append(time.perf_counter() - t0)
                solves.append(sel.seconds)
            w, s = statistics.median(walls), statistics.median(solves)
            ratio = (w - s) / s
            worst = max(worst, ratio)
            print(f"  seed {seed} {order}: wall {w * 1e3:.3f} ms, solve {s * 1e3:.3f} ms, "
                  f"overhead {(w - s) * 1e6:.0f} us = {100 * ratio:.2f}%  ({sel.status}, "
                  f"{sel.solver})")
    print(f"  worst overhead: {100 * worst:.2f}% (target < 5%)")


def bench_fit(cli, seeds, repeats):
    print("fit, 4 modes, 2000 samples (4 trials x 500), na = 1, nb = 0, nk = 1: "
          "Python PwarxRegressor.fit vs pwa identify")
    worst = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for seed in seeds:
            csv = tmp / f"pwarx4_{seed}.csv"
            write_csv(make_pwarx4(seed), csv)
            d = hp.load_csv(csv, ["u"], ["y"], trial_column="trial")
            args = [str(cli), "identify", "--data", str(csv), "--inputs", "u", "--outputs", "y",
                    "--trial-column", "trial", "--na", "1", "--nb", "0", "--nk", "1",
                    "--modes", "4", "-o", str(tmp / "cli.json")]
            t_cli, t_py, t_py_load = [], [], []
            for _ in range(repeats):
                t0 = time.perf_counter()
                subprocess.run(args, check=True, capture_output=True)
                t_cli.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                est = hp.PwarxRegressor(modes=4, na=1, nb=0, nk=1).fit(d["inputs"], d["outputs"])
                t_py.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                d2 = hp.load_csv(csv, ["u"], ["y"], trial_column="trial")
                hp.PwarxRegressor(modes=4, na=1, nb=0, nk=1).fit(d2["inputs"], d2["outputs"])
                t_py_load.append(time.perf_counter() - t0)
            same = est.model_.to_json() == (tmp / "cli.json").read_text()
            c, p, pl = (statistics.median(v) for v in (t_cli, t_py, t_py_load))
            worst = max(worst, p / c, pl / c)
            print(f"  seed {seed}: CLI {c:.3f} s, Python fit {p:.3f} s ({p / c:.3f}x), "
                  f"load_csv + fit {pl:.3f} s ({pl / c:.3f}x); model bit-equal: {same}; "
                  f"counts {est.counts_.tolist()}, gap {est.selection_.gap:.1e}")
            if not same:
                sys.exit("the models differ")
    print(f"  worst ratio Python / CLI: {worst:.3f} (target <= 1.10)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cli", required=True, help="the pwa binary (release)")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    bench_select(seeds, 4 * a.repeats)
    bench_fit(a.cli, seeds, a.repeats)


if __name__ == "__main__":
    main()
