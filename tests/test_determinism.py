"""The same configuration gives the same number: an SNK fit does not depend on how many threads the
process has, and a run's rows do not depend on --jobs."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

CHILD = r"""
import json, sys, torch
torch.set_num_threads(int(sys.argv[1]))
from eval.shapes import Shape
from eval.synthetic import make_shape
from eval.matchers import resolve_config
from snk.matcher import coarse_copy, pair_arrays
from snk.optimize import fit_pair
cfg = resolve_config("snk", {"iterations": 12, "coarse_verts": 300})
s1, s2 = (coarse_copy(Shape(n, *make_shape(n)[:2]), 300) for n in ("blob_00", "blob_02"))
fit = fit_pair(pair_arrays(s1, cfg), pair_arrays(s2, cfg), cfg, progress=False)
print(json.dumps({"threads_after": torch.get_num_threads(), "curve": fit["info"]["loss_curve"]["total"],
                  "x3": float(abs(fit["X3"]).sum())}))
"""


def _in_child(script: str, threads: int, *args: str, **env: str) -> dict:
    """The last JSON line the script prints, run in a fresh process whose thread pools start at `threads`."""
    counts = {name: str(threads) for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True,
                         env={**os.environ, **counts, **env}, check=True,
                         cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    return json.loads(out.stdout.strip().splitlines()[-1])


def _fit_in_child(threads: int) -> dict:
    return _in_child(CHILD, threads, str(threads))


def test_a_fit_is_the_same_on_one_and_on_two_threads():
    one, two = _fit_in_child(1), _fit_in_child(2)
    assert two["threads_after"] == 2  # the fit ran on its own thread count and gave the process's back
    assert len(one["curve"]) == len(two["curve"]) == 12
    assert np.allclose(one["curve"], two["curve"], rtol=1e-6, atol=0)
    assert abs(one["x3"] - two["x3"]) <= 1e-6 * abs(one["x3"])


def test_rows_do_not_depend_on_jobs(tmp_path):
    from eval.runner import execute, plan_run

    sets = {"iterations": 8, "coarse_verts": 300}
    means = []
    for jobs in (1, 2):
        plan = plan_run("synthetic", "snk", sets, pairs=2, out=tmp_path / f"jobs{jobs}")
        execute(plan, jobs=jobs, progress=False)
        from eval import store

        means.append({r["pair_id"]: r["mean_error_x100"] for r in store.load_rows(plan.rdir)})
    assert means[0].keys() == means[1].keys() and len(means[0]) == 2
    for pid in means[0]:
        assert abs(means[0][pid] - means[1][pid]) <= 1e-6 * means[0][pid]


def test_a_restart_run_reading_its_first_fit_from_an_earlier_run_gives_the_fresh_rows(tmp_path):
    """`run --reuse`: the first restart read from a one-fit run gives the rows a run that fits it again
    gives, map for map; a run of other options is not read."""
    from eval import store
    from eval.runner import RunOptions, execute, plan_run

    once = {"iterations": 8, "coarse_verts": 300, "align": "auto", "pose_sync": "off"}
    plans = {"once": plan_run("synthetic", "snk", once, pairs=2, out=tmp_path / "once"),
             "other": plan_run("synthetic", "snk", {**once, "iterations": 6}, pairs=2, out=tmp_path / "other")}
    for plan in plans.values():
        execute(plan, progress=False)
    for above in (0.0, 1.0):  # every map refits once more / the first map is kept
        sets = {**once, "restarts": 2, "restart_pick": "distortion", "restart_above": above}
        fresh = plan_run("synthetic", "snk", sets, pairs=2, out=tmp_path / f"fresh{above}")
        read = plan_run("synthetic", "snk", sets, pairs=2, out=tmp_path / f"read{above}",
                        options=RunOptions(reuse=plans["once"].rdir))
        not_read = plan_run("synthetic", "snk", sets, pairs=2, out=tmp_path / f"not{above}",
                            options=RunOptions(reuse=plans["other"].rdir))
        for plan in (fresh, read, not_read):
            execute(plan, progress=False)
        rows = {name: {r["pair_id"]: r for r in store.load_rows(p.rdir)} for name, p in
                (("fresh", fresh), ("read", read), ("not", not_read))}
        assert len(rows["fresh"]) == 2 and rows["fresh"].keys() == rows["read"].keys() == rows["not"].keys()
        for pid, row in rows["fresh"].items():
            tries = len(row["info"]["restart_distortions"])
            assert tries == (2 if above == 0.0 else 1)
            assert rows["read"][pid]["info"]["restart_reused"]["run"] == plans["once"].rdir.name
            assert rows["read"][pid]["info"]["reused_s"] > 0
            assert "restart_reused" not in row["info"] and "restart_reused" not in rows["not"][pid]["info"]
            for name in ("read", "not"):
                assert rows[name][pid]["info"]["restart_distortions"] == row["info"]["restart_distortions"]
                assert rows[name][pid]["mean_error_x100"] == row["mean_error_x100"]
                assert np.array_equal(store.load_arrays(read.rdir if name == "read" else not_read.rdir, pid)["p2p_21"],
                                      store.load_arrays(fresh.rdir, pid)["p2p_21"])
    # an unreadable earlier array file: that pair is fitted afresh, with the same row, and the run goes on
    broken = sorted(rows["fresh"])[0]
    (plans["once"].rdir / "pairs" / f"{broken}.npz").write_bytes(b"not a zip file")
    again = plan_run("synthetic", "snk", sets, pairs=2, out=tmp_path / "again", options=RunOptions(reuse=plans["once"].rdir))
    execute(again, progress=False)
    rows_again = {r["pair_id"]: r for r in store.load_rows(again.rdir)}
    assert {pid: "restart_reused" in r["info"] for pid, r in rows_again.items()} == {pid: pid != broken for pid in rows["fresh"]}
    assert all(rows_again[pid]["mean_error_x100"] == rows["fresh"][pid]["mean_error_x100"] for pid in rows["fresh"])


EIGEN_CHILD = r"""
import hashlib, json, trimesh
from threadpoolctl import threadpool_info
from eval.shapes import Shape, laplacian_eigen
from eval.synthetic import make_shape
verts, faces = make_shape("blob_00")[:2]
while len(verts) < 4000:  # large enough that BLAS runs the eigen-solver's products on several threads
    verts, faces = trimesh.remesh.subdivide(verts, faces)
s = Shape("blob", verts, faces)
r = laplacian_eigen(s.verts_unit, s.faces, 200, "blob")
print(json.dumps({"n": len(verts), "blas_threads": max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"),
                  "evecs": hashlib.sha1(r["evecs"].tobytes()).hexdigest(), "evals": hashlib.sha1(r["evals"].tobytes()).hexdigest()}))
"""


def test_eigenpairs_are_the_same_whatever_the_process_thread_count():
    """A shape's cached eigenbasis must not depend on the process that computed it first: with two BLAS
    threads ARPACK's result differed in the last bits, and the sign rule turned some vectors over."""
    one, two = _in_child(EIGEN_CHILD, 1), _in_child(EIGEN_CHILD, 2)
    assert one["n"] > 4000 and two["blas_threads"] == 2
    assert one["evecs"] == two["evecs"] and one["evals"] == two["evals"]


PAIR_THREADS_CHILD = r"""
import json, sys
from scipy.spatial import cKDTree
from threadpoolctl import threadpool_info
from eval import matchers, store
from eval.runner import execute, plan_run

def blas_threads():
    return max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")

@matchers.register("blas-probe", {}, "test: the BLAS threads a pair runs on")
def probe(shape1, shape2, cfg):
    _, p2p_21 = cKDTree(shape1.verts_unit).query(shape2.verts_unit)
    return {"p2p_21": p2p_21, "info": {"blas_threads": blas_threads()}}

plan = plan_run("synthetic", "blas-probe", pairs=1, out=sys.argv[1])
execute(plan, jobs=1, progress=False)
row = store.load_rows(plan.rdir)[0]
print(json.dumps({"process": blas_threads(), "pair": row["info"]["blas_threads"]}))
"""


def test_a_pair_runs_on_one_blas_thread_whatever_the_process_has(tmp_path):
    """numpy's and scipy's solvers round differently on several threads, and the pose and fit after them
    amplify it: from an empty cache, SHREC'19 pair 30/10 gave 6.44 in a two-thread process and 7.57 in a
    one-thread worker before every pair ran on one BLAS thread."""
    seen = _in_child(PAIR_THREADS_CHILD, 2, str(tmp_path / "res"), SNK_BENCH_CACHE=str(tmp_path / "cache"))
    assert seen == {"process": 2, "pair": 1}


def test_a_contested_run_reads_each_pairs_kept_fit_from_an_earlier_run_and_refits_the_others(tmp_path):
    """`run --reuse` with pose contests: an earlier run's row is offered only to the fit from its own
    pose (the hypothesis it kept), whatever picks the contest (`contest_pick` only chooses a pose), and
    every hypothesis's fit comes out as the earlier run's, map for map."""
    from eval import store
    from eval.runner import RunOptions, execute, plan_run

    sets = {"iterations": 8, "coarse_verts": 300, "align": "auto", "align_prior": "none", "pose_contest": "turns"}
    first = plan_run("synthetic", "snk", sets, pairs=2, out=tmp_path / "first")
    execute(first, progress=False)
    read = plan_run("synthetic", "snk", {**sets, "contest_pick": "objective"}, pairs=2, out=tmp_path / "read",
                    options=RunOptions(reuse=first.rdir))
    execute(read, progress=False)
    rows = {name: {r["pair_id"]: r for r in store.load_rows(p.rdir)} for name, p in (("first", first), ("read", read))}
    assert len(rows["first"]) == 2 and rows["first"].keys() == rows["read"].keys()
    for pid, row in rows["first"].items():
        again = rows["read"][pid]["info"]
        assert len(row["info"]["align_contest"]) >= 2
        assert again["align_contest_errors_x100"] == row["info"]["align_contest_errors_x100"]
        assert again["align_contest_objectives"] == row["info"]["align_contest_objectives"]
        if again["align_choice"] == row["info"]["align_choice"]:  # the earlier run's own fit, read back
            assert again["restart_reused"]["run"] == first.rdir.name and again["reused_s"] > 0
            assert np.array_equal(store.load_arrays(read.rdir, pid)["p2p_21"], store.load_arrays(first.rdir, pid)["p2p_21"])
        else:  # kept a hypothesis the earlier run passed over: refitted, not read
            assert "restart_reused" not in again


def test_a_vote_run_reads_every_hypothesis_of_an_earlier_vote_run_and_fits_none(tmp_path):
    """`run --reuse` of a `contest_pick=vote` run, whose rows store every hypothesis's fit: a second vote
    run reads each one back from the pose it came from (a new vote rule then costs no fit), and its rows
    are the first run's, map for map (the deformed source to its float32 rounding)."""
    from eval import store
    from eval.runner import RunOptions, execute, plan_run

    sets = {"iterations": 8, "coarse_verts": 300, "align": "auto", "align_prior": "none", "pose_contest": "turns",
            "contest_pick": "vote"}
    first = plan_run("synthetic", "snk", sets, pairs=2, out=tmp_path / "first")
    execute(first, progress=False)
    read = plan_run("synthetic", "snk", sets, pairs=2, out=tmp_path / "read", options=RunOptions(reuse=first.rdir))
    execute(read, progress=False)
    rows = {name: {r["pair_id"]: r for r in store.load_rows(p.rdir)} for name, p in (("first", first), ("read", read))}
    assert len(rows["first"]) == 2 and rows["first"].keys() == rows["read"].keys()
    for pid, row in rows["first"].items():
        again = rows["read"][pid]
        fits = row["info"]["align_contest_fits"]
        assert len(fits) >= 2 and again["info"]["align_contest_fits"].keys() == fits.keys()
        for name, fit in again["info"]["align_contest_fits"].items():
            assert fit["restart_reused"]["run"] == first.rdir.name and fit["reused_s"] > 0, name
        # every hypothesis's fit counts at its recorded cost, not the kept one's alone
        fitted = sum(f[k] for f in fits.values() for k in ("setup_s", "loop_s", "output_s") if k in f)
        assert again["timings"]["match_s"] >= fitted > 0
        assert again["info"]["align_choice"] == row["info"]["align_choice"]
        assert again["mean_error_x100"] == row["mean_error_x100"]
        assert again["info"]["align_contest_errors_x100"] == row["info"]["align_contest_errors_x100"]
        a1, a2 = store.load_arrays(first.rdir, pid), store.load_arrays(read.rdir, pid)
        assert a1.keys() == a2.keys()
        assert [k for k in a1 if not k.startswith("X3") and not np.array_equal(a1[k], a2[k])] == []
        # the deformed source goes back and forth through the target's frame in float32: one rounding
        assert all(np.allclose(a1[k], a2[k], rtol=0, atol=1e-6) for k in a1 if k.startswith("X3"))
