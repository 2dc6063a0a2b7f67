"""PriMo deformation energy (Botsch et al. 2006) over interior edges, and ARAP for the ablation."""

from __future__ import annotations

import torch

# <a, b> of two bilinear patches from their corner values: weights 2^-(|i-k| + |j-l|) / 9, corners
# ordered (a, +h), (a, -h), (b, +h), (b, -h): i indexes the edge end, j the side of the prism.
_CORNERS = [(0, 0), (0, 1), (1, 0), (1, 1)]
PATCH_WEIGHTS = torch.tensor([[2.0 ** -(abs(i - k) + abs(j - l)) for k, l in _CORNERS] for i, j in _CORNERS]) / 9


def primo_energy(xyz: torch.Tensor, normals: torch.Tensor, R: torch.Tensor, t: torch.Tensor, edges: dict,
                 h: float = 0.02) -> torch.Tensor:
    """E = sum over interior edges of w_ab * <d, d>, d the gap between the two prisms' side faces.

    Each face f moves rigidly (x -> x R_f + t_f), and so does its prism, built on the *per-vertex*
    normals of the undeformed shape: a corner p +- h n of face f moves to (p +- h n) R_f + t_f, so the
    gap at a corner is (p +- h n)(R_f - R_g) + (t_f - t_g).
    """
    a, b, f, g = edges["a"], edges["b"], edges["f"], edges["g"]
    base = torch.stack([xyz[a] + h * normals[a], xyz[a] - h * normals[a],
                        xyz[b] + h * normals[b], xyz[b] - h * normals[b]], dim=1)  # (E, 4, 3)
    d = base @ (R[f] - R[g]) + (t[f] - t[g])[:, None, :]
    K = PATCH_WEIGHTS.to(d)
    per_edge = torch.einsum("eic,ik,ekc->e", d, K, d)
    return (edges["weight"] * per_edge).sum()


def arap_energy(xyz: torch.Tensor, deformed: torch.Tensor, edge_index: torch.Tensor) -> torch.Tensor:
    """As-rigid-as-possible energy with per-vertex best-fit rotations (held fixed for the gradient)."""
    i, j = edge_index
    e0, e1 = xyz[i] - xyz[j], deformed[i] - deformed[j]
    cov = torch.zeros(len(xyz), 3, 3, dtype=xyz.dtype, device=xyz.device)
    cov.index_add_(0, i, e0[:, :, None] * e1[:, None, :])
    from .decoder import nearest_rotation

    with torch.no_grad():
        R = nearest_rotation(cov + 1e-9 * torch.eye(3, dtype=xyz.dtype, device=xyz.device))
    return ((e1 - (e0[:, None, :] @ R[i])[:, 0]) ** 2).sum()
