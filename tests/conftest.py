"""Shared fixtures: an isolated cache, the benchmark data root (skipped, or failed in CI, when absent)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

XDIST_WORKER = os.environ.get("PYTEST_XDIST_WORKER")  # set in each pytest-xdist worker (gw0, gw1, ...)
if XDIST_WORKER:  # one worker a core: no worker runs BLAS or torch on several threads
    for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402  (after the thread counts, which BLAS reads when it loads)
import pytest  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def isolated_cache(tmp_path_factory):
    """Tests never read or write the user's cache unless SNK_BENCH_TEST_CACHE names one to reuse. Under
    pytest-xdist the workers of one session share it (its files are written atomically, by content key)."""
    base = tmp_path_factory.getbasetemp()
    shared = base.parent if XDIST_WORKER else base  # xdist: the session's folder, above the workers' own
    path = os.environ.get("SNK_BENCH_TEST_CACHE") or str(shared / "cache")
    Path(path).mkdir(parents=True, exist_ok=True)
    old = os.environ.get("SNK_BENCH_CACHE")
    os.environ["SNK_BENCH_CACHE"] = path
    yield Path(path)
    if old is None:
        os.environ.pop("SNK_BENCH_CACHE", None)
    else:
        os.environ["SNK_BENCH_CACHE"] = old


@pytest.fixture(scope="session")
def data_root() -> Path:
    """The real benchmark data; a skip names why, and CI (SNK_BENCH_REQUIRE_DATA=1) turns that into a failure."""
    value = os.environ.get("SNK_BENCH_DATA")
    reason = None
    if not value:
        reason = "SNK_BENCH_DATA is not set: tests on the real benchmark data are skipped"
    elif not (Path(value) / "FAUST_r").is_dir():
        reason = f"SNK_BENCH_DATA={value} holds no FAUST_r folder"
    if reason:
        if os.environ.get("SNK_BENCH_REQUIRE_DATA") == "1":
            pytest.fail(reason + " (SNK_BENCH_REQUIRE_DATA=1)")
        pytest.skip(reason)
    return Path(value)


@pytest.fixture(scope="session")
def default_job(tmp_path_factory) -> tuple[Path, str]:
    """`snk-bench run --results DIR --json` (the built-in set, the default method), once a session:
    (DIR, the command's output). Several tests check this one job; they read DIR and never write it
    (a test that adds runs takes `default_results`, a copy of its own)."""
    from click.testing import CliRunner

    from eval.cli import main

    results = tmp_path_factory.mktemp("default-job")
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("SNK_BENCH_DATA", raising=False)  # the built-in set needs no data root
        res = CliRunner().invoke(main, ["run", "--results", str(results), "--json"])
    assert res.exit_code == 0, res.output
    return results, res.output


@pytest.fixture
def default_results(default_job, tmp_path) -> Path:
    """A copy of the default job's results folder, for a test to add runs to."""
    return Path(shutil.copytree(default_job[0], tmp_path / "res"))


@pytest.fixture
def bench_script():
    """A loader of the scripts in bench/ as modules, to test their functions: bench_script("pose_gap")."""
    import importlib.util

    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, Path(__file__).resolve().parents[1] / "bench" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load


def write_off(path: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    from eval.io import write_off as _w

    _w(path, verts, faces)


def write_vts(path: Path, idx0: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(str(i + 1) for i in idx0) + "\n")


@pytest.fixture
def tiny_dataset(tmp_path, monkeypatch):
    """A dataset in the common off/ + corres/ layout built from the synthetic shapes, with its own
    protocol entry in a folder given through SNK_BENCH_PROTOCOLS: what a user adds for a new dataset."""
    from eval.synthetic import make_shape

    root = tmp_path / "data"
    for name in ("blob_00", "blob_01", "blob_02"):
        verts, faces, vts = make_shape(name)
        write_off(root / "TINY" / "off" / f"{name}.off", verts, faces)
        write_vts(root / "TINY" / "corres" / f"{name}.vts", vts)
    proto = tmp_path / "protocols"
    proto.mkdir()
    (proto / "tiny.toml").write_text(
        'name = "TINY"\naliases = ["tiny"]\nlayout = "off_corres"\nfolder = "TINY"\n'
        '[split]\ntest = { all = true }\n[pairs]\nkind = "unordered"\n[ground_truth]\nkind = "vts"\nsym = false\n')
    monkeypatch.setenv("SNK_BENCH_PROTOCOLS", str(proto))
    monkeypatch.setenv("SNK_BENCH_DATA", str(root))
    from eval import datasets

    datasets._load_shape.cache_clear()
    yield root
    datasets._load_shape.cache_clear()
