"""Fast SNK: the coarse copies, carrying the coarse deformation back to full resolution, and the fast
mode end to end on a 5k-vertex FAUST_r training pair (fitted on ~500-vertex copies)."""

from __future__ import annotations

import numpy as np
import pytest

from eval.shapes import Shape
from eval.synthetic import make_shape
from snk.matcher import coarse_copy, in_frame_of, lift_deformation


def _blob():
    verts, faces = make_shape("blob_00")[:2]
    return Shape("blob_00", verts, faces)


def test_coarse_copy_has_the_asked_size_and_one_component():
    from eval.io import component_labels

    shape = _blob()
    coarse = coarse_copy(shape, 400)
    assert 360 <= coarse.n <= 440 and coarse.n < shape.n
    assert len(np.unique(component_labels(coarse.n, coarse.faces))) == 1
    evals, evecs, mass = coarse.spectral(30)
    assert np.all(np.diff(evals) >= -1e-9) and evals[1] > 1e-6  # one component: a single zero eigenvalue
    assert coarse_copy(shape, 5000) is shape  # never upsampled


def test_full_vertices_land_in_the_coarse_frame():
    """The coarse copy is re-centred and re-scaled; full vertices expressed in its frame sit on it."""
    from scipy.spatial import cKDTree

    shape = _blob()
    coarse = coarse_copy(shape, 400)
    X = in_frame_of(coarse, shape.verts_unit)
    d_frame = cKDTree(coarse.verts_unit).query(X)[0].mean()
    d_raw = cKDTree(coarse.verts_unit).query(shape.verts_unit)[0].mean()
    assert d_frame < d_raw  # measured 0.0165 against 0.0209 on this blob
    np.testing.assert_allclose(in_frame_of(coarse, coarse.verts), coarse.verts_unit, atol=1e-12)


def test_lift_is_exact_for_translations_and_close_for_smooth_deformations():
    shape = _blob()
    coarse = coarse_copy(shape, 400)
    Xc, X = coarse.verts_unit, in_frame_of(coarse, shape.verts_unit)
    t = np.array([0.3, -0.1, 0.2])
    np.testing.assert_allclose(lift_deformation(Xc, Xc + t, X, 4), X + t, atol=1e-12)

    def bend(P):  # a smooth non-rigid deformation of about 0.1 unit
        return P + 0.1 * np.sin(3 * P[:, [1, 2, 0]])

    lifted = lift_deformation(Xc, bend(Xc), X, 4)
    err = np.linalg.norm(lifted - bend(X), axis=1)
    disp = np.linalg.norm(bend(X) - X, axis=1)
    # Measured: mean error 0.0026 against a mean displacement of 0.047 (about 5 %).
    assert err.mean() < 0.12 * disp.mean()
    naive = np.linalg.norm(bend(Xc)[np.argmin(((X[:, None] - Xc[None]) ** 2).sum(-1), 1)] - bend(X), axis=1)
    assert err.mean() < naive.mean()  # better than each vertex taking its nearest coarse vertex's position


@pytest.mark.usefixtures("data_root")
def test_fast_snk_on_a_faust_pair(tmp_path):
    """The default fast mode on FAUST_r tr_reg_012 / tr_reg_034 (a training pair, two subjects), posed by
    the pair's own hypotheses: the split's pose synchronisation would first align 400 training pairs (17
    minutes on one core), and tests/test_pose_sync.py covers it."""
    from eval import store
    from eval.runner import execute, plan_run

    plan = plan_run("faust", "snk", {"pose_sync": "off"}, pair="tr_reg_012,tr_reg_034", split="train", out=tmp_path)
    summary = execute(plan, progress=False)
    row = store.load_rows(plan.rdir)[0]
    assert summary["pairs_ok"] == 1, row.get("error")
    assert all(270 <= n <= 330 for n in row["info"]["fit_vertices"])
    curve = row["info"]["loss_curve"]["total"]
    assert min(curve) < 0.6 * curve[0]
    X3 = store.load_arrays(plan.rdir, row["pair_id"])["X3"]
    assert X3.shape == (row["n2"], 3)
    assert summary["mean_error_x100"] < FIXTURE_BOUND


# Measured 1.51 (300 iterations, one thread; 1.60 with the earlier 500-vertex full-width copies); ZoomOut from WKS gets more on FAUST_r
# training pairs of two subjects, and a broken lift or frame mix-up gives errors above 10.
FIXTURE_BOUND = 2.5
