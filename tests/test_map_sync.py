"""Map synchronisation over a run's pairs (eval.map_sync): a broken map is replaced by its composition
through a third shape, stored maps are read in either direction, a right map is kept on a tie, and a
run records the choice in every row without touching the pairwise run."""

from __future__ import annotations

import json

import numpy as np
import trimesh

from eval.map_sync import OWN, candidates, choose, inverse_map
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
