"""bench/seed_spread.py reads best-of-N restarts off runs that differ only in seed: its choice must be
the row a real `--set restarts=N` run stores."""

from __future__ import annotations

import pytest

from eval import store
from eval.runner import execute, plan_run


def test_restarts_read_off_seed_runs_equal_a_restarts_run(tmp_path, capsys, bench_script):
    sets = {"iterations": 6, "coarse_verts": 300, "zoomout_final": 30}  # no final ZoomOut: the seeds' maps differ
    for seed in (0, 1):
        execute(plan_run("synthetic", "snk", {**sets, "seed": seed}, pair="blob_00,blob_02", out=tmp_path), progress=False)
    plan = plan_run("synthetic", "snk", {**sets, "restarts": 2}, pair="blob_00,blob_02", out=tmp_path / "restarts")
    execute(plan, progress=False)
    restarted = store.load_rows(plan.rdir)[0]

    seed_spread = bench_script("seed_spread")
    found = seed_spread.groups(tmp_path, "synthetic", "snk", "test")
    assert len(found) == 1
    by_seed = {s: rows["blob_00__blob_02"] for s, rows in next(iter(found.values())).items()}
    assert sorted(by_seed) == [0, 1] and by_seed[0]["info"]["objective"] != by_seed[1]["info"]["objective"]
    kept = seed_spread.restart_choice(by_seed, 0, 2)
    assert kept["info"]["objective"] == restarted["info"]["objective"]
    assert kept["mean_error_x100"] == restarted["mean_error_x100"]

    # The same read-off for restarts chosen by the maps' distortion, and for a further seed only above a bar.
    plan = plan_run("synthetic", "snk", {**sets, "restarts": 2, "restart_pick": "distortion"}, pair="blob_00,blob_02",
                    out=tmp_path / "by-distortion")
    execute(plan, progress=False)
    by_distortion = store.load_rows(plan.rdir)[0]
    assert by_distortion["info"]["restart_distortions"][0] != by_distortion["info"]["restart_distortions"][1]
    kept = seed_spread.restart_choice(by_seed, 0, 2, pick="distortion")
    assert kept["mean_error_x100"] == by_distortion["mean_error_x100"]
    assert kept["diagnostics"]["distortion"] == pytest.approx(min(by_distortion["info"]["restart_distortions"]), rel=1e-6)
    assert seed_spread.flagged_choice(by_seed, 0, 2, above=0.0) == (kept, 2)
    first = by_seed[0]["diagnostics"]["distortion"]
    assert seed_spread.flagged_choice(by_seed, 0, 2, above=first) == (by_seed[0], 1)
    seed_spread.report(next(iter(found.values())), picks=("objective", "distortion"), above=(first,))
    out = capsys.readouterr().out
    assert "restarts=2" in out and "restarts=2,distor" in out and "dist>" in out
