"""Scoring maps made elsewhere: one point map a pair, read from a folder, scored exactly as a run scores
its matcher's map (the `imported` matcher runs through the same pair evaluation), stored as rows that
every report reads like any other method's, marked imported.

A map file is `DIR/<pair id>.txt` (one integer a line) or `DIR/<pair id>.npy` (a 1-d integer array),
the pair id as the harness names it (`tr_reg_080__tr_reg_081`; `snk-bench datasets` and the rows show
them), holding for every source vertex the target vertex it maps to (`p2p_21`), 0-based unless
`one_based`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import datasets as ds
from .io import DataError
from .matchers import register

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
        hint = ("; it has one entry per target vertex: is it the map in the other direction (target -> source)?"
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


IMPORTED_DEFAULTS = {"maps": "", "name": "", "one_based": False}


@register("imported", IMPORTED_DEFAULTS, "maps made elsewhere, read from a folder (snk-bench score)", kind="imported")
def match_imported(shape1, shape2, cfg: dict, ctx=None) -> dict:
    """The stored map of the pair at hand, read from `cfg["maps"]`; the harness scores it as any other."""
    if not cfg["maps"] or ctx is None or ctx.pair_id is None:
        raise DataError("method 'imported' reads maps from a folder: use `snk-bench score --maps DIR --name LABEL`")
    path = map_file(Path(cfg["maps"]), ctx.pair_id)
    return {"p2p_21": read_map(path, shape1.n, shape2.n, bool(cfg["one_based"])), "info": {"map_file": path.name}}


def check_maps(plan, maps_dir: Path, one_based: bool, skip_missing: bool = False) -> tuple[list, list[str]]:
    """(the pairs to score, problems): every map of the plan's pairs is read and checked before anything is
    stored, so that a bad folder is one clear list of errors, each naming its file. Files that name no
    pair of the selection are reported too (a pair named in the other order gets a hint)."""
    problems, keep = [], []
    shapes: dict[str, int] = {}

    def n_vertices(name):
        if name not in shapes:
            shapes[name] = ds.load_shape(plan.entry, plan.root, name).n
        return shapes[name]

    for pair in plan.pairs:
        try:
            path = map_file(maps_dir, pair.id)
        except DataError as exc:
            if not skip_missing:
                problems.append(str(exc))
            continue
        try:
            read_map(path, n_vertices(pair.shape1), n_vertices(pair.shape2), one_based)
            keep.append(pair)
        except DataError as exc:
            problems.append(str(exc))
    known = {p.id for p in plan.pairs}
    reversed_pairs = {f"{p.b}__{p.a}": p for p in plan.pairs}
    for path in sorted(maps_dir.iterdir()) if maps_dir.is_dir() else []:
        if path.suffix not in MAP_SUFFIXES or path.stem in known:
            continue
        p = reversed_pairs.get(path.stem)
        hint = (f": the harness names this pair {p.id}; rename the file, and check that the map gives a vertex "
                f"of the target {p.shape1} for every vertex of the source {p.shape2}" if p
                else ": it names no pair of this selection (the ids: snk-bench pairs)")
        problems.append(f"{path}{hint}")
    return keep, problems
