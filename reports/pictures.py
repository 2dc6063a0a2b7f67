"""Pictures of stored maps, rendered offscreen with matplotlib: colour transfer and per-point error.

Panels: the target coloured by a smooth function of its coordinates; the source coloured through the
map (each source vertex takes its matched target vertex's colour); the target coloured by the error
of the nearest ground-truth point; and, where the matcher stored one (SNK), the deformed source over
the target.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from eval import datasets as ds
from eval import store
from protocols import get_protocol
from snk.geometry import face_normals_areas


def coordinate_colours(verts: np.ndarray) -> np.ndarray:
    """RGB per vertex from the coordinates scaled to [0, 1] per axis: smooth and easy to compare."""
    lo, hi = verts.min(0), verts.max(0)
    return np.clip(0.15 + 0.85 * (verts - lo) / np.maximum(hi - lo, 1e-12), 0, 1)


def _draw(ax, verts, faces, colours, title, alpha=1.0):
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    v = verts[:, [0, 2, 1]] * np.array([1, -1, 1])  # y up on the page, looking along -z
    tri = v[faces]
    face_rgb = colours[faces].mean(1)
    normals, _ = face_normals_areas(v, faces)
    shade = 0.55 + 0.45 * np.abs(normals @ np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5]))
    coll = Poly3DCollection(tri, facecolors=np.clip(face_rgb * shade[:, None], 0, 1), edgecolor="none", alpha=alpha)
    ax.add_collection3d(coll)
    centre, radius = v.mean(0), (v.max(0) - v.min(0)).max() / 2
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - radius, c + radius)
    ax.view_init(elev=5, azim=-90)
    ax.set_box_aspect((1, 1, 1), zoom=1.5)
    ax.set_axis_off()
    ax.set_title(title, fontsize=9)


def find_run(out: Path, dataset: str, method: str) -> Path:
    """The newest stored run of METHOD on DATASET."""
    entry = get_protocol(dataset)
    runs = sorted((out / entry["name"] / method).glob("*/run.json"), key=lambda p: p.stat().st_mtime)
    if not runs:
        raise FileNotFoundError(f"no stored run of {method} on {entry['name']} under {out}")
    return runs[-1].parent


def render_pair(out: Path, dataset: str, method: str, pair: str, dest: Path, data_root: str | None = None,
                rdir: Path | None = None) -> Path:
    """Write a PNG of one stored pair's map (of `rdir`, else the newest run); only the meshes are loaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rdir = rdir or find_run(out, dataset, method)
    a, _, b = pair.partition(",")
    row = store.read_row(store.row_path(rdir, f"{a}__{b}")) or store.read_row(store.row_path(rdir, f"{b}__{a}"))
    if row is None:
        raise FileNotFoundError(f"pair {pair} is not stored in {rdir}; run it first")
    if row["status"] != "ok":
        raise RuntimeError(f"pair {pair} failed in {rdir}: {row['error']}")
    arrays = store.load_arrays(rdir, row["pair_id"])
    entry, root = get_protocol(dataset), ds.data_root(data_root)
    s1, s2 = ds.load_shape(entry, root, row["shape1"]), ds.load_shape(entry, root, row["shape2"])
    truth = ds.pair_truth(entry, root, ds.Pair(entry["name"], row["pair"][0], row["pair"][1], row["shape1"], row["shape2"]))
    p2p_21, errors = arrays["p2p_21"], arrays["errors"]
    col1 = coordinate_colours(s1.verts_unit)
    # error per target vertex: that of the nearest ground-truth point on the target
    _, nearest = cKDTree(s1.verts_unit[truth["idx1"]]).query(s1.verts_unit)
    err_v = errors[nearest]
    import matplotlib.cm as cm

    vmax = max(0.1, float(np.percentile(errors, 95)))
    err_rgb = cm.viridis(np.clip(err_v / vmax, 0, 1))[:, :3]
    panels = [(s1.verts_unit, s1.faces, col1, f"target {row['shape1']}"),
              (s2.verts_unit, s2.faces, col1[p2p_21], f"source {row['shape2']} through the map"),
              (s1.verts_unit, s1.faces, err_rgb, f"error on the target (0 to {vmax:.2f})")]
    if "X3" in arrays:
        panels.append(("overlay", arrays["X3"], s2.faces, col1[p2p_21], "deformed source over the target"))
    fig = plt.figure(figsize=(3.2 * len(panels), 3.8))
    for i, panel in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), i + 1, projection="3d")
        if isinstance(panel[0], str):  # the overlay panel
            _draw(ax, s1.verts_unit, s1.faces, np.full((s1.n, 3), 0.75), "", alpha=0.25)
            _draw(ax, *panel[1:], alpha=0.9)
        else:
            _draw(ax, *panel)
    fig.suptitle(f"{entry['name']} {row['pair'][0]},{row['pair'][1]}: {method}, mean error x100 "
                 f"{row['mean_error_x100']:.2f}", fontsize=10)
    fig.tight_layout()
    dest.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(dest, dpi=110)
    plt.close(fig)
    return dest


def pick_pairs(run: store.StoredRun) -> dict[str, dict]:
    """The best, median and worst stored pair of a run, by mean error."""
    ok = sorted(run.ok, key=lambda r: r["mean_error_x100"])
    if not ok:
        return {}
    return {"best": ok[0], "median": ok[len(ok) // 2], "worst": ok[-1]}
