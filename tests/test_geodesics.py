"""The three geodesic solvers agree the way they should: exact <= Dijkstra on edges, heat close to exact."""

from __future__ import annotations

import numpy as np
import pytest

from eval.shapes import Shape
from eval.synthetic import make_shape


def test_solvers_agree():
    pytest.importorskip("pygeodesic", reason="exact geodesics are an extra: pip install -e '.[exact]'")
    shape = Shape("blob_03", *make_shape("blob_03")[:2])
    src = np.array([0, 100, 500, 900])
    _, heat = shape.geodesics(src, "heat")
    _, dij = shape.geodesics(src, "dijkstra")
    _, exact = shape.geodesics(src, "exact")
    far = exact > 0.05
    assert np.all(exact <= dij + 1e-6)  # paths along edges are never shorter than true geodesics
    assert 1.0 < np.median(dij[far] / exact[far]) < 1.15
    assert np.median(np.abs(heat[far] / exact[far] - 1)) < 0.05
    assert np.allclose(exact[np.arange(4), src], 0, atol=1e-9)


def test_unknown_solver_is_refused():
    shape = Shape("blob_00", *make_shape("blob_00")[:2])
    with pytest.raises(ValueError, match="unknown geodesic solver"):
        shape.geodesics(np.array([0]), "magic")
