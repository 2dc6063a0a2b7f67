"""Scoring maps made elsewhere: one point map a pair, read from a folder, scored exactly as a run scores
its matcher's map, stored as rows that every report reads like any other method's (marked imported).

A map file is `DIR/<pair id>.txt` (one integer a line) or `DIR/<pair id>.npy` (a 1-d integer array),
the pair id as the harness names it (`tr_reg_080__tr_reg_081`; `snk-bench datasets` and the rows show
them), holding for every source vertex the target vertex it maps to (`p2p_21`), 0-based unless
`one_based`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .io import DataError

MAP_SUFFIXES = (".npy", ".txt")


def map_file(maps_dir: Path, pair_id: str) -> Path:
    """The map file of a pair; a clear error naming what was looked for when there is none, or two."""
    found = [maps_dir / f"{pair_id}{ext}" for ext in MAP_SUFFIXES if (maps_dir / f"{pair_id}{ext}").is_file()]
    if not found:
        raise DataError(f"{maps_dir / pair_id}.txt (or .npy): no map for pair {pair_id}")
    if len(found) > 1:
        raise DataError(f"{found[0]} and {found[1]}: two maps for pair {pair_id}; keep one")
    return found[0]


def read_map(path: Path, n_target: int, n_source: int, one_based: bool = False) -> np.ndarray:
    """A point map p2p_21 from a file, checked: integers, one per source vertex, each a target vertex."""
    path = Path(path)
    try:
        if path.suffix == ".npy":
            values = np.load(path, allow_pickle=False)
        else:
            values = np.loadtxt(path, dtype=np.float64, ndmin=1)
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: unreadable point map ({exc})") from None
    values = np.asarray(values)
    if values.ndim == 2 and 1 in values.shape:
        values = values.ravel()
    if values.ndim != 1:
        raise DataError(f"{path}: a point map is one index per source vertex, got an array of shape {values.shape}")
    if values.dtype.kind == "f":
        if not np.isfinite(values).all():
            raise DataError(f"{path}: the map holds NaN or infinite entries")
        if not np.all(values == np.round(values)):
            raise DataError(f"{path}: the map holds non-integer entries (vertex indices expected)")
    elif values.dtype.kind not in "iu":
        raise DataError(f"{path}: the map holds {values.dtype} entries (vertex indices expected)")
    p2p = values.astype(np.int64) - (1 if one_based else 0)
    if len(p2p) != n_source:
        hint = (f"; it has one entry per target vertex: is it the map in the other direction (target -> source)?"
                if len(p2p) == n_target else "")
        raise DataError(f"{path}: {len(p2p)} entries, expected one per source vertex ({n_source}){hint}")
    if p2p.min() < 0 or p2p.max() >= n_target:
        bad = int(p2p.min() if p2p.min() < 0 else p2p.max())
        base = "1-based" if one_based else "0-based"
        hint = " (a 1-based file? pass --one-based)" if not one_based and p2p.max() == n_target else ""
        hint = hint or (" (a 0-based file? drop --one-based)" if one_based and p2p.min() == -1 else "")
        raise DataError(f"{path}: index {bad + (1 if one_based else 0)} is out of range for a target of {n_target} "
                        f"vertices ({base}){hint}")
    return p2p
