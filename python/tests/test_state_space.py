"""StateSpacePwa: identification against the known truth of the two-mode fixture, simulation and
classification against numpy, the command line's JSON, and the placeholders for the library
calls issue 13 adds."""

import json

import numpy as np
import pytest

import hybrid_pwa as hp
from conftest import FIXTURES

CSV = FIXTURES / "ss" / "two_mode.csv"
SETTINGS = dict(modes=2, order=2, segment=15)


@pytest.fixture(scope="module")
def data():
    return hp.load_csv(CSV, ["u"], ["y1", "y2"], trial_column="trial", mode_column="mode")


@pytest.fixture(scope="module")
def fitted(data):
    est = hp.StateSpacePwa(**SETTINGS)
    return est.fit(data["inputs"], data["outputs"], true_modes=data["modes"])


def test_fixture_truth(data, fitted):
    est = fitted
    truth = hp.load_model(FIXTURES / "ss" / "two_mode_truth.json").parameters()["submodels"]
    assert est.misclassification_ <= 0.05
    # Match estimated to true modes by majority over the assigned observations.
    counts = np.zeros((2, 2), dtype=int)
    for (trial, t), a in zip(est.observations_, est.assignment_):
        if a >= 0:
            counts[a, data["modes"][trial][t]] += 1
    to_true = counts.argmax(axis=1)
    assert sorted(to_true) == [0, 1]
    for i in range(2):
        est_eig = np.linalg.eigvals(est.submodels_[i]["a"])
        for lam in np.linalg.eigvals(truth[to_true[i]]["a"]):
            rel = np.min(np.abs(est_eig - lam)) / abs(lam)
            assert rel <= 0.02, (i, est_eig, lam)
    sel = est.selection_
    assert sel.lower_bound <= sel.integer_cost + 1e-12
    assert est.states_.shape == (len(est.observations_), 2)


def test_simulate_and_classify_match_numpy(data, fitted):
    est = fitted
    u = data["inputs"][0]
    x0 = np.array([0.3, -1.2])
    sim = est.simulate(u, x0)
    W, b = est.partition_weights_, est.partition_biases_
    x = x0.copy()
    for t in range(len(u)):
        m = int(np.argmax(W @ np.concatenate([x, u[t]]) + b))
        s = est.submodels_[m]
        y = s["c"] @ x + s["d"] @ u[t] + s["h"]
        assert sim["modes"][t] == m
        np.testing.assert_allclose(sim["outputs"][t], y, rtol=1e-12, atol=1e-12)
        x = s["a"] @ x + s["b"] @ u[t] + s["g"]
        np.testing.assert_allclose(sim["states"][t + 1], x, rtol=1e-12, atol=1e-12)
    assert np.array_equal(est.classify(u, states=sim["states"][:-1]), sim["modes"])
    np.testing.assert_array_equal(est.predict(u, x0=x0), sim["outputs"])


def test_bit_equal_with_cli_and_interchange(tmp_path, pwa_cli, data, fitted):
    pwa_cli("identify", "--form", "ss", "--data", CSV, "--inputs", "u", "--outputs", "y1,y2",
            "--trial-column", "trial", "--order", 2, "--segment", 15, "--modes", 2,
            "-o", tmp_path / "cli.json")
    assert fitted.model_.to_json() == (tmp_path / "cli.json").read_text()
    # Python -> CLI: `pwa predict --simulate` on the model Python saved. Its x(0) estimate is
    # the command line's own; with C invertible (output coordinates) x(0) follows from its
    # first output row, and Python's free run from there reproduces the CLI's rows.
    fitted.save(tmp_path / "py.json")
    pwa_cli("predict", "--model", tmp_path / "py.json", "--data", CSV, "--inputs", "u",
            "--outputs", "y1,y2", "--trial-column", "trial", "--simulate", "-o", tmp_path / "p.csv")
    cli = np.genfromtxt(tmp_path / "p.csv", delimiter=",", names=True)
    rows = cli["trial"] == 0
    y_cli = np.column_stack([cli["y1"][rows], cli["y2"][rows]])
    mode0 = int(cli["mode"][rows][0])
    s = fitted.submodels_[mode0]
    u = data["inputs"][0]
    x0 = np.linalg.solve(s["c"], y_cli[0] - s["d"] @ u[0] - s["h"])
    sim = fitted.simulate(u, x0)
    np.testing.assert_allclose(sim["outputs"], y_cli, rtol=1e-9, atol=1e-9)
    assert np.array_equal(sim["modes"], cli["mode"][rows].astype(int))
    # CLI -> Python.
    est2 = hp.StateSpacePwa.from_model(tmp_path / "cli.json")
    assert est2.model_ == fitted.model_ and est2.order == 2 and est2.modes == 2


def test_placeholders_name_the_missing_library_call(data, fitted):
    u, y = data["inputs"][0], data["outputs"][0]
    for call in (lambda: fitted.predict(u, y), lambda: fitted.classify(u, y),
                 lambda: fitted.score(u, y),
                 lambda: fitted.model_.predict_one_step([u], [y])):
        with pytest.raises(NotImplementedError, match="issue 13"):
            call()


def test_bad_input(data):
    u, y = data["inputs"], data["outputs"]
    with pytest.raises(ValueError, match="order"):
        hp.StateSpacePwa(order=0).fit(u, y)
    with pytest.raises(ValueError, match="segment"):
        hp.StateSpacePwa(order=2, segment=3).fit(u, y)
    with pytest.raises(ValueError, match="modes"):
        hp.StateSpacePwa(modes=0, segment=15).fit(u, y)
    with pytest.raises(ValueError, match="at least one trial"):
        hp.StateSpacePwa().fit([], [])
    with pytest.raises(ValueError, match="partition_domain|unknown variant"):
        hp.StateSpacePwa(partition_domain="sideways", segment=15).fit(u, y)
