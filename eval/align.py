"""Rigid alignment of the source to the target before an extrinsic matcher runs (none, oracle, wks, auto).

`oracle` fits on the ground truth and is an upper bound, never a zero-shot number. `wks` and `auto` use
no ground truth. `wks` is a trimmed rigid fit on the raw `wks` map (a mirrored map gives a fit turned by
about 180 degrees about the body's long axis). `auto` weighs pose hypotheses through the
mirror-checked `wks` map after a short ZoomOut (`baselines.symmetry`): the data's own pose, the plain
and the trimmed rigid fit on that map, the trimmed fit on the raw map, and the plain fit turned by 180
degrees about each principal axis of the target, each scored by the root-mean-square distance between
the rotated source and where the map sends it. Regime ii (`align_prior=none`, shapes in any pose):
the lowest score wins, and the pair is turned into the target's canonical frame, so that what the
matcher sees does not depend on how the data are rotated. Regime i (`upright`, data stored upright):
the stored pose is kept unless the best hypothesis scores below UPRIGHT_MARGIN times the stored pose's
score (a map that is itself turned, or wrong, fits little better than the stored pose; a shape stored
turned fits much better). `facing` (data stored upright *and* facing one way, the default where the
protocol says so) is the upright rule among the hypotheses turned at most FACING_LIMIT degrees from
the stored pose: a turn close to 180 degrees is the front-back swap of a turned map, which through
that map scores as well as the right pose. Every hypothesis, its score and the choice are recorded in
the row. A run then weighs each pair's choice against what the other pairs of its split say of the
same shapes (`pose_sync`, eval.pose_sync).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from baselines.symmetry import SYMMETRY_SAMPLES

ALIGN_MODES = ("none", "oracle", "wks", "auto")
WKS_MODES = ("wks", "auto")  # the modes that run the `wks` matcher (a helper of the run)
# The pose hypotheses keep the mirror check's short ZoomOut on every vertex of shapes up to the
# self-symmetry's bound, 6000 vertices (every remeshed benchmark): on 1000 samples a FAUST_r training pair
# (tr_reg_035/053) got a far fit scored close enough to the stored pose to start a contest. Larger shapes
# (the original SHREC'19 scans, up to 60k vertices, where each full-resolution step costs seconds) run it
# on that many samples, as the self-symmetry does.
ALIGN_WKS = {"mirror_samples": SYMMETRY_SAMPLES}
ALIGN_PRIORS = ("protocol", "facing", "upright", "none")
UPRIGHT_MARGIN = 0.9  # chosen on FAUST_r and SCAPE_r training pairs (bench/align_check.py, docs/experiments.md)
UPRIGHT_ANGLE = 45.0
# No training pair of FAUST_r or SCAPE_r needs a turn of more than 132 degrees from its stored pose (FAUST_r's
# pose 8); turns of 165-180 degrees are what a turned map's fit gives (docs/experiments.md, section 22).
FACING_LIMIT = 150.0
# Stored in a run's key, so that rows of an earlier rule under the same mode name are never mixed in.
ALIGN_RULES = {"auto": "pose hypotheses (none, fit, trimmed fit, raw-wks fit, three 180-degree turns of the fit) scored "
                       "by rms residual through the mirror-checked wks map after ZoomOut 30->60; no prior: lowest, in "
                       f"the target's canonical frame; upright: the stored pose unless a score < {UPRIGHT_MARGIN:g} x its "
                       f"own, a winner over {UPRIGHT_ANGLE:g} degrees away contested against it by the matcher's objective"}
# (with `contest_pick` in a run's configuration, that option says what settles the contest instead)
POSE_CONTESTS = ("far", "turns", "off")  # which hypotheses go to a contest (see choose_pose)
DEFAULT_POSE_CONTEST = "far"
# What settles a contest, once the matcher has run from each of its hypotheses: the map with the highest
# orientation score, the lowest geodesic distortion, or the matcher's own lowest objective (SNK's loss,
# the rule before the option). On the 18 contests of 60-pair FAUST_r and SCAPE_r training samples the
# loss picked the better fit on 9 (mean error x100 of its picks 14.78), the distortion on 13 (11.41), the
# orientation score on 12 (8.19; the better fit of each pair: 5.31) (docs/experiments.md, section 37).
CONTEST_PICKS = ("orientation", "distortion", "objective")
# The options that choose the pose a fit starts from and nothing else: two fits from one pose that differ
# only in these are the same fit (`run --reuse` reads one for the other).
POSE_OPTIONS = ("align", "align_prior", "pose_contest", "contest_pick", "pose_sync", "pose_sync_trust",
                "pose_sync_contest", "pose_sync_pose", "pose_map_orientation")
# `vote` settles the half-turn contests of a whole run (eval.pose_sync.voted_picks) once its pairs have
# finished; each pair keeps its orientation pick until then, and stores every hypothesis's map.
VOTE_PICK = "vote"
CONTEST_PICK_MODES = (*CONTEST_PICKS, VOTE_PICK)
DEFAULT_CONTEST_PICK = "orientation"
CONTEST_PICK_BEFORE = "objective"  # what runs stored before the option ran with


def contests_possible(prior: str, contest: str) -> bool:
    """Whether `choose_pose` can start a contest under this resolved prior and `pose_contest`: only then
    does `contest_pick` belong in a run's configuration."""
    return contest == "turns" or (prior != "none" and contest != "off")


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation (det +1) closest to a 3 x 3 matrix in the Frobenius norm."""
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    return U @ np.diag([1.0, 1.0, d]) @ Vt


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A rotation drawn uniformly (QR of a Gaussian matrix, signs fixed), for turning shapes in tests
    and bench scripts."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def rigid_rotation(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Rotation R (det +1) minimising sum w ||(src - mean) R - (dst - mean)||^2 (row vectors)."""
    w = np.ones(len(src)) if weights is None else weights
    w = w / w.sum()
    a = src - (w[:, None] * src).sum(0)
    b = dst - (w[:, None] * dst).sum(0)
    return nearest_rotation(a.T @ (w[:, None] * b))


def oracle_rotation(x1: np.ndarray, x2: np.ndarray, truth: dict) -> np.ndarray:
    """The rigid fit of the source's vertices x2 onto the target's x1 through the ground truth (row
    vectors): `align=oracle`'s pose, and what the bench scripts measure a pose against."""
    return rigid_rotation(x2[truth["idx2"]], x1[truth["idx1"]])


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


def half_turns(points: np.ndarray) -> dict[str, np.ndarray]:
    """Rotations by 180 degrees about each principal axis of a point set (2 a a^T - I)."""
    centred = points - points.mean(0)
    _, _, Vt = np.linalg.svd(centred, full_matrices=False)
    return {f"turn{i}": 2.0 * np.outer(a, a) - np.eye(3) for i, a in enumerate(Vt)}


def rms_residual(x2: np.ndarray, x1_mapped: np.ndarray, R: np.ndarray) -> float:
    """Root-mean-square distance between the centred source rotated by R and the centred points it maps to."""
    d = (x2 - x2.mean(0)) @ R - (x1_mapped - x1_mapped.mean(0))
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def pose_hypotheses(x1: np.ndarray, x2: np.ndarray, p2p_direct: np.ndarray, p2p_raw: np.ndarray) -> dict:
    """Candidate rotations of the source (row vectors, x2 @ R): its own pose, the rigid fit on the direct
    map (plain and trimmed), the trimmed fit on the raw wks map, and the fit turned by 180 degrees about
    each principal axis of the target."""
    on_map = x1[p2p_direct]
    fit = rigid_rotation(x2, on_map)
    cands = {"none": np.eye(3), "fit": fit, "fit-trimmed": trimmed_rotation(x2, on_map),
             "fit-raw": trimmed_rotation(x2, x1[p2p_raw])}
    for name, Q in half_turns(x1).items():
        cands[f"fit-{name}"] = fit @ Q
    return cands


def choose_pose(scores: dict, prior: str, angles: dict | None = None, contest: str = DEFAULT_POSE_CONTEST,
                facing_limit: float = FACING_LIMIT) -> tuple[str, list[str]]:
    """(choice, contest). Without a prior (`none`): the lowest-scoring hypothesis. Under the upright prior
    the stored pose is kept unless the best hypothesis scores below UPRIGHT_MARGIN times the stored pose's
    score; `facing` applies that rule to the hypotheses within `facing_limit` degrees of the stored pose
    (`angles`, degrees from it). The contest lists hypotheses that a matcher reporting an objective of
    its own weighs against each other (the harness runs it from each; eval.evaluate): with `far`, an
    upright winner turned more than UPRIGHT_ANGLE degrees from the stored pose against the stored pose;
    with `turns`, in addition, a winner without a prior against the fit's half-turn about the target's
    long axis (the left-right and front-back swap that a turned map gives); `off`: none."""
    if contest not in POSE_CONTESTS:
        raise ValueError(f"unknown pose_contest {contest!r}; choose from {', '.join(POSE_CONTESTS)}")
    if prior not in ALIGN_PRIORS or prior == "protocol":
        raise ValueError(f"choose_pose needs a resolved prior (facing, upright, none), not {prior!r}")
    if prior == "facing":
        if angles is None:
            raise ValueError("the facing prior needs each hypothesis's angle from the stored pose")
        scores = {k: v for k, v in scores.items() if k == "none" or angles[k] <= facing_limit}
    best = min(scores, key=scores.get)
    if prior == "none":
        rival = "fit-turn0" if best != "fit-turn0" else "fit"
        return best, ([best, rival] if contest == "turns" else [])
    if best == "none" or scores[best] >= UPRIGHT_MARGIN * scores["none"]:
        return "none", []
    return best, (upright_contest(best, angles[best]) if angles is not None and contest != "off" else [])


def upright_contest(choice: str, degrees_from_stored: float) -> list[str]:
    """The contest of an upright choice (`pose_contest=far`): against the stored pose where it is turned
    more than UPRIGHT_ANGLE degrees from it, else none."""
    return ["none", choice] if choice != "none" and degrees_from_stored > UPRIGHT_ANGLE else []


def canonical_frame(points: np.ndarray) -> np.ndarray:
    """Rotation Q (det +1) taking centred points to their principal axes, largest variance first, each
    axis signed so that the third moment along it is positive (the two most skewed axes decide; the
    third follows from the determinant). Rotating the points first gives the same canonical points."""
    c = points - points.mean(0)
    _, vecs = np.linalg.eigh(c.T @ c)
    Q = vecs[:, ::-1].copy()
    skew = ((c @ Q) ** 3).mean(0)
    Q *= np.where(skew < 0, -1.0, 1.0)
    if np.linalg.det(Q) < 0:  # flip the axis whose sign is least certain
        Q[:, int(np.argmin(np.abs(skew)))] *= -1.0
    return Q


def rotated(shape, R: np.ndarray):
    """A copy of the shape with its centred unit-area vertices rotated; operators are reused (same key),
    and their seconds are recorded on the shape itself (one timings dict), so that the row counts the
    eigenpairs a matcher read through the copy."""
    out = dataclasses.replace(shape, verts=shape.verts_unit @ R, timings=shape.timings)
    out.__dict__["key"] = shape.key  # rotation and the unit-area normalisation leave the spectrum unchanged
    return out


def resolve_prior(prior: str, entry: dict) -> str:
    """`protocol` becomes `facing` for data the protocol marks as stored upright and facing one way
    (`pre_aligned`), else `none`."""
    if prior not in ALIGN_PRIORS:
        raise ValueError(f"unknown align_prior {prior!r}; choose from {', '.join(ALIGN_PRIORS)}")
    if prior == "protocol":
        return "facing" if entry.get("pre_aligned") else "none"
    return prior


def align_source(mode: str, shape1, shape2, truth: dict, prior: str = "none",
                 contest: str = DEFAULT_POSE_CONTEST, sync: dict | None = None,
                 sync_trust: str | None = None, sync_contest: bool = False,
                 sync_pose: str = "candidate") -> tuple[object, object, dict]:
    """(shape 1, shape 2) as the matcher should see them, and what to record (candidates, scores, choice).

    Only `auto` without a prior touches shape 1: the pair is turned into the target's canonical frame,
    so that what the matcher sees does not depend on how the data happen to be rotated. With `sync`
    (eval.pose_sync.synchronise_collection over the split), a choice the collection overrides is replaced
    by the collection's candidate (`sync_trust`: eval.pose_sync.sync_override's `trust`), and no contest
    starts; with `sync_contest`, the collection's candidate instead contests the rule's choice (and the
    rule's own contest), and the run's `contest_pick` decides between the fits. With `sync_pose="fitted"`
    the collection's pose is instead its fitted rotations' (eval.pose_sync.fitted_pose), with `canonical`
    its shapes' turned canonical frames' (eval.pose_sync.canonical_rotations; `canonical-far`: only
    against a choice farther than SYNC_FAR_DEG), with `zoomout` the one refitted on a ZoomOut run's
    synchronised maps (eval.runner.map_collection), recorded as the
    candidate `collection`: it replaces the rule's choice, or contests it where the two lie more than
    SYNC_FAR_DEG apart and `sync_contest` is set.
    """
    if mode == "none":
        return shape1, shape2, {"align": "none"}
    if mode == "oracle":
        R = oracle_rotation(shape1.verts_unit, shape2.verts_unit, truth)
        return shape1, rotated(shape2, R), {"align": mode, "align_rotation": R.tolist()}
    if mode not in WKS_MODES:
        raise ValueError(f"unknown alignment {mode!r}; choose from {', '.join(ALIGN_MODES)}")
    if mode == "wks":
        from .matchers import resolve_config, run_matcher

        out = run_matcher("wks", shape1, shape2, resolve_config("wks", ALIGN_WKS))
        R = trimmed_rotation(shape2.verts_unit, shape1.verts_unit[out["p2p_21"]])
        return shape1, rotated(shape2, R), {"align": mode, "align_rotation": R.tolist(),
                                            "align_map": dict(out.get("info", {}))}
    from .pose_sync import SYNC_POSE_KEYS, fitted_pose  # here: pose_sync imports this module

    if sync is not None and sync_pose in SYNC_POSE_KEYS:
        return fitted_alignment(shape1, shape2, prior, contest,
                                fitted_pose(shape2.name, shape1.name, sync, SYNC_POSE_KEYS[sync_pose]), sync_contest, sync_pose)
    info = auto_hypotheses(shape1, shape2, prior, contest)
    if sync is not None:
        from .pose_sync import DEFAULT_SYNC_TRUST, sync_override

        rotations = {name: c["rotation"] for name, c in info["align_candidates"].items()}
        verdict = sync_override(shape2.name, shape1.name, rotations, info["align_choice"], sync,
                                trust=sync_trust or DEFAULT_SYNC_TRUST)
        if verdict is not None:
            info["align_sync"] = verdict
            if verdict["applied"]:
                name = verdict["collection_choice"]
                rivals = [name, *info["align_contest"], info["align_choice"]] if sync_contest else []
                info.update({"align_choice": name, "align_rotation": rotations[name],
                             "align_contest": list(dict.fromkeys(rivals))})
                verdict["contested"] = bool(sync_contest)
    return (*pose_shapes(shape1, shape2, info, info["align_choice"]), info)


def fitted_alignment(shape1, shape2, prior: str, contest: str, fitted: np.ndarray | None,
                     sync_contest: bool, pose: str = "fitted") -> tuple[object, object, dict]:
    """`align_source` under the collection's fitted rotations: the pair's hypotheses with the collection's
    rotation as `collection`, which replaces the rule's choice, or contests it (and the rule's own
    contest) where they lie more than SYNC_FAR_DEG apart and `sync_contest` is set; under `canonical-far`
    a choice within SYNC_FAR_DEG of it stands (the collection's pose recorded, not applied). Without a fitted
    rotation for both shapes the rule's choice stands."""
    from .pose_sync import SYNC_FAR_DEG, angle_between

    name = "collection"
    info = auto_hypotheses(shape1, shape2, prior, contest, None if fitted is None else {name: fitted})
    if fitted is not None:
        rule = info["align_choice"]
        between = angle_between(info["align_candidates"][rule]["rotation"], fitted)
        applied = pose != "canonical-far" or between > SYNC_FAR_DEG  # canonical-far: a near choice stands
        contested = bool(sync_contest and between > SYNC_FAR_DEG)  # a far choice: the pose is applied
        if applied:
            rivals = [name, rule, *info["align_contest"]] if contested else []
            info.update({"align_choice": name, "align_rotation": fitted.tolist(), "align_contest": list(dict.fromkeys(rivals))})
        info["align_sync"] = {"rule_choice": rule, "collection_choice": name, "pose": pose,
                              "degrees_between": between, "applied": applied, "contested": contested}
    return (*pose_shapes(shape1, shape2, info, info["align_choice"]), info)


def auto_hypotheses(shape1, shape2, prior: str = "none", contest: str = DEFAULT_POSE_CONTEST,
                    extra: dict | None = None) -> dict:
    """`auto`'s record of one pair, before any synchronisation: every hypothesis with its score, its
    angle from the stored pose and its rotation, the rule's choice and the contest it leaves. `extra`
    {name: rotation} (the collection's) is scored and recorded beside them, outside the rule's choice."""
    from .matchers import resolve_config, run_matcher

    out = run_matcher("wks", shape1, shape2, resolve_config("wks", ALIGN_WKS))
    x1, x2 = shape1.verts_unit, shape2.verts_unit
    direct = out.get("arrays", {}).get("p2p_21_refined", out["p2p_21"])
    cands = pose_hypotheses(x1, x2, direct, out["p2p_21"])
    scores = {name: rms_residual(x2, x1[direct], R) for name, R in cands.items()}
    angles = {name: rotation_angle(Rc) for name, Rc in cands.items()}
    choice, contest = choose_pose(scores, prior, angles, contest)
    for name, R in (extra or {}).items():
        cands[name] = np.asarray(R, float)
        scores[name], angles[name] = rms_residual(x2, x1[direct], cands[name]), rotation_angle(cands[name])
    info = {"align": "auto", "align_prior": prior, "align_choice": choice, "align_rotation": cands[choice].tolist(),
            "align_candidates": {name: {"score": scores[name], "degrees_from_stored": angles[name],
                                        "rotation": Rc.tolist()} for name, Rc in cands.items()},
            "align_contest": contest,
            "align_map": dict(out.get("info", {}))}
    if prior == "none":
        info["align_target_rotation"] = canonical_frame(x1).tolist()
    return info


def pose_shapes(shape1, shape2, info: dict, name: str) -> tuple[object, object]:
    """(shape 1, shape 2) as the matcher sees them under the recorded hypothesis `name` of `auto`:
    the source rotated onto the target, both in the target's canonical frame when one is recorded."""
    R = np.asarray(info["align_candidates"][name]["rotation"])
    if "align_target_rotation" not in info:
        return shape1, (shape2 if name == "none" else rotated(shape2, R))
    Q1 = np.asarray(info["align_target_rotation"])
    return rotated(shape1, Q1), rotated(shape2, R @ Q1)


def with_choice(info: dict, name: str, objectives: dict, diagnostics: dict | None = None) -> dict:
    """The alignment record after a contest: the winner as the choice, and every objective and map
    diagnostic weighed."""
    return {**info, "align_choice": name, "align_rotation": info["align_candidates"][name]["rotation"],
            "align_contest_objectives": objectives, **({"align_contest_diagnostics": diagnostics} if diagnostics else {})}


def contest_winner(pick: str, objectives: dict, diagnostics: dict) -> str:
    """The hypothesis a contest keeps under `pick` (CONTEST_PICK_MODES; `vote`'s until the run's vote, the
    orientation pick's); no ground truth is involved."""
    if pick == "objective":
        return min(objectives, key=objectives.get)
    if pick in ("orientation", VOTE_PICK):
        return max(diagnostics, key=lambda name: diagnostics[name]["orientation"])
    if pick == "distortion":
        return min(diagnostics, key=lambda name: diagnostics[name]["distortion"])
    raise ValueError(f"unknown contest_pick {pick!r}; choose from {', '.join(CONTEST_PICK_MODES)}")
