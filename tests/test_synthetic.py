"""The built-in dataset: under 2k vertices, its own connectivity and order per shape, exact truth."""

from __future__ import annotations

import numpy as np

from eval.synthetic import N_TEMPLATE, SHAPE_NAMES, fibonacci_sphere, make_shape, surface, bend


def test_shapes_are_small_distinct_and_watertight():
    shapes = [make_shape(n) for n in SHAPE_NAMES]
    sizes = {len(v) for v, _, _ in shapes}
    assert len(sizes) == len(SHAPE_NAMES) and max(sizes) < 2000
    for verts, faces, vts in shapes:
        edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert np.all(counts == 2)  # closed manifold surface
        assert len(verts) - len(np.unique(edges, axis=0)) + len(faces) == 2  # sphere topology
    (_, _, vts0), (_, _, vts1) = shapes[0], shapes[1]
    assert not np.array_equal(vts0, vts1)  # vertex order differs


def test_template_truth_is_exact():
    dirs = fibonacci_sphere(N_TEMPLATE)
    for i, name in enumerate(SHAPE_NAMES[:3]):
        verts, _, vts = make_shape(name)
        angle, twist = np.linspace(-0.3, 0.3, len(SHAPE_NAMES))[i], 0.15 * np.sin(1.7 * i)
        np.testing.assert_allclose(verts[vts], bend(surface(dirs), angle, twist), atol=1e-12)


def test_faces_point_outwards():
    verts, faces, _ = make_shape(SHAPE_NAMES[2])
    n = np.cross(verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]])
    signed_volume = np.einsum("ij,ij->", n, verts[faces].mean(1)) / 6
    assert signed_volume > 0
