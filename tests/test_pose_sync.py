"""Pose synchronisation over a collection (eval.pose_sync): the shapes' rotations are recovered from
pairs whose choices are partly wrong, a wrong choice is replaced and a right one is left alone, and a
run records the collection's verdict in every row."""

from __future__ import annotations

import json

import numpy as np
import pytest

from eval.align import random_rotation
from eval.pose_sync import SYNC_FAR_DEG, angle_between, sync_override, synchronise_collection


def _about(axis, degrees: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.radians(degrees) * np.asarray(axis) / np.linalg.norm(axis)).as_matrix()


def _collection(n_shapes: int, wrong_share: float, seed: int = 0, cap: int | None = None):
    """Pairs of shapes with true rotations A_i: each pair's candidates are the true relative rotation
    (5 degrees of noise) and a half-turn of it about a random axis; a `wrong_share` of the pairs chose
    the half-turn, at most `cap` of any one shape's pairs."""
    rng = np.random.default_rng(seed)
    A = [random_rotation(rng) for _ in range(n_shapes)]
    records, wrong, count = {}, set(), np.zeros(n_shapes, int)
    for s in range(n_shapes):
        for t in range(s + 1, n_shapes):
            true = A[s] @ A[t].T @ _about(rng.normal(size=3), 5.0)
            turned = true @ _about(rng.normal(size=3), 180.0)
            bad = rng.random() < wrong_share and (cap is None or max(count[s], count[t]) < cap)
            pid = f"{s}__{t}"
            if bad:
                wrong.add(pid)
                count[[s, t]] += 1
            records[pid] = {"source": f"s{s}", "target": f"s{t}", "choice": "turned" if bad else "fit",
                            "candidates": {"fit": true.tolist(), "turned": turned.tolist()}}
    return A, records, wrong


def test_a_collection_with_a_fifth_of_its_pairs_half_turned_finds_every_pair_its_true_pose():
    """Every shape has most of its pairs right (at most 3 of 11 turned), as the rule leaves most shapes
    of a benchmark (docs/experiments.md, section 57)."""
    A, records, wrong = _collection(12, 0.25, cap=3)
    assert len(wrong) >= 10  # the draw holds the share it is meant to
    sync = synchronise_collection(records)
    for pid, r in records.items():
        rel = np.asarray(sync["rotations"][r["source"]]) @ np.asarray(sync["rotations"][r["target"]]).T
        assert angle_between(rel, np.asarray(r["candidates"]["fit"])) < 10.0
        verdict = sync_override(r["source"], r["target"], r["candidates"], r["choice"], sync)
        assert verdict["collection_choice"] == "fit"
        assert verdict["applied"] == (pid in wrong)  # the wrong choices replaced, the right ones kept
        if pid in wrong:
            assert verdict["degrees_between"] > SYNC_FAR_DEG
    assert min(sync["agreement"].values()) >= 0.5


def test_shapes_that_disagree_with_most_of_their_pairs_are_left_to_their_own_rule():
    """With most choices wrong the collection has no majority to follow: nothing may be replaced on
    the word of shapes that agree with fewer than half of their pairs."""
    _, records, wrong = _collection(8, 0.6, seed=3)
    sync = synchronise_collection(records)
    verdicts = {p: sync_override(r["source"], r["target"], r["candidates"], r["choice"], sync) for p, r in records.items()}
    for v in verdicts.values():
        if v["applied"]:
            assert v["agreement"] >= 0.5
    broken = [p for p, v in verdicts.items() if v["applied"] and p not in wrong]
    mended = [p for p, v in verdicts.items() if v["applied"] and p in wrong]
    assert len(broken) <= len(mended)


def test_a_single_pair_is_its_own_collection_and_keeps_its_choice():
    _, records, _ = _collection(2, 1.0)
    (pid, r), = records.items()
    verdict = sync_override(r["source"], r["target"], r["candidates"], r["choice"], synchronise_collection(records))
    assert verdict["collection_choice"] == r["choice"] and not verdict["applied"]
    assert sync_override("s0", "elsewhere", r["candidates"], r["choice"], synchronise_collection(records)) is None


def test_a_run_synchronises_the_splits_pairs_once_and_records_the_verdict_in_each_row(tmp_path):
    from eval import store
    from eval.runner import execute, plan_run

    plan = plan_run("synthetic", "nn-xyz", {"align": "auto"}, pairs=2, out=tmp_path)
    assert plan.cfg["pose_sync"] == "on" and "pose_sync_rule" in plan.spec
    execute(plan, progress=False)
    stored = json.loads((plan.rdir / "pose_sync.json").read_text())
    assert stored["graph_pairs"] == 15 and stored["graph_shapes"] == 6  # the split's pairs, not the run's two
    rows = store.load_rows(plan.rdir)
    assert len(rows) == 2
    for row in rows:
        verdict = row["info"]["align_sync"]
        assert verdict["rule_choice"] in row["info"]["align_candidates"]
        assert row["info"]["align_choice"] == (verdict["collection_choice"] if verdict["applied"] else verdict["rule_choice"])
    off = plan_run("synthetic", "nn-xyz", {"align": "auto", "pose_sync": "off"}, pairs=2, out=tmp_path)
    assert off.rdir != plan.rdir
    execute(off, progress=False)
    assert not (off.rdir / "pose_sync.json").exists()
    assert all("align_sync" not in r["info"] for r in store.load_rows(off.rdir))
    with pytest.raises(ValueError, match="pose_sync"):
        plan_run("synthetic", "nn-xyz", {"align": "auto", "pose_sync": "maybe"}, out=tmp_path)


def test_runs_from_before_the_option_are_labelled_as_run_without_it(tmp_path):
    from eval.runner import plan_run
    from reports.tables import run_label

    spec = plan_run("synthetic", "snk", out=tmp_path).spec
    assert run_label(spec) == "snk"
    before = {**spec, "config": {k: v for k, v in spec["config"].items() if k != "pose_sync"}}
    assert run_label(before) == "snk[pose_sync=off]"
    oracle = plan_run("synthetic", "snk", {"align": "oracle"}, out=tmp_path).spec
    assert run_label(oracle) == "snk[align=oracle]" and "pose_sync" not in oracle["config"]
