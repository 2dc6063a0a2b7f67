"""On-disk cache of per-shape computations, keyed by mesh content; corrupt or stale files are recomputed."""

from __future__ import annotations

import hashlib
import json
import os
import time
import warnings
from collections import OrderedDict
from pathlib import Path
from typing import Callable

import numpy as np

from .io import atomic_save_npz

# Bump when a cached computation changes meaning, so old files are ignored rather than reused.
CACHE_VERSION = 1


def cache_root() -> Path:
    return Path(os.environ.get("SNK_BENCH_CACHE", Path.home() / ".cache" / "snk-bench"))


def content_key(*arrays: np.ndarray, extra: str = "") -> str:
    h = hashlib.sha1()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    h.update(extra.encode())
    return h.hexdigest()[:20]


def code_key(*modules) -> str:
    """A key of the source files of these modules: results they compute, stored under it, are not
    reused once their code has changed."""
    h = hashlib.sha1()
    for m in modules:
        h.update(Path(m.__file__).read_bytes())
    return h.hexdigest()[:12]


# Results of `cached(..., memo=N)` held in this process, per kind: the last N, read-only.
_MEMO: dict[str, OrderedDict] = {}


def clear_memo() -> None:
    """Forget what this process holds in memory (as a new process would); the files stay."""
    _MEMO.clear()


def cached(kind: str, key: str, compute: Callable[[], dict], expect: dict | None = None,
           memo: int = 0) -> tuple[dict, dict]:
    """Arrays for (kind, key), computed once and stored; returns (arrays, meta).

    `meta` holds the seconds the computation took when it ran, so a cache hit can still report the
    true preprocessing cost, and `computed_now` when it ran in this call. `expect` maps array names to
    shapes that a valid file must have. With `memo`, the last `memo` results of this kind stay in the
    process as read-only arrays, so that consecutive pairs sharing a shape read its file once; the
    oldest is dropped before a new one is read, so at most `memo` are held at any time.
    """
    if not memo:
        return _cached(kind, key, compute, expect)
    loaded = []

    def load():
        arrays, meta = _cached(kind, key, compute, expect)
        for a in arrays.values():
            a.flags.writeable = False
        loaded.append(meta)  # this call's meta, with `computed_now` if it computed
        return arrays, {k: v for k, v in meta.items() if k != "computed_now"}

    arrays, meta = held(_MEMO.setdefault(kind, OrderedDict()), (str(cache_root()), key), memo, load)
    return arrays, (loaded[0] if loaded else meta)


def held(table: OrderedDict, key, size: int, make: Callable[[], object]):
    """table[key], made by `make` on first use; once `size` entries are held, the least recently used
    is dropped before a new one is made, so at most `size` are held at any time."""
    if key in table:
        table.move_to_end(key)
        return table[key]
    while len(table) >= size:
        table.popitem(last=False)
    table[key] = value = make()
    return value


def _cached(kind: str, key: str, compute: Callable[[], dict], expect: dict | None) -> tuple[dict, dict]:
    path = cache_root() / kind / f"{key}.npz"
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files if k != "__meta__"}
                meta = json.loads(str(z["__meta__"]))
            if meta.get("version") != CACHE_VERSION or meta.get("key") != key:
                raise ValueError("stale cache version")
            for name, shape in (expect or {}).items():
                if arrays[name].shape != tuple(shape):
                    raise ValueError(f"{name} has shape {arrays[name].shape}, expected {tuple(shape)}")
            if any(a.dtype.kind == "f" and not np.isfinite(a).all() for a in arrays.values()):
                raise ValueError("non-finite values")
            return arrays, meta
        except Exception as exc:
            warnings.warn(f"cache file {path} is unusable ({exc}); recomputing")
    t0 = time.perf_counter()
    arrays = compute()
    meta = {"version": CACHE_VERSION, "key": key, "seconds": time.perf_counter() - t0}
    atomic_save_npz(path, __meta__=np.array(json.dumps(meta)), **arrays)
    return arrays, {**meta, "computed_now": True}  # not stored: says the seconds were spent in this call
