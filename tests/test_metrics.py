"""The Princeton metric, curves, AUC and the bootstrap interval on hand-made inputs."""

from __future__ import annotations

import numpy as np

from eval.metrics import DFM_T, auc, bootstrap_ci, curve, pair_errors, pair_summary, run_summary


def test_pair_errors_reads_the_right_entries():
    rng = np.random.default_rng(0)
    n1, n2 = 30, 25
    D = rng.random((n1, n1)).astype(np.float32)
    sources = np.array([2, 5, 7, 11])
    rows = D[sources]
    idx1 = np.array([5, 2, 11, 7, 5])
    idx2 = np.array([0, 3, 4, 9, 24])
    p2p_21 = rng.integers(0, n1, n2)
    expected = D[idx1, p2p_21[idx2]]
    np.testing.assert_allclose(pair_errors(p2p_21, idx1, idx2, sources, rows), expected, rtol=1e-6)


def test_perfect_map_scores_zero_and_auc_one():
    D = np.abs(np.subtract.outer(np.arange(10.0), np.arange(10.0))).astype(np.float32)
    idx = np.arange(10)
    e = pair_errors(idx.copy(), idx, idx, idx, D)
    assert e.max() == 0
    s = pair_summary(e)
    assert s["mean_error_x100"] == 0 and abs(s["auc"] - 1) < 1e-12


def test_curve_and_auc_values():
    e = np.array([0.0, 0.05, 0.2])
    c = curve(e, np.array([0.0, 0.05, 0.1, 0.25]))
    np.testing.assert_allclose(c, [1 / 3, 2 / 3, 2 / 3, 1.0])
    # all errors beyond 0.1: the [0, 0.1] curve is zero
    assert auc(np.full(5, 0.5)) == 0
    # errors uniform on [0, 0.1]: AUC close to one half
    assert abs(auc(np.linspace(0, 0.1, 100001), DFM_T) - 0.5) < 0.02


def test_flip_aware_takes_the_lower_mean():
    s = pair_summary(np.array([0.3, 0.3]), np.array([0.01, 0.02]))
    assert abs(s["mean_error_flip_x100"] - 1.5) < 1e-9 and abs(s["mean_error_x100"] - 30) < 1e-9


def test_run_summary_weights_points_and_ci_covers_mean():
    errs = [np.full(100, 0.01), np.full(300, 0.03), np.full(200, 0.02)]
    s = run_summary(errs, sampled=True)
    assert abs(s["mean_error_x100"] - 100 * (1 + 9 + 4) / 600) < 1e-9
    lo, hi = s["ci95"]
    assert lo <= s["mean_error_x100"] <= hi and hi - lo > 0.1
    assert run_summary(errs)["ci95"] is None
    assert bootstrap_ci(np.array([1.0]), np.array([1.0])) is None
