"""Cumulative geodesic error curves from stored rows: one figure per dataset, every run on it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eval import store
from eval.metrics import PRINCETON_T, curve

from .tables import pairs_finished_by, run_dataset_label, run_label


def stored_curves(out: Path, pairs_of: str | None = None) -> dict[str, list[tuple[str, np.ndarray, int]]]:
    """dataset label -> [(run label, all per-point errors, pairs)] for every run with ok pairs.

    `pairs_of` (a run label) keeps only the pairs that run has finished, as `report --pairs-of` does,
    and leaves out runs that lack some of them: every curve is then over the same pairs.
    """
    stored = [(rdir, spec, store.load_rows(rdir)) for rdir, spec in store.iter_runs(out)]
    ref = pairs_finished_by(stored, pairs_of) if pairs_of else None
    by_ds: dict[str, list] = {}
    for rdir, spec, rows in stored:
        col = run_dataset_label(spec)
        if ref is not None:
            rows = [r for r in rows if r["pair_id"] in ref.get(col, ())]
        ok = [r for r in rows if r.get("status") == "ok"]
        if not ok or (ref is not None and len(ok) < len(ref[col])):
            continue
        errs = np.concatenate([store.load_arrays(rdir, r["pair_id"])["errors"] for r in ok])
        label = run_label(spec) + (" (ground-truth alignment)" if spec["config"].get("align") == "oracle" else "")
        by_ds.setdefault(col, []).append((label, errs, len(ok)))
    return by_ds


def plot_curves(out: Path, dest: Path, datasets: list[str] | None = None, t_max: float = 0.25,
                pairs_of: str | None = None) -> list[Path]:
    """Write <dest>/curves_<dataset>.png and .pdf; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dest.mkdir(parents=True, exist_ok=True)
    written = []
    thresholds = PRINCETON_T[PRINCETON_T <= t_max + 1e-12]
    for ds_name, runs in sorted(stored_curves(out, pairs_of).items()):
        if datasets and not any(d.lower() in ds_name.lower() for d in datasets):
            continue
        fig, ax = plt.subplots(figsize=(5.5, 4.2))
        for label, errs, n in sorted(runs, key=lambda r: np.mean(r[1])):
            ax.plot(thresholds, 100 * curve(errs, thresholds), label=f"{label} ({100 * errs.mean():.1f}, {n} pairs)",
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
