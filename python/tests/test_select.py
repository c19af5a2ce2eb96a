"""hybrid_pwa.select against brute force, across memory layouts, against the command line, and
on bad input."""

import itertools
import json

import numpy as np
import pytest

import hybrid_pwa as hp


def brute_force(loss, s, rho=None):
    """The integer optimum of k-median (with the outlier cost rho) by enumeration."""
    n = loss.shape[0]
    best = np.inf
    for size in range(1, s + 1):
        for subset in itertools.combinations(range(n), size):
            cost = loss[list(subset)].min(axis=0)
            if rho is not None:
                cost = np.minimum(cost, rho)
            best = min(best, cost.sum())
    return best


@pytest.mark.parametrize("seed", range(6))
def test_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    n, t, s = 7, 15, 2 + seed % 2
    loss = rng.exponential(size=(n, t))
    rho = 0.8 if seed % 3 == 0 else None
    sel = hp.select(loss, s, outlier_cost=rho)
    truth = brute_force(loss, s, rho)
    assert sel.status == "Optimal"
    assert sel.lower_bound <= truth + 1e-9
    assert abs(sel.integer_cost - truth) <= 1e-9 * max(1.0, truth)
    # The assignment is eq. 9: each observation to its best selected candidate (or outlier).
    sub = loss[sel.selected]
    best = sub.min(axis=0)
    for t_, a in enumerate(sel.assignment):
        if a < 0:
            assert rho is not None and rho <= best[t_]
        else:
            assert sub[a, t_] == best[t_]
    assert np.array_equal(sel.outliers, np.flatnonzero(sel.assignment < 0))


def certificate(sel):
    return (
        sel.selected.tolist(),
        sel.assignment.tolist(),
        sel.integer_cost,
        sel.lp_objective,
        sel.lower_bound,
        sel.integer_bound,
        sel.status,
    )


def clustered(n, t, seed):
    """A PWA-like loss matrix: observations in 3 clusters, candidates near them (the LP is
    integral, so no branch-and-bound runs and every solve is deterministic)."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(scale=5.0, size=(3, 2))
    obs = centres[rng.integers(0, 3, size=t)] + rng.normal(size=(t, 2))
    cand = centres[rng.integers(0, 3, size=n)] + rng.normal(scale=0.5, size=(n, 2))
    return ((cand[:, None, :] - obs[None, :, :]) ** 2).sum(axis=2)


@pytest.mark.parametrize("shape", [(8, 30), (60, 200)])
def test_layouts_give_identical_results(shape):
    loss = clustered(*shape, seed=1)
    c = hp.select(loss, 3)
    f = hp.select(np.asfortranarray(loss), 3)
    strided = np.zeros((shape[0], 2 * shape[1]))
    strided[:, ::2] = loss
    v = hp.select(strided[:, ::2], 3)
    ro = loss.copy()
    ro.setflags(write=False)
    r = hp.select(ro, 3)
    assert certificate(c) == certificate(f) == certificate(v) == certificate(r)


@pytest.mark.parametrize("shape,order", [((8, 30), "C"), ((60, 200), "F")])
def test_bit_equal_with_cli(tmp_path, pwa_cli, shape, order):
    loss = np.asarray(clustered(*shape, seed=2), order=order)
    np.save(tmp_path / "L.npy", loss)
    pwa_cli("select", "--loss", tmp_path / "L.npy", "--modes", 3, "--outlier-cost", 20.0,
            "-o", tmp_path / "sel.json")
    cli = json.loads((tmp_path / "sel.json").read_text())
    py = hp.select(loss, 3, outlier_cost=20.0)
    assert py.selected.tolist() == cli["selected"]
    assert py.assignment.tolist() == [-1 if a is None else a for a in cli["assignment"]]
    for key in ("integer_cost", "lp_objective", "lower_bound", "integer_bound", "gap"):
        assert getattr(py, key) == cli[key], key  # to the last bit
    assert py.status == cli["status"] and py.solver == cli["solver"]


def test_bad_input():
    loss = np.ones((3, 4))
    with pytest.raises(TypeError, match="float64"):
        hp.select(loss.astype(np.int64), 1)
    with pytest.raises(TypeError, match="numpy.ndarray"):
        hp.select(loss.tolist(), 1)
    with pytest.raises(ValueError, match="2-D"):
        hp.select(loss[0], 1)
    bad = loss.copy()
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match="row 1, column 2"):
        hp.select(bad, 1)
    with pytest.raises(ValueError, match="modes"):
        hp.select(loss, 0)
    with pytest.raises(ValueError, match="empty loss matrix"):
        hp.select(np.ones((0, 4)), 1)
    with pytest.raises(ValueError, match="outlier_cost"):
        hp.select(loss, 1, outlier_cost=-1.0)
    with pytest.raises(ValueError, match="gap_tolerance"):
        hp.select(loss, 1, gap=float("nan"))
    with pytest.raises(ValueError, match="unknown field"):
        hp.select(loss, 1, no_such_setting=3)
