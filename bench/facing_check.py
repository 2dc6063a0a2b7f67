"""How far the pose that `align=auto` picks lands from the oracle rotation under the `upright` rule and
under `facing` with several turn limits, on training pairs; no SNK fit, only the alignment.

    SNK_BENCH_DATA=DATA python bench/facing_check.py --dataset faust --pairs 60 --out FILE.jsonl [--limits 120,135,150,165]

Per pair of a spread sample of the training split, FILE.jsonl gets (resumably) every hypothesis's
angle from the stored pose and from the oracle (Procrustes on the ground truth), its rms score and
its rotation; the summary re-applies `eval.align.choose_pose` to those scores. A pair sent to the pose contest is
counted by the hypothesis the rule picked (the contest, an SNK fit from each side, is not run here).
The last lines name the pairs kept in the stored pose although a fit turned over 30 degrees from it
scores lower, inside the upright margin.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def measure(dataset: str, pairs: int, out: Path) -> list[dict]:
    from eval import datasets as ds
    from eval.align import align_source, oracle_rotation, rotation_angle
    from protocols import get_protocol

    entry, root = get_protocol(dataset), ds.data_root()
    rows = [json.loads(line) for line in out.read_text().splitlines()] if out.is_file() else []
    done = {r["pair"] for r in rows}
    for p in ds.spread_sample(ds.all_pairs(entry, root, "train")[0], pairs):
        if p.id in done:
            continue
        s1, s2 = ds.load_shape(entry, root, p.shape1), ds.load_shape(entry, root, p.shape2)
        truth = ds.pair_truth(entry, root, p)
        R_oracle = oracle_rotation(s1.verts_unit, s2.verts_unit, truth)
        t0 = time.perf_counter()
        _, _, info = align_source("auto", s1, s2, truth, prior="upright")
        cands = {k: {"stored": v["degrees_from_stored"], "score": v["score"], "rotation": v["rotation"],
                     "off": rotation_angle(np.asarray(v["rotation"]).T @ R_oracle)}
                 for k, v in info["align_candidates"].items()}
        row = {"dataset": entry["name"], "pair": p.id, "cands": cands, "oracle_from_stored": rotation_angle(R_oracle),
               "seconds": time.perf_counter() - t0}
        with out.open("a") as fh:
            fh.write(json.dumps(row) + "\n")
        rows.append(row)
        print(f"{p.id:<28} oracle {row['oracle_from_stored']:5.1f} from the stored pose; "
              + " ".join(f"{k} {v['stored']:.0f}/{v['off']:.0f}" for k, v in cands.items()), flush=True)
    return rows


def summary(rows: list[dict], limits: list[float]) -> None:
    from eval.align import choose_pose

    print(f"\n{len(rows)} pairs; the oracle is at most {max(r['oracle_from_stored'] for r in rows):.0f} degrees "
          "from the stored pose. Degrees of the picked hypothesis from the oracle:")
    print(f"  {'rule':<14} {'mean':>6} {'>30':>4} {'>90':>4} {'contests':>9}")
    for limit in [None, *limits]:
        offs, contests = [], 0
        for r in rows:
            scores = {k: v["score"] for k, v in r["cands"].items()}
            angles = {k: v["stored"] for k, v in r["cands"].items()}
            if limit is None:
                choice, contest = choose_pose(scores, "upright", angles)
            else:
                choice, contest = choose_pose(scores, "facing", angles, facing_limit=limit)
            offs.append(r["cands"][choice]["off"])
            contests += bool(contest)
        offs = np.asarray(offs)
        name = "upright" if limit is None else f"facing {limit:g}"
        print(f"  {name:<14} {offs.mean():6.1f} {int((offs > 30).sum()):4d} {int((offs > 90).sum()):4d} {contests:9d}")


def close_calls(rows: list[dict], turned: float = 30.0) -> list[dict]:
    """Pairs where `facing` keeps the stored pose without a contest although a hypothesis within the facing
    limit and turned more than `turned` degrees from it scores below it (inside the upright margin): the
    pairs that a contest on any lower score would add (docs/experiments.md, section 40)."""
    from eval.align import FACING_LIMIT, choose_pose

    found = []
    for r in rows:
        c = r["cands"]
        scores = {k: v["score"] for k, v in c.items()}
        angles = {k: v["stored"] for k, v in c.items()}
        choice, contest = choose_pose(scores, "facing", angles)
        if choice != "none" or contest:
            continue
        allowed = [k for k in scores if k != "none" and angles[k] <= FACING_LIMIT]
        best = min(allowed, key=scores.get)
        if scores[best] < scores["none"] and angles[best] > turned:
            found.append({"pair": r["pair"], "best": best, "ratio": scores[best] / scores["none"],
                          "stored_off": c["none"]["off"], "best_off": c[best]["off"]})
    return found


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", default="faust")
    ap.add_argument("--pairs", type=int, default=60)
    ap.add_argument("--out", required=True, help="JSON lines, one a pair; a rerun resumes it")
    ap.add_argument("--limits", default="120,135,150,165")
    args = ap.parse_args()
    rows = measure(args.dataset, args.pairs, Path(args.out))
    summary(rows, [float(x) for x in args.limits.split(",")])
    calls = close_calls(rows)
    print(f"\nkept without a contest while a fit over 30 degrees away scores lower: {len(calls)} pairs")
    for k in calls:
        print(f"  {k['pair']:<28} {k['best']} scores {k['ratio']:.2f} x the stored pose; degrees off the oracle: "
              f"stored {k['stored_off']:.0f}, {k['best']} {k['best_off']:.0f}")


if __name__ == "__main__":
    main()
