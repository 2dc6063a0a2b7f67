"""Functional maps on numpy arrays: point map <-> functional map conversion, descriptor fits, ZoomOut.

Conventions: `C12` (k2 x k1) carries functions on shape 1 to shape 2; `p2p_21[j]` is the vertex of shape 1
matched to vertex j of shape 2; `evecs` are mass-orthonormal Laplacian eigenvectors (n, k).
"""

from __future__ import annotations

import numpy as np


def nn_query(ref: np.ndarray, query: np.ndarray, chunk: int = 512) -> np.ndarray:
    """Index of the nearest row of `ref` for each row of `query` (Euclidean).

    One float32 product per chunk of queries (cache-sized, buffer reused) gives each query its two
    best candidates, which are re-scored in float64: the answer of an exact float64 search unless
    float32 rounding reorders more than the top two, at about a third of the cost.
    """
    ref, query = np.asarray(ref, dtype=np.float64), np.asarray(query, dtype=np.float64)
    n1, k = ref.shape
    R_aug = np.empty((k + 1, n1), dtype=np.float32)  # [-2 r ; |r|^2]: one product gives |r|^2 - 2 q.r
    R_aug[:k] = (-2.0 * ref).T
    R_aug[k] = np.einsum("ij,ij->i", ref, ref)
    Q_aug = np.ones((len(query), k + 1), dtype=np.float32)
    Q_aug[:, :k] = query
    cand = np.empty((len(query), 2), dtype=np.int64)
    buf = np.empty((min(chunk, len(query)), n1), dtype=np.float32)
    for s in range(0, len(query), chunk):
        score = buf[:len(Q_aug[s:s + chunk])]
        np.matmul(Q_aug[s:s + chunk], R_aug, out=score)
        rows = np.arange(len(score))
        cand[s:s + chunk, 0] = first = score.argmin(1)
        if n1 > 1:
            score[rows, first] = np.inf
            cand[s:s + chunk, 1] = score.argmin(1)
        else:
            cand[s:s + chunk, 1] = first
    diff = ref[cand] - query[:, None, :]
    return cand[np.arange(len(cand)), np.argmin(np.einsum("qkd,qkd->qk", diff, diff), axis=1)]


def p2p_to_fm(p2p_21: np.ndarray, evecs1: np.ndarray, evecs2: np.ndarray, mass2: np.ndarray) -> np.ndarray:
    """C12 (k2 x k1) = Phi2^T M2 Phi1[p2p_21]: the functional map a point map induces."""
    return evecs2.T @ (mass2[:, None] * evecs1[p2p_21])


def fm_to_p2p(C12: np.ndarray, evecs1: np.ndarray, evecs2: np.ndarray) -> np.ndarray:
    """p2p_21 from C12: each vertex of 2 goes to the vertex of 1 whose row of Phi1 C12^T is nearest."""
    k2, k1 = C12.shape
    return nn_query(evecs1[:, :k1] @ C12.T, evecs2[:, :k2])


def zoomout(C12: np.ndarray, evecs1: np.ndarray, evecs2: np.ndarray, mass2: np.ndarray,
            k_final: int = 128, step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Spectral upsampling (Melzi et al. 2019) from C12's size to k_final; returns (C12, p2p_21)."""
    k = C12.shape[0]
    if k_final > min(evecs1.shape[1], evecs2.shape[1]):
        raise ValueError(f"ZoomOut to {k_final} needs {k_final} eigenvectors, have {evecs1.shape[1]} and {evecs2.shape[1]}")
    while k < k_final:
        p2p_21 = fm_to_p2p(C12, evecs1, evecs2)
        k = min(k + step, k_final)
        C12 = p2p_to_fm(p2p_21, evecs1[:, :k], evecs2[:, :k], mass2)
    return C12, fm_to_p2p(C12, evecs1, evecs2)


def multiplication_operator(f: np.ndarray, evecs: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """Phi^T M diag(f) Phi: multiplication by f in the reduced basis (k x k)."""
    return evecs.T @ ((mass * f)[:, None] * evecs)


def fit_descriptor_fmap(descr1: np.ndarray, descr2: np.ndarray,
                        evals1: np.ndarray, evecs1: np.ndarray, mass1: np.ndarray,
                        evals2: np.ndarray, evecs2: np.ndarray, mass2: np.ndarray,
                        w_descr: float = 1.0, w_lap: float = 1e-2, w_dcomm: float = 1e-1) -> np.ndarray:
    """C12 minimising descriptor preservation + Laplacian commutativity + descriptor commutativity.

    The energy is the one pyFM fits iteratively (same terms, same normalisation of the Laplacian
    term); it is quadratic in C12, so it is minimised exactly by one (k1 k2)-sized linear solve.
    """
    k1, k2 = evecs1.shape[1], evecs2.shape[1]
    A = evecs1.T @ (mass1[:, None] * descr1)  # (k1, p)
    B = evecs2.T @ (mass2[:, None] * descr2)  # (k2, p)
    # Unknown x = C12 in row-major order: x[i * k1 + j] = C12[i, j].
    H = np.kron(np.eye(k2), w_descr * (A @ A.T))
    rhs = w_descr * (B @ A.T).ravel()
    sq = np.square(evals1[None, :] - evals2[:, None])
    H[np.diag_indices_from(H)] += w_lap * (sq / np.linalg.norm(sq)).ravel()
    if w_dcomm:
        XX, YY, YX = np.zeros((k1, k1)), np.zeros((k2, k2)), np.zeros((k2 * k1, k2 * k1))
        for f1, f2 in zip(descr1.T, descr2.T):
            X, Y = multiplication_operator(f1, evecs1, mass1), multiplication_operator(f2, evecs2, mass2)
            XX += X @ X.T
            YY += Y.T @ Y
            YX += np.kron(Y, X)
        # ||C X - Y C||^2 = x^T (I (x) X X^T - Y (x) X - Y^T (x) X^T + Y^T Y (x) I) x, X and Y symmetric.
        H += w_dcomm * (np.kron(np.eye(k2), XX) - 2 * YX + np.kron(YY, np.eye(k1)))
    return np.linalg.solve(H, rhs).reshape(k2, k1)
