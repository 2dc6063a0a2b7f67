"""Reading maps made elsewhere: every kind of bad map is a clear error naming the file."""

from __future__ import annotations

import numpy as np
import pytest

from eval.io import DataError
from eval.score import map_file, read_map

N_TARGET, N_SOURCE = 50, 40


def _write(tmp_path, name, values, fmt="txt"):
    path = tmp_path / f"{name}.{fmt}"
    if fmt == "npy":
        np.save(path, np.asarray(values))
    else:
        path.write_text("\n".join(str(v) for v in values) + "\n")
    return path


def test_a_good_map_reads_back_zero_and_one_based(tmp_path):
    rng = np.random.default_rng(0)
    p2p = rng.integers(0, N_TARGET, N_SOURCE)
    assert np.array_equal(read_map(_write(tmp_path, "a__b", p2p), N_TARGET, N_SOURCE), p2p)
    assert np.array_equal(read_map(_write(tmp_path, "c__d", p2p + 1), N_TARGET, N_SOURCE, one_based=True), p2p)
    assert np.array_equal(read_map(_write(tmp_path, "e__f", p2p, "npy"), N_TARGET, N_SOURCE), p2p)


@pytest.mark.parametrize("values, one_based, message", [
    (np.arange(N_SOURCE - 3), False, "37 entries, expected one per source vertex (40)"),
    (np.arange(N_TARGET) % N_TARGET, False, "other direction"),
    (np.r_[np.arange(N_SOURCE - 1), N_TARGET], False, "pass --one-based"),
    (np.r_[np.arange(N_SOURCE - 1), -3], False, "index -3 is out of range"),
    (np.r_[np.arange(N_SOURCE - 1), 0], True, "drop --one-based"),
    (np.r_[np.arange(N_SOURCE - 1), 2.5], False, "non-integer"),
    (np.r_[np.arange(N_SOURCE - 1), np.nan], False, "NaN"),
])
def test_bad_maps_are_errors_that_name_the_file(tmp_path, values, one_based, message):
    path = _write(tmp_path, "x__y", values)
    with pytest.raises(DataError) as err:
        read_map(path, N_TARGET, N_SOURCE, one_based)
    assert str(path) in str(err.value) and message in str(err.value)


def test_unreadable_and_missing_map_files(tmp_path):
    (tmp_path / "bad__map.txt").write_text("12\nnot a number\n")
    with pytest.raises(DataError, match="bad__map.txt: unreadable"):
        read_map(tmp_path / "bad__map.txt", N_TARGET, N_SOURCE)
    with pytest.raises(DataError, match="no map for pair p__q"):
        map_file(tmp_path, "p__q")
    _write(tmp_path, "two__maps", np.arange(3))
    _write(tmp_path, "two__maps", np.arange(3), "npy")
    with pytest.raises(DataError, match="two maps"):
        map_file(tmp_path, "two__maps")


# --- `snk-bench score` end to end: maps written elsewhere, scored as a run scores its own ---------------

def _score(*args):
    from click.testing import CliRunner

    from eval.cli import main

    return CliRunner().invoke(main, ["score", *args])


def _stored_maps(res, tmp_path, method="zoomout", dataset="synthetic", n=3, one_based=False):
    """A run of `method`, its maps written out as another tool would write them; the run's rows."""
    from eval.runner import execute, plan_run
    from eval.store import load_arrays, read_run

    plan = plan_run(dataset, method, pairs=n, out=res)
    execute(plan, progress=False)
    maps = tmp_path / f"maps-{method}"
    maps.mkdir()
    rows = read_run(plan.rdir).ok
    for row in rows:
        p2p = load_arrays(plan.rdir, row["pair_id"])["p2p_21"] + (1 if one_based else 0)
        np.savetxt(maps / f"{row['pair_id']}.txt", p2p, fmt="%d")
    return maps, {r["pair_id"]: r for r in rows}


def _imported_rows(res):
    from eval.store import read_runs

    runs = [r for r in read_runs(res) if r.spec["method"] == "imported"]
    assert len(runs) == 1
    return {r["pair_id"]: r for r in runs[0].ok}


def test_score_gives_a_run_s_own_numbers_for_its_maps(tmp_path):
    """A run's maps, written to files 1-based and read back with --one-based, score to the run's own
    per-pair errors and diagnostics; the reports list them as imported, with no runtime."""
    from reports.tables import leaderboard

    res = tmp_path / "res"
    maps, rows = _stored_maps(res, tmp_path, one_based=True)
    out = _score("-d", "synthetic", "--maps", str(maps), "--name", "zo-elsewhere", "--one-based", "--skip-missing",
                 "--results", str(res), "--no-plot")
    assert out.exit_code == 0, out.output
    imported = _imported_rows(res)
    assert set(imported) == set(rows)
    for pid, row in rows.items():
        assert imported[pid]["mean_error_x100"] == pytest.approx(row["mean_error_x100"], abs=1e-9)
        assert imported[pid]["diagnostics"]["orientation"] == pytest.approx(row["diagnostics"]["orientation"], abs=1e-9)
    wide, runs = leaderboard(res, with_quoted=False)
    kinds = dict(zip(runs["method"], runs["kind"]))
    assert kinds["zo-elsewhere (imported)"] == "measured (imported)" and kinds["zoomout"] == "measured"
    assert np.isnan(runs.set_index("method").loc["zo-elsewhere (imported)", "s_per_pair"])  # reading is not running


def test_maps_written_by_pyfmaps_score_like_the_peer_run(tmp_path, data_root):
    """Maps made by pyfmaps itself on the FAUST_r fixture pair, saved as .npy, score to the error of the
    pyfm-wks peer run of the same pair."""
    from baselines.peers import pyfm_model
    from eval import datasets as ds
    from eval.runner import execute, plan_run
    from protocols import get_protocol

    res = tmp_path / "res"
    plan = plan_run("fixture", "pyfm-wks", out=res)
    execute(plan, progress=False)
    (pair,) = plan.pairs
    entry = get_protocol("fixture")
    s1, s2 = ds.load_shape(entry, data_root, pair.shape1), ds.load_shape(entry, data_root, pair.shape2)
    maps = tmp_path / "pyfm"
    maps.mkdir()
    np.save(maps / f"{pair.id}.npy", np.asarray(pyfm_model(s1, s2, plan.cfg).get_p2p()))
    out = _score("-d", "fixture", "--maps", str(maps), "--name", "pyfmaps", "--results", str(res), "--no-plot")
    assert out.exit_code == 0, out.output
    from eval.store import read_runs

    peer = next(r for r in read_runs(res) if r.spec["method"] == "pyfm-wks").ok[0]
    row = _imported_rows(res)[pair.id]
    assert row["mean_error_x100"] == pytest.approx(peer["mean_error_x100"], abs=1e-9)
    assert row["mean_error_x100"] < 20  # a real map, not noise (random maps on FAUST_r score about 50)


def test_bad_map_folders_are_one_clear_error_naming_each_file(tmp_path):
    """Missing, wrong-length, out-of-range, wrong-direction and misnamed maps: nothing is stored, and
    the message names every bad file."""
    from eval.runner import plan_run

    res = tmp_path / "res"
    plan = plan_run("synthetic", "nn-xyz", out=res)
    pairs = plan.pairs[:5]  # synthetic shapes differ in vertex count, so a reversed map is detectable
    maps = tmp_path / "bad"
    maps.mkdir()
    from eval import datasets as ds

    n = {p.id: (ds.load_shape(plan.entry, plan.root, p.shape1).n, ds.load_shape(plan.entry, plan.root, p.shape2).n)
         for p in pairs}
    n1, n2 = n[pairs[0].id]
    np.savetxt(maps / f"{pairs[0].id}.txt", np.arange(n2 - 5) % n1, fmt="%d")          # wrong length
    np.savetxt(maps / f"{pairs[1].id}.txt", np.full(n[pairs[1].id][1], n[pairs[1].id][0] + 7), fmt="%d")  # out of range
    m1, m2 = n[pairs[2].id]
    np.save(maps / f"{pairs[2].id}.npy", np.arange(m1) % m2)                        # target -> source
    np.savetxt(maps / f"{pairs[3].b}__{pairs[3].a}.txt", np.zeros(n[pairs[3].id][1]), fmt="%d")  # other order
    out = _score("-d", "synthetic", "--maps", str(maps), "--name", "bad", "--results", str(res), "--no-plot")
    assert out.exit_code != 0
    msg = out.output
    assert f"{pairs[0].id}.txt: {n2 - 5} entries, expected one per source vertex ({n2})" in msg
    assert f"{pairs[1].id}.txt: index {n[pairs[1].id][0] + 7} is out of range" in msg
    assert m1 != m2 and f"{pairs[2].id}.npy" in msg and "other direction" in msg
    assert f"{pairs[3].b}__{pairs[3].a}.txt: the harness names this pair {pairs[3].id}" in msg
    assert f"{pairs[4].id}.txt (or .npy): no map for pair" in msg  # every other pair is missing
    assert not (res.exists() and any(res.rglob("*.json")))  # nothing was stored
    out = _score("-d", "synthetic", "--maps", str(tmp_path / "nowhere"), "--name", "x", "--results", str(res))
    assert out.exit_code != 0 and "nowhere: no such folder of maps" in out.output
