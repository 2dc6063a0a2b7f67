"""The runner: protocol -> pairs -> matcher -> metric -> stored rows, pairs in parallel through joblib.

This module only orchestrates: the plan comes from eval.plan, one pair's work from eval.evaluate, the
parallel backend from eval.backends; `execute` runs the unfinished pairs and summarises the stored rows.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from . import datasets as ds
from . import map_sync, pose_sync, store
from .backends import parallel_backend
from .cache import content_key
from .align import VOTE_PICK, contest_winner
from .evaluate import evaluate_pair, kept_hypothesis, prepare_shape
from .io import atomic_write_text
from .metrics import summarise_run
from .plan import RunOptions, RunPlan, pairwise_plan, plan_run
from .provenance import this_commit

__all__ = ["RunOptions", "RunPlan", "execute", "plan_run", "summarise"]


def execute(plan: RunPlan, **changes) -> dict:
    """Run every unfinished pair of the plan, then summarise all of its stored rows.

    Keyword arguments change fields of the plan's RunOptions for this call (`progress=False`, `jobs=2`).
    A plan with `map_sync` runs its pairwise run (the same options without it, in the same results
    folder), then settles that run's rows into its own folder (settle_map_sync).
    """
    options = dataclasses.replace(plan.options, **changes)
    if "map_sync" in plan.cfg:
        own = pairwise_plan(plan)
        execute(own, **changes)
        store.write_spec(plan.rdir, plan.spec)
        finished = store.finished_pairs(own.rdir, retry_failed=False)
        if not {p.id for p in plan.pairs} <= finished:
            print(f"{plan.entry['name']}: the map synchronisation waits for every pair of the run to finish", file=sys.stderr)
        else:
            settle_map_sync(plan, own, options)
        return summarise(plan)
    store.write_spec(plan.rdir, plan.spec)
    done = store.finished_pairs(plan.rdir, options.retry_failed)
    todo = [p for p in plan.pairs if p.id not in done]
    if todo:
        with parallel_backend(options.backend, options.scheduler, options.workers):
            if plan.cfg.get("align") == "auto" and plan.cfg.get("pose_sync") == "on":
                plan.pose_sync = collection_sync(plan, options)
            _run_pairs(plan, todo, options)
    if plan.cfg.get("contest_pick") == VOTE_PICK:
        if todo and not {p.id for p in todo} <= store.finished_pairs(plan.rdir, retry_failed=False):
            print(f"{plan.entry['name']}: the half-turn vote waits for every pair of the run to finish; "
                  "until then the contested rows keep their orientation pick", file=sys.stderr)
        else:
            settle_votes(plan, options)
    return summarise(plan)


def settle_votes(plan: RunPlan, options: RunOptions) -> dict:
    """`contest_pick=vote`: the half-turn contests of every finished row in the run's folder settled by
    one vote over all of them (eval.pose_sync.turn_settlement), each row rewritten (arrays, then row)
    with the hypothesis it keeps and the vote's record; stored as `turn_vote.json`. Run again whenever
    the run's pairs have finished: the rows then follow the vote over the folder's pairs as they are."""
    rows = {r["pair_id"]: r for r in store.read_run(plan.rdir, plan.spec).ok if r["info"].get("align_contest_fits")}
    settled = pose_sync.turn_settlement({pid: r["info"] for pid, r in rows.items()})
    changed = {}
    for pid, row in rows.items():
        info = row["info"]
        own = contest_winner(VOTE_PICK, info["align_contest_objectives"], info["align_contest_diagnostics"])
        kept = settled["kept"].get(pid, own)
        a, b = pid.split("__")
        vote = {"vote": settled["votes"].get(pid), "signs": [settled["signs"].get(a), settled["signs"].get(b)],
                "votes": len(settled["votes"]), "own_pick": own, "kept": kept}
        if kept != own:
            changed[pid] = [own, kept]
        if info.get("align_vote") == vote and info["align_choice"] == kept:
            continue
        arrays = store.load_arrays(plan.rdir, pid) if kept != info["align_choice"] else {}
        new_row, new_arrays = kept_hypothesis(row, arrays, kept, vote)
        store.write_pair(plan.rdir, new_row, new_arrays)
    out = {"rule": plan.spec["vote_rule"], "rows": len(rows), "votes": settled["votes"], "signs": settled["signs"],
           "changed": changed, "commit": this_commit()}
    atomic_write_text(plan.rdir / "turn_vote.json", json.dumps(out, indent=1, sort_keys=True))
    if options.progress:
        print(f"{plan.entry['name']}: half-turn vote over {len(settled['votes'])} of {len(rows)} contests, "
              f"{len(settled['signs'])} shapes: {len(changed)} contests changed side", file=sys.stderr)
    return out


def settle_map_sync(plan: RunPlan, own: RunPlan, options: RunOptions) -> dict:
    """`map_sync`: each pair of the plan, from its row in the pairwise run `own`, weighed against its
    compositions through the other shapes of every finished row there (eval.map_sync), and stored in the
    plan's folder with the map it keeps (arrays, then row); the legs are listed in `map_sync.json`. A
    pair already settled from the same legs under the same rule is left as it is, so an interrupted
    step resumes; a leg added to the pairwise run settles every pair again."""
    from joblib import Parallel, delayed
    from tqdm.auto import tqdm

    legs = {r["pair_id"] for r in store.read_run(own.rdir, own.spec).ok}
    rule = map_sync.MAP_SYNC_RULES[plan.cfg["map_sync"]]
    legs_key = content_key(extra=rule + "\n" + "\n".join(sorted(legs)))
    path = plan.rdir / "map_sync.json"
    settled = {r["pair_id"]: r["info"]["map_sync"].get("legs_key") for r in store.read_run(plan.rdir, plan.spec).ok}
    todo = [p for p in plan.pairs if p.id in legs and settled.get(p.id) != legs_key]  # an interrupted step resumes
    if not todo and path.is_file():
        return json.loads(path.read_text())
    t0 = time.perf_counter()
    rows, arrays, maps, shapes = map_sync.stored_legs(own, lambda n: ds.load_shape(plan.entry, plan.root, n))
    verts = {n: s.verts for n, s in shapes.items()}
    collection = agreement = reference = None
    sync_path = own.rdir / "pose_sync.json"  # where the pairwise run synchronised its poses first
    if plan.cfg["map_sync"] in map_sync.POSE_FILTERS:
        offered = map_sync.sync_rotations(json.loads(sync_path.read_text())) if sync_path.is_file() else {}
        fits = map_sync.map_fits(maps, verts)
        collection = map_sync.collection_rotations(fits)
        agreement = map_sync.collection_agreement(fits, collection)
        reference = collection
    if plan.cfg["map_sync"] == "start-pose":
        missing = sorted(set(shapes) - set(offered))
        if missing:
            raise ValueError(f"{sync_path}: map_sync=start-pose needs the pose the pairs started from, one rotation "
                             f"a shape of the pairwise run's pose synchronisation (align=auto, pose_sync=on); "
                             f"{'the file is missing' if not offered else 'it lacks ' + ', '.join(missing[:5])}")
        reference = {n: np.asarray(A, float) for n, A in offered.items()}
    # pairs settle independently: chunks of them run side by side, small enough that the bar moves and
    # large enough that the legs (each inverted once, here) are shipped to a worker only a few times
    n_jobs = max(1, min(options.jobs, len(todo))) if options.backend == "local" else 1
    size = max(1, min(MAP_SYNC_CHUNK, -(-len(todo) // n_jobs)))
    chunks = [todo[i:i + size] for i in range(0, len(todo), size)]
    legs_both = map_sync.both_ways(maps, verts) if todo else {}
    task = delayed(settle_pairs)
    with tqdm(total=len(todo), desc=f"{plan.entry['name']}: map synchronisation", unit="pair",
              disable=not options.progress, file=sys.stderr, dynamic_ncols=True) as bar:
        for done in Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
                task(plan, chunk, {p.id: rows[p.id] for p in chunk}, {p.id: arrays[p.id] for p in chunk},
                     legs_both, shapes, reference, rule, legs_key)
                for chunk in chunks):
            bar.update(done)
    records = {r["pair_id"]: r["info"]["map_sync"] for r in store.read_run(plan.rdir, plan.spec).ok}
    moved = {pid: rec["kept"] for pid, rec in sorted(records.items()) if rec["kept"] != map_sync.OWN}
    out = {"rule": rule, "pairwise_run": own.rdir.name, "legs": sorted(legs), "legs_key": legs_key,
           "shapes": len(shapes), "kept": moved, "seconds": time.perf_counter() - t0, "commit": this_commit()}
    if collection is not None:
        out["rotations"] = {n: A.tolist() for n, A in collection.items()}
        out["agreement"] = agreement
        if sync_path.is_file():
            out["pose_sync_degrees"] = map_sync.pose_sync_degrees(collection, offered) if offered else {}
    atomic_write_text(path, json.dumps(out, indent=1, sort_keys=True))
    if options.progress:
        print(f"{plan.entry['name']}: map synchronisation of {len(todo)} pairs through {len(shapes)} shapes: "
              f"{len(moved)} of the run's {len(records)} keep a composition", file=sys.stderr)
        low = {n: v for n, v in (agreement or {}).items() if v < pose_sync.SYNC_MIN_AGREEMENT}
        if low:
            print(f"{plan.entry['name']}: the collection's pose agrees with under half of the maps of "
                  + ", ".join(f"{n} ({v:.2f})" for n, v in low.items())
                  + "; the pose filter is least to be trusted on their pairs", file=sys.stderr)
        far = {n: v for n, v in out.get("pose_sync_degrees", {}).items() if v > pose_sync.SYNC_FAR_DEG}
        if far:
            print(f"{plan.entry['name']}: the maps place "
                  + ", ".join(f"{n} ({v:.0f} degrees)" for n, v in far.items())
                  + f" over {pose_sync.SYNC_FAR_DEG:g} degrees from the pose synchronisation's pose; "
                  "one of the two is wrong on them (docs/experiments.md s93)", file=sys.stderr)
    return out


MAP_SYNC_CHUNK = 8  # pairs a map-synchronisation task settles


def settle_pairs(plan: RunPlan, pairs: list, rows: dict, arrays: dict, legs: dict, shapes: dict,
                 reference: dict | None, rule: str, legs_key: str) -> int:
    """settle_map_sync's work on some of its pairs: each pair's candidates (from `legs`, every leg both
    ways: map_sync.both_ways), their pose distances to `reference` (under a pose filter), the kept map
    and its row, written to the plan's folder. Returns how many pairs it settled."""
    from .evaluate import pair_scorer

    verts = {n: s.verts for n, s in shapes.items()}
    key = store.run_key(plan.spec)
    for pair in pairs:
        row = {**rows[pair.id], "config": plan.cfg, "config_hash": key}
        t1 = time.perf_counter()
        cands = map_sync.candidates(legs, verts, row["shape2"], row["shape1"])
        truth = ds.pair_truth(plan.entry, plan.root, pair)
        errors = pair_scorer(plan.entry, plan.root, pair, shapes[row["shape1"]], truth, plan.geodesic)
        degrees = None
        if reference is not None:
            s, t = row["shape2"], row["shape1"]
            degrees = map_sync.pose_degrees(cands, verts[s], verts[t], reference[s] @ reference[t].T)
        new_row, new_arrays = map_sync.settled_row(row, arrays[pair.id], cands, shapes[row["shape1"]],
                                                   shapes[row["shape2"]], errors, "sym1" in truth, len(shapes),
                                                   time.perf_counter() - t1, degrees, rule)
        new_row["info"]["map_sync"].update(commit=plan.commit, legs_key=legs_key)
        store.write_pair(plan.rdir, new_row, new_arrays)
    return len(pairs)


def collection_poses(mode: str | None, records: dict, sync: dict) -> dict:
    """What `pose_sync.json` stores of one rotation a shape under `pose_sync_pose=mode`: the rotations
    refitted to the pairs' fits (`fitted`), the shapes' turned canonical frames with their turns and
    votes (`canonical`, `canonical-far`), or nothing (`candidate`: the synchronised rotations alone)."""
    if mode == "fitted":
        return {"fitted_rotations": {k: A.tolist() for k, A in pose_sync.fitted_rotations(records, sync).items()}}
    if mode in pose_sync.CANONICAL_MODES:
        canonical = pose_sync.canonical_rotations(records, pose_sync.record_frames(records.values()))
        return {"canonical_rotations": {k: A.tolist() for k, A in canonical["rotations"].items()},
                "canonical_turns": canonical["turns"], "canonical_votes": [canonical["votes"], canonical["agreeing"]]}
    return {}


def collection_sync(plan: RunPlan, options: RunOptions) -> dict:
    """The split's pose synchronisation (eval.pose_sync), stored beside the rows as `pose_sync.json` and
    read back from there on a resumed run; the pairs' hypotheses are cached, so each pair's own
    alignment later reads its map instead of redoing it."""
    from joblib import Parallel, delayed
    from tqdm.auto import tqdm

    path = plan.rdir / "pose_sync.json"
    if path.is_file():
        return json.loads(path.read_text())
    t0 = time.perf_counter()
    graph = pose_sync.graph_pairs(ds.all_pairs(plan.entry, plan.root, plan.spec["split"])[0])
    prior, contest = plan.cfg["align_prior"], plan.cfg["pose_contest"]
    n_jobs = -1 if options.backend != "local" else max(1, min(options.jobs, len(graph)))
    tasks = (delayed(pose_sync.pair_record)(plan.entry, plan.root, p, prior, contest) for p in graph)
    records, failed = {}, {}
    with tqdm(total=len(graph), desc=f"{plan.entry['name']}: pose synchronisation", unit="pair",
              disable=not options.progress, file=sys.stderr, dynamic_ncols=True) as bar:
        for rec in Parallel(n_jobs=n_jobs, return_as="generator_unordered")(tasks):
            bar.update()
            if "error" in rec:
                failed[rec["pair"]] = rec["error"]
            else:
                records[rec["pair"]] = rec
    t1 = time.perf_counter()
    sync = pose_sync.synchronise_collection(records) if records else {"rotations": {}, "agreement": {}, "support": {}}
    if plan.cfg.get("pose_sync_pose") == pose_sync.MAP_SYNC_POSE:
        shape_poses = map_collection(plan, graph, options)
    else:
        shape_poses = collection_poses(plan.cfg.get("pose_sync_pose"), records, sync)
    out = {"rule": plan.spec["pose_sync_rule"], "graph_pairs": len(records), "graph_shapes": len(sync["rotations"]),
           "seconds": time.perf_counter() - t0, "synchronise_s": time.perf_counter() - t1, "failed": failed,
           "rotations": {k: np.asarray(v).tolist() for k, v in sync["rotations"].items()},
           "agreement": sync["agreement"], "support": sync["support"], "choices": {p: r["choice"] for p, r in sorted(records.items())},
           **shape_poses}
    path.write_text(json.dumps(out, indent=1))
    return out


COLLECTION_DIR = "pose_collection"  # under the results folder: the ZoomOut runs every run of it shares


def collection_home(plan: RunPlan, graph: list) -> Path:
    """Where the ZoomOut run of `pose_sync_pose=zoomout` lives: in the results folder, under the split
    and a key of the graph's pairs, so every run there on the same graph (any method or option) reads
    the same maps instead of running ZoomOut over the split again."""
    key = content_key(extra="\n".join(sorted(p.id for p in graph)))[:10]
    return plan.rdir.parents[2] / COLLECTION_DIR / f"{plan.spec['split']}-{key}"


def map_collection(plan: RunPlan, graph: list, options: RunOptions) -> dict:
    """`pose_sync_pose=zoomout`: one rotation a shape refitted on the maps that a `zoomout[map_sync=pose]`
    run over the pose synchronisation's graph pairs keeps (map_sync.collection_rotations), those whose
    orientation check falls below `pose_map_orientation` left out, and that run's place (relative to this
    run's folder), the maps fitted and their agreement. The run is stored under the results
    folder's `pose_collection/` (collection_home), holds the graph's pairs alone, is not listed among
    the folder's runs, and resumes as any run does; its rows are scored as any run's are, and no step
    reads their errors. Where another process is still computing its pairs this stops with a message
    rather than read a part of the maps."""
    zplan = plan_run(plan.entry["name"], pose_sync.MAP_POSE_METHOD, {"map_sync": "pose"}, out=collection_home(plan, graph),
                     data_root=plan.root, geodesic=plan.geodesic, split=plan.spec["split"], options=options)
    wanted = {p.id for p in graph}
    zplan.pairs = [p for p in zplan.pairs if p.id in wanted]
    execute(zplan)
    finished = store.finished_pairs(pairwise_plan(zplan).rdir, retry_failed=False) & wanted
    if finished != wanted:
        raise RuntimeError(f"the pose collection's ZoomOut run {zplan.rdir} has {len(finished)} of its {len(wanted)} "
                           "graph pairs: another process is computing the rest; rerun once it is done")
    rows, _, maps, shapes = map_sync.stored_legs(zplan, lambda n: ds.load_shape(plan.entry, plan.root, n))
    least = float(plan.cfg.get("pose_map_orientation", pose_sync.MAP_POSE_ORIENTATION_BEFORE))
    checks = {(r["shape2"], r["shape1"]): (r.get("diagnostics") or {}).get("orientation") for r in rows.values()}
    maps = {key: m for key, m in maps.items()
            if least <= 0 or (checks[key] is not None and checks[key] >= least)}  # a NaN check: left out
    fits = map_sync.map_fits(maps, {n: s.verts for n, s in shapes.items()})
    rotations = map_sync.collection_rotations(fits) if fits else {}
    return {"map_rotations": {k: A.tolist() for k, A in rotations.items()},
            "map_collection": {"run": os.path.relpath(zplan.rdir, plan.rdir), "pairs": len(rows), "fitted": len(maps),
                               "least_orientation": least,
                               "agreement": map_sync.collection_agreement(fits, rotations) if fits else {}}}


def _run_pairs(plan: RunPlan, todo: list, options: RunOptions) -> None:
    from joblib import Parallel, delayed
    from tqdm.auto import tqdm

    distributed = options.backend != "local"
    n_jobs = -1 if distributed else max(1, min(options.jobs, len(todo)))
    worker_options = dataclasses.replace(options, quiet=options.quiet or distributed)  # no bars from cluster workers
    gen = "generator_unordered"
    bar_opts = {"disable": not options.progress, "file": sys.stderr, "dynamic_ncols": True}
    targets = sorted({p.shape1 for p in todo})
    with tqdm(total=len(targets), desc=f"{plan.entry['name']}: geodesics ({plan.geodesic})", unit="shape", **bar_opts) as bar:
        tasks = (delayed(prepare_shape)(plan.entry, plan.root, t, plan.geodesic) for t in targets)
        for _ in Parallel(n_jobs=n_jobs if n_jobs == -1 else min(n_jobs, len(targets)), return_as=gen)(tasks):
            bar.update()  # a shape that fails here fails its pairs below, each with the error
    with tqdm(total=len(todo), desc=f"{plan.entry['name']}: {plan.method}", unit="pair", **bar_opts) as bar:
        tasks = (delayed(evaluate_pair)(plan, p, worker_options) for p in todo)
        elsewhere = 0
        for res in Parallel(n_jobs=n_jobs, return_as=gen)(tasks):
            bar.update()
            if res["status"] == "failed":
                bar.write(f"pair {res['pair_id']} failed: {res['error']}", file=sys.stderr)
            elsewhere += res["status"] == "elsewhere"
        if elsewhere:
            bar.write(f"{elsewhere} pairs were being computed by another run on {plan.rdir}; "
                      "rerun to include them once it is done", file=sys.stderr)


def summarise(plan: RunPlan) -> dict:
    """Summary over the plan's pairs from the stored rows and arrays alone (eval.metrics.summarise_run)."""
    run = store.read_run(plan.rdir, plan.spec).only(p.id for p in plan.pairs)
    return {"dataset": plan.entry["name"], "rebuilt": bool(plan.entry.get("rebuilt")), "method": plan.method,
            "run": plan.rdir.name, "results": str(plan.rdir), "geodesic": plan.geodesic,
            "align": plan.cfg.get("align", "n/a"), "pairs_selected": len(plan.pairs),
            **summarise_run(run, plan.total_pairs)}
