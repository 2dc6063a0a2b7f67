"""Malformed inputs give a DataError that names the file and the problem; a run records them as failed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from eval import datasets as ds
from eval.io import DataError, read_index_file, read_mesh
from eval.runner import execute, plan_run
from protocols import get_protocol


def test_missing_mesh_names_file(tmp_path):
    with pytest.raises(DataError, match=r"nothere\.off: mesh file not found"):
        read_mesh(tmp_path / "nothere.off")


@pytest.mark.parametrize("content, problem", [
    ("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n", "cannot read mesh"),  # truncated: faces missing
    ("this is not a mesh at all\n", "cannot read mesh"),
    ("OFF\n4 2 0\n0 0 0\n1 0 0\nnan 1 0\n0 0 1\n3 0 1 2\n3 0 2 3\n", "NaN or infinite"),
    ("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 2 9\n", "cannot read mesh|face indices"),
    ("OFF\n5 2 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n5 5 5\n3 0 1 2\n3 0 2 3\n", "belong to no face"),
])
def test_broken_off_names_file_and_problem(tmp_path, content, problem):
    path = tmp_path / "broken.off"
    path.write_text(content)
    with pytest.raises(DataError) as info:
        read_mesh(path)
    assert str(path) in str(info.value)
    assert any(p in str(info.value) for p in problem.split("|"))


def test_vts_wrong_length_and_out_of_range(tmp_path):
    path = tmp_path / "a.vts"
    path.write_text("1\n2\n3\n")
    with pytest.raises(DataError, match=r"a\.vts: has 3 lines, expected 5"):
        read_index_file(path, n_verts=10, expected_len=5)
    path.write_text("1\n2\n11\n")
    with pytest.raises(DataError, match=r"a\.vts: indices must lie in 1\.\.10 .* found 1\.\.11"):
        read_index_file(path, n_verts=10)
    path.write_text("0\n2\n")
    with pytest.raises(DataError, match="found 0..2"):
        read_index_file(path, n_verts=10)
    with pytest.raises(DataError, match="b.vts: ground-truth file not found"):
        read_index_file(tmp_path / "b.vts", n_verts=10)


def test_pair_with_mismatched_templates_is_an_error(tiny_dataset):
    (tiny_dataset / "TINY" / "corres" / "blob_01.vts").write_text("1\n2\n3\n")
    entry = get_protocol("tiny")
    pair = ds.all_pairs(entry, tiny_dataset)[0][0]
    with pytest.raises(DataError, match="share one template"):
        ds.pair_truth(entry, tiny_dataset, pair)


def test_bad_pair_is_stored_as_failed_and_run_goes_on(tiny_dataset, tmp_path):
    (tiny_dataset / "TINY" / "off" / "blob_02.off").write_text("OFF\ngarbage\n")
    plan = plan_run("tiny", "nn-xyz", out=tmp_path / "res")
    summary = execute(plan, progress=False)
    assert summary["pairs_ok"] == 1 and summary["pairs_failed"] == 2
    rows = [json.loads(p.read_text()) for p in (plan.rdir / "pairs").glob("*.json")]
    failed = [r for r in rows if r["status"] == "failed"]
    assert len(failed) == 2
    assert all("blob_02.off" in r["error"] for r in failed)
    assert np.isfinite(summary["mean_error_x100"])


def test_unknown_dataset_and_method_are_clear():
    with pytest.raises(KeyError, match="unknown dataset 'nope'; known:"):
        get_protocol("nope")
    with pytest.raises(KeyError, match="unknown method"):
        plan_run("synthetic", "no-such-method")
    with pytest.raises(KeyError, match="has no option 'bogus'"):
        plan_run("synthetic", "wks", sets={"bogus": 1})


def test_datasets_listing_reports_broken_files(tiny_dataset):
    from click.testing import CliRunner

    from eval.cli import main

    (tiny_dataset / "TINY" / "off" / "blob_01.off").write_text("OFF\n3 1 0\n")
    (tiny_dataset / "TINY" / "corres" / "extra.vts").write_text("1\n")
    res = CliRunner().invoke(main, ["datasets", "--check", "--data-root", str(tiny_dataset)])
    assert res.exit_code == 0, res.output
    tiny = res.output.split("- TINY")[1].split("\n- ")[0]
    assert "3 shapes" in tiny and "3 test pairs" in tiny
    assert "extra.vts" in tiny and "blob_01.off" in tiny
