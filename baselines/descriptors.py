"""Spectral point descriptors: wave kernel (Aubry et al. 2011) and heat kernel (Sun et al. 2009) signatures."""

from __future__ import annotations

import numpy as np


def wks(evals: np.ndarray, evecs: np.ndarray, n: int = 100, variance: float = 7.0) -> np.ndarray:
    """(n_verts, n) WKS at log-spaced energies, each column scaled by its filter's total weight."""
    ev = np.maximum(evals[1:], 1e-12)  # the constant eigenpair carries no information
    log_ev = np.log(ev)
    sigma = variance * (log_ev[-1] - log_ev[0]) / n
    energies = np.linspace(log_ev[0] + 2 * sigma, log_ev[-1] - 2 * sigma, n)
    coefs = np.exp(-np.square(energies[:, None] - log_ev[None, :]) / (2 * sigma**2))  # (n, k-1)
    return (np.square(evecs[:, 1:]) @ coefs.T) / coefs.sum(1)[None, :]


def hks(evals: np.ndarray, evecs: np.ndarray, n: int = 100) -> np.ndarray:
    """(n_verts, n) HKS at times log-spaced over [4 ln10 / lambda_max, 4 ln10 / lambda_1], heat-trace scaled."""
    ev = np.maximum(evals[1:], 1e-12)
    times = np.geomspace(4 * np.log(10) / ev[-1], 4 * np.log(10) / ev[0], n)
    coefs = np.exp(-times[:, None] * ev[None, :])  # (n, k-1)
    return (np.square(evecs[:, 1:]) @ coefs.T) / coefs.sum(1)[None, :]


def normalise(descr: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """Each descriptor scaled to unit L2 norm under the mass matrix."""
    return descr / np.sqrt((mass[:, None] * descr**2).sum(0, keepdims=True))
