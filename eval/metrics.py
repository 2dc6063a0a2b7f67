"""Princeton-protocol geodesic errors, cumulative curves, AUC and run summaries (protocol.md)."""

from __future__ import annotations

import numpy as np

PRINCETON_T = np.linspace(0.0, 0.25, 101)  # cumulative curve, Princeton style
DFM_T = np.linspace(0.0, 0.10, 40)  # deep-functional-map style; AUC is taken on this one


def pair_errors(p2p_21: np.ndarray, idx1: np.ndarray, idx2: np.ndarray,
                sources: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Per-point errors e_t = D_1[idx1[t], p2p_21[idx2[t]]], with D_1 already divided by sqrt(area(1)).

    `rows[i]` holds the distances from vertex `sources[i]` of shape 1 (sorted).
    """
    r = np.searchsorted(sources, idx1)
    if np.any(r >= len(sources)) or np.any(sources[np.minimum(r, len(sources) - 1)] != idx1):
        raise ValueError("geodesic rows do not cover every ground-truth point of the target")
    return rows[r, p2p_21[idx2]].astype(np.float64)


def curve(errors: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """Fraction of points with error <= t, for each threshold t."""
    e = np.sort(np.asarray(errors))
    return np.searchsorted(e, thresholds, side="right") / max(len(e), 1)


def auc(errors: np.ndarray, thresholds: np.ndarray = DFM_T) -> float:
    """Area under the cumulative curve with the threshold axis rescaled to [0, 1]."""
    c = curve(errors, thresholds)
    return float(np.trapezoid(c, thresholds) / (thresholds[-1] - thresholds[0]))


# The figures of one pair's row, as pair_summary gives them (the flip-aware mean where there is a symmetry truth).
FIGURES = ("n_points", "mean_error_x100", "median_error_x100", "auc", "mean_error_flip_x100")


def pair_summary(errors: np.ndarray, errors_sym: np.ndarray | None = None) -> dict:
    out = {
        "n_points": int(len(errors)),
        "mean_error_x100": float(100 * errors.mean()),
        "median_error_x100": float(100 * np.median(errors)),
        "auc": auc(errors),
    }
    if errors_sym is not None:
        out["mean_error_flip_x100"] = float(100 * min(errors.mean(), errors_sym.mean()))
    return out


def bootstrap_ci(pair_means: np.ndarray, weights: np.ndarray, n_boot: int = 2000, seed: int = 0) -> list[float] | None:
    """95 % interval of the point-weighted mean (x100 as given) over pairs resampled with replacement."""
    pair_means, weights = np.asarray(pair_means, float), np.asarray(weights, float)
    if len(pair_means) < 2:
        return None
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, len(pair_means), size=(n_boot, len(pair_means)))
    w = weights[pick]
    stats = (pair_means[pick] * w).sum(1) / w.sum(1)
    return [float(np.percentile(stats, 2.5)), float(np.percentile(stats, 97.5))]


def run_summary(errors_per_pair: list[np.ndarray], flip_means: list[float] | None = None,
                sampled: bool = False) -> dict:
    """Figures over all points of all pairs: mean x100, median, AUC, curves; a CI when pairs are a sample."""
    if not errors_per_pair:
        return {"pairs": 0}
    allerr = np.concatenate(errors_per_pair)
    means = np.array([100 * e.mean() for e in errors_per_pair])
    counts = np.array([len(e) for e in errors_per_pair])
    out = {
        "pairs": len(errors_per_pair),
        "mean_error_x100": float(100 * allerr.mean()),
        "median_error_x100": float(100 * np.median(allerr)),
        "auc": auc(allerr),
        "curve_025": curve(allerr, PRINCETON_T).tolist(),
        "curve_010": curve(allerr, DFM_T).tolist(),
        "ci95": bootstrap_ci(means, counts) if sampled else None,
    }
    if flip_means is not None and all(f is not None for f in flip_means):
        out["mean_error_flip_x100"] = float(np.average(flip_means, weights=counts))
    return out


def summarise_run(run, pairs_total: int | None) -> dict:
    """The summary of a stored run (an `eval.store.StoredRun`, restricted to the pairs wanted) that
    `snk-bench run` prints and every report shows, by one set of rules:

    errors over all points of the finished pairs; the flip-aware mean where every finished pair has
    one; a bootstrap interval when the finished pairs are fewer than `pairs_total` (None: unknown,
    counted as a sample); seconds per pair and stage as means, peak memory as the maximum, and the
    ground-truth-free diagnostics as means over the pairs that carry them. Missing figures are None.
    """
    ok = run.ok
    flips = [r.get("mean_error_flip_x100") for r in ok]
    sampled = pairs_total is None or len(ok) < pairs_total
    if run.shipped:  # per-pair figures, and the export's median and curves where the pairs are the exported ones
        figures = shipped_summary(ok, flips, sampled)
        if run.pooled and run.pooled.get("pairs_ok") == len(ok):
            figures.update({k: run.pooled.get(k) for k in ("median_error_x100", "curve_025", "curve_010")})
    else:
        figures = run_summary([run.errors(r) for r in ok], flips, sampled)

    def mean(values):
        return float(np.mean(values)) if values else None

    return {
        "pairs_ok": len(ok), "pairs_failed": sum(r.get("status") == "failed" for r in run.rows),
        "pairs_total": pairs_total,
        **{k: figures.get(k) for k in ("mean_error_x100", "median_error_x100", "auc", "mean_error_flip_x100",
                                       "ci95", "curve_025", "curve_010")},
        "seconds_per_pair": mean([r["timings"]["total_s"] for r in ok]),
        "preprocess_s_per_pair": mean([r["timings"]["preprocess_s"] for r in ok]),
        "match_s_per_pair": mean([r["timings"]["match_s"] for r in ok]),
        "peak_rss_mb": float(np.max([r["peak_rss_mb"] for r in ok])) if ok else None,
        "orientation": mean_diagnostic(ok, "orientation"), "distortion": mean_diagnostic(ok, "distortion"),
    }


def shipped_summary(ok: list[dict], flips: list, sampled: bool) -> dict:
    """run_summary's figures from per-pair rows alone: the mean over all points and the AUC (linear in
    the pooled curve) are the point-count-weighted means of the pairs' own; median and curves need the
    per-point errors (summarise_run takes them from the export where it can)."""
    if not ok:
        return {}
    counts = np.array([r["n_points"] for r in ok], dtype=np.float64)
    means = np.array([r["mean_error_x100"] for r in ok])
    out = {"mean_error_x100": float(np.average(means, weights=counts)),
           "auc": float(np.average([r["auc"] for r in ok], weights=counts)),
           "ci95": bootstrap_ci(means, counts) if sampled else None}
    if all(f is not None for f in flips):
        out["mean_error_flip_x100"] = float(np.average(flips, weights=counts))
    return out


def mean_diagnostic(rows: list[dict], name: str) -> float | None:
    """Mean of a ground-truth-free diagnostic over the rows that carry it (None when none does)."""
    vals = [r["diagnostics"][name] for r in rows if r.get("diagnostics", {}).get(name) is not None]
    return float(np.nanmean(vals)) if vals else None
