"""Mesh geometry on numpy arrays, the one home of it in the project: face normals and areas, vertex
normals, edge lists, and SNK's per-mesh precomputation (DiffusionNet gradients, PriMo adjacency).

No torch here: the harness (loading, metrics, diagnostics) and the baselines use these functions too.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def face_edges(faces: np.ndarray) -> np.ndarray:
    """(3F, 2) the edges of every face as vertex pairs, in the faces' order: all (0, 1), then (1, 2), (2, 0).

    An edge shared by two faces appears twice (once each way on a consistently oriented mesh).
    """
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def face_cross(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) (v1 - v0) x (v2 - v0) per face: the normal scaled by twice the face's area."""
    return np.cross(verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]])


def face_areas(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) area of every face."""
    return np.linalg.norm(face_cross(verts, faces), axis=1) / 2


def face_normals_areas(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(unit normals (F, 3), areas (F,)); a zero-area face gets a zero normal."""
    cross = face_cross(verts, faces)
    norm = np.linalg.norm(cross, axis=1)
    return cross / np.maximum(norm, 1e-30)[:, None], norm / 2


def edge_graph(verts: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """Symmetric n x n sparse graph of the mesh's edges weighted by their lengths (Dijkstra geodesics)."""
    e = face_edges(faces)
    w = np.linalg.norm(verts[e[:, 0]] - verts[e[:, 1]], axis=1)
    G = sp.coo_matrix((w, (e[:, 0], e[:, 1])), shape=(len(verts), len(verts))).tocsr()
    return G.maximum(G.T)


def vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted mean of the incident face normals, unit length."""
    fn, fa = face_normals_areas(verts, faces)
    n = np.zeros_like(verts)
    for c in range(3):
        np.add.at(n, faces[:, c], fn * fa[:, None])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)


def tangent_frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An orthonormal tangent basis (bx, by) per vertex, by = n x bx."""
    ref = np.where(np.abs(normals[:, [0]]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    bx = ref - (ref * normals).sum(1, keepdims=True) * normals
    bx /= np.linalg.norm(bx, axis=1, keepdims=True)
    return bx, np.cross(normals, bx)


def gradient_operators(verts: np.ndarray, faces: np.ndarray, eps: float = 1e-5) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """(gradX, gradY), each n x n: least-squares gradient of a vertex function over the one-ring, in
    each vertex's tangent frame (as DiffusionNet builds them)."""
    n = len(verts)
    e = face_edges(faces)
    e = np.unique(np.concatenate([e, e[:, ::-1]]), axis=0)  # directed edges i -> j, each once
    i, j = e[:, 0], e[:, 1]
    normals = vertex_normals(verts, faces)
    bx, by = tangent_frames(normals)
    vec = verts[j] - verts[i]
    coords = np.stack([(vec * bx[i]).sum(1), (vec * by[i]).sum(1)], axis=1)  # (E, 2) in i's frame
    lhs = np.zeros((n, 2, 2))
    np.add.at(lhs, i, coords[:, :, None] * coords[:, None, :])
    lhs += eps * np.eye(2)
    w = np.einsum("eab,eb->ea", np.linalg.inv(lhs)[i], coords)  # grad_i = sum_j w_ij (f_j - f_i)
    ops = []
    for c in range(2):
        rows = np.concatenate([i, i])
        cols = np.concatenate([j, i])
        vals = np.concatenate([w[:, c], -w[:, c]])
        ops.append(sp.csr_matrix((vals, (rows, cols)), shape=(n, n)))
    return ops[0], ops[1]


def interior_edges(verts: np.ndarray, faces: np.ndarray, cap: float = 100.0) -> dict:
    """PriMo adjacency: every edge shared by exactly two faces, its endpoints, faces and weight.

    Boundary and non-manifold edges are skipped. Weight = |e|^2 / (A_f + A_g) on the undeformed mesh,
    capped at `cap` times the median weight: a sliver face (which decimation can leave) would otherwise
    weigh 1e10 times a normal edge and blow the energy up. On well-shaped meshes the cap never binds.
    """
    nf = len(faces)
    e = face_edges(faces)
    face_of = np.tile(np.arange(nf), 3)
    key = np.sort(e, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, face_of = key[order], face_of[order]
    uniq, start, counts = np.unique(key, axis=0, return_index=True, return_counts=True)
    two = counts == 2
    a, b = uniq[two, 0], uniq[two, 1]
    f, g = face_of[start[two]], face_of[start[two] + 1]
    _, areas = face_normals_areas(verts, faces)
    weight = np.sum((verts[a] - verts[b]) ** 2, axis=1) / np.maximum(areas[f] + areas[g], 1e-300)
    if len(weight):
        weight = np.minimum(weight, cap * np.median(weight))
    return {"a": a, "b": b, "f": f, "g": g, "weight": weight}
