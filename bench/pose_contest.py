"""Does SNK's own loss tell a good starting pose from a bad one? For training pairs, SNK is fitted from
two ground-truth-free pose hypotheses of `align=auto` (the stored pose `none` and the rigid fit `fit`);
per fit it prints the hypothesis's angle to the oracle rotation, the error and SNK's best loss.

    SNK_BENCH_DATA=DATA OMP_NUM_THREADS=1 python bench/pose_contest.py scape:mesh004__mesh040 faust:tr_reg_002__tr_reg_008 [--out FILE.jsonl]

The last lines say on how many pairs the lower loss went with the lower error: what the harness's pose
contest (`pose_contest=far`, eval/evaluate.py) relies on. Each fit takes the time of one `snk` pair.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    from eval import datasets as ds
    from eval.align import align_source, rigid_rotation, rotated, rotation_angle
    from eval.matchers import resolve_config
    from eval.metrics import pair_errors
    from protocols import get_protocol
    from snk.matcher import fit_copies, output_map

    ap = argparse.ArgumentParser()
    ap.add_argument("pairs", nargs="+", metavar="DATASET:PAIR_ID", help="training pairs, ids as `snk-bench pairs --split train` names them")
    ap.add_argument("--hypotheses", default="none,fit")
    ap.add_argument("--out", default=None, help="append one JSON line per fit here")
    args = ap.parse_args()
    out = open(args.out, "a") if args.out else None
    cfg = resolve_config("snk")
    agree = 0
    for item in args.pairs:
        name, _, pid = item.partition(":")
        entry, root = get_protocol(name), ds.data_root()
        pair = {p.id: p for p in ds.all_pairs(entry, root, "train")[0]}[pid]
        s1, s2 = ds.load_shape(entry, root, pair.shape1), ds.load_shape(entry, root, pair.shape2)
        gt = ds.pair_truth(entry, root, pair)
        R_oracle = rigid_rotation(s2.verts_unit[gt["idx2"]], s1.verts_unit[gt["idx1"]])
        _, _, info = align_source("auto", s1, s2, gt, "upright")
        src, rows = s1.geodesics(ds.eval_sources(entry, root, pair.shape1))
        recs = []
        for hyp in args.hypotheses.split(","):
            R = np.asarray(info["align_candidates"][hyp]["rotation"])
            s2_posed = rotated(s2, R)
            t0 = time.perf_counter()
            res = fit_copies(s1, s2_posed, cfg)
            p2p_21, _ = output_map(s1, s2_posed, res["c1"], res["c2"], res["fit"]["X3"], res["fit"]["C12"], cfg)
            rec = {"pair": pid, "hyp": hyp, "off": rotation_angle(R.T @ R_oracle),
                   "error": float(100 * pair_errors(p2p_21, gt["idx1"], gt["idx2"], src, rows).mean()),
                   "best_loss": float(res["fit"]["info"]["best_loss"]), "s": time.perf_counter() - t0}
            recs.append(rec)
            print(f"{pid} {hyp:>5}: {rec['off']:6.1f} deg off, error {rec['error']:6.2f}, best loss {rec['best_loss']:7.2f}",
                  flush=True)
            if out:
                out.write(json.dumps(rec) + "\n")
                out.flush()
        by_loss = min(recs, key=lambda r: r["best_loss"])
        agree += by_loss["error"] == min(r["error"] for r in recs)
    print(f"lower loss went with lower error on {agree} of {len(args.pairs)} pairs")


if __name__ == "__main__":
    main()
