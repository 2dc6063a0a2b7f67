"""How well the ground-truth-free diagnostics tell good, mirrored and turned maps apart, on training pairs.

    SNK_BENCH_DATA=/path/to/data python bench/diagnostics_check.py --dataset scape --pairs 12 [--out FILE.jsonl]

Per pair of a spread sample of the training split (FAUST_r and SCAPE_r have the left-right truth
`.sym.vts`), four maps:
  - `zoomout`: the harness's ZoomOut from the (mirror-checked) wks map, as it is;
  - `mirrored`: that map composed with the target's true left-right symmetry (from `.sym.vts`);
  - `turned`: the source aligned by the oracle rotation, then turned by 180 degrees about the
    target's longest principal axis, matched by nearest neighbour in space and refined by ZoomOut:
    the left-right and front-back swapped map that a turned start gives;
  - `wks`: the raw wks map.
Each map is classed by the truth: `good` (error x100 <= 6), `mirrored` (the flip-aware error <= 6 and
the plain one above), `other`. The summary gives, per class, the orientation score and the geodesic
distortion, and for each diagnostic the share of good/mirrored and good/turned pairs of maps that the
best single threshold separates.
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def true_symmetry(shape, truth: dict) -> np.ndarray:
    """The target's left-right symmetry from the flipped truth, carried to every vertex by nearest neighbour."""
    from scipy.spatial import cKDTree

    S = np.arange(shape.n)
    S[truth["idx1"]] = truth["sym1"]
    have = np.zeros(shape.n, bool)
    have[truth["idx1"]] = True
    if not have.all():
        near = cKDTree(shape.verts[have]).query(shape.verts[~have])[1]
        S[~have] = S[np.flatnonzero(have)[near]]
    return S


def separation(a: list[float], b: list[float]) -> float:
    """The largest share of the values of a and b that one threshold puts on two sides."""
    a, b = np.asarray(a), np.asarray(b)
    if not len(a) or not len(b):
        return float("nan")
    best = 0.0
    for t in np.concatenate([a, b]):
        for sign in (1, -1):
            best = max(best, ((sign * a >= sign * t).sum() + (sign * b < sign * t).sum()) / (len(a) + len(b)))
    return best


def main() -> None:
    from scipy.spatial import cKDTree

    from baselines.fmaps import p2p_to_fm, zoomout
    from eval import datasets as ds
    from eval.align import half_turns, oracle_rotation
    from eval.diagnostics import map_diagnostics
    from eval.matchers import resolve_config, run_matcher
    from eval.evaluate import pair_scorer
    from protocols import get_protocol

    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", default="scape")
    ap.add_argument("--pairs", type=int, default=12)
    ap.add_argument("--out", default=None, help="append one JSON line per map here")
    args = ap.parse_args()
    entry, root = get_protocol(args.dataset), ds.data_root()
    if not entry["ground_truth"].get("sym"):
        raise SystemExit(f"{entry['name']} has no left-right truth (.sym.vts)")
    records = []
    for p in ds.spread_sample(ds.all_pairs(entry, root, "train")[0], args.pairs):
        s1, s2 = ds.load_shape(entry, root, p.shape1), ds.load_shape(entry, root, p.shape2)
        truth = ds.pair_truth(entry, root, p)
        scorer = pair_scorer(entry, root, p, s1, truth)

        def errors(p2p):
            return 100 * scorer(p2p).mean(), 100 * scorer(p2p, sym=True).mean()

        wks = run_matcher("wks", s1, s2, resolve_config("wks"))["p2p_21"]
        zo = run_matcher("zoomout", s1, s2, resolve_config("zoomout"))["p2p_21"]
        x1, x2 = s1.verts_unit, s2.verts_unit
        R = oracle_rotation(x1, x2, truth) @ half_turns(x1)["turn0"]
        nn = cKDTree(x1).query((x2 - x2.mean(0)) @ R)[1]
        _, evecs1, _ = s1.spectral(128)
        _, evecs2, mass2 = s2.spectral(128)
        turned = zoomout(p2p_to_fm(nn, evecs1[:, :30], evecs2[:, :30], mass2), evecs1, evecs2, mass2)[1]
        maps = {"zoomout": zo, "mirrored": true_symmetry(s1, truth)[zo], "turned": turned, "wks": wks}
        for kind, p2p in maps.items():
            err, err_sym = errors(p2p)
            cls = "good" if err <= 6 else "mirrored" if err_sym <= 6 else "other"
            rec = {"dataset": entry["name"], "pair": p.id, "map": kind, "class": cls, "error": err, "error_flip": err_sym,
                   **{k: v for k, v in map_diagnostics(p2p, s1, s2).items() if k != "seconds"}}
            records.append(rec)
            if args.out:
                with open(args.out, "a") as fh:
                    fh.write(json.dumps(rec) + "\n")
            print(f"{p.id:<32} {kind:<9} {cls:<9} error {err:6.2f} flip {err_sym:6.2f} "
                  f"orientation {rec['orientation']:.3f} distortion {rec['distortion']:.3f}", flush=True)
    print(f"\n{entry['name']} training, {len(records)} maps: diagnostic per class, mean [min, max]")
    groups = {"good": [r for r in records if r["class"] == "good"],
              "mirrored": [r for r in records if r["class"] == "mirrored"],
              "turned (by construction)": [r for r in records if r["map"] == "turned"]}
    for name, rs in groups.items():
        if rs:
            print(f"  {name:<26} n={len(rs):3d}  " + "  ".join(
                f"{d} {np.mean([r[d] for r in rs]):.3f} [{min(r[d] for r in rs):.3f}, {max(r[d] for r in rs):.3f}]"
                for d in ("orientation", "distortion")))
    good = groups["good"]
    for d in ("orientation", "distortion"):
        print(f"  {d}: one threshold separates good from mirrored maps "
              f"{separation([r[d] for r in good], [r[d] for r in groups['mirrored']]):.0%}, "
              f"good from turned {separation([r[d] for r in good], [r[d] for r in groups['turned (by construction)']]):.0%}")


if __name__ == "__main__":
    main()
