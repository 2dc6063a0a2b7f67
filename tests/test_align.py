"""The ground-truth-free rigid alignment: `auto` keeps the data's orientation or the WKS fit, whichever
overlaps the target better, on FAUST_r training pairs where one of the two is far off."""

from __future__ import annotations

import numpy as np
import pytest

from eval.align import align_source, chamfer, rigid_rotation, rotation_angle


def test_chamfer_is_zero_on_itself_and_grows_with_a_turn():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(500, 3)) * [3.0, 1.0, 0.3]
    c, s = np.cos(0.5), np.sin(0.5)
    turn = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    assert chamfer(pts, pts) == 0.0
    assert chamfer(pts @ turn, pts) > 0.1  # measured 0.40
    assert chamfer(pts + 5.0, pts) < 1e-9  # centred: a translation costs nothing


@pytest.mark.parametrize("pair, choice", [
    (("tr_reg_003", "tr_reg_045"), "none"),  # the WKS map is flipped here: its rotation is 151 degrees off
    (("tr_reg_078", "tr_reg_079"), "wks"),   # shape 079 is stored turned by 113 degrees
])
def test_auto_alignment_avoids_the_bad_candidate(data_root, pair, choice):
    from eval import datasets as ds
    from protocols import get_protocol

    entry = get_protocol("faust")
    p = next(p for p in ds.all_pairs(entry, data_root, "train")[0] if (p.shape1, p.shape2) == pair)
    s1, s2 = ds.load_shape(entry, data_root, p.shape1), ds.load_shape(entry, data_root, p.shape2)
    truth = ds.pair_truth(entry, data_root, p)
    R_oracle = rigid_rotation(s2.verts_unit[truth["idx2"]], s1.verts_unit[truth["idx1"]])
    _, info_wks = align_source("wks", s1, s2, truth)
    aligned, info = align_source("auto", s1, s2, truth)
    assert np.allclose(info["align_wks_rotation"], info_wks["align_rotation"])  # the candidate it weighed
    R = np.asarray(info["align_rotation"])
    assert info["align_choice"] == choice
    assert np.allclose(aligned.verts_unit, s2.verts_unit @ R)
    # measured: 1.0 (003/045) and 20.7 (078/079) degrees from the oracle rotation, against 150.7 and 113.2
    # for the rejected candidate
    assert rotation_angle(R.T @ R_oracle) < 30
    rejected = np.eye(3) if choice == "wks" else np.asarray(info["align_wks_rotation"])
    assert rotation_angle(rejected.T @ R_oracle) > 90
