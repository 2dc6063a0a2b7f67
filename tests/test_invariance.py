"""Regime ii (shapes in any pose): every shape of a pair written to disk turned by a random rotation
gives the same errors for `zoomout` and for `snk` (align=auto, no prior) as the shapes as stored.

Both runs go through the harness from files, so the turned copy also has its own floating-point
rounding (its operators are recomputed): what is checked is the whole pipeline, not only the
alignment's algebra (tests/test_align.py checks that part to 1e-6).
"""

from __future__ import annotations

import numpy as np
import pytest

from eval.align import random_rotation
from eval.io import write_off

# |turned - stored|, error x100, measured: zoomout 1e-8 (synthetic), 1e-10 (fixture), 1e-9 (SCAPE_r
# mesh000/001); snk (20 iterations) 0.000 (synthetic: 6.452 / 6.452), 0.32 (fixture: 20.55 / 20.87),
# 0.003 (SCAPE_r: 1.163 / 1.166); under the earlier 500-vertex full-width copies 0.004, 2.06 (20.50 /
# 18.44) and 0. The alignment gives the same pair to 1e-15 (tests/test_align.py); what differs is the
# rounding of the turned copies' own operators, which the fit amplifies on a hard pair. Without the
# alignment and the canonical frame the turned fixture pair scores far off (a source turned away).
ZOOMOUT_BOUND = 0.01
SNK_RELATIVE, SNK_ABSOLUTE = 0.25, 0.5
SNK_SETS = {"iterations": 20, "align_prior": "none"}


def _write_dataset(root, name, shapes: dict, seed: int | None):
    """shapes: name -> (verts, faces, vts 0-based); written turned when seed is given."""
    rng = np.random.default_rng(seed)
    for shape, (verts, faces, vts) in shapes.items():
        v = verts @ random_rotation(rng) if seed is not None else verts
        write_off(root / name / "off" / f"{shape}.off", v, faces)
        (root / name / "corres").mkdir(parents=True, exist_ok=True)
        (root / name / "corres" / f"{shape}.vts").write_text("\n".join(str(i + 1) for i in vts) + "\n")


def _protocol(folder, name):
    folder.mkdir(exist_ok=True)
    (folder / f"{name.lower()}.toml").write_text(
        f'name = "{name}"\nlayout = "off_corres"\nfolder = "{name}"\npre_aligned = false\n'
        '[split]\ntest = { all = true }\n[pairs]\nkind = "unordered"\n[ground_truth]\nkind = "vts"\nsym = false\n')


def _errors(tmp_path, monkeypatch, shapes: dict, method: str, sets: dict) -> tuple[float, float]:
    from eval import datasets
    from eval.runner import execute, plan_run

    root, protos = tmp_path / "data", tmp_path / "protocols"
    _write_dataset(root, "STORED", shapes, None)
    _write_dataset(root, "TURNED", shapes, seed=7)
    _protocol(protos, "STORED")
    _protocol(protos, "TURNED")
    monkeypatch.setenv("SNK_BENCH_PROTOCOLS", str(protos))
    datasets._load_shape.cache_clear()
    out = []
    for name in ("STORED", "TURNED"):
        plan = plan_run(name, method, sets, out=tmp_path / "results", data_root=str(root))
        out.append(execute(plan, progress=False)["mean_error_x100"])
    datasets._load_shape.cache_clear()
    return out[0], out[1]


def _from_dataset(data_root, protocol: str, names: tuple[str, str]) -> dict:
    from eval import datasets as ds
    from protocols import get_protocol

    entry = get_protocol(protocol)
    return {n: (ds.load_shape(entry, data_root, n).verts, ds.load_shape(entry, data_root, n).faces,
                ds.shape_truth(entry, data_root, n)["vts"]) for n in names}


def _synthetic() -> dict:
    from eval.synthetic import make_shape

    return {n: make_shape(n) for n in ("blob_00", "blob_03")}


CASES = {
    "synthetic": lambda root: _synthetic(),
    "fixture": lambda root: _from_dataset(root, "fixture", ("tr_reg_082", "tr_reg_096")),
    "scape-train": lambda root: _from_dataset(root, "scape", ("mesh000", "mesh001")),
}


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("method, sets", [("zoomout", {}), ("snk", SNK_SETS)])
def test_turned_shapes_give_the_stored_error(case, method, sets, tmp_path, monkeypatch, request):
    root = None if case == "synthetic" else request.getfixturevalue("data_root")
    stored, turned = _errors(tmp_path, monkeypatch, CASES[case](root), method, sets)
    bound = ZOOMOUT_BOUND if method == "zoomout" else SNK_RELATIVE * stored + SNK_ABSOLUTE
    assert abs(turned - stored) <= bound, (stored, turned)
