"""Other people's implementations behind our matcher interface, so their leaderboard rows are measured
under exactly our protocol. Each peer package is imported only when its matcher runs."""

from __future__ import annotations

import numpy as np

from eval.matchers import register

PYFM_DEFAULTS = {"k": 30, "descr_type": "WKS", "subsample_step": 2, "w_descr": 1.0, "w_lap": 0.1, "w_dcomm": 1.0,
                 "w_orient": 1.0, "zoomout_nit": 16, "zoomout_step": 5}


def _pyfm():
    try:
        from pyFM.functional import FunctionalMapping
        from pyFM.mesh import TriMesh
    except ImportError:
        raise RuntimeError("the pyfm-* matchers wrap the pyfmaps package, which is not installed: "
                           "pip install pyfmaps") from None
    return FunctionalMapping, TriMesh


def pyfm_model(shape1, shape2, cfg: dict):
    """pyfmaps' pipeline as its README quick start runs it: WKS, a 30 x 30 map with descriptor,
    Laplacian, descriptor-commutativity and orientation terms. Its mesh1 is our shape 1 (the target),
    so its `get_p2p()` is our p2p_21."""
    FunctionalMapping, TriMesh = _pyfm()
    mesh1 = TriMesh(shape1.verts, shape1.faces, area_normalize=True, center=True)
    mesh2 = TriMesh(shape2.verts, shape2.faces, area_normalize=True, center=True)
    model = FunctionalMapping(mesh1, mesh2)
    model.preprocess(descr_type=cfg["descr_type"], subsample_step=cfg["subsample_step"], verbose=False)
    model.fit(K=cfg["k"], w_descr=cfg["w_descr"], w_lap=cfg["w_lap"], w_dcomm=cfg["w_dcomm"],
              w_orient=cfg["w_orient"], verbose=False)
    return model


@register("pyfm-wks", PYFM_DEFAULTS, "peer: pyfmaps' own WKS functional map pipeline (README quick start)", kind="peer")
def match_pyfm_wks(shape1, shape2, cfg):
    model = pyfm_model(shape1, shape2, cfg)
    return {"p2p_21": np.asarray(model.get_p2p(), dtype=np.int64), "C12": model.FM_12}


@register("pyfm-zoomout", PYFM_DEFAULTS, "peer: pyfmaps' WKS pipeline, then its zoomout_refine (16 steps of 5)", kind="peer")
def match_pyfm_zoomout(shape1, shape2, cfg):
    model = pyfm_model(shape1, shape2, cfg)
    C12 = model.zoomout_refine(nit=cfg["zoomout_nit"], step=cfg["zoomout_step"], verbose=False)
    return {"p2p_21": np.asarray(model.get_p2p(C12), dtype=np.int64), "C12": C12}
