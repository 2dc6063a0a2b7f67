"""The differentiable functional-map layer: regularised fmap solve, soft point maps, fmaps from soft maps.

Conventions: C12 (k x k) carries functions on shape 1 to shape 2; Pi21 (n2 x n1) is the soft map whose
row j is a distribution over the vertices of shape 1 for vertex j of shape 2 (Phi2 C12 ~ Pi21 Phi1).
"""

from __future__ import annotations

import torch


def resolvent_mask(evals1: torch.Tensor, evals2: torch.Tensor, gamma: float = 0.5) -> torch.Tensor:
    """(k2, k1) resolvent commutativity mask (Ren et al. 2019), eigenvalues rescaled to max 1."""
    scale = torch.maximum(evals1.max(), evals2.max())
    e1, e2 = (evals1 / scale).pow(gamma)[None, :], (evals2 / scale).pow(gamma)[:, None]
    re = e2 / (e2**2 + 1) - e1 / (e1**2 + 1)
    im = 1 / (e2**2 + 1) - 1 / (e1**2 + 1)
    return re**2 + im**2


def solve_fmap(A1: torch.Tensor, A2: torch.Tensor, evals1: torch.Tensor, evals2: torch.Tensor,
               lam: float, mask: str = "laplacian", gamma: float = 0.5) -> torch.Tensor:
    """C12 = argmin ||C A1 - A2||^2 + lam ||mask . C||^2, one batched solve over the k2 rows.

    A1 (k1, p), A2 (k2, p) are spectral coefficients of the features. Row i solves
    (A1 A1^T + lam diag(mask_i)) c_i = A1 a2_i.
    """
    if mask == "laplacian":
        m = (evals2[:, None] - evals1[None, :]) ** 2
    elif mask == "resolvent":
        m = resolvent_mask(evals1, evals2, gamma)
    else:
        raise ValueError(f"unknown fmap mask {mask!r} (laplacian or resolvent)")
    AAt = A1 @ A1.T  # (k1, k1)
    lhs = AAt[None] + lam * torch.diag_embed(m)  # (k2, k1, k1)
    rhs = (A2 @ A1.T)[..., None]  # (k2, k1, 1)
    return torch.linalg.solve(lhs, rhs)[..., 0]


def soft_map(emb_query: torch.Tensor, emb_ref: torch.Tensor, tau: float, similarity: str = "cosine") -> torch.Tensor:
    """Row-softmax of similarities / tau: (n_query, n_ref), each row a distribution over ref vertices."""
    if similarity == "cosine":
        emb_query = torch.nn.functional.normalize(emb_query, dim=-1)
        emb_ref = torch.nn.functional.normalize(emb_ref, dim=-1)
    elif similarity != "inner":
        raise ValueError(f"unknown similarity {similarity!r} (cosine or inner)")
    return torch.softmax((emb_query / tau) @ emb_ref.T, dim=-1)


def fmap_from_soft(Pi21: torch.Tensor, evecs1: torch.Tensor, evecs2: torch.Tensor, mass2: torch.Tensor) -> torch.Tensor:
    """C12 = Phi2^T M2 Pi21 Phi1, the functional map a (soft) point map induces."""
    return evecs2.T @ (mass2[:, None] * (Pi21 @ evecs1))
