"""One shape type: a triangle mesh with lazily computed, disk-cached spectral operators and geodesics."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from threadpoolctl import threadpool_limits

from snk.geometry import edge_graph, face_areas

from .cache import cached, content_key
from .io import DataError, component_labels

MAX_EIGS = 200
GEODESIC_SOLVERS = ("heat", "dijkstra", "exact")


# Held in the process (eval.cache `memo`): the eigenpairs of one pair's two shapes (96 MB each at
# 60k), since every matcher of a pair asks again and a pair's rotated copies share their shape's key;
# the geodesic rows of one target (70-100 MB at 5k), since consecutive pairs of a run share it.
SPECTRAL_MEMO_SIZE = 2
GEODESIC_MEMO_SIZE = 1


@dataclass(eq=False)
class Shape:
    """A mesh as loaded (`verts`, `faces`) plus its name and where it came from."""

    name: str
    verts: np.ndarray
    faces: np.ndarray
    source: str = ""
    timings: dict = field(default_factory=dict)

    @cached_property
    def key(self) -> str:
        return content_key(self.verts.astype(np.float64), self.faces.astype(np.int64))

    @property
    def n(self) -> int:
        return len(self.verts)

    @cached_property
    def area(self) -> float:
        return float(face_areas(self.verts, self.faces).sum())

    @cached_property
    def verts_unit(self) -> np.ndarray:
        """Centred (vertex mean) and scaled to unit total area: the copy every matcher works on."""
        return (self.verts - self.verts.mean(axis=0)) / np.sqrt(self.area)

    def spectral(self, k: int = MAX_EIGS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First k eigenvalues, M-orthonormal eigenvectors (n, k) and lumped mass (n,) of the unit-area copy."""
        k_store = min(MAX_EIGS, self.n - 2)
        if k > k_store:
            raise ValueError(f"{self.name}: {k} eigenpairs asked, at most {k_store} are available")
        key = self.key + f"-k{k_store}-1thread"  # files from before the one-thread solver may differ: not reused
        arrays, meta = cached("spectral", key,
                              lambda: laplacian_eigen(self.verts_unit, self.faces, k_store, self.source or self.name),
                              expect={"evecs": (self.n, k_store), "mass": (self.n,), "evals": (k_store,)},
                              memo=SPECTRAL_MEMO_SIZE)
        if meta.get("computed_now"):  # spent inside whatever timed window asked first
            self.timings["spectral_now_s"] = meta["seconds"]
        self.timings["spectral_s"] = meta["seconds"]
        return arrays["evals"][:k], arrays["evecs"][:, :k], arrays["mass"]

    def geodesics(self, sources: np.ndarray, solver: str = "heat") -> tuple[np.ndarray, np.ndarray]:
        """Geodesic distances / sqrt(area) from each unique source vertex: (sorted sources, rows (s, n) float32)."""
        if solver not in GEODESIC_SOLVERS:
            raise ValueError(f"unknown geodesic solver {solver!r}; choose from {', '.join(GEODESIC_SOLVERS)}")
        src = np.unique(np.asarray(sources, dtype=np.int64))
        key = self.key + "-" + solver + "-" + content_key(src)
        def compute():
            try:
                rows = geodesic_rows(self.verts, self.faces, src, solver)
            except DataError as exc:
                raise DataError(f"{self.source or self.name}: {exc}") from None
            return {"rows": rows / np.float32(np.sqrt(self.area))}

        arrays, meta = cached("geodesics", key, compute, expect={"rows": (len(src), self.n)}, memo=GEODESIC_MEMO_SIZE)
        self.timings["geodesic_s"] = meta["seconds"]
        return src, arrays["rows"]


def cotan_laplacian(verts: np.ndarray, faces: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """Positive semi-definite cotangent Laplacian and lumped (one third of adjacent areas) mass."""
    import potpourri3d as pp3d

    L = sp.csr_matrix(pp3d.cotan_laplacian(verts, faces, denom_eps=1e-10))
    mass = np.zeros(len(verts))
    np.add.at(mass, faces.ravel(), np.repeat(face_areas(verts, faces) / 3.0, 3))
    return L, mass


def laplacian_eigen(verts: np.ndarray, faces: np.ndarray, k: int, source: str) -> dict:
    """Generalised eigenpairs L phi = lambda M phi by shift-invert, retried with a diagonal shift.

    Always on one BLAS thread: with several, ARPACK's sums round differently, and eigenvectors of close
    eigenvalues (and the sign rule below) come out otherwise, so a cached basis, and every row computed
    from it, would depend on the thread count of the process that happened to compute it first."""
    L, mass = cotan_laplacian(verts, faces)
    if np.any(mass <= 0) or not np.isfinite(L.data).all():
        raise DataError(f"{source}: degenerate mesh (vertices with zero area or non-finite cotangent weights)")
    M = sp.diags(mass)
    v0 = np.ones(len(verts))
    last = None
    for shift in (0.0, 1e-8, 1e-6, 1e-4):
        try:
            with threadpool_limits(limits=1, user_api="blas"):
                evals, evecs = sla.eigsh(L + shift * M, k=k, M=M, sigma=-1e-3, which="LM", v0=v0)
            break
        except Exception as exc:  # ARPACK / factorisation failure on near-singular systems
            last = exc
    else:
        raise DataError(f"{source}: eigen-decomposition failed even with a diagonal shift ({last})")
    order = np.argsort(evals)
    evals, evecs = np.clip(evals[order], 0.0, None), evecs[:, order]
    # A deterministic sign per eigenvector, so cached bases do not depend on ARPACK's start.
    evecs *= np.where(np.sum(evecs * mass[:, None], axis=0) < 0, -1.0, 1.0)
    return {"evals": evals, "evecs": evecs, "mass": mass}


def geodesic_rows(verts: np.ndarray, faces: np.ndarray, sources: np.ndarray, solver: str) -> np.ndarray:
    """Distances (len(sources), n) on the mesh as given, by the heat method, Dijkstra on edges, or exact MMP."""
    out = np.empty((len(sources), len(verts)), dtype=np.float32)
    if solver == "heat":
        import potpourri3d as pp3d

        heat = pp3d.MeshHeatMethodDistanceSolver(verts, faces)
        for i, s in enumerate(sources):
            out[i] = heat.compute_distance(int(s))
    elif solver == "dijkstra":
        from scipy.sparse.csgraph import dijkstra

        G = edge_graph(verts, faces)
        for start in range(0, len(sources), 256):
            out[start:start + 256] = dijkstra(G, indices=sources[start:start + 256])
    else:
        try:
            from pygeodesic.geodesic import PyGeodesicAlgorithmExact
        except ImportError:
            raise RuntimeError("exact geodesics need the optional package pygeodesic: pip install 'snk-bench[exact]'") from None
        algo = PyGeodesicAlgorithmExact(verts, faces.astype(np.int32))
        for i, s in enumerate(sources):
            out[i] = algo.geodesicDistances(np.array([s], dtype=np.int32), None)[0]
    if not np.isfinite(out).all():
        raise DataError("geodesic distances are infinite: the mesh has several connected components")
    return out


def largest_component(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keep the largest connected component and drop unreferenced vertices."""
    n = len(verts)
    labels = component_labels(n, faces)
    used = np.zeros(n, bool)
    used[faces.ravel()] = True
    counts = np.bincount(labels[used], minlength=labels.max() + 1)
    keep = used & (labels == np.argmax(counts))
    faces = faces[keep[faces].all(1)]
    new_index = -np.ones(n, np.int64)
    new_index[keep] = np.arange(keep.sum())
    return verts[keep], new_index[faces]


def decimate(verts: np.ndarray, faces: np.ndarray, target_verts: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadric edge-collapse decimation to about target_verts vertices (kept as is when already smaller)."""
    import fast_simplification

    if len(verts) > 1.05 * target_verts:
        verts, faces = fast_simplification.simplify(verts, faces.astype(np.int32), target_count=2 * target_verts)
        verts, faces = np.asarray(verts, np.float64), np.asarray(faces, np.int64)
    return largest_component(verts, faces)
