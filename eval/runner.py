"""The runner: protocol -> pairs -> matcher -> metric -> stored rows, pairs in parallel through joblib."""

from __future__ import annotations

import functools
import os
import platform
import shutil
import signal
import subprocess
import sys
import threading
import time
import traceback
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np

from protocols import get_protocol

from . import datasets as ds
from . import store
from .align import ALIGN_RULES, WKS_MODES, align_source, resolve_prior
from .diagnostics import map_diagnostics
from .matchers import load_plugins, plugin_entries, resolve_config, run_matcher, set_scratch
from .metrics import pair_errors, pair_summary, run_summary

PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def rss_mb() -> float:
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * PAGE / 2**20
    except OSError:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class PairLimitExceeded(BaseException):
    """A pair ran past --timeout-per-pair or --max-memory (a BaseException, so that no library's
    `except Exception` retry loop swallows it)."""


class PeakRSS:
    """Highest resident memory of this process while the block runs (sampled every 5 ms), and the
    per-pair limits: past `timeout_s` seconds or `max_mb` megabytes the block is interrupted.

    The interruption is a signal to the main thread, so it lands between Python operations (a long
    call into compiled code finishes first); elsewhere than the main thread the limits are not applied.
    """

    def __init__(self, timeout_s: float | None = None, max_mb: float | None = None):
        self.timeout_s, self.max_mb = timeout_s, max_mb
        self.reason = None

    def __enter__(self):
        self.start = self.peak = rss_mb()
        self._armed = threading.current_thread() is threading.main_thread() and (self.timeout_s or self.max_mb)
        if self._armed:
            self._old = signal.signal(signal.SIGUSR1, self._interrupt)
            self._old_alarm = signal.signal(signal.SIGALRM, self._on_alarm)
            if self.timeout_s:
                signal.setitimer(signal.ITIMER_REAL, self.timeout_s)
        self._main = threading.main_thread().ident
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()
        return self

    def _on_alarm(self, *_):
        self.reason = f"exceeded the time limit of {self.timeout_s:g} s per pair (--timeout-per-pair)"
        raise PairLimitExceeded(self.reason)

    def _interrupt(self, *_):
        raise PairLimitExceeded(self.reason)

    def _poll(self):
        while not self._stop.wait(0.005):
            self.peak = max(self.peak, rss_mb())
            if self._armed and self.max_mb and self.peak > self.max_mb and self.reason is None:
                self.reason = (f"exceeded the memory limit of {self.max_mb:g} MB per pair (--max-memory; "
                               f"resident {self.peak:.0f} MB)")
                signal.pthread_kill(self._main, signal.SIGUSR1)

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        if self._armed:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGUSR1, self._old)
            signal.signal(signal.SIGALRM, self._old_alarm)
        self.peak = max(self.peak, rss_mb())


@functools.cache
def code_revision() -> str | None:
    """The git commit of this checkout (with "+dirty" for uncommitted changes to tracked files), or None
    outside a git checkout: the package version alone does not say which code produced a row."""
    here = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "-C", str(here), "rev-parse", "--show-toplevel", "HEAD"],
                              capture_output=True, text=True, timeout=10)
        lines = head.stdout.split()
        if head.returncode != 0 or len(lines) != 2 or Path(lines[0]).resolve() != here:
            return None  # not a checkout of this project (an installed copy, or inside someone else's repo)
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return lines[1] + ("+dirty" if dirty else "")


def versions() -> dict:
    out = {"python": platform.python_version(), "snk-bench-commit": code_revision()}
    for pkg in ("snk-bench", "numpy", "scipy", "torch", "potpourri3d", "trimesh"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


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
    timeout_s: float | None = None
    max_mem_mb: float | None = None
    plugins: list = field(default_factory=plugin_entries)  # loaded in every worker, which may predate the variable


def plan_run(dataset: str, method: str, sets: dict | None = None, pairs: int | None = None,
             pair: str | None = None, out: Path | None = None, data_root: str | None = None,
             geodesic: str = "heat", split: str = "test", sample: str = "spread") -> RunPlan:
    entry = get_protocol(dataset)
    root = ds.data_root(data_root)
    cfg = resolve_config(method, sets)
    if cfg.get("align") == "protocol":  # auto wherever the data is not known to be pre-aligned
        cfg["align"] = "none" if entry.get("pre_aligned") else "auto"
    if cfg.get("align") == "auto":  # regime: data stored upright (the protocol says so) or arbitrary poses
        cfg["align_prior"] = resolve_prior(cfg.get("align_prior", "protocol"), entry)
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
    helpers = helper_configs(cfg)
    if helpers:  # matchers this one calls (a ZoomOut start, the auto alignment) are part of its numbers
        spec["helpers"] = helpers
    return RunPlan(entry, root, method, cfg, geodesic, chosen, len(all_p),
                   store.run_dir(store.results_root(out), spec), spec, notes)


def helper_configs(cfg: dict) -> dict:
    names = {cfg["start"]} if "start" in cfg else set()
    if cfg.get("align") in WKS_MODES:
        names.add("wks")
    out = {}
    for name in sorted(names):
        sub = resolve_config(name)
        out[name] = sub
        out.update(helper_configs(sub))
    return out


def prepare_shape(entry: dict, root, name: str, geodesic: str) -> None:
    """Load a target shape and cache its geodesic rows; an error is reported by its pairs, with the file."""
    try:
        ds.load_shape(entry, root, name).geodesics(ds.eval_sources(entry, root, name), geodesic)
    except Exception:  # the pairs of this shape fail below, each storing the message
        pass


def evaluate_pair(plan: RunPlan, pair, quiet: bool = False) -> dict:
    """Claim the pair, run it, release it; a pair another live run holds, or has finished, is skipped."""
    if quiet:
        os.environ["SNK_BENCH_QUIET"] = "1"  # no per-iteration bars from workers
    load_plugins(plan.plugins)
    done = (store.read_row(store.row_path(plan.rdir, pair.id)) or {}).get("status") == "ok"
    if done or not store.claim(plan.rdir, pair.id):  # finished meanwhile, or another live run holds it
        return {"pair_id": pair.id, "status": "elsewhere", "error": None, "mean_error_x100": None}
    try:
        return _evaluate_pair(plan, pair)
    finally:
        store.release(plan.rdir, pair.id)


def _evaluate_pair(plan: RunPlan, pair) -> dict:
    """Run the matcher on one pair, score it, store the row; a failure is stored as a failed row."""
    scratch = plan.rdir / "pairs" / f"{pair.id}.work"  # the matcher's resumable state, kept until the row is stored
    row = {"pair_id": pair.id, "pair": [pair.a, pair.b], "shape1": pair.shape1, "shape2": pair.shape2,
           "dataset": plan.entry["name"], "rebuilt": bool(plan.entry.get("rebuilt")), "method": plan.method,
           "config": plan.cfg, "config_hash": store.run_key(plan.spec), "align": plan.cfg.get("align", "n/a"),
           "geodesic": plan.geodesic, "seed": plan.cfg.get("seed", 0), "versions": versions(),
           "host": platform.node(), "pid": os.getpid(), "started": time.time()}
    arrays = {}
    try:
        t0 = time.perf_counter()
        s1 = ds.load_shape(plan.entry, plan.root, pair.shape1)
        s2 = ds.load_shape(plan.entry, plan.root, pair.shape2)
        gt = ds.pair_truth(plan.entry, plan.root, pair)
        load_s = time.perf_counter() - t0
        seed = int(plan.cfg.get("seed", 0))
        np.random.seed(seed)
        try:
            import torch

            torch.manual_seed(seed)
        except ImportError:
            pass
        with PeakRSS(plan.timeout_s, plan.max_mem_mb) as mem:
            t1 = time.perf_counter()
            s1_in, s2_in, align_info = (align_source(plan.cfg["align"], s1, s2, gt, plan.cfg.get("align_prior", "none"))
                                        if "align" in plan.cfg else (s1, s2, {}))
            set_scratch(scratch)
            try:
                out = run_matcher(plan.method, s1_in, s2_in, plan.cfg)
            finally:
                set_scratch(None)
            match_wall = time.perf_counter() - t1
        info = {**out.get("info", {}), **align_info}
        # Spectral operators count as preprocessing at the cost they had when computed, cached or not.
        spectral_s = s1.timings.get("spectral_s", 0.0) + s2.timings.get("spectral_s", 0.0)
        extra_pre = float(info.get("preprocess_s", 0.0))
        t2 = time.perf_counter()
        src, rows = s1.geodesics(ds.eval_sources(plan.entry, plan.root, pair.shape1), plan.geodesic)
        p2p_21 = np.asarray(out["p2p_21"], dtype=np.int64)
        err = pair_errors(p2p_21, gt["idx1"], gt["idx2"], src, rows)
        err_sym = pair_errors(p2p_21, gt["sym1"], gt["idx2"], src, rows) if "sym1" in gt else None
        row.update(pair_summary(err, err_sym))
        row["diagnostics"] = map_diagnostics(p2p_21, s1, s2)
        row.update({"status": "ok", "error": None, "n1": s1.n, "n2": s2.n,
                    "timings": {"load_s": load_s, "preprocess_s": spectral_s + extra_pre,
                                "match_s": match_wall - extra_pre, "total_s": spectral_s + match_wall,
                                "eval_s": time.perf_counter() - t2},
                    "peak_rss_mb": mem.peak, "peak_rss_delta_mb": mem.peak - mem.start, "info": info})
        arrays = {"p2p_21": p2p_21, "errors": err.astype(np.float32)}
        if err_sym is not None:
            arrays["errors_sym"] = err_sym.astype(np.float32)
        if out.get("C12") is not None:
            arrays["C12"] = np.asarray(out["C12"], dtype=np.float32)
        arrays.update(out.get("arrays", {}))
        if "X3" in arrays and "align_target_rotation" in align_info:  # back to the target's own frame
            arrays["X3"] = (arrays["X3"] @ np.asarray(align_info["align_target_rotation"]).T).astype(np.float32)
    except (Exception, PairLimitExceeded) as exc:  # one bad pair must not stop a benchmark of hundreds
        row.update({"status": "failed", "error": f"{type(exc).__name__}: {exc}",
                    "traceback": traceback.format_exc(limit=8)})
        arrays = {}
    row["finished"] = time.time()
    store.write_pair(plan.rdir, row, arrays)
    if row["status"] == "ok":
        shutil.rmtree(scratch, ignore_errors=True)
    return {k: row.get(k) for k in ("pair_id", "status", "error", "mean_error_x100")}


BACKENDS = ("local", "dask", "dask-local")


@contextmanager
def parallel_backend(backend: str = "local", scheduler: str | None = None, workers: int = 2):
    """joblib's processes here, or joblib's dask backend on a cluster (an address) or a LocalCluster."""
    if backend == "local":
        yield
        return
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}")
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise RuntimeError("the dask backends need dask.distributed: pip install 'snk-bench[dask]'") from None
    from joblib import parallel_config

    cluster = None
    if backend == "dask-local":
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None)
        client = Client(cluster)
    else:
        if not scheduler:
            raise ValueError("--backend dask needs --scheduler ADDRESS (for example tcp://10.0.0.5:8786)")
        client = Client(scheduler)
    try:
        with parallel_config(backend="dask"):
            yield
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def execute(plan: RunPlan, jobs: int = 1, retry_failed: bool = False, progress: bool = True,
            backend: str = "local", scheduler: str | None = None, workers: int = 2) -> dict:
    """Run every unfinished pair of the plan, then summarise all of its stored rows."""
    store.write_spec(plan.rdir, plan.spec)
    done = store.finished_pairs(plan.rdir, retry_failed)
    todo = [p for p in plan.pairs if p.id not in done]
    if todo:
        with parallel_backend(backend, scheduler, workers):
            _run_pairs(plan, todo, jobs if backend == "local" else -1, progress, backend != "local")
    return summarise(plan)


def _run_pairs(plan: RunPlan, todo: list, jobs: int, progress: bool, distributed: bool) -> None:
    from joblib import Parallel, delayed
    from tqdm.auto import tqdm

    n_jobs = -1 if jobs == -1 else max(1, min(jobs, len(todo)))
    gen = "generator_unordered"
    bar_opts = {"disable": not progress, "file": sys.stderr, "dynamic_ncols": True}
    targets = sorted({p.shape1 for p in todo})
    with tqdm(total=len(targets), desc=f"{plan.entry['name']}: geodesics ({plan.geodesic})", unit="shape", **bar_opts) as bar:
        tasks = (delayed(prepare_shape)(plan.entry, plan.root, t, plan.geodesic) for t in targets)
        for _ in Parallel(n_jobs=n_jobs if n_jobs == -1 else min(n_jobs, len(targets)), return_as=gen)(tasks):
            bar.update()  # a shape that fails here fails its pairs below, each with the error
    with tqdm(total=len(todo), desc=f"{plan.entry['name']}: {plan.method}", unit="pair", **bar_opts) as bar:
        tasks = (delayed(evaluate_pair)(plan, p, distributed) for p in todo)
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
    """Summary over the plan's pairs from the stored rows and arrays alone."""
    wanted = {p.id for p in plan.pairs}
    rows = [r for r in store.load_rows(plan.rdir) if r["pair_id"] in wanted]
    ok = [r for r in rows if r["status"] == "ok"]
    errors = [store.load_arrays(plan.rdir, r["pair_id"])["errors"].astype(np.float64) for r in ok]
    flips = [r.get("mean_error_flip_x100") for r in ok]
    summ = run_summary(errors, flips if ok and "mean_error_flip_x100" in ok[0] else None,
                       sampled=len(plan.pairs) < plan.total_pairs)
    secs = [r["timings"]["total_s"] for r in ok]
    return {
        "dataset": plan.entry["name"], "rebuilt": bool(plan.entry.get("rebuilt")), "method": plan.method,
        "run": plan.rdir.name, "results": str(plan.rdir), "geodesic": plan.geodesic,
        "align": plan.cfg.get("align", "n/a"),
        "pairs_total": plan.total_pairs, "pairs_selected": len(plan.pairs),
        "pairs_ok": len(ok), "pairs_failed": sum(r["status"] == "failed" for r in rows),
        "mean_error_x100": summ.get("mean_error_x100"), "median_error_x100": summ.get("median_error_x100"),
        "auc": summ.get("auc"), "mean_error_flip_x100": summ.get("mean_error_flip_x100"),
        "ci95": summ.get("ci95"),
        "seconds_per_pair": float(np.mean(secs)) if secs else None,
        "preprocess_s_per_pair": float(np.mean([r["timings"]["preprocess_s"] for r in ok])) if ok else None,
        "match_s_per_pair": float(np.mean([r["timings"]["match_s"] for r in ok])) if ok else None,
    }
