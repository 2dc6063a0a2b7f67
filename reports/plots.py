"""Cumulative geodesic error curves from stored rows: one figure per dataset, every run on it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eval import store
from eval.metrics import PRINCETON_T, curve

from .tables import run_dataset_label, run_label


def stored_curves(out: Path) -> dict[str, list[tuple[str, np.ndarray, int]]]:
    """dataset label -> [(run label, all per-point errors, pairs)] for every run with ok pairs."""
    by_ds: dict[str, list] = {}
    for rdir, spec in store.iter_runs(out):
        ok = [r for r in store.load_rows(rdir) if r.get("status") == "ok"]
        if not ok:
            continue
        errs = np.concatenate([store.load_arrays(rdir, r["pair_id"])["errors"] for r in ok])
        by_ds.setdefault(run_dataset_label(spec), []).append((run_label(spec), errs, len(ok)))
    return by_ds


def plot_curves(out: Path, dest: Path, datasets: list[str] | None = None, t_max: float = 0.25) -> list[Path]:
    """Write <dest>/curves_<dataset>.png and .pdf; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dest.mkdir(parents=True, exist_ok=True)
    written = []
    thresholds = PRINCETON_T[PRINCETON_T <= t_max + 1e-12]
    for ds_name, runs in sorted(stored_curves(out).items()):
        if datasets and not any(d.lower() in ds_name.lower() for d in datasets):
            continue
        fig, ax = plt.subplots(figsize=(5.5, 4.2))
        for label, errs, n in sorted(runs, key=lambda r: np.mean(r[1])):
            ax.plot(thresholds, 100 * curve(errs, thresholds), label=f"{label} ({100 * errs.mean():.1f}, {n} pairs)")
        ax.set_xlabel("geodesic error (fraction of sqrt(area))")
        ax.set_ylabel("% of points within error")
        ax.set_xlim(0, t_max)
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
        ax.set_title(f"{ds_name}: cumulative error (mean x100 in legend)")
        ax.legend(fontsize=7, loc="lower right")
        fig.tight_layout()
        stem = dest / f"curves_{ds_name.replace(' ', '_').replace('(', '').replace(')', '')}"
        for ext in (".png", ".pdf"):
            fig.savefig(stem.with_suffix(ext), dpi=130)
            written.append(stem.with_suffix(ext))
        plt.close(fig)
    return written
