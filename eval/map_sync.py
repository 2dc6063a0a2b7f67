"""Map synchronisation over a run's pairs (`map_sync`): each pair's map weighed against its compositions
through the run's other shapes, the least distorted one kept.

A pairwise matcher fails on some pairs (a fit that lands in a wrong solution, a start wrong on part of
the body) while the same two shapes are matched well through a third one: on a run that holds every
pair among its shapes, the pair (target t, source s) can also be matched s -> h -> t through every other
shape h. The candidates are the pair's own map and those compositions; a map the run stores the other
way round is inverted (each vertex takes the vertex whose image lies nearest to it). The candidate with
the lowest geodesic distortion (eval.diagnostics, the same check every row stores) is kept, and a kept
composition, which carries the errors of both of its maps, is refined by the `zoomout` matcher's
ZoomOut (as SNK's output is). No ground truth is involved. Compositions are built from the pairs' own maps, never from kept compositions, so the
answer does not depend on the order in which pairs are settled; it does depend on which pairs the run
holds, and a row records how many shapes its candidates came from. Measured in docs/experiments.md
(section 89).

`map_sync=pose` first sets aside candidates whose rigid fit disagrees with the collection's pose: one
rotation a shape, synchronised from the rigid fits of every map the run holds (outliers dropped, as
eval.pose_sync does for pose choices), so that the pair's relative rotation A_s A_t^T says how the
source lies on the target. A candidate more than POSE_TOL_DEG farther from it than the closest
candidate is not considered; the distortion chooses among the rest. It catches the wrong solutions
whose distortion is that of right maps (a fit that lands rotated on part of the body), which the
distortion alone keeps (section 90).

`map_sync=start-pose` filters the same way against the pose the pairs started from instead: the one
rotation a shape that the run's pose synchronisation offered them (`pose_sync.json`). Where a shape's
fits fail from a right start and its wrong maps agree with each other, the collection read from the maps
follows them, and `pose` then sets aside the compositions that would mend its pairs; the starting pose
does not move with the fits (section 95).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .align import nearest_rotation, rigid_rotation
from .diagnostics import geodesic_distortion
from .pose_sync import SYNC_KEEP_DEG, angle_between, synchronise

MAP_SYNC_MODES = ("off", "distortion", "pose", "start-pose")
DEFAULT_MAP_SYNC = "off"
REFINE = {"k_init": 30, "k_final": 128, "samples": 2000}  # the `zoomout` matcher's ZoomOut (baselines.matchers)
MAP_SYNC_RULE = ("each pair's own map against its compositions through every other shape whose two maps the run "
                 "holds (a map stored the other way round inverted by nearest image); the lowest geodesic "
                 "distortion is kept, the own map on a tie; a kept composition is refined by ZoomOut "
                 f"{REFINE['k_init']} -> {REFINE['k_final']} on {REFINE['samples']} samples a shape")
POSE_TOL_DEG = 60.0  # `pose`: a candidate up to this much farther from the collection's pose than the closest one stays in


def pose_filter_rule(reference: str) -> str:
    """The rule of a mode that filters the candidates of `distortion` by their distance to `reference`."""
    return (f"the candidates of `distortion` whose rigid fit lies within {POSE_TOL_DEG:g} degrees of the closest one's "
            f"distance to {reference}; among them " + MAP_SYNC_RULE)


POSE_RULE = pose_filter_rule("the collection's pose (one rotation a shape synchronised from the rigid fits of the run's "
                             f"maps, fits over {SYNC_KEEP_DEG:g} degrees from it dropped, 10 rounds)")
START_POSE_RULE = pose_filter_rule("the pose the pairs started from (the pairwise run's pose synchronisation, "
                                   "pose_sync.json)")
MAP_SYNC_RULES = {"distortion": MAP_SYNC_RULE, "pose": POSE_RULE, "start-pose": START_POSE_RULE}
POSE_FILTERS = ("pose", "start-pose")  # the modes that set candidates aside by a collection's pose
OWN = "own"  # the name of the pair's own map among the candidates


def check_map_sync(mode: str) -> str:
    """`mode` if it is one of MAP_SYNC_MODES, else a ValueError naming the option."""
    if mode not in MAP_SYNC_MODES:
        raise ValueError(f"unknown map_sync {mode!r}; choose from {', '.join(MAP_SYNC_MODES)}")
    return mode


def inverse_map(m_ba: np.ndarray, verts_a: np.ndarray) -> np.ndarray:
    """a -> b from b -> a (`m_ba`: for each vertex of b, its image in a): for each vertex of a, the vertex
    of b whose image lies nearest to it (on a's vertices, in the frame they are given in)."""
    return cKDTree(verts_a[m_ba]).query(verts_a)[1].astype(np.int64)


def leg(maps: dict, verts: dict, a: str, b: str) -> np.ndarray | None:
    """The map a -> b (for each vertex of a, its image in b) from `maps` {(a, b): index array}, stored
    or inverted from b -> a; None where the run holds neither. Callers composing many pairs pass
    `both_ways(maps, verts)`, so that each leg is inverted once."""
    if (a, b) in maps:
        return maps[(a, b)]
    if (b, a) not in maps:
        return None
    return inverse_map(maps[(b, a)], verts[a])


def both_ways(maps: dict, verts: dict) -> dict:
    """`maps` with each leg the run holds one way only also inverted (leg): every leg a pair's candidates
    can use, computed once for all of the step's pairs."""
    return {**maps, **{(b, a): inverse_map(m, verts[b]) for (a, b), m in maps.items() if (b, a) not in maps}}


def stored_legs(own, load_shape) -> tuple[dict, dict, dict, dict]:
    """(rows, arrays, maps, shapes) of the pairwise run plan `own` (eval.plan.pairwise_plan): its finished
    rows and their arrays by pair, every stored map as {(source, target): index array}, and the run's
    shapes loaded by `load_shape(name)`. What the step composes, and what bench/map_sync.py reads back."""
    from . import store

    rows = {r["pair_id"]: r for r in store.read_run(own.rdir, own.spec).ok}
    arrays = {pid: store.load_arrays(own.rdir, pid) for pid in rows}
    maps = {(r["shape2"], r["shape1"]): np.asarray(arrays[pid]["p2p_21"], dtype=np.int64) for pid, r in rows.items()}
    shapes = {n: load_shape(n) for n in sorted({s for key in maps for s in key})}
    return rows, arrays, maps, shapes


def candidates(maps: dict, verts: dict, source: str, target: str) -> dict:
    """{OWN: the pair's own map, h: the composition source -> h -> target for every other shape h with
    both legs}: index arrays over the source's vertices into the target."""
    out = {OWN: maps[(source, target)]}
    for h in sorted({s for key in maps for s in key} - {source, target}):
        first, second = leg(maps, verts, source, h), leg(maps, verts, h, target)
        if first is not None and second is not None:
            out[h] = second[first]
    return out


def map_fit(p2p_21: np.ndarray, verts2: np.ndarray, verts1: np.ndarray) -> np.ndarray:
    """The rigid fit of a map of shape 2 onto shape 1: R with verts2 @ R ~ verts1[p2p_21] (centred)."""
    return rigid_rotation(verts2, verts1[p2p_21])


def map_fits(maps: dict, verts: dict) -> dict:
    """{(s, t): the rigid fit of the stored map s -> t} (map_fit), what the collection's pose is read from."""
    return {key: map_fit(m, verts[key[0]], verts[key[1]]) for key, m in maps.items()}


def collection_rotations(fits: dict, keep_deg: float = SYNC_KEEP_DEG, rounds: int = 10) -> dict:
    """{shape: A} with A_s A_t^T ~ the rigid fit of the stored map s -> t (`fits`, map_fits): spectral
    synchronisation of every map's fit (eval.pose_sync.synchronise), refitted on the maps whose fit lies
    within `keep_deg` of what the shapes imply until that set settles. Defined up to one rotation of all
    shapes, which a relative rotation does not see."""
    names = sorted({n for key in fits for n in key})
    idx = {n: i for i, n in enumerate(names)}
    weight = dict.fromkeys(fits, 1.0)
    for _ in range(rounds):
        A = synchronise(len(names), [(idx[s], idx[t], R, weight[(s, t)]) for (s, t), R in fits.items()])
        new = {(s, t): float(angle_between(R, A[idx[s]] @ A[idx[t]].T) < keep_deg) for (s, t), R in fits.items()}
        if new == weight or not any(new.values()):
            break
        weight = new
    return {n: A[i] for n, i in idx.items()}


def collection_agreement(fits: dict, rotations: dict, within: float = SYNC_KEEP_DEG) -> dict:
    """{shape: the share of its stored maps whose rigid fit lies within `within` degrees of what the
    collection's `rotations` imply}. No ground truth: a shape under half is one whose maps the
    collection's pose mostly overrules, where the pose filter is least to be trusted (docs/experiments.md
    s91)."""
    agree: dict = {}
    for (s, t), R in fits.items():
        ok = float(angle_between(R, rotations[s] @ rotations[t].T) < within)
        for n in (s, t):
            agree.setdefault(n, []).append(ok)
    return {n: float(np.mean(v)) for n, v in sorted(agree.items())}


def pose_sync_degrees(rotations: dict, sync_rotations: dict, within: float = SYNC_KEEP_DEG, rounds: int = 5) -> dict:
    """{shape: degrees between the collection's pose read from the maps (`rotations`) and the one the
    pose synchronisation read from the descriptor fits before any pair ran (`sync_rotations`, e.g.
    pose_sync.json's), once the one rotation of all shapes between the two answers is taken out (fitted
    on the shapes within `within` of each other)}. No ground truth: a shape far apart is one on which
    one of the two answers is wrong, either one (docs/experiments.md s93)."""
    names = sorted(set(rotations) & set(sync_rotations))
    A = {n: np.asarray(rotations[n], float) for n in names}
    S = {n: np.asarray(sync_rotations[n], float) for n in names}
    G = nearest_rotation(sum(S[n].T @ A[n] for n in names))  # A_n ~ S_n G on the shapes that agree
    for _ in range(rounds):
        near = [n for n in names if angle_between(S[n] @ G, A[n]) < within]
        if not near:
            break
        G = nearest_rotation(sum(S[n].T @ A[n] for n in near))
    return {n: angle_between(S[n] @ G, A[n]) for n in names}


def sync_rotations(sync: dict) -> dict:
    """The one rotation a shape a stored pose synchronisation (pose_sync.json) offered the pairs: the
    ZoomOut maps' (`pose_sync_pose=zoomout`), else the fitted, else the canonical, else the synchronised
    choices' rotations."""
    for key in ("map_rotations", "fitted_rotations", "canonical_rotations", "rotations"):
        if sync.get(key):
            return sync[key]
    return {}


def pose_degrees(cands: dict, verts2: np.ndarray, verts1: np.ndarray, R_21: np.ndarray) -> dict:
    """{name: degrees between the candidate's rigid fit and R_21}, the collection's pose of shape 2 on 1."""
    return {name: angle_between(map_fit(m, verts2, verts1), R_21) for name, m in cands.items()}


def choose(cands: dict, shape1, shape2, degrees: dict | None = None) -> tuple[str, dict]:
    """(the kept candidate, {name: geodesic distortion}) for candidate maps of shape 2 onto shape 1 (the
    `eval.shapes.Shape`s of the pair): the lowest distortion, the own map on a tie; with `degrees`
    (pose_degrees), among the candidates within POSE_TOL_DEG of the closest one only."""
    scores = {name: geodesic_distortion(m, shape1.verts, shape1.faces, shape1.area, shape2.verts, shape2.faces,
                                        shape2.area) for name, m in cands.items()}
    allowed = list(scores)
    if degrees is not None:
        closest = min(degrees.values())
        allowed = [n for n in scores if degrees[n] <= closest + POSE_TOL_DEG]
    return min(allowed, key=scores.get), scores  # the first of equals: the own map (candidates lists it first)


def refined(p2p_21: np.ndarray, shape1, shape2) -> np.ndarray:
    """A map of shape 2 onto shape 1 after the `zoomout` matcher's ZoomOut (REFINE)."""
    from baselines.fmaps import p2p_to_fm, zoomout, zoomout_samples

    k0, k = REFINE["k_init"], REFINE["k_final"]
    _, evecs1, _ = shape1.spectral(k)
    _, evecs2, mass2 = shape2.spectral(k)
    C12 = p2p_to_fm(p2p_21, evecs1[:, :k0], evecs2[:, :k0], mass2)
    return zoomout(C12, evecs1, evecs2, mass2, k_final=k, samples=zoomout_samples(shape1, shape2, REFINE["samples"]))[1]


def settled_row(row: dict, arrays: dict, cands: dict, shape1, shape2, errors, with_sym: bool,
                shapes: int, seconds_before: float, degrees: dict | None, rule: str) -> tuple[dict, dict]:
    """The pairwise run's row and arrays of one pair with its kept candidate (a composition after its
    refinement): its map, errors, summary and diagnostics. The own map stays as `p2p_21_own` and the
    fit's other arrays (C12, X3) as they were; `info["map_sync"]` records the choice, every candidate's
    distortion, the own map's summary and diagnostics (scored after the choice, for analysis; the
    choice never reads them) and the step's seconds for the pair, which count in its `total_s`.
    `errors` is the pair's scorer (eval.evaluate.pair_scorer), called for a kept composition only (the
    own map's errors and summary are the pairwise row's); `seconds_before` the step's time before this
    call (the candidates' maps); `degrees` the candidates' distances to the collection's pose under
    a pose filter (recorded as `pose_degrees`; None under `distortion`); `rule` the step's rule
    (MAP_SYNC_RULES), recorded."""
    import time

    from .diagnostics import orientation_score
    from .metrics import FIGURES, pair_summary

    t0 = time.perf_counter()
    kept, scores = choose(cands, shape1, shape2, degrees)
    own_total = row.get("timings", {}).get("total_s", 0.0)
    own_summary = {k: row[k] for k in FIGURES if k in row}
    final, distortion, summary = cands[OWN], scores[OWN], own_summary
    new_arrays = {**{k: v for k, v in arrays.items() if k != "p2p_21"}, "p2p_21_own": np.asarray(cands[OWN], dtype=np.int64)}
    if kept != OWN:
        final = refined(cands[kept], shape1, shape2)
        distortion = geodesic_distortion(final, shape1.verts, shape1.faces, shape1.area, shape2.verts, shape2.faces,
                                         shape2.area)
        err = errors(final)
        err_sym = errors(final, sym=True) if with_sym else None
        summary = pair_summary(err, err_sym)
        new_arrays["errors"] = err.astype(np.float32)
        if err_sym is not None:
            new_arrays["errors_sym"] = err_sym.astype(np.float32)
    new_arrays["p2p_21"] = np.asarray(final, dtype=np.int64)
    orientation = orientation_score(final, shape1.verts, shape1.faces, shape2.verts, shape2.faces)
    seconds = seconds_before + time.perf_counter() - t0
    record = {"rule": rule, "kept": kept, "distortion": scores,
              "shapes": shapes, "candidates": len(cands), "own": own_summary, "own_diagnostics": row.get("diagnostics"),
              "own_total_s": own_total, "seconds": seconds, **({} if degrees is None else {"pose_degrees": degrees})}
    timings = {**row.get("timings", {}), "map_sync_s": seconds, "total_s": own_total + seconds}
    new_row = {**row, **summary, "timings": timings, "info": {**row.get("info", {}), "map_sync": record},
               "diagnostics": {"orientation": orientation, "distortion": distortion, "seconds": seconds}}
    return new_row, new_arrays
