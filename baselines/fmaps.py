"""Functional maps on numpy arrays: point map <-> functional map conversion, descriptor fits, ZoomOut.

Conventions: `C12` (k2 x k1) carries functions on shape 1 to shape 2; `p2p_21[j]` is the vertex of shape 1
matched to vertex j of shape 2; `evecs` are mass-orthonormal Laplacian eigenvectors (n, k).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.linalg import solve_triangular

from eval.cache import cached
from snk.geometry import face_normals_areas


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


def farthest_points(verts: np.ndarray, n: int, start: int = 0) -> np.ndarray:
    """n vertex indices spread evenly over the shape: Euclidean farthest-point sampling from `start`
    (all vertices, in order, when the shape has no more than n)."""
    if n >= len(verts):
        return np.arange(len(verts))
    verts = np.asarray(verts, dtype=np.float64)
    sq = np.einsum("ij,ij->i", verts, verts)
    picked = np.empty(n, dtype=np.int64)
    picked[0] = nxt = start
    dist = np.full(len(verts), np.inf)
    for i in range(1, n):  # squared distances to the nearest pick so far
        np.minimum(dist, sq + sq[nxt] - 2.0 * (verts @ verts[nxt]), out=dist)
        picked[i] = nxt = int(np.argmax(dist))
    return picked


def zoomout(C12: np.ndarray, evecs1: np.ndarray, evecs2: np.ndarray, mass2: np.ndarray,
            k_final: int = 128, step: int = 1, samples: tuple[np.ndarray, np.ndarray] | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    """Spectral upsampling (Melzi et al. 2019) from C12's size to k_final; returns (C12, p2p_21).

    With `samples` = (S1, S2), vertex indices of each shape, the upsampling steps match only the samples
    (S2 to S1, C12 a least-squares fit on them), the sub-sampled acceleration of the ZoomOut paper; the
    returned map is still computed from the final C12 at full resolution.
    """
    k = C12.shape[0]
    if k_final > min(evecs1.shape[1], evecs2.shape[1]):
        raise ValueError(f"ZoomOut to {k_final} needs {k_final} eigenvectors, have {evecs1.shape[1]} and {evecs2.shape[1]}")
    if samples is not None:
        E1, E2 = evecs1[samples[0]], evecs2[samples[1]]
        Q, R = np.linalg.qr(E2[:, :k_final])  # the leading k columns of Q, R are the QR of E2[:, :k]
        while k < k_final:
            p2p_21_sub = fm_to_p2p(C12, E1, E2)
            k = min(k + step, k_final)
            C12 = solve_triangular(R[:k, :k], Q[:, :k].T @ E1[p2p_21_sub, :k])  # least squares on the samples
        return C12, fm_to_p2p(C12, evecs1, evecs2)
    while k < k_final:
        p2p_21 = fm_to_p2p(C12, evecs1, evecs2)
        k = min(k + step, k_final)
        C12 = p2p_to_fm(p2p_21, evecs1[:, :k], evecs2[:, :k], mass2)
    return C12, fm_to_p2p(C12, evecs1, evecs2)


def zoomout_samples(shape1, shape2, n: int) -> tuple[np.ndarray, np.ndarray] | None:
    """The `samples` argument of `zoomout` for n samples a shape (None, full resolution, for n = 0 or
    where neither shape has more than n vertices)."""
    if not n or max(shape1.n, shape2.n) <= n:
        return None

    def of(shape):  # cached per shape: each serves many pairs
        return cached("farthest-points", f"{shape.key}-{n}", lambda: {"idx": farthest_points(shape.verts_unit, n)},
                      expect={"idx": (min(n, shape.n),)})[0]["idx"].astype(np.int64)

    return of(shape1), of(shape2)


def multiplication_operator(f: np.ndarray, evecs: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """Phi^T M diag(f) Phi: multiplication by f in the reduced basis (k x k)."""
    return evecs.T @ ((mass * f)[:, None] * evecs)


def face_gradient_operator(verts: np.ndarray, faces: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """(G, normals, areas): G (3F x n) maps vertex values to per-face gradients, rows x, y, z per face."""
    v0, v1, v2 = (verts[faces[:, i]] for i in range(3))
    normals, areas = face_normals_areas(verts, faces)
    double_area = 2 * areas
    rows, cols, vals = [], [], []
    # grad of the hat function of corner i is n x (edge opposite i) / (2 A), the edge taken counter-clockwise
    for i, edge in enumerate((v2 - v1, v0 - v2, v1 - v0)):
        g = np.cross(normals, edge) / double_area[:, None]
        for axis in range(3):
            rows.append(3 * np.arange(len(faces)) + axis)
            cols.append(faces[:, i])
            vals.append(g[:, axis])
    G = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(3 * len(faces), len(verts)))
    return G, normals, areas


def orientation_operators(descr: np.ndarray, evecs: np.ndarray, verts: np.ndarray, faces: np.ndarray) -> list[np.ndarray]:
    """For each descriptor f, Phi^T (g -> <n x grad f, grad g>) Phi (k x k): these commute with C12
    when the map keeps orientation (Ren et al. 2018)."""
    G, normals, areas = face_gradient_operator(verts, faces)
    nf, p, k = len(faces), descr.shape[1], evecs.shape[1]
    grad_f = (G @ descr).reshape(nf, 3, p)
    rot = np.cross(normals[:, :, None], grad_f, axis=1) * areas[:, None, None]  # grad f turned 90 degrees in-plane
    grad_phi = (G @ evecs).reshape(nf, 3, k)
    phi_face = evecs[faces].mean(1)  # (F, k)
    # per descriptor: area * <n x grad f, grad phi_j> per face (F x k), then one product; an (F, p, k)
    # tensor at once would take 1.4 GB and 6 s at 60k vertices
    return [phi_face.T @ np.einsum("fd,fdj->fj", rot[:, :, i], grad_phi) for i in range(p)]


def commutativity_hessian(Xs: list[np.ndarray], Ys: list[np.ndarray]) -> np.ndarray:
    """H with x^T H x = sum_f ||C X_f - Y_f C||^2 for x = C (k2 x k1) in row-major order."""
    X, Y = np.stack(Xs), np.stack(Ys)
    k1, k2 = X.shape[1], Y.shape[1]
    XX = np.einsum("fij,fkj->ik", X, X)
    YY = np.einsum("fji,fjk->ik", Y, Y)
    YX = np.tensordot(Y, X, axes=(0, 0)).transpose(0, 2, 1, 3).reshape(k2 * k1, k2 * k1)  # sum_f Y_f (x) X_f
    YtXt = YX.reshape(k2, k1, k2, k1).transpose(2, 3, 0, 1).reshape(k2 * k1, k2 * k1)  # sum_f Y_f^T (x) X_f^T
    return np.kron(np.eye(k2), XX) - YX - YtXt + np.kron(YY, np.eye(k1))


def fit_descriptor_fmap(descr1: np.ndarray, descr2: np.ndarray,
                        evals1: np.ndarray, evecs1: np.ndarray, mass1: np.ndarray,
                        evals2: np.ndarray, evecs2: np.ndarray, mass2: np.ndarray,
                        w_descr: float = 1.0, w_lap: float = 1e-2, w_dcomm: float = 1e-1,
                        w_orient: float = 0.0, orient_ops: tuple | None = None,
                        mult_ops: tuple | None = None) -> np.ndarray:
    """C12 minimising descriptor preservation + Laplacian, descriptor and (optionally) orientation commutativity.

    Every term is quadratic in C12, so the minimum is one (k1 k2)-sized linear solve. Each term is
    scaled by the mean diagonal of its Hessian, so the weights compare terms of equal size.
    `orient_ops` = (list of k1 x k1, list of k2 x k2) orientation operators, one per descriptor;
    `mult_ops` the same for the descriptors' multiplication operators (computed here when not given).
    """
    k1, k2 = evecs1.shape[1], evecs2.shape[1]
    dim = k1 * k2
    A = evecs1.T @ (mass1[:, None] * descr1)  # (k1, p)
    B = evecs2.T @ (mass2[:, None] * descr2)  # (k2, p)
    # Unknown x = C12 in row-major order: x[i * k1 + j] = C12[i, j].
    H_descr = np.kron(np.eye(k2), A @ A.T)
    scale = np.trace(H_descr) / dim
    H = (w_descr / scale) * H_descr
    rhs = (w_descr / scale) * (B @ A.T).ravel()
    lap = np.square(evals1[None, :] - evals2[:, None]).ravel()
    H[np.diag_indices_from(H)] += (w_lap / lap.mean()) * lap
    if w_dcomm and mult_ops is None:
        mult_ops = ([multiplication_operator(f, evecs1, mass1) for f in descr1.T],
                    [multiplication_operator(f, evecs2, mass2) for f in descr2.T])
    terms = [(w_dcomm, list(zip(*mult_ops)) if w_dcomm else [])]
    if w_orient:
        terms.append((w_orient, list(zip(*orient_ops))))
    for w, ops in terms:
        if w and ops:
            Ht = commutativity_hessian([X for X, _ in ops], [Y for _, Y in ops])
            H += (w / (np.trace(Ht) / dim)) * Ht
    return np.linalg.solve(H, rhs).reshape(k2, k1)
