"""Map diagnostics that need no ground truth, stored in every row of every method.

- `orientation_score`: the area-weighted fraction of source faces whose image triangle, drawn on the
  target's vertices, faces the same side as the target surface (both meshes made outward first). A
  direct map scores near 1, a left-right mirrored one near 0; a noisy map lands in between.
- `geodesic_distortion`: mean |d_1(T(x), T(y)) - d_2(x, y)| over a farthest-point sample of source
  vertices, both distances divided by the square root of their shape's area (0 for an isometry).

A map turned by 180 degrees about a body's long axis is orientation-preserving and nearly isometric,
so neither check sees it; they catch mirrored and broken maps.
"""

from __future__ import annotations

import time
from collections import OrderedDict

import numpy as np

from snk.geometry import face_normals_areas, vertex_normals

from .cache import content_key, held

DISTORTION_SAMPLES = 40
# Heat-method solvers of the last meshes, by content: building one (its factorisations) was half of a
# 5k pair's distortion check, and consecutive pairs share their target; four cover a pair and its
# rotated copies.
SOLVER_MEMO_SIZE = 4
_SOLVERS: OrderedDict = OrderedDict()
SAMPLE_MEMO_SIZE = 2000
_SAMPLES: OrderedDict = OrderedDict()


def outward_faces(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The faces with their winding reversed when the mesh's signed volume is negative (inward)."""
    v0, v1, v2 = (verts[faces[:, i]] for i in range(3))
    signed_volume = np.einsum("ij,ij->i", v0, np.cross(v1, v2)).sum() / 6.0
    return faces[:, ::-1] if signed_volume < 0 else faces


def orientation_score(p2p_21: np.ndarray, verts1: np.ndarray, faces1: np.ndarray,
                      verts2: np.ndarray, faces2: np.ndarray) -> float:
    """Area-weighted fraction of source faces whose image keeps the target's outward side.

    Faces whose image is degenerate (two corners on one target vertex) are left out; NaN when every
    image is degenerate.
    """
    f1, f2 = outward_faces(verts1, faces1), outward_faces(verts2, faces2)
    normals1 = vertex_normals(verts1, f1)
    _, area2 = face_normals_areas(verts2, f2)
    img = p2p_21[f2]  # (F2, 3) target vertices of each source face's corners
    p0, p1, p2 = (verts1[img[:, i]] for i in range(3))
    n_img = np.cross(p1 - p0, p2 - p0)
    n_ref = normals1[img].sum(axis=1)
    side = np.einsum("ij,ij->i", n_img, n_ref)
    valid = (img[:, 0] != img[:, 1]) & (img[:, 1] != img[:, 2]) & (img[:, 0] != img[:, 2]) & (side != 0)
    total = area2[valid].sum()
    return float(area2[valid & (side > 0)].sum() / total) if total > 0 else float("nan")


def farthest_points(verts: np.ndarray, m: int) -> np.ndarray:
    """m vertex indices by farthest-point sampling in space, from the vertex nearest the centroid."""
    m = min(m, len(verts))
    idx = [int(np.argmin(np.linalg.norm(verts - verts.mean(0), axis=1)))]
    dist = np.linalg.norm(verts - verts[idx[0]], axis=1)
    for _ in range(m - 1):
        idx.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(verts - verts[idx[-1]], axis=1))
    return np.asarray(idx, dtype=np.int64)


def _mesh_key(verts: np.ndarray, faces: np.ndarray) -> str:
    return content_key(np.asarray(verts, dtype=np.float64), np.asarray(faces, dtype=np.int64))


def _heat_distances(verts: np.ndarray, faces: np.ndarray, sources: np.ndarray, key: str | None = None) -> np.ndarray:
    """Heat-method distances from each source, by the held solver of this mesh (`key`: its `_mesh_key`)."""
    import potpourri3d as pp3d

    solver = held(_SOLVERS, key or _mesh_key(verts, faces), SOLVER_MEMO_SIZE,
                  lambda: pp3d.MeshHeatMethodDistanceSolver(verts, faces))
    return np.stack([solver.compute_distance(int(s)) for s in sources])


def source_sample(verts: np.ndarray, faces: np.ndarray, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """The farthest-point sample of a source mesh and its (samples x samples) geodesic distances; a
    few KB a mesh, kept for the process, since a shape is the source of many pairs."""
    key = _mesh_key(verts, faces)

    def make():
        pts = farthest_points(verts, samples)
        return pts, _heat_distances(verts, faces, pts, key)[:, pts]

    return held(_SAMPLES, (key, samples), SAMPLE_MEMO_SIZE, make)


def geodesic_distortion(p2p_21: np.ndarray, verts1: np.ndarray, faces1: np.ndarray, area1: float,
                        verts2: np.ndarray, faces2: np.ndarray, area2: float,
                        samples: int = DISTORTION_SAMPLES) -> float:
    """Mean absolute difference of scaled geodesic distances between sampled source points and their images."""
    pts2, d2 = source_sample(verts2, faces2, samples)
    d2 = d2 / np.sqrt(area2)
    img = p2p_21[pts2]
    uniq, inv = np.unique(img, return_inverse=True)
    d1 = _heat_distances(verts1, faces1, uniq)[:, uniq][np.ix_(inv, inv)] / np.sqrt(area1)
    iu = np.triu_indices(len(pts2), 1)
    return float(np.abs(d1 - d2)[iu].mean())


def map_diagnostics(p2p_21: np.ndarray, shape1, shape2) -> dict:
    """Both checks for one map between two `eval.shapes.Shape`s, and the seconds they took."""
    t0 = time.perf_counter()
    p2p_21 = np.asarray(p2p_21, dtype=np.int64)
    out = {"orientation": orientation_score(p2p_21, shape1.verts, shape1.faces, shape2.verts, shape2.faces),
           "distortion": geodesic_distortion(p2p_21, shape1.verts, shape1.faces, shape1.area,
                                             shape2.verts, shape2.faces, shape2.area)}
    out["seconds"] = time.perf_counter() - t0
    return out
