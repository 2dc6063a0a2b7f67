"""One pair: claim it, load it, align and match it under the per-pair limits, score it, store its row."""

from __future__ import annotations

import dataclasses
import os
import platform
import shutil
import time
import traceback
import zipfile

import numpy as np
from threadpoolctl import threadpool_limits

from . import datasets as ds
from . import store
from .align import (CONTEST_PICK_BEFORE, DEFAULT_POSE_CONTEST, VOTE_PICK, align_source, contest_winner, pose_shapes,
                    with_choice)
from .diagnostics import map_diagnostics
from .limits import PairLimitExceeded, PeakRSS
from .matchers import MatchContext, load_plugins, matcher_config, run_matcher, warm_up
from .metrics import pair_errors, pair_summary
from .plan import RunOptions, RunPlan
from .pose_sync import SYNC_POSE_BEFORE, collection_degrees
from .provenance import versions


def pair_scorer(entry: dict, root, pair, shape1, truth: dict, geodesic: str = "heat"):
    """A function (p2p_21, sym=False) -> per-point error of a map of this pair, scored as a run scores it
    (against `.sym.vts` with sym=True); the geodesic rows are read once. Shared by the bench scripts."""
    src, rows = shape1.geodesics(ds.eval_sources(entry, root, pair.shape1), geodesic)

    def errors(p2p_21, sym: bool = False) -> np.ndarray:
        return pair_errors(np.asarray(p2p_21, dtype=np.int64), truth["sym1" if sym else "idx1"], truth["idx2"], src, rows)

    return errors


def prepare_shape(entry: dict, root, name: str, geodesic: str) -> None:
    """Load a target shape and cache its geodesic rows; an error is reported by its pairs, with the file."""
    try:
        ds.load_shape(entry, root, name).geodesics(ds.eval_sources(entry, root, name), geodesic)
    except Exception:  # the pairs of this shape fail below, each storing the message
        pass


def evaluate_pair(plan: RunPlan, pair, options: RunOptions) -> dict:
    """Claim the pair, run it, release it; a pair another live run holds, or has finished, is skipped.

    The pair runs on one BLAS thread whatever the process has (a `--jobs 1` run has every core, a
    joblib worker one): numpy's and scipy's solvers round differently on several, and the pose and the
    fit that follow amplify that into another map (docs/experiments.md s51). A matcher's own threads
    (`snk`'s `threads`) are torch's and are recorded in its configuration."""
    load_plugins(plan.plugins)
    warm_up(plan.method)
    done = (store.read_row(store.row_path(plan.rdir, pair.id)) or {}).get("status") == "ok"
    if done or not store.claim(plan.rdir, pair.id):  # finished meanwhile, or another live run holds it
        return {"pair_id": pair.id, "status": "elsewhere", "error": None, "mean_error_x100": None}
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            return score_pair(plan, pair, options)
    finally:
        store.release(plan.rdir, pair.id)


def seed_everything(seed: int) -> None:
    """numpy's and (where installed) torch's global generators, as every matcher starts from them."""
    np.random.seed(seed)
    try:
        import torch

        torch.manual_seed(seed)
    except ImportError:
        pass


def match_with_contest(plan: RunPlan, s1, s2, s1_in, s2_in, align_info: dict,
                       ctx: MatchContext, earlier: list[dict] = ()) -> tuple[dict, dict, dict]:
    """The matcher's output, the alignment record, and the outputs from the hypotheses a contest did not
    keep (empty without one). Where the alignment left a contest between pose hypotheses
    (`align_contest`) and the matcher reports an objective of its own (`info.objective`, lower is
    better; SNK's loss), the matcher also runs from the other hypotheses, each with its own scratch
    folder, and `contest_pick` decides: the map with the highest orientation score, the lowest
    distortion, or the lowest objective. No ground truth is involved. Each of an earlier run's outputs
    (`earlier`, earlier_outputs) is offered to the one fit whose pose it came from."""
    out = run_matcher(plan.method, s1_in, s2_in, plan.cfg, offered(ctx, earlier, align_info, align_info.get("align_choice")))
    contest = align_info.get("align_contest") or []
    if len(contest) < 2 or "objective" not in out.get("info", {}):
        return out, align_info, {}
    outs = {align_info["align_choice"]: out}
    for name in contest:
        if name not in outs:
            sub = dataclasses.replace(offered(ctx, earlier, align_info, name),
                                      scratch=None if ctx.scratch is None else ctx.scratch / f"pose-{name}")
            outs[name] = run_matcher(plan.method, *pose_shapes(s1, s2, align_info, name), plan.cfg, sub)
    objectives = {name: float(o["info"]["objective"]) for name, o in outs.items()}
    diagnostics = {name: map_diagnostics(o["p2p_21"], s1, s2) for name, o in outs.items()}
    win = contest_winner(plan.cfg.get("contest_pick", CONTEST_PICK_BEFORE), objectives, diagnostics)
    record = with_choice(align_info, win, objectives, diagnostics)
    degrees = collection_degrees(record)  # each hypothesis's side of the collection's pose, for the half-turn vote
    if degrees:
        record["align_contest_collection_deg"] = degrees
    # each hypothesis's loss curve: whether a shorter contest would have picked the same pose
    curves = {name: o["info"]["loss_curve"]["total"] for name, o in outs.items() if "loss_curve" in o["info"]}
    if curves:
        record["align_contest_curves"] = curves
    return outs[win], record, {name: o for name, o in outs.items() if name != win}


# What tells two rows' poses apart: the alignment's choice and rotations.
POSE_KEYS = ("align_choice", "align_rotation", "align_target_rotation")


def hypothesis_pose(align_info: dict, name: str | None) -> dict:
    """The pose a fit from hypothesis `name` of this alignment starts in, as a row records its own."""
    pose = {k: align_info.get(k) for k in POSE_KEYS}
    if name is not None and name != align_info.get("align_choice"):
        pose.update(align_choice=name, align_rotation=align_info["align_candidates"][name]["rotation"])
    return pose


def offered(ctx: MatchContext, earlier: list[dict], align_info: dict, name: str | None) -> MatchContext:
    """The context of the fit from hypothesis `name`: the earlier output fitted from that pose, if any."""
    pose = hypothesis_pose(align_info, name)
    return dataclasses.replace(ctx, earlier=next((e for e in earlier if e["pose"] == pose), None))


def same_machine(a: dict | None, b: dict | None) -> bool:
    """Whether two rows' `versions` name the same processor and libraries (the project's commit aside)."""
    drop = ("snk-bench", "snk-bench-commit")
    return bool(a and b) and {k: v for k, v in a.items() if k not in drop} == {k: v for k, v in b.items() if k not in drop}


def earlier_outputs(rdir, pair_id: str, method: str, align_info: dict) -> list[dict]:
    """This pair's outputs stored in the run folder `rdir` (`run --reuse`), in the frame the matcher
    returns them in, each with the pose it was fitted from (`pose`, offered only to the fit from that
    pose, `offered`): the row's kept fit and, in a `contest_pick=vote` row, every hypothesis's. Empty
    unless that row is finished, by the same method, on the same processor and libraries. Those are the
    conditions under which one configuration gives the same map twice (one BLAS thread a pair, each fit
    seeded on its own: docs/experiments.md s51)."""
    row = store.read_row(store.row_path(rdir, pair_id))
    if not row or row.get("status") != "ok" or row.get("method") != method:
        return []
    info = row.get("info", {})
    if not same_machine(row.get("versions"), versions()):
        return []
    try:
        arrays = store.load_arrays(rdir, pair_id)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):  # unreadable: the pair is fitted afresh
        return []

    def output(fit_info: dict, arr: dict, pose: dict) -> dict:
        X3 = arr.get("X3")
        if X3 is not None and "align_target_rotation" in align_info:  # undo the row's turn to the target's frame
            X3 = X3 @ np.asarray(align_info["align_target_rotation"])
        return {"run": row.get("config_hash"), "commit": row["versions"].get("snk-bench-commit"),
                "config": matcher_config(row["config"]),
                "info": {k: v for k, v in fit_info.items() if not k.startswith("align") and k != "map_sync"},
                "p2p_21": arr.get("p2p_21_own", arr["p2p_21"]),
                "C12": arr.get("C12"), "X3": X3, "pose": pose}

    outs = [output(info, arrays, hypothesis_pose(info, None))] if "p2p_21" in arrays else []
    for name, fit_info in info.get("align_contest_fits", {}).items():
        arr = hypothesis_arrays(arrays, name)
        if "p2p_21" in arr:
            outs.append(output(fit_info, arr, hypothesis_pose(info, name)))
    return outs


def hypothesis_arrays(arrays: dict, name: str) -> dict:
    """The arrays a `contest_pick=vote` row stored for hypothesis `name` (`KEY@name`), under their own keys."""
    suffix = f"@{name}"
    return {k[:-len(suffix)]: v for k, v in arrays.items() if k.endswith(suffix)}


def output_arrays(out: dict, errors, with_sym: bool, align_info: dict) -> tuple[dict, dict]:
    """(the arrays a row stores of one matcher output, its summary): the map, its per-point errors
    (against the symmetric truth too where there is one), the functional map and the matcher's own
    arrays, its deformed source turned back to the target's own frame."""
    p2p_21 = np.asarray(out["p2p_21"], dtype=np.int64)
    err = errors(p2p_21)
    err_sym = errors(p2p_21, sym=True) if with_sym else None
    arrays = {"p2p_21": p2p_21, "errors": err.astype(np.float32)}
    if err_sym is not None:
        arrays["errors_sym"] = err_sym.astype(np.float32)
    if out.get("C12") is not None:
        arrays["C12"] = np.asarray(out["C12"], dtype=np.float32)
    arrays.update(out.get("arrays", {}))
    if "X3" in arrays and "align_target_rotation" in align_info:  # back to the target's own frame
        arrays["X3"] = (arrays["X3"] @ np.asarray(align_info["align_target_rotation"]).T).astype(np.float32)
    return arrays, pair_summary(err, err_sym)


def score_pair(plan: RunPlan, pair, options: RunOptions) -> dict:
    """Run the matcher on one pair, score it, store the row; a failure is stored as a failed row."""
    ctx = MatchContext(plan.rdir / "pairs" / f"{pair.id}.work", options.quiet, pair.id)  # kept until stored
    row = {"pair_id": pair.id, "pair": [pair.a, pair.b], "shape1": pair.shape1, "shape2": pair.shape2,
           "dataset": plan.entry["name"], "rebuilt": bool(plan.entry.get("rebuilt")), "method": plan.method,
           "config": plan.cfg, "config_hash": store.run_key(plan.spec), "align": plan.cfg.get("align", "n/a"),
           "geodesic": plan.geodesic, "seed": plan.cfg.get("seed", 0),
           "versions": {**versions(), "snk-bench-commit": plan.commit},
           "host": platform.node(), "pid": os.getpid(), "started": time.time()}
    arrays = {}
    try:
        t0 = time.perf_counter()
        s1 = ds.load_shape(plan.entry, plan.root, pair.shape1)
        s2 = ds.load_shape(plan.entry, plan.root, pair.shape2)
        gt = ds.pair_truth(plan.entry, plan.root, pair)
        load_s = time.perf_counter() - t0
        seed_everything(int(plan.cfg.get("seed", 0)))
        for s in (s1, s2):  # shapes are shared between pairs (eval.datasets): this pair's computing only
            s.timings.pop("spectral_now_s", None)

        def spectral_now() -> float:  # seconds of the eigenpairs this pair has computed so far (cached ones: none)
            return s1.timings.get("spectral_now_s", 0.0) + s2.timings.get("spectral_now_s", 0.0)

        with PeakRSS(options.timeout_s, options.max_mem_mb) as mem:
            t1 = time.perf_counter()
            s1_in, s2_in, align_info = s1, s2, {}
            if "align" in plan.cfg:
                s1_in, s2_in, align_info = align_source(plan.cfg["align"], s1, s2, gt, plan.cfg.get("align_prior", "none"),
                                                        plan.cfg.get("pose_contest", DEFAULT_POSE_CONTEST), plan.pose_sync,
                                                        plan.cfg.get("pose_sync_trust"),
                                                        plan.cfg.get("pose_sync_contest") == "on",
                                                        plan.cfg.get("pose_sync_pose", SYNC_POSE_BEFORE))
                # eigenpairs the alignment computed count as preprocessing (below), not twice
                align_info["align_s"] = time.perf_counter() - t1 - spectral_now()
            earlier = [] if options.reuse is None else earlier_outputs(options.reuse, pair.id, plan.method, align_info)
            out, align_info, passed_over = match_with_contest(plan, s1, s2, s1_in, s2_in, align_info, ctx, earlier)
            match_wall = time.perf_counter() - t1
        info = {**out.get("info", {}), **align_info}
        # Spectral operators count as preprocessing at the cost they had when computed, cached or not;
        # computed in this pair, that cost lies inside the match's wall time and is taken out of it.
        spectral_s = s1.timings.get("spectral_s", 0.0) + s2.timings.get("spectral_s", 0.0)
        match_wall -= spectral_now()
        # Work read back instead of redone (a stored wks map, an earlier run's fit of any of the contest's
        # hypotheses) counts at its recorded cost.
        align_reused = float(align_info.get("align_map", {}).get("reused_s", 0.0))
        if "align_s" in info:
            info["align_s"] += align_reused
        match_wall += sum(float(o.get("info", {}).get("reused_s", 0.0)) for o in (out, *passed_over.values())) + align_reused
        extra_pre = float(info.get("preprocess_s", 0.0))
        t2 = time.perf_counter()
        errors = pair_scorer(plan.entry, plan.root, pair, s1, gt, plan.geodesic)
        arrays, summary = output_arrays(out, errors, "sym1" in gt, align_info)
        row.update(summary)
        # a contest has already checked the winner's map
        row["diagnostics"] = (align_info.get("align_contest_diagnostics", {}).get(info.get("align_choice"))
                              or map_diagnostics(arrays["p2p_21"], s1, s2))
        if passed_over:  # scored after the choice, for analysis of the contest rule; the choice never reads it
            others = {name: output_arrays(o, errors, "sym1" in gt, align_info) for name, o in passed_over.items()}
            info["align_contest_errors_x100"] = {info["align_choice"]: row["mean_error_x100"],
                                                 **{name: o[1]["mean_error_x100"] for name, o in others.items()}}
            if plan.cfg.get("contest_pick") == VOTE_PICK:  # every hypothesis's fit, for the run's vote to keep
                fits = {info["align_choice"]: (out, arrays, summary), **{n: (passed_over[n], *others[n]) for n in others}}
                info["align_contest_fits"] = {n: o.get("info", {}) for n, (o, _, _) in fits.items()}
                info["align_contest_summaries"] = {n: summ for n, (_, _, summ) in fits.items()}
                arrays = {**arrays, **{f"{k}@{n}": v for n, (_, arr, _) in fits.items() for k, v in arr.items()}}
        row.update({"status": "ok", "error": None, "n1": s1.n, "n2": s2.n,
                    "timings": {"load_s": load_s, "preprocess_s": spectral_s + extra_pre,
                                "match_s": match_wall - extra_pre, "total_s": spectral_s + match_wall,
                                "eval_s": time.perf_counter() - t2},
                    "peak_rss_mb": mem.peak, "peak_rss_delta_mb": mem.peak - mem.start, "info": info})
    except (Exception, PairLimitExceeded) as exc:  # one bad pair must not stop a benchmark of hundreds
        row.update({"status": "failed", "error": f"{type(exc).__name__}: {exc}",
                    "traceback": traceback.format_exc(limit=8)})
        arrays = {}
    row["finished"] = time.time()
    store.write_pair(plan.rdir, row, arrays)
    if row["status"] == "ok":
        shutil.rmtree(ctx.scratch, ignore_errors=True)
    return {k: row.get(k) for k in ("pair_id", "status", "error", "mean_error_x100")}


def kept_hypothesis(row: dict, arrays: dict, name: str, vote: dict) -> tuple[dict, dict]:
    """A `contest_pick=vote` row and its arrays with the contest's hypothesis `name` kept: its map,
    errors, matcher record, summary and diagnostics (score_pair stored them for every hypothesis),
    with the vote's record (`align_vote`). What the row would be had the pair picked `name` itself."""
    info = row["info"]
    align = {k: v for k, v in info.items() if k.startswith("align")}
    kept_info = {**info["align_contest_fits"][name], **align, "align_choice": name,
                 "align_rotation": info["align_candidates"][name]["rotation"], "align_vote": vote}
    kept_arrays = {**{k: v for k, v in arrays.items() if "@" in k}, **hypothesis_arrays(arrays, name)}
    kept_row = {**row, **info["align_contest_summaries"][name], "diagnostics": info["align_contest_diagnostics"][name],
                "info": kept_info}
    return kept_row, kept_arrays

