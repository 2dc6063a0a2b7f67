"""Map synchronisation over a run's pairs (eval.map_sync): a broken map is replaced by its composition
through a third shape, stored maps are read in either direction, a right map is kept on a tie, and a
run records the choice in every row without touching the pairwise run; under `map_sync=pose` a map that
is as little distorted as the right one but turned against the collection's pose is set aside."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from eval.map_sync import (OWN, candidates, choose, collection_agreement, collection_rotations, inverse_map, map_fits,
                            pose_degrees, pose_sync_degrees, sync_rotations)
from eval.shapes import Shape


def _permuted(mesh, rng, name: str) -> tuple[Shape, np.ndarray]:
    """The mesh with its vertices shuffled, and `order` with new vertex i = old vertex order[i]."""
    order = rng.permutation(len(mesh.vertices))
    where = np.argsort(order)
    return Shape(name, np.asarray(mesh.vertices)[order], where[np.asarray(mesh.faces)]), order


def _three_shapes():
    """Three copies of one sphere, each with its own vertex order, and the true maps between them."""
    mesh = trimesh.creation.icosphere(subdivisions=3)
    rng = np.random.default_rng(0)
    shapes, orders = {}, {}
    for name in ("a", "b", "c"):
        shapes[name], orders[name] = _permuted(mesh, rng, name)

    def true(x, y):  # x -> y: vertex i of x is old vertex orders[x][i], which y holds at argsort(orders[y])
        return np.argsort(orders[y])[orders[x]]

    return shapes, true


def test_a_turned_map_as_little_distorted_as_the_right_one_is_set_aside_by_the_pose():
    """Four copies of a sphere, each stored under its own rotation; the map b -> a is the true one composed
    with a half-turn of the sphere onto itself (an exact isometry). The compositions through c and d are
    a little distorted (their first legs jittered), so the distortion alone keeps the turned map; the
    collection's pose, synchronised from the maps' rigid fits, lies 180 degrees from its fit and points
    to a composition, mostly the true map."""
    from eval.align import random_rotation

    mesh = trimesh.creation.icosphere(subdivisions=3)
    base = np.asarray(mesh.vertices)
    turn = cKDTree(base).query(base @ np.diag([-1.0, -1.0, 1.0]))[1]  # the half-turn about z, vertex to vertex
    assert np.allclose(base[turn], base @ np.diag([-1.0, -1.0, 1.0]))
    rng = np.random.default_rng(3)
    shapes, orders = {}, {}
    for name in "abcd":
        shape, orders[name] = _permuted(mesh, rng, name)
        shapes[name] = Shape(name, shape.verts @ random_rotation(rng), shape.faces)
    verts = {n: s.verts for n, s in shapes.items()}

    def true(x, y):
        return np.argsort(orders[y])[orders[x]]

    def jittered(x, y):  # the true map with a third of the images moved to a neighbour: a little distorted
        out = true(x, y).copy()
        where_y = np.argsort(orders[y])
        for i in np.flatnonzero(rng.random(len(out)) < 0.33):
            out[i] = where_y[rng.choice(mesh.vertex_neighbors[orders[y][out[i]]])]
        return out

    turned_ba = np.argsort(orders["a"])[turn[orders["b"]]]
    maps = {("b", "a"): turned_ba, ("b", "c"): jittered("b", "c"), ("c", "a"): true("c", "a"),
            ("d", "a"): true("d", "a"), ("b", "d"): jittered("b", "d"), ("c", "d"): true("c", "d")}
    cands = candidates(maps, verts, "b", "a")
    kept, scores = choose(cands, shapes["a"], shapes["b"])
    assert kept == OWN and scores[OWN] < 1e-9 < min(scores["c"], scores["d"])  # the turned map is an isometry
    fits = map_fits(maps, verts)
    A = collection_rotations(fits)
    # only the turned map disagrees with the collection: a third of the maps of each of its two shapes
    assert collection_agreement(fits, A) == pytest.approx({"a": 2 / 3, "b": 2 / 3, "c": 1.0, "d": 1.0})
    degrees = pose_degrees(cands, verts["b"], verts["a"], A["b"] @ A["a"].T)
    assert degrees[OWN] > 170 and max(degrees["c"], degrees["d"]) < 1
    kept, _ = choose(cands, shapes["a"], shapes["b"], degrees)
    assert kept in ("c", "d") and np.mean(cands[kept] == true("b", "a")) > 0.6 > np.mean(turned_ba == true("b", "a"))


def _rotation(axis, degrees: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.radians(degrees) * np.asarray(axis, float) / np.linalg.norm(axis)).as_matrix()


def test_the_shape_the_maps_move_away_from_the_pose_synchronisation_is_named_by_its_degrees():
    """The two answers differ by one rotation of all shapes, which is taken out (fitted on the shapes
    that agree): the one of five shapes turned 70 degrees in the maps' answer alone reads 70, the others
    0; only shapes in both answers are read; the stored pose synchronisation offers its fitted rotations
    before its synchronised ones."""
    rng = np.random.default_rng(3)
    sync = {n: _rotation(rng.normal(size=3), rng.uniform(0, 180)) for n in "abcde"}
    G = _rotation([1, 2, 0], 110.0)
    maps_pose = {n: R @ G for n, R in sync.items()}
    maps_pose["d"] = _rotation([0, 0, 1], 70.0) @ maps_pose["d"]
    degrees = pose_sync_degrees(maps_pose, sync)
    assert degrees["d"] == pytest.approx(70.0, abs=1e-6)
    assert max(degrees[n] for n in "abce") < 1e-6
    assert set(pose_sync_degrees(maps_pose, {n: sync[n] for n in "abd"})) == set("abd")  # shapes in both only
    stored = {"rotations": {"a": 1}, "fitted_rotations": {"a": 2}, "canonical_rotations": {}}
    assert sync_rotations(stored) == {"a": 2} and sync_rotations({"rotations": {"a": 1}}) == {"a": 1}


def test_inverse_of_a_bijection_is_exact():
    shapes, true = _three_shapes()
    assert np.array_equal(inverse_map(true("b", "a"), shapes["a"].verts), true("a", "b"))


def test_a_broken_map_is_replaced_by_the_composition_through_a_third_shape():
    shapes, true = _three_shapes()
    verts = {n: s.verts for n, s in shapes.items()}
    broken = np.random.default_rng(1).integers(0, shapes["a"].n, shapes["b"].n)
    # the pair (target a, source b) holds a broken map; b -> c is stored as such, c -> a only the other way
    maps = {("b", "a"): broken, ("b", "c"): true("b", "c"), ("a", "c"): true("a", "c")}
    cands = candidates(maps, verts, "b", "a")
    assert set(cands) == {OWN, "c"}
    assert np.array_equal(cands["c"], true("b", "a"))
    kept, scores = choose(cands, shapes["a"], shapes["b"])
    assert kept == "c"
    assert scores["c"] < 1e-6 < 0.05 < scores[OWN]


def test_a_right_map_is_kept_on_a_tie():
    shapes, true = _three_shapes()
    verts = {n: s.verts for n, s in shapes.items()}
    maps = {("b", "a"): true("b", "a"), ("c", "b"): true("c", "b"), ("c", "a"): true("c", "a")}
    kept, scores = choose(candidates(maps, verts, "b", "a"), shapes["a"], shapes["b"])
    assert kept == OWN and scores[OWN] == scores["c"]


def test_a_run_keeps_the_least_distorted_map_and_records_it(tmp_path):
    """nn-xyz on the built-in set: the synchronised run has its own key and settles the pairwise run's
    rows, which it runs first in their own folder; every row records its candidates
    and the choice, the kept map is the least distorted, the own map's summary is the pairwise run's row,
    and the mean falls where compositions are kept; a second run leaves the rows as they are."""
    from eval.runner import execute, plan_run
    from eval.store import read_run

    plan = plan_run("synthetic", "nn-xyz", sets={"map_sync": "distortion"}, out=tmp_path)
    pairwise = plan_run("synthetic", "nn-xyz", out=tmp_path)
    assert plan.rdir != pairwise.rdir and plan.spec["map_sync_rule"]
    assert plan_run("synthetic", "nn-xyz", sets={"map_sync": "off"}, out=tmp_path).rdir == pairwise.rdir
    execute(plan, progress=False)  # runs the pairwise run first, in its own folder
    own = {r["pair_id"]: r for r in read_run(pairwise.rdir).ok}
    rows = {r["pair_id"]: r for r in read_run(plan.rdir).ok}
    assert set(rows) == set(own) and len(rows) == 15
    moved = 0
    for pid, r in rows.items():
        rec = r["info"]["map_sync"]
        assert rec["candidates"] == 5 and rec["shapes"] == 6
        assert rec["distortion"][rec["kept"]] == min(rec["distortion"].values())
        assert abs(rec["own"]["mean_error_x100"] - own[pid]["mean_error_x100"]) < 1e-9
        moved += rec["kept"] != OWN
    mean = np.mean([r["mean_error_x100"] for r in rows.values()])
    mean_own = np.mean([r["mean_error_x100"] for r in own.values()])
    assert moved >= 1 and mean < mean_own
    before = (plan.rdir / "map_sync.json").read_text()
    stamps = {str(p): p.stat().st_mtime_ns for d in (plan.rdir, pairwise.rdir) for p in (d / "pairs").glob("*.json")}
    execute(plan_run("synthetic", "nn-xyz", sets={"map_sync": "distortion"}, out=tmp_path), progress=False)
    assert (plan.rdir / "map_sync.json").read_text() == before
    assert stamps == {str(p): p.stat().st_mtime_ns for d in (plan.rdir, pairwise.rdir) for p in (d / "pairs").glob("*.json")}
    assert json.loads(before)["kept"] == {pid: r["info"]["map_sync"]["kept"] for pid, r in rows.items()
                                         if r["info"]["map_sync"]["kept"] != OWN}
    # a step interrupted after all but one pair settles that pair alone
    lost = sorted(rows)[3]
    (plan.rdir / "map_sync.json").unlink()
    (plan.rdir / "pairs" / f"{lost}.json").unlink()
    execute(plan_run("synthetic", "nn-xyz", sets={"map_sync": "distortion"}, out=tmp_path), progress=False)
    assert json.loads((plan.rdir / "map_sync.json").read_text())["kept"] == json.loads(before)["kept"]
    again = {str(p): p.stat().st_mtime_ns for d in (plan.rdir, pairwise.rdir) for p in (d / "pairs").glob("*.json")}
    assert [p for p in again if again[p] != stamps[p]] == [str(plan.rdir / "pairs" / f"{lost}.json")]
    # shipped, each row keeps its choice and the own map's error
    from click.testing import CliRunner

    from eval.cli import main
    from eval.export import read_shipped

    shipped = tmp_path / "shipped"
    res = CliRunner().invoke(main, ["export", "--results", str(tmp_path), "-o", str(shipped)])
    assert res.exit_code == 0, res.output
    back = {path: recs for path, _, _, recs, _ in read_shipped(shipped)}
    synced = next(recs for path, recs in back.items() if plan.rdir.name in path)
    for rec in synced:
        ms = rec["info"]["map_sync"]
        assert ms["kept"] == rows[rec["pair_id"]]["info"]["map_sync"]["kept"] and ms["candidates"] == 5
        assert abs(ms["own_mean_error_x100"] - own[rec["pair_id"]]["mean_error_x100"]) < 1e-4
    assert all("map_sync" not in rec["info"] for path, recs in back.items() if pairwise.rdir.name in path for rec in recs)


def test_a_pose_run_records_each_candidates_distance_to_the_collection(tmp_path):
    """`map_sync=pose` on the built-in set: its own key beside the distortion run's, the collection's
    rotations in map_sync.json, and in every row each candidate's distance to the collection's pose,
    the kept one the least distorted of those within the tolerance of the closest."""
    from eval.map_sync import POSE_TOL_DEG
    from eval.runner import execute, plan_run
    from eval.store import read_run

    plan = plan_run("synthetic", "nn-xyz", sets={"map_sync": "pose"}, out=tmp_path)
    assert plan.rdir != plan_run("synthetic", "nn-xyz", sets={"map_sync": "distortion"}, out=tmp_path).rdir
    execute(plan, progress=False)
    stored = json.loads((plan.rdir / "map_sync.json").read_text())
    assert len(stored["rotations"]) == 6 and set(stored["agreement"]) == set(stored["rotations"])
    assert all(0.0 <= v <= 1.0 for v in stored["agreement"].values())
    assert "pose_sync_degrees" not in stored  # nn-xyz's pairwise run synchronised no poses
    for A in stored["rotations"].values():
        assert np.allclose(np.asarray(A) @ np.asarray(A).T, np.eye(3), atol=1e-6)
    rows = read_run(plan.rdir).ok
    assert len(rows) == 15
    for r in rows:
        rec = r["info"]["map_sync"]
        deg, dist = rec["pose_degrees"], rec["distortion"]
        assert set(deg) == set(dist) and len(deg) == 5
        allowed = [n for n in dist if deg[n] <= min(deg.values()) + POSE_TOL_DEG]
        assert rec["kept"] in allowed and dist[rec["kept"]] == min(dist[n] for n in allowed)
    # two workers, each settling its chunk of pairs, store the same rows and maps
    from eval.store import load_arrays

    two = plan_run("synthetic", "nn-xyz", sets={"map_sync": "pose"}, out=tmp_path / "two")
    execute(two, progress=False, jobs=2)
    side = {r["pair_id"]: r for r in read_run(two.rdir).ok}
    assert json.loads((two.rdir / "map_sync.json").read_text())["kept"] == stored["kept"]
    for r in rows:
        rec, other = r["info"]["map_sync"], side[r["pair_id"]]["info"]["map_sync"]
        assert other["kept"] == rec["kept"] and other["distortion"] == rec["distortion"]
        assert side[r["pair_id"]]["mean_error_x100"] == r["mean_error_x100"]
        assert np.array_equal(load_arrays(two.rdir, r["pair_id"])["p2p_21"], load_arrays(plan.rdir, r["pair_id"])["p2p_21"])


def test_a_pose_run_stores_how_far_the_maps_place_each_shape_from_the_pairwise_runs_pose_sync(tmp_path):
    """Where the pairwise run holds a pose_sync.json, the step stores each shape's degrees from it:
    against the maps' own rotations turned by one common rotation, every shape reads 0 but the one
    turned 90 degrees there."""
    from eval.plan import pairwise_plan
    from eval.runner import execute, plan_run

    plan = plan_run("synthetic", "nn-xyz", sets={"map_sync": "pose"}, out=tmp_path)
    execute(plan, progress=False)
    path = plan.rdir / "map_sync.json"
    maps_pose = {n: np.asarray(A) for n, A in json.loads(path.read_text())["rotations"].items()}
    turned = sorted(maps_pose)[2]
    offered = {n: A @ _rotation([1, 1, 0], 40.0) for n, A in maps_pose.items()}
    offered[turned] = _rotation([0, 1, 0], 90.0) @ offered[turned]
    (pairwise_plan(plan).rdir / "pose_sync.json").write_text(json.dumps(
        {"rotations": {}, "fitted_rotations": {n: A.tolist() for n, A in offered.items()}}))
    path.unlink()  # the step writes it again from the stored rows, settling no pair again
    execute(plan, progress=False)
    degrees = json.loads(path.read_text())["pose_sync_degrees"]
    assert set(degrees) == set(maps_pose) and degrees[turned] == pytest.approx(90.0, abs=1e-4)
    assert max(v for n, v in degrees.items() if n != turned) < 1e-4


def test_a_start_pose_run_filters_against_the_pose_the_pairs_started_from(tmp_path):
    """`map_sync=start-pose` needs the pairwise run's pose synchronisation and says so, naming the file;
    given one, every candidate's recorded distance is to the rotations it offered (here random ones,
    far from the maps' own pose), not to the maps' collection, and the kept map is the least distorted
    within the tolerance of the closest by those distances."""
    from eval import datasets as ds
    from eval.map_sync import POSE_TOL_DEG, START_POSE_RULE, map_fit, stored_legs
    from eval.plan import pairwise_plan
    from eval.pose_sync import angle_between
    from eval.runner import execute, plan_run
    from eval.store import read_run

    for sets in ({}, {"align": "auto", "pose_sync": "off"}):  # said before any pair runs
        with pytest.raises(ValueError, match="start-pose.*(align=none|pose_sync=off)"):
            plan_run("synthetic", "nn-xyz", sets={"map_sync": "start-pose", **sets}, out=tmp_path)
    plan = plan_run("synthetic", "nn-xyz", sets={"map_sync": "start-pose", "align": "auto"}, out=tmp_path)
    own = pairwise_plan(plan)
    execute(own, progress=False)
    (own.rdir / "pose_sync.json").unlink()
    with pytest.raises(ValueError, match="pose_sync.json.*missing"):
        execute(plan, progress=False)
    rng = np.random.default_rng(3)
    names = sorted({n for p in plan.pairs for n in (p.shape1, p.shape2)})
    offered = {n: _rotation(rng.normal(size=3), float(rng.uniform(30, 150))) for n in names}
    (own.rdir / "pose_sync.json").write_text(json.dumps({"rotations": {}, "map_rotations": {n: A.tolist() for n, A in offered.items()}}))
    execute(plan, progress=False)
    _, _, maps, shapes = stored_legs(own, lambda n: ds.load_shape(plan.entry, plan.root, n))
    collection = {n: np.asarray(A) for n, A in json.loads((plan.rdir / "map_sync.json").read_text())["rotations"].items()}
    rows = read_run(plan.rdir).ok
    assert len(rows) == 15
    apart = 0
    for r in rows:
        rec, s, t = r["info"]["map_sync"], r["shape2"], r["shape1"]
        assert rec["rule"] == START_POSE_RULE
        fit = map_fit(maps[(s, t)], shapes[s].verts, shapes[t].verts)
        assert rec["pose_degrees"][OWN] == pytest.approx(angle_between(fit, offered[s] @ offered[t].T), abs=1e-3)
        apart += abs(rec["pose_degrees"][OWN] - angle_between(fit, collection[s] @ collection[t].T)) > 10.0
        deg, dist = rec["pose_degrees"], rec["distortion"]
        allowed = [n for n in dist if deg[n] <= min(deg.values()) + POSE_TOL_DEG]
        assert rec["kept"] in allowed and dist[rec["kept"]] == min(dist[n] for n in allowed)
    assert apart >= 10  # the offered pose is not the maps' own
