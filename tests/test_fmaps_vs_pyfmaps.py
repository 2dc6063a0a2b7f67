"""Our point-map conversions and ZoomOut agree with pyfmaps on identical input; the fmap fit is a minimum."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from baselines import fmaps
from eval.shapes import Shape
from eval.synthetic import make_shape

pyFM_convert = pytest.importorskip("pyFM.spectral.convert", reason="pyfmaps is a test extra: pip install -e '.[test]'")
from pyFM.refine.zoomout import zoomout_refine  # noqa: E402


@pytest.fixture(scope="module")
def blob_pair():
    s1, s2 = (Shape(n, *make_shape(n)[:2]) for n in ("blob_00", "blob_03"))
    return s1.spectral(128), s2.spectral(128)


def test_nn_query_matches_exhaustive_float64():
    rng = np.random.default_rng(1)
    ref, query = rng.normal(size=(700, 40)), rng.normal(size=(500, 40))
    d = ((query[:, None, :] - ref[None]) ** 2).sum(-1)
    np.testing.assert_array_equal(fmaps.nn_query(ref, query, chunk=128), d.argmin(1))


def test_conversions_match_pyfmaps(blob_pair):
    (_, E1, M1), (_, E2, M2) = blob_pair
    rng = np.random.default_rng(0)
    p2p_21 = rng.integers(0, len(E1), len(E2))
    C12 = fmaps.p2p_to_fm(p2p_21, E1[:, :40], E2[:, :35], M2)
    np.testing.assert_allclose(C12, pyFM_convert.p2p_to_FM(p2p_21, E1[:, :40], E2[:, :35], A2=sp.diags(M2)), atol=1e-12)
    ours = fmaps.fm_to_p2p(C12, E1, E2)
    theirs = pyFM_convert.FM_to_p2p(C12, E1, E2, n_jobs=1)
    np.testing.assert_array_equal(ours, theirs)


def test_zoomout_matches_pyfmaps_on_synthetic(blob_pair):
    (_, E1, M1), (_, E2, M2) = blob_pair
    p2p0 = fmaps.nn_query(E1[:, :20], E2[:, :20])
    C0 = fmaps.p2p_to_fm(p2p0, E1[:, :20], E2[:, :20], M2)
    C_ours, p2p_ours = fmaps.zoomout(C0, E1, E2, M2, k_final=80, step=2)
    C_theirs, p2p_theirs = zoomout_refine(C0, E1, E2, nit=30, step=2, A2=sp.diags(M2), return_p2p=True, n_jobs=1)
    np.testing.assert_array_equal(p2p_ours, p2p_theirs)
    np.testing.assert_allclose(C_ours, C_theirs, atol=1e-10)


@pytest.fixture(scope="module")
def fixture_start(data_root):
    """The FAUST_r fixture pair, its eigenbases and the C12 (30 x 30) of its `wks` map: ZoomOut's start."""
    from eval import datasets as ds
    from eval.matchers import resolve_config, run_matcher
    from protocols import get_protocol

    entry = get_protocol("fixture")
    s1, s2 = (ds.load_shape(entry, data_root, n) for n in ("tr_reg_082", "tr_reg_096"))
    _, E1, _ = s1.spectral(128)
    _, E2, M2 = s2.spectral(128)
    start = run_matcher("wks", s1, s2, resolve_config("wks"))["p2p_21"]
    return {"entry": entry, "s1": s1, "s2": s2, "E1": E1, "E2": E2, "M2": M2,
            "C0": fmaps.p2p_to_fm(start, E1[:, :30], E2[:, :30], M2)}


@pytest.mark.data
def test_zoomout_matches_pyfmaps_on_faust_fixture(fixture_start):
    E1, E2, M2, C0 = (fixture_start[k] for k in ("E1", "E2", "M2", "C0"))
    C_ours, p2p_ours = fmaps.zoomout(C0, E1, E2, M2, 128, 1)
    C_theirs, p2p_theirs = zoomout_refine(C0, E1, E2, nit=98, step=1, A2=sp.diags(M2), return_p2p=True, n_jobs=1)
    assert np.mean(p2p_ours == p2p_theirs) == 1.0
    np.testing.assert_allclose(C_ours, C_theirs, atol=1e-8)


@pytest.mark.data
def test_sampled_zoomout_matches_pyfmaps_subsample_and_stays_near_the_full_one(fixture_start, data_root):
    """The sub-sampled steps are pyfmaps' `subsample` variant (least squares on the samples, the final
    map at full resolution), and on the fixture pair land close to the full-resolution ZoomOut."""
    from eval import datasets as ds
    from eval.metrics import pair_errors

    entry, s1, s2, E1, E2, M2, C0 = (fixture_start[k] for k in ("entry", "s1", "s2", "E1", "E2", "M2", "C0"))
    samples = fmaps.zoomout_samples(s1, s2, 2000)
    assert [len(np.unique(s)) for s in samples] == [2000, 2000]
    C_ours, p2p_ours = fmaps.zoomout(C0, E1, E2, M2, 128, 1, samples=samples)
    C_theirs, p2p_theirs = zoomout_refine(C0, E1, E2, nit=98, step=1, subsample=samples, return_p2p=True, n_jobs=1)
    assert np.mean(p2p_ours == p2p_theirs) > 0.999
    np.testing.assert_allclose(C_ours, C_theirs, atol=1e-6)
    # against the full-resolution ZoomOut from the same start, scored on the truth
    gt = ds.pair_truth(entry, data_root, ds.Pair("fixture", "tr_reg_082", "tr_reg_096", "tr_reg_082", "tr_reg_096"))
    src, rows = s1.geodesics(ds.eval_sources(entry, data_root, "tr_reg_082"))
    full = fmaps.zoomout(C0, E1, E2, M2, 128, 1)[1]
    err_full, err_sampled = (100 * pair_errors(p, gt["idx1"], gt["idx2"], src, rows).mean() for p in (full, p2p_ours))
    assert abs(err_sampled - err_full) < 0.3, (err_full, err_sampled)


def test_farthest_points_spread_over_the_shape():
    verts = Shape("blob_00", *make_shape("blob_00")[:2]).verts_unit
    picked = fmaps.farthest_points(verts, 200)
    assert len(np.unique(picked)) == 200 and picked[0] == 0
    gaps = np.linalg.norm(verts[:, None] - verts[picked][None], axis=2).min(1)  # vertex to nearest sample
    random = np.random.default_rng(0).choice(len(verts), 200, replace=False)
    gaps_random = np.linalg.norm(verts[:, None] - verts[random][None], axis=2).min(1)
    assert gaps.max() < 0.7 * gaps_random.max()  # covering radius: farthest points leave no large hole
    np.testing.assert_array_equal(fmaps.farthest_points(verts, len(verts) + 5), np.arange(len(verts)))


def test_descriptor_fit_is_the_minimum_of_its_energy(blob_pair):
    (ev1, E1, M1), (ev2, E2, M2) = blob_pair
    rng = np.random.default_rng(3)
    k = 12
    d1, d2 = rng.random((len(E1), 6)), rng.random((len(E2), 6))
    ops1 = [rng.normal(size=(k, k)) for _ in range(2)]
    ops2 = [rng.normal(size=(k, k)) for _ in range(2)]
    C = fmaps.fit_descriptor_fmap(d1, d2, ev1[:k], E1[:, :k], M1, ev2[:k], E2[:, :k], M2,
                                  w_descr=1.0, w_lap=0.1, w_dcomm=0.5, w_orient=0.3, orient_ops=(ops1, ops2))

    # The same energy written out term by term (with the fit's per-term scales recomputed here).
    A, B = E1[:, :k].T @ (M1[:, None] * d1), E2[:, :k].T @ (M2[:, None] * d2)
    lap = np.square(ev1[None, :k] - ev2[:k, None])
    mult = [(fmaps.multiplication_operator(f1, E1[:, :k], M1), fmaps.multiplication_operator(f2, E2[:, :k], M2))
            for f1, f2 in zip(d1.T, d2.T)]
    dim = k * k
    s_descr = k * np.sum(A * A) / dim
    s_dcomm = np.trace(fmaps.commutativity_hessian([X for X, _ in mult], [Y for _, Y in mult])) / dim
    s_orient = np.trace(fmaps.commutativity_hessian(ops1, ops2)) / dim

    def energy(C):
        return (np.sum((C @ A - B) ** 2) / s_descr + 0.1 * np.sum(C**2 * lap) / lap.mean()
                + 0.5 * sum(np.sum((C @ X - Y @ C) ** 2) for X, Y in mult) / s_dcomm
                + 0.3 * sum(np.sum((C @ X - Y @ C) ** 2) for X, Y in zip(ops1, ops2)) / s_orient)

    e0 = energy(C)
    for _ in range(20):
        assert energy(C + 1e-3 * rng.normal(size=C.shape)) > e0
