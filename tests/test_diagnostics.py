"""Ground-truth-free map diagnostics: the orientation score and the geodesic distortion."""

from __future__ import annotations

import numpy as np

from eval.diagnostics import farthest_points, geodesic_distortion, orientation_score, outward_faces
from eval.shapes import face_areas
from eval.synthetic import make_shape


def _shape():
    verts, faces, _ = make_shape("blob_01")
    return verts, faces


def test_identity_keeps_orientation_and_has_no_distortion():
    v, f = _shape()
    ident = np.arange(len(v))
    assert orientation_score(ident, v, f, v, f) == 1.0
    area = face_areas(v, f).sum()
    assert geodesic_distortion(ident, v, f, area, v, f, area) < 1e-6


def test_a_mirror_image_is_reversed_and_still_isometric():
    v, f = _shape()
    mirrored = v * np.array([-1.0, 1.0, 1.0])
    f_m = outward_faces(mirrored, f)  # the reflection turns the surface inside out; made outward again
    assert not np.array_equal(f_m, f)
    ident = np.arange(len(v))
    assert orientation_score(ident, mirrored, f_m, v, f) == 0.0
    area = face_areas(v, f).sum()
    assert geodesic_distortion(ident, mirrored, f_m, area, v, f, area) < 1e-3


def test_a_scrambled_map_scores_in_between_and_distorts():
    v, f = _shape()
    rng = np.random.default_rng(0)
    scrambled = rng.integers(0, len(v), len(v))
    area = face_areas(v, f).sum()
    score = orientation_score(scrambled, v, f, v, f)
    assert 0.3 < score < 0.7  # measured 0.50
    assert geodesic_distortion(scrambled, v, f, area, v, f, area) > 0.15  # measured 0.23


def test_inward_faces_are_turned_outward_and_the_score_ignores_winding():
    v, f = _shape()
    ident = np.arange(len(v))
    assert np.array_equal(outward_faces(v, f[:, ::-1]), f)
    assert orientation_score(ident, v, f[:, ::-1], v, f) == 1.0


def test_farthest_points_are_distinct_and_spread():
    v, _ = _shape()
    idx = farthest_points(v, 40)
    assert len(set(idx.tolist())) == 40
    gaps = np.linalg.norm(v[idx][:, None] - v[idx][None], axis=-1) + np.eye(40) * 1e9
    assert gaps.min() > 0.1 * np.ptp(v, axis=0).max()


def test_distortion_reuses_solvers_and_samples_without_changing_the_value(monkeypatch):
    """Consecutive pairs share a target and reuse sources: the heat solvers and the source's sample
    distances are built once, and the check gives the same value, to the bit, as from scratch."""
    import potpourri3d as pp3d

    from eval import diagnostics

    v, f, _ = make_shape("blob_00")
    w, g, _ = make_shape("blob_01")
    area_v, area_w = face_areas(v, f).sum(), face_areas(w, g).sum()
    p2p = np.random.default_rng(0).integers(0, len(v), len(w))
    diagnostics._SOLVERS.clear()
    diagnostics._SAMPLES.clear()
    built = []
    real = pp3d.MeshHeatMethodDistanceSolver
    monkeypatch.setattr(pp3d, "MeshHeatMethodDistanceSolver", lambda *a: (built.append(1), real(*a))[1])
    first = geodesic_distortion(p2p, v, f, area_v, w, g, area_w)
    assert len(built) == 2
    again = [geodesic_distortion(p2p, v, f, area_v, w, g, area_w) for _ in range(3)]
    assert len(built) == 2 and again == [first] * 3
    diagnostics._SOLVERS.clear()
    diagnostics._SAMPLES.clear()
    assert geodesic_distortion(p2p, v, f, area_v, w, g, area_w) == first
    assert first > 0.05  # a random map is far from an isometry
