"""HybridSystem and ControlProblem: the discrete-to-continuous conversion and the simulation
against closed forms, the adjoint gradient against finite differences, bounded optimization
against a known optimum, tracking that recovers the generating input."""

import json

import numpy as np
import pytest

import hybrid_pwa as hp

DT = 0.1
# Two scalar modes x' = a x + b u + c, mode 0 where x > 0 and mode 1 where x < 0.
MODES = [(-1.0, 1.0, -2.0), (-0.5, 1.0, -1.0)]


def arr(a):
    a = np.atleast_1d(np.asarray(a, dtype=float))
    return {"v": 1, "dim": list(a.shape), "data": a.ravel().tolist()}


def zoh(a, b, c, dt):
    """Exact zero-order-hold discretization of the scalar x' = a x + b u + c."""
    e = np.exp(a * dt)
    k = (e - 1.0) / a
    return e, k * b, k * c


def model():
    subs = []
    for a, b, c in MODES:
        ad, bd, gd = zoh(a, b, c, DT)
        subs.append({"a": arr([[ad]]), "b": arr([[bd]]), "c": arr([[1.0]]), "d": arr([[0.0]]),
                     "g": arr([gd]), "h": arr([0.0])})
    text = json.dumps({"format_version": 1, "model": {"pwa_state_space": {
        "submodels": subs,
        "partition": {"weights": arr([[1.0], [-1.0]]), "biases": arr([0.0, 0.0])},
        "partition_domain": "state_only"}}})
    return hp.Model.from_json(text)


@pytest.fixture(scope="module")
def system():
    return hp.HybridSystem.from_model(model(), DT)


def closed_form(x0, t_end):
    """Unforced (u = 0) from x0 > 0: mode 0 until x = 0, then mode 1."""
    a0, _, c0 = MODES[0]
    a1, _, c1 = MODES[1]
    xe0, xe1 = -c0 / a0, -c1 / a1  # equilibria -2 and -2
    t_star = np.log((x0 - xe0) / (0.0 - xe0)) / -a0
    x_end = xe1 + (0.0 - xe1) * np.exp(a1 * (t_end - t_star))
    return t_star, x_end


def test_conversion_recovers_the_continuous_modes(system):
    for mode, (a, b, c) in zip(system.affine_modes(), MODES):
        np.testing.assert_allclose(mode["a"], [[a]], rtol=1e-12)
        np.testing.assert_allclose(mode["b"], [[b]], rtol=1e-12)
        np.testing.assert_allclose(mode["c"], [c], rtol=1e-12)
    g = system.guards(0)
    assert len(g) == 1 and g[0]["target"] == 1
    np.testing.assert_allclose(g[0]["normal"], [2.0])
    assert system.mode_of(np.array([0.5])) == 0 and system.mode_of(np.array([-0.5])) == 1


@pytest.mark.parametrize("integrator,tol", [("exact", 1e-12), ("rk45", 1e-7)])
def test_simulate_against_closed_form(system, integrator, tol):
    x0, t_end = 1.0, 3.0
    t_star, x_end = closed_form(x0, t_end)
    r = system.simulate(np.array([x0]), t_end, np.zeros((4, 1)), integrator=integrator, samples=31)
    assert r["t"].shape == (31,) and r["x"].shape == (31, 1)
    assert r["t"][0] == 0.0 and abs(r["t"][-1] - t_end) < 1e-12
    assert r["event_t"].shape == (1,)
    assert abs(r["event_t"][0] - t_star) <= tol
    assert (r["event_mode_before"][0], r["event_mode_after"][0]) == (0, 1)
    assert abs(r["event_x_minus"][0, 0]) <= tol
    assert abs(r["x"][-1, 0] - x_end) <= tol
    assert np.all(r["mode"][r["t"] < t_star - 1e-9] == 0) and np.all(r["mode"][r["t"] > t_star] == 1)


def fd_gradient(problem, u, h=1e-6):
    g = np.zeros_like(u)
    for idx in np.ndindex(u.shape):
        up, dn = u.copy(), u.copy()
        up[idx] += h
        dn[idx] -= h
        g[idx] = (problem.cost(up) - problem.cost(dn)) / (2 * h)
    return g


def test_gradient_matches_finite_differences(system):
    u = np.array([[0.3], [-0.2], [0.5], [0.1], [-0.4]])
    x0 = np.array([1.0])
    fin = system.extremize_final(x0, 2.0, u, weights=np.array([-1.0]))
    g = fin.gradient(u)
    assert g["transitions"] == 1 and g["grazes"] == 0
    np.testing.assert_allclose(g["d_inputs"], fd_gradient(fin, u), rtol=1e-6, atol=1e-8)
    # d/dx0 against a difference of problems started at x0 +- h.
    h = 1e-6
    plus = system.extremize_final(x0 + h, 2.0, u, weights=np.array([-1.0])).cost(u)
    minus = system.extremize_final(x0 - h, 2.0, u, weights=np.array([-1.0])).cost(u)
    assert g["d_x0"][0] == pytest.approx((plus - minus) / (2 * h), rel=1e-6)
    times = np.linspace(0.0, 2.0, 21)
    ref = np.sin(times)[:, None]
    tr = system.track(x0, 2.0, u, times, ref, rho=0.1)
    np.testing.assert_allclose(tr.gradient(u)["d_inputs"], fd_gradient(tr, u), rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("solver", ["lbfgsb", "lbfgs"])
def test_bounded_optimum_is_the_upper_bound(system, solver):
    # Maximize x(2): b > 0 in both modes, so every piece raises x(2) and the optimum is the
    # largest input on every piece.
    u0 = np.zeros((5, 1))
    fin = system.extremize_final(np.array([1.0]), 2.0, u0, weights=np.array([-1.0]))
    r = fin.optimize(lower=-1.0, upper=np.full((5, 1), 0.5), solver=solver)
    np.testing.assert_allclose(r["inputs"], 0.5, atol=1e-6)
    assert r["cost"] <= r["cost_before"]
    best = fin.simulate(np.full((5, 1), 0.5))["x"][-1, 0]
    assert r["cost"] == pytest.approx(-best, abs=1e-6)


def test_tracking_recovers_the_generating_input(system):
    truth = np.array([[0.8], [-0.3], [0.4], [1.2]])
    x0 = np.array([1.0])
    times = np.linspace(0.0, 2.0, 41)
    run = system.simulate(x0, 2.0, truth, samples=41)
    np.testing.assert_allclose(run["t"], times, atol=1e-12)
    tr = system.track(x0, 2.0, np.zeros((4, 1)), times, run["x"])
    r = tr.optimize(grad_tol=1e-10, max_iters=500)
    np.testing.assert_allclose(r["inputs"], truth, atol=1e-4)


def test_bad_input(system):
    with pytest.raises(ValueError, match="state-space"):
        arx = hp.PwarxRegressor(na=0).fit(np.linspace(0, 1, 40)[:, None], np.linspace(0, 1, 40))
        hp.HybridSystem.from_model(arx.model_, DT)
    with pytest.raises(ValueError, match="x0: expected 1 entries"):
        system.simulate(np.array([1.0, 2.0]), 1.0, np.zeros((2, 1)))
    with pytest.raises(TypeError, match="float64"):
        system.simulate(np.array([1.0]), 1.0, np.zeros((2, 1), dtype=np.int64))
    with pytest.raises(ValueError, match="inputs: expected a 2-D array, got 1 dimension"):
        system.simulate(np.array([1.0]), 1.0, np.zeros(2))
    with pytest.raises(ValueError, match="initial state entry 0 is not finite"):
        system.simulate(np.array([np.nan]), 1.0, np.zeros((2, 1)))
    with pytest.raises(ValueError, match="non-finite input at t = 0"):
        system.simulate(np.array([1.0]), 1.0, np.array([[np.inf], [0.0]]))
    with pytest.raises(ValueError, match="t0 < t_end"):
        system.simulate(np.array([1.0]), -1.0, np.zeros((2, 1)))
    with pytest.raises(ValueError, match="samples"):
        system.simulate(np.array([1.0]), 1.0, np.zeros((2, 1)), samples=1)
    with pytest.raises(ValueError, match="integrator"):
        system.simulate(np.array([1.0]), 1.0, np.zeros((2, 1)), integrator="euler")
    with pytest.raises(ValueError, match="sample period"):
        hp.HybridSystem.from_model(model(), 0.0)
    fin = system.extremize_final(np.array([1.0]), 1.0, np.zeros((3, 1)), weights=np.array([1.0]))
    with pytest.raises(ValueError, match="expected shape \\(3, 1\\)"):
        fin.cost(np.zeros((2, 1)))
    with pytest.raises(ValueError, match="inputs: expected a 2-D array"):
        fin.gradient(np.zeros(3))
    with pytest.raises(ValueError, match="weights: expected 1 finite entries"):
        system.extremize_final(np.array([1.0]), 1.0, np.zeros((3, 1)), weights=np.array([np.nan]))
    with pytest.raises(ValueError, match="lower"):
        fin.optimize(lower=1.0, upper=0.0)
