"""The ground-truth-free alignment: pose hypotheses, the choice between them, the canonical frame of
regime ii, and the choice on FAUST_r training pairs where the stored pose or the fit is far off."""

from __future__ import annotations

import numpy as np
import pytest

from eval.align import (FACING_LIMIT, align_source, canonical_frame, choose_pose, half_turns, random_rotation,
                        rigid_rotation, rms_residual, rotation_angle)


def _skewed_cloud(rng, n=2000):
    pts = rng.normal(size=(n, 3)) * [3.0, 1.5, 0.5]
    return pts + 0.4 * pts**2 * [0.2, 0.5, 1.0]  # a third moment along every axis


def test_canonical_frame_gives_the_same_points_whatever_the_rotation():
    rng = np.random.default_rng(0)
    pts = _skewed_cloud(rng)
    ref = (pts - pts.mean(0)) @ canonical_frame(pts)
    for _ in range(5):
        turned = pts @ random_rotation(rng)
        Q = canonical_frame(turned)
        assert np.linalg.det(Q) == pytest.approx(1.0)
        assert np.abs((turned - turned.mean(0)) @ Q - ref).max() < 1e-9
    assert np.all(np.diff(ref.var(0)) < 0)  # axes sorted by variance


def test_half_turns_are_180_degree_rotations_that_keep_one_axis():
    pts = _skewed_cloud(np.random.default_rng(1))
    turns = half_turns(pts)
    assert len(turns) == 3
    for Q in turns.values():
        assert rotation_angle(Q) == pytest.approx(180.0)
        assert np.allclose(Q @ Q, np.eye(3))


def test_a_rotated_copy_reads_its_shapes_eigenpairs_and_records_their_seconds_on_the_shape(tmp_path, monkeypatch):
    """A matcher given the turned source reads the source's cached eigenpairs; their seconds must reach
    the row, which reads the pair's own shapes (before, a warm-cache row of a turned pair left them out)."""
    from eval import cache
    from eval.align import rotated
    from eval.shapes import Shape
    from eval.synthetic import make_shape

    monkeypatch.setenv("SNK_BENCH_CACHE", str(tmp_path / "cache"))
    cache.clear_memo()
    Shape("blob", *make_shape("blob_00")[:2]).spectral(50)  # computed and stored once, as an earlier run would
    cache.clear_memo()
    shape = Shape("blob", *make_shape("blob_00")[:2])  # the pair's shape in a later process: a warm cache
    copy = rotated(shape, random_rotation(np.random.default_rng(0)))
    evals, evecs, _ = copy.spectral(50)
    assert copy.key == shape.key and "spectral_now_s" not in shape.timings
    assert shape.timings.get("spectral_s", 0.0) > 0.0 and shape.timings["spectral_s"] == copy.timings["spectral_s"]
    assert np.array_equal(evals, shape.spectral(50)[0])


def test_the_fit_scores_best_and_a_turn_worst_through_a_correct_map():
    rng = np.random.default_rng(2)
    x1 = _skewed_cloud(rng, 800)
    R = random_rotation(rng)
    x2 = (x1 + 0.02 * rng.normal(size=x1.shape)) @ R.T  # x2 @ R = x1 up to noise
    fit = rigid_rotation(x2, x1)
    assert rotation_angle(fit.T @ R) < 1.0
    scores = {"none": rms_residual(x2, x1, np.eye(3)), "fit": rms_residual(x2, x1, fit)}
    scores.update({n: rms_residual(x2, x1, fit @ Q) for n, Q in half_turns(x1).items()})
    assert min(scores, key=scores.get) == "fit"
    assert min(v for k, v in scores.items() if k.startswith("turn")) > 10 * scores["fit"]


def test_the_upright_prior_keeps_the_stored_pose_unless_a_hypothesis_is_clearly_better():
    scores = {"none": 1.0, "fit": 0.95, "fit-turn0": 2.0}
    assert choose_pose(scores, "none") == ("fit", [])
    assert choose_pose(scores, "upright") == ("none", [])
    near, far = {"none": 0.0, "fit": 20.0, "fit-turn0": 170.0}, {"none": 0.0, "fit": 100.0, "fit-turn0": 80.0}
    assert choose_pose({**scores, "fit": 0.6}, "upright", angles=near) == ("fit", [])
    # a clearly better hypothesis far from the stored pose is weighed against it by the matcher's objective
    assert choose_pose({**scores, "fit": 0.6}, "upright", angles=far) == ("fit", ["none", "fit"])
    assert choose_pose({**scores, "fit": 0.6}, "facing", angles=far) == ("fit", ["none", "fit"])
    with pytest.raises(ValueError, match="resolved prior"):
        choose_pose(scores, "protocol")


def test_the_facing_prior_never_turns_the_source_around():
    """A fit turned close to 180 degrees from the stored pose (the front-back swap of a turned map) may
    score best; under `facing` it is out of the running and the next hypothesis within the limit is
    weighed against the stored pose as under `upright`."""
    scores = {"none": 1.0, "fit": 0.5, "fit-raw": 0.6, "fit-turn0": 0.85}
    angles = {"none": 0.0, "fit": 172.0, "fit-raw": 177.0, "fit-turn0": 13.0}
    assert choose_pose(scores, "upright", angles) == ("fit", ["none", "fit"])
    assert choose_pose(scores, "facing", angles) == ("fit-turn0", [])  # 0.85 < 0.9 x the stored pose's 1.0
    assert choose_pose({**scores, "fit-turn0": 0.95}, "facing", angles) == ("none", [])
    assert choose_pose({**scores, "fit-raw": 0.6}, "facing", {**angles, "fit-raw": FACING_LIMIT}) == ("fit-raw", ["none", "fit-raw"])


def _faust_pair(data_root, a, b):
    from eval import datasets as ds
    from protocols import get_protocol

    entry = get_protocol("faust")
    p = next(p for p in ds.all_pairs(entry, data_root, "train")[0] if (p.shape1, p.shape2) == (a, b))
    s1, s2 = ds.load_shape(entry, data_root, p.shape1), ds.load_shape(entry, data_root, p.shape2)
    return s1, s2, ds.pair_truth(entry, data_root, p)


@pytest.mark.data
@pytest.mark.parametrize("pair, choice", [
    (("tr_reg_002", "tr_reg_008"), "fit"),   # pose 8 is stored turned: 84 degrees from the oracle
    (("tr_reg_035", "tr_reg_053"), "none"),  # the map is turned: its fit is 167 degrees off
])
def test_auto_with_the_upright_prior_avoids_the_far_candidate(data_root, pair, choice):
    s1, s2, truth = _faust_pair(data_root, *pair)
    R_oracle = rigid_rotation(s2.verts_unit[truth["idx2"]], s1.verts_unit[truth["idx1"]])
    t1, t2, info = align_source("auto", s1, s2, truth, prior="upright")
    assert t1 is s1
    assert info["align_choice"] == choice
    assert info["align_contest"] == (["none", "fit"] if choice == "fit" else [])  # 82 degrees from the stored pose
    R = np.asarray(info["align_rotation"])
    assert np.allclose(t2.verts_unit, s2.verts_unit @ R)
    assert rotation_angle(R.T @ R_oracle) < 30
    far = max(c["degrees_from_stored"] for c in info["align_candidates"].values())
    assert far > 150  # the half-turns were weighed and rejected
    assert set(info["align_candidates"]) >= {"none", "fit", "fit-trimmed", "fit-raw", "fit-turn0"}


@pytest.mark.data
def test_the_facing_prior_keeps_a_turned_map_from_turning_the_source(data_root):
    """FAUST_r training pair 000/055: the wks map is turned, its fit lands 178 degrees from the stored
    pose (and the oracle), and the upright rule takes it; `facing` keeps a pose near the oracle."""
    s1, s2, truth = _faust_pair(data_root, "tr_reg_000", "tr_reg_055")
    R_oracle = rigid_rotation(s2.verts_unit[truth["idx2"]], s1.verts_unit[truth["idx1"]])
    off = {}
    for prior in ("upright", "facing"):
        _, _, info = align_source("auto", s1, s2, truth, prior=prior)
        off[prior] = rotation_angle(np.asarray(info["align_rotation"]).T @ R_oracle)
    assert off["upright"] > 150 and off["facing"] < 30


@pytest.mark.data
def test_auto_without_a_prior_sees_the_same_pair_whatever_the_rotation(data_root):
    """Regime ii: turning both shapes leaves what the matcher sees unchanged (the target's canonical
    frame, the source fitted onto it), up to rounding."""
    from eval.align import rotated

    s1, s2, truth = _faust_pair(data_root, "tr_reg_002", "tr_reg_008")
    a1, a2, info = align_source("auto", s1, s2, truth, prior="none")
    rng = np.random.default_rng(3)
    b1, b2, info_rot = align_source("auto", rotated(s1, random_rotation(rng)), rotated(s2, random_rotation(rng)),
                                    truth, prior="none")
    assert info_rot["align_choice"] == info["align_choice"]
    assert np.abs(b1.verts_unit - a1.verts_unit).max() < 1e-6
    assert np.abs(b2.verts_unit - a2.verts_unit).max() < 1e-6


def test_a_pose_contest_keeps_the_hypothesis_with_the_lowest_matcher_objective():
    """The source stored half-turned: a matcher whose own objective is the poses' disagreement (mean
    nearest-neighbour distance) wins the contest from the fitted pose, and the record says so; a matcher
    that reports no objective is run once, from the chosen pose, and the record is left as it was."""
    from scipy.spatial import cKDTree

    from eval.matchers import MATCHERS, register

    calls = []

    def nn_match(shape1, shape2, cfg):
        calls.append(cfg["tag"])
        dist, p2p_21 = cKDTree(shape1.verts).query(shape2.verts)
        out = {"p2p_21": p2p_21}
        if cfg["tag"] == "with-objective":
            out["info"] = {"objective": float(dist.mean()), "loss_curve": {"total": [2 * float(dist.mean()), float(dist.mean())]}}
        return out

    register("test-contest-nn", {"tag": ""}, "a test matcher")(nn_match)
    try:
        _contest_checks(calls)
    finally:
        MATCHERS.pop("test-contest-nn")


def _contest_checks(calls):
    from types import SimpleNamespace

    from eval.align import rotated
    from eval.evaluate import match_with_contest
    from eval.matchers import MatchContext
    from eval.shapes import Shape
    from eval.synthetic import make_shape

    verts, faces, _ = make_shape("blob_00")
    s1 = Shape("a", verts, faces)
    turn = np.diag([1.0, -1.0, -1.0])  # half-turn about x
    s2 = rotated(Shape("b", verts, faces), turn)
    info = {"align_choice": "none", "align_contest": ["none", "fit"],
            "align_candidates": {"none": {"rotation": np.eye(3).tolist()}, "fit": {"rotation": turn.T.tolist()}}}
    s1u = rotated(s1, np.eye(3))
    plan = SimpleNamespace(method="test-contest-nn", cfg={"tag": "with-objective"})
    out, record, passed_over = match_with_contest(plan, s1u, s2, s1u, s2, info, MatchContext())
    assert record["align_choice"] == "fit" and calls == ["with-objective", "with-objective"]
    assert list(passed_over) == ["none"] and len(passed_over["none"]["p2p_21"]) == len(verts)
    objectives = record["align_contest_objectives"]
    assert objectives["fit"] < 1e-9 and objectives["none"] > 0.02  # measured 0.043 on the unit-area blob
    assert {k: v[-1] for k, v in record["align_contest_curves"].items()} == objectives  # each hypothesis's own curve
    assert np.array_equal(out["p2p_21"], np.arange(len(verts)))  # the half-turn undone: the identity map
    plan.cfg = {"tag": "no-objective"}
    out, record, passed_over = match_with_contest(plan, s1u, s2, s1u, s2, info, MatchContext())
    assert record is info and calls[2:] == ["no-objective"] and passed_over == {}


def test_the_orientation_pick_keeps_a_direct_map_over_a_mirrored_one_of_lower_objective():
    """A matcher whose objective prefers its mirrored map from the stored pose: `contest_pick=objective`
    keeps that map, the default (`orientation`) the direct one from the fitted pose; both record every
    hypothesis's diagnostics."""
    import trimesh
    from scipy.spatial import cKDTree
    from types import SimpleNamespace

    from eval.align import DEFAULT_CONTEST_PICK, rotated
    from eval.evaluate import match_with_contest
    from eval.matchers import MATCHERS, MatchContext, register
    from eval.shapes import Shape

    sphere = trimesh.creation.icosphere(subdivisions=2)
    verts, faces = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    mirror = cKDTree(verts).query(verts * [-1.0, 1.0, 1.0])[1]  # the icosphere is symmetric about x = 0
    assert np.abs(verts[mirror] - verts * [-1.0, 1.0, 1.0]).max() < 1e-9
    s1 = rotated(Shape("a", verts, faces), np.eye(3))
    c, s = np.cos(0.6), np.sin(0.6)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # not a symmetry of the icosphere
    s2 = rotated(Shape("b", verts, faces), turn)

    def match(shape1, shape2, cfg):
        dist, p2p_21 = cKDTree(shape1.verts).query(shape2.verts)
        if dist.max() < 1e-9:  # from the fitted pose: the direct map
            return {"p2p_21": p2p_21, "info": {"objective": 1.0}}
        return {"p2p_21": mirror, "info": {"objective": 0.5}}  # from the stored pose: mirrored, "better" objective

    register("test-contest-mirror", {"contest_pick": ""}, "a test matcher")(match)
    info = {"align_choice": "none", "align_contest": ["none", "fit"],
            "align_candidates": {"none": {"rotation": np.eye(3).tolist()}, "fit": {"rotation": turn.T.tolist()}}}
    try:
        picked = {}
        for pick in ("objective", DEFAULT_CONTEST_PICK):
            plan = SimpleNamespace(method="test-contest-mirror", cfg={"contest_pick": pick})
            out, record, passed_over = match_with_contest(plan, s1, s2, s1, s2, info, MatchContext())
            picked[pick] = record["align_choice"]
            diag = record["align_contest_diagnostics"]
            assert diag["fit"]["orientation"] > 0.95 and diag["none"]["orientation"] < 0.05
            assert set(passed_over) == {"none", "fit"} - {picked[pick]}
        assert picked == {"objective": "none", "orientation": "fit"}
    finally:
        MATCHERS.pop("test-contest-mirror")


@pytest.mark.data
def test_a_contested_real_pair_stores_every_hypothesis_diagnostics_and_error(data_root, tmp_path, bench_script):
    """FAUST_r training pair 054/058 is stored 96 degrees from the oracle pose and its rigid fit 3 degrees
    from it, so the default rule contests them. Run end to end with a nearest-neighbour matcher that
    reports an objective: the row keeps the hypothesis whose map is best oriented, and records each
    hypothesis's objective, diagnostics and (scored after the choice) error; an export ships that record,
    so every pick reads off the shipped rows as off the results folder. (The pair's own rule: the
    collection's synchronisation, over the training split, is off.)"""
    from scipy.spatial import cKDTree

    from eval import store
    from eval.matchers import MATCHERS, register
    from eval.runner import execute, plan_run

    def match(shape1, shape2, cfg):
        dist, p2p_21 = cKDTree(shape1.verts_unit).query(shape2.verts_unit)
        return {"p2p_21": p2p_21, "info": {"objective": float(dist.mean())}}

    register("test-contest-xyz", {"align": "auto"}, "a test matcher")(match)
    try:
        rows = {}
        for pick in ("orientation", "objective"):
            plan = plan_run("faust", "test-contest-xyz", {"contest_pick": pick, "pose_sync": "off"},
                            pair="tr_reg_054,tr_reg_058",
                            split="train", out=tmp_path, data_root=str(data_root))
            execute(plan, progress=False)
            rows[pick] = store.load_rows(plan.rdir)[0]
    finally:
        MATCHERS.pop("test-contest-xyz")
    for pick, row in rows.items():
        info = row["info"]
        assert row["status"] == "ok" and info["align_contest"] == ["none", "fit"] and row["config"]["contest_pick"] == pick
        diag, errors = info["align_contest_diagnostics"], info["align_contest_errors_x100"]
        assert set(diag) == set(errors) == {"none", "fit"}
        assert errors[info["align_choice"]] == row["mean_error_x100"]
        assert row["diagnostics"]["orientation"] == pytest.approx(diag[info["align_choice"]]["orientation"])
        assert errors["none"] > 2 * errors["fit"]  # the stored pose is the wrong one here
    assert rows["orientation"]["info"]["align_choice"] == max(diag, key=lambda k: diag[k]["orientation"])
    objectives = rows["objective"]["info"]["align_contest_objectives"]
    assert rows["objective"]["info"]["align_choice"] == min(objectives, key=objectives.get)

    from eval.export import export_runs

    readoff = bench_script("pose_gap").contest_readoff
    export_runs(store.read_runs(tmp_path), tmp_path / "shipped", {})
    shipped = {r.spec["config"]["contest_pick"]: r.ok for r in store.read_runs(tmp_path / "shipped")}
    assert set(shipped) == set(rows)
    for pick, row in rows.items():
        back = shipped[pick][0]["info"]
        assert back["align_contest"] == row["info"]["align_contest"]
        assert back["align_contest_errors_x100"] == pytest.approx(row["info"]["align_contest_errors_x100"], rel=1e-5)
        mine, theirs = readoff([row]), readoff(shipped[pick])
        assert set(theirs) == set(mine)
        for name in mine:
            assert theirs[name] == pytest.approx(mine[name], rel=1e-5)


def test_close_calls_name_the_pairs_a_lower_score_contest_would_add(bench_script):
    """bench/facing_check.py lists the pairs kept in the stored pose while a fit turned over 30 degrees,
    within the facing limit, scores lower inside the upright margin (docs/experiments.md, section 40)."""
    def row(pair, **cands):  # name=(score, degrees from the stored pose)
        c = {k: {"score": s, "stored": a, "off": a / 2} for k, (s, a) in {"none": (1.0, 0.0), **cands}.items()}
        return {"pair": pair, "cands": c}

    rows = [row("close", fit=(0.95, 40.0)), row("near", fit=(0.95, 20.0)), row("taken", fit=(0.8, 40.0)),
            row("higher", fit=(1.02, 40.0)), row("behind", fit=(0.93, 170.0), **{"fit-trimmed": (0.97, 50.0)})]
    calls = bench_script("facing_check").close_calls(rows)
    assert [(k["pair"], k["best"]) for k in calls] == [("close", "fit"), ("behind", "fit-trimmed")]
    assert calls[1]["ratio"] == pytest.approx(0.97) and calls[1]["best_off"] == pytest.approx(25.0)


def test_pose_contest_criteria_read_off_recorded_fits(bench_script):
    """bench/pose_contest.py keeps, per contest, the fit each criterion prefers: the harness's own
    contest_pick rules, and the agreement with the descriptor map (lowest distance wins); fits recorded
    before the agreement was leave that criterion out instead of guessing (docs/experiments.md, s44)."""
    def fit(hyp, error, orientation, agree, score=0.2):
        return {"dataset": "faust", "pair": "p", "hyp": hyp, "error": error, "orientation": orientation,
                "distortion": 0.03, "best_loss": 50.0, "score": score, "agreement": {"mean": agree, "median": agree}}

    pc = bench_script("pose_contest")
    verts1 = np.array([[0.0, 0, 0], [3.0, 4.0, 0], [0, 0, 1.0]])
    a = pc.agreement(np.array([0, 1, 2, 2]), np.array([1, 1, 2, 0]), verts1)
    assert a["mean"] == pytest.approx(1.5) and a["median"] == pytest.approx(0.5)
    contests = [[fit("none", 50.0, 0.95, 0.30, 0.25), fit("fit", 2.0, 0.90, 0.02, 0.18)],
                [fit("none", 2.5, 0.97, 0.10, 0.30), fit("fit", 20.0, 0.93, 0.05, 0.20)]]
    assert pc.picked_errors(contests, "orientation") == [50.0, 2.5]
    assert pc.picked_errors(contests, "agreement (median)") == [2.0, 20.0]
    assert pc.picked_errors(contests, "rigid score") == [2.0, 20.0]
    del contests[1][0]["agreement"]
    assert pc.picked_errors(contests, "agreement (mean)") is None
    assert pc.picked_errors(contests, "orientation") == [50.0, 2.5]
    assert pc.picked_errors(contests, "rigid score") == [2.0, 20.0]  # it reads the score, which every fit has


def test_an_earlier_output_is_offered_only_to_the_fit_from_its_own_pose():
    """`run --reuse` in a contest: each of the earlier row's outputs goes to the hypothesis it was fitted
    from (its choice and rotation, in the same target frame), and to no other."""
    from eval.evaluate import hypothesis_pose, offered
    from eval.matchers import MatchContext

    turn = np.diag([1.0, -1.0, -1.0]).tolist()
    info = {"align_choice": "fit", "align_rotation": np.eye(3).tolist(), "align_target_rotation": turn,
            "align_candidates": {"fit": {"rotation": np.eye(3).tolist()}, "fit-turn0": {"rotation": turn}}}
    earlier_turned = {"pose": {"align_choice": "fit-turn0", "align_rotation": turn, "align_target_rotation": turn}}
    earlier_fit = {"pose": hypothesis_pose(info, "fit")}
    ctx = MatchContext()
    assert offered(ctx, [earlier_turned], info, "fit-turn0").earlier is earlier_turned
    assert offered(ctx, [earlier_turned], info, "fit").earlier is None
    assert offered(ctx, [earlier_turned], {**info, "align_target_rotation": np.eye(3).tolist()}, "fit-turn0").earlier is None
    assert hypothesis_pose(info, "fit") == {k: info[k] for k in ("align_choice", "align_rotation", "align_target_rotation")}
    both = [earlier_fit, earlier_turned]  # a vote row's outputs: one a hypothesis
    assert offered(ctx, both, info, "fit").earlier is earlier_fit
    assert offered(ctx, both, info, "fit-turn0").earlier is earlier_turned
    assert offered(ctx, [], info, "fit").earlier is None
