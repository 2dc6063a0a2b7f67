"""Mirror-free descriptor maps: a shape's own left-right symmetry found without ground truth, and the
check that replaces a reversed (mirrored) descriptor map by the direct one.

Descriptors such as WKS and HKS are intrinsic, so they cannot tell a map from its mirror image; the
orientation term of the fmap energy only leans towards the direct one. A map is judged by the
orientation score of `eval.diagnostics` after a short ZoomOut (a raw descriptor map is too noisy to be
judged directly); when it is reversed and the target has a symmetry, the map composed with that
symmetry is the direct candidate, and the better-oriented of the two is kept.
"""

from __future__ import annotations

import json

import numpy as np

from eval.cache import cached, content_key
from eval.diagnostics import orientation_score

from .fmaps import fit_descriptor_fmap, fm_to_p2p, orientation_operators, p2p_to_fm, zoomout, zoomout_samples

# A self-map counts as the shape's symmetry when it reverses orientation and moves points (a map close
# to the identity is the fmap solve failing to leave it).
SYMMETRY_MAX_ORIENTATION = 0.3
SYMMETRY_MIN_MOVED = 0.1  # mean displacement in units of sqrt(area)
# The self-map's short ZoomOut runs on every vertex of shapes up to this many, on this many farthest
# points of larger ones (the 60k-vertex scans of the original SHREC'19, where a full step costs seconds).
SYMMETRY_SAMPLES = 6000


def short_zoomout(p2p_21: np.ndarray, shape1, shape2, k0: int = 30, k1: int = 60, step: int = 3,
                  samples: int = 0) -> np.ndarray:
    """A cheap ZoomOut (k0 -> k1) that smooths a noisy map enough to judge its orientation; with
    `samples`, its steps run on that many farthest points a shape."""
    _, evecs1, _ = shape1.spectral(k1)
    _, evecs2, mass2 = shape2.spectral(k1)
    C12 = p2p_to_fm(p2p_21, evecs1[:, :k0], evecs2[:, :k0], mass2)
    return zoomout(C12, evecs1, evecs2, mass2, k_final=k1, step=step,
                   samples=zoomout_samples(shape1, shape2, samples))[1]


def self_symmetry(shape, descriptors, cfg: dict) -> dict:
    """The shape's orientation-reversing self-map (p2p_11), cached per shape and settings.

    A descriptor fmap of the shape to itself whose orientation term asks for reversal (C O_f = -O_f C),
    which rules the identity out, refined by a short ZoomOut. `ok` says whether it passes as a symmetry.
    """
    k, w_orient = cfg["k"], cfg["w_orient_symmetry"]
    settings = {key: cfg[key] for key in ("k", "k_descr", "n_descr", "descr_step", "w_descr", "w_lap", "w_dcomm")}
    if shape.n > SYMMETRY_SAMPLES:  # smaller shapes keep the key they had before sampling existed
        settings["samples"] = SYMMETRY_SAMPLES
    key = shape.key + "-" + content_key(extra=json.dumps({**settings, "w_orient": w_orient}, sort_keys=True))

    def compute():
        evals, evecs, mass, d = descriptors(shape)
        ops = orientation_operators(d, evecs[:, :k], shape.verts_unit, shape.faces)
        C11 = fit_descriptor_fmap(d, d, evals[:k], evecs[:, :k], mass, evals[:k], evecs[:, :k], mass,
                                  w_descr=cfg["w_descr"], w_lap=cfg["w_lap"], w_dcomm=cfg["w_dcomm"],
                                  w_orient=w_orient, orient_ops=(ops, [-o for o in ops]))
        p2p_11 = short_zoomout(fm_to_p2p(C11, evecs, evecs), shape, shape, samples=SYMMETRY_SAMPLES)
        return {"p2p_11": p2p_11}

    p2p_11 = cached("symmetry", key, compute, expect={"p2p_11": (shape.n,)})[0]["p2p_11"].astype(np.int64)
    orient = orientation_score(p2p_11, shape.verts, shape.faces, shape.verts, shape.faces)
    moved = float(np.linalg.norm(shape.verts_unit[p2p_11] - shape.verts_unit, axis=1).mean())
    return {"p2p_11": p2p_11, "orientation": orient, "moved": moved,
            "ok": bool(orient < SYMMETRY_MAX_ORIENTATION and moved > SYMMETRY_MIN_MOVED)}


def direct_map(p2p_21: np.ndarray, shape1, shape2, descriptors, cfg: dict) -> tuple[np.ndarray, np.ndarray, dict]:
    """(map, its short-ZoomOut refinement, info): the map as given when it keeps orientation, else the
    better-oriented of it and its composition with the target's symmetry."""
    refined = short_zoomout(p2p_21, shape1, shape2, samples=cfg.get("mirror_samples", 0))
    score = orientation_score(refined, shape1.verts, shape1.faces, shape2.verts, shape2.faces)
    info = {"orientation": score, "mirror_corrected": False}
    if score >= 0.5:
        return p2p_21, refined, info
    sym = self_symmetry(shape1, descriptors, cfg)
    info.update({"symmetry_orientation": sym["orientation"], "symmetry_moved": sym["moved"], "symmetry_ok": sym["ok"]})
    if not sym["ok"]:
        return p2p_21, refined, info
    flipped = sym["p2p_11"][p2p_21]
    flipped_refined = short_zoomout(flipped, shape1, shape2, samples=cfg.get("mirror_samples", 0))
    flipped_score = orientation_score(flipped_refined, shape1.verts, shape1.faces, shape2.verts, shape2.faces)
    info["orientation_mirrored"] = flipped_score
    if flipped_score > score:
        info["mirror_corrected"] = True
        return flipped, flipped_refined, info
    return p2p_21, refined, info
