"""From a protocol entry to shapes, pairs and ground truth on disk (or generated, for the synthetic set).

Direction convention everywhere: in a pair, shape 1 is the target (errors are measured on it) and shape 2
the source; a matcher returns `p2p_21[j]`, the vertex of shape 1 matched to vertex j of shape 2.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from protocols import get_protocol

from .cache import cache_root
from .io import DataError, read_index_file, read_mesh, read_shrec_mat
from .shapes import Shape

MESH_EXTS = (".off", ".obj", ".ply")


@dataclass(frozen=True)
class Pair:
    """One evaluation pair, named as the protocol lists it (`a`, `b`), with the roles resolved."""

    dataset: str
    a: str
    b: str
    shape1: str  # target: errors are measured on it
    shape2: str  # source: the map goes from it

    @property
    def id(self) -> str:
        return f"{self.a}__{self.b}"


def data_root(explicit: str | os.PathLike | None = None) -> Path | None:
    """The benchmark data root: the `--data-root` flag, else SNK_BENCH_DATA, else none."""
    value = explicit or os.environ.get("SNK_BENCH_DATA")
    return Path(value).expanduser() if value else None


def prepared_root() -> Path:
    """Where `snk-bench prepare` writes rebuilt datasets when the data root is not writable."""
    return Path(os.environ.get("SNK_BENCH_PREPARED", cache_root() / "prepared"))


def dataset_dir(entry: dict, root: Path | None) -> Path:
    if entry["layout"] == "synthetic":
        return Path("<built-in>")
    candidates = ([root / entry["folder"]] if root else []) + [prepared_root() / entry["folder"]]
    for c in candidates:
        if c.is_dir():
            return c
    how = f" (build it with `{entry['prepared_by']}`)" if "prepared_by" in entry else ""
    where = f"under the data root {root}" if root else "(no data root: pass --data-root or set SNK_BENCH_DATA)"
    raise DataError(f"{entry['name']}: dataset folder {entry['folder']!r} not found {where}{how}")


def shape_names(entry: dict, root: Path | None) -> list[str]:
    """Every shape the dataset folder holds, sorted."""
    if entry["layout"] == "synthetic":
        from .synthetic import SHAPE_NAMES

        return list(SHAPE_NAMES)
    d = dataset_dir(entry, root)
    if entry["layout"] == "shrec_mat":
        names = [p.stem for p in (d / "mat").glob("*.mat")]
        return sorted(names, key=lambda s: (len(s), s))
    return sorted(p.stem for p in (d / "off").iterdir() if p.suffix.lower() in MESH_EXTS)


def split_shapes(entry: dict, root: Path | None, split: str = "test") -> list[str]:
    names = shape_names(entry, root)
    rule = entry["split"].get(split)
    if rule is None:
        raise DataError(f"{entry['name']}: the protocol has no {split!r} split")
    if rule.get("all"):
        return names
    if "first" in rule:
        return [n for n in names if rule["first"] <= n <= rule["last"]]
    if "last_n" in rule:
        return names[-rule["last_n"]:]
    if "before" in rule:
        return [n for n in names if n < rule["before"]]
    if "file" in rule:
        path = dataset_dir(entry, root) / rule["file"]
        if not path.is_file():
            raise DataError(f"{path}: split file not found")
        listed = [line.strip() for line in path.read_text().splitlines() if line.strip()]
        missing = sorted(set(listed) - set(names))
        if missing:
            raise DataError(f"{path}: names shapes that are not in the dataset: {', '.join(missing[:5])}")
        return sorted(listed)
    raise DataError(f"{entry['file']}: unknown split rule {rule}")


def read_pair_list(entry: dict, root: Path | None) -> list[tuple[str, str]]:
    path = dataset_dir(entry, root) / entry["pairs"]["file"]
    if not path.is_file():
        raise DataError(f"{path}: pair list not found")
    out = []
    for i, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        parts = [p.strip() for p in line.replace(" ", ",").split(",") if p.strip()]
        if len(parts) != 2:
            raise DataError(f"{path}, line {i}: expected 'a,b', got {line!r}")
        out.append((parts[0], parts[1]))
    return out


def all_pairs(entry: dict, root: Path | None, split: str = "test") -> tuple[list[Pair], list[str]]:
    """The protocol's evaluable pairs and a list of notes about listed pairs that cannot be evaluated."""
    name, kind = entry["name"], entry["pairs"]["kind"]
    shapes = split_shapes(entry, root, split)
    notes: list[str] = []
    if kind == "unordered":
        pairs = [Pair(name, a, b, a, b) for i, a in enumerate(shapes) for b in shapes[i + 1:]]
    elif kind == "ordered":
        pairs = [Pair(name, a, b, a, b) for a in shapes for b in shapes if a != b]
    elif kind == "list":
        have, exclude = set(shapes), set(entry["pairs"].get("exclude", []))
        listed = read_pair_list(entry, root)
        pairs = [Pair(name, a, b, b, a) for a, b in listed if a in have and b in have and not {a, b} & exclude]
        skipped = len(listed) - len(pairs)
        if skipped:
            notes.append(f"{skipped} of {len(listed)} listed pairs skipped (shape missing or excluded: "
                         f"{', '.join(sorted(exclude | ({s for p in listed for s in p} - have), key=lambda s: (len(s), s)))})")
    else:
        raise DataError(f"{entry['file']}: unknown pair kind {kind!r}")
    return pairs, notes


def spread_sample(pairs: list, n: int) -> list:
    """n pairs spread evenly over the protocol's list: deterministic, and covering all of it."""
    if n >= len(pairs):
        return list(pairs)
    idx = np.unique(np.round(np.linspace(0, len(pairs) - 1, n)).astype(int))
    return [pairs[i] for i in idx]


@lru_cache(maxsize=64)
def _load_shape(entry_name: str, root: Path | None, name: str) -> tuple[Shape, dict]:
    entry = get_protocol(entry_name)
    layout = entry["layout"]
    extra: dict = {}
    if layout == "synthetic":
        from .synthetic import make_shape

        verts, faces, vts = make_shape(name)
        return Shape(name, verts, faces, source=f"synthetic:{name}"), {"vts": vts}
    d = dataset_dir(entry, root)
    if layout == "shrec_mat":
        path = d / "mat" / f"{name}.mat"
        verts, faces, smpl = read_shrec_mat(path)
        return Shape(name, verts, faces, source=str(path)), {"template": smpl}
    path = next((d / "off" / f"{name}{ext}" for ext in MESH_EXTS if (d / "off" / f"{name}{ext}").is_file()),
                d / "off" / f"{name}.off")
    verts, faces = read_mesh(path)
    gt = entry["ground_truth"]
    if gt["kind"] in ("vts", "dense"):
        vts_path = d / "corres" / f"{name}.vts"
        if vts_path.is_file() or gt["kind"] == "vts":
            extra["vts"] = read_index_file(vts_path, len(verts))
        if gt.get("sym"):
            extra["sym"] = read_index_file(d / "corres" / f"{name}.sym.vts", len(verts), len(extra["vts"]))
    return Shape(name, verts, faces, source=str(path)), extra


def load_shape(entry: dict, root: Path | None, name: str) -> Shape:
    return _load_shape(entry["name"], root, name)[0]


def shape_truth(entry: dict, root: Path | None, name: str) -> dict:
    return _load_shape(entry["name"], root, name)[1]


def pair_truth(entry: dict, root: Path | None, pair: Pair) -> dict:
    """Ground truth of a pair as index arrays: `idx1[t]` on shape 1 corresponds to `idx2[t]` on shape 2.

    `sym1`, where the dataset has flipped truth, replaces `idx1` for the flip-aware error.
    """
    kind = entry["ground_truth"]["kind"]
    t1, t2 = shape_truth(entry, root, pair.shape1), shape_truth(entry, root, pair.shape2)
    if kind == "vts":
        if len(t1["vts"]) != len(t2["vts"]):
            raise DataError(f"{entry['name']}: {pair.shape1}.vts has {len(t1['vts'])} lines but "
                            f"{pair.shape2}.vts has {len(t2['vts'])}; all .vts files of a dataset share one template")
        out = {"idx1": t1["vts"], "idx2": t2["vts"]}
        if "sym" in t1:
            out["sym1"] = t1["sym"]
        return out
    if kind == "template":
        step = entry["ground_truth"].get("template_step", 1)
        return {"idx1": t1["template"][::step], "idx2": t2["template"][::step]}
    if kind == "dense":
        s1, s2 = load_shape(entry, root, pair.shape1), load_shape(entry, root, pair.shape2)
        path = dataset_dir(entry, root) / entry["ground_truth"]["dir"] / f"{pair.a}_{pair.b}.txt"
        gt_21 = read_index_file(path, s1.n, expected_len=s2.n)
        return {"idx1": gt_21, "idx2": np.arange(s2.n)}
    raise DataError(f"{entry['file']}: unknown ground-truth kind {kind!r}")


def eval_sources(entry: dict, root: Path | None, name: str) -> np.ndarray:
    """Vertices of a target shape that any pair's error needs geodesics from (one cache file per shape)."""
    kind = entry["ground_truth"]["kind"]
    t = shape_truth(entry, root, name)
    if kind == "vts":
        return np.unique(np.concatenate([t["vts"], t.get("sym", t["vts"])]))
    if kind == "template":
        return np.unique(t["template"][::entry["ground_truth"].get("template_step", 1)])
    return np.arange(load_shape(entry, root, name).n)
