#!/usr/bin/env python3
"""Cross-check of `pwa-select` with HiGHS (not part of CI): the selection LP of eq. 8 on the
full loss matrix, solved by HiGHS' dual simplex on one thread, or the integer program by its
branch-and-cut (`--mip`).

    python3 scripts/highs_select.py LOSS.npy --modes S [--outlier-cost RHO] [--mip]
        [--time-limit SECONDS]

LOSS.npy: an N x T float64 matrix (row = candidate, column = observation). Prints one JSON
line: {"value", "status", "seconds" (HiGHS' own run time, model building excluded),
"wall" (the run call), "iterations", "mip_gap", "bound"}. Needs `pip install highspy numpy`.
`cargo xtask bench-select --highs` calls it and prints the ratio beside its own time.

The LP (z_kt for every pair, y_k, outlier z_ot when RHO is given):
    min sum L_kt z_kt + RHO sum z_ot
    s.t. sum_k z_kt + z_ot = 1 (every t),  z_kt - y_k <= 0,  sum_k y_k <= S,  0 <= z, y <= 1.
"""

import argparse
import json
import time

import highspy
import numpy as np


def build(loss, modes, rho, integer):
    n, t = loss.shape
    nz = n * t
    no = t if rho is not None else 0
    nvar = nz + n + no
    # Columns: z in candidate-major order (column k*t + j), then y, then outliers.
    cost = np.concatenate([loss.reshape(-1), np.zeros(n), np.full(no, rho if no else 0.0)])
    lower = np.zeros(nvar)
    upper = np.ones(nvar)
    # Rows: [0, t) assignment equalities; [t, t + nz) links z - y <= 0; last: budget.
    nrow = t + nz + 1
    row_lo = np.concatenate([np.ones(t), np.full(nz, -np.inf), [-np.inf]])
    row_hi = np.concatenate([np.ones(t), np.zeros(nz), [float(modes)]])
    # CSC: each z column has 2 entries (equality row j, link row t + k*t + j).
    zk = np.arange(nz)
    z_rows = np.stack([zk % t, t + zk], axis=1).reshape(-1)
    z_vals = np.tile([1.0, 1.0], nz)
    z_starts = 2 * np.arange(nz)
    # y_k: -1 on its t link rows, +1 on the budget row.
    y_rows = np.concatenate(
        [np.concatenate([t + k * t + np.arange(t), [nrow - 1]]) for k in range(n)]
    )
    y_vals = np.tile(np.concatenate([-np.ones(t), [1.0]]), n)
    y_starts = 2 * nz + (t + 1) * np.arange(n)
    o_rows = np.arange(no)
    o_vals = np.ones(no)
    o_starts = 2 * nz + (t + 1) * n + np.arange(no)
    lp = highspy.HighsLp()
    lp.num_col_ = nvar
    lp.num_row_ = nrow
    lp.col_cost_ = cost
    lp.col_lower_ = lower
    lp.col_upper_ = upper
    lp.row_lower_ = row_lo
    lp.row_upper_ = row_hi
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_ = np.concatenate([z_starts, y_starts, o_starts, [2 * nz + (t + 1) * n + no]]).astype(np.int32)
    lp.a_matrix_.index_ = np.concatenate([z_rows, y_rows, o_rows]).astype(np.int32)
    lp.a_matrix_.value_ = np.concatenate([z_vals, y_vals, o_vals])
    if integer:
        lp.integrality_ = [highspy.HighsVarType.kContinuous] * nz + [highspy.HighsVarType.kInteger] * n + [
            highspy.HighsVarType.kContinuous
        ] * no
    return lp


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("loss")
    ap.add_argument("--modes", type=int, required=True)
    ap.add_argument("--outlier-cost", type=float, default=None)
    ap.add_argument("--mip", action="store_true")
    ap.add_argument("--time-limit", type=float, default=None)
    args = ap.parse_args()
    loss = np.load(args.loss).astype(np.float64)
    lp = build(loss, args.modes, args.outlier_cost, args.mip)
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("threads", 1)
    if not args.mip:
        h.setOptionValue("solver", "simplex")
        h.setOptionValue("simplex_strategy", 1)  # dual simplex
    else:
        h.setOptionValue("mip_rel_gap", 1e-6)
    if args.time_limit is not None:
        h.setOptionValue("time_limit", args.time_limit)
    h.passModel(lp)
    t0 = time.perf_counter()
    h.run()
    wall = time.perf_counter() - t0
    info = h.getInfo()
    out = {
        "value": info.objective_function_value,
        "status": h.modelStatusToString(h.getModelStatus()),
        "seconds": h.getRunTime(),
        "wall": wall,
        "iterations": int(info.simplex_iteration_count),
    }
    if args.mip:
        out["bound"] = info.mip_dual_bound
        out["mip_gap"] = info.mip_gap
        out["nodes"] = int(info.mip_node_count)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
