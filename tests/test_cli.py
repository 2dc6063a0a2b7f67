"""Flags every command shares: `--results DIR` is the results folder and `--output/-o` what a command
writes (run, plot, show, report); the former spellings (`--out` for the results folder of run, plot and
show, `--out` for report's output, `--dest` for plot's figures) still work, with a one-line note."""

from __future__ import annotations

from click.testing import CliRunner

from eval.cli import main


def invoke(*args: str):
    result = CliRunner().invoke(main, list(args))
    assert result.exit_code == 0, result.output
    return result.output


def test_results_and_output_flags_and_their_former_spellings(tmp_path):
    res, old = str(tmp_path / "res"), str(tmp_path / "old")
    out = invoke("run", "-m", "nn-xyz", "--pair", "blob_00,blob_03", "--results", res, "--no-plot")
    assert "deprecated" not in out and list((tmp_path / "res").glob("synthetic/nn-xyz/*/pairs/blob_00__blob_03.json"))
    out = invoke("run", "-m", "nn-xyz", "--pair", "blob_00,blob_03", "--out", old, "--no-plot")
    assert "note: --out is deprecated here; use --results" in out
    assert list((tmp_path / "old").glob("synthetic/nn-xyz/*/pairs/blob_00__blob_03.json"))

    assert "deprecated" not in invoke("report", "--results", res, "-o", str(tmp_path / "a.md"))
    assert "deprecated" not in invoke("report", "--results", res, "--output", str(tmp_path / "b.md"))
    assert "note: --out is deprecated here; use --output" in invoke("report", "--results", res, "--out", str(tmp_path / "c.md"))
    tables = {(tmp_path / f"{n}.md").read_text() for n in "abc"}
    assert len(tables) == 1 and "| measured | nn-xyz |" in tables.pop()

    assert "deprecated" not in invoke("plot", "--results", res, "-o", str(tmp_path / "figs"))
    assert (tmp_path / "figs" / "curves_synthetic.png").is_file()
    out = invoke("plot", "--out", old, "--dest", str(tmp_path / "figs-old"))
    assert "note: --out is deprecated here; use --results" in out and "note: --dest is deprecated here; use --output" in out
    assert (tmp_path / "figs-old" / "curves_synthetic.png").is_file()

    pic = tmp_path / "pic.png"
    assert "deprecated" not in invoke("show", "-m", "nn-xyz", "-d", "synthetic", "--pair", "blob_00,blob_03",
                                      "--results", res, "-o", str(pic))
    assert pic.is_file()
    out = invoke("show", "-m", "nn-xyz", "-d", "synthetic", "--pair", "blob_00,blob_03", "--out", old)
    assert "note: --out is deprecated here; use --results" in out
    assert (tmp_path / "old" / "pictures" / "synthetic_nn-xyz_blob_00_blob_03.png").is_file()


def test_both_spellings_naming_different_folders_is_an_error(tmp_path):
    result = CliRunner().invoke(main, ["run", "-m", "nn-xyz", "--pairs", "1", "--results", str(tmp_path / "a"),
                                       "--out", str(tmp_path / "b"), "--no-plot"])
    assert result.exit_code == 2 and "give --results only" in result.output
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_reuse_names_a_run_of_the_same_dataset_and_method(tmp_path):
    res = tmp_path / "res"
    invoke("run", "-m", "nn-xyz", "--pair", "blob_00,blob_03", "--results", str(res), "--no-plot")
    run = next((res / "synthetic" / "nn-xyz").iterdir())
    result = CliRunner().invoke(main, ["run", "-m", "nn-xyz", "--pair", "blob_00,blob_03", "--results", str(res),
                                       "--no-plot", "--reuse", str(res)])
    assert result.exit_code == 1 and "not a run folder (no run.json)" in result.output
    result = CliRunner().invoke(main, ["run", "-m", "zoomout", "--pair", "blob_00,blob_03", "--results", str(res),
                                       "--no-plot", "--reuse", str(run)])
    assert result.exit_code == 1 and "nothing to reuse" in result.output and "'method': 'nn-xyz'" in result.output
    out = invoke("run", "-m", "nn-xyz", "--pair", "blob_00,blob_03", "--set", "align=oracle", "--results", str(res),
                 "--no-plot", "--reuse", str(run))
    assert f"reusing the rows of {run.name}" in out
