"""The full-run shell scripts call `snk-bench run` once per dataset and method, with the options given;
the analysis scripts measure what they say."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def calls(tmp_path: Path, script: str, *args: str, env: dict | None = None) -> list[list[str]]:
    """Run a bench script with a stand-in `snk-bench` that logs its arguments; the logged calls."""
    log = tmp_path / "calls.txt"
    fake = tmp_path / "bin" / "snk-bench"
    fake.parent.mkdir()
    fake.write_text(f'#!/bin/sh\necho "$*" >> {log}\n')
    fake.chmod(0o755)
    path = f"{fake.parent}{os.pathsep}{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"
    subprocess.run(["bash", str(REPO / "bench" / script), *args], check=True, capture_output=True,
                   env={**os.environ, "PATH": path, "PYTHONPATH": str(REPO), **(env or {})})
    return [line.split() for line in log.read_text().splitlines()]


def test_ablations_script_runs_snk_then_every_registered_ablation_with_the_options(tmp_path):
    from snk.matcher import ABLATIONS

    got = calls(tmp_path, "snk_ablations.sh", "RES", "2", "5", "--", "--set", "align=oracle",
                env={"DATASETS": "faust smal"})
    methods = ["snk", *ABLATIONS]
    assert [(c[c.index("--dataset") + 1], c[c.index("--method") + 1]) for c in got] == \
        [(d, m) for d in ("faust", "smal") for m in methods]
    for c in got:
        assert c[0] == "run" and c[-2:] == ["--set", "align=oracle"]
        assert c[c.index("--pairs") + 1] == "5" and c[c.index("--results") + 1] == "RES"


def test_full_script_runs_the_sample_first_then_every_pair(tmp_path):
    got = calls(tmp_path, "snk_full.sh", "RES", "2", "10", env={"DATASETS": "faust scape"})
    runs = [c for c in got if c[0] == "run"]
    assert [("--pairs" in c, c[c.index("--dataset") + 1]) for c in runs] == \
        [(True, "faust"), (True, "scape"), (False, "faust"), (False, "scape")]
    assert all(c[-1] in ("--no-plot", "--retry-failed") for c in runs)  # no options given, none passed


def test_map_pose_measures_the_start_and_the_maps_pose_against_the_oracle(bench_script):
    """Through the true map the map's pose is the oracle's, and a start turned 30 degrees is 30 off."""
    from eval.align import rotation_angle

    angles = bench_script("map_pose").map_pose_angles
    rng = np.random.default_rng(3)
    x1 = rng.normal(size=(500, 3)) * [3.0, 1.5, 0.5]
    c, s = np.cos(np.radians(70)), np.sin(np.radians(70))
    Q = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    x2 = x1 @ Q  # the source, turned 70 degrees about z; Q.T brings it back
    idx = np.arange(len(x1))
    c30, s30 = np.cos(np.radians(30)), np.sin(np.radians(30))
    start = Q.T @ np.array([[1, 0, 0], [0, c30, -s30], [0, s30, c30]])
    assert abs(rotation_angle(Q.T.T @ start) - 30.0) < 1e-6
    a = angles(x1, x2, idx, {"idx1": idx, "idx2": idx}, start)
    assert a["map"] < 1e-4 and a["trimmed"] < 1e-4
    assert abs(a["start"] - 30.0) < 1e-4 and abs(a["move"] - 30.0) < 1e-4
    wrong = angles(x1, x2, rng.permutation(len(x1)), {"idx1": idx, "idx2": idx}, start)  # a random map
    assert wrong["map"] > 5.0


def test_turned_start_is_the_oracle_pose_turned_about_the_targets_long_axis(bench_script):
    """Through the true map, the start is exactly THETA degrees from the oracle pose, about the
    direction in which the target is longest, which the turn leaves in place."""
    from eval.align import oracle_rotation, rotation_angle

    mod = bench_script("turned_start")
    rng = np.random.default_rng(5)
    x1 = rng.normal(size=(400, 3)) * [0.4, 3.0, 1.0]  # longest along y
    c, s = np.cos(np.radians(50)), np.sin(np.radians(50))
    x2 = x1 @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    idx = np.arange(len(x1))
    truth = {"idx1": idx, "idx2": idx}
    R0 = oracle_rotation(x1, x2, truth)
    assert np.abs(abs(mod.long_axis(x1) @ [0, 1, 0]) - 1) < 1e-2
    for theta in (0.0, 40.0, 100.0):
        R = mod.turned_start(x1, x2, truth, theta)
        assert abs(rotation_angle(R0.T @ R) - theta) < 1e-4  # arccos near 1: 3e-6 at 0
        T = R0.T @ R
        assert np.allclose(mod.long_axis(x1) @ T, mod.long_axis(x1), atol=1e-9)  # the axis stays
    assert np.allclose(x2 @ mod.turned_start(x1, x2, truth, 0.0), x1, atol=1e-9)  # no turn: the oracle pose


def toy_collection(turn, **extra) -> list[dict]:
    """bench/pose_sync.py's collected rows of eight shapes under random rotations: every pair has the true
    relative rotation (`fit`), it turned by `turn()` (`turned`) and the stored pose (`none`) as candidates,
    and four pairs, no shape twice, chose the turned one."""
    from scipy.spatial.transform import Rotation

    A = Rotation.random(8, random_state=3).as_matrix()
    wrong = {(0, 1), (2, 3), (4, 5), (6, 7)}
    rows = []
    for s in range(8):
        for t in range(s + 1, 8):
            true = A[s] @ A[t].T
            rows.append({"dataset": "toy", "rotate": False, "pair": f"{s}__{t}", "source": f"s{s}", "target": f"s{t}",
                         "choice": "turned" if (s, t) in wrong else "fit", "oracle": true.tolist(), **extra,
                         "candidates": {"fit": true.tolist(), "turned": (true @ turn()).tolist(), "none": np.eye(3).tolist()}})
    return rows


def test_pose_sync_counts_the_poses_it_mends_and_breaks_against_the_oracle(bench_script):
    """Eight shapes, every pair with the true relative rotation and a half-turn of it among its
    candidates; four pairs chose the half-turn (no shape more than once). Against the oracle (the true
    rotation) the rule is 180 degrees off on those four and the synchronised choice on none."""
    from scipy.spatial.transform import Rotation

    mod = bench_script("pose_sync")
    rng = np.random.default_rng(2)

    def half_turn():
        axis = rng.normal(size=3)
        return Rotation.from_rotvec(np.pi * axis / np.linalg.norm(axis)).as_matrix()

    out = mod.summary(toy_collection(half_turn))
    assert int((out["off"]["rule"] > 90).sum()) == 4 and int((out["off"]["synchronised"] > 1).sum()) == 0
    assert out["applied"] == 4 and out["mended"] == 4 and out["broken"] == 0 and out["shapes"] == 8
    assert np.all(out["off"]["best candidate"] < 1e-3)
    assert np.all(out["off"]["fitted"] < 1e-3) and np.all(out["off"]["oracle synchronised"] < 1e-3)
    assert "canonical" not in out["off"]  # no frames stored and no such dataset: the line is left out

    # with each shape's canonical frame stored (its true rotation turned by a half-turn of its axes), the
    # canonical pose is the truth on every pair, the four turned choices outvoted
    from eval.pose_sync import HALF_TURN_SIGNS

    A = Rotation.random(8, random_state=3).as_matrix()  # toy_collection's rotations
    frames = {f"s{i}": (A[i] @ np.diag(HALF_TURN_SIGNS[i % 4])).tolist() for i in range(8)}
    rows = [{**r, "frames": {r["source"]: frames[r["source"]], r["target"]: frames[r["target"]]}}
            for r in toy_collection(half_turn)]
    assert np.all(mod.summary(rows)["off"]["canonical"] < 1e-3)


def test_pose_sync_contest_reads_each_thresholds_pick_off_the_contestants_fits(bench_script, tmp_path, capsys):
    """Eight upright shapes; four pairs chose the true rotation turned by 120 degrees, so the fitted pose
    lies 120 degrees from their choice and only they are in the band (100, 180]. Their contestants are the
    fitted pose, the rule's choice and the stored pose (the choice is turned past 45 degrees). Fits where
    the fitted pose gives 2 and the others 30, and the orientation favours the turned fit on one pair:
    contested (45 degrees) the orientation keeps 30 there, uncontested (150) the fitted pose stands."""
    import json

    from scipy.spatial.transform import Rotation

    from eval.pose_sync import angle_between, synchronise_collection

    mod = bench_script("pose_sync")
    turn = Rotation.from_rotvec(np.radians(120) * np.array([0.0, 1.0, 0.0])).as_matrix()
    rows = toy_collection(lambda: turn, prior="upright")
    sync = synchronise_collection({r["pair"]: r for r in rows})
    apart = mod.fitted_apart([dict(r, candidates=dict(r["candidates"])) for r in rows], sync)
    band = [(r, mod.contestants(r)) for r, deg in apart if 100.0 < deg <= 180.0]
    assert sorted(r["pair"] for r, _ in band) == ["0__1", "2__3", "4__5", "6__7"]
    for r, names in band:
        assert names == ["collection", "turned"] + (["none"] if mod.rule_contest(r) else [])
        assert angle_between(np.asarray(r["candidates"]["collection"]), np.asarray(r["oracle"])) < 1e-3
    fits = []
    for r, names in band:
        for name in names:
            bad = name != "collection"
            fits.append({"pair": r["pair"], "which": "band", "name": name, "error_x100": 30.0 if bad else 2.0,
                         "orientation": (0.95 if r["pair"] == "0__1" and name == "turned" else 0.5) if bad else 0.9,
                         "distortion": 0.05})
    (tmp_path / "rows.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (tmp_path / "fits.jsonl").write_text("".join(json.dumps(f) + "\n" for f in fits))
    capsys.readouterr()
    mod.contest(type("Args", (), {"file": str(tmp_path / "rows.jsonl"), "fits": [str(tmp_path / "fits.jsonl")],
                                  "thresholds": "45,150", "pick": "orientation"})())
    out = capsys.readouterr().out
    assert "4 pairs with every contestant fitted" in out
    assert [line.split()[-2:] for line in out.splitlines() if "mean error" in line or "contests held" in line] == \
        [["9.00", "2.00"], ["4", "0"]]


def test_turn_vote_runs_every_pair_among_shapes_spread_over_the_split(bench_script):
    from eval.datasets import Pair

    names = [f"m{i:02d}" for i in range(10)]
    pairs = [Pair("d", a, b, a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    chosen = bench_script("turn_vote").clique_pairs(pairs, 4)
    shapes = sorted({s for p in chosen for s in (p.shape1, p.shape2)})
    assert shapes == ["m00", "m03", "m06", "m09"] and len(chosen) == 6  # the ends and even steps between
    second = bench_script("turn_vote").clique_pairs(pairs, 3, outside=4)  # over m01 m02 m04 m05 m07 m08
    shapes = sorted({s for p in second for s in (p.shape1, p.shape2)})
    assert shapes == ["m01", "m04", "m08"] and len(second) == 3
    third = bench_script("turn_vote").clique_pairs(pairs, 3, outside=(4, 3))  # over m02 m05 m07
    shapes = sorted({s for p in third for s in (p.shape1, p.shape2)})
    assert shapes == ["m02", "m05", "m07"] and len(third) == 3


def test_compare_runs_keeps_the_less_distorted_or_better_oriented_map_of_two_variants(bench_script):
    compare = bench_script("compare_runs")
    a = {"mean_error_x100": 20.0, "diagnostics": {"distortion": 0.09, "orientation": 0.95}}
    b = {"mean_error_x100": 3.0, "diagnostics": {"distortion": 0.04, "orientation": 0.90}}
    assert compare.prefers("lower distortion", a, b) and not compare.prefers("lower distortion", b, a)
    assert compare.prefers("higher orientation", b, a) and not compare.prefers("higher orientation", a, b)
    assert compare.prefers("lower error (truth)", a, b)
    assert not compare.prefers("lower distortion", a, dict(a))  # a tie keeps the reference's map
    lo, hi = compare.bootstrap_interval([1.0, 2.0, 3.0, 4.0] * 10)
    assert 2.1 < lo < 2.5 < hi < 2.9  # around the mean 2.5, narrower than the spread of the values
    # a run stored before an option existed is that much farther from the defaults
    assert compare.differences({"k": 30}, {"k": 30, "new": 1}) == 1 and compare.differences({"k": 20}, {"k": 30}) == 1


def test_collection_pose_reads_each_stored_pose_against_the_oracle(bench_script):
    """A shape's stored rotation turned 25 degrees puts exactly its pairs 25 degrees off; a pair with a
    shape the file has no rotation for is left out, not counted as right."""
    from eval.align import random_rotation
    from eval.datasets import Pair
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(5)
    A = {n: random_rotation(rng) for n in ("a", "b", "c")}
    pairs = [Pair("d", "a", "b", "a", "b"), Pair("d", "a", "c", "a", "c"), Pair("d", "b", "c", "b", "c"),
             Pair("d", "a", "x", "a", "x")]
    oracle = {p.id: A[p.shape2] @ A[p.shape1].T for p in pairs[:3]} | {pairs[3].id: np.eye(3)}
    turned = {**A, "c": Rotation.from_rotvec([0.0, np.radians(25.0), 0.0]).as_matrix() @ A["c"]}
    off = bench_script("collection_pose").pose_off({"map_rotations": {n: R.tolist() for n, R in turned.items()}},
                                                   "map_rotations", pairs, oracle)
    assert abs(off[0]) < 1e-6 and np.allclose(off[1:3], 25.0) and np.isnan(off[3])
    line = bench_script("collection_pose").degrees_line("x", off)
    assert "(3 pairs)" in line and line.split()[1:3] == ["16.7", "25.0"]


def test_map_sync_as_split_copies_a_clique_as_a_dataset_of_its_own(bench_script, data_root, tmp_path, monkeypatch):
    """`--as-split`: three SCAPE_r training shapes become a dataset whose every split is those three (so the
    pose synchronisation's graph is their three pairs), upright as the original, with the same meshes and
    truth; the original's other shapes are not in it."""
    from eval import datasets as ds
    from eval.pose_sync import graph_pairs
    from protocols import get_protocol

    monkeypatch.setenv("SNK_BENCH_PROTOCOLS", "")
    entry = get_protocol("scape")
    names = ["mesh002", "mesh010", "mesh020"]
    name, root = bench_script("map_sync").subset_dataset(entry, data_root, tmp_path, names)
    sub = get_protocol(name)
    assert sub["pre_aligned"] and ds.split_shapes(sub, root, "train") == ds.split_shapes(sub, root, "test") == names
    pairs = ds.all_pairs(sub, root, "train")[0]
    assert [p.id for p in graph_pairs(pairs)] == ["mesh002__mesh010", "mesh002__mesh020", "mesh010__mesh020"]
    original = next(p for p in ds.all_pairs(entry, data_root, "train")[0] if p.id == "mesh002__mesh020")
    a, b = ds.pair_truth(sub, root, pairs[1]), ds.pair_truth(entry, data_root, original)
    assert all(np.array_equal(a[k], b[k]) for k in ("idx1", "idx2", "sym1"))
    assert np.array_equal(ds.load_shape(sub, root, "mesh010").verts, ds.load_shape(entry, data_root, "mesh010").verts)
