#!/usr/bin/env python3
"""The Python package's targets (issue 18), measured side by side in one run (not part of CI):

1. `select` call overhead at N = T = 500: wall time of `hybrid_pwa.select` minus the library's
   own solve time (`Selection.seconds`, measured inside `pwa_select::select`), over the solve,
   for C- and Fortran-ordered matrices, several seeds; and side by side, alternating, the same
   matrix solved from Rust (`crates/pwa-py/examples/select_timing.rs`, the library called
   directly, one process per batch of runs): Python wall time / Rust wall time.
2. Fit time: `PwarxRegressor.fit` on a 4-mode, 2000-sample PWARX data set against
   `pwa identify` (release binary, the same data and settings), alternating runs; the models
   are compared bit for bit, and so are `pwa predict` (one step and `--simulate`) and
   `pwa classify` on the model against the estimator's `predict` and `classify`.

    cargo build --release -p pwa-cli && cargo build --release -p pwa-py --example select_timing
    maturin build --release -m crates/pwa-py/Cargo.toml --out WHEELDIR   # install it in a venv
    python3 scripts/bench_python.py --cli target/release/pwa \
        --select-rust target/release/examples/select_timing [--seeds 0,1,2] [--repeats 5]

The data sets are made here, seeded (`make_pwarx4`, `clustered`), and written to a temporary
folder.
"""

import argparse
import itertools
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
            f.write(f"{k},{float(u)!r},{float(y)!r},{m}\n")


def clustered(n, t, seed):
    """The loss of tests/test_select.py: observations in 3 clusters, candidates near them."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(scale=5.0, size=(3, 2))
    obs = centres[rng.integers(0, 3, size=t)] + rng.normal(size=(t, 2))
    cand = centres[rng.integers(0, 3, size=n)] + rng.normal(scale=0.5, size=(n, 2))
    return ((cand[:, None, :] - obs[None, :, :]) ** 2).sum(axis=2)


def pwarx_loss(seed, n=500, c=10):
    """Local least-squares PWARX candidates (as the identification makes them, and as `cargo
    xtask bench-select`): the first n regressors [y(t-1), u(t-1), 1] of `make_pwarx4`, candidate
    k fitted on regressor k and its c nearest neighbours (standardized), L[k, t] its squared
    residual at t."""
    rows = make_pwarx4(seed, trials=1, samples=n + 1)
    u = np.array([r[1] for r in rows])
    y = np.array([r[2] for r in rows])
    phi = np.column_stack([y[:-1], u[:-1], np.ones(n)])
    target = y[1:]
    z = (phi[:, :2] - phi[:, :2].mean(axis=0)) / phi[:, :2].std(axis=0)
    dist = ((z[:, None, :] - z[None, :, :]) ** 2).sum(axis=2)
    loss = np.empty((n, n))
    for k in range(n):
        nb = np.argsort(dist[k], kind="stable")[: c + 1]
        theta = np.linalg.lstsq(phi[nb], target[nb], rcond=None)[0]
        loss[k] = (target - phi @ theta) ** 2
    return loss


def rust_select(exe, path, s, runs, order):
    """Wall and library seconds of `runs` solves from Rust, and the integer cost (repr)."""
    out = subprocess.run([str(exe), str(path), str(s), str(runs), order], check=True,
                         capture_output=True, text=True).stdout.split("\n")
    rows = [line.split() for line in out if line.strip()]
    return [float(r[0]) for r in rows], [float(r[1]) for r in rows], rows[-1][2]


def bench_select(seeds, rounds, rust_exe, per_round=5):
    print("select at N = T = 500, s = 3 (medians): A = Python wall / library time inside the "
          "call - 1 (Selection.seconds); B = Python wall / Rust wall - 1 (the same matrix and "
          f"settings and memory order from crates/pwa-py/examples/select_timing.rs; median over "
          f"{rounds} alternating rounds of the ratio of the round's medians), {per_round} solves "
          "per round (Rust: one process per round, its first solve dropped)")
    worst_a, worst_b = 0.0, 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for family, make in (("clustered", lambda sd: clustered(500, 500, sd)),
                             ("pwarx", pwarx_loss)):
            for seed in seeds:
                base = make(seed)
                npy = Path(tmp) / f"loss_{family}_{seed}.npy"
                np.save(npy, np.ascontiguousarray(base))
                for order in ("C", "F"):
                    loss = np.asarray(base, order=order)
                    walls, solves, rust_walls, ratios = [], [], [], []
                    for _ in range(rounds):
                        round_walls = []
                        for _ in range(per_round):
                            t0 = time.perf_counter()
                            sel = hp.select(loss, 3)
                            round_walls.append(time.perf_counter() - t0)
                            solves.append(sel.seconds)
                        walls += round_walls
                        if rust_exe:
                            rw, _, cost = rust_select(rust_exe, npy, 3, per_round + 1, order)
                            rust_walls += rw[1:]
                            ratios.append(statistics.median(round_walls) / statistics.median(rw[1:]))
                            if cost != repr(sel.integer_cost):
                                sys.exit(f"Rust and Python costs differ: {cost} vs "
                                         f"{sel.integer_cost!r}")
                    w, s = statistics.median(walls), statistics.median(solves)
                    a = w / s - 1.0
                    worst_a = max(worst_a, a)
                    line = (f"  {family} seed {seed} {order}: Python wall {w * 1e3:.3f} ms, "
                            f"inside {s * 1e3:.3f} ms, A = {100 * a:.2f}% ({(w - s) * 1e6:.0f} us)")
                    if rust_walls:
                        r = statistics.median(rust_walls)
                        b = statistics.median(ratios) - 1.0
                        worst_b = max(worst_b, b)
                        line += f"; Rust wall {r * 1e3:.3f} ms, B = {100 * b:+.2f}%"
                    print(line + f"  [{sel.status}]")
    print(f"  worst A: {100 * worst_a:.2f}% (target < 5%)")
    if rust_exe:
        print(f"  worst B: {100 * worst_b:+.2f}% (target < 5%)")


def bench_fit(cli, seeds, repeats):
    print("fit, 4 modes, 2000 samples (4 trials x 500), na = 1, nb = 0, nk = 1: "
          "Python PwarxRegressor.fit vs pwa identify")
    worst = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for seed in seeds:
            csv = tmp / f"pwarx4_{seed}.csv"
            write_csv(make_pwarx4(seed), csv)
            d = hp.load_csv(csv, ["u"], ["y"], trial_column="trial", mode_column="mode")
            args = [str(cli), "identify", "--data", str(csv), "--inputs", "u", "--outputs", "y",
                    "--trial-column", "trial", "--na", "1", "--nb", "0", "--nk", "1",
                    "--modes", "4", "-o", str(tmp / "cli.json")]
            t_cli, t_py, t_py_load = [], [], []
            for _ in range(repeats):
                t0 = time.perf_counter()
                subprocess.run(args, check=True, capture_output=True)
                t_cli.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                est = hp.PwarxRegressor(modes=4, na=1, nb=0, nk=1)
                est.fit(d["inputs"], d["outputs"], columns=d["columns"])
                t_py.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                d2 = hp.load_csv(csv, ["u"], ["y"], trial_column="trial")
                e2 = hp.PwarxRegressor(modes=4, na=1, nb=0, nk=1)
                e2.fit(d2["inputs"], d2["outputs"], columns=d2["columns"]).save(tmp / "py.json")
                t_py_load.append(time.perf_counter() - t0)
            same = est.model_.to_json() == (tmp / "cli.json").read_text()
            same = same and applied_equal(cli, tmp, csv, est, d)
            truth = np.concatenate([m[1:] for m in d["modes"]])
            got = np.concatenate([m[1:] for m in est.classify(d["inputs"], d["outputs"])])
            wrong = min(np.mean(np.array(p)[got] != truth)
                        for p in itertools.permutations(range(4)))
            c, p, pl = (statistics.median(v) for v in (t_cli, t_py, t_py_load))
            worst = max(worst, p / c, pl / c)
            print(f"  seed {seed}: CLI {c:.3f} s, Python fit {p:.3f} s ({p / c:.3f}x), "
                  f"load_csv + fit + save {pl:.3f} s ({pl / c:.3f}x); model, predictions and "
                  f"classes bit-equal: {same}; counts {est.counts_.tolist()}, gap "
                  f"{est.selection_.gap:.1e}, misclassification {100 * wrong:.2f}%")
            if not same:
                sys.exit("the models differ")
    print(f"  worst ratio Python / CLI: {worst:.3f} (target <= 1.10)")


def applied_equal(cli, tmp, csv, est, d):
    """`pwa predict` (one step, `--simulate`) and `pwa classify` on the CLI's model equal the
    estimator's `predict` and `classify` to the last bit."""
    base = [str(cli), "--model", str(tmp / "cli.json"), "--data", str(csv)]
    ok = True
    for extra, name in (([], "p"), (["--simulate"], "s")):
        subprocess.run([base[0], "predict", *base[1:], *extra, "-o", str(tmp / f"{name}.csv")],
                       check=True, capture_output=True)
        out = np.genfromtxt(tmp / f"{name}.csv", delimiter=",", names=True)
        if extra:
            pred = [est.predict(u, y_init=y[:1]) for u, y in zip(d["inputs"], d["outputs"])]
        else:
            pred = est.predict(d["inputs"], d["outputs"])
        for k, pk in enumerate(pred):
            rows = out["trial"] == k
            ok &= bool(np.array_equal(out["y"][rows], pk[out["t"][rows].astype(int), 0]))
    subprocess.run([base[0], "classify", *base[1:], "-o", str(tmp / "c.csv")], check=True,
                   capture_output=True)
    out = np.genfromtxt(tmp / "c.csv", delimiter=",", names=True, dtype=np.int64)
    for k, ck in enumerate(est.classify(d["inputs"], d["outputs"])):
        rows = out["trial"] == k
        ok &= bool(np.array_equal(out["mode"][rows], ck[out["t"][rows]]))
    return ok


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cli", required=True, help="the pwa binary (release)")
    ap.add_argument("--select-rust", default=None,
                    help="the select_timing example (release) for the side-by-side select runs")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--only", choices=["select", "fit"], default=None)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    if a.only in (None, "select"):
        bench_select(seeds, 2 * a.repeats, a.select_rust)
    if a.only in (None, "fit"):
        bench_fit(a.cli, seeds, a.repeats)


if __name__ == "__main__":
    main()
