"""Pose synchronisation over a collection (eval.pose_sync): the shapes' rotations are recovered from
pairs whose choices are partly wrong, a wrong choice is replaced and a right one is left alone, and a
run records the collection's verdict in every row."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from eval.align import random_rotation
from eval.pose_sync import SYNC_FAR_DEG, angle_between, sync_override, sync_rule, synchronise_collection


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


@pytest.mark.parametrize("trust", ["both", "support"])
def test_shapes_that_disagree_with_most_of_their_pairs_are_left_to_their_own_rule(trust):
    """With most choices wrong the collection has no majority to follow: nothing may be replaced on
    the word of shapes that agree with fewer than half of their pairs."""
    _, records, wrong = _collection(8, 0.6, seed=3)
    sync = synchronise_collection(records)
    verdicts = {p: sync_override(r["source"], r["target"], r["candidates"], r["choice"], sync, trust=trust)
                for p, r in records.items()}
    for p, v in verdicts.items():
        if v["applied"]:
            r = records[p]
            best = max(sync["agreement"][r["source"]], sync["agreement"][r["target"]])
            assert (v["agreement"] if trust == "both" else best) >= 0.5 and v["support"] >= 0.5
    broken = [p for p, v in verdicts.items() if v["applied"] and p not in wrong]
    mended = [p for p, v in verdicts.items() if v["applied"] and p in wrong]
    assert len(broken) <= len(mended)


def _one_shape_mostly_wrong(noise_shape: bool = False):
    """Eight shapes, every pair right but four of shape 0's seven, which chose the half-turn; with
    `noise_shape`, shape 0's candidates are instead two random rotations a pair (nothing consistent)."""
    rng = np.random.default_rng(5)
    _, records, _ = _collection(8, 0.0, seed=5)
    wrong = {f"0__{t}" for t in range(1, 5)}
    for pid in wrong:
        records[pid]["choice"] = "turned"
    if noise_shape:
        for t in range(1, 8):
            records[f"0__{t}"]["candidates"] = {k: random_rotation(rng).tolist() for k in ("fit", "turned")}
    return records, wrong


def test_a_shape_whose_choices_are_mostly_wrong_is_mended_where_its_candidates_support_the_collection():
    """Shape 0 agrees with 3 of its 7 pairs, so `both` leaves its four wrong pairs alone; each of its
    pairs holds the right candidate, so `support` replaces exactly those four."""
    records, wrong = _one_shape_mostly_wrong()
    sync = synchronise_collection(records)
    assert sync["agreement"]["s0"] < 0.5 and sync["support"]["s0"] == 1.0
    for trust, expected in (("both", set()), ("support", wrong)):
        applied = {p for p, r in records.items()
                   if sync_override(r["source"], r["target"], r["candidates"], r["choice"], sync, trust=trust)["applied"]}
        assert applied == expected, trust
    for pid in wrong:
        r = records[pid]
        assert sync_override(r["source"], r["target"], r["candidates"], r["choice"], sync)["collection_choice"] == "fit"


def test_a_shape_with_inconsistent_candidates_is_not_trusted():
    """Random hypotheses for shape 0: its pairs cannot agree on one rotation, so its support stays
    low and none of its pairs is replaced under either trust."""
    records, _ = _one_shape_mostly_wrong(noise_shape=True)
    sync = synchronise_collection(records)
    assert sync["support"]["s0"] < 0.5
    for trust in ("both", "support"):
        for pid in (f"0__{t}" for t in range(1, 8)):
            r = records[pid]
            assert not sync_override(r["source"], r["target"], r["candidates"], r["choice"], sync, trust=trust)["applied"]
    with pytest.raises(ValueError, match="pose_sync_trust"):
        r = records["0__1"]
        sync_override(r["source"], r["target"], r["candidates"], r["choice"], sync, trust="maybe")


def test_a_single_pair_is_its_own_collection_and_keeps_its_choice():
    _, records, _ = _collection(2, 1.0)
    (pid, r), = records.items()
    verdict = sync_override(r["source"], r["target"], r["candidates"], r["choice"], synchronise_collection(records))
    assert verdict["collection_choice"] == r["choice"] and not verdict["applied"]
    assert sync_override("s0", "elsewhere", r["candidates"], r["choice"], synchronise_collection(records)) is None


def test_a_run_synchronises_the_splits_pairs_once_and_records_the_verdict_in_each_row(tmp_path):
    from eval import store
    from eval.runner import execute, plan_run

    plan = plan_run("synthetic", "nn-xyz", {"align": "auto", "pose_sync_pose": "candidate"}, pairs=2, out=tmp_path)
    assert plan.cfg["pose_sync"] == "on" and "pose_sync_rule" in plan.spec
    execute(plan, progress=False)
    stored = json.loads((plan.rdir / "pose_sync.json").read_text())
    assert stored["graph_pairs"] == 15 and stored["graph_shapes"] == 6  # the split's pairs, not the run's two
    rows = store.load_rows(plan.rdir)
    assert len(rows) == 2
    for row in rows:
        verdict = row["info"]["align_sync"]
        assert verdict["rule_choice"] in row["info"]["align_candidates"] and verdict["trust"] == "both"
        assert row["info"]["align_choice"] == (verdict["collection_choice"] if verdict["applied"] else verdict["rule_choice"])
    assert "fitted_rotations" not in stored
    fitted = plan_run("synthetic", "nn-xyz", {"align": "auto", "pose_sync_pose": "fitted"}, pairs=2, out=tmp_path)
    execute(fitted, progress=False)
    assert len(json.loads((fitted.rdir / "pose_sync.json").read_text())["fitted_rotations"]) == 6
    for row in store.load_rows(fitted.rdir):
        assert row["info"]["align_choice"] == "collection" and row["info"]["align_sync"]["pose"] == "fitted"
    off = plan_run("synthetic", "nn-xyz", {"align": "auto", "pose_sync": "off"}, pairs=2, out=tmp_path)
    assert off.rdir != plan.rdir
    execute(off, progress=False)
    assert not (off.rdir / "pose_sync.json").exists()
    assert all("align_sync" not in r["info"] for r in store.load_rows(off.rdir))
    with pytest.raises(ValueError, match="pose_sync"):
        plan_run("synthetic", "nn-xyz", {"align": "auto", "pose_sync": "maybe"}, out=tmp_path)
    with pytest.raises(ValueError, match="pose_sync_trust"):
        plan_run("synthetic", "nn-xyz", {"align": "auto", "pose_sync_trust": "maybe"}, out=tmp_path)
    assert set(stored["support"]) == set(stored["agreement"])


def test_runs_from_before_the_option_are_labelled_as_run_without_it(tmp_path):
    from eval.runner import plan_run
    from reports.tables import run_label

    spec = plan_run("synthetic", "snk", out=tmp_path).spec
    assert run_label(spec) == "snk"
    before = {**spec, "config": {k: v for k, v in spec["config"].items()
                                 if k not in ("pose_sync", "pose_sync_contest", "pose_sync_pose", "pose_map_orientation")}}
    assert run_label(before) == "snk[pose_sync=off]"
    support = plan_run("synthetic", "snk", {"pose_sync_trust": "support"}, out=tmp_path).spec
    assert run_label(support) == "snk[pose_sync_trust=support]" and support["pose_sync_rule"] != spec["pose_sync_rule"]
    oracle = plan_run("synthetic", "snk", {"align": "oracle"}, out=tmp_path).spec
    assert run_label(oracle) == "snk[align=oracle]" and "pose_sync" not in oracle["config"]


def test_where_a_contest_can_start_the_collection_contests_the_choice_instead_of_replacing_it(tmp_path):
    """Under the upright prior a contest can start: with `pose_sync_contest=on` (the default under the
    fitted pose) the collection's candidate and the rule's choice are both fitted and the run's
    contest_pick decides; with `off` (the default under the ZoomOut maps' pose, the regime's default) the
    candidate replaces the choice with no contest. Without a prior, where the rule itself holds no
    contest, the collection's contest is the default too and brings its contest_pick."""
    from eval.align import align_source, auto_hypotheses, rotated
    from eval.runner import plan_run
    from eval.shapes import Shape
    from eval.synthetic import make_shape
    from reports.tables import run_label

    verts, faces, _ = make_shape("blob_00")
    s1, s2 = Shape("a", verts, faces), rotated(Shape("b", verts, faces), _about([1.0, 0.0, 0.0], 180.0))
    info = auto_hypotheses(s1, s2, "upright")
    cands = {k: np.asarray(c["rotation"]) for k, c in info["align_candidates"].items()}
    choice = info["align_choice"]
    other = max(cands, key=lambda k: angle_between(cands[k], cands[choice]))
    assert angle_between(cands[other], cands[choice]) > SYNC_FAR_DEG
    sync = {"rotations": {"b": cands[other], "a": np.eye(3)}, "agreement": {"a": 1.0, "b": 1.0},
            "support": {"a": 1.0, "b": 1.0}}
    *_, replaced = align_source("auto", s1, s2, {}, "upright", sync=sync)
    assert replaced["align_choice"] == other and replaced["align_contest"] == []
    assert replaced["align_sync"]["applied"] and not replaced["align_sync"]["contested"]
    *_, contested = align_source("auto", s1, s2, {}, "upright", sync=sync, sync_contest=True)
    assert contested["align_choice"] == other and {other, choice} <= set(contested["align_contest"])
    assert contested["align_sync"]["contested"]

    upright = plan_run("synthetic", "snk", {"align": "auto", "align_prior": "upright", "pose_sync_pose": "fitted"},
                       out=tmp_path)
    assert upright.cfg["pose_sync_contest"] == "on" and "pose_sync_contest" not in run_label(upright.spec)
    before = {**upright.spec, "config": {k: v for k, v in upright.cfg.items() if k != "pose_sync_contest"}}
    assert "pose_sync_contest=off" in run_label(before)
    # under the ZoomOut maps' pose (the default there) the collection replaces a far choice uncontested
    zoomout = plan_run("synthetic", "snk", {"align": "auto", "align_prior": "upright"}, out=tmp_path)
    assert zoomout.cfg["pose_sync_pose"] == "zoomout" and zoomout.cfg["pose_sync_contest"] == "off"
    assert "pose_sync_contest" not in run_label(zoomout.spec) and zoomout.cfg["contest_pick"] == "orientation"
    zoomout_on = plan_run("synthetic", "snk", {"align": "auto", "align_prior": "upright", "pose_sync_contest": "on"},
                          out=tmp_path)
    assert zoomout_on.rdir != zoomout.rdir and run_label(zoomout_on.spec) == "snk[align_prior=upright,pose_sync_contest=on]"
    free = plan_run("synthetic", "snk", {"align": "auto", "align_prior": "none"}, out=tmp_path)
    assert free.cfg["pose_sync_contest"] == "on" and free.cfg["contest_pick"] == "orientation"
    assert run_label(free.spec) == "snk[align_prior=none]"
    old = {**free.spec, "config": {k: v for k, v in free.cfg.items() if k not in ("pose_sync_contest", "contest_pick")}}
    assert run_label(old) == "snk[align_prior=none,pose_sync_contest=off]"
    free_info = auto_hypotheses(s1, s2, "none")
    free_cands = {k: np.asarray(c["rotation"]) for k, c in free_info["align_candidates"].items()}
    far = max(free_cands, key=lambda k: angle_between(free_cands[k], free_cands[free_info["align_choice"]]))
    free_sync = {**sync, "rotations": {"b": free_cands[far], "a": np.eye(3)}}
    *_, free_contest = align_source("auto", s1, s2, {}, "none", sync=free_sync, sync_contest=True)
    assert free_contest["align_sync"]["applied"] and free_contest["align_sync"]["contested"]
    assert {far, free_info["align_choice"]} <= set(free_contest["align_contest"])
    with pytest.raises(ValueError, match="pose_sync_contest"):
        plan_run("synthetic", "snk", {"align": "auto", "pose_sync_contest": "maybe"}, out=tmp_path)


def test_without_a_prior_a_run_trusts_the_shapes_support_by_default(tmp_path):
    """Arbitrary poses (no prior) default to `pose_sync_trust=support`, the rule text says so, and a run
    from before that default is labelled `pose_sync_trust=both`; data stored upright keep `both`, and a
    run without the synchronisation has no trust at all."""
    from eval.runner import plan_run
    from reports.tables import run_label

    spec = plan_run("synthetic", "snk", {"align_prior": "none"}, out=tmp_path).spec
    assert spec["config"]["pose_sync_trust"] == "support" and spec["pose_sync_rule"] == sync_rule("support")
    assert run_label(spec) == "snk[align_prior=none]"
    before = {**spec, "config": {k: v for k, v in spec["config"].items() if k != "pose_sync_trust"}}
    assert run_label(before) == "snk[align_prior=none,pose_sync_trust=both]"
    asked = plan_run("synthetic", "snk", {"align_prior": "none", "pose_sync_trust": "both"}, out=tmp_path).spec
    assert asked["pose_sync_rule"] == sync_rule("both") and run_label(asked) == run_label(before)
    upright = plan_run("synthetic", "snk", out=tmp_path).spec
    assert "pose_sync_trust" not in upright["config"] and upright["pose_sync_rule"] == sync_rule("both")
    off = plan_run("synthetic", "snk", {"align_prior": "none", "pose_sync": "off"}, out=tmp_path).spec
    assert "pose_sync_trust" not in off["config"] and "pose_sync_rule" not in off


def _noisy_fits(n_shapes: int, noise_deg: float, seed: int = 0, tilt_deg: float = 40.0):
    """Pairs of shapes with true rotations A_i stored facing one way (within `tilt_deg` of the identity):
    every pair chose the stored pose, and its rigid fit is the true relative rotation with `noise_deg`
    of error about a random axis, as a fit through a descriptor map is."""
    rng = np.random.default_rng(seed)
    A = [_about(rng.normal(size=3), rng.uniform(0.0, tilt_deg)) for _ in range(n_shapes)]
    records = {}
    for s in range(n_shapes):
        for t in range(s + 1, n_shapes):
            true = A[s] @ A[t].T
            fit = true @ _about(rng.normal(size=3), noise_deg)
            records[f"{s}__{t}"] = {"source": f"s{s}", "target": f"s{t}", "choice": "none", "true": true,
                                    "candidates": {"none": np.eye(3).tolist(), "fit": fit.tolist()}}
    return records


def test_fitted_rotations_average_the_pairs_fits_closer_than_any_one_fit():
    """Each pair's fit is 15 degrees off and every pair kept the stored pose: the collection's choices say
    nothing, while one rotation a shape refitted to the fits is within a few degrees of every pair's
    truth (the errors average over a shape's pairs)."""
    from eval.pose_sync import fitted_pose, fitted_rotations

    records = _noisy_fits(14, 15.0)
    sync = synchronise_collection(records)
    fitted = fitted_rotations(records, sync)
    assert set(fitted) == {f"s{i}" for i in range(14)}
    off_fit, off_fitted = [], []
    for r in records.values():
        off_fit.append(angle_between(np.asarray(r["candidates"]["fit"]), r["true"]))
        off_fitted.append(angle_between(fitted_pose(r["source"], r["target"], {"fitted_rotations": fitted}), r["true"]))
    assert np.mean(off_fit) > 14.0  # the draw holds the noise it is meant to
    assert np.mean(off_fitted) < 6.0 and max(off_fitted) < 12.0
    assert fitted_pose("s0", "elsewhere", {"fitted_rotations": fitted}) is None


def test_fitted_rotations_leave_out_fits_far_from_what_the_shapes_imply():
    """A third of the pairs have a fit turned by 180 degrees about the long axis (a turned map's, in one
    direction): they are not kept, and the rest still give every pair its pose within a few degrees."""
    from eval.pose_sync import fitted_pose, fitted_rotations

    records = _noisy_fits(14, 8.0, seed=1, tilt_deg=30.0)
    rng = np.random.default_rng(2)
    for r in records.values():
        if rng.random() < 0.33:
            r["candidates"]["fit"] = (np.asarray(r["candidates"]["fit"]) @ _about([0.0, 0.0, 1.0], 180.0)).tolist()
    sync = synchronise_collection(records)
    fitted = {"fitted_rotations": fitted_rotations(records, sync)}
    off = [angle_between(fitted_pose(r["source"], r["target"], fitted), r["true"]) for r in records.values()]
    assert np.mean(off) < 5.0 and max(off) < 10.0


def test_under_fitted_poses_the_collection_s_rotation_replaces_a_near_choice_and_contests_a_far_one(tmp_path):
    """`pose_sync_pose=fitted`: the pair gets the candidate `collection` (scored and recorded beside the
    others); within SYNC_FAR_DEG of the rule's choice it replaces it, farther it contests it where the
    collection contests; a shape without a fitted rotation leaves the rule's choice. On data stored upright
    it was the default between `candidate` (runs from before it are labelled so) and `zoomout`, and it
    is contested there by default; without a prior the default stays `candidate`, the run key as before,
    and a run that sets `fitted` is labelled.
    An unknown value is an error."""
    from eval.align import align_source, auto_hypotheses
    from eval.runner import plan_run
    from eval.shapes import Shape
    from eval.synthetic import make_shape
    from reports.tables import run_label

    verts, faces, _ = make_shape("blob_00")
    s1, s2 = Shape("a", verts, faces), Shape("b", verts, faces)
    rule = auto_hypotheses(s1, s2, "upright")["align_choice"]
    near, far = _about([0.0, 0.0, 1.0], 20.0), _about([0.0, 0.0, 1.0], 120.0)
    for R, contested in ((near, False), (far, True)):
        sync = {"rotations": {}, "agreement": {}, "fitted_rotations": {"b": R, "a": np.eye(3)}}
        _, posed, info = align_source("auto", s1, s2, {}, "upright", sync=sync, sync_contest=True, sync_pose="fitted")
        assert info["align_choice"] == "collection" and np.allclose(info["align_rotation"], R)
        assert set(info["align_candidates"]["collection"]) == {"score", "degrees_from_stored", "rotation"}
        assert info["align_sync"]["rule_choice"] == rule and info["align_sync"]["contested"] == contested
        assert (set(info["align_contest"]) >= {"collection", rule}) if contested else info["align_contest"] == []
        assert np.allclose(posed.verts, s2.verts_unit @ R)
    _, _, alone = align_source("auto", s1, s2, {}, "upright", sync={"fitted_rotations": {"a": np.eye(3)}},
                               sync_pose="fitted")
    assert alone["align_choice"] == rule and "align_sync" not in alone

    free = plan_run("synthetic", "snk", {"align_prior": "none"}, out=tmp_path)
    assert "pose_sync_pose" not in free.cfg
    fitted = plan_run("synthetic", "snk", {"align_prior": "none", "pose_sync_pose": "fitted"}, out=tmp_path)
    assert fitted.rdir != free.rdir and run_label(fitted.spec) == "snk[align_prior=none,pose_sync_pose=fitted]"
    candidate = plan_run("synthetic", "snk", {"align_prior": "none", "pose_sync_pose": "candidate"}, out=tmp_path)
    assert run_label(candidate.spec) == "snk[align_prior=none]"
    facing = plan_run("synthetic", "snk", {"pose_sync_pose": "fitted"}, out=tmp_path)  # stored upright, as FAUST_r
    assert facing.cfg["pose_sync_contest"] == "on" and run_label(facing.spec) == "snk[pose_sync_pose=fitted]"
    before = {**facing.spec, "config": {k: v for k, v in facing.cfg.items() if k != "pose_sync_pose"}}
    assert run_label(before) == "snk[pose_sync_pose=candidate]"
    with pytest.raises(ValueError, match="pose_sync_pose"):
        plan_run("synthetic", "snk", {"pose_sync_pose": "maybe"}, out=tmp_path)


def test_canonical_turns_agree_with_the_pairs_and_mend_the_pairs_that_chose_a_turn():
    """`pose_sync_pose=canonical`: shapes whose canonical frames are exact up to a half-turn each (the sign
    ambiguity of principal axes), pairs whose choices lie 10 degrees from the truth, a fifth of them turned
    by a half-turn about a canonical axis and a few at random poses (no vote): every pair gets its true
    relative pose, to rounding, and a choice farther than CANONICAL_VOTE_DEG from every relative turn does
    not vote."""
    from eval.pose_sync import CANONICAL_VOTE_DEG, HALF_TURN_SIGNS, canonical_rotations

    rng = np.random.default_rng(3)
    n = 10
    A = [random_rotation(rng) for _ in range(n)]  # each shape's true pose in the common frame
    turns = rng.integers(0, 4, n)
    frames = {f"s{i}": A[i] @ np.diag(HALF_TURN_SIGNS[turns[i]]) for i in range(n)}  # what the shape's axes give
    records, voting, turned = {}, 0, 0
    for s in range(n):
        for t in range(s + 1, n):
            true = A[s] @ A[t].T
            k = len(records)
            if k % 5 == 1:
                turned += 1
                choice = frames[f"s{s}"] @ np.diag(HALF_TURN_SIGNS[rng.integers(1, 4)]) @ frames[f"s{s}"].T @ true
            elif k % 11 == 3:
                choice = true @ _about(rng.normal(size=3), 90.0)
            else:
                choice = true @ _about(rng.normal(size=3), 10.0)
            voting += min(angle_between(frames[f"s{s}"] @ np.diag(h) @ frames[f"s{t}"].T, choice)
                          for h in HALF_TURN_SIGNS) < CANONICAL_VOTE_DEG
            records[f"{s}__{t}"] = {"source": f"s{s}", "target": f"s{t}", "choice": "fit",
                                    "candidates": {"fit": choice.tolist()}}
    assert turned == 9
    out = canonical_rotations(records, frames)
    assert out["votes"] == voting < len(records) and out["agreeing"] <= out["votes"]
    for r in records.values():
        rel = np.asarray(out["rotations"][r["source"]]) @ np.asarray(out["rotations"][r["target"]]).T
        s, t = int(r["source"][1:]), int(r["target"][1:])
        assert angle_between(rel, A[s] @ A[t].T) < 1e-5
    # the turns are what each frame lacks, up to one turn of all shapes
    rel_turns = {i: int(turns[i]) ^ out["turns"][f"s{i}"] for i in range(n)}
    assert len(set(rel_turns.values())) == 1


def test_a_run_under_canonical_poses_stores_the_turns_and_poses_each_pair_from_them(tmp_path):
    """The split's canonical rotations are stored in `pose_sync.json` and each row takes the candidate
    `collection` from them; the rule is in the run key, and the run is labelled."""
    from eval import store
    from eval.runner import execute, plan_run
    from reports.tables import run_label

    plan = plan_run("synthetic", "nn-xyz", {"align": "auto", "align_prior": "none", "pose_sync_pose": "canonical"},
                    pairs=2, out=tmp_path)
    assert "canonical_rule" in plan.spec
    assert run_label(plan.spec) == "nn-xyz[align=auto,align_prior=none,pose_sync_pose=canonical]"
    execute(plan, progress=False)
    stored = json.loads((plan.rdir / "pose_sync.json").read_text())
    assert len(stored["canonical_rotations"]) == len(stored["canonical_turns"]) == 6
    assert stored["canonical_votes"][0] >= stored["canonical_votes"][1] > 0
    A = {k: np.asarray(v) for k, v in stored["canonical_rotations"].items()}
    for row in store.load_rows(plan.rdir):
        info = row["info"]
        assert info["align_sync"]["pose"] == "canonical"
        a, b = row["pair_id"].split("__")
        assert np.allclose(info["align_candidates"]["collection"]["rotation"], A[b] @ A[a].T)


def test_under_canonical_far_a_near_choice_stands_and_a_far_one_meets_the_canonical_pose(tmp_path):
    """`pose_sync_pose=canonical-far`: within SYNC_FAR_DEG of the canonical pose the rule's choice is
    posed as without the collection (the canonical pose recorded, not applied); farther, the canonical
    pose contests it where the collection contests, and replaces it where it does not. `canonical`
    replaces the near choice."""
    from eval.align import align_source, auto_hypotheses
    from eval.shapes import Shape
    from eval.synthetic import make_shape

    verts, faces, _ = make_shape("blob_00")
    s1, s2 = Shape("a", verts, faces), Shape("b", verts, faces)
    rule = auto_hypotheses(s1, s2, "none")["align_choice"]
    _, alone, _ = align_source("auto", s1, s2, {}, "none")
    R_rule = np.asarray(auto_hypotheses(s1, s2, "none")["align_candidates"][rule]["rotation"])
    near, far = R_rule @ _about([0.0, 0.0, 1.0], 20.0), R_rule @ _about([0.0, 0.0, 1.0], 120.0)
    for R, contest in ((near, True), (far, True), (far, False)):
        sync = {"rotations": {}, "agreement": {}, "canonical_rotations": {"b": R, "a": np.eye(3)}}
        _, posed, info = align_source("auto", s1, s2, {}, "none", sync=sync, sync_contest=contest, sync_pose="canonical-far")
        assert info["align_sync"]["pose"] == "canonical-far"
        if R is near:
            assert info["align_choice"] == rule and not info["align_sync"]["applied"] and info["align_contest"] == []
            assert np.allclose(posed.verts, alone.verts)  # the pose a run without the collection gives
            _, _, replaced = align_source("auto", s1, s2, {}, "none", sync=sync, sync_contest=True, sync_pose="canonical")
            assert replaced["align_choice"] == "collection"
        else:
            assert info["align_choice"] == "collection" and info["align_sync"]["applied"]
            assert info["align_sync"]["contested"] == contest
            assert (set(info["align_contest"]) >= {"collection", rule}) if contest else info["align_contest"] == []
    from eval.runner import plan_run
    from reports.tables import run_label

    plan = plan_run("synthetic", "snk", {"align_prior": "none", "pose_sync_pose": "canonical-far"}, out=tmp_path)
    assert "canonical_rule" in plan.spec and run_label(plan.spec) == "snk[align_prior=none,pose_sync_pose=canonical-far]"


def test_a_protocol_whose_shapes_share_principal_axes_defaults_to_the_canonical_pose(tmp_path, monkeypatch):
    """`shared_principal_axes = true` in a protocol (SMAL_r) makes `canonical-far` the collection's pose of
    an `auto` run without a prior: the run key is that of the run setting it, and it is labelled plainly;
    a run from before, which posed the collection by `candidate`, is labelled so. With a prior, or
    without the collection, or on a protocol without the key, the defaults are unchanged."""
    from eval.runner import plan_run
    from reports.tables import run_label

    text = (Path(__file__).resolve().parents[1] / "protocols" / "synthetic.toml").read_text()
    assert "pre_aligned = true" in text
    protos = tmp_path / "protocols"
    protos.mkdir()
    (protos / "axes.toml").write_text(text.replace('name = "synthetic"', 'name = "axes"').replace(
        'aliases = ["demo"]', "aliases = []").replace("pre_aligned = true", "pre_aligned = false\nshared_principal_axes = true"))
    monkeypatch.setenv("SNK_BENCH_PROTOCOLS", str(protos))
    out = tmp_path / "results"
    default = plan_run("axes", "snk", out=out)
    assert default.cfg["align_prior"] == "none" and default.cfg["pose_sync_pose"] == "canonical-far"
    assert "canonical_rule" in default.spec and run_label(default.spec) == "snk"
    assert default.rdir == plan_run("axes", "snk", {"pose_sync_pose": "canonical-far"}, out=out).rdir
    before = {**default.spec, "config": {k: v for k, v in default.cfg.items() if k != "pose_sync_pose"}}
    assert run_label(before) == "snk[pose_sync_pose=candidate]"
    candidate = plan_run("axes", "snk", {"pose_sync_pose": "candidate"}, out=out)
    assert candidate.rdir != default.rdir and run_label(candidate.spec) == "snk[pose_sync_pose=candidate]"
    assert run_label(plan_run("axes", "snk", {"pose_sync_pose": "canonical"}, out=out).spec) == "snk[pose_sync_pose=canonical]"
    facing = plan_run("axes", "snk", {"align_prior": "facing"}, out=out)
    assert facing.cfg["pose_sync_pose"] == "zoomout" and run_label(facing.spec) == "snk[align_prior=facing]"
    off = plan_run("axes", "snk", {"pose_sync": "off"}, out=out)
    assert "pose_sync_pose" not in off.cfg and run_label(off.spec) == "snk[pose_sync=off]"
    free = plan_run("synthetic", "snk", {"align_prior": "none"}, out=out)
    assert "pose_sync_pose" not in free.cfg and run_label(free.spec) == "snk[align_prior=none]"


def _oracle_records(data_root, dataset: str, limit: int = 600):
    """Training pairs whose only candidate is the oracle rotation, and the shapes' canonical frames."""
    from eval import datasets as ds
    from eval.align import canonical_frame, oracle_rotation
    from protocols import get_protocol

    entry = get_protocol(dataset)
    pairs = ds.all_pairs(entry, data_root, "train")[0]
    if len(pairs) > limit:
        pairs = [pairs[i] for i in np.random.default_rng(0).choice(len(pairs), limit, replace=False)]
    names = sorted({s for p in pairs for s in (p.shape1, p.shape2)})
    shapes = {n: ds.load_shape(entry, data_root, n) for n in names}
    records = {p.id: {"source": p.shape2, "target": p.shape1, "choice": "oracle", "candidates": {
        "oracle": oracle_rotation(shapes[p.shape1].verts_unit, shapes[p.shape2].verts_unit, ds.pair_truth(entry, data_root, p))}}
        for p in pairs}
    return records, {n: canonical_frame(s.verts_unit) for n, s in shapes.items()}


def test_smal_r_principal_axes_correspond_up_to_a_half_turn_a_shape_and_scape_r_s_do_not(data_root):
    """Why `pose_sync_pose=canonical` is for SMAL_r's animals and not for people: fed the true relative
    poses, one half-turn a shape of its canonical frame poses 99.4 % of SMAL_r's 496 training pairs within
    30 degrees of the truth (median 8.4), and 62 % of 600 of SCAPE_r's."""
    from eval.pose_sync import canonical_rotations

    share = {}
    for dataset in ("smal", "scape"):
        records, frames = _oracle_records(data_root, dataset)
        A = canonical_rotations(records, frames)["rotations"]
        off = [angle_between(A[r["source"]] @ A[r["target"]].T, r["candidates"]["oracle"]) for r in records.values()]
        share[dataset] = float(np.mean(np.asarray(off) < 30.0))
    assert share["smal"] >= 0.97 and share["scape"] <= 0.8, share


def _turn_info(degrees: dict, orientation: dict, errors: dict | None = None) -> dict:
    """A contested row's info as the half-turn vote reads it: each hypothesis's degrees from the
    collection's pose, its map's orientation score and its error."""
    return {"align_contest": list(degrees), "align_contest_collection_deg": degrees,
            "align_contest_diagnostics": {h: {"orientation": o, "distortion": 0.03} for h, o in orientation.items()},
            "align_contest_errors_x100": errors or dict.fromkeys(degrees, 1.0),
            "align_choice": max(orientation, key=orientation.get)}


def test_a_pair_votes_for_the_side_of_its_best_oriented_hypothesis():
    from eval.pose_sync import turn_vote

    three = _turn_info({"fit-trimmed": 10.0, "fit": 3.0, "fit-turn0": 176.0}, {"fit-trimmed": 0.90, "fit": 0.93, "fit-turn0": 0.92})
    assert turn_vote(three) == ("fit", "fit-turn0", 1)
    assert turn_vote(_turn_info({"fit": 178.0, "fit-turn0": 2.0}, {"fit": 0.95, "fit-turn0": 0.91})) == ("fit-turn0", "fit", -1)
    # no half-turn in the contest, one side empty, a tie, or no record of the collection: no vote
    assert turn_vote(_turn_info({"none": 0.0, "fit": 150.0}, {"none": 0.9, "fit": 0.8})) is None
    assert turn_vote(_turn_info({"fit": 5.0, "fit-turn0": 60.0}, {"fit": 0.9, "fit-turn0": 0.8})) is None
    assert turn_vote(_turn_info({"fit": 5.0, "fit-turn0": 175.0}, {"fit": 0.9, "fit-turn0": 0.9})) is None
    bare = _turn_info({"fit": 5.0, "fit-turn0": 175.0}, {"fit": 0.9, "fit-turn0": 0.8})
    bare.pop("align_contest_collection_deg")
    assert turn_vote(bare) is None


def test_the_collection_degrees_come_from_the_rows_candidates_where_not_stored():
    from eval.pose_sync import collection_degrees

    turn = _about([0, 0, 1], 180.0)
    info = {"align_contest": ["fit", "fit-turn0"], "align_sync": {"collection_choice": "fit-trimmed"},
            "align_candidates": {"fit": {"rotation": np.eye(3).tolist()},
                                 "fit-turn0": {"rotation": turn.tolist()},
                                 "fit-trimmed": {"rotation": _about([1, 0, 0], 10.0).tolist()}}}
    degrees = collection_degrees(info)
    assert set(degrees) == {"fit", "fit-turn0"}
    assert degrees["fit"] == pytest.approx(10.0) and degrees["fit-turn0"] > 170.0
    assert collection_degrees({**info, "align_sync": {}}) is None


def test_the_half_turn_vote_mends_the_pairs_whose_own_scores_point_the_wrong_way():
    """Ten shapes, three of them turned in the collection's pose: a pair is on the collection's side
    exactly when its two shapes agree. Every pair's orientation score favours the right side except on
    a fifth of the pairs, drawn at random; the vote over all pairs picks the right side on every pair,
    and the signs it finds are the planted ones up to one flip of all."""
    from eval.pose_sync import voted_picks, vote_turns

    rng = np.random.default_rng(3)
    sign = {f"s{i}": (-1 if i in (2, 5, 7) else 1) for i in range(10)}
    names = sorted(sign)
    infos, right, misled = {}, {}, 0
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            keep = sign[a] * sign[b] > 0
            good, bad = 0.90 + 0.05 * rng.random(), 0.85 + 0.05 * rng.random()
            lie = rng.random() < 0.2
            misled += lie
            if lie:
                good, bad = bad, good
            o_near, o_far = (good, bad) if keep else (bad, good)
            pid = f"{a}__{b}"
            infos[pid] = _turn_info({"fit": 4.0, "fit-turn0": 177.0}, {"fit": o_near, "fit-turn0": o_far},
                                    {"fit": 3.0 if keep else 55.0, "fit-turn0": 55.0 if keep else 3.0})
            right[pid] = "fit" if keep else "fit-turn0"
    assert misled >= 6  # the draw misleads as many pairs as it is meant to
    own = {pid: info["align_choice"] for pid, info in infos.items()}
    assert sum(own[p] != right[p] for p in right) == misled
    assert voted_picks(infos) == right
    signs = vote_turns({tuple(p.split("__")): (1 if right[p] == "fit" else -1) for p in right})
    assert len({signs[s] * sign[s] for s in names}) == 1


def test_on_its_side_a_voting_pair_keeps_the_pose_its_alignment_chose_before_the_contest():
    """A three-way contest (the collection's candidate first, the rule's fit, its half-turn) where the
    rule's fit scores a little higher than the collection's candidate on the same side: the vote settles
    the side, and on it the pair keeps the pose chosen before the contest, not the higher score. Where
    that pose lies on the other side, the side's best-oriented hypothesis is kept."""
    from eval.pose_sync import side_pick, turn_settlement

    degrees = {"fit-trimmed": 0.0, "fit": 40.0, "fit-turn0": 176.0}
    three = _turn_info(degrees, {"fit-trimmed": 0.921, "fit": 0.922, "fit-turn0": 0.80},
                       {"fit-trimmed": 2.0, "fit": 11.0, "fit-turn0": 50.0})
    assert three["align_contest"][0] == "fit-trimmed" and three["align_choice"] == "fit"
    others = {p: _turn_info({"fit": 3.0, "fit-turn0": 177.0}, {"fit": 0.95, "fit-turn0": 0.80})
              for p in ("a__c", "b__c")}
    settled = turn_settlement({"a__b": three, **others})
    assert settled["votes"]["a__b"] == 1 and settled["kept"]["a__b"] == "fit-trimmed"
    assert settled["kept"]["a__c"] == settled["kept"]["b__c"] == "fit"
    assert side_pick(three, True, "fit") == "fit-trimmed"
    assert side_pick(three, False, "fit-turn0") == "fit-turn0"
    turned_first = {**three, "align_contest": ["fit-turn0", "fit-trimmed", "fit"]}
    assert side_pick(turned_first, True, "fit") == "fit" and side_pick(turned_first, False, "fit-turn0") == "fit-turn0"


def test_the_contest_readoff_gives_the_half_turn_votes_mean(bench_script):
    """Four shapes, every pair's scores for the collection's side but a__b's (by 0.01): the other five
    pairs keep all four shapes' poses, so the vote keeps a__b's too, where its own score turned it."""
    def row(pid, o_fit, o_turn, e_fit, e_turn):
        info = _turn_info({"fit": 3.0, "fit-turn0": 177.0}, {"fit": o_fit, "fit-turn0": o_turn},
                          {"fit": e_fit, "fit-turn0": e_turn})
        info["align_contest_objectives"] = {"fit": 50.0, "fit-turn0": 49.0}
        return {"pair_id": pid, "mean_error_x100": info["align_contest_errors_x100"][info["align_choice"]], "info": info}

    rows = [row("a__b", 0.90, 0.91, 2.0, 50.0)] + [row(p, 0.95, 0.80, 3.0, 40.0)
                                                   for p in ("a__c", "a__d", "b__c", "b__d", "c__d")]
    r = bench_script("pose_gap").contest_readoff(rows)
    assert r["orientation"]["mean"] == pytest.approx((50 + 5 * 3) / 6) and r["orientation"]["better"] == 5
    assert r["half-turn vote"]["mean"] == pytest.approx((2 + 5 * 3) / 6) and r["half-turn vote"]["better"] == 6
    # scored on a__b alone, the vote still hears the other five pairs
    alone = bench_script("pose_gap").contest_readoff(rows, {"a__b"})
    assert alone["orientation"]["mean"] == pytest.approx(50.0) and alone["half-turn vote"]["mean"] == pytest.approx(2.0)
    assert alone["half-turn vote"]["contests"] == 1


def _nn_with_objective(shape1, shape2, cfg):
    """A matcher that maps each source vertex to the nearest target vertex in the pose it is given."""
    from scipy.spatial import cKDTree

    dist, p2p_21 = cKDTree(shape1.verts_unit).query(shape2.verts_unit)
    return {"p2p_21": p2p_21, "info": {"objective": float(dist.mean())}}


def test_a_vote_run_settles_its_half_turn_contests_and_rewrites_the_rows_it_changes(tmp_path, bench_script):
    """`contest_pick=vote` on the synthetic set with a nearest-neighbour matcher: on two of its 15 pairs
    the orientation score keeps the half-turn (error near 45 against 3-10 for the other side); the run's
    vote over all 15 keeps the collection's side there. Each row is then the row the pair would have
    stored had it picked that hypothesis itself (its map, errors, summary and diagnostics), the run's
    other rows are the orientation run's, and settling again changes nothing."""
    from eval import store
    from eval.matchers import MATCHERS, register
    from eval.runner import execute, plan_run

    register("test-vote-nn", {"align": "auto"}, "a test matcher")(_nn_with_objective)
    sets = {"align_prior": "none", "pose_contest": "turns"}
    try:
        plans = {pick: plan_run("synthetic", "test-vote-nn", {**sets, "contest_pick": pick}, out=tmp_path / pick)
                 for pick in ("orientation", "vote")}
        summaries = {pick: execute(plan, progress=False) for pick, plan in plans.items()}
        rows = {pick: {r["pair_id"]: r for r in store.load_rows(plan.rdir)} for pick, plan in plans.items()}
        files = {p.name: p.read_bytes() for p in (plans["vote"].rdir / "pairs").iterdir()}
        execute(plans["vote"], progress=False)  # settled already: nothing is rewritten
        assert {p.name: p.read_bytes() for p in (plans["vote"].rdir / "pairs").iterdir()} == files
        with pytest.raises(ValueError, match="contest_pick=vote needs"):
            plan_run("synthetic", "test-vote-nn", {"align_prior": "none", "contest_pick": "vote"}, out=tmp_path)
    finally:
        MATCHERS.pop("test-vote-nn")
    settled = json.loads((plans["vote"].rdir / "turn_vote.json").read_text())
    assert len(rows["vote"]) == 15 and len(settled["votes"]) == 15
    assert settled["changed"] == {pid: ["fit-turn0", "fit"] for pid in ("blob_00__blob_04", "blob_03__blob_05")}
    for pid, row in rows["vote"].items():
        info, before = row["info"], rows["orientation"][pid]
        assert info["align_vote"]["kept"] == info["align_choice"] == "fit"
        assert info["align_contest_collection_deg"]["fit"] < 90 < info["align_contest_collection_deg"]["fit-turn0"]
        assert before["info"]["align_choice"] == ("fit-turn0" if pid in settled["changed"] else "fit")
        assert info["align_contest_errors_x100"] == pytest.approx(before["info"]["align_contest_errors_x100"], rel=1e-12)
        assert row["mean_error_x100"] == pytest.approx(info["align_contest_errors_x100"]["fit"], rel=1e-12)
        assert row["diagnostics"] == info["align_contest_diagnostics"]["fit"]
        assert info["objective"] == info["align_contest_objectives"]["fit"]
        arrays = store.load_arrays(plans["vote"].rdir, pid)
        assert np.array_equal(arrays["p2p_21"], arrays["p2p_21@fit"])
        assert 100 * arrays["errors"].mean() == pytest.approx(row["mean_error_x100"], rel=1e-5)
        if pid not in settled["changed"]:
            assert row["mean_error_x100"] == before["mean_error_x100"]
    # the two turned maps cost the orientation run about 5 points of its mean (measured 9.6 against 4.7)
    assert summaries["vote"]["mean_error_x100"] < summaries["orientation"]["mean_error_x100"] - 3.0
    # shipped, the rows keep the vote's record, and the read-off of the orientation run's shipped rows
    # gives the vote run's mean of pair means
    from eval.export import export_runs

    export_runs(store.read_runs(tmp_path / "vote"), tmp_path / "shipped", {})
    back = {r["pair_id"]: r["info"] for r in store.read_runs(tmp_path / "shipped")[0].ok}
    assert all(back[pid]["align_vote"] == row["info"]["align_vote"] for pid, row in rows["vote"].items())
    export_runs(store.read_runs(tmp_path / "orientation"), tmp_path / "shipped-orientation", {})
    readoff = bench_script("pose_gap").contest_readoff(store.read_runs(tmp_path / "shipped-orientation")[0].ok)
    mean_of_means = np.mean([r["mean_error_x100"] for r in rows["vote"].values()])
    assert readoff["half-turn vote"]["mean"] == pytest.approx(mean_of_means, rel=1e-5)


def test_the_shipped_vote_row_is_the_readoff_of_the_shipped_half_turn_contest_row(bench_script):
    """SHREC19_r rebuilt, all 310 test pairs: the shipped `contest_pick=vote` row refitted nothing but
    read the half-turn contest run's fits (`run --reuse`), so its mean of pair means is exactly what the
    vote reads off that run's shipped contest records, and every contested row carries its vote."""
    from pathlib import Path

    pg = bench_script("pose_gap")
    shipped = Path(__file__).resolve().parents[1] / "results"
    turns, vote = (next(iter(pg.labelled_runs(shipped, "SHREC19_r_rebuilt", label).values()))
                   for label in ("snk[pose_contest=turns]", "snk[contest_pick=vote,pose_contest=turns]"))
    readoff = pg.contest_readoff(turns.ok)
    assert len(vote.ok) == len(turns.ok) == 310
    assert np.mean([r["mean_error_x100"] for r in vote.ok]) == pytest.approx(readoff["half-turn vote"]["mean"], abs=1e-9)
    assert readoff["half-turn vote"]["mean"] < readoff["orientation"]["mean"] - 3  # 11.61 against 16.13
    contested = [r for r in vote.ok if r["info"].get("align_contest_errors_x100")]
    assert len(contested) == 310 and all(r["info"]["align_vote"]["kept"] == r["info"]["align_choice"] for r in contested)


def test_the_zoomout_pose_fits_only_maps_facing_the_right_side_and_zero_gives_the_former_run(tmp_path):
    """`pose_map_orientation` (default 0.75 under the ZoomOut maps' pose): the collection's rotations are
    fitted on the ZoomOut maps whose stored orientation check reaches it. A map mirrored on the whole
    shape (orientation near 0) is left out of the fits, and the rotations are those the direct maps give;
    0 fits every map and gives the run key of runs from before the option, which are
    labelled so; the option is checked."""
    from eval import map_sync, store
    from eval.datasets import all_pairs, load_shape
    from eval.pose_sync import angle_between
    from eval.runner import map_collection, plan_run
    from reports.tables import run_label

    plan = plan_run("synthetic", "nn-xyz", {"align": "auto"}, pairs=1, out=tmp_path)
    assert plan.cfg["pose_map_orientation"] == 0.75
    zero = plan_run("synthetic", "nn-xyz", {"align": "auto", "pose_map_orientation": 0}, pairs=1, out=tmp_path)
    assert "pose_map_orientation" not in zero.cfg and zero.rdir != plan.rdir
    before = {**plan.spec, "config": {k: v for k, v in plan.spec["config"].items() if k != "pose_map_orientation"}}
    assert store.run_dir(tmp_path, before) == zero.rdir
    assert run_label(zero.spec) == "nn-xyz[align=auto,pose_map_orientation=0]" and run_label(plan.spec) == "nn-xyz[align=auto]"
    for bad in (1.5, -0.1, "high", True):
        with pytest.raises(ValueError, match="pose_map_orientation"):
            plan_run("synthetic", "nn-xyz", {"align": "auto", "pose_map_orientation": bad}, out=tmp_path)
    with pytest.raises(ValueError, match="pose_map_orientation"):
        plan_run("synthetic", "nn-xyz", {"align": "auto", "pose_sync_pose": "fitted", "pose_map_orientation": 0.5}, out=tmp_path)

    shapes = ["blob_00", "blob_01", "blob_02", "blob_03"]
    graph = [p for p in all_pairs(plan.entry, plan.root, "test")[0] if {p.shape1, p.shape2} <= set(shapes)]
    options = dataclasses.replace(plan.options, progress=False)
    for p in (plan, zero):
        p.rdir.mkdir(parents=True)
    good = map_collection(plan, graph, options)
    zdir = plan.rdir / good["map_collection"]["run"]
    rows = {r["pair_id"]: r for r in store.load_rows(zdir)}
    assert min(r["diagnostics"]["orientation"] for r in rows.values()) > 0.75  # the synthetic maps are direct
    pid, row = sorted(rows.items())[0]  # one map mirrored through the source's x = 0 plane, as a leg swap is in part
    s1, s2 = load_shape(plan.entry, plan.root, row["shape1"]), load_shape(plan.entry, plan.root, row["shape2"])
    arrays = store.load_arrays(zdir, pid)
    from scipy.spatial import cKDTree
    mirror = cKDTree(s2.verts * [-1.0, 1.0, 1.0]).query(s2.verts)[1]
    arrays["p2p_21"] = np.asarray(arrays["p2p_21"])[mirror]
    from eval.diagnostics import orientation_score
    low = orientation_score(arrays["p2p_21"], s1.verts, s1.faces, s2.verts, s2.faces)
    assert low < 0.5
    store.write_pair(zdir, {**row, "diagnostics": {**row["diagnostics"], "orientation": low}}, arrays)
    kept = map_collection(plan, graph, options)
    every = map_collection(zero, graph, options)
    assert kept["map_collection"]["fitted"] == len(graph) - 1 and every["map_collection"]["fitted"] == len(graph)
    assert kept["map_collection"]["least_orientation"] == 0.75 and every["map_collection"]["least_orientation"] == 0.0
    verts = {n: load_shape(plan.entry, plan.root, n).verts for n in shapes}
    maps = {(r["shape2"], r["shape1"]): store.load_arrays(zdir, q)["p2p_21"] for q, r in rows.items()}
    mirrored = (row["shape2"], row["shape1"])
    rel = lambda rot, a, b: np.asarray(rot[a]) @ np.asarray(rot[b]).T  # noqa: E731
    for out, used in ((kept, {k: m for k, m in maps.items() if k != mirrored}), (every, maps)):
        expected = map_sync.collection_rotations(map_sync.map_fits(used, verts))
        assert max(angle_between(rel(out["map_rotations"], a, b), rel(expected, a, b)) for a, b in maps) < 1e-3  # degrees


def test_a_pose_collection_another_process_has_not_finished_stops_the_run_with_its_folder(tmp_path, monkeypatch):
    """The shared ZoomOut run of `pose_sync_pose=zoomout` with pairs still being computed elsewhere (here:
    none of them run) stops the run with a message naming that folder, rather than fit the shapes'
    rotations on a part of the maps."""
    from eval import runner
    from eval.datasets import all_pairs

    plan = runner.plan_run("synthetic", "nn-xyz", {"align": "auto"}, pairs=1, out=tmp_path)
    graph = all_pairs(plan.entry, plan.root, "test")[0][:3]
    monkeypatch.setattr(runner, "execute", lambda zplan, **_: None)
    with pytest.raises(RuntimeError, match=r"pose_collection.*0 of its 3 graph pairs"):
        runner.map_collection(plan, graph, dataclasses.replace(plan.options, progress=False))


def test_under_zoomout_poses_the_shapes_rotations_come_from_a_stored_zoomout_run_over_the_graph(tmp_path):
    """`pose_sync_pose=zoomout`: one rotation a shape refitted on the maps a zoomout[map_sync=pose] run
    keeps over the graph's pairs. That run is stored under the results folder's `pose_collection/` with
    the graph's pairs alone (not listed as a run of the results folder); a second call, and a run of other
    options on the same graph, read it back without fitting again; each pair then takes the candidate
    `collection` from those rotations. The rule and ZoomOut's configuration are in the run key, and the
    run is labelled."""
    from eval import map_sync, store
    from eval.align import align_source
    from eval.datasets import all_pairs, load_shape
    from eval.runner import map_collection, plan_run
    from eval.shapes import Shape
    from eval.synthetic import make_shape
    from reports.tables import run_label

    plan = plan_run("synthetic", "nn-xyz", {"align": "auto", "pose_sync_pose": "zoomout"}, pairs=1, out=tmp_path)
    assert "map_pose_rule" in plan.spec and "zoomout (collection's pose)" in plan.spec["helpers"]
    assert run_label(plan.spec) == "nn-xyz[align=auto]"  # the default on data stored upright, uncontested
    assert plan.rdir == plan_run("synthetic", "nn-xyz", {"align": "auto", "pose_sync_contest": "off"}, pairs=1,
                                 out=tmp_path).rdir
    assert plan.rdir != plan_run("synthetic", "nn-xyz", {"align": "auto", "pose_sync_pose": "fitted"}, pairs=1,
                                 out=tmp_path).rdir
    three = {"blob_00", "blob_01", "blob_02"}
    graph = [p for p in all_pairs(plan.entry, plan.root, "test")[0] if {p.shape1, p.shape2} <= three]
    options = dataclasses.replace(plan.options, progress=False)
    plan.rdir.mkdir(parents=True)  # as a run's folder is before its pose synchronisation, which names it from there
    out = map_collection(plan, graph, options)
    zdir = plan.rdir / out["map_collection"]["run"]
    rows = store.load_rows(zdir)
    assert sorted(r["pair_id"] for r in rows) == sorted(p.id for p in graph) and len(rows) == 3
    assert all(r["info"]["map_sync"]["rule"] == map_sync.POSE_RULE for r in rows)
    assert [d for d, _ in store.iter_runs(tmp_path)] == []  # nested: no run of the results folder
    maps = {(r["shape2"], r["shape1"]): store.load_arrays(zdir, r["pair_id"])["p2p_21"] for r in rows}
    verts = {n: load_shape(plan.entry, plan.root, n).verts for n in three}
    expected = map_sync.collection_rotations(map_sync.map_fits(maps, verts))
    assert set(out["map_rotations"]) == three
    assert all(np.allclose(out["map_rotations"][n], expected[n]) for n in three)
    assert zdir.resolve().is_relative_to((tmp_path / "pose_collection").resolve())
    written = {p.name: p.stat().st_mtime_ns for p in (zdir / "pairs").iterdir()}
    assert map_collection(plan, graph, options) == out
    other = plan_run("synthetic", "nn-xyz", {"align": "auto", "pose_sync_contest": "on"}, pairs=1, out=tmp_path)
    assert other.rdir != plan.rdir
    other.rdir.mkdir(parents=True)
    shared = map_collection(other, graph, options)
    assert (other.rdir / shared["map_collection"]["run"]).resolve() == zdir.resolve()
    assert shared["map_rotations"] == out["map_rotations"]
    assert {p.name: p.stat().st_mtime_ns for p in (zdir / "pairs").iterdir()} == written
    assert map_collection(plan, graph[:2], options)["map_collection"]["pairs"] == 2  # another graph: its own run

    v, f, _ = make_shape("blob_00")
    s1, s2 = Shape("a", v, f), Shape("b", v, f)
    R = _about([1.0, 0.0, 0.0], 30.0)
    _, posed, info = align_source("auto", s1, s2, {}, "upright", sync={"map_rotations": {"b": R, "a": np.eye(3)}},
                                  sync_pose="zoomout")
    assert info["align_choice"] == "collection" and info["align_sync"]["pose"] == "zoomout"
    assert np.allclose(posed.verts, s2.verts_unit @ R)
