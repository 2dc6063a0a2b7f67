"""Cumulative geodesic error curves from stored rows: one figure per dataset, every run on it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eval.metrics import PRINCETON_T

from .tables import ablation_bases, run_dataset_label, run_label, summarised_runs


def stored_curves(out: Path, pairs_of: str | None = None,
                  leaderboard_only: bool = False) -> dict[str, list[tuple[str, dict]]]:
    """dataset label -> [(run label, its summary)] for every run with finished pairs (tables.summarised_runs).

    `pairs_of` (a run label) keeps only the pairs that run has finished, as `report --pairs-of` does,
    and leaves out runs that lack some of them: every curve is then over the same pairs.
    `leaderboard_only`: the runs the leaderboard shows, the largest of each label and no registered
    ablation (those have their own table), so that a figure stays readable.
    """
    by_ds: dict[str, dict] = {}
    ablations = ablation_bases() if leaderboard_only else {}
    for n, (run, summary) in enumerate(summarised_runs(out, pairs_of)):
        if not summary["pairs_ok"] or (pairs_of and summary["pairs_ok"] < summary["pairs_total"]):
            continue
        if summary.get("curve_025") is None:  # a shipped run restricted to other pairs than it exported
            continue
        if run.spec["method"] in ablations:
            continue
        oracle = run.spec["config"].get("align") == "oracle"
        label = run_label(run.spec) + (" (ground-truth alignment)" if oracle else "")
        runs = by_ds.setdefault(run_dataset_label(run.spec), {})
        key = label if leaderboard_only else n
        if key not in runs or summary["pairs_ok"] > runs[key][1]["pairs_ok"]:
            runs[key] = (label, summary)
    return {ds: list(runs.values()) for ds, runs in by_ds.items()}


def plot_curves(out: Path, dest: Path, datasets: list[str] | None = None, t_max: float = 0.25,
                pairs_of: str | None = None, leaderboard_only: bool = False) -> list[Path]:
    """Write <dest>/curves_<dataset>.png and .pdf (the runs of `stored_curves`); returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dest.mkdir(parents=True, exist_ok=True)
    written = []
    thresholds = PRINCETON_T[PRINCETON_T <= t_max + 1e-12]
    for ds_name, runs in sorted(stored_curves(out, pairs_of, leaderboard_only).items()):
        if datasets and not any(d.lower() in ds_name.lower() for d in datasets):
            continue
        fig, ax = plt.subplots(figsize=(5.5, 4.2))
        for label, summary in sorted(runs, key=lambda r: r[1]["mean_error_x100"]):
            share = np.asarray(summary["curve_025"])[:len(thresholds)]  # the summary's curve is on PRINCETON_T
            ax.plot(thresholds, 100 * share, label=f"{label} ({summary['mean_error_x100']:.1f}, {summary['pairs_ok']} pairs)",
                    linestyle="--" if "ground-truth alignment" in label else "-")
        ax.set_xlabel("geodesic error (fraction of sqrt(area))")
        ax.set_ylabel("% of points within error")
        ax.set_xlim(0, t_max)
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
        same = f", pairs {pairs_of} finished" if pairs_of else ""
        ax.set_title(f"{ds_name}: cumulative error (mean x100 in legend{same})", fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
        fig.tight_layout()
        stem = dest / f"curves_{ds_name.replace(' ', '_').replace('(', '').replace(')', '')}"
        for ext in (".png", ".pdf"):
            fig.savefig(stem.with_suffix(ext), dpi=130)
            written.append(stem.with_suffix(ext))
        plt.close(fig)
    return written
