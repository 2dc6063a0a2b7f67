"""The runner and CLI on the built-in data: stored rows, resume without recomputation, JSON, sampling."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from eval import store
from eval.cli import main
from eval.datasets import spread_sample
from eval.provenance import code_revision
from eval.runner import RunOptions, execute, plan_run


def test_rows_carry_what_reproduces_them(tmp_path):
    plan = plan_run("synthetic", "nn-xyz", pairs=3, out=tmp_path)
    summary = execute(plan, progress=False)
    assert summary["pairs_ok"] == 3 and summary["pairs_total"] == 15 and summary["ci95"] is not None
    row = store.load_rows(plan.rdir)[0]
    for key in ("config", "config_hash", "align", "geodesic", "versions", "seed", "timings", "peak_rss_mb", "status"):
        assert key in row
    assert set(row["timings"]) >= {"preprocess_s", "match_s", "total_s"}
    arrays = store.load_arrays(plan.rdir, row["pair_id"])
    assert len(arrays["p2p_21"]) == row["n2"] and len(arrays["errors"]) == row["n_points"]
    assert abs(100 * arrays["errors"].mean() - row["mean_error_x100"]) < 1e-3


def test_rows_record_the_commit_their_run_was_planned_with(tmp_path):
    """A run's rows name the code it started with, even where the working tree moves on meanwhile."""
    from eval.provenance import this_commit

    plan = plan_run("synthetic", "nn-xyz", pairs=2, out=tmp_path)
    assert plan.commit == this_commit()
    plan.commit = "0123abcd (as planned)"
    execute(plan, progress=False)
    assert {r["versions"]["snk-bench-commit"] for r in store.load_rows(plan.rdir)} == {plan.commit}


def test_rerun_skips_finished_pairs(tmp_path):
    plan = plan_run("synthetic", "nn-xyz", pairs=4, out=tmp_path)
    first = execute(plan, progress=False)
    stamps = {p.name: p.stat().st_mtime_ns for p in (plan.rdir / "pairs").glob("*.json")}
    again = execute(plan_run("synthetic", "nn-xyz", pairs=4, out=tmp_path), progress=False)
    assert stamps == {p.name: p.stat().st_mtime_ns for p in (plan.rdir / "pairs").glob("*.json")}
    assert first["mean_error_x100"] == again["mean_error_x100"]
    other = plan_run("synthetic", "nn-xyz", pairs=4, out=tmp_path, sets={"align": "oracle"})
    assert other.rdir != plan.rdir  # another configuration is another run


def test_auto_alignment_rule_and_prior_are_part_of_the_run_key(tmp_path, monkeypatch):
    """Rows of an earlier `auto` rule, or of the other regime, must never be resumed into an `auto` run."""
    from eval import align

    auto = plan_run("synthetic", "nn-xyz", pairs=2, out=tmp_path, sets={"align": "auto"})
    wks = plan_run("synthetic", "nn-xyz", pairs=2, out=tmp_path, sets={"align": "wks"})
    assert auto.spec["align_rule"] == align.ALIGN_RULES["auto"] and "align_rule" not in wks.spec
    assert auto.rdir != wks.rdir and "wks (alignment)" in auto.spec["helpers"] and "wks (alignment)" in wks.spec["helpers"]
    assert auto.cfg["align_prior"] == "facing"  # the synthetic protocol marks its shapes as stored upright, facing one way
    assert align.resolve_prior("protocol", {"pre_aligned": False}) == "none"  # SMAL_r, SHREC'19: any pose
    assert plan_run("synthetic", "nn-xyz", pairs=2, out=tmp_path,
                    sets={"align": "auto", "align_prior": "none"}).rdir != auto.rdir
    assert plan_run("synthetic", "nn-xyz", pairs=2, out=tmp_path,  # the rule of runs stored before `facing`
                    sets={"align": "auto", "align_prior": "upright"}).rdir != auto.rdir
    monkeypatch.setitem(align.ALIGN_RULES, "auto", "another rule")
    assert plan_run("synthetic", "nn-xyz", pairs=2, out=tmp_path, sets={"align": "auto"}).rdir != auto.rdir


def test_spread_sample_is_deterministic_and_spread():
    items = list(range(190))
    s = spread_sample(items, 5)
    assert s == spread_sample(items, 5) and s[0] == 0 and s[-1] == 189 and len(s) == 5


def test_sample_first_takes_the_head_of_the_pair_list(tmp_path):
    from eval.runner import plan_run

    first = plan_run("synthetic", "nn-xyz", pairs=4, sample="first", out=tmp_path)
    spread = plan_run("synthetic", "nn-xyz", pairs=4, out=tmp_path)
    every = plan_run("synthetic", "nn-xyz", out=tmp_path)
    assert [p.id for p in first.pairs] == [p.id for p in every.pairs[:4]]
    assert [p.id for p in spread.pairs] != [p.id for p in first.pairs]
    assert first.rdir == spread.rdir  # the same configuration: rows are shared, not recomputed


def test_cli_run_json_is_last_line(tmp_path):
    result = CliRunner().invoke(main, ["run", "-d", "synthetic", "-m", "nn-xyz", "--pairs", "2", "--json",
                                       "--results", str(tmp_path), "--no-plot"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output.strip().splitlines()[-1])
    assert summary["pairs_ok"] == 2 and summary["pairs_failed"] == 0
    for key in ("dataset", "method", "mean_error_x100", "median_error_x100", "auc", "ci95", "seconds_per_pair"):
        assert key in summary
    assert 0 < summary["mean_error_x100"] < 20


def test_cli_one_pair_and_bad_set(tmp_path):
    ok = CliRunner().invoke(main, ["run", "-m", "nn-xyz", "--pair", "blob_01,blob_00", "--results", str(tmp_path), "--no-plot"])
    assert ok.exit_code == 0 and "1/1" in ok.output
    bad = CliRunner().invoke(main, ["run", "-m", "wks", "--set", "k", "--results", str(tmp_path)])
    assert bad.exit_code != 0 and "key=value" in bad.output


def test_default_run_beats_the_sanity_floor(default_job):
    """`snk-bench run` with no arguments: the built-in set, the default method, the table and the curves."""
    results, output = default_job
    summary = json.loads(output.strip().splitlines()[-1])
    assert summary["dataset"] == "synthetic" and summary["pairs_ok"] == 15
    assert summary["mean_error_x100"] < 6.0  # measured 4.77 for zoomout
    assert (results / "plots" / "curves_synthetic.png").is_file()
    assert np.isfinite(summary["auc"]) and summary["auc"] > 0.5


def test_time_and_memory_limits_fail_the_pair_not_the_run(tmp_path):
    # far below a ZoomOut pair even with every operator cached
    plan = plan_run("synthetic", "zoomout", pairs=2, out=tmp_path / "t", options=RunOptions(timeout_s=0.01))
    s = execute(plan, progress=False)
    assert s["pairs_failed"] == 2 and s["pairs_ok"] == 0
    assert all("time limit of 0.01 s" in r["error"] for r in store.load_rows(plan.rdir))
    plan = plan_run("synthetic", "zoomout", pairs=2, out=tmp_path / "m")
    s = execute(plan, progress=False, max_mem_mb=1.0)  # below any process's footprint: the guard must trip
    assert s["pairs_failed"] == 2
    assert all("memory limit of 1 MB" in r["error"] for r in store.load_rows(plan.rdir))
    ok = execute(plan_run("synthetic", "nn-xyz", pairs=2, out=tmp_path / "ok"), progress=False)
    assert ok["pairs_ok"] == 2


def test_retry_failed_recomputes_failed_pairs(tiny_dataset, tmp_path):
    path = tiny_dataset / "TINY" / "off" / "blob_02.off"
    good = path.read_text()
    path.write_text("OFF\nbroken\n")
    assert execute(plan_run("tiny", "nn-xyz", out=tmp_path), progress=False)["pairs_failed"] == 2
    path.write_text(good)
    from eval import datasets

    datasets._load_shape.cache_clear()
    again = execute(plan_run("tiny", "nn-xyz", out=tmp_path), progress=False)
    assert again["pairs_failed"] == 2  # failed pairs count as finished...
    retried = execute(plan_run("tiny", "nn-xyz", out=tmp_path), progress=False, retry_failed=True)
    assert retried["pairs_ok"] == 3 and retried["pairs_failed"] == 0  # ...until asked to retry them


def _git(repo, *args) -> str:
    return subprocess.run(["git", "-C", str(repo), "-c", "user.name=test", "-c", "user.email=test@example.org", *args],
                          capture_output=True, text=True, check=True).stdout.strip()


def test_code_revision_is_the_commit_marked_dirty_by_tracked_changes(tmp_path):
    """A repository made here: its HEAD, +dirty once a tracked file changes (not for an untracked one),
    and None for a folder that is not the top of a checkout."""
    repo = tmp_path / "repo"
    repo.mkdir()
    _git(repo, "init", "-q")
    (repo / "a.py").write_text("x = 1\n")
    _git(repo, "add", "a.py")
    _git(repo, "commit", "-q", "-m", "first")
    head = _git(repo, "rev-parse", "HEAD")
    assert code_revision(repo) == head
    (repo / "untracked.py").write_text("y = 1\n")
    assert code_revision(repo) == head
    (repo / "a.py").write_text("x = 2\n")
    assert code_revision(repo) == head + "+dirty"
    _git(repo, "commit", "-q", "-am", "second")
    assert code_revision(repo) == _git(repo, "rev-parse", "HEAD") != head
    (repo / "sub").mkdir()
    assert code_revision(repo / "sub") is None  # inside a checkout but not its top: someone else's repository
    (tmp_path / "plain").mkdir()
    assert code_revision(tmp_path / "plain") is None


def test_rows_record_the_commit_of_this_checkout(tmp_path):
    plan = plan_run("synthetic", "nn-xyz", pairs=1, out=tmp_path)
    execute(plan, progress=False)
    versions = store.load_rows(plan.rdir)[0]["versions"]
    head = _git(Path(__file__).resolve().parents[1], "rev-parse", "HEAD")
    assert versions["snk-bench-commit"] in (head, head + "+dirty")
    from eval.provenance import processor
    assert versions["cpu"] == processor() and len(versions["cpu"]) > 2  # the processor the row ran on


def test_matchers_that_take_ctx_get_the_pair_scratch_folder_and_quiet_flag(tmp_path):
    """The scratch folder is the pair's, kept while the pair fails (resumable state) and removed once its
    row is stored ok; quiet follows the run options."""
    from scipy.spatial import cKDTree

    from eval import matchers

    @matchers.register("ctx-probe", {"fail": False}, "test: records the context it gets")
    def probe(shape1, shape2, cfg, ctx=None):
        ctx.scratch_file("state.txt").write_text("resumable")
        if cfg["fail"]:
            raise RuntimeError("probe failed on purpose")
        _, p2p_21 = cKDTree(shape1.verts_unit).query(shape2.verts_unit)
        return {"p2p_21": p2p_21, "info": {"scratch": str(ctx.scratch), "quiet": ctx.quiet}}

    try:
        failing = plan_run("synthetic", "ctx-probe", {"fail": True}, pairs=1, out=tmp_path)
        execute(failing, progress=False)
        pid = failing.pairs[0].id
        assert (failing.rdir / "pairs" / f"{pid}.work" / "state.txt").read_text() == "resumable"
        plan = plan_run("synthetic", "ctx-probe", pairs=1, out=tmp_path)
        execute(plan, progress=False)
        row = store.load_rows(plan.rdir)[0]
        assert row["status"] == "ok" and row["info"]["quiet"] is False
        assert row["info"]["scratch"] == str(plan.rdir / "pairs" / f"{pid}.work")
        assert not (plan.rdir / "pairs" / f"{pid}.work").exists()
        quiet = plan_run("synthetic", "ctx-probe", pairs=1, out=tmp_path / "quiet", options=RunOptions(quiet=True))
        execute(quiet, progress=False)
        assert store.load_rows(quiet.rdir)[0]["info"]["quiet"] is True
    finally:
        matchers.MATCHERS.pop("ctx-probe", None)


def test_eigenpairs_computed_in_a_pair_are_counted_once(tmp_path, monkeypatch):
    """A pair that computes its shapes' eigenpairs (an empty cache) reports the same seconds as one that
    reads them back: their cost is preprocessing, recorded once, not also a second time inside the
    match's wall time."""
    import time

    from eval import cache, shapes

    slow = shapes.laplacian_eigen
    monkeypatch.setattr(shapes, "laplacian_eigen", lambda *a, **k: (time.sleep(8.0), slow(*a, **k))[1])
    monkeypatch.setenv("SNK_BENCH_CACHE", str(tmp_path / "cache"))
    totals = {}
    for name in ("cold", "warm"):
        cache.clear_memo()
        plan = plan_run("synthetic", "wks", pairs=1, out=tmp_path / name)
        execute(plan, progress=False)
        row = next(iter(store.load_rows(plan.rdir)))
        assert row["timings"]["preprocess_s"] > 16.0  # two shapes, eight seconds each, cached or not
        totals[name] = row["timings"]["total_s"]
    # counted twice: 16 s longer. The cold pair also computes what the warm one reads back (the eigenpairs
    # themselves, the wks map): a few seconds on a loaded machine (7.3 s once beside two fits on two cores)
    assert abs(totals["cold"] - totals["warm"]) < 9.0, totals


def test_eigenpairs_computed_by_the_alignment_are_not_also_alignment_seconds(tmp_path, monkeypatch):
    """Eigenpairs that `align=auto` computes (an empty cache) are preprocessing; the alignment's own
    seconds leave them out, so the parts of a pair's time add up to no more than its total."""
    import time

    from eval import cache, shapes

    slow = shapes.laplacian_eigen
    monkeypatch.setattr(shapes, "laplacian_eigen", lambda *a, **k: (time.sleep(3.0), slow(*a, **k))[1])
    monkeypatch.setenv("SNK_BENCH_CACHE", str(tmp_path / "cache"))
    cache.clear_memo()
    plan = plan_run("synthetic", "nn-xyz", {"align": "auto", "pose_sync": "off"}, pairs=1, out=tmp_path)
    execute(plan, progress=False)
    row = next(iter(store.load_rows(plan.rdir)))
    assert row["timings"]["preprocess_s"] > 6.0  # two shapes, three seconds each
    align_s = row["info"]["align_s"]
    assert 0.0 <= align_s < 3.0, align_s  # counted twice: over six seconds
    assert align_s + row["timings"]["preprocess_s"] <= row["timings"]["total_s"] + 1e-6, (align_s, row["timings"])


def test_zoomout_reads_the_stored_wks_map_and_counts_its_seconds(tmp_path, monkeypatch):
    """`zoomout` after `wks` on the same pair reads the stored `wks` map instead of fitting it again,
    gives the map it would compute, and counts the map's recorded seconds in its own match time; other
    settings are another map."""
    import time

    from baselines import matchers as bm
    from eval import cache

    monkeypatch.setenv("SNK_BENCH_CACHE", str(tmp_path / "cache"))
    cache.clear_memo()
    fits = []
    real_fit = bm.fit_descriptor_fmap
    monkeypatch.setattr(bm, "fit_descriptor_fmap", lambda *a, **k: (fits.append(1), time.sleep(2.0), real_fit(*a, **k))[2])

    def row(method, name, **sets):
        plan = plan_run("synthetic", method, pairs=1, out=tmp_path / name, sets=sets)
        execute(plan, progress=False)
        return next(iter(store.load_rows(plan.rdir))), store.load_arrays(plan.rdir, plan.pairs[0].id)

    wks_row, _ = row("wks", "wks")
    assert len(fits) == 1 and wks_row["timings"]["match_s"] > 2.0
    zo_row, zo_arrays = row("zoomout", "zoomout")
    assert len(fits) == 1  # the start was read back, not fitted again
    assert 2.0 < zo_row["info"]["reused_s"] <= wks_row["timings"]["match_s"]
    assert zo_row["timings"]["match_s"] > zo_row["info"]["reused_s"]
    for f in (tmp_path / "cache" / "pair-maps").glob("*.npz"):
        f.unlink()
    fresh_row, fresh_arrays = row("zoomout", "fresh")
    assert len(fits) == 2 and fresh_row["info"]["reused_s"] == 0.0
    np.testing.assert_array_equal(zo_arrays["p2p_21"], fresh_arrays["p2p_21"])
    assert fresh_row["mean_error_x100"] == zo_row["mean_error_x100"]
    row("wks", "other", w_lap=0.2)
    assert len(fits) == 3


def test_a_time_limit_interrupt_that_is_swallowed_is_raised_again():
    """Code that catches the first interruption (a finaliser, a library's callback) does not let the
    pair run on past its limit: the signal repeats until the block ends, and is gone after it."""
    import time

    from eval.limits import PairLimitExceeded, PeakRSS

    swallowed, t0 = 0, time.perf_counter()
    with pytest.raises(PairLimitExceeded):
        with PeakRSS(timeout_s=0.02):
            while time.perf_counter() - t0 < 2.0:
                try:
                    time.sleep(0.001)
                except PairLimitExceeded:
                    if swallowed:
                        raise
                    swallowed += 1
    assert swallowed == 1 and time.perf_counter() - t0 < 1.0
    with PeakRSS(timeout_s=0.02):
        pass
    time.sleep(0.2)  # no alarm lands after a block that ended in time


@pytest.mark.parametrize("slow", ["poller start", "arming"])
def test_a_time_limit_that_passes_while_the_block_starts_leaves_no_alarm(monkeypatch, slow):
    """On a loaded machine a 10 ms limit can pass inside `__enter__` (while the memory poller starts, or
    right after the timer is armed), where no `__exit__` runs: the repeating alarm must still be
    disarmed and the handlers restored, or it keeps interrupting whatever the process does next (it
    once killed a test worker)."""
    import signal
    import threading
    import time

    from eval import limits

    if slow == "poller start":
        start = threading.Thread.start
        monkeypatch.setattr(threading.Thread, "start", lambda self: (start(self), time.sleep(0.1)))
    else:
        arm = signal.setitimer

        def slow_arm(which, seconds, interval=0.0):
            arm(which, seconds, interval)
            if seconds:
                time.sleep(0.1)  # the limit passes before __enter__ returns
        monkeypatch.setattr(limits.signal, "setitimer", slow_arm)
    before = signal.getsignal(signal.SIGALRM)
    with pytest.raises(limits.PairLimitExceeded):
        with limits.PeakRSS(timeout_s=0.01):
            time.sleep(0.5)
    monkeypatch.undo()
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    assert signal.getsignal(signal.SIGALRM) is before
    time.sleep(0.2)  # no alarm lands afterwards
