"""Reading meshes and ground truth from disk, with errors that name the file and the problem."""

from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path

import numpy as np

from snk.geometry import face_areas, face_edges


class DataError(ValueError):
    """Bad or missing input data; the message names the file and what is wrong with it."""


def check_mesh(verts: np.ndarray, faces: np.ndarray, source: str, one_component: bool = True) -> None:
    """Reject meshes no matcher or metric can use; `source` names the file in the message."""
    if verts.ndim != 2 or verts.shape[1] != 3 or len(verts) < 4:
        raise DataError(f"{source}: expected at least 4 vertices with 3 coordinates, got array of shape {verts.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) < 2:
        raise DataError(f"{source}: expected a triangle mesh with at least 2 faces, got faces of shape {faces.shape}")
    bad = ~np.isfinite(verts).all(axis=1)
    if bad.any():
        raise DataError(f"{source}: {int(bad.sum())} vertices have NaN or infinite coordinates (first: vertex {int(np.argmax(bad))})")
    if faces.min() < 0 or faces.max() >= len(verts):
        raise DataError(f"{source}: face indices must lie in [0, {len(verts) - 1}], found {int(faces.min())}..{int(faces.max())}")
    unused = np.setdiff1d(np.arange(len(verts)), faces.ravel())
    if len(unused):
        raise DataError(f"{source}: {len(unused)} vertices belong to no face (first: vertex {int(unused[0])}); "
                        "remove them and their ground-truth entries before use")
    n_comp, share = components(len(verts), faces) if one_component else (1, 1.0)
    if n_comp > 1:
        raise DataError(f"{source}: the mesh has {n_comp} connected components (the largest holds {share:.1%} of the "
                        "vertices); geodesic errors need one connected surface, so keep the largest component "
                        "and remap its ground truth")
    if not face_areas(verts, faces).sum() > 0:
        raise DataError(f"{source}: the mesh has zero total area")


def component_labels(n: int, faces: np.ndarray) -> np.ndarray:
    """Edge-connected component of each vertex (an unreferenced vertex is a component of its own)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    e = face_edges(faces)
    G = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    return connected_components(G, directed=False)[1]


def components(n: int, faces: np.ndarray) -> tuple[int, float]:
    """Number of edge-connected components and the share of vertices in the largest."""
    counts = np.bincount(component_labels(n, faces))
    return len(counts), counts.max() / n


def read_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) float64 and faces (m, 3) int64 from an OFF, OBJ or PLY file, vertex order kept."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: mesh file not found")
    try:
        mesh = trimesh.load(path, process=False, force="mesh")
        verts = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64)
    except DataError:
        raise
    except Exception as exc:  # trimesh raises many kinds; the user needs the file name
        raise DataError(f"{path}: cannot read mesh ({type(exc).__name__}: {exc})") from None
    if faces.size == 0:
        raise DataError(f"{path}: cannot read mesh (no faces found; is the file truncated?)")
    check_mesh(verts, faces.reshape(-1, 3), str(path))
    return verts, faces


def read_index_file(path: str | Path, n_verts: int, expected_len: int | None = None) -> np.ndarray:
    """0-based indices from a file of 1-based vertex indices, one per line (`.vts`, SHREC gt)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: ground-truth file not found")
    try:
        with warnings.catch_warnings():  # an empty file is reported below, as a DataError naming it
            warnings.filterwarnings("ignore", message="loadtxt: input contained no data")
            raw = np.loadtxt(path, dtype=np.float64, ndmin=1)
    except Exception as exc:
        raise DataError(f"{path}: cannot read ground truth ({exc})") from None
    if raw.ndim != 1 or raw.size == 0:
        raise DataError(f"{path}: expected one vertex index per line, got an array of shape {raw.shape}")
    if not np.all(np.isfinite(raw)) or np.any(raw != np.round(raw)):
        raise DataError(f"{path}: entries must be whole vertex indices")
    idx = raw.astype(np.int64) - 1
    if expected_len is not None and len(idx) != expected_len:
        raise DataError(f"{path}: has {len(idx)} lines, expected {expected_len}")
    if idx.min() < 0 or idx.max() >= n_verts:
        raise DataError(f"{path}: indices must lie in 1..{n_verts} (the mesh has {n_verts} vertices), "
                        f"found {idx.min() + 1}..{idx.max() + 1}")
    return idx


def read_shrec_mat(path: str | Path, one_component: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices, 0-based faces and the 0-based SMPL template matches from a SHREC'19 `.mat` file."""
    import scipy.io

    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: SHREC'19 shape file not found")
    try:
        mat = scipy.io.loadmat(path)
        shape = mat["Shape_df"]
        verts = np.asarray(shape["VERT"][0, 0], dtype=np.float64)
        faces = np.asarray(shape["TRIV"][0, 0], dtype=np.int64) - 1
        smpl = np.asarray(mat["smpl_matches"], dtype=np.int64).ravel() - 1
    except Exception as exc:
        raise DataError(f"{path}: cannot read SHREC'19 shape ({type(exc).__name__}: {exc})") from None
    check_mesh(verts, faces, str(path), one_component)
    if smpl.min() < 0 or smpl.max() >= len(verts):
        raise DataError(f"{path}: smpl_matches must lie in 1..{len(verts)}")
    return verts, faces, smpl


def write_off(path: str | Path, verts: np.ndarray, faces: np.ndarray) -> None:
    lines = [f"OFF\n{len(verts)} {len(faces)} 0\n"]
    lines += [f"{x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in verts]
    lines += [f"3 {a} {b} {c}\n" for a, b, c in faces]
    atomic_write_text(path, "".join(lines))


def atomic_write(path: str | Path, write, mode: str = "w") -> None:
    """Write through a temporary file and rename, so a reader never sees half a file.

    `write(fh)` fills the open temporary file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write(path, lambda fh: fh.write(text))


def atomic_save_npz(path: str | Path, **arrays) -> None:
    atomic_write(path, lambda fh: np.savez(fh, **arrays), mode="wb")
