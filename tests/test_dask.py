"""The Dask backends: a real LocalCluster with two workers on loopback gives the local backend's table."""

from __future__ import annotations

import pytest

from eval.runner import execute, plan_run

pytest.importorskip("dask.distributed", reason="the dask backend is an extra: pip install -e '.[dask]'")


def test_local_cluster_matches_local_backend(tmp_path):
    local = execute(plan_run("synthetic", "wks", pairs=4, out=tmp_path / "local"), progress=False)
    dask = execute(plan_run("synthetic", "wks", pairs=4, out=tmp_path / "dask"), progress=False,
                   backend="dask-local", workers=2)
    assert dask["pairs_ok"] == local["pairs_ok"] == 4
    for key in ("mean_error_x100", "median_error_x100", "auc"):
        assert dask[key] == local[key], key


def test_dask_needs_a_scheduler(tmp_path):
    with pytest.raises(ValueError, match="--scheduler"):
        execute(plan_run("synthetic", "nn-xyz", pairs=1, out=tmp_path), progress=False, backend="dask")
