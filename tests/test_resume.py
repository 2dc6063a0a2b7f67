"""A run killed with SIGKILL mid-way and rerun completes with nothing lost, nothing computed twice,
and the same table as an uninterrupted run; a corrupt cache file is recomputed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

CMD = [sys.executable, "-m", "eval.cli", "run", "-d", "synthetic", "-m", "wks", "--no-plot", "--json"]
ROOT = Path(__file__).resolve().parents[1]


def run(out: Path, env: dict) -> dict:
    res = subprocess.run(CMD + ["--results", str(out)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_sigkill_then_rerun_loses_nothing(tmp_path):
    env = {**os.environ, "SNK_BENCH_QUIET": "1"}
    out = tmp_path / "killed"
    proc = subprocess.Popen(CMD + ["--results", str(out)], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 300
    rows = []
    while time.time() < deadline and len(rows) < 4:
        rows = list(out.glob("synthetic/wks/*/pairs/*.json"))
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = {p.name: p.stat().st_mtime_ns for p in out.glob("synthetic/wks/*/pairs/*.json")}
    assert 4 <= len(before) < 15, "the run should have been killed part-way"
    resumed = run(out, env)
    after = {p.name: p.stat().st_mtime_ns for p in out.glob("synthetic/wks/*/pairs/*.json")}
    assert len(after) == 15 and resumed["pairs_ok"] == 15
    assert all(after[name] == stamp for name, stamp in before.items())  # nothing finished was redone
    assert not list(out.glob("synthetic/wks/*/pairs/*.claim")) and not list(out.glob("**/*.tmp"))
    for p in out.glob("synthetic/wks/*/pairs/*.npz"):
        with np.load(p) as z:
            assert len(z["errors"]) > 0
    fresh = run(tmp_path / "fresh", env)
    for key in ("mean_error_x100", "median_error_x100", "auc", "pairs_ok"):
        assert resumed[key] == fresh[key], key


def test_corrupt_cache_is_recomputed(tmp_path, monkeypatch):
    from eval import cache
    from eval.cache import cache_root
    from eval.shapes import Shape
    from eval.synthetic import make_shape

    monkeypatch.setenv("SNK_BENCH_CACHE", str(tmp_path / "cache"))
    shape = Shape("blob_00", *make_shape("blob_00")[:2])
    ev, phi, mass = shape.spectral(50)
    files = list((cache_root() / "spectral").glob("*.npz"))
    assert len(files) == 1
    files[0].write_bytes(files[0].read_bytes()[:1000])  # truncated, as by a crash or a full disk
    import pytest

    cache.clear_memo()  # a new process: nothing held in memory, the file is read again
    with pytest.warns(UserWarning, match="unusable"):
        ev2, phi2, _ = Shape("blob_00", *make_shape("blob_00")[:2]).spectral(50)
    np.testing.assert_allclose(ev, ev2)
    src, rows = shape.geodesics(np.arange(10))
    geo = next((cache_root() / "geodesics").glob("*.npz"))
    with np.load(geo) as z:
        arrays = dict(z)
    arrays["rows"] = arrays["rows"][:5]  # stale: wrong shape for its key
    np.savez(geo, **arrays)
    cache.clear_memo()
    with pytest.warns(UserWarning, match="unusable"):
        _, rows2 = Shape("blob_00", *make_shape("blob_00")[:2]).geodesics(np.arange(10))
    np.testing.assert_allclose(rows, rows2)


def test_two_runs_on_one_folder_lose_and_corrupt_nothing(tmp_path):
    """Two processes run the same job into one results folder at once; together they store every pair
    once, every file reads back, and a rerun reports the table of a run made alone."""
    env = {**os.environ, "SNK_BENCH_QUIET": "1"}
    out = tmp_path / "shared"
    procs = [subprocess.Popen(CMD + ["--results", str(out)], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    for p in procs:
        p.wait(timeout=600)
        assert p.returncode == 0, p.stderr.read()[-2000:]
    rows = [json.loads(p.read_text()) for p in out.glob("synthetic/wks/*/pairs/*.json")]
    assert len(rows) == 15 and all(r["status"] == "ok" for r in rows)
    assert not list(out.glob("**/*.claim")) and not list(out.glob("**/*.tmp"))
    for p in out.glob("synthetic/wks/*/pairs/*.npz"):
        with np.load(p) as z:
            assert len(z["p2p_21"]) > 0
    together = run(out, env)
    alone = run(tmp_path / "alone", env)
    for key in ("mean_error_x100", "median_error_x100", "auc", "pairs_ok"):
        assert together[key] == alone[key], key


def test_memoised_results_are_read_once_and_read_only(tmp_path, monkeypatch):
    """Consecutive pairs sharing a target read its geodesic rows from disk once; the held arrays cannot
    be written through, and at most the memo's size are held."""
    from eval import cache
    from eval.shapes import GEODESIC_MEMO_SIZE, Shape
    from eval.synthetic import make_shape

    monkeypatch.setenv("SNK_BENCH_CACHE", str(tmp_path / "cache"))
    cache.clear_memo()
    reads = []
    real_load = np.load
    monkeypatch.setattr(np, "load", lambda *a, **k: (reads.append(a[0]), real_load(*a, **k))[1])
    shape = Shape("blob_00", *make_shape("blob_00")[:2])
    _, rows = shape.geodesics(np.arange(10))  # computed and stored
    for _ in range(3):  # the next pairs of the same target
        _, again = Shape("blob_00", *make_shape("blob_00")[:2]).geodesics(np.arange(10))
        assert again is rows
    assert reads == []
    assert not rows.flags.writeable
    other = Shape("blob_01", *make_shape("blob_01")[:2])
    other.geodesics(np.arange(10))
    assert len(cache._MEMO["geodesics"]) == GEODESIC_MEMO_SIZE == 1
    shape.geodesics(np.arange(10))  # dropped for the other target: read back from its file
    assert len(reads) == 1


def test_code_key_changes_with_the_code(tmp_path):
    """Stored pair maps are keyed by their code: an edit of a module is a new key, the same text the
    same key."""
    import types

    from eval.cache import code_key

    src = tmp_path / "mod.py"
    src.write_text("def f():\n    return 1\n")
    mod = types.SimpleNamespace(__file__=str(src))
    before = code_key(mod)
    assert code_key(mod) == before
    src.write_text("def f():\n    return 2\n")
    assert code_key(mod) != before
