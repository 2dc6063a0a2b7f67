"""Shipped results: exported per-pair records regenerate the report tables, and the README's and
docs/results.md's tables are exactly what `snk-bench report` makes of the repository's results/."""

from __future__ import annotations

import platform
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from eval.cli import main
from eval.runner import execute, plan_run
from eval.store import read_runs
from reports.tables import leaderboard, paper_tables, render

REPO = Path(__file__).resolve().parents[1]


def _invoke(*args):
    result = CliRunner().invoke(main, list(args))
    assert result.exit_code == 0, result.output
    return result.output


def test_an_export_gives_the_same_tables_as_its_results_folder(default_results, tmp_path):
    """Full and sampled runs of two methods, exported and read back: the same leaderboard cells and run
    figures (mean, AUC, flip-aware mean, interval, diagnostics, seconds, memory) as the folder they came
    from, the coverage included; the export is byte-for-byte the same when repeated."""
    res, shipped = default_results, tmp_path / "shipped"  # holds the default job: zoomout on all 15 pairs
    execute(plan_run("synthetic", "nn-xyz", pairs=4, out=res), progress=False)
    _invoke("export", "--results", str(res), "-o", str(shipped))
    first = (shipped / "pairs.csv.gz").read_bytes()
    _invoke("export", "--results", str(res), "-o", str(shipped))
    assert (shipped / "pairs.csv.gz").read_bytes() == first
    assert sorted(p.name for p in shipped.iterdir()) == ["pairs.csv.gz", "runs.jsonl"]
    from eval.export import read_shipped
    from eval.provenance import processor

    back = [row for *_, rows, _ in read_shipped(shipped) for row in rows]
    assert len(back) == 19 and {row["versions"]["cpu"] for row in back} == {processor()}  # where each ran
    assert {row["versions"].get("numpy") for row in back} == {np.__version__}  # and with which libraries
    assert {row["versions"].get("python") for row in back} == {platform.python_version()}

    wide_a, runs_a = leaderboard(res, with_quoted=False)
    wide_b, runs_b = leaderboard(shipped, with_quoted=False)
    assert list(runs_a["method"]) == list(runs_b["method"]) == ["nn-xyz", "zoomout"]
    for col in ("pairs", "pairs_total", "mean_error_x100", "auc", "orientation", "distortion", "s_per_pair",
                "peak_rss_mb"):
        assert np.allclose(runs_a[col].astype(float), runs_b[col].astype(float), rtol=1e-5), col
    assert np.allclose(runs_a["ci95"][0], runs_b["ci95"][0], rtol=1e-4)  # the sampled run's interval
    assert render(shipped, "md", with_quoted=False).split("## Measured")[0] == \
        render(res, "md", with_quoted=False).split("## Measured")[0]
    assert "(4/15 pairs)" in render(shipped, "md")
    # median and curves over all points: stored once a run at export, shown for exactly those pairs
    assert np.allclose(runs_a["median_error_x100"], runs_b["median_error_x100"], atol=1e-6)
    from reports.plots import stored_curves

    curves_a, curves_b = stored_curves(res)["synthetic"], stored_curves(shipped)["synthetic"]
    for (label_a, sa), (label_b, sb) in zip(curves_a, curves_b):
        assert label_a == label_b and np.allclose(sa["curve_025"], sb["curve_025"], atol=1e-6)
    half = leaderboard(shipped, with_quoted=False, pairs_of="nn-xyz")[1].set_index("method")
    assert np.isnan(half.loc["zoomout", "median_error_x100"])  # 4 of its 15 pairs: no median for those
    assert not np.isnan(half.loc["nn-xyz", "median_error_x100"])


def test_export_selects_runs_and_says_when_none_matches(tmp_path):
    res, shipped = tmp_path / "res", tmp_path / "shipped"
    execute(plan_run("synthetic", "nn-xyz", pairs=2, out=res), progress=False)
    result = CliRunner().invoke(main, ["export", "--results", str(res), "-o", str(shipped), "-m", "zoomout"])
    assert result.exit_code != 0 and "no stored run matches" in result.output
    assert "wrote 1 runs, 2 pair records" in _invoke("export", "--results", str(res), "-o", str(shipped), "-m", "nn-xyz")
    result = CliRunner().invoke(main, ["export", "--results", str(res), "-o", str(shipped), "--split", "train"])
    assert result.exit_code != 0 and "no stored run matches" in result.output  # the run is on the test split
    assert "wrote 1 runs" in _invoke("export", "--results", str(res), "-o", str(shipped), "--split", "test")


def test_export_add_keeps_the_shipped_runs_and_replaces_one_of_the_same_label(tmp_path):
    """With --add, runs already shipped stay (their records as written) when their results folder is
    gone; an exported run replaces a shipped one of the same label, dataset and split."""
    first, second, shipped = tmp_path / "first", tmp_path / "second", tmp_path / "shipped"
    execute(plan_run("synthetic", "nn-xyz", pairs=2, out=first), progress=False)
    execute(plan_run("synthetic", "zoomout", pairs=2, out=first), progress=False)
    _invoke("export", "--results", str(first), "-o", str(shipped))
    before = (shipped / "pairs.csv.gz").read_bytes()
    execute(plan_run("synthetic", "nn-xyz", pairs=5, out=second), progress=False)  # the same label, more pairs
    execute(plan_run("synthetic", "wks", pairs=3, out=second), progress=False)
    assert "(1 runs kept from it)" in _invoke("export", "--results", str(second), "-o", str(shipped), "--add")
    _, runs = leaderboard(shipped, with_quoted=False)
    assert dict(zip(runs["method"], runs["pairs"])) == {"nn-xyz": 5, "wks": 3, "zoomout": 2}
    zoomout = [r for r in read_runs(shipped) if r.spec["method"] == "zoomout"]
    old = [r for r in read_runs(first) if r.spec["method"] == "zoomout"]
    assert [r["mean_error_x100"] for r in zoomout[0].rows] == pytest.approx([r["mean_error_x100"] for r in old[0].rows], rel=1e-5)
    _invoke("export", "--results", str(first), "-o", str(shipped))  # without --add: only what is exported now
    assert (shipped / "pairs.csv.gz").read_bytes() == before


def test_export_beside_keeps_a_shipped_run_of_the_same_label_and_replaces_only_its_own_path(tmp_path):
    """--beside adds a sample run next to the shipped full run of its label (the ablation table's base on
    this processor) instead of replacing it; re-exporting the same path still replaces it."""
    import shutil

    full, sample, shipped = tmp_path / "full", tmp_path / "sample", tmp_path / "shipped"
    run = plan_run("synthetic", "nn-xyz", pairs=5, out=full)
    execute(run, progress=False)
    _invoke("export", "--results", str(full), "-o", str(shipped))
    other = sample / run.rdir.relative_to(full).parent / "0123456789"  # the same label under another run key
    shutil.copytree(run.rdir, other)
    for f in sorted((other / "pairs").glob("*.json"))[2:]:
        f.unlink()
    out = _invoke("export", "--results", str(sample), "-o", str(shipped), "--add", "--beside")
    assert "(1 runs kept from it)" in out
    assert sorted(len(r.rows) for r in read_runs(shipped)) == [2, 5]
    assert "(1 runs kept from it)" in _invoke("export", "--results", str(sample), "-o", str(shipped), "--add", "--beside")
    assert sorted(len(r.rows) for r in read_runs(shipped)) == [2, 5]  # its own path replaced, not doubled
    _invoke("export", "--results", str(sample), "-o", str(shipped), "--add")  # without --beside: the label replaced
    assert [len(r.rows) for r in read_runs(shipped)] == [2]
    result = CliRunner().invoke(main, ["export", "--results", str(sample), "-o", str(shipped), "--beside"])
    assert result.exit_code != 0 and "--beside" in result.output


def test_a_run_continued_where_its_results_are_gone_ships_as_one_run(default_results, tmp_path):
    """A run shipped after 6 of its 15 pairs, continued in an empty results folder with --skip-shipped
    and exported with --add --merge: one run of all 15 pairs with the mean, AUC and curves of the run
    made in one go, and no median (it needs every point); --add alone would replace the shipped part."""
    import json

    from reports.plots import stored_curves

    whole, first, second, shipped = default_results, tmp_path / "first", tmp_path / "second", tmp_path / "shipped"
    _invoke("run", "--results", str(first), "--pairs", "6", "--no-plot")
    _invoke("export", "--results", str(first), "-o", str(shipped))
    out = _invoke("run", "--results", str(second), "--skip-shipped", str(shipped), "--no-plot", "--json")
    assert "6 pairs of this configuration are shipped" in out and json.loads([ln for ln in out.splitlines() if ln.startswith("{")][-1])["pairs_ok"] == 9
    assert "(1 merged with their shipped part)" in _invoke("export", "--results", str(second), "-o", str(shipped),
                                                           "--add", "--merge")
    runs_a, runs_b = leaderboard(whole, with_quoted=False)[1], leaderboard(shipped, with_quoted=False)[1]
    assert list(runs_b["pairs"]) == [15]
    for col in ("mean_error_x100", "auc"):
        assert runs_b[col].iloc[0] == pytest.approx(runs_a[col].iloc[0], rel=1e-5), col
    assert np.isnan(runs_b["median_error_x100"].iloc[0]) and not np.isnan(runs_a["median_error_x100"].iloc[0])
    (_, ca), = stored_curves(whole)["synthetic"]
    (_, cb), = stored_curves(shipped)["synthetic"]
    assert np.allclose(ca["curve_025"], cb["curve_025"], atol=2e-6) and np.allclose(ca["curve_010"], cb["curve_010"], atol=2e-6)
    result = CliRunner().invoke(main, ["run", "--results", str(tmp_path / "third"), "--skip-shipped", str(shipped)])
    assert result.exit_code != 0 and "nothing to run" in result.output
    out = _invoke("export", "--results", str(second), "-o", str(shipped), "--add")  # without --merge: replaced
    assert list(leaderboard(shipped, with_quoted=False)[1]["pairs"]) == [9]
    assert "holds 6 pairs the exported one lacks" in out


BEGIN = "<!-- tables: snk-bench report --results results --no-quoted --no-details --heading-level 3 -->"  # as bench/readme_tables.py
END = "<!-- end of tables -->"


def readme_block() -> str:
    text = (REPO / "README.md").read_text()
    match = re.search(re.escape(BEGIN) + r"\n(.*?)\n" + re.escape(END), text, re.S)
    assert match, "README.md has no generated tables block"
    return match.group(1)


@pytest.mark.skipif(not (REPO / "results" / "runs.jsonl").is_file(), reason="no shipped results/ in this checkout")
def test_readme_and_results_page_are_the_reports_of_the_shipped_results():
    """On any clone, with or without data: README's tables and docs/results.md regenerate exactly."""
    assert readme_block().strip() == render(REPO / "results", "md", with_quoted=False, heading_level=3, with_details=False).strip()
    page = (REPO / "docs" / "results.md").read_text()
    assert render(REPO / "results", "md", with_quoted=True).strip() in page
    tables = paper_tables(REPO / "results")
    assert tables in page
    near, smal = tables.split("## Table 2")
    assert "| kind | method | FAUST_r | SCAPE_r | SHREC19_r_rebuilt |" in near and "SMAL_r |" not in near
    assert "| kind | method | SMAL_r |" in smal and "FAUST_r" not in smal
    for table in (near, smal):  # SNK's own quoted row and our two rows of it in each
        assert "SNK (zero-shot, ground-truth-aligned)" in table and "| measured | snk |" in table
        assert "| measured, ground-truth alignment, not zero-shot | snk[align=oracle] |" in table


@pytest.mark.skipif(not (REPO / "results" / "runs.jsonl").is_file(), reason="no shipped results/ in this checkout")
def test_report_without_details_is_the_leaderboard_of_the_full_report():
    full = render(REPO / "results", "md", with_quoted=False)
    short = render(REPO / "results", "md", with_quoted=False, with_details=False)
    assert "Measured runs" in full and "Measured runs" not in short
    assert full.startswith(short.rstrip("\n")) and len(short) < 0.8 * len(full)


def test_export_pairs_of_keeps_only_the_pairs_of_one_run(default_results, tmp_path):
    res, shipped = default_results, tmp_path / "shipped"  # zoomout on all 15 pairs
    execute(plan_run("synthetic", "nn-xyz", pairs=3, out=res), progress=False)
    assert "wrote 2 runs, 6 pair records" in _invoke("export", "--results", str(res), "-o", str(shipped),
                                                     "--pairs-of", "nn-xyz")
    md = render(shipped, "md", with_quoted=False)
    assert md.count("(3/15 pairs)") == 2  # both runs over the same three pairs, of the protocol's 15


def test_export_without_the_data_warns_that_the_pair_counts_are_unknown(tiny_dataset, tmp_path, monkeypatch):
    """Without the data a partial run cannot say how many pairs its protocol has, and would read as a
    complete one in every report of the shipped folder: the export says so, naming the dataset."""
    res = tmp_path / "res"
    execute(plan_run("tiny", "nn-xyz", pairs=1, out=res), progress=False)
    with_data = CliRunner().invoke(main, ["export", "--results", str(res), "-o", str(tmp_path / "a")])
    assert with_data.exit_code == 0 and "warning" not in with_data.output
    monkeypatch.delenv("SNK_BENCH_DATA")
    without = CliRunner().invoke(main, ["export", "--results", str(res), "-o", str(tmp_path / "b")])
    assert without.exit_code == 0 and "warning" in without.output and "TINY" in without.output
