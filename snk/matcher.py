"""SNK behind the matcher interface: `snk` and the paper's ablations as named configurations.

This adapter turns two harness shapes into the arrays `snk.optimize.fit_pair` takes, and turns its
decoded shape into a point map (nearest neighbour, then ZoomOut 30 -> 128, reusing the harness's).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial import cKDTree

from baselines.descriptors import hks, wks
from baselines.fmaps import fm_to_p2p, p2p_to_fm, zoomout
from eval.matchers import register, scratch_file

from .geometry import gradient_operators, interior_edges, vertex_normals
from .optimize import fit_pair

# Every choice of method.md as an option; the defaults are the paper's (method.md picks where it is silent).
SNK_DEFAULTS = {
    "iterations": 1000, "patience": 100, "lr": 1e-3, "seed": 0,
    "width": 128, "blocks": 4, "feat_dim": 128, "latent_dim": 512, "decoder_width": 128, "decoder_feat": 512,
    "k": 30, "k_eig": 128, "lambda": 1e-3, "mask": "laplacian", "resolvent_gamma": 0.5,
    "tau": 0.07, "similarity": "cosine", "reduction": "sum",
    "w_mse": 1.0, "w_fmap": 1.0, "w_cycle": 1.0, "w_primo": 1.0, "w_arap": 0.0, "primo_h": 0.02,
    "dropout": True, "features": "xyz", "encoder": "diffusionnet", "decoder": "prism", "recon_loss": "mse",
    "output_start": "nn", "zoomout_final": 128,
    "device": "cpu", "dtype": "float32", "align": "protocol",
}

# The paper's ablations (supplementary table 2), each one flag away from the default.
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


def match_snk(shape1, shape2, cfg: dict) -> dict:
    t0 = time.perf_counter()
    a1, a2 = pair_arrays(shape1, cfg), pair_arrays(shape2, cfg)
    geometry_s = time.perf_counter() - t0
    fit = fit_pair(a1, a2, cfg, checkpoint=scratch_file("snk-checkpoint.pt"))
    t1 = time.perf_counter()
    _, evecs1, _ = shape1.spectral(max(cfg["zoomout_final"], cfg["k"]))
    _, evecs2, mass2 = shape2.spectral(max(cfg["zoomout_final"], cfg["k"]))
    if cfg["output_start"] == "fmap":
        p2p_21 = fm_to_p2p(fit["C12"].astype(np.float64), evecs1, evecs2)
    elif cfg["output_start"] == "nn":
        p2p_21 = cKDTree(shape1.verts_unit).query(fit["X3"])[1].astype(np.int64)
    else:
        raise ValueError(f"unknown output_start {cfg['output_start']!r} (nn or fmap)")
    info = dict(fit["info"])
    if cfg["zoomout_final"] > cfg["k"]:
        k = cfg["k"]
        C12 = p2p_to_fm(p2p_21, evecs1[:, :k], evecs2[:, :k], mass2)
        _, p2p_21 = zoomout(C12, evecs1, evecs2, mass2, k_final=cfg["zoomout_final"])
    info.update({"preprocess_s": geometry_s + info["setup_s"], "output_s": time.perf_counter() - t1})
    return {"p2p_21": p2p_21, "C12": fit["C12"], "arrays": {"X3": fit["X3"].astype(np.float32)}, "info": info}


register("snk", SNK_DEFAULTS, "SNK zero-shot matcher (faithful to the paper: 1000 iterations, early stop 100)")(match_snk)
register("snk-faithful", SNK_DEFAULTS, "SNK as the paper runs it: full resolution, 1000 iterations, early stop 100")(match_snk)
for _name, (_over, _desc) in ABLATIONS.items():
    register(_name, {**SNK_DEFAULTS, **_over}, _desc)(match_snk)
