"""Does SNK's own loss tell a good starting pose from a bad one, and would another ground-truth-free
criterion do better? For training pairs, SNK is fitted from each pose hypothesis of a contest; per fit
it prints the hypothesis's angle to the oracle rotation, the error, SNK's best loss, the rigid score of
`align=auto` and the two map diagnostics.

    SNK_BENCH_DATA=DATA OMP_NUM_THREADS=1 python bench/pose_contest.py scape:mesh004__mesh040 faust:tr_reg_002__tr_reg_008 [--out FILE.jsonl]
    SNK_BENCH_DATA=DATA OMP_NUM_THREADS=1 python bench/pose_contest.py --dataset faust --pairs 60 --out FILE.jsonl

Named pairs are fitted from `--hypotheses` (default the stored pose `none` and the rigid fit `fit`).
With `--dataset D --pairs N`, a spread sample of N training pairs is aligned as `snk`'s defaults do
and only the pairs the default rule sends to a contest are fitted, from the hypotheses of that
contest: how often the default contest errs on the data it runs on. `--out` keeps one JSON line per
fit and is read back, so a stopped run resumes. Each fit takes the time of one `snk` pair.

Each fit also records its `agreement`: how far SNK's map lands from the descriptor map that
`align=auto` scores its hypotheses through (the mirror-checked `wks` map after ZoomOut, intrinsic and
so blind to the pose), as the mean and the median distance between the two images of each source
vertex on the target (unit area), and that descriptor map's error. With `--maps DIR` each fit's point
map is kept there, so that a later criterion can be read off the same fits.

The last lines say, per criterion (each `contest_pick`: orientation, distortion, objective = lowest
loss; the lowest rigid score; the closest agreement), on how many contests it picked the fit of lower
error and the mean error of its picks, beside the better fit of each pair, over all pairs and per
dataset; the three `contest_pick` rules are applied by the harness's own `eval.align.contest_winner`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def contested_pairs(dataset: str, n: int) -> list[tuple[str, str, list[str]]]:
    """(dataset, pair id, contest) for the pairs of a spread training sample that `snk`'s default pose
    rule sends to a contest."""
    from eval import datasets as ds
    from eval.align import align_source, resolve_prior
    from eval.matchers import resolve_config
    from protocols import get_protocol

    cfg = resolve_config("snk")
    entry, root = get_protocol(dataset), ds.data_root()
    prior = resolve_prior(cfg["align_prior"], entry)
    found = []
    for p in ds.spread_sample(ds.all_pairs(entry, root, "train")[0], n):
        s1, s2 = ds.load_shape(entry, root, p.shape1), ds.load_shape(entry, root, p.shape2)
        _, _, info = align_source("auto", s1, s2, ds.pair_truth(entry, root, p), prior, cfg["pose_contest"])
        if len(info.get("align_contest") or []) >= 2:
            found.append((dataset, p.id, list(info["align_contest"])))
    print(f"{dataset}: {len(found)} of {n} training pairs go to a pose contest", flush=True)
    return found


def descriptor_map(s1, s2) -> np.ndarray:
    """p2p_21 of the mirror-checked `wks` map after ZoomOut, as `align=auto` computes it."""
    from eval.align import ALIGN_WKS
    from eval.matchers import resolve_config, run_matcher

    out = run_matcher("wks", s1, s2, resolve_config("wks", ALIGN_WKS))
    return out.get("arrays", {}).get("p2p_21_refined", out["p2p_21"])


def agreement(p2p_a: np.ndarray, p2p_b: np.ndarray, verts1: np.ndarray) -> dict:
    """Mean and median distance on the target (unit-area vertices) between two maps' images."""
    d = np.linalg.norm(verts1[p2p_a] - verts1[p2p_b], axis=1)
    return {"mean": float(d.mean()), "median": float(np.median(d))}


def fit_hypothesis(dataset: str, pid: str, hyp: str, maps: Path | None = None) -> dict:
    """SNK fitted from one pose hypothesis of `align=auto`: the fit's record."""
    from eval import datasets as ds
    from eval.align import align_source, resolve_prior, rigid_rotation, rotated, rotation_angle
    from eval.diagnostics import map_diagnostics
    from eval.matchers import resolve_config
    from eval.evaluate import pair_scorer
    from protocols import get_protocol
    from snk.matcher import fit_copies, output_map

    cfg = resolve_config("snk")
    entry, root = get_protocol(dataset), ds.data_root()
    pair = {p.id: p for p in ds.all_pairs(entry, root, "train")[0]}[pid]
    s1, s2 = ds.load_shape(entry, root, pair.shape1), ds.load_shape(entry, root, pair.shape2)
    gt = ds.pair_truth(entry, root, pair)
    R_oracle = rigid_rotation(s2.verts_unit[gt["idx2"]], s1.verts_unit[gt["idx1"]])
    _, _, info = align_source("auto", s1, s2, gt, resolve_prior(cfg["align_prior"], entry))
    errors = pair_scorer(entry, root, pair, s1, gt)
    cand = info["align_candidates"][hyp]
    R = np.asarray(cand["rotation"])
    s2_posed = rotated(s2, R)
    t0 = time.perf_counter()
    res = fit_copies(s1, s2_posed, cfg)
    p2p_21, _ = output_map(s1, s2_posed, res["c1"], res["c2"], res["fit"]["X3"], res["fit"]["C12"], cfg)
    diag = map_diagnostics(p2p_21, s1, s2_posed)
    p2p_desc = descriptor_map(s1, s2)
    if maps is not None:
        maps.mkdir(parents=True, exist_ok=True)
        np.save(maps / f"{dataset}__{pid}__{hyp}.npy", p2p_21)
    return {"dataset": dataset, "pair": pid, "hyp": hyp, "off": rotation_angle(R.T @ R_oracle),
            "error": float(100 * errors(p2p_21).mean()),
            "best_loss": float(res["fit"]["info"]["best_loss"]), "score": float(cand["score"]),
            "distortion": diag["distortion"], "orientation": diag["orientation"], "s": time.perf_counter() - t0,
            "agreement": agreement(p2p_21, p2p_desc, s1.verts_unit),
            "descriptor_error": float(100 * errors(p2p_desc).mean())}


CRITERIA = {"rigid score": lambda f: f["score"], "agreement (mean)": lambda f: f["agreement"]["mean"],
            "agreement (median)": lambda f: f["agreement"]["median"]}  # lowest wins; besides the contest_picks


def picked_errors(contests: list[list[dict]], name: str) -> list[float] | None:
    """The error of the fit each contest keeps under `name` (a `contest_pick`, applied by the harness's own
    rule, or one of CRITERIA); None where a fit lacks what the criterion reads (recorded before it was)."""
    from eval.align import contest_winner

    picks = []
    for fits in contests:
        by_hyp = {f["hyp"]: f for f in fits}
        if name in CRITERIA:
            try:
                hyp = min(by_hyp, key=lambda h: CRITERIA[name](by_hyp[h]))
            except KeyError:
                return None
        else:
            hyp = contest_winner(name, {h: f["best_loss"] for h, f in by_hyp.items()}, by_hyp)
        picks.append(by_hyp[hyp]["error"])
    return picks


def summary(recs: list[dict]) -> None:
    """Per criterion, on how many contests it kept the better fit and the mean error of what it kept: over
    all pairs, then per dataset where there are several."""
    from eval.align import CONTEST_PICKS

    by_pair: dict[tuple, list[dict]] = {}
    for r in recs:
        by_pair.setdefault((r["dataset"], r["pair"]), []).append(r)
    contests = [fits for fits in by_pair.values() if len(fits) >= 2]
    if not contests:
        print("no pair has two fits")
        return
    names = sorted({fits[0]["dataset"] for fits in contests})
    groups = [("all", contests)] + ([(n, [f for f in contests if f[0]["dataset"] == n]) for n in names]
                                    if len(names) > 1 else [])
    for title, group in groups:
        best = [min(f["error"] for f in fits) for fits in group]
        desc = [fits[0]["descriptor_error"] for fits in group if "descriptor_error" in fits[0]]
        print(f"\n{title}: {len(group)} pairs; the better fit of each: mean error {np.mean(best):.2f}"
              + (f"; the descriptor map's mean error {np.mean(desc):.2f}" if len(desc) == len(group) else ""))
        for name in (*CONTEST_PICKS, *CRITERIA):
            picks = picked_errors(group, name)
            if picks is not None:
                agree = sum(p == b for p, b in zip(picks, best))
                print(f"  {name:<18} picked the better fit on {agree} of {len(group)} pairs, mean error {np.mean(picks):.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("named", nargs="*", metavar="DATASET:PAIR_ID", help="training pairs, ids as `snk-bench pairs --split train` names them")
    ap.add_argument("--hypotheses", default="none,fit", help="for named pairs")
    ap.add_argument("--dataset", action="append", default=[], help="with --pairs: fit the contested pairs of its sample")
    ap.add_argument("--pairs", dest="sample", type=int, default=60, help="the sample's size, with --dataset")
    ap.add_argument("--out", type=Path, default=None, help="one JSON line per fit, read back to resume")
    ap.add_argument("--maps", type=Path, default=None, help="a folder for each fit's point map (.npy)")
    args = ap.parse_args()
    todo = [(name, pid, args.hypotheses.split(",")) for name, _, pid in (p.partition(":") for p in args.named)]
    for dataset in args.dataset:
        todo += contested_pairs(dataset, args.sample)
    recs = [json.loads(line) for line in args.out.read_text().splitlines()] if args.out and args.out.is_file() else []
    done = {(r["dataset"], r["pair"], r["hyp"]) for r in recs}
    wanted = {(d, pid, h) for d, pid, hyps in todo for h in hyps}
    for dataset, pid, hyps in todo:
        for hyp in hyps:
            if (dataset, pid, hyp) in done:
                continue
            rec = fit_hypothesis(dataset, pid, hyp, args.maps)
            recs.append(rec)
            print(f"{pid} {hyp:>10}: {rec['off']:6.1f} deg off, error {rec['error']:6.2f}, best loss {rec['best_loss']:7.2f}, "
                  f"score {rec['score']:.3f}, distortion {rec['distortion']:.3f}, orientation {rec['orientation']:.2f}, "
                  f"agreement {rec['agreement']['mean']:.3f}",
                  flush=True)
            if args.out:
                with args.out.open("a") as fh:
                    fh.write(json.dumps(rec) + "\n")
    summary([r for r in recs if (r["dataset"], r["pair"], r["hyp"]) in wanted])


if __name__ == "__main__":
    main()
