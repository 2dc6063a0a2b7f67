"""Axiomatic baselines registered behind the matcher interface: wks, hks, zoomout, nn-xyz."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from eval.matchers import register, run_matcher, resolve_config

from .descriptors import hks, normalise, wks
from .fmaps import fit_descriptor_fmap, fm_to_p2p, orientation_operators, p2p_to_fm, zoomout

# Weights as in pyfmaps' README quick start (orientation term on: descriptors alone cannot tell left
# from right); on 12 FAUST_r training pairs they gave 11.5 after ZoomOut against 20.2 with no
# orientation term and 12.0 with w_lap = w_orient = 0.1 (see README, "Choosing the baseline weights").
DESCRIPTOR_DEFAULTS = {"k": 30, "k_descr": 100, "n_descr": 100, "descr_step": 2,
                       "w_descr": 1.0, "w_lap": 0.1, "w_dcomm": 1.0, "w_orient": 1.0}


def descriptor_fmap(shape1, shape2, cfg: dict, kind: str) -> dict:
    """Functional map from descriptor preservation and commutativity, point map by nearest neighbour."""
    fn = wks if kind == "wks" else hks
    k, kd = cfg["k"], cfg["k_descr"]
    evals1, evecs1, mass1 = shape1.spectral(max(k, kd))
    evals2, evecs2, mass2 = shape2.spectral(max(k, kd))
    step = cfg["descr_step"]
    d1 = normalise(fn(evals1[:kd], evecs1[:, :kd], cfg["n_descr"])[:, ::step], mass1)
    d2 = normalise(fn(evals2[:kd], evecs2[:, :kd], cfg["n_descr"])[:, ::step], mass2)
    orient_ops = None
    if cfg["w_orient"]:
        orient_ops = tuple(orientation_operators(d, ev[:, :k], s.verts_unit, s.faces)
                           for s, d, ev in ((shape1, d1, evecs1), (shape2, d2, evecs2)))
    C12 = fit_descriptor_fmap(d1, d2, evals1[:k], evecs1[:, :k], mass1, evals2[:k], evecs2[:, :k], mass2,
                              w_descr=cfg["w_descr"], w_lap=cfg["w_lap"], w_dcomm=cfg["w_dcomm"],
                              w_orient=cfg["w_orient"], orient_ops=orient_ops)
    return {"p2p_21": fm_to_p2p(C12, evecs1, evecs2), "C12": C12}


@register("wks", DESCRIPTOR_DEFAULTS, "WKS descriptor functional map (k=30), point map by nearest neighbour")
def match_wks(shape1, shape2, cfg):
    return descriptor_fmap(shape1, shape2, cfg, "wks")


@register("hks", DESCRIPTOR_DEFAULTS, "HKS descriptor functional map (k=30), point map by nearest neighbour")
def match_hks(shape1, shape2, cfg):
    return descriptor_fmap(shape1, shape2, cfg, "hks")


@register("zoomout", {"start": "wks", "k_init": 30, "k_final": 128, "step": 1},
          "ZoomOut spectral upsampling 30 -> 128 from another matcher's point map (default: wks)")
def match_zoomout(shape1, shape2, cfg):
    start = run_matcher(cfg["start"], shape1, shape2, resolve_config(cfg["start"]))
    evals1, evecs1, mass1 = shape1.spectral(cfg["k_final"])
    evals2, evecs2, mass2 = shape2.spectral(cfg["k_final"])
    k0 = cfg["k_init"]
    C12_init = p2p_to_fm(start["p2p_21"], evecs1[:, :k0], evecs2[:, :k0], mass2)
    C12, p2p_21 = zoomout(C12_init, evecs1, evecs2, mass2, k_final=cfg["k_final"], step=cfg["step"])
    return {"p2p_21": p2p_21, "C12": C12}


@register("nn-xyz", {"align": "none"}, "nearest neighbour in space on the centred unit-area shapes (a sanity floor)")
def match_nn_xyz(shape1, shape2, cfg):
    _, p2p_21 = cKDTree(shape1.verts_unit).query(shape2.verts_unit)
    return {"p2p_21": np.asarray(p2p_21, dtype=np.int64)}
