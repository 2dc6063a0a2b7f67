"""Reports come from stored rows only and mark quoted numbers as quoted."""

from __future__ import annotations

import json

from eval.runner import execute, plan_run
from reports.plots import plot_curves
from reports.tables import render


def test_report_formats_from_stored_rows(tmp_path):
    for method in ("nn-xyz", "wks"):
        execute(plan_run("synthetic", method, pairs=3, out=tmp_path), progress=False)
    md = render(tmp_path, "md")
    assert "| measured | nn-xyz |" in md and "| measured | wks |" in md
    assert md.count(" (3/15 pairs) |") == 2  # runs over part of the split say so in the leaderboard
    assert "quoted: SNK paper" in md  # the paper's rows, marked
    data = json.loads(render(tmp_path, "json"))
    measured = [r for r in data["runs"] if r["dataset"] == "synthetic"]
    assert {r["method"] for r in measured} == {"nn-xyz", "wks"} and all(r["pairs"] == 3 for r in measured)
    assert all(isinstance(r["synthetic"], float) for r in data["leaderboard"] if r["kind"] == "measured")
    assert "\\begin{tabular}" in render(tmp_path, "tex")
    assert "mean_error_x100" in render(tmp_path, "csv")
    assert "quoted" not in render(tmp_path, "md", with_quoted=False).split("## Measured")[0].replace("quoted rows", "")


def test_plot_writes_png_and_pdf(tmp_path):
    execute(plan_run("synthetic", "nn-xyz", pairs=2, out=tmp_path), progress=False)
    paths = plot_curves(tmp_path, tmp_path / "plots")
    assert {p.suffix for p in paths} == {".png", ".pdf"} and all(p.stat().st_size > 1000 for p in paths)


def test_peer_rows_are_measured_and_marked(tmp_path):
    import pytest

    pytest.importorskip("pyFM", reason="pyfmaps is a test extra")
    s = execute(plan_run("synthetic", "pyfm-wks", pairs=2, out=tmp_path), progress=False)
    assert s["pairs_ok"] == 2 and s["mean_error_x100"] < 10
    execute(plan_run("synthetic", "wks", pairs=2, out=tmp_path), progress=False)
    md = render(tmp_path, "md")
    assert "| measured (peer) | pyfm-wks |" in md and "| measured | wks |" in md and "quoted: SNK paper" in md


def test_show_renders_a_stored_pair(tmp_path):
    import matplotlib.image as mpimg
    from click.testing import CliRunner

    from eval.cli import main

    execute(plan_run("synthetic", "nn-xyz", pair="blob_00,blob_03", out=tmp_path), progress=False)
    dest = tmp_path / "pic.png"
    res = CliRunner().invoke(main, ["show", "-d", "synthetic", "-m", "nn-xyz", "--pair", "blob_00,blob_03",
                                    "--results", str(tmp_path), "-o", str(dest)])
    assert res.exit_code == 0, res.output
    img = mpimg.imread(dest)
    assert img.shape[1] > 2 * img.shape[0]  # three panels side by side
    assert img[..., :3].std() > 0.05  # not a blank canvas
    missing = CliRunner().invoke(main, ["show", "-d", "synthetic", "-m", "nn-xyz", "--pair", "blob_01,blob_02",
                                        "--results", str(tmp_path)])
    assert missing.exit_code != 0 and "not stored" in missing.output


def test_training_runs_get_their_own_column(data_root, tmp_path):
    """A run on FAUST_r's training shapes is never shown as a FAUST_r (test) number."""
    execute(plan_run("faust", "nn-xyz", pair="tr_reg_000,tr_reg_001", split="train", out=tmp_path,
                     data_root=str(data_root)), progress=False)
    execute(plan_run("faust", "nn-xyz", pair="tr_reg_080,tr_reg_081", out=tmp_path, data_root=str(data_root)),
            progress=False)
    header = next(line for line in render(tmp_path, "md", with_quoted=False).splitlines() if line.startswith("| kind"))
    assert "| FAUST_r |" in header and "| FAUST_r (train) |" in header
    runs = {r["dataset"]: r for r in json.loads(render(tmp_path, "json"))["runs"]}
    assert runs["FAUST_r"]["pairs_total"] == 190 and runs["FAUST_r (train)"]["pairs_total"] == 3160


def test_pairs_of_compares_runs_on_the_same_pairs(tmp_path):
    """`--pairs-of`: every run restricted to the pairs one (still running) method has finished."""
    import pytest

    from eval import store

    full = plan_run("synthetic", "nn-xyz", pairs=3, out=tmp_path)
    execute(full, progress=False)
    rows = {r["pair_id"]: r for r in store.load_rows(full.rdir)}
    one = sorted(rows)[1]
    execute(plan_run("synthetic", "wks", pair=one.replace("__", ","), out=tmp_path), progress=False)
    runs = {r["method"]: r for r in json.loads(render(tmp_path, "json", pairs_of="wks"))["runs"]}
    assert runs["nn-xyz"]["pairs"] == 1 and runs["nn-xyz"]["pairs_total"] == 1
    assert abs(runs["nn-xyz"]["mean_error_x100"] - rows[one]["mean_error_x100"]) < 1e-9
    unrestricted = {r["method"]: r["pairs"] for r in json.loads(render(tmp_path, "json"))["runs"]}
    assert unrestricted == {"nn-xyz": 3, "wks": 1}
    with pytest.raises(ValueError, match="no stored run is labelled"):
        render(tmp_path, "md", pairs_of="snk")


def test_plot_pairs_of_draws_every_curve_over_the_same_pairs(tmp_path):
    """`plot --pairs-of`: each curve holds the errors of exactly the pairs the named run finished."""
    import numpy as np
    import pytest

    from eval import store
    from eval.metrics import PRINCETON_T, curve
    from reports.plots import stored_curves

    full = plan_run("synthetic", "nn-xyz", pairs=3, out=tmp_path)
    execute(full, progress=False)
    ids = sorted(r["pair_id"] for r in store.load_rows(full.rdir))
    for pid in ids[1:]:
        execute(plan_run("synthetic", "wks", pair=pid.replace("__", ","), out=tmp_path), progress=False)
    execute(plan_run("synthetic", "hks", pair=ids[2].replace("__", ","), out=tmp_path), progress=False)
    curves = dict(stored_curves(tmp_path, pairs_of="wks")["synthetic"])
    assert set(curves) == {"nn-xyz", "wks"}  # hks has one of wks's two pairs: left out
    assert curves["nn-xyz"]["pairs_ok"] == 2 and curves["wks"]["pairs_ok"] == 2
    on_ref = np.concatenate([store.load_arrays(full.rdir, pid)["errors"] for pid in ids[1:]]).astype(np.float64)
    assert curves["nn-xyz"]["curve_025"] == curve(on_ref, PRINCETON_T).tolist()
    assert curves["nn-xyz"]["mean_error_x100"] == pytest.approx(100 * on_ref.mean(), rel=1e-12)
    assert sorted(s["pairs_ok"] for _, s in stored_curves(tmp_path)["synthetic"]) == [1, 2, 3]
    assert stored_curves(tmp_path, pairs_of="snk") == {}


def test_run_report_and_plot_show_one_summary(tmp_path):
    """What `run` prints, the report's runs and the curves' figures come from one summary of the rows."""
    import pytest

    from reports.plots import stored_curves

    printed = execute(plan_run("synthetic", "nn-xyz", pairs=3, out=tmp_path), progress=False)
    (reported,) = json.loads(render(tmp_path, "json"))["runs"]
    ((_, plotted),) = stored_curves(tmp_path)["synthetic"]
    assert printed["ci95"] is not None  # 3 of 15 pairs: a sample
    for ours, theirs in (("mean_error_x100", "mean_error_x100"), ("median_error_x100", "median_error_x100"),
                         ("auc", "auc"), ("ci95", "ci95"), ("pairs_ok", "pairs"), ("pairs_total", "pairs_total"),
                         ("seconds_per_pair", "s_per_pair")):
        assert printed[ours] == plotted[ours], ours
        assert reported[theirs] == pytest.approx(printed[ours], rel=1e-9), ours  # JSON keeps 10 digits


def test_a_cell_tells_a_partial_run_from_one_that_reached_every_pair_with_failures():
    from reports.tables import coverage_cell

    assert coverage_cell(17.539, 259, 310, 51) == "17.54 (259/310 pairs, 51 failed)"  # every pair run
    assert coverage_cell(4.05, 20, 190, 0) == "4.05 (20/190 pairs)"  # a sample
    assert coverage_cell(4.05, 18, 190, 2) == "4.05 (18/190 pairs)"  # a sample with failures: still partial
    assert coverage_cell(4.05, 190, 190, 0) == "4.05" and coverage_cell(4.05, 3, None, 1) == "4.05"


def test_pair_coverage_is_a_count_of_a_known_total(tiny_dataset, tmp_path, monkeypatch):
    """'2/15' for a run over part of a split (not 2/15.0), the bare count where the total is unknown
    (its dataset is not under the current data root), never 3/nan."""
    execute(plan_run("tiny", "nn-xyz", out=tmp_path), progress=False)
    execute(plan_run("synthetic", "nn-xyz", pairs=2, out=tmp_path), progress=False)
    monkeypatch.delenv("SNK_BENCH_DATA")
    md = render(tmp_path, "md", with_quoted=False)
    detail = {line.split(" | ")[0].strip("| "): line.split(" | ")[3] for line in md.split("## Measured runs")[1].splitlines()
              if line.startswith("| TINY") or line.startswith("| synthetic")}
    assert detail == {"TINY": "3", "synthetic": "2/15"}
    assert "(2/15 pairs)" in md and "(3/" not in md
    runs = {r["dataset"]: r for r in json.loads(render(tmp_path, "json"))["runs"]}
    assert runs["TINY"]["pairs_total"] is None and runs["synthetic"]["pairs_total"] == 15


def test_labels_leave_out_the_prior_the_harness_resolved(tmp_path):
    """`snk` on upright data resolves align_prior=protocol to facing: still labelled `snk` (README's
    `--pairs-of snk`); a prior set against the protocol is shown, as runs stored before `facing` are."""
    from reports.tables import run_label

    assert run_label(plan_run("synthetic", "snk", out=tmp_path).spec) == "snk"
    assert run_label(plan_run("synthetic", "snk", {"align_prior": "none"}, out=tmp_path).spec) == "snk[align_prior=none]"
    assert run_label(plan_run("synthetic", "snk", {"align_prior": "upright"}, out=tmp_path).spec) == "snk[align_prior=upright]"
    assert run_label(plan_run("synthetic", "nn-xyz", {"align": "auto"}, out=tmp_path).spec) == "nn-xyz[align=auto]"


def test_runs_stored_before_an_option_are_labelled_by_what_they_ran_with(tmp_path):
    """A stored configuration without a later option ran with that option's earlier behaviour, which
    is not the default now: the label says so instead of passing the run off as today's method."""
    from reports.tables import run_label

    for method, key in (("snk", "zoomout_samples"), ("zoomout", "samples"), ("wks", "mirror_samples")):
        spec = plan_run("synthetic", method, out=tmp_path).spec
        assert run_label(spec) == method
        old = {**spec, "config": {k: v for k, v in spec["config"].items() if k != key}}
        assert run_label(old) == f"{method}[{key}=0]"


def test_quoted_rows_hold_later_papers_with_sources_and_mark_gt_aligned_zero_shot():
    """Every later result of protocols/later_results.csv is quoted with its source; the zero-shot rows
    of SNK's line (SNK, DiffuMatch) say they were ground-truth-aligned, the others do not."""
    import pandas as pd

    from protocols import LATER, PUBLISHED
    from reports.tables import quoted_rows

    later = pd.read_csv(LATER)
    q = quoted_rows()
    assert len(q) == len(pd.read_csv(PUBLISHED)) + len(later)
    diffumatch = q[q["method"].str.startswith("DiffuMatch")]
    assert set(diffumatch["method"]) == {"DiffuMatch (zero-shot, ground-truth-aligned)"}
    assert set(diffumatch["kind"]) == {"quoted: DiffuMatch (ICCV 2025)"}
    assert set(q[q["method"].str.startswith("SNK ")]["method"]) == {"SNK (zero-shot, ground-truth-aligned)"}
    ulrssm = q[q["method"].str.startswith("ULRSSM")]
    assert set(ulrssm["method"]) == {"ULRSSM (unsupervised)"} and len(ulrssm) == 4
    assert ulrssm.set_index("dataset").loc["SMAL_r", "mean_error_x100"] == 3.9


def test_ablation_table_sets_each_ablation_beside_its_method_on_the_same_pairs(tmp_path, monkeypatch):
    """A registered ablation's run sits beside its base method restricted to the ablation's pairs; the
    paper's supplementary numbers are quoted by our method names."""
    import numpy as np
    import pandas as pd

    from baselines.matchers import match_nn_xyz
    from eval import matchers, store
    from protocols import ABLATIONS_QUOTED
    from reports.tables import ablation_table, leaderboard

    def reversed_map(shape1, shape2, cfg):  # a deliberately bad map: the nearest-neighbour map read backwards
        out = match_nn_xyz(shape1, shape2, cfg)
        return {"p2p_21": out["p2p_21"][::-1].copy()}

    monkeypatch.setitem(matchers.MATCHERS, "nn-xyz-reversed", {
        **matchers.get_matcher("nn-xyz"), "fn": reversed_map, "ablation_of": "nn-xyz", "description": "test ablation"})
    base = plan_run("synthetic", "nn-xyz", pairs=4, out=tmp_path)
    execute(base, progress=False)
    rows = {r["pair_id"]: r for r in store.load_rows(base.rdir)}
    two = sorted(rows)[1:3]
    for pid in two:
        execute(plan_run("synthetic", "nn-xyz-reversed", pair=pid.replace("__", ","), out=tmp_path), progress=False)
    table = ablation_table(tmp_path)
    assert list(table["method"]) == ["nn-xyz-reversed"] and table["pairs"].iloc[0] == 2
    same_pairs = table["base on the same pairs"].iloc[0]
    assert abs(same_pairs - np.mean([rows[p]["mean_error_x100"] for p in two])) < 1e-9  # equal point counts
    assert table["mean_error_x100"].iloc[0] > same_pairs + 1.0  # the reversed map is far worse
    # with an option, the ablation sits beside the base method run with the same option, not the default
    oracle = {"align": "oracle"}
    execute(plan_run("synthetic", "nn-xyz-reversed", pair=two[0].replace("__", ","), out=tmp_path, sets=oracle),
            progress=False)
    assert len(ablation_table(tmp_path)) == 1  # no base run under that option yet
    base_oracle = plan_run("synthetic", "nn-xyz", pair=two[0].replace("__", ","), out=tmp_path, sets=oracle)
    execute(base_oracle, progress=False)
    table = ablation_table(tmp_path).set_index("method")
    row = table.loc["nn-xyz-reversed[align=oracle]"]
    assert row["base"] == "nn-xyz[align=oracle]" and row["pairs"] == 1
    oracle_mean = next(iter(store.load_rows(base_oracle.rdir)))["mean_error_x100"]
    assert abs(row["base on the same pairs"] - oracle_mean) < 1e-9 and oracle_mean != rows[two[0]]["mean_error_x100"]
    assert "## Ablations" in render(tmp_path, "md") and "## Ablations" not in render(tmp_path, "md", with_details=False)
    wide, runs = leaderboard(tmp_path, with_quoted=False)  # ablations: in every run's table, not on the board
    assert set(wide["method"]) == {"nn-xyz", "nn-xyz[align=oracle]"}
    assert {"nn-xyz-reversed", "nn-xyz-reversed[align=oracle]"} <= set(runs["method"])
    quoted = pd.read_csv(ABLATIONS_QUOTED)
    registered = {n for n, m in matchers.available().items() if m.get("ablation_of") == "snk"}
    assert set(quoted["method"]) == registered | {"snk"} and len(registered) == 10


def test_ablation_base_is_a_run_on_the_ablations_processor_where_one_is_stored():
    """SNK's fits move with the processor: an ablation is set beside the base run made on its processor
    (a 20-pair sample) rather than a larger run from another machine, and beside the largest otherwise."""
    from pathlib import Path

    from eval.store import StoredRun
    from reports.tables import ablation_base

    def run(name, pairs, cpu):
        rows = [{"pair_id": f"p{i}", "status": "ok", "versions": {"cpu": cpu} if cpu else {}} for i in range(pairs)]
        return StoredRun(Path(name), {}, rows)

    ablation = run("abl", 20, "AMD EPYC")
    full_elsewhere, sample_here = run("full", 190, None), run("sample", 20, "AMD EPYC")
    assert ablation_base(ablation, [full_elsewhere, sample_here]) is sample_here
    assert ablation_base(ablation, [full_elsewhere]) is full_elsewhere
    assert ablation_base(run("abl2", 20, "Intel Xeon"), [run("a", 5, None), full_elsewhere]) is full_elsewhere
    assert ablation_base(ablation, [StoredRun(Path("none"), {}, [])]) is None  # no shared pair


def test_leaderboard_only_curves_keep_the_largest_run_of_each_label_and_no_ablation(tmp_path, monkeypatch):
    """The results page's figures: one curve a label (its largest run), ablations left to their table."""
    import shutil

    from baselines.matchers import match_nn_xyz
    from eval import matchers
    from reports.plots import stored_curves

    monkeypatch.setitem(matchers.MATCHERS, "nn-xyz-again", {
        **matchers.get_matcher("nn-xyz"), "fn": match_nn_xyz, "ablation_of": "nn-xyz", "description": "test ablation"})
    full = plan_run("synthetic", "nn-xyz", pairs=3, out=tmp_path)
    execute(full, progress=False)
    sample = full.rdir.parent / "0123456789"  # the same label under another run key, one pair
    shutil.copytree(full.rdir, sample)
    for f in sorted((sample / "pairs").glob("*.json"))[1:]:
        f.unlink()
    execute(plan_run("synthetic", "nn-xyz-again", pairs=2, out=tmp_path), progress=False)
    every = stored_curves(tmp_path)["synthetic"]
    assert sorted((label, s["pairs_ok"]) for label, s in every) == [("nn-xyz", 1), ("nn-xyz", 3), ("nn-xyz-again", 2)]
    board = stored_curves(tmp_path, leaderboard_only=True)["synthetic"]
    assert [(label, s["pairs_ok"]) for label, s in board] == [("nn-xyz", 3)]


def test_the_leaderboard_shows_the_largest_run_of_a_label_whatever_the_order_runs_are_read(tmp_path):
    """A sample shipped beside the full run of its label (export --beside) must not take the full run's
    cell, wherever it sorts; the curves keep the same run (stored_curves, leaderboard_only)."""
    import shutil

    from reports.tables import leaderboard

    full = plan_run("synthetic", "nn-xyz", pairs=3, out=tmp_path)
    execute(full, progress=False)
    sample = full.rdir.parent / "0000000000"  # read before the full run
    shutil.copytree(full.rdir, sample)
    for f in sorted((sample / "pairs").glob("*.json"))[1:]:
        f.unlink()
    wide, runs = leaderboard(tmp_path, with_quoted=False)
    assert sorted(runs["pairs"]) == [1, 3] and runs["mean_error_x100"].nunique() == 2
    assert wide.loc[wide["method"] == "nn-xyz", "synthetic"].item() == runs.loc[runs["pairs"] == 3, "mean_error_x100"].item()
