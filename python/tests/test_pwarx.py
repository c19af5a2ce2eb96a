"""PwarxRegressor: identification against known truth, predictions against an independent numpy
implementation, the command line's JSON and results (bit for bit), pickling, bad input,
scikit-learn's check_estimator and the GIL."""

import json
import pickle
import threading
import time

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.utils.estimator_checks import check_estimator

import hybrid_pwa as hp
from conftest import FIXTURES, best_permutation, read_truth_pwarx


def load(name):
    return hp.load_csv(
        FIXTURES / "pwarx" / f"{name}.csv", ["u"], ["y"], trial_column="trial", mode_column="mode"
    )


def regressors(us, ys, na, nb, nk):
    """r(t) = [y(t-1) .. y(t-na); u(t-nk) .. u(t-nk-nb)] per trial (numpy, independent of the
    library), with (trial, t) of each row."""
    rows, origin, targets = [], [], []
    t0 = max(na, nk + nb)
    for k, (u, y) in enumerate(zip(us, ys)):
        for t in range(t0, u.shape[0]):
            r = [y[t - i] for i in range(1, na + 1)] + [u[t - nk - i] for i in range(nb + 1)]
            rows.append(np.concatenate(r) if r else np.zeros(0))
            origin.append((k, t))
            targets.append(y[t])
    return np.array(rows), np.array(origin), np.array(targets)


def numpy_predict(est, r):
    """One-step prediction from the fitted attributes: argmax region, theta^T [r; 1]."""
    modes = np.argmax(r @ est.partition_weights_.T + est.partition_biases_, axis=1)
    ext = np.hstack([r, np.ones((r.shape[0], 1))])
    return np.einsum("nm,nmq->nq", ext, est.thetas_[modes]), modes


@pytest.mark.parametrize("name", ["pwarx_1d", "pwarx_2d"])
def test_fixture_truth(name):
    d = load(name)
    truth = read_truth_pwarx(name)
    spec = truth["regressor"]
    # The settings of the Rust fixture test (crates/pwa-ident/tests/arx_fixtures.rs).
    est = hp.PwarxRegressor(modes=3, **spec, candidates=60, seed=7, solver="exact")
    assert est.fit(d["inputs"], d["outputs"]) is est
    true_modes = np.concatenate([m[o] for m, o in zip(d["modes"], [slice(1, None)] * 3)])
    assert est.modes_.shape == true_modes.shape
    wrong, perm = best_permutation(est.modes_, true_modes, 3)
    assert wrong <= 0.03, f"misclassification {wrong}"
    err = max(
        np.linalg.norm(est.thetas_[i] - truth["thetas"][perm[i]]) / np.linalg.norm(truth["thetas"][perm[i]])
        for i in range(3)
    )
    assert err <= 0.05, f"parameter error {err}"
    sel = est.selection_
    assert sel.lower_bound <= sel.integer_cost + 1e-12 and 0 <= sel.gap <= 1e-4
    assert est.counts_.sum() == len(true_modes) and est.n_modes_ == 3
    # The library's classification of the same data (the regions of the learned partition), as
    # `pwa classify`: -1 before the first time, and as close to the truth.
    classes = est.classify(d["inputs"], d["outputs"])
    assert all(c[0] == -1 and c.shape == m.shape for c, m in zip(classes, d["modes"]))
    wrong_c, _ = best_permutation(np.concatenate([c[1:] for c in classes]), true_modes, 3)
    assert wrong_c <= 0.03, f"classification {wrong_c}"


def test_region_splits_give_a_shared_submodel_two_regions():
    """y = u + 2 for u < -1 and u > 1, y = -u between: two submodels, three regions (the
    generator of `pwa_ident::synth::shared_submodel_data`, redrawn with numpy)."""
    rng = np.random.default_rng(5)

    def draw(n):
        u = rng.uniform(-3, 3, size=n)
        truth = np.where(u < -1, 0, np.where(u <= 1, 1, 2))
        y = np.where(truth == 1, -u, u + 2) + 0.05 * rng.standard_normal(n)
        return u[:, None], y[:, None], truth

    train = [draw(150) for _ in range(2)]
    test = [draw(150) for _ in range(2)]
    X, Y = [t[0] for t in train], [t[1] for t in train]
    est = hp.PwarxRegressor(modes=2, na=0, nb=0, nk=0, region_splits=2).fit(X, Y)
    assert est.n_modes_ == 3
    classes = np.concatenate(est.classify([t[0] for t in test], [t[1] for t in test]))
    wrong, _ = best_permutation(classes, np.concatenate([t[2] for t in test]), 3)
    assert wrong <= 0.03, f"test misclassification {wrong}"
    plain = hp.PwarxRegressor(modes=2, na=0, nb=0, nk=0).fit(X, Y)
    assert plain.n_modes_ == 2


@pytest.fixture(scope="module")
def fitted():
    d = load("pwarx_1d")
    est = hp.PwarxRegressor(modes=3, na=1, nb=0, nk=1).fit(d["inputs"], d["outputs"])
    return d, est


def test_one_step_prediction_matches_numpy(fitted):
    d, est = fitted
    r, origin, target = regressors(d["inputs"], d["outputs"], 1, 0, 1)
    expect, modes = numpy_predict(est, r)
    pred = est.predict(d["inputs"], d["outputs"])
    got = np.concatenate([p[1:, 0] for p in pred])
    np.testing.assert_allclose(got, expect[:, 0], rtol=1e-13, atol=1e-13)
    assert np.array_equal(np.concatenate([m[1:] for m in est.classify(d["inputs"], d["outputs"])]), modes)
    # Rows before the first time repeat the measurement; the shape of the fitted y is kept.
    assert pred[0].shape == d["outputs"][0].shape and pred[0][0, 0] == d["outputs"][0][0, 0]
    one_d = hp.PwarxRegressor(modes=3, na=1, nb=0, nk=1).fit(d["inputs"][0], d["outputs"][0][:, 0])
    assert one_d.predict(d["inputs"][0], d["outputs"][0][:, 0]).shape == (len(d["inputs"][0]),)
    r2 = 1 - ((got - target[:, 0]) ** 2).sum() / ((target[:, 0] - target[:, 0].mean()) ** 2).sum()
    assert est.score(d["inputs"], d["outputs"]) == pytest.approx(r2, rel=1e-12)


def test_free_run_matches_numpy(fitted):
    d, est = fitted
    u = d["inputs"][0]
    y0 = d["outputs"][0][:1]
    sim = est.predict(u, y_init=y0)
    y = np.zeros(len(u))
    y[0] = y0[0, 0]
    for t in range(1, len(u)):
        p, _ = numpy_predict(est, np.array([[y[t - 1], u[t - 1, 0]]]))
        y[t] = p[0, 0]
    np.testing.assert_allclose(sim[:, 0], y, rtol=1e-12, atol=1e-12)


def test_pickle_and_clone(fitted):
    d, est = fitted
    again = pickle.loads(pickle.dumps(est))
    assert again.model_ == est.model_
    for u, y in zip(d["inputs"], d["outputs"]):
        assert np.array_equal(again.predict(u, y), est.predict(u, y))
    c = clone(est)
    assert c.get_params() == est.get_params() and not hasattr(c, "model_")


def fixture_cli_args(name):
    return ["--data", FIXTURES / "pwarx" / f"{name}.csv", "--inputs", "u", "--outputs", "y",
            "--trial-column", "trial"]


@pytest.mark.parametrize(
    "cli_opts,py_opts",
    [
        ([], {}),
        (["--outlier-cost", "0.05"], {"outlier_cost": 0.05}),
        (["--loss", "huber", "--huber-delta", "0.05"], {"loss": "huber", "huber_delta": 0.05}),
        (["--candidates", "80", "--seed", "3", "--neighbours", "6"],
         {"candidates": 80, "seed": 3, "neighbours": 6}),
        (["--region-splits", "2"], {"region_splits": 2}),
    ],
)
def test_fit_bit_equal_with_cli(tmp_path, pwa_cli, cli_opts, py_opts):
    name = "pwarx_1d_outliers" if "outlier_cost" in py_opts else "pwarx_1d"
    pwa_cli("identify", *fixture_cli_args(name), "--na", 1, "--nb", 0, "--nk", 1, "--modes", 3,
            *cli_opts, "-o", tmp_path / "m.json", "--report", tmp_path / "r.json")
    d = load(name)
    est = hp.PwarxRegressor(modes=3, na=1, nb=0, nk=1, **py_opts)
    est.fit(d["inputs"], d["outputs"], columns=d["columns"])
    assert est.model_.to_json() == (tmp_path / "m.json").read_text()
    assert est.model_.data == {"inputs": ["u"], "outputs": ["y"], "trial": "trial", "dt": 1.0}
    report = json.loads((tmp_path / "r.json").read_text())
    assert est.selection_.integer_cost == report["selection"]["integer_cost"]
    assert est.selection_.lower_bound == report["selection"]["lower_bound"]
    assert est.outliers_.tolist() == report["outliers"]


def test_json_interchange_with_cli(tmp_path, pwa_cli, fitted):
    d, est = fitted
    # Python -> CLI: `pwa predict` on the model Python saved gives Python's predictions.
    est.save(tmp_path / "py.json")
    data = FIXTURES / "pwarx" / "pwarx_1d.csv"
    common = ["--data", data, "--inputs", "u", "--outputs", "y", "--trial-column", "trial"]
    pwa_cli("predict", "--model", tmp_path / "py.json", *common, "-o", tmp_path / "p.csv")
    cli = np.genfromtxt(tmp_path / "p.csv", delimiter=",", names=True)
    pred = est.predict(d["inputs"], d["outputs"])
    for k in range(len(pred)):
        rows = cli["trial"] == k
        assert np.array_equal(cli["y"][rows], pred[k][cli["t"][rows].astype(int), 0])
    pwa_cli("classify", "--model", tmp_path / "py.json", *common, "-o", tmp_path / "c.csv")
    cli = np.genfromtxt(tmp_path / "c.csv", delimiter=",", names=True, dtype=np.int64)
    classes = est.classify(d["inputs"], d["outputs"])
    assert len(cli) == sum(len(c) - 1 for c in classes)
    for k in range(len(classes)):
        rows = cli["trial"] == k
        assert np.array_equal(cli["mode"][rows], classes[k][cli["t"][rows]])
    # CLI -> Python: a model `pwa identify` wrote predicts in Python as it does in the CLI.
    pwa_cli("identify", *common, "--na", 2, "--nb", 1, "--nk", 0, "--modes", 2,
            "-o", tmp_path / "cli.json")
    model = hp.load_model(tmp_path / "cli.json")
    assert model.kind == "pwarx" and model.to_json() == (tmp_path / "cli.json").read_text()
    est2 = hp.PwarxRegressor.from_model(tmp_path / "cli.json")
    assert (est2.na, est2.nb, est2.nk, est2.modes) == (2, 1, 0, 2)
    pwa_cli("predict", "--model", tmp_path / "cli.json", *common, "--simulate",
            "-o", tmp_path / "s.csv")
    cli = np.genfromtxt(tmp_path / "s.csv", delimiter=",", names=True)
    for k, (u, y) in enumerate(zip(d["inputs"], d["outputs"])):
        sim = est2.predict(u, y_init=y[:2])
        rows = cli["trial"] == k
        assert np.array_equal(cli["y"][rows], sim[cli["t"][rows].astype(int), 0])


def test_bad_input(fitted):
    d, est = fitted
    u, y = d["inputs"][0].copy(), d["outputs"][0].copy()
    u[5, 0] = np.nan
    with pytest.raises(ValueError, match=r"trial 0: u: entry .*5, 0.* is not finite \(NaN\)"):
        hp.PwarxRegressor().fit(u, y)
    with pytest.raises(ValueError, match="2D array"):
        hp.PwarxRegressor().fit(d["inputs"][0][:, 0], y)
    with pytest.raises(ValueError, match="2D array"):
        est.predict(d["inputs"][0][:, 0])
    with pytest.raises(ValueError, match="at least one trial"):
        hp.PwarxRegressor().fit([], [])
    with pytest.raises(ValueError, match="invalid setting `modes`: must be at least 1, got 0"):
        hp.PwarxRegressor(modes=0).fit(d["inputs"], d["outputs"])
    with pytest.raises(ValueError, match="X\\[1\\]: expected a 2-D|X\\[1\\]|2D array"):
        hp.PwarxRegressor().fit([d["inputs"][0], d["inputs"][1][:, 0]], d["outputs"][:2])
    with pytest.raises(ValueError, match="list of 3 trials"):
        hp.PwarxRegressor().fit(d["inputs"], d["outputs"][0])
    with pytest.raises(ValueError, match="invalid type"):
        hp.PwarxRegressor(modes=2.5).fit(d["inputs"], d["outputs"])
    with pytest.raises(ValueError, match="expecting 1 features"):
        est.predict(np.ones((10, 2)))
    with pytest.raises(ValueError, match="window: a PWARX model has no state estimate"):
        est.model_.classify(d["inputs"], d["outputs"], window=2)
    with pytest.raises(ValueError, match="needs a state-space model"):
        est.model_.estimate_states(d["inputs"], d["outputs"])
    # scikit-learn converts integer data (check_estimator requires it): the same model.
    ui = [np.round(10 * v).astype(np.int64) for v in d["inputs"]]
    a = hp.PwarxRegressor(modes=2).fit(ui, d["outputs"])
    b = hp.PwarxRegressor(modes=2).fit([v.astype(float) for v in ui], d["outputs"])
    assert a.model_ == b.model_


# Checks of scikit-learn's suite that do not apply, with the reason.
TOO_SMALL = (
    "the check's data set has fewer samples than one local least-squares candidate needs at the "
    "default c = 2 (m + 1) neighbours (c + 1 <= T is required; m = regressor length)"
)
DYNAMIC = (
    "a dynamical model: the prediction at t depends on the samples before t (y(t-1) is in the "
    "regressor), so it is not invariant to reordering or subsetting the samples"
)
STATIC_EXPECTED = {
    "check_regressor_multioutput": TOO_SMALL + " (here m = 10 features > T - 2)",
    "check_regressors_no_decision_function": TOO_SMALL,
}
DYNAMIC_EXPECTED = {
    **STATIC_EXPECTED,
    "check_estimators_nan_inf": TOO_SMALL + " (NaN and inf are rejected: test_bad_input)",
    "check_methods_sample_order_invariance": DYNAMIC,
    "check_methods_subset_invariance": DYNAMIC,
}


@pytest.mark.parametrize(
    "est,expected",
    [(hp.PwarxRegressor(na=0), STATIC_EXPECTED), (hp.PwarxRegressor(), DYNAMIC_EXPECTED)],
    ids=["static na=0", "dynamic na=1"],
)
def test_check_estimator(est, expected):
    results = check_estimator(est, expected_failed_checks=expected, on_fail=None)
    failed = {r["check_name"]: str(r["exception"]) for r in results if r["status"] == "failed"}
    assert not failed, failed
    xfail = {r["check_name"] for r in results if r["status"] == "xfail"}
    # Every check listed as not applicable does fail (the list is not stale).
    assert xfail == set(expected)


def test_fit_releases_the_gil():
    rng = np.random.default_rng(0)
    t = 1500
    u = rng.uniform(-1, 1, size=(t, 1))
    y = np.zeros((t, 1))
    for k in range(1, t):
        y[k] = (0.5 if y[k - 1] < 0 else -0.5) * y[k - 1] + u[k] + rng.normal(scale=0.01)
    started, done = threading.Event(), threading.Event()
    elapsed = {}

    def work():
        started.set()
        t0 = time.perf_counter()
        hp.PwarxRegressor(modes=2).fit(u, y)
        elapsed["fit"] = time.perf_counter() - t0
        done.set()

    th = threading.Thread(target=work)
    th.start()
    started.wait()
    ticks = 0
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    th.join()
    # With the GIL held by the fit, this loop could not run while it does (about one tick per
    # millisecond of fit otherwise).
    assert elapsed["fit"] > 0.05
    assert ticks >= 0.25 * elapsed["fit"] / 0.001, (ticks, elapsed)
