"""Axiomatic baselines registered behind the matcher interface: wks, hks, zoomout, nn-xyz."""

from __future__ import annotations

import functools
import json
import sys

import numpy as np
from scipy.spatial import cKDTree

from eval.cache import cached, code_key, content_key

from eval.matchers import register, run_matcher, resolve_config

from . import descriptors, fmaps, symmetry
from .descriptors import hks, normalise, wks
from .fmaps import (fit_descriptor_fmap, fm_to_p2p, multiplication_operator, orientation_operators, p2p_to_fm,
                    zoomout, zoomout_samples)
from .symmetry import direct_map

# Weights as in pyfmaps' README quick start (orientation term on: descriptors alone cannot tell left
# from right); on 12 FAUST_r training pairs they gave 11.5 after ZoomOut against 20.2 with no
# orientation term and 12.0 with w_lap = w_orient = 0.1 (docs/experiments.md). `mirror_check`
# replaces a reversed map by the direct one (baselines.symmetry); `w_orient_symmetry` weighs the
# orientation-reversing term of the target's self-map there; `mirror_samples` is the number of
# farthest points a shape the check's short ZoomOut steps run on (on 20 FAUST_r and SCAPE_r training
# pairs the same decisions as at full resolution, orientation scores within 0.01, half the time).
DESCRIPTOR_DEFAULTS = {"k": 30, "k_descr": 100, "n_descr": 100, "descr_step": 2,
                       "w_descr": 1.0, "w_lap": 0.1, "w_dcomm": 1.0, "w_orient": 1.0,
                       "mirror_check": True, "w_orient_symmetry": 5.0, "mirror_samples": 1000}


def descriptors_of(shape, cfg: dict, kind: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(evals, evecs, mass, normalised descriptors) of a shape, as the descriptor fmaps use them."""
    fn = wks if kind == "wks" else hks
    kd = cfg["k_descr"]
    evals, evecs, mass = shape.spectral(max(cfg["k"], kd))
    d = normalise(fn(evals[:kd], evecs[:, :kd], cfg["n_descr"])[:, ::cfg["descr_step"]], mass)
    return evals, evecs, mass, d


def shape_operators(shape, cfg: dict, kind: str) -> dict:
    """The per-shape parts of the descriptor fmap energy: descriptors and, in the reduced basis of k
    eigenfunctions, their orientation and multiplication operators (p x k x k each). Cached per shape
    and settings, since every shape serves many pairs."""
    settings = {key: cfg[key] for key in ("k", "k_descr", "n_descr", "descr_step")}
    key = shape.key + "-" + content_key(extra=json.dumps({**settings, "kind": kind}, sort_keys=True))
    k = cfg["k"]

    def compute():
        evals, evecs, mass, d = descriptors_of(shape, cfg, kind)
        ev = evecs[:, :k]
        return {"descr": d, "orient": np.stack(orientation_operators(d, ev, shape.verts_unit, shape.faces)),
                "mult": np.stack([multiplication_operator(f, ev, mass) for f in d.T])}

    p = len(range(0, cfg["n_descr"], cfg["descr_step"]))
    arrays = cached("descriptor-operators", key, compute,
                    expect={"descr": (shape.n, p), "orient": (p, k, k), "mult": (p, k, k)})[0]
    return arrays


@functools.cache
def pair_map_code() -> str:
    """The key of the code a stored pair map depends on, read once a process (it cannot change under it)."""
    return code_key(descriptors, fmaps, symmetry, sys.modules[__name__])


def descriptor_fmap(shape1, shape2, cfg: dict, kind: str) -> dict:
    """Functional map from descriptor preservation and commutativity, point map by nearest neighbour;
    with `mirror_check`, a reversed map is replaced by the direct one.

    The result is stored per pair, settings and code (`pair-maps` in the cache), so that a method
    started from it (`zoomout` from `wks`) or run again reads it instead of redoing it; it then reports
    the seconds it took when computed as `reused_s`, which the row counts in its match time.
    """
    ops1, ops2 = shape_operators(shape1, cfg, kind), shape_operators(shape2, cfg, kind)  # per shape, not per pair
    settings = json.dumps({"kind": kind, **{key: cfg[key] for key in DESCRIPTOR_DEFAULTS}}, sort_keys=True)
    key = f"{shape1.key}-{shape2.key}-" + content_key(extra=settings + pair_map_code())
    expect = {"p2p_21": (shape2.n,), "C12": (cfg["k"], cfg["k"])}
    arrays, meta = cached("pair-maps", key, lambda: _descriptor_fmap(shape1, shape2, cfg, kind, ops1, ops2),
                          expect={**expect, "p2p_21_refined": (shape2.n,)} if cfg["mirror_check"] else expect)
    out = {"p2p_21": arrays["p2p_21"].astype(np.int64), "C12": arrays["C12"], "info": {}}
    if cfg["mirror_check"]:
        out["info"] = json.loads(str(arrays["info"]))
        out["arrays"] = {"p2p_21_refined": arrays["p2p_21_refined"].astype(np.int64)}
    if not meta.get("computed_now"):
        out["info"]["reused_s"] = meta["seconds"]
    return out


def _descriptor_fmap(shape1, shape2, cfg: dict, kind: str, ops1: dict, ops2: dict) -> dict:
    k = cfg["k"]
    evals1, evecs1, mass1 = shape1.spectral(max(k, cfg["k_descr"]))
    evals2, evecs2, mass2 = shape2.spectral(max(k, cfg["k_descr"]))
    C12 = fit_descriptor_fmap(ops1["descr"], ops2["descr"], evals1[:k], evecs1[:, :k], mass1, evals2[:k], evecs2[:, :k],
                              mass2, w_descr=cfg["w_descr"], w_lap=cfg["w_lap"], w_dcomm=cfg["w_dcomm"],
                              w_orient=cfg["w_orient"], orient_ops=(list(ops1["orient"]), list(ops2["orient"])),
                              mult_ops=(list(ops1["mult"]), list(ops2["mult"])))
    p2p_21 = fm_to_p2p(C12, evecs1, evecs2)
    if not cfg["mirror_check"]:
        return {"p2p_21": p2p_21, "C12": C12}
    p2p_21, refined, info = direct_map(p2p_21, shape1, shape2, lambda s: descriptors_of(s, cfg, kind), cfg)
    if info["mirror_corrected"]:
        C12 = p2p_to_fm(p2p_21, evecs1[:, :k], evecs2[:, :k], mass2)
    return {"p2p_21": p2p_21, "C12": C12, "p2p_21_refined": refined, "info": np.array(json.dumps(info))}


# Runs stored before `mirror_samples` existed ran the mirror check's short ZoomOut on every vertex.
DESCRIPTOR_BEFORE_OPTION = {"mirror_samples": 0}


@register("wks", DESCRIPTOR_DEFAULTS, "WKS descriptor functional map (k=30), point map by nearest neighbour",
          before_option=DESCRIPTOR_BEFORE_OPTION)
def match_wks(shape1, shape2, cfg):
    return descriptor_fmap(shape1, shape2, cfg, "wks")


@register("hks", DESCRIPTOR_DEFAULTS, "HKS descriptor functional map (k=30), point map by nearest neighbour",
          before_option=DESCRIPTOR_BEFORE_OPTION)
def match_hks(shape1, shape2, cfg):
    return descriptor_fmap(shape1, shape2, cfg, "hks")


@register("zoomout", {"start": "wks", "k_init": 30, "k_final": 128, "step": 1, "samples": 2000},
          "ZoomOut spectral upsampling 30 -> 128 from another matcher's point map (default: wks); "
          "samples=N runs the steps on N farthest points a shape (0: every vertex)",
          before_option={"samples": 0})  # runs stored before the option ran every step on every vertex
def match_zoomout(shape1, shape2, cfg):
    start = run_matcher(cfg["start"], shape1, shape2, resolve_config(cfg["start"]))
    evals1, evecs1, mass1 = shape1.spectral(cfg["k_final"])
    evals2, evecs2, mass2 = shape2.spectral(cfg["k_final"])
    k0 = cfg["k_init"]
    C12_init = p2p_to_fm(start["p2p_21"], evecs1[:, :k0], evecs2[:, :k0], mass2)
    C12, p2p_21 = zoomout(C12_init, evecs1, evecs2, mass2, k_final=cfg["k_final"], step=cfg["step"],
                          samples=zoomout_samples(shape1, shape2, cfg.get("samples", 0)))
    start_info = start.get("info", {})
    info = {f"start_{k}": v for k, v in start_info.items() if k != "reused_s"}
    return {"p2p_21": p2p_21, "C12": C12, "info": {**info, "reused_s": start_info.get("reused_s", 0.0)}}


@register("nn-xyz", {"align": "none"}, "nearest neighbour in space on the centred unit-area shapes (a sanity floor)")
def match_nn_xyz(shape1, shape2, cfg):
    _, p2p_21 = cKDTree(shape1.verts_unit).query(shape2.verts_unit)
    return {"p2p_21": np.asarray(p2p_21, dtype=np.int64)}
