"""A run resolved once, in the parent process: which pairs, the full configuration, the run key, the
results folder, and how to carry it out (RunOptions)."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

from protocols import get_protocol

from . import datasets as ds
from . import store
from .align import (ALIGN_RULES, ALIGN_WKS, CONTEST_PICK_BEFORE, CONTEST_PICK_MODES, DEFAULT_CONTEST_PICK, DEFAULT_POSE_CONTEST,
                    VOTE_PICK, WKS_MODES, contests_possible, resolve_prior)
from .matchers import plugin_entries, resolve_config
from .map_sync import DEFAULT_MAP_SYNC, MAP_SYNC_RULES, check_map_sync
from .pose_sync import (CANONICAL_MODES, CANONICAL_RULE, DEFAULT_MAP_POSE_ORIENTATION, MAP_POSE_METHOD, MAP_POSE_ORIENTATION_BEFORE, MAP_POSE_RULE, MAP_SYNC_POSE, DEFAULT_POSE_SYNC, DEFAULT_SYNC_CONTEST, DEFAULT_SYNC_POSE, DEFAULT_SYNC_TRUST, MAP_POSE_SYNC_CONTEST,
                        NO_PRIOR_SYNC_POSE, NO_PRIOR_SYNC_TRUST, POSE_SYNC_BEFORE, POSE_SYNC_MODES, SHARED_AXES_SYNC_POSE, SYNC_CONTEST_BEFORE,
                        SYNC_CONTEST_MODES, SYNC_POSE_BEFORE, SYNC_POSE_MODES, SYNC_TRUST_BEFORE, VOTE_RULE, check_trust, sync_rule)
from .provenance import this_commit

# What `align=auto` sets where a configuration leaves an option out: today's defaults, and what runs
# stored before each option ran with (for their labels). Which options apply depends on the others.
AUTO_DEFAULTS = {"pose_contest": DEFAULT_POSE_CONTEST, "pose_sync": DEFAULT_POSE_SYNC, "pose_sync_trust": NO_PRIOR_SYNC_TRUST,
                 "pose_sync_contest": DEFAULT_SYNC_CONTEST, "pose_sync_pose": DEFAULT_SYNC_POSE,
                 "pose_map_orientation": DEFAULT_MAP_POSE_ORIENTATION, "contest_pick": DEFAULT_CONTEST_PICK}
AUTO_BEFORE = {"pose_contest": DEFAULT_POSE_CONTEST, "pose_sync": POSE_SYNC_BEFORE, "pose_sync_trust": SYNC_TRUST_BEFORE,
               "pose_sync_contest": SYNC_CONTEST_BEFORE, "pose_sync_pose": SYNC_POSE_BEFORE,
               "pose_map_orientation": MAP_POSE_ORIENTATION_BEFORE, "contest_pick": CONTEST_PICK_BEFORE}


@dataclass(frozen=True)
class RunOptions:
    """How a run is carried out. None of it changes a pair's numbers, so none of it is in the run key.

    `progress`: the runner's progress bars. `quiet`: no per-iteration output from the matchers (SNK's
    bar); default from SNK_BENCH_QUIET=1, and always on with a Dask backend. `timeout_s`, `max_mem_mb`:
    a pair past them is stored as failed (--timeout-per-pair, --max-memory). `reuse`: a run folder
    whose rows the matcher may start from where its configuration would redo their work exactly
    (`run --reuse`, eval.evaluate.earlier_outputs); the rows it gives are the ones a run without it gives.
    """

    jobs: int = 1
    retry_failed: bool = False
    progress: bool = True
    quiet: bool = field(default_factory=lambda: os.environ.get("SNK_BENCH_QUIET") == "1")
    timeout_s: float | None = None
    max_mem_mb: float | None = None
    backend: str = "local"
    scheduler: str | None = None
    workers: int = 2
    reuse: Path | None = None


@dataclass
class RunPlan:
    """Everything a run needs, resolved once in the parent process."""

    entry: dict
    root: Path | None
    method: str
    cfg: dict
    geodesic: str
    pairs: list
    total_pairs: int
    rdir: Path
    spec: dict
    notes: list = field(default_factory=list)
    options: RunOptions = field(default_factory=RunOptions)
    plugins: list = field(default_factory=plugin_entries)  # loaded in every worker, which may predate the variable
    pose_sync: dict | None = None  # the split's pose synchronisation (eval.runner.collection_sync), once computed
    # the checkout's commit when the run was planned, which every row records: the code the run loaded,
    # not whatever the working tree holds when a later pair is written
    commit: str | None = field(default_factory=this_commit)


def plan_run(dataset: str, method: str, sets: dict | None = None, pairs: int | None = None,
             pair: str | None = None, out: Path | None = None, data_root: str | None = None,
             geodesic: str = "heat", split: str = "test", sample: str = "spread",
             options: RunOptions | None = None) -> RunPlan:
    """The run of `method` on `dataset`: its protocol pairs (all, a sample of `pairs`, or one `pair`
    "A,B"), configuration (defaults overridden by `sets`), run key and folder under `out`."""
    entry = get_protocol(dataset)
    root = ds.data_root(data_root)
    cfg = resolve_config(method, sets)
    if cfg.get("align") == "protocol":  # auto wherever the data is not known to be pre-aligned
        cfg["align"] = "none" if entry.get("pre_aligned") else "auto"
    if cfg.get("align") == "auto":  # regime: data stored upright (the protocol says so) or arbitrary poses
        cfg["align_prior"] = resolve_prior(cfg.get("align_prior", "protocol"), entry)
        protocol_pose = protocol_sync_pose(entry, cfg, DEFAULT_POSE_SYNC)
        if protocol_pose:  # joins the run key, as a set option would
            cfg.setdefault("pose_sync_pose", protocol_pose)
        cfg = fill_auto(cfg, AUTO_DEFAULTS)
        if cfg["pose_sync"] not in POSE_SYNC_MODES:
            raise ValueError(f"unknown pose_sync {cfg['pose_sync']!r}; choose from {', '.join(POSE_SYNC_MODES)}")
        check_trust(cfg.get("pose_sync_trust", DEFAULT_SYNC_TRUST))
        if cfg.get("pose_sync_contest", DEFAULT_SYNC_CONTEST) not in SYNC_CONTEST_MODES:
            raise ValueError(f"unknown pose_sync_contest {cfg['pose_sync_contest']!r}; "
                             f"choose from {', '.join(SYNC_CONTEST_MODES)}")
        if cfg.get("pose_sync_pose", DEFAULT_SYNC_POSE) not in SYNC_POSE_MODES:
            raise ValueError(f"unknown pose_sync_pose {cfg['pose_sync_pose']!r}; choose from {', '.join(SYNC_POSE_MODES)}")
        if "pose_map_orientation" in cfg:
            check_map_orientation(cfg)
        if cfg.get("contest_pick", DEFAULT_CONTEST_PICK) not in CONTEST_PICK_MODES:
            raise ValueError(f"unknown contest_pick {cfg['contest_pick']!r}; choose from {', '.join(CONTEST_PICK_MODES)}")
        if cfg.get("contest_pick") == VOTE_PICK:
            check_vote(cfg)
    if check_map_sync(cfg.get("map_sync", DEFAULT_MAP_SYNC)) == DEFAULT_MAP_SYNC:
        cfg.pop("map_sync", None)  # off is no choice: the run key stays the pairwise run's
    if cfg.get("map_sync") == "start-pose" and (cfg.get("align") != "auto" or cfg.get("pose_sync") != "on"):
        raise ValueError("map_sync=start-pose filters by the pose the pairs started from, which a pose "
                         f"synchronisation gives (align=auto, pose_sync=on); this run has align={cfg.get('align')}"
                         + (f", pose_sync={cfg['pose_sync']}" if cfg.get("align") == "auto" else ""))
    all_p, notes = ds.all_pairs(entry, root, split)
    if pair:
        a, _, b = pair.partition(",")
        chosen = [p for p in all_p if (p.a, p.b) == (a, b)]
        if not chosen and entry["pairs"]["kind"] == "unordered":  # either order names an unordered pair
            chosen = [p for p in all_p if (p.a, p.b) == (b, a)]
        if not chosen:
            raise ds.DataError(f"{entry['name']}: pair {pair!r} is not in the {split} pairs of the protocol")
    elif pairs and sample == "first":  # the protocol's first N pairs, as some papers' subsets are drawn
        chosen = all_p[:pairs]
    elif pairs:
        chosen = ds.spread_sample(all_p, pairs)
    else:
        chosen = all_p
    spec = {"dataset": entry["name"], "rebuilt": bool(entry.get("rebuilt")), "method": method, "config": cfg,
            "geodesic": geodesic, "split": split, "pairs_kind": entry["pairs"]["kind"],
            "ground_truth": entry["ground_truth"]["kind"]}
    if cfg.get("align") in ALIGN_RULES:
        spec["align_rule"] = ALIGN_RULES[cfg["align"]]
    if cfg.get("pose_sync") == "on":
        spec["pose_sync_rule"] = sync_rule(cfg.get("pose_sync_trust", DEFAULT_SYNC_TRUST))
        if cfg.get("pose_sync_pose") in CANONICAL_MODES:
            spec["canonical_rule"] = CANONICAL_RULE
        if cfg.get("pose_sync_pose") == MAP_SYNC_POSE:
            spec["map_pose_rule"] = MAP_POSE_RULE
    if cfg.get("contest_pick") == VOTE_PICK:
        spec["vote_rule"] = VOTE_RULE
    if "map_sync" in cfg:
        spec["map_sync_rule"] = MAP_SYNC_RULES[cfg["map_sync"]]
    helpers = helper_configs(cfg)
    if helpers:  # matchers this one calls (a ZoomOut start, the auto alignment) are part of its numbers
        spec["helpers"] = helpers
    return RunPlan(entry, root, method, cfg, geodesic, chosen, len(all_p),
                   store.run_dir(store.results_root(out), spec), spec, notes, options or RunOptions())


def pairwise_plan(plan: RunPlan) -> RunPlan:
    """The same run without the map synchronisation (eval.map_sync): the run whose rows it settles, in
    the same results folder."""
    spec = {**{k: v for k, v in plan.spec.items() if k != "map_sync_rule"},
            "config": {k: v for k, v in plan.spec["config"].items() if k != "map_sync"}}
    cfg = {k: v for k, v in plan.cfg.items() if k != "map_sync"}
    return dataclasses.replace(plan, cfg=cfg, spec=spec, rdir=store.run_dir(plan.rdir.parents[2], spec))


def protocol_sync_pose(entry: dict, cfg: dict, sync_default: str) -> str | None:
    """The collection's pose a protocol makes the default of an `auto` run without a prior: the canonical
    pose where its shapes' principal axes correspond (`shared_principal_axes`, the animals of SMAL_r;
    people's do not), else None (the regime's own default)."""
    if entry.get("shared_principal_axes") and cfg.get("align_prior") == "none" \
            and cfg.get("pose_sync", sync_default) == "on":
        return SHARED_AXES_SYNC_POSE
    return None


def check_map_orientation(cfg: dict) -> None:
    """`pose_map_orientation`: a share in [0, 1], for the ZoomOut maps' pose only; 0 (every map, as runs
    did before the option) leaves the configuration, so its run key stays theirs."""
    value = cfg["pose_map_orientation"]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
        raise ValueError(f"pose_map_orientation must be a number from 0 to 1 (an orientation check), not {value!r}")
    if cfg.get("pose_sync") != "on" or cfg.get("pose_sync_pose") != MAP_SYNC_POSE:
        raise ValueError("pose_map_orientation chooses the maps of the ZoomOut maps' pose (pose_sync=on, "
                         f"pose_sync_pose={MAP_SYNC_POSE}); this run has pose_sync={cfg.get('pose_sync')}, "
                         f"pose_sync_pose={cfg.get('pose_sync_pose')}")
    if value == MAP_POSE_ORIENTATION_BEFORE:
        cfg.pop("pose_map_orientation")


def check_vote(cfg: dict) -> None:
    """`contest_pick=vote` settles half-turn contests against the collection's pose: without them it
    would silently be the orientation pick."""
    needs = {"pose_contest": "turns", "pose_sync": "on", "align_prior": "none"}
    wrong = {k: cfg.get(k) for k, v in needs.items() if cfg.get(k) != v}
    if wrong:
        raise ValueError("contest_pick=vote needs the half-turn contests and the collection's pose ("
                         + ", ".join(f"{k}={v}" for k, v in needs.items()) + "); this run has "
                         + ", ".join(f"{k}={v}" for k, v in wrong.items()))


def auto_options(cfg: dict, fill: dict) -> list[str]:
    """The `auto` options that apply to `cfg` (its prior resolved), those it leaves out read from `fill`:
    the trust where the collection runs without a prior, the collection's contest where it runs, the
    contest's pick where a contest can start (the rule's, or the collection's)."""
    prior = cfg.get("align_prior", "none")
    sync = cfg.get("pose_sync", fill["pose_sync"])
    keys = ["pose_contest", "pose_sync"]
    if sync == "on":
        keys += ["pose_sync_contest"] + (["pose_sync_trust"] if prior == "none" else [])
        # without a prior the default is still what runs did before the option: it joins a key only where set
        if prior != "none" or "pose_sync_pose" in cfg:
            keys.append("pose_sync_pose")
        if cfg.get("pose_sync_pose", fill_value("pose_sync_pose", cfg, fill)) == MAP_SYNC_POSE:
            keys.append("pose_map_orientation")
    sync_contest = cfg.get("pose_sync_contest", fill_value("pose_sync_contest", cfg, fill) if sync == "on" else None)
    if contests_possible(prior, cfg.get("pose_contest", fill["pose_contest"])) or sync_contest == "on":
        keys.append("contest_pick")
    return keys


def fill_value(key: str, cfg: dict, fill: dict):
    """What `fill` sets `key` to for `cfg`: the collection's pose has a default of its own without a prior,
    and under the ZoomOut maps' pose the collection's contest has one of its own."""
    if key == "pose_sync_pose" and cfg.get("align_prior", "none") == "none":
        return NO_PRIOR_SYNC_POSE
    if key == "pose_sync_contest" and cfg.get("pose_sync_pose", fill_value("pose_sync_pose", cfg, fill)) == MAP_SYNC_POSE:
        return MAP_POSE_SYNC_CONTEST
    return fill[key]


def fill_auto(cfg: dict, fill: dict) -> dict:
    """`cfg` with the `auto` options that apply to it and that it leaves out set from `fill`
    (AUTO_DEFAULTS for a new run, AUTO_BEFORE for a run stored before the options)."""
    return {**{k: fill_value(k, cfg, fill) for k in auto_options(cfg, fill)}, **cfg}


def auto_defaults_for(cfg: dict) -> dict:
    """Today's default of each `auto` option that applies to a run making `cfg`'s own choices: what a run
    label compares a stored run with."""
    return {k: fill_value(k, cfg, AUTO_DEFAULTS) for k in auto_options(cfg, AUTO_DEFAULTS)}


def helper_configs(cfg: dict) -> dict:
    """Configurations of the matchers a configuration calls (its ZoomOut start, the wks alignment), nested."""
    names = {cfg["start"]} if "start" in cfg else set()
    out = {}
    for name in sorted(names):
        sub = resolve_config(name)
        out[name] = sub
        out.update(helper_configs(sub))
    if cfg.get("align") in WKS_MODES:
        out["wks (alignment)"] = resolve_config("wks", ALIGN_WKS)
    if cfg.get("align") == "auto" and cfg.get("pose_sync") == "on" and cfg.get("pose_sync_pose") == MAP_SYNC_POSE:
        sub = resolve_config(MAP_POSE_METHOD)
        out[f"{MAP_POSE_METHOD} (collection's pose)"] = sub
        out.update(helper_configs(sub))
    return out
