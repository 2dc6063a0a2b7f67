"""SNK's pieces, each against a property that a broken implementation would miss."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from eval.shapes import Shape
from eval.synthetic import make_shape
from snk.decoder import PrismDecoder, nearest_rotation
from snk.fmap import fmap_from_soft, soft_map, solve_fmap
from snk.geometry import interior_edges, vertex_normals
from snk.matcher import ABLATIONS, FAST_DEFAULTS, SNK_DEFAULTS, pair_arrays
from snk.optimize import shape_tensors
from snk.primo import primo_energy



@pytest.fixture(autouse=True, scope="module")
def float64():
    old = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(old)


@pytest.fixture(scope="module")
def blob():
    s = Shape("blob_00", *make_shape("blob_00")[:2])
    xyz = torch.tensor(s.verts_unit)
    faces = torch.tensor(s.faces)
    e = interior_edges(s.verts_unit, s.faces)
    edges = {k: torch.as_tensor(v) for k, v in e.items()}
    normals = torch.tensor(vertex_normals(s.verts_unit, s.faces))
    return s, xyz, faces, edges, normals


def random_rotations(n, rng):
    q = torch.tensor(rng.normal(size=(n, 4)))
    q = q / q.norm(dim=1, keepdim=True)
    w, x, y, z = q.T
    return torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], dim=1).reshape(n, 3, 3)


def test_interior_edges_cover_a_closed_mesh(blob):
    s, _, faces, edges, _ = blob
    assert len(edges["a"]) == 3 * len(faces) // 2  # closed surface: every edge is interior
    assert torch.all(edges["weight"] > 0)


def test_primo_zero_for_rigid_motions_positive_otherwise(blob):
    _, xyz, faces, edges, normals = blob
    rng = np.random.default_rng(0)
    nf = len(faces)
    eye = torch.eye(3).expand(nf, 3, 3)
    assert primo_energy(xyz, normals, eye, torch.zeros(nf, 3), edges).abs() < 1e-12
    R = random_rotations(1, rng).expand(nf, 3, 3)
    t = torch.tensor(rng.normal(size=3)).expand(nf, 3)
    assert primo_energy(xyz, normals, R, t, edges).abs() < 1e-10
    Rf = random_rotations(nf, rng)
    assert primo_energy(xyz, normals, Rf, torch.zeros(nf, 3), edges) > 1.0
    # a small per-face perturbation costs little, a large one much more
    small = nearest_rotation(eye + 0.01 * torch.tensor(rng.normal(size=(nf, 3, 3))))
    e_small = primo_energy(xyz, normals, small, torch.zeros(nf, 3), edges)
    assert 0 < e_small < 1e-2 * primo_energy(xyz, normals, Rf, torch.zeros(nf, 3), edges)


def test_procrustes_gives_rotations_and_finite_gradients():
    rng = np.random.default_rng(1)
    M = torch.tensor(rng.normal(size=(50, 3, 3)), requires_grad=True)
    R = nearest_rotation(M)
    eye = torch.eye(3).expand(50, 3, 3)
    assert torch.allclose(R.transpose(1, 2) @ R, eye, atol=1e-10)
    assert torch.allclose(torch.linalg.det(R), torch.ones(50), atol=1e-10)
    # nearest: no other rotation is closer
    others = random_rotations(50, rng)
    assert torch.all(((R - M) ** 2).sum((1, 2)) <= ((others - M) ** 2).sum((1, 2)) + 1e-12)
    # repeated singular values (identity, diag(2, 2, 1)) where the plain SVD backward is infinite
    for base in (torch.eye(3), torch.diag(torch.tensor([2.0, 2.0, 1.0]))):
        X = base.clone().requires_grad_(True)
        (nearest_rotation(X[None]) * torch.tensor(rng.normal(size=(1, 3, 3)))).sum().backward()
        assert torch.isfinite(X.grad).all()
    assert torch.autograd.gradcheck(nearest_rotation, (torch.tensor(rng.normal(size=(4, 3, 3)), requires_grad=True),))


def test_batched_fmap_solve_equals_per_row_least_squares():
    rng = np.random.default_rng(2)
    k, p, lam = 12, 40, 0.3
    A1, A2 = torch.tensor(rng.normal(size=(k, p))), torch.tensor(rng.normal(size=(k, p)))
    ev1, ev2 = torch.tensor(np.sort(rng.random(k)) * 5), torch.tensor(np.sort(rng.random(k)) * 5)
    C = solve_fmap(A1, A2, ev1, ev2, lam)
    for i in range(k):
        # row i: min ||c A1 - a2_i||^2 + lam sum_j (ev2_i - ev1_j)^2 c_j^2, as one stacked least squares
        D = torch.diag(torch.sqrt(lam * (ev2[i] - ev1) ** 2))
        lhs = torch.cat([A1.T, D])
        rhs = torch.cat([A2[i], torch.zeros(k)])
        c = torch.linalg.lstsq(lhs, rhs[:, None]).solution[:, 0]
        assert torch.allclose(C[i], c, atol=1e-9)
    Cr = solve_fmap(A1, A2, ev1, ev2, 100.0, mask="resolvent")
    assert Cr.shape == (k, k) and torch.isfinite(Cr).all() and not torch.allclose(Cr, C)


def test_soft_maps_are_row_stochastic_and_sharpen_with_tau():
    rng = np.random.default_rng(3)
    q, r = torch.tensor(rng.normal(size=(30, 8))), torch.tensor(rng.normal(size=(40, 8)))
    for sim in ("cosine", "inner"):
        P = soft_map(q, r, 0.07, sim)
        assert P.shape == (30, 40) and torch.allclose(P.sum(1), torch.ones(30)) and (P >= 0).all()
    assert soft_map(q, r, 0.01).max(1).values.mean() > soft_map(q, r, 1.0).max(1).values.mean()
    # a permutation soft map recovers the fmap of that permutation
    evecs = torch.linalg.qr(torch.tensor(rng.normal(size=(40, 6)))).Q * np.sqrt(40)
    perm = torch.tensor(rng.permutation(40))
    Pi = torch.eye(40)[perm]
    C = fmap_from_soft(Pi, evecs, evecs[perm], torch.full((40,), 1 / 40))
    assert torch.allclose(C, torch.eye(6), atol=1e-10)


def test_decoder_starts_near_rigid(blob):
    s, xyz, faces, _, _ = blob
    torch.manual_seed(0)
    cfg = dict(SNK_DEFAULTS)
    t = shape_tensors(pair_arrays(s, cfg), cfg, "cpu", torch.float64)
    dec = PrismDecoder().double()
    X3, R, _ = dec(t["xyz"], torch.zeros(512), t["ops"], t["faces"])
    diameter = (xyz.max(0).values - xyz.min(0).values).norm()
    assert (X3 - xyz).norm(dim=1).mean() < 0.05 * diameter  # at initialisation the source barely moves
    angles = torch.arccos(((R.diagonal(dim1=1, dim2=2).sum(1) - 1) / 2).clamp(-1, 1))
    assert angles.max() < 0.3


def test_ablations_change_exactly_what_they_name():
    from eval.matchers import get_matcher

    for name, (override, _) in ABLATIONS.items():
        cfg = get_matcher(name)["defaults"]
        changed = {k for k in cfg if cfg[k] != FAST_DEFAULTS[k]}
        assert changed == set(override), name
        assert set(cfg) == set(FAST_DEFAULTS), name
    assert {k for k in FAST_DEFAULTS if FAST_DEFAULTS.get(k) != SNK_DEFAULTS.get(k)} == {
        "coarse_verts", "lift_k", "iterations", "align", "zoomout_samples",
        "width", "latent_dim", "decoder_width", "decoder_feat", "decoder_mlp"}
    assert get_matcher("snk-no-primo")["defaults"]["w_primo"] == 0.0


def test_primo_weights_of_a_sliver_are_capped():
    """A near-zero-area face must not dominate PriMo (decimation can leave slivers)."""
    from eval.synthetic import make_shape

    verts, faces = make_shape("blob_00")[:2]
    plain = interior_edges(verts, faces)["weight"]
    assert plain.max() < 100 * np.median(plain)  # the cap does not bind on a well-shaped mesh
    v = verts.copy()
    f0 = faces[0]
    v[f0[2]] = 0.5 * (v[f0[0]] + v[f0[1]]) + 1e-9 * (v[f0[2]] - v[f0[0]])  # squash face 0 to a sliver
    w = interior_edges(v, faces)["weight"]
    assert np.isfinite(w).all() and w.max() <= 100 * np.median(w) + 1e-9


def test_restarts_keep_the_fit_with_the_lowest_loss_of_its_own():
    from eval.matchers import resolve_config
    from eval.shapes import Shape
    from eval.synthetic import make_shape
    from snk.matcher import fit_copies

    s1, s2 = (Shape(n, *make_shape(n)[:2]) for n in ("blob_00", "blob_02"))
    cfg = resolve_config("snk", {"iterations": 6, "coarse_verts": 300, "restarts": 3})
    res = fit_copies(s1, s2, cfg)
    losses = res["fit"]["info"]["restart_losses"]
    assert len(losses) == 3 and len(set(losses)) == 3  # three seeds, three different fits
    assert res["fit"]["info"]["restart_kept"] == int(np.argmin(losses))
    assert res["fit"]["info"]["best_loss"] == min(losses)
    single = fit_copies(s1, s2, {**cfg, "restarts": 1, "seed": cfg["seed"] + int(np.argmin(losses))})
    assert np.array_equal(single["fit"]["X3"], res["fit"]["X3"])  # the kept fit is that seed's own fit


def test_distortion_restarts_keep_the_map_of_lowest_distortion_and_stop_below_the_bar():
    """`restart_pick=distortion`: every seed's map is scored by the rows' own geodesic distortion, the
    lowest is kept and is that seed's own map; a bar the first map passes stops after one fit. (Without
    the final ZoomOut, which on this small pair sends every seed's fit to one map.)"""
    from eval.matchers import resolve_config
    from eval.shapes import Shape
    from eval.synthetic import make_shape
    from snk.matcher import map_distortion, match_snk

    s1, s2 = (Shape(n, *make_shape(n)[:2]) for n in ("blob_00", "blob_02"))
    cfg = resolve_config("snk", {"iterations": 6, "coarse_verts": 300, "restarts": 3, "restart_pick": "distortion",
                                 "zoomout_final": 30})
    out = match_snk(s1, s2, cfg)
    dist = out["info"]["restart_distortions"]
    assert len(dist) == 3 and len(out["info"]["restart_losses"]) == 3 and len(set(dist)) > 1
    kept = out["info"]["restart_kept"]
    assert kept == int(np.argmin(dist))
    assert map_distortion(out["p2p_21"], s1, s2) == dist[kept]
    single = match_snk(s1, s2, {**cfg, "restarts": 1, "seed": cfg["seed"] + kept})
    assert np.array_equal(single["p2p_21"], out["p2p_21"])
    assert single["info"]["restart_distortions"] == [dist[kept]]
    stopped = match_snk(s1, s2, {**cfg, "restart_above": max(dist[0], 1e-9) * 1.01})
    assert stopped["info"]["restart_distortions"] == [dist[0]]  # the first map is under the bar: one fit
    with pytest.raises(ValueError, match="restart_pick"):
        match_snk(s1, s2, {**cfg, "restart_pick": "truth"})
    with pytest.raises(ValueError, match="needs restart_pick=distortion"):
        match_snk(s1, s2, {**cfg, "restart_pick": "objective", "restart_above": 0.05})


def test_shape_tensors_copy_read_only_eigenpairs(blob):
    """The shapes' memoised eigenpairs are read-only: the fit's tensors must own their memory, with no
    warning about aliasing an unwritable array."""
    import warnings

    s = blob[0]
    cfg = dict(SNK_DEFAULTS)
    arrays = pair_arrays(s, cfg)
    assert not arrays["evecs"].flags.writeable  # as the eigenpair memo hands them out
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t = shape_tensors(arrays, cfg, "cpu", torch.float64)
    t["evecs"][0, 0] += 1.0
    assert t["evecs"][0, 0] != arrays["evecs"][0, 0]


def test_the_fits_own_turn_undoes_a_turned_start():
    """`pose_lr`: a source turned by 30 degrees about y against a copy of itself is turned back by the
    fit's own rotation, about that axis; an unturned source stays near the identity. Measured at 60
    iterations on 200-vertex copies: 23.7 and 4.0 degrees."""
    from eval.align import rotated, rotation_angle
    from eval.matchers import resolve_config
    from snk.matcher import fit_copies

    a = np.deg2rad(30.0)
    Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    s = Shape("blob_00", *make_shape("blob_00")[:2])
    cfg = resolve_config("snk", {"iterations": 60, "coarse_verts": 200, "pose_lr": 0.02, "align": "none"})
    turned = fit_copies(s, rotated(s, Ry), cfg)["fit"]["info"]
    still = fit_copies(s, s, cfg)["fit"]["info"]
    Q = np.array(turned["pose_rotation"])
    assert rotation_angle(Ry @ Q) < 12.0 and turned["pose_turn_deg"] > 15.0  # back towards the copy
    assert still["pose_turn_deg"] < 10.0
    assert "pose_rotation" not in fit_copies(s, s, {**cfg, "pose_lr": 0.0, "iterations": 2})["fit"]["info"]
