"""The result store: one JSON row and one array file per pair, under <out>/<dataset>/<method>/<run key>/.

Every file is written atomically (temporary file + rename), so an interrupted or concurrent run never
leaves a half-written row that a later read would take as valid.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .io import atomic_save_npz, atomic_write_text


def results_root(explicit: str | os.PathLike | None = None) -> Path:
    return Path(explicit or os.environ.get("SNK_BENCH_RESULTS", "snk-results")).expanduser()


def run_key(spec: dict) -> str:
    """Hash of everything that defines a run's numbers (method, full config, protocol, geodesic solver)."""
    return hashlib.sha1(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()[:10]


def run_dir(out: Path, spec: dict) -> Path:
    return out / spec["dataset"] / spec["method"] / run_key(spec)


def write_spec(rdir: Path, spec: dict) -> None:
    path = rdir / "run.json"
    if not path.is_file():
        atomic_write_text(path, json.dumps(spec, indent=1, sort_keys=True, default=str))


def row_path(rdir: Path, pair_id: str) -> Path:
    return rdir / "pairs" / f"{pair_id}.json"


def read_row(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def finished_pairs(rdir: Path, retry_failed: bool = False) -> set[str]:
    done = set()
    for p in (rdir / "pairs").glob("*.json"):
        row = read_row(p)
        if row and (row.get("status") == "ok" or (row.get("status") == "failed" and not retry_failed)):
            done.add(p.stem)
    return done


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def claim(rdir: Path, pair_id: str) -> bool:
    """Take a pair for this process, so that concurrent runs on one results folder compute it once.

    A claim left by a process that died on this host (a killed run) is stale and is taken over, and the
    half-written files such a run left of the pair (eval.io's temporary files) are removed.
    """
    path = rdir / "pairs" / f"{pair_id}.claim"
    path.parent.mkdir(parents=True, exist_ok=True)
    me = {"host": socket.gethostname(), "pid": os.getpid(), "time": time.time()}
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            owner = read_row(path) or {}
            if owner.get("host") != me["host"] or _alive(int(owner.get("pid", -1))):
                return False
            try:  # stale: move it aside atomically, so one process alone takes over
                os.rename(path, path.with_suffix(f".stale-{me['pid']}"))
                os.unlink(path.with_suffix(f".stale-{me['pid']}"))
            except FileNotFoundError:
                return False
            continue
        with os.fdopen(fd, "w") as fh:
            json.dump(me, fh)
        for tmp in path.parent.glob(f".{pair_id}.*.tmp"):  # a write of this pair cut short by a killed run
            tmp.unlink(missing_ok=True)
        return True
    return False


def release(rdir: Path, pair_id: str) -> None:
    try:
        os.unlink(rdir / "pairs" / f"{pair_id}.claim")
    except FileNotFoundError:
        pass


def write_pair(rdir: Path, row: dict, arrays: dict[str, np.ndarray]) -> None:
    """Arrays first, then the row: a row on disk always has its arrays beside it."""
    pid = row["pair_id"]
    if arrays:
        atomic_save_npz(rdir / "pairs" / f"{pid}.npz", **arrays)
    atomic_write_text(row_path(rdir, pid), json.dumps(row, indent=1, sort_keys=True, default=_json_default))


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def load_arrays(rdir: Path, pair_id: str) -> dict[str, np.ndarray]:
    with np.load(rdir / "pairs" / f"{pair_id}.npz") as z:
        return {k: z[k] for k in z.files}


def iter_runs(out: Path):
    """(run directory, spec) for every stored run under `out`."""
    for spec_path in sorted(out.glob("*/*/*/run.json")):
        spec = read_row(spec_path)
        if spec:
            yield spec_path.parent, spec


def load_rows(rdir: Path) -> list[dict]:
    rows = [read_row(p) for p in sorted((rdir / "pairs").glob("*.json"))]
    return [r for r in rows if r]


@dataclass
class StoredRun:
    """One stored run as read back: its folder, its specification and the rows of its pairs."""

    rdir: Path
    spec: dict
    rows: list[dict]
    pairs_total: int | None = None  # the protocol's pair count, as a shipped folder records it
    shipped: bool = False  # read from a shipped folder (eval.export): rows without per-point arrays
    pooled: dict | None = None  # a shipped run's median and curves over its exported pairs

    @property
    def ok(self) -> list[dict]:
        """The rows of the pairs that finished."""
        return [r for r in self.rows if r.get("status") == "ok"]

    def only(self, pair_ids) -> StoredRun:
        """The same run with only the rows of `pair_ids`."""
        ids = set(pair_ids)
        return dataclasses.replace(self, rows=[r for r in self.rows if r["pair_id"] in ids])

    def errors(self, row: dict) -> np.ndarray:
        """The per-point errors of a finished pair (float64, as every summary computes with them)."""
        if self.shipped:
            raise ValueError(f"{self.rdir}: a shipped run holds no per-point errors (pair {row['pair_id']})")
        return load_arrays(self.rdir, row["pair_id"])["errors"].astype(np.float64)


def read_run(rdir: Path, spec: dict | None = None) -> StoredRun:
    """The run stored in `rdir` (its spec read from run.json unless given)."""
    return StoredRun(rdir, spec if spec is not None else read_row(rdir / "run.json") or {}, load_rows(rdir))


def read_runs(out: Path) -> list[StoredRun]:
    """Every run stored under the results folder `out`, in path order: what every report reads. A
    shipped folder (eval.export: runs.jsonl, pairs.csv.gz) is read as one."""
    from .export import is_shipped, read_shipped

    if is_shipped(out):
        return [StoredRun(Path(out) / path, spec, rows, total, shipped=True, pooled=pooled)
                for path, spec, total, rows, pooled in read_shipped(out)]
    return [read_run(rdir, spec) for rdir, spec in iter_runs(out)]
