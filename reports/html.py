"""A self-contained HTML report from stored rows: sortable leaderboard, curves, runtimes, SNK loss curves
and a gallery of the best, median and worst pair of every run. Images are embedded, so the page is one
file that opens anywhere."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np

from eval import store

from .plots import plot_curves
from .tables import _fmt, leaderboard, run_label

SORT_JS = """
document.querySelectorAll('table.sortable th').forEach((th, col) => th.addEventListener('click', () => {
  const body = th.closest('table').tBodies[0];
  const asc = th.dataset.asc !== '1'; th.dataset.asc = asc ? '1' : '0';
  const key = r => { const t = r.cells[col].textContent.trim(); const v = parseFloat(t);
                     return isNaN(v) ? (t === '-' ? Infinity : t) : v; };
  [...body.rows].sort((a, b) => { const x = key(a), y = key(b);
    return (x > y ? 1 : x < y ? -1 : 0) * (asc ? 1 : -1); }).forEach(r => body.appendChild(r));
}));
window.addEventListener('load', () => {
  const imgs = [...document.images];
  const ok = imgs.filter(i => i.complete && i.naturalWidth > 0).length;
  document.body.dataset.images = imgs.length; document.body.dataset.imagesLoaded = ok;
});
"""

CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1400px;color:#222}
table{border-collapse:collapse;margin:1em 0;font-size:13px}th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}
th{background:#eee;cursor:pointer}td:first-child,td:nth-child(2){text-align:left}
tr.quoted td{color:#777;font-style:italic}tr.peer td{background:#f6f9ff}img{max-width:100%;margin:4px}
.gallery img{max-width:48%}h2{border-bottom:2px solid #ddd;padding-bottom:4px}"""


def _img(png: bytes, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(png).decode()}">'


def _table(df, classes: list[str] | None = None) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns)
    rows = []
    for i, (_, r) in enumerate(df.iterrows()):
        cells = "".join(f"<td>{html.escape(_fmt(v))}</td>" for v in r)
        cls = f' class="{classes[i]}"' if classes and classes[i] else ""
        rows.append(f"<tr{cls}>{cells}</tr>")
    return f'<table class="sortable"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def loss_curve_png(run: store.StoredRun) -> bytes | None:
    """SNK loss per term over iterations, for the run's median pair."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec = run.spec
    rows = sorted((r for r in run.ok if r.get("info", {}).get("loss_curve")), key=lambda r: r["mean_error_x100"])
    if not rows:
        return None
    row = rows[len(rows) // 2]
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for term, values in row["info"]["loss_curve"].items():
        v = np.array([np.nan if x is None else x for x in values], dtype=float)
        ax.plot(v, label=term, lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_title(f"{spec['dataset']} {row['pair_id']} ({run_label(spec)}): best at {row['info']['best_iteration']}",
                 fontsize=8)
    ax.legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def write_html(out: Path, dest_dir: Path, gallery: bool = True, data_root: str | None = None) -> Path:
    from .pictures import pick_pairs, render_pair

    dest_dir.mkdir(parents=True, exist_ok=True)
    wide, runs = leaderboard(out, coverage=True)
    classes = ["quoted" if k.startswith("quoted") else "peer" if "peer" in k else "" for k in wide["kind"]]
    parts = [f"<h1>snk-bench report</h1><p>From the stored rows under <code>{html.escape(str(out))}</code>. "
             "Mean geodesic error x100 (Princeton protocol). Rows marked quoted are the papers' numbers, "
             "not measured here; measured (peer) rows are other people's code run under this protocol. "
             "Click a column to sort.</p>",
             "<h2>Leaderboard</h2>", _table(wide, classes)]
    if len(runs):
        rt = runs[["dataset", "method", "pairs", "failed", "mean_error_x100", "auc", "s_per_pair", "preprocess_s",
                   "match_s", "peak_rss_mb", "geodesic", "align"]]
        parts += ["<h2>Runs and runtimes</h2><p>Seconds per pair = preprocessing (spectral operators, "
                  "matcher set-up) + matching; peak resident memory of the worker.</p>", _table(rt)]
    parts.append("<h2>Cumulative error curves</h2>")
    for png in sorted(plot_curves(out, dest_dir / "figures")):
        if png.suffix == ".png":
            parts.append(_img(png.read_bytes(), png.stem))
    stored = [run for run in store.read_runs(out) if not run.shipped]  # pictures need the arrays
    loss = []
    for run in stored:
        if run.spec["method"].startswith("snk"):
            png = loss_curve_png(run)
            if png:
                loss.append(_img(png, f"loss {run.spec['dataset']} {run.spec['method']}"))
    if loss:
        parts += ["<h2>SNK loss curves (median pair of each run)</h2>", *loss]
    if gallery:
        parts.append("<h2>Gallery: best, median and worst pair of every run</h2>")
        for run in stored:
            rdir, spec, picks = run.rdir, run.spec, pick_pairs(run)
            if not picks:
                continue
            parts.append(f"<h3>{html.escape(spec['dataset'])}: {html.escape(run_label(spec))}</h3><div class=gallery>")
            for which, row in picks.items():
                png = dest_dir / "gallery" / f"{spec['dataset']}_{rdir.parent.name}_{rdir.name}_{which}.png"
                try:
                    render_pair(out, spec["dataset"], spec["method"], ",".join(row["pair"]), png, data_root, rdir=rdir)
                    parts.append(_img(png.read_bytes(), f"{which} {row['pair_id']}"))
                except Exception as exc:  # a missing dataset must not sink the whole report
                    parts.append(f"<p>{which} pair {html.escape(row['pair_id'])}: not rendered ({html.escape(str(exc))})</p>")
            parts.append("</div>")
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>snk-bench report</title><style>{CSS}</style>"
            f"</head><body>{''.join(parts)}<script>{SORT_JS}</script></body></html>")
    path = dest_dir / "index.html"
    path.write_text(page)
    return path
