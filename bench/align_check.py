"""How far each ground-truth-free pose hypothesis of `align=auto` lands from the oracle rotation, and
which one the rule picks, on training pairs.

    SNK_BENCH_DATA=/path/to/data python bench/align_check.py --dataset faust --pairs 40 [--rotate] [--out FILE.jsonl]

Per pair of a spread sample of the training split: the angle in degrees between the oracle rotation
(Procrustes on the ground truth) and every hypothesis (`none` = the data's own pose, `fit`,
`fit-trimmed`, `fit-raw` = the trimmed fit on the raw wks map, `fit-turn0..2`), then the hypothesis
the rule chooses with the upright prior and without it, and whether the wks map was mirror-corrected.
`--rotate` turns both shapes of every pair by random rotations first (regime ii: arbitrary poses;
only the no-prior rule applies there). The summary gives each column's mean angle and the number of
pairs more than 30 degrees off.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def residual_stats(x2: np.ndarray, x1_mapped: np.ndarray, R: np.ndarray) -> dict:
    """Several ways to score a rotation through a map, for choosing the rule: rms, trimmed rms (best
    half), median, inlier fractions."""
    res = np.linalg.norm((x2 - x2.mean(0)) @ R - (x1_mapped - x1_mapped.mean(0)), axis=1)
    srt = np.sort(res)
    return {"rms": float(np.sqrt(np.mean(res**2))), "trim50": float(np.sqrt(np.mean(srt[:len(srt) // 2] ** 2))),
            "median": float(np.median(res)), **{f"in{r}": float((res < r).mean()) for r in (0.03, 0.06, 0.12)}}


def main() -> None:
    from eval import datasets as ds
    from eval.align import (oracle_rotation, pose_hypotheses, random_rotation, rigid_rotation, rms_residual, rotated,
                            rotation_angle)
    from eval.matchers import resolve_config, run_matcher
    from protocols import get_protocol

    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", default="faust")
    ap.add_argument("--pairs", type=int, default=40)
    ap.add_argument("--split", default="train")
    ap.add_argument("--rotate", action="store_true", help="turn both shapes by random rotations (seeded per pair)")
    ap.add_argument("--out", default=None, help="append one JSON line per pair here")
    args = ap.parse_args()
    entry, root = get_protocol(args.dataset), ds.data_root()
    pairs = ds.spread_sample(ds.all_pairs(entry, root, args.split)[0], args.pairs)
    rows = []
    for i, p in enumerate(pairs):
        s1, s2 = ds.load_shape(entry, root, p.shape1), ds.load_shape(entry, root, p.shape2)
        if args.rotate:
            rng = np.random.default_rng(1000 + i)
            s1, s2 = rotated(s1, random_rotation(rng)), rotated(s2, random_rotation(rng))
        truth = ds.pair_truth(entry, root, p)
        x1, x2 = s1.verts_unit, s2.verts_unit
        R_oracle = oracle_rotation(x1, x2, truth)
        t0 = time.perf_counter()
        wks = run_matcher("wks", s1, s2, resolve_config("wks"))
        short = wks["arrays"]["p2p_21_refined"]
        seconds_short = time.perf_counter() - t0
        full = run_matcher("zoomout", s1, s2, resolve_config("zoomout"))["p2p_21"]
        cands = pose_hypotheses(x1, x2, short, wks["p2p_21"])
        cands["fit-zoomout"] = rigid_rotation(x2, x1[full])
        off = {name: rotation_angle(R.T @ R_oracle) for name, R in cands.items()}
        ratio = {m: rms_residual(x2, x1[q], cands["fit" if m == "short" else "fit-zoomout"])
                 / rms_residual(x2, x1[q], np.eye(3)) for m, q in (("short", short), ("zoomout", full))}
        crit = {m: {name: residual_stats(x2, x1[q], R) for name, R in cands.items()}
                for m, q in (("short", short), ("zoomout", full))}
        between = {f"{a}|{b}": rotation_angle(cands[a].T @ cands[b])
                   for a, b in (("none", "fit"), ("fit", "fit-trimmed"), ("fit", "fit-raw"), ("fit", "fit-zoomout"),
                                ("fit-trimmed", "fit-raw"))}
        row = {"pair": p.id, "off": off, "rms_ratio": ratio, "criteria": crit, "between": between, "mirror_corrected": wks["info"].get("mirror_corrected"),
               "orientation": wks["info"].get("orientation"), "seconds_short": seconds_short}
        rows.append(row)
        if args.out:
            with open(args.out, "a") as fh:
                fh.write(json.dumps({"dataset": entry["name"], "rotate": args.rotate, **row}) + "\n")
        print(f"{p.id:<34} " + " ".join(f"{k} {v:5.1f}" for k, v in off.items() if "turn" not in k)
              + " turns " + "/".join(f"{v:.0f}" for k, v in off.items() if "turn" in k)
              + f" | rms fit/none short {ratio['short']:.2f} zoomout {ratio['zoomout']:.2f}"
              + f" | mirror-corrected {row['mirror_corrected']} ({row['orientation']:.2f}), {seconds_short:.1f} s", flush=True)
    names = list(rows[0]["off"])
    print(f"\n{entry['name']} {args.split}, {len(rows)} pairs{' under random rotations' if args.rotate else ''}: "
          "degrees from the oracle rotation, mean (pairs over 30)")
    for name in names:
        vals = np.asarray([r["off"][name] for r in rows])
        print(f"  {name:<16} {vals.mean():6.1f} ({int((vals > 30).sum())})")
    print(f"  mirror-corrected wks maps: {sum(bool(r['mirror_corrected']) for r in rows)} of {len(rows)}; "
          f"seconds per pair for wks and its check: {np.mean([r['seconds_short'] for r in rows]):.1f}")


if __name__ == "__main__":
    main()
