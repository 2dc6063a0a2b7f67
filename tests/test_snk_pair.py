"""SNK end to end on a small built-in pair: the loss falls and the map beats ZoomOut's on that pair.

Measured with 40 iterations: seed 0 gives error 1.73 x100 on blob_00,blob_02 here (loss 94.2 -> 22.5)
and 3.29 on the CI machine; seeds 0-16 here give 0.07 to 3.92. The fit is chaotic in float rounding
(CPU, thread count), so the bound is ZoomOut's error on the same pair (4.18), with that spread
under it.
"""

from __future__ import annotations

from eval import store
from eval.runner import execute, plan_run


def test_snk_reduces_loss_and_matches_well(tmp_path):
    plan = plan_run("synthetic", "snk-faithful", pair="blob_00,blob_02", sets={"iterations": 40}, out=tmp_path)
    summary = execute(plan, progress=False)
    assert summary["pairs_ok"] == 1, store.load_rows(plan.rdir)[0].get("error")
    row = store.load_rows(plan.rdir)[0]
    curve = row["info"]["loss_curve"]["total"]
    assert len(curve) == 40 and row["info"]["iterations"] == 40
    assert min(curve) < 0.4 * curve[0]
    assert set(row["info"]["loss_curve"]) == {"total", "mse", "fmap", "cycle", "primo"}
    assert summary["mean_error_x100"] < 4.18
    X3 = store.load_arrays(plan.rdir, row["pair_id"])["X3"]
    assert X3.shape == (row["n2"], 3)
    assert row["align"] == "none"  # the synthetic set is pre-aligned, so the protocol default is none


def test_checkpoint_resume_gives_the_uninterrupted_result(tmp_path):
    """An SNK pair stopped part-way continues from its checkpoint to the same outputs."""
    from eval.matchers import resolve_config
    from eval.shapes import Shape
    from eval.synthetic import make_shape
    from snk.matcher import pair_arrays

    s1, s2 = (Shape(n, *make_shape(n)[:2]) for n in ("blob_00", "blob_02"))
    cfg = resolve_config("snk-faithful", {"iterations": 12, "align": "none", "width": 32, "decoder_width": 32})
    a1, a2 = pair_arrays(s1, cfg), pair_arrays(s2, cfg)
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # multi-threaded reductions are not bitwise repeatable
    try:
        _compare_resume(a1, a2, cfg, tmp_path)
    finally:
        torch.set_num_threads(threads)


def _compare_resume(a1, a2, cfg, tmp_path):
    import numpy as np

    from snk.optimize import fit_pair

    whole = fit_pair(a1, a2, cfg, progress=False)
    ckpt = tmp_path / "snk.pt"
    fit_pair(a1, a2, {**cfg, "iterations": 7}, progress=False, checkpoint=ckpt, checkpoint_every=3)  # "killed" after 7
    resumed = fit_pair(a1, a2, cfg, progress=False, checkpoint=ckpt, checkpoint_every=3)
    assert resumed["info"]["iterations"] == 12
    np.testing.assert_allclose(resumed["info"]["loss_curve"]["total"], whole["info"]["loss_curve"]["total"], rtol=1e-5)
    np.testing.assert_allclose(resumed["X3"], whole["X3"], atol=1e-5)


def test_stage_seconds_cover_every_iteration():
    """The per-stage seconds stored in a row add up to (nearly) the iterations' wall time."""
    from eval.matchers import resolve_config
    from eval.shapes import Shape
    from eval.synthetic import make_shape
    from snk.matcher import pair_arrays
    from snk.optimize import fit_pair

    s1, s2 = (Shape(n, *make_shape(n)[:2]) for n in ("blob_00", "blob_02"))
    cfg = resolve_config("snk-faithful", {"iterations": 3, "width": 16, "decoder_width": 16})
    info = fit_pair(pair_arrays(s1, cfg), pair_arrays(s2, cfg), cfg, progress=False)["info"]
    # Measured 0.99 of the loop (machine busy); leaving out one of the three iterations gives at most about 0.7.
    assert 0.85 * info["loop_s"] <= sum(info["stage_s"].values()) <= info["loop_s"]
