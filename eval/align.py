"""Rigid alignment of the source to the target before an extrinsic matcher runs (none, oracle, wks, auto).

`oracle` fits on the ground truth and is an upper bound, never a zero-shot number. `wks` and `auto` use
no ground truth: `wks` is a trimmed rigid fit on the map of an intrinsic matcher (wks), which a
symmetry flip of that map can turn by 150 degrees or more; `auto` keeps whichever of the data's own
orientation and the `wks` rotation overlaps the target better (symmetric Chamfer distance).
"""

from __future__ import annotations

import dataclasses

import numpy as np

ALIGN_MODES = ("none", "oracle", "wks", "auto")
WKS_MODES = ("wks", "auto")  # the modes that run the `wks` matcher (a helper of the run)
# Stored in a run's key, so that rows of an earlier rule under the same mode name are never mixed in
# (before this rule, `auto` meant today's `wks`).
ALIGN_RULES = {"auto": "none or wks, the lower symmetric Chamfer distance"}


def rigid_rotation(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Rotation R (det +1) minimising sum w ||(src - mean) R - (dst - mean)||^2 (row vectors)."""
    w = np.ones(len(src)) if weights is None else weights
    w = w / w.sum()
    a = src - (w[:, None] * src).sum(0)
    b = dst - (w[:, None] * dst).sum(0)
    U, _, Vt = np.linalg.svd(a.T @ (w[:, None] * b))
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    return U @ np.diag([1.0, 1.0, d]) @ Vt


def trimmed_rotation(src: np.ndarray, dst: np.ndarray, keep: float = 0.5, rounds: int = 5) -> np.ndarray:
    """Rigid fit that refits on the `keep` fraction of correspondences with the smallest residuals."""
    R = rigid_rotation(src, dst)
    for _ in range(rounds):
        res = np.linalg.norm((src - src.mean(0)) @ R - (dst - dst.mean(0)), axis=1)
        w = (res <= np.quantile(res, keep)).astype(float)
        R = rigid_rotation(src, dst, w)
    return R


def rotation_angle(R: np.ndarray) -> float:
    """Angle of a rotation matrix in degrees (of R_a.T @ R_b: how far apart two rotations are)."""
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def chamfer(src: np.ndarray, dst: np.ndarray) -> float:
    """Symmetric mean nearest-point distance between two centred point sets."""
    from scipy.spatial import cKDTree

    a, b = src - src.mean(0), dst - dst.mean(0)
    return float(cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean())


def rotated(shape, R: np.ndarray):
    """A copy of the shape with its centred unit-area vertices rotated; operators are reused (same key)."""
    out = dataclasses.replace(shape, verts=shape.verts_unit @ R, timings=dict(shape.timings))
    out.__dict__["key"] = shape.key  # rotation and the unit-area normalisation leave the spectrum unchanged
    return out


def align_source(mode: str, shape1, shape2, truth: dict) -> tuple[object, dict]:
    """Shape 2 rotated onto shape 1 by the given mode, and what to record about it."""
    if mode == "none":
        return shape2, {"align": "none"}
    if mode == "oracle":
        R = rigid_rotation(shape2.verts_unit[truth["idx2"]], shape1.verts_unit[truth["idx1"]])
    elif mode in WKS_MODES:
        from .matchers import resolve_config, run_matcher

        p2p_21 = run_matcher("wks", shape1, shape2, resolve_config("wks"))["p2p_21"]
        R = trimmed_rotation(shape2.verts_unit, shape1.verts_unit[p2p_21])
        if mode == "auto":
            kept = {"none": chamfer(shape2.verts_unit, shape1.verts_unit),
                    "wks": chamfer(shape2.verts_unit @ R, shape1.verts_unit)}
            choice = min(kept, key=kept.get)
            info = {"align": mode, "align_choice": choice, "align_chamfer": kept, "align_wks_rotation": R.tolist()}
            if choice == "none":
                return shape2, {**info, "align_rotation": np.eye(3).tolist()}
            return rotated(shape2, R), {**info, "align_rotation": R.tolist()}
    else:
        raise ValueError(f"unknown alignment {mode!r}; choose from {', '.join(ALIGN_MODES)}")
    return rotated(shape2, R), {"align": mode, "align_rotation": R.tolist()}
