"""Pose synchronisation over a collection: one rotation a shape, read from every pair's pose choice.

`align=auto` chooses a pair's pose from that pair alone, and a choice that is wrong (a descriptor map
wrong on much of the body, or a shape stored turned) leaves the fit no way back. The pairs of a dataset
share their shapes, so their choices must agree: source s onto target t is A_s A_t^T for one rotation
A a shape. The rotations are fitted to every pair's choice of the split's pair graph (spectral
synchronisation, then rounds that keep each pair's candidate closest to what the shapes imply), and a
pair whose own choice lies far from what the collection says, while both of its shapes agree with most
of their other pairs, takes the candidate the collection points to. Under `pose_sync_trust=support`
(the default without a prior, measured on SMAL_r and turned SCAPE_r training pairs) one such shape is
enough where the other's pairs, whatever they chose, each hold a candidate close to what the
collection says of it: a shape whose own choices are mostly wrong but whose hypotheses agree with the
collection. By default the collection's candidate contests the pair's choice instead of replacing it
(`pose_sync_contest`, eval.align): SNK is fitted from both and the run's `contest_pick` keeps one; under
the ZoomOut maps' pose (`pose_sync_pose=zoomout`, the default on data stored upright) it replaces it. No
ground truth is involved, and a pair's record does not depend on which pairs a run evaluates (the graph
is the split's, not the run's). Measured in docs/experiments.md (sections 57-63).
"""

from __future__ import annotations

import numpy as np

from .align import nearest_rotation, rotation_angle

POSE_SYNC_MODES = ("on", "off")
DEFAULT_POSE_SYNC = "on"
POSE_SYNC_BEFORE = "off"  # what runs stored before the option ran with
SYNC_CONTEST_MODES = ("on", "off")  # where the run can hold a contest: the collection's candidate contests the choice
DEFAULT_SYNC_CONTEST = "on"
SYNC_CONTEST_BEFORE = "off"
SYNC_FAR_DEG = 45.0  # a pair's choice this far from the collection's candidate is overridden ...
SYNC_MIN_AGREEMENT = 0.5  # ... when both shapes agree with at least this share of their pairs
SYNC_INLIER_DEG = 30.0  # a pair agrees with the collection when its choice is this close to it
SYNC_MIN_SUPPORT = 0.5  # trust=support: or one shape agrees and the other's pairs hold a candidate this often
SYNC_KEEP_DEG = 45.0  # the rounds refit on pairs whose closest candidate is this close
SYNC_MAX_PAIRS = 400  # larger splits synchronise over a seeded sample of this many pairs
SYNC_TRUST_MODES = ("support", "both")
DEFAULT_SYNC_TRUST = "both"  # data stored upright, where the collection contests (the fits of `support` there: unmeasured)
NO_PRIOR_SYNC_TRUST = "support"  # arbitrary poses (no prior): measured on SMAL_r and turned SCAPE_r training pairs
SYNC_TRUST_BEFORE = "both"  # what runs stored before the per-regime default ran with
# `zoomout`: one rotation a shape refitted on the maps that an intrinsic matcher's run over the split's graph
# pairs keeps under the map synchronisation (eval.map_sync, `map_sync=pose`): a descriptor fit reads a map
# wrong on much of the body, the synchronised maps far less often (docs/experiments.md s94)
MAP_SYNC_POSE = "zoomout"
MAP_POSE_METHOD = "zoomout"
MAP_POSE_RULE = (f"one rotation a shape refitted (map_sync.collection_rotations) on the maps a {MAP_POSE_METHOD} run "
                 "over the pose synchronisation's graph pairs keeps under map_sync=pose")
# What the collection hands a pair it overrides: the nearest of the pair's own candidates, or the relative
# rotation of one rotation a shape refitted to the pairs' rigid fits themselves (`fitted`, fitted_rotations),
# or to synchronised ZoomOut maps' (`zoomout`, above).
SYNC_POSE_MODES = ("candidate", "fitted", "canonical", "canonical-far", MAP_SYNC_POSE)
# where pose_sync.json keeps each pose's rotations
SYNC_POSE_KEYS = {"fitted": "fitted_rotations", "canonical": "canonical_rotations", "canonical-far": "canonical_rotations",
                  MAP_SYNC_POSE: "map_rotations"}
# on data stored upright: the ZoomOut maps' pose, its far pairs replaced without a contest (SCAPE_r training
# cliques s94, FAUST_r s95); `fitted` (contested by default) before it
DEFAULT_SYNC_POSE = MAP_SYNC_POSE
MAP_POSE_SYNC_CONTEST = "off"  # the default contest under the ZoomOut maps' pose
# Under the ZoomOut maps' pose, only maps whose orientation check (eval.diagnostics, stored in their rows)
# is at least this much are fitted: below it a quarter of the map's area or more faces the wrong side, a map
# mirrored on part of the body (a leg swap) whose rigid fit turns the shape (docs/experiments.md s97).
# 0 fits every map, as runs did before the option.
DEFAULT_MAP_POSE_ORIENTATION = 0.75
MAP_POSE_ORIENTATION_BEFORE = 0
NO_PRIOR_SYNC_POSE = "candidate"  # arbitrary poses: `fitted` no better on SMAL_r training pairs
# arbitrary poses of shapes whose principal axes correspond (a protocol's `shared_principal_axes`, SMAL_r):
# measured on SMAL_r's 100 distinct training pairs, 14.84 against `candidate`'s 16.39
SHARED_AXES_SYNC_POSE = "canonical-far"
SYNC_POSE_BEFORE = "candidate"
SYNC_FIT_NAME = "fit"  # the hypothesis the fitted rotations follow: the plain rigid fit on the mirror-checked map
SYNC_FIT_INLIER_DEG = 30.0  # a pair's fit counts where it lies this close to what the shapes imply
# `canonical`: each shape's canonical frame (eval.align.canonical_frame) turned by one of its four half-turns
# (identity, 180 degrees about each canonical axis), the turns chosen to agree with the most pairs' choices
# `canonical-far`: the same rotations, but a pair's own choice within SYNC_FAR_DEG of them stands (the rule's
# pose, fitted as without the collection), and only a farther one meets the canonical pose (contested, or
# replaced without the contest): docs/experiments.md s82
CANONICAL_MODES = ("canonical", "canonical-far")
HALF_TURN_SIGNS = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)  # the product of two: index XOR
CANONICAL_VOTE_DEG = 45.0  # a pair votes for the relative turn nearest its choice where that lies this close
CANONICAL_STARTS = 200  # seeded random starts of the label search
CANONICAL_RULE = ("each shape posed in its canonical frame (principal axes signed by their third moments) turned by one "
                  "of its four half-turns; the turns agree with the most pairs whose choice lies within "
                  f"{CANONICAL_VOTE_DEG:g} degrees of a relative turn ({CANONICAL_STARTS} seeded starts, single changes)")
SYNC_RULE = (f"spectral rotation synchronisation over the split's pairs (at most {SYNC_MAX_PAIRS}); a choice over "
             f"{SYNC_FAR_DEG:g} degrees from the collection's candidate is replaced where both shapes agree with "
             f">= {SYNC_MIN_AGREEMENT:g} of their pairs (within {SYNC_INLIER_DEG:g} degrees)")


def check_trust(trust: str) -> str:
    """`trust` if it is one of SYNC_TRUST_MODES, else a ValueError naming the option."""
    if trust not in SYNC_TRUST_MODES:
        raise ValueError(f"unknown pose_sync_trust {trust!r}; choose from {', '.join(SYNC_TRUST_MODES)}")
    return trust


def sync_rule(trust: str) -> str:
    """The rule a run records in its specification (its text is part of the run key)."""
    if trust == "both":
        return SYNC_RULE
    return (SYNC_RULE + f", or where one does and the other has a candidate within {SYNC_INLIER_DEG:g} degrees of "
            f"the collection in >= {SYNC_MIN_SUPPORT:g} of its pairs")


def angle_between(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Degrees between two rotations."""
    return rotation_angle(np.asarray(Ra, float).T @ np.asarray(Rb, float))


def synchronise(n: int, edges: list[tuple[int, int, np.ndarray, float]]) -> list[np.ndarray]:
    """One rotation A_i a shape with R ~ A_s A_t^T on each edge (source s, target t, R, weight): the top
    three eigenvectors of the weighted block matrix of the edges, each block projected onto the rotations.
    The answer is defined up to one rotation of all shapes, which no relative rotation sees."""
    M = np.zeros((3 * n, 3 * n))
    degree = np.zeros(n)
    for s, t, R, w in edges:
        M[3 * s:3 * s + 3, 3 * t:3 * t + 3] += w * R
        M[3 * t:3 * t + 3, 3 * s:3 * s + 3] += w * R.T
        degree[[s, t]] += w
    M += np.kron(np.diag(degree), np.eye(3))
    V = np.linalg.eigh(M)[1][:, -3:]
    if sum(np.linalg.det(V[3 * i:3 * i + 3]) for i in range(n)) < 0:  # the eigenvectors' sign is free
        V[:, 0] *= -1.0
    return [nearest_rotation(V[3 * i:3 * i + 3]) for i in range(n)]


def synchronise_collection(records: dict, rounds: int = 10) -> dict:
    """{"rotations": {shape: A}, "agreement": {shape: share of its pairs whose own choice lies within
    SYNC_INLIER_DEG of A_s A_t^T}, "support": {shape: the same share for the pairs' closest candidate}}
    from `records` {pair: {"source", "target", "choice", "candidates": {name: rotation}}}: start from
    every pair's own choice, then refit on the pairs whose closest candidate lies within SYNC_KEEP_DEG
    of what the shapes imply, with that candidate."""
    names = sorted({r[k] for r in records.values() for k in ("source", "target")})
    idx = {name: i for i, name in enumerate(names)}
    cands = {p: {k: np.asarray(R, float) for k, R in r["candidates"].items()} for p, r in records.items()}
    pick = {p: r["choice"] for p, r in records.items()}
    weight = dict.fromkeys(records, 1.0)
    for _ in range(rounds):
        A = synchronise(len(names), [(idx[r["source"]], idx[r["target"]], cands[p][pick[p]], weight[p])
                                     for p, r in records.items()])
        rel = {p: A[idx[r["source"]]] @ A[idx[r["target"]]].T for p, r in records.items()}
        new = {p: closest(c, rel[p]) for p, c in cands.items()}
        weight = {p: float(angle_between(cands[p][new[p]], rel[p]) < SYNC_KEEP_DEG) for p in cands}
        if new == pick:
            break
        pick = new
    agree: dict = {}
    support: dict = {}
    for p, r in records.items():
        ok = angle_between(cands[p][r["choice"]], rel[p]) < SYNC_INLIER_DEG
        held = angle_between(cands[p][closest(cands[p], rel[p])], rel[p]) < SYNC_INLIER_DEG
        for s in (r["source"], r["target"]):
            agree.setdefault(s, []).append(ok)
            support.setdefault(s, []).append(held)
    return {"rotations": {n: A[i] for n, i in idx.items()},
            "agreement": {s: float(np.mean(v)) for s, v in agree.items()},
            "support": {s: float(np.mean(v)) for s, v in support.items()}}


def fitted_rotations(records: dict, sync: dict, inlier_deg: float = SYNC_FIT_INLIER_DEG, rounds: int = 10) -> dict:
    """{shape: A} refitted to the pairs' rigid fits (SYNC_FIT_NAME) rather than to their discrete choices:
    from the collection's rotations (synchronise_collection), rounds that keep each pair's fit where it
    lies within `inlier_deg` of what its shapes imply and synchronise the kept fits. A rigid fit through
    a descriptor map is off by some degrees on each pair, in no common direction, so the shapes' rotations
    average those errors over all of their pairs; the collection's own choices (mostly the stored pose on
    data stored upright) cannot. Shapes that no kept fit reaches get none."""
    names = sorted(sync["rotations"])
    idx = {n: i for i, n in enumerate(names)}
    A = [np.asarray(sync["rotations"][n], float) for n in names]
    fits = {p: (idx[r["source"]], idx[r["target"]], np.asarray(r["candidates"][SYNC_FIT_NAME], float))
            for p, r in records.items() if r["source"] in idx and r["target"] in idx}
    done: set = set()
    for _ in range(rounds):
        kept = [(s, t, R, 1.0) for s, t, R in fits.values() if angle_between(R, A[s] @ A[t].T) < inlier_deg]
        reached = largest_component(len(names), kept)
        if len(reached) < 2:
            break
        new = synchronise(len(names), [e for e in kept if e[0] in reached])
        H = nearest_rotation(sum(A[i].T @ new[i] for i in reached))  # the new answer in the old one's frame
        A = [new[i] @ H.T if i in reached else A[i] for i in range(len(names))]
        done = reached
    return {n: A[i] for n, i in idx.items() if i in done}


def canonical_rotations(records: dict, frames: dict, vote_deg: float = CANONICAL_VOTE_DEG,
                        starts: int = CANONICAL_STARTS, seed: int = 0) -> dict:
    """{"rotations": {shape: Q_s T_s}, "turns": {shape: 0-3}, "votes", "agreeing"}: each shape's canonical
    frame Q_s (`frames`) times one of HALF_TURN_SIGNS, so that Q_s T_s T_t Q_t^T matches the most pairs'
    choices. A canonical frame is defined up to exactly those turns (the signs of its axes), and for shapes
    of one kind (quadrupeds) the axes themselves hold from shape to shape, so one discrete choice a shape
    is left; each pair votes for the relative turn nearest its own choice. The answer holds up to one turn
    of every shape, which no pair sees. Measured on SMAL_r training pairs: docs/experiments.md s82."""
    names = sorted(frames)
    idx = {n: i for i, n in enumerate(names)}
    Q = {n: np.asarray(frames[n], float) for n in names}
    votes = []
    for r in records.values():
        s, t = r["source"], r["target"]
        if s not in idx or t not in idx:
            continue
        R = np.asarray(r["candidates"][r["choice"]], float)
        degrees = [angle_between(Q[s] @ np.diag(h) @ Q[t].T, R) for h in HALF_TURN_SIGNS]
        h = int(np.argmin(degrees))
        if degrees[h] < vote_deg:
            votes.append((idx[s], idx[t], h))
    around: list[list] = [[] for _ in names]
    for s, t, h in votes:
        around[s].append((t, h))
        around[t].append((s, h))
    rng = np.random.default_rng(seed)
    best_turns, best = np.zeros(len(names), int), -1
    for _ in range(starts):
        turns = rng.integers(0, 4, len(names))
        for _ in range(100):  # single changes to each shape's best turn given the others', until none helps
            changed = False
            for i in range(len(names)):
                count = np.bincount([turns[j] ^ h for j, h in around[i]], minlength=4)
                k = int(np.argmax(count))
                if count[k] > count[turns[i]]:
                    turns[i], changed = k, True
            if not changed:
                break
        agreeing = sum(int(turns[s] ^ turns[t] == h) for s, t, h in votes)
        if agreeing > best:
            best_turns, best = turns.copy(), agreeing
    return {"rotations": {n: Q[n] @ np.diag(HALF_TURN_SIGNS[best_turns[i]]) for n, i in idx.items()},
            "turns": {n: int(best_turns[i]) for n, i in idx.items()}, "votes": len(votes), "agreeing": max(best, 0)}


def fitted_pose(source: str, target: str, sync: dict, key: str = "fitted_rotations") -> np.ndarray | None:
    """A_s A_t^T from the collection's fitted rotations (`fitted_rotations`, stored as such; `key`
    `canonical_rotations` for the canonical ones), or None where either shape has none."""
    fitted = sync.get(key) or {}
    if source not in fitted or target not in fitted:
        return None
    return np.asarray(fitted[source], float) @ np.asarray(fitted[target], float).T


def largest_component(n: int, edges: list) -> set:
    """The shapes of the largest connected part of the edges' graph: one frame holds only within one."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if not edges:
        return set()
    s, t = np.array([e[0] for e in edges]), np.array([e[1] for e in edges])
    _, label = connected_components(coo_matrix((np.ones(len(edges)), (s, t)), shape=(n, n)), directed=False)
    touched = np.unique(np.r_[s, t])
    best = np.bincount(label[touched]).argmax()
    return {int(i) for i in touched if label[i] == best}


def closest(candidates: dict, R: np.ndarray) -> str:
    """The name of the candidate rotation closest to R."""
    return min(candidates, key=lambda k: angle_between(candidates[k], R))


def sync_override(source: str, target: str, candidates: dict, choice: str, sync: dict,
                  far_deg: float = SYNC_FAR_DEG, min_agreement: float = SYNC_MIN_AGREEMENT,
                  trust: str = DEFAULT_SYNC_TRUST, min_support: float = SYNC_MIN_SUPPORT) -> dict | None:
    """What the collection (synchronise_collection) says of one pair's pose: its candidate closest to
    A_s A_t^T, how far that is from the pair's own choice, the shapes' agreement (the lower) and
    support (the lower), and whether it replaces the choice (`trust`: both shapes must agree, or one
    and the other's candidates support it); None where a shape is not in the collection."""
    rot, share = sync["rotations"], sync["agreement"]
    held = sync.get("support") or share  # a collection stored without it: the shapes' agreement
    if source not in rot or target not in rot:
        return None
    check_trust(trust)
    pick = closest(candidates, np.asarray(rot[source]) @ np.asarray(rot[target]).T)
    between = angle_between(candidates[choice], candidates[pick])
    agreement = min(share[source], share[target])
    support = min(held[source], held[target])
    trusted = agreement >= min_agreement or (
        trust == "support" and max(share[source], share[target]) >= min_agreement and support >= min_support)
    return {"rule_choice": choice, "collection_choice": pick, "degrees_between": between, "agreement": agreement,
            "support": support, "trust": trust, "applied": bool(between > far_deg and trusted)}


def graph_pairs(pairs: list) -> list:
    """The pairs the collection is synchronised over: all of the split's, or a seeded sample of them."""
    if len(pairs) <= SYNC_MAX_PAIRS:
        return list(pairs)
    keep = np.random.default_rng(0).choice(len(pairs), SYNC_MAX_PAIRS, replace=False)
    return [pairs[i] for i in sorted(keep)]


def pair_record(entry: dict, root, pair, prior: str, contest: str) -> dict:
    """One pair of the graph as synchronise_collection reads it (`auto`'s hypotheses, no ground truth), or
    {"error": ...} for a pair that cannot be aligned (it then stays out of the graph)."""
    from . import datasets as ds

    try:
        s1, s2 = ds.load_shape(entry, root, pair.shape1), ds.load_shape(entry, root, pair.shape2)
        return hypotheses_record(pair, s1, s2, prior, contest)
    except Exception as exc:  # a bad mesh fails its own pairs later, with the error; here it is left out
        return {"pair": pair.id, "error": f"{type(exc).__name__}: {exc}"}


def record_frames(records) -> dict:
    """{shape: its canonical frame} from graph-pair records (hypotheses_record) that carry them."""
    return {name: Q for rec in records for name, Q in rec["frames"].items()}


def hypotheses_record(pair, shape1, shape2, prior: str, contest: str) -> dict:
    """`auto`'s hypotheses and choice for the loaded shapes of `pair` (target, source), and both shapes'
    canonical frames: a graph pair's record."""
    from .align import auto_hypotheses, canonical_frame

    info = auto_hypotheses(shape1, shape2, prior, contest)
    return {"pair": pair.id, "source": pair.shape2, "target": pair.shape1, "choice": info["align_choice"],
            "candidates": {name: c["rotation"] for name, c in info["align_candidates"].items()},
            "frames": {pair.shape2: canonical_frame(shape2.verts_unit).tolist(),
                       pair.shape1: canonical_frame(shape1.verts_unit).tolist()}}


# The half-turn vote: a run's contests between a pose and its half-turn, settled over the collection. A
# turned map (left-right and front-back swapped) of a human is direct and near-isometric, and one pair's
# orientation scores often tie on it; but whether a pair's pose is turned is set by its two shapes (the
# collection's rotation of each one either holds or is turned about its long axis), so each pair's vote
# tells on both of its shapes and the shapes' signs can be read from all of a run's votes at once. A
# run's own step under `contest_pick=vote` (eval.runner.settle_votes), and a read-off over any finished
# `pose_contest=turns` run's contest records (bench/pose_gap.py): docs/experiments.md s78.
TURN_SIDE_DEG = 90.0  # a contested hypothesis this close to the pose the collection gives the pair is on its side
# `contest_pick=vote`'s rule, in its runs' key
VOTE_RULE = (f"each contest with a half-turn about the target's long axis votes for the side (within {TURN_SIDE_DEG:g} "
             "degrees of the collection's pose, or beyond) of its best orientation score; one sign a shape agreeing "
             "with the most votes (200 seeded starts, single flips); each voting pair keeps the side its shapes' "
             "signs give, at the pose its alignment chose before the contest where that lies on the side, else at "
             "that side's best-oriented hypothesis")


def collection_degrees(info: dict) -> dict[str, float] | None:
    """Each contested hypothesis's degrees from the pose the collection gives the pair (the candidate
    `align_sync` names), as stored or from the row's candidates; None where the row holds neither."""
    if info.get("align_contest_collection_deg"):
        return info["align_contest_collection_deg"]
    cands, sync, contest = info.get("align_candidates"), info.get("align_sync"), info.get("align_contest")
    if not (cands and sync and contest) or sync.get("collection_choice") not in cands:
        return None
    col = cands[sync["collection_choice"]]["rotation"]
    return {h: angle_between(cands[h]["rotation"], col) for h in contest}


def turn_vote(info: dict) -> tuple[str, str, int] | None:
    """(the hypothesis of highest orientation score on the collection's side, the one on the side of its
    half-turn, +1 where the first scores higher and -1 where the second does), or None where the contest
    holds no half-turn about the target's long axis (`pose_contest=turns`), has no record of the
    collection, one side holds no hypothesis or the two scores tie."""
    degrees, diagnostics = collection_degrees(info), info.get("align_contest_diagnostics")
    if not degrees or not diagnostics or not any(h.endswith("-turn0") for h in degrees):
        return None
    score = {h: diagnostics[h]["orientation"] for h in degrees if h in diagnostics}
    near = [h for h in score if degrees[h] < TURN_SIDE_DEG]
    far = [h for h in score if degrees[h] >= TURN_SIDE_DEG]
    if not near or not far:
        return None
    best_near, best_far = max(near, key=score.get), max(far, key=score.get)
    if score[best_near] == score[best_far]:
        return None
    return best_near, best_far, 1 if score[best_near] > score[best_far] else -1


def vote_turns(votes: dict[tuple[str, str], int], starts: int = 200, seed: int = 0) -> dict[str, int]:
    """One sign a shape such that pair (a, b) keeps the collection's side where x_a x_b = +1, chosen to
    agree with as many of the pairs' votes (+1 or -1) as it can: the best of seeded random starts, each
    improved by flipping one shape while that helps. Every vote counts once, whatever its margin (one
    wrong pair with a large margin must not outvote a shape's other pairs). The signs are defined up to
    one flip of each connected part of the pairs' graph, which no pair sees."""
    if not votes:
        return {}
    names = sorted({s for pair in votes for s in pair})
    idx = {s: i for i, s in enumerate(names)}
    W = np.zeros((len(names), len(names)))
    for (a, b), v in votes.items():
        W[idx[a], idx[b]] += v
        W[idx[b], idx[a]] += v
    rng = np.random.default_rng(seed)
    best, best_value = None, -np.inf
    for _ in range(starts):
        x = rng.choice([-1.0, 1.0], len(names))
        gain = -2.0 * x * (W @ x)  # what flipping each shape would add to x W x / 2
        while gain.max() > 1e-9:
            k = int(gain.argmax())
            x[k] = -x[k]
            gain = -2.0 * x * (W @ x)
        value = x @ W @ x
        if value > best_value + 1e-9:
            best, best_value = x.copy(), value
    return {s: int(best[i]) for s, i in idx.items()}


def side_pick(info: dict, near_side: bool, best_oriented: str) -> str:
    """The hypothesis a voting pair keeps on the side the vote gave it: the pose its alignment chose
    before the contest (`align_contest`'s first) where that lies on the side, else the side's
    best-oriented one. The orientation score is trusted with the side only: between two hypotheses on
    one side (tens of degrees apart) it is near a tie, and on training pairs the alignment's own choice
    was the better guide there (docs/experiments.md s80)."""
    first, degrees = info["align_contest"][0], collection_degrees(info)
    return first if first in degrees and (degrees[first] < TURN_SIDE_DEG) == near_side else best_oriented


def turn_settlement(infos: dict[str, dict]) -> dict:
    """The half-turn vote over a run's contested rows (`infos`: pair id "<a>__<b>" -> the row's info):
    each voting pair's vote (`turn_vote`), the shapes' signs (`vote_turns`) and the hypothesis each
    voting pair keeps; contests without a vote are left to the run's own pick."""
    cast = {pid: turn_vote(info) for pid, info in infos.items()}
    cast = {pid: v for pid, v in cast.items() if v}
    signs = vote_turns({tuple(pid.split("__")): v[2] for pid, v in cast.items()})
    kept = {}
    for pid, (near, far, _) in cast.items():
        a, b = pid.split("__")
        near_side = signs[a] * signs[b] > 0
        kept[pid] = side_pick(infos[pid], near_side, near if near_side else far)
    return {"votes": {pid: v[2] for pid, v in cast.items()}, "signs": signs, "kept": kept}


def voted_picks(infos: dict[str, dict]) -> dict[str, str]:
    """{pair id: the hypothesis the half-turn vote keeps} for every contest that casts a vote."""
    return turn_settlement(infos)["kept"]
