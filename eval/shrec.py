"""Rebuild a ~5k-vertex copy of SHREC'19 from the original release, carrying the ground truth over.

The literature's SHREC'19_r is not distributed here, so this writes our own copy in the common layout
(off/, corres/ from the SMPL template matches, gt/<a>_<b>.txt dense truth, pairs.txt). Every table
labels results on it as "rebuilt".
"""

from __future__ import annotations

import hashlib
import json
import sys
from importlib import metadata
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from . import shapes
from .cache import code_key
from .datasets import prepared_root
from .io import DataError, atomic_write_text, check_mesh, read_index_file, read_shrec_mat, write_off
from .shapes import decimate

FOLDER = "SHREC19_r_rebuilt"
PAIR_LIST = "PAIRS_list_SHREC19_connectivity.txt"


def rebuild_shape(src: Path, name: str, dest: Path, target_verts: int) -> dict:
    """Decimate one shape; write its OFF and template truth; return maps between old and new vertices."""
    verts, faces, smpl = read_shrec_mat(src / "mat" / f"{name}.mat", one_component=False)  # largest kept below
    new_v, new_f = decimate(verts, faces, target_verts)
    check_mesh(new_v, new_f, f"{FOLDER}/off/{name}.off (rebuilt from {name}.mat)")
    _, old_of_new = cKDTree(verts).query(new_v)  # the original vertex each new vertex stands for
    _, new_of_old = cKDTree(new_v).query(verts)  # the new vertex nearest each original vertex
    write_off(dest / "off" / f"{name}.off", new_v, new_f)
    atomic_write_text(dest / "corres" / f"{name}.vts", "\n".join(str(i + 1) for i in new_of_old[smpl]) + "\n")
    return {"name": name, "n_original": len(verts), "n_rebuilt": len(new_v), "faces_rebuilt": len(new_f),
            "old_of_new": old_of_new.astype(np.int64), "new_of_old": new_of_old.astype(np.int64)}


def build_key(src: Path, target_verts: int) -> str:
    """What a rebuilt copy depends on: the release's files (names and content), the target size, the
    code that rebuilds it and the decimation package's version."""
    h = hashlib.sha1()
    for f in sorted([*(src / "mat").glob("*.mat"), *(src / "gt").glob("*.txt"), src / PAIR_LIST]):
        h.update(f.relative_to(src).as_posix().encode() + b"\0" + f.read_bytes())
    try:
        simplifier = metadata.version("fast-simplification")
    except metadata.PackageNotFoundError:
        simplifier = "none"
    h.update(f"{target_verts}-{code_key(sys.modules[__name__], shapes)}-{simplifier}".encode())
    return h.hexdigest()[:20]


def is_up_to_date(dest: Path, key: str) -> bool:
    """Whether `dest` holds a complete copy built under `key` (its manifest is written last)."""
    try:
        manifest = json.loads((dest / "manifest.json").read_text())
    except (OSError, ValueError):
        return False
    return (manifest.get("key") == key and (dest / "pairs.txt").is_file()
            and all((dest / "off" / f"{name}.off").is_file() for name in manifest.get("shapes", {})))


def prepare_shrec19(root: Path, dest: Path | None = None, target_verts: int = 5000, jobs: int = 1,
                    progress: bool = True, force: bool = False) -> Path:
    """Write the rebuilt copy to `dest` and return it; a copy already built from the same release,
    size and code is kept as it is unless `force` (a run reading it is not disturbed)."""
    from joblib import Parallel, delayed
    from tqdm.auto import tqdm

    src = root / "SHREC19_original"
    if not (src / "mat").is_dir():
        raise DataError(f"{src}/mat: the original SHREC'19 release is not there")
    dest = dest or prepared_root() / FOLDER
    key = build_key(src, target_verts)
    if not force and is_up_to_date(dest, key):
        return dest
    names = sorted((p.stem for p in (src / "mat").glob("*.mat")), key=lambda s: (len(s), s))
    shapes = {}
    tasks = (delayed(rebuild_shape)(src, n, dest, target_verts) for n in names)
    with tqdm(total=len(names), desc="SHREC'19: decimating shapes", unit="shape", disable=not progress) as bar:
        for info in Parallel(n_jobs=jobs, return_as="generator_unordered")(tasks):
            shapes[info["name"]] = info
            bar.update()
    listed = [tuple(x.strip() for x in line.split(",")) for line in (src / PAIR_LIST).read_text().split() if line.strip()]
    written = 0
    for a, b in tqdm(listed, desc="SHREC'19: carrying ground truth", unit="pair", disable=not progress):
        gt_file = src / "gt" / f"{a}_{b}.txt"
        if a not in shapes or b not in shapes or not gt_file.is_file():
            continue
        sa, sb = shapes[a], shapes[b]
        gt_ab = read_index_file(gt_file, sb["n_original"], expected_len=sa["n_original"])
        new_gt = sb["new_of_old"][gt_ab[sa["old_of_new"]]]
        atomic_write_text(dest / "gt" / f"{a}_{b}.txt", "\n".join(str(i + 1) for i in new_gt) + "\n")
        written += 1
    atomic_write_text(dest / "pairs.txt", "\n".join(f"{a},{b}" for a, b in listed) + "\n")
    manifest = {"source": str(src), "key": key, "target_verts": target_verts, "method": "quadric decimation (fast-simplification), "
                "largest component kept; truth carried by nearest vertices", "pairs_with_truth": written,
                "shapes": {n: {k: v for k, v in s.items() if k in ("n_original", "n_rebuilt", "faces_rebuilt")}
                           for n, s in sorted(shapes.items(), key=lambda kv: (len(kv[0]), kv[0]))}}
    atomic_write_text(dest / "manifest.json", json.dumps(manifest, indent=1))
    atomic_write_text(dest / "README.txt", "SHREC'19, REBUILT by `snk-bench prepare shrec19` from the original release "
                      "(not the SHREC'19_r copy of the literature). See manifest.json.\n")
    return dest
