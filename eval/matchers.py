"""The matcher interface, the one seam between the harness and every method.

A matcher is a function `match(shape1, shape2, cfg) -> dict` registered under a name with its default
configuration. It gets two `eval.shapes.Shape` objects (shape 1 = target, shape 2 = source) and returns
at least `p2p_21` (vertex of shape 1 for every vertex of shape 2); optional keys: `C12` (functional map),
`arrays` (named numpy arrays worth storing, such as a deformed shape) and `info` (JSON-able extras
such as loss curves or timings). A matcher that takes a keyword argument `ctx` also gets the run's
`MatchContext` (a scratch folder for resumable state, whether to be quiet).
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import json
import os
import sys
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

MATCHERS: dict[str, dict] = {}
# Modules that register matchers when imported; SNK registers itself from snk.matcher.
PROVIDERS = ("baselines.matchers", "baselines.peers", "snk.matcher", "eval.score")
# Your own methods: module names or .py files, comma-separated, imported after the built-in providers.
PLUGINS_ENV = "SNK_BENCH_MATCHERS"


@dataclass(frozen=True)
class MatchContext:
    """What the harness tells a matcher about the pair at hand, beside its configuration. A matcher gets
    it as the keyword argument `ctx` if its function takes one (`match(shape1, shape2, cfg, ctx=None)`).

    `scratch`: a per-pair folder for resumable state (SNK's checkpoints), removed once the pair's row is
    stored; None outside a run. `quiet`: no per-iteration progress output (Dask workers, SNK_BENCH_QUIET).
    `pair_id`: the pair's id as rows name it (the `imported` matcher reads its map file by it).
    `earlier`: this pair's output stored by an earlier run the user named (`run --reuse`), offered only
    where it came from the same pose, processor and libraries (eval.evaluate.earlier_outputs): keys
    "run", "commit", "config", "info" (the matcher's own), "p2p_21", "C12", "X3". A matcher may take
    it in place of work its own configuration would repeat exactly (SNK's first restart); None otherwise.
    """

    scratch: Path | None = None
    quiet: bool = False
    pair_id: str | None = None
    earlier: dict | None = None

    def scratch_file(self, name: str) -> Path | None:
        """A path for `name` in the scratch folder (created), or None when there is none."""
        if self.scratch is None:
            return None
        self.scratch.mkdir(parents=True, exist_ok=True)
        return self.scratch / name


def register(name: str, defaults: dict, description: str = "", kind: str = "ours",
             before_option: dict | None = None, warmup: Callable[[], None] | None = None,
             ablation_of: str | None = None) -> Callable:
    """`kind`: "ours" for this project's implementations, "peer" for wrapped outside implementations,
    "imported" for maps made elsewhere (eval.score). `before_option`: for options added after runs
    were stored, the value a configuration without the key ran with (reports label such runs by it).
    `warmup`: once-a-process work (lazy library imports) run before the first pair, so that no row's
    seconds include it. `ablation_of`: the method this one is an ablation of (the reports' ablation
    table sets the two side by side on the same pairs)."""
    def deco(fn: Callable) -> Callable:
        known = MATCHERS.get(name)
        if known is not None and (known["fn"].__module__, known["fn"].__qualname__) != (fn.__module__, fn.__qualname__):
            raise ValueError(f"method name {name!r} is taken (by {known['fn'].__module__}.{known['fn'].__qualname__})")
        MATCHERS[name] = {"fn": fn, "defaults": dict(defaults), "description": description, "kind": kind,
                          "takes_ctx": "ctx" in inspect.signature(fn).parameters,
                          "before_option": dict(before_option or {}), "warmup": warmup, "ablation_of": ablation_of}
        return fn
    return deco


def _load_providers() -> None:
    for mod in PROVIDERS:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:  # a provider exists but lacks a dependency: say so
                raise
    load_plugins(plugin_entries())


def plugin_entries() -> list[str]:
    """The SNK_BENCH_MATCHERS entries, .py files made absolute (a run hands them to its workers)."""
    entries = filter(None, (e.strip() for e in os.environ.get(PLUGINS_ENV, "").split(",")))
    return [str(Path(e).resolve()) if e.endswith(".py") else e for e in entries]


def load_plugins(entries: list[str]) -> None:
    for entry in entries:
        _load_plugin(entry)


class PluginError(RuntimeError):
    """A module named in SNK_BENCH_MATCHERS could not be loaded."""


def _load_plugin(entry: str) -> None:
    """Import one user module (a name on sys.path, or a .py file) so that its `register` calls run."""
    try:
        if entry.endswith(".py"):
            path = Path(entry).resolve()
            name = f"snk_bench_plugin_{path.stem}_{zlib.crc32(str(path).encode()):08x}"  # one module per file
            if name in sys.modules:
                return
            if not path.is_file():
                raise FileNotFoundError(f"no such file: {path}")
            spec = importlib.util.spec_from_file_location(name, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module
            try:
                spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[name]
                raise
        else:
            importlib.import_module(entry)
    except Exception as exc:
        raise PluginError(f"{PLUGINS_ENV}: could not load matcher plugin {entry!r}: "
                           f"{type(exc).__name__}: {exc}") from exc


def available() -> dict[str, dict]:
    _load_providers()
    return MATCHERS


def get_matcher(name: str) -> dict:
    matchers = available()
    if name not in matchers:
        raise KeyError(f"unknown method {name!r}; known: {', '.join(sorted(matchers))}")
    return matchers[name]


def parse_value(text: str):
    """`--set` values: JSON where it parses (numbers, true/false, lists), else the plain string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


# Options the harness reads beside a matcher's own `align` (eval.align): accepted for any such matcher.
HARNESS_ALIGN_OPTIONS = ("align_prior", "pose_contest", "contest_pick", "pose_sync", "pose_sync_trust", "pose_sync_contest",
                         "pose_sync_pose", "pose_map_orientation")
# Options of the run that every method takes and no matcher sees: what the harness does with the maps
# once a run's pairs are done (eval.map_sync).
HARNESS_RUN_OPTIONS = ("map_sync",)


def matcher_config(cfg: dict) -> dict:
    """The configuration a matcher sees: the run's, less the harness's own run options."""
    return {k: v for k, v in cfg.items() if k not in HARNESS_RUN_OPTIONS}


def resolve_config(name: str, sets: dict | None = None) -> dict:
    """The method's defaults overridden by `--set key=value` pairs; unknown keys are an error."""
    defaults = get_matcher(name)["defaults"]
    cfg = dict(defaults)
    for key, value in (sets or {}).items():
        if key not in defaults and key not in HARNESS_RUN_OPTIONS and not (key in HARNESS_ALIGN_OPTIONS and "align" in defaults):
            raise KeyError(f"method {name!r} has no option {key!r}; options: {', '.join(sorted(defaults))}")
        cfg[key] = value
    return cfg


_WARMED: set = set()


def warm_up(name: str) -> None:
    """Run the matcher's `warmup` once in this process."""
    fn = get_matcher(name)["warmup"]
    if fn is not None and fn not in _WARMED:
        fn()
        _WARMED.add(fn)


def run_matcher(name: str, shape1, shape2, cfg: dict, ctx: MatchContext | None = None) -> dict:
    """The map of method `name` from shape 2 to shape 1, checked; `ctx` reaches matchers that take it."""
    matcher, cfg = get_matcher(name), matcher_config(cfg)
    out = matcher["fn"](shape1, shape2, cfg, ctx=ctx) if matcher["takes_ctx"] else matcher["fn"](shape1, shape2, cfg)
    p2p = out.get("p2p_21")
    if p2p is None or len(p2p) != shape2.n:
        raise RuntimeError(f"method {name!r} returned a point map of length {None if p2p is None else len(p2p)}, "
                           f"expected one entry per source vertex ({shape2.n})")
    if p2p.min() < 0 or p2p.max() >= shape1.n:
        raise RuntimeError(f"method {name!r} returned vertex indices outside the target ({shape1.n} vertices)")
    return out
