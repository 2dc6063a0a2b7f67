"""snk.geometry, the one home of the mesh helpers, against trimesh's own computation of the same things."""

from __future__ import annotations

import numpy as np
import trimesh

from eval.synthetic import make_shape
from snk.geometry import edge_graph, face_areas, face_edges, face_normals_areas, vertex_normals


def test_faces_match_trimesh():
    verts, faces, _ = make_shape("blob_02")
    mesh = trimesh.Trimesh(verts, faces, process=False)
    normals, areas = face_normals_areas(verts, faces)
    np.testing.assert_allclose(areas, mesh.area_faces, rtol=1e-12)
    np.testing.assert_allclose(face_areas(verts, faces), mesh.area_faces, rtol=1e-12)
    np.testing.assert_allclose(normals, mesh.face_normals, atol=1e-12)
    # area-weighted vertex normals: trimesh's vertex_normals weight by angle, so compare with its area sum
    weighted = np.zeros_like(verts)
    np.add.at(weighted, faces.ravel(), np.repeat(mesh.face_normals * mesh.area_faces[:, None], 3, axis=0))
    expected = weighted / np.linalg.norm(weighted, axis=1, keepdims=True)
    np.testing.assert_allclose(vertex_normals(verts, faces), expected, atol=1e-12)


def test_edges_and_edge_graph_match_trimesh():
    verts, faces, _ = make_shape("blob_01")
    mesh = trimesh.Trimesh(verts, faces, process=False)
    ours = {tuple(e) for e in np.sort(face_edges(faces), axis=1)}
    assert ours == {tuple(e) for e in mesh.edges_unique} and len(face_edges(faces)) == 3 * len(faces)
    G = edge_graph(verts, faces)
    a, b = mesh.edges_unique.T
    np.testing.assert_allclose(np.asarray(G[a, b]).ravel(), mesh.edges_unique_length, rtol=1e-12)
    assert (G != G.T).nnz == 0 and G.nnz == 2 * len(mesh.edges_unique)


def test_zero_area_face_has_zero_normal():
    verts = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0]])
    faces = np.array([[0, 1, 2], [0, 1, 3]])  # the second is degenerate: three collinear corners
    normals, areas = face_normals_areas(verts, faces)
    np.testing.assert_allclose(normals, [[0, 0, 1], [0, 0, 0]])
    np.testing.assert_allclose(areas, [0.5, 0.0])
