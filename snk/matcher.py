"""SNK behind the matcher interface: `snk` (fast), `snk-faithful` and the paper's ablations.

This adapter turns two harness shapes into the arrays `snk.optimize.fit_pair` takes, and turns its
decoded shape into a point map (nearest neighbour, then ZoomOut 30 -> 128, reusing the harness's).
The fast mode fits on decimated copies of both shapes and carries the deformation back to full
resolution before that nearest-neighbour step; the final ZoomOut runs at full resolution.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial import cKDTree

from baselines.descriptors import hks, wks
from baselines.fmaps import fm_to_p2p, p2p_to_fm, zoomout, zoomout_samples
from eval.align import DEFAULT_POSE_CONTEST, POSE_OPTIONS
from eval.matchers import register
from eval.shapes import Shape, decimate

from .geometry import gradient_operators, interior_edges, vertex_normals
from .optimize import fit_pair, warm_optimiser_import

# Every choice of method.md as an option; the defaults are the paper's (method.md picks where it is silent).
SNK_DEFAULTS = {
    "iterations": 1000, "patience": 100, "lr": 1e-3, "seed": 0, "restarts": 1, "restart_pick": "objective",
    "restart_above": 0.0,
    "width": 128, "blocks": 4, "feat_dim": 128, "latent_dim": 512, "decoder_width": 128, "decoder_feat": 512, "decoder_mlp": 512,
    "k": 30, "k_eig": 128, "lambda": 1e-3, "mask": "laplacian", "resolvent_gamma": 0.5,
    "tau": 0.07, "similarity": "cosine", "reduction": "sum",
    "w_mse": 1.0, "w_fmap": 1.0, "w_cycle": 1.0, "w_primo": 1.0, "w_arap": 0.0, "primo_h": 0.02,
    "dropout": True, "features": "xyz", "encoder": "diffusionnet", "decoder": "prism", "recon_loss": "mse",
    "output_start": "nn", "zoomout_final": 128, "zoomout_samples": 0,
    "device": "cpu", "dtype": "float32", "threads": 1, "align": "protocol", "align_prior": "protocol", "pose_contest": DEFAULT_POSE_CONTEST,
    "pose_lr": 0.0,
}

# The paper's ablations (supplementary table 2), each one flag away from the default `snk`.
ABLATIONS = {
    "snk-decoder-mlp": ({"decoder": "mlp", "w_primo": 0.0}, "ablation: per-vertex MLP decoder"),
    "snk-decoder-diffusionnet": ({"decoder": "diffusionnet", "w_primo": 0.0}, "ablation: DiffusionNet offset decoder"),
    "snk-decoder-diffusionnet-arap": ({"decoder": "diffusionnet", "w_primo": 0.0, "w_arap": 1.0},
                                      "ablation: DiffusionNet offset decoder + ARAP"),
    "snk-latent": ({"encoder": "latent"}, "ablation: a learned latent code instead of the encoder"),
    "snk-chamfer": ({"recon_loss": "chamfer"}, "ablation: Chamfer loss instead of the soft-map MSE"),
    "snk-spectral-only": ({"w_mse": 0.0, "w_cycle": 0.0, "w_primo": 0.0, "output_start": "fmap"},
                          "ablation: spectral losses only, point map from the fmap"),
    "snk-no-primo": ({"w_primo": 0.0}, "ablation: without the PriMo loss"),
    "snk-no-cycle": ({"w_cycle": 0.0}, "ablation: without the cycle loss"),
    "snk-hks": ({"features": "hks"}, "ablation: HKS input features instead of xyz"),
    "snk-free": ({"features": "free"}, "ablation: free per-vertex features instead of the extractor"),
}

# Fast mode: the same networks, narrower, and the same losses on ~coarse_verts-vertex copies, 300
# iterations, and the ground-truth-free rigid alignment everywhere; each choice measured on FAUST_r and
# SCAPE_r training pairs (docs/snk.md "The fast mode", docs/experiments.md sections 4 and 20).
FAST_DEFAULTS = {**SNK_DEFAULTS, "coarse_verts": 300, "lift_k": 4, "iterations": 300, "align": "auto",
                 "zoomout_samples": 2000, "width": 64, "latent_dim": 256, "decoder_width": 64, "decoder_feat": 256,
                 "decoder_mlp": 256}

N_INPUT_DESCR = 16


def pair_arrays(shape, cfg: dict) -> dict:
    """What fit_pair needs of one shape, from its centred unit-area (and aligned) vertices."""
    xyz = shape.verts_unit
    evals, evecs, mass = shape.spectral(max(cfg["k_eig"], cfg["k"]))
    gradX, gradY = gradient_operators(xyz, shape.faces)
    if cfg["features"] == "hks":
        inp = hks(evals, evecs, N_INPUT_DESCR)
    elif cfg["features"] == "wks":
        inp = wks(evals, evecs, N_INPUT_DESCR)
    else:
        inp = xyz
    return {"xyz": xyz, "faces": shape.faces, "mass": mass, "evals": evals, "evecs": evecs, "gradX": gradX,
            "gradY": gradY, "normals": vertex_normals(xyz, shape.faces), "edges": interior_edges(xyz, shape.faces),
            "input": inp}


def coarse_copy(shape, n: int):
    """The shape's unit-area copy decimated to about n vertices (the shape itself if not larger)."""
    if not n or shape.n <= 1.05 * n:
        return shape
    verts, faces = decimate(shape.verts_unit, shape.faces, n)
    return Shape(f"{shape.name}@{len(verts)}", verts, faces, source=f"{shape.source or shape.name} decimated to {n}")


def in_frame_of(coarse, verts_unit: np.ndarray) -> np.ndarray:
    """Full-resolution unit-area vertices in the frame of the coarse copy's own unit-area vertices."""
    return (verts_unit - coarse.verts.mean(axis=0)) / np.sqrt(coarse.area)


def lift_deformation(X2c: np.ndarray, X3c: np.ndarray, X2: np.ndarray, k: int) -> np.ndarray:
    """Carry a deformation of coarse vertices X2c -> X3c to points X2: inverse-distance-weighted
    displacements of the k nearest coarse vertices."""
    dist, idx = cKDTree(X2c).query(X2, k=min(k, len(X2c)))
    dist, idx = dist.reshape(len(X2), -1), idx.reshape(len(X2), -1)
    w = 1.0 / np.maximum(dist, 1e-9) ** 2
    w /= w.sum(axis=1, keepdims=True)
    return X2 + np.einsum("nk,nkd->nd", w, (X3c - X2c)[idx])


def output_map(shape1, shape2, c1, c2, X3c: np.ndarray, C12c: np.ndarray, cfg: dict) -> tuple[np.ndarray, np.ndarray]:
    """The point map p2p_21 from a fit on the copies c1, c2 (the shapes themselves when not decimated):
    the decoded source carried to full resolution, nearest neighbour (or the fmap), then ZoomOut.
    Returns (p2p_21, X3 at full resolution in the copies' frame)."""
    X1 = shape1.verts_unit if c1 is shape1 else in_frame_of(c1, shape1.verts_unit)
    X2 = shape2.verts_unit if c2 is shape2 else in_frame_of(c2, shape2.verts_unit)
    X3 = X3c if c2 is shape2 else lift_deformation(c2.verts_unit, X3c, X2, cfg["lift_k"])
    if cfg["output_start"] == "fmap":
        _, ev1c, _ = c1.spectral(cfg["k"])
        _, ev2c, _ = c2.spectral(cfg["k"])
        p2p_21c = fm_to_p2p(C12c.astype(np.float64), ev1c, ev2c)  # on the copies the fit used
        near2 = np.arange(shape2.n) if c2 is shape2 else cKDTree(c2.verts_unit).query(X2)[1]
        p2p_21 = cKDTree(X1).query(c1.verts_unit[p2p_21c[near2]])[1].astype(np.int64)
    elif cfg["output_start"] == "nn":
        p2p_21 = cKDTree(X1).query(X3)[1].astype(np.int64)
    else:
        raise ValueError(f"unknown output_start {cfg['output_start']!r} (nn or fmap)")
    return final_zoomout(shape1, shape2, p2p_21, cfg), X3


def final_zoomout(shape1, shape2, p2p_21: np.ndarray, cfg: dict) -> np.ndarray:
    """The output's ZoomOut k -> zoomout_final from the start map p2p_21 (the start itself when
    zoomout_final <= k); its steps on `zoomout_samples` points a shape where set."""
    k = cfg["k"]
    if cfg["zoomout_final"] <= k:
        return p2p_21
    _, evecs1, _ = shape1.spectral(cfg["zoomout_final"])
    _, evecs2, mass2 = shape2.spectral(cfg["zoomout_final"])
    C12 = p2p_to_fm(p2p_21, evecs1[:, :k], evecs2[:, :k], mass2)
    return zoomout(C12, evecs1, evecs2, mass2, k_final=cfg["zoomout_final"],
                   samples=zoomout_samples(shape1, shape2, cfg.get("zoomout_samples", 0)))[1]


RESTART_PICKS = ("objective", "distortion")


def prepared_copies(shape1, shape2, cfg: dict) -> dict:
    """The (decimated) copies the fit runs on and their arrays: {"c1", "c2", "a1", "a2", "geometry_s"}."""
    t0 = time.perf_counter()
    c1, c2 = coarse_copy(shape1, cfg.get("coarse_verts", 0)), coarse_copy(shape2, cfg.get("coarse_verts", 0))
    return {"c1": c1, "c2": c2, "a1": pair_arrays(c1, cfg), "a2": pair_arrays(c2, cfg),
            "geometry_s": time.perf_counter() - t0}


def fit_seed(copies: dict, cfg: dict, r: int, snapshots: tuple[int, ...] = (), ctx=None) -> dict:
    """The SNK fit of restart r (seed cfg["seed"] + r), resumable from its own checkpoint."""
    name = "snk-checkpoint.pt" if r == 0 else f"snk-checkpoint-{r}.pt"
    return fit_pair(copies["a1"], copies["a2"], {**cfg, "seed": int(cfg["seed"]) + r},
                    checkpoint=ctx.scratch_file(name) if ctx else None,
                    progress=None if ctx is None else not ctx.quiet, snapshots=snapshots)


def fit_copies(shape1, shape2, cfg: dict, snapshots: tuple[int, ...] = (), ctx=None, copies: dict | None = None) -> dict:
    """The SNK fit on the (decimated) copies, made here unless given (`prepared_copies`):
    {"c1", "c2", "fit", "geometry_s"}.

    With `restarts` = N > 1 the fit runs N times, with seeds seed, seed + 1, ..., and the one with the
    lowest loss of its own (no ground truth) is kept; the losses of all of them are recorded.
    """
    copies = copies or prepared_copies(shape1, shape2, cfg)
    fits = [fit_seed(copies, cfg, r, snapshots, ctx) for r in range(max(1, int(cfg.get("restarts", 1))))]
    best = min(range(len(fits)), key=lambda i: fits[i]["info"]["best_loss"])
    fit = fits[best]
    if len(fits) > 1:
        fit["info"] = {**fit["info"], "restart_losses": [f["info"]["best_loss"] for f in fits], "restart_kept": best,
                       "loop_s": sum(f["info"]["loop_s"] for f in fits),
                       "iterations_all": [f["info"]["iterations"] for f in fits]}
    return {"c1": copies["c1"], "c2": copies["c2"], "fit": fit, "geometry_s": copies["geometry_s"]}


def map_distortion(p2p_21: np.ndarray, shape1, shape2) -> float:
    """The ground-truth-free geodesic distortion of a map, as every row's diagnostics compute it."""
    from eval.diagnostics import geodesic_distortion

    return geodesic_distortion(p2p_21, shape1.verts, shape1.faces, shape1.area, shape2.verts, shape2.faces, shape2.area)


RESTART_OPTIONS = ("restarts", "restart_pick", "restart_above")


def earlier_first_try(earlier: dict | None, cfg: dict, c1, shape1, shape2) -> dict | None:
    """The first restart (seed `seed`) read from an earlier run's row of this pair (`run --reuse`)
    where that run fitted once under every other option the same (those that only choose the pose aside:
    the harness offers a row only to the fit from its pose): the fit this one would redo. Its
    seconds count at their recorded cost (`reused_s`), and so do the eigenpairs its output used (read
    from the cache, as a fresh output's are); its X3 goes back to the copies' frame."""
    if not earlier or int(earlier["config"].get("restarts", 1)) != 1:
        return None
    others = lambda c: {k: v for k, v in c.items() if k not in RESTART_OPTIONS + POSE_OPTIONS}  # noqa: E731
    if others(earlier["config"]) != others(cfg) or earlier.get("X3") is None or earlier.get("C12") is None:
        return None
    for shape in (shape1, shape2):  # the row's preprocessing seconds include them (eval.evaluate.score_pair)
        shape.spectral(max(cfg["zoomout_final"], cfg["k"]))
    X3 = np.asarray(earlier["X3"], dtype=np.float64)
    if c1 is not shape1:
        X3 = (X3 - c1.verts.mean(axis=0)) / np.sqrt(c1.area)
    info = dict(earlier["info"])
    cost = sum(float(info.get(k, 0.0)) for k in ("setup_s", "loop_s", "output_s"))
    return {"fit": {"C12": np.asarray(earlier["C12"]), "info": info}, "p2p_21": np.asarray(earlier["p2p_21"], dtype=np.int64),
            "X3": X3, "output_s": 0.0, "reused_s": cost, "reused": {"run": earlier["run"], "commit": earlier["commit"]}}


def reuse_record(done: dict) -> dict:
    """What a fit read from an earlier run (earlier_first_try) records: its recorded seconds and source."""
    return {"reused_s": done["reused_s"], "restart_reused": done["reused"]}


def distortion_restarts(shape1, shape2, cfg: dict, ctx=None) -> tuple[dict, dict, np.ndarray, np.ndarray]:
    """`restart_pick=distortion`: seeds seed, seed + 1, ... (at most `restarts`), a further one only
    while every map so far has a geodesic distortion above `restart_above`; the map of lowest
    distortion is kept. The first may come from an earlier run (`ctx.earlier`, earlier_first_try).
    Returns (copies, the kept fit with every try recorded, p2p_21, X3)."""
    copies = prepared_copies(shape1, shape2, cfg)
    tries = []
    for r in range(max(1, int(cfg.get("restarts", 1)))):
        done = earlier_first_try(getattr(ctx, "earlier", None), cfg, copies["c1"], shape1, shape2) if r == 0 else None
        if done is None:
            fit = fit_seed(copies, cfg, r, ctx=ctx)
            t1 = time.perf_counter()
            p2p_21, X3 = output_map(shape1, shape2, copies["c1"], copies["c2"], fit["X3"], fit["C12"], cfg)
            done = {"fit": fit, "p2p_21": p2p_21, "X3": X3, "output_s": time.perf_counter() - t1}
        tries.append({**done, "distortion": map_distortion(done["p2p_21"], shape1, shape2)})
        if tries[-1]["distortion"] <= float(cfg.get("restart_above", 0.0)):
            break
    kept = min(range(len(tries)), key=lambda i: tries[i]["distortion"])
    fit = tries[kept]["fit"]
    fit["info"] = {**fit["info"], "restart_distortions": [t["distortion"] for t in tries],
                   "restart_losses": [t["fit"]["info"]["best_loss"] for t in tries], "restart_kept": kept,
                   "loop_s": sum(t["fit"]["info"]["loop_s"] for t in tries),
                   "iterations_all": [t["fit"]["info"]["iterations"] for t in tries],
                   "output_all_s": sum(t["output_s"] for t in tries)}
    if "reused" in tries[0]:  # its seconds count in the row's match time (eval.evaluate.score_pair)
        fit["info"].update(reuse_record(tries[0]))
    return copies, fit, tries[kept]["p2p_21"], tries[kept]["X3"]


def loss_kept_fit(shape1, shape2, copies: dict, cfg: dict, ctx=None) -> tuple[dict, np.ndarray, np.ndarray, float]:
    """(fit, p2p_21, X3, output seconds) of `restart_pick=objective`: a one-fit run's fit read from an
    earlier run's row where there is one to read (earlier_first_try), else fitted on the copies."""
    if getattr(ctx, "earlier", None) is not None and int(cfg.get("restarts", 1)) == 1:
        done = earlier_first_try(ctx.earlier, cfg, copies["c1"], shape1, shape2)
        if done is not None:
            info = {**done["fit"]["info"], **reuse_record(done)}
            return {**done["fit"], "info": info}, done["p2p_21"], done["X3"], done["output_s"]
    fit = fit_copies(shape1, shape2, cfg, ctx=ctx, copies=copies)["fit"]
    t1 = time.perf_counter()
    p2p_21, X3 = output_map(shape1, shape2, copies["c1"], copies["c2"], fit["X3"], fit["C12"], cfg)
    return fit, p2p_21, X3, time.perf_counter() - t1


def match_snk(shape1, shape2, cfg: dict, ctx=None) -> dict:
    pick = cfg.get("restart_pick", "objective")
    if pick not in RESTART_PICKS:
        raise ValueError(f"unknown restart_pick {pick!r}; choose from {', '.join(RESTART_PICKS)}")
    if pick == "objective" and float(cfg.get("restart_above", 0.0)):
        raise ValueError("restart_above is a bar on the maps' distortion: it needs restart_pick=distortion")
    if pick == "distortion":
        copies, fit, p2p_21, X3 = distortion_restarts(shape1, shape2, cfg, ctx)
        output_s = fit["info"].pop("output_all_s")
    else:
        copies = prepared_copies(shape1, shape2, cfg)
        fit, p2p_21, X3, output_s = loss_kept_fit(shape1, shape2, copies, cfg, ctx)
    c1, c2, geometry_s = copies["c1"], copies["c2"], copies["geometry_s"]
    info = dict(fit["info"])
    info.update({"preprocess_s": geometry_s + info["setup_s"], "output_s": output_s,
                 "fit_vertices": [c1.n, c2.n], "objective": info["best_loss"]})  # what a pose contest compares
    if c1 is not shape1:  # stored in shape 1's unit-area frame, where `show` draws it
        X3 = X3 * np.sqrt(c1.area) + c1.verts.mean(axis=0)
    return {"p2p_21": p2p_21, "C12": fit["C12"], "arrays": {"X3": X3.astype(np.float32)}, "info": info}


# Runs stored before `zoomout_samples` existed ran their final ZoomOut on every vertex, before
# `decoder_mlp` the public decoder's 512-wide MLP, and before `restart_pick` chose restarts by loss.
RESTARTS_BEFORE = {"restart_pick": "objective", "restart_above": 0.0}
BEFORE_OPTION = {"zoomout_samples": 0, "decoder_mlp": 512, "pose_lr": 0.0, **RESTARTS_BEFORE}
register("snk", FAST_DEFAULTS, "SNK zero-shot matcher, fast mode: narrower networks fitted on ~300-vertex copies, "
         "final ZoomOut on 2000 points a shape", before_option=BEFORE_OPTION, warmup=warm_optimiser_import)(match_snk)
register("snk-faithful", SNK_DEFAULTS, "SNK as the paper runs it: full resolution, 1000 iterations, early stop 100",
         before_option={"decoder_mlp": 512, "pose_lr": 0.0, **RESTARTS_BEFORE}, warmup=warm_optimiser_import)(match_snk)
for _name, (_over, _desc) in ABLATIONS.items():  # on the default (fast) mode; coarse_verts=0: full resolution
    register(_name, {**FAST_DEFAULTS, **_over}, _desc, before_option=BEFORE_OPTION, warmup=warm_optimiser_import,
             ablation_of="snk")(match_snk)
