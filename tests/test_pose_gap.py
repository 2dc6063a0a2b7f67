"""bench/pose_gap.py splits the gap between a zero-shot and an oracle-aligned run by the chosen pose."""

from __future__ import annotations

import numpy as np
import pytest

from eval import store
from eval.runner import execute, plan_run
from reports.tables import run_label


def test_gap_split_by_the_chosen_pose(bench_script):
    pairs = [{"zs": 2.0, "oracle": 1.0, "angle": 5.0}, {"zs": 1.0, "oracle": 3.0, "angle": 29.0},
             {"zs": 50.0, "oracle": 2.0, "angle": 95.0}, {"zs": 3.0, "oracle": 3.0, "angle": 170.0}]
    s = bench_script("pose_gap").split_gap(pairs, near=30)
    assert s["pairs"] == 4 and s["zero_shot"] == pytest.approx(14.0) and s["oracle"] == pytest.approx(2.25)
    assert s["near"]["pairs"] == 2 and s["far"]["pairs"] == 2
    assert s["near"]["gap_share"] == pytest.approx(-0.25) and s["far"]["gap_share"] == pytest.approx(12.0)
    assert s["near"]["gap_share"] + s["far"]["gap_share"] == pytest.approx(s["gap"])
    assert s["far"]["zero_shot"] == pytest.approx(26.5) and s["near"]["oracle"] == pytest.approx(2.0)


def test_angles_of_a_real_zero_shot_row_against_the_oracle(tmp_path, capsys, bench_script):
    from eval.align import rotation_angle

    sets = {"iterations": 4, "zoomout_final": 30}
    runs = {}
    for align in ("auto", "oracle"):
        plan = plan_run("synthetic", "snk", {**sets, "align": align}, pair="blob_00,blob_02", out=tmp_path)
        execute(plan, progress=False)
        runs[align] = (run_label(store.read_run(plan.rdir).spec), store.load_rows(plan.rdir)[0])
    pose_gap = bench_script("pose_gap")
    records, readoff = pose_gap.measured_pairs(tmp_path, tmp_path, "synthetic", runs["auto"][0], runs["oracle"][0])
    assert readoff["objective"]["contests"] == 0 and readoff["orientation"]["mean"] == pytest.approx(runs["auto"][1]["mean_error_x100"])
    assert len(records) == 1
    rec, zs_row, oracle_row = records[0], runs["auto"][1], runs["oracle"][1]
    assert rec["zs"] == zs_row["mean_error_x100"] and rec["oracle"] == oracle_row["mean_error_x100"]
    assert rec["choice"] == zs_row["info"]["align_choice"]
    # The oracle row applied the oracle rotation: the stored pose (identity) is that far from it.
    R_oracle = np.asarray(oracle_row["info"]["align_rotation"])
    angles = pose_gap.candidate_angles(zs_row, R_oracle)
    assert angles["none"] == pytest.approx(rotation_angle(R_oracle), abs=1e-6)
    assert len(angles) > 1 and max(angles.values()) > 10  # turned hypotheses: a transposed oracle would show
    assert rec["angles"] == pytest.approx(angles, abs=1e-6)  # the oracle recomputed from the data is the run's
    assert rec["angle"] == pytest.approx(angles[rec["choice"]], abs=1e-6)
    assert rec["closest_angle"] == pytest.approx(min(angles.values()), abs=1e-6)
    pose_gap.report(records, near=30, worse=0, readoff=readoff)
    assert "1 pairs: zero-shot" in capsys.readouterr().out


def test_contest_picks_read_off_stored_rows(bench_script):
    """Two contested rows and one plain row: each pick's mean takes that pick's hypothesis's error."""
    def contested(errors, objectives, orientation, distortion, choice):
        diag = {k: {"orientation": orientation[k], "distortion": distortion[k]} for k in errors}
        return {"pair_id": f"won-by-{choice}", "mean_error_x100": errors[choice],
                "info": {"align_choice": choice, "align_contest": list(errors),
                         "align_contest_errors_x100": errors,
                         "align_contest_objectives": objectives,
                         "align_contest_diagnostics": diag}}
    rows = [contested({"none": 50.0, "fit": 2.0}, {"none": 1.0, "fit": 2.0}, {"none": 0.8, "fit": 0.9},
                      {"none": 0.03, "fit": 0.04}, "fit"),
            contested({"none": 3.0, "fit": 30.0}, {"none": 2.0, "fit": 1.0}, {"none": 0.95, "fit": 0.7},
                      {"none": 0.05, "fit": 0.04}, "none"),
            {"pair_id": "plain", "mean_error_x100": 4.0, "info": {}}]
    r = bench_script("pose_gap").contest_readoff(rows)
    assert r["orientation"]["mean"] == pytest.approx((2 + 3 + 4) / 3) and r["orientation"]["better"] == 2
    assert r["objective"]["mean"] == pytest.approx((50 + 30 + 4) / 3) and r["objective"]["better"] == 0
    assert r["distortion"]["mean"] == pytest.approx((50 + 30 + 4) / 3)
    assert r["the better fit"]["mean"] == pytest.approx(3.0) and r["the better fit"]["contests"] == 2
    # without the contest each pair keeps the first hypothesis listed, the pose rule's own pick
    assert r["no contest"]["mean"] == pytest.approx((50 + 3 + 4) / 3) and r["no contest"]["better"] == 1


def test_recurring_shapes_of_the_worse_pairs(bench_script):
    ids = ["mesh054__mesh059", "mesh059__mesh067", "mesh052__mesh059", "mesh054__mesh060", "mesh061__mesh062"]
    assert bench_script("pose_gap").recurring_shapes(ids) == [("mesh059", 3), ("mesh054", 2)]
