"""DiffusionNet (Sharp et al. 2022), compactly: learned-time spectral diffusion, gradient features, MLP."""

from __future__ import annotations

import torch
from torch import nn


class Ops:
    """The per-shape operators DiffusionNet needs, as tensors on one device."""

    def __init__(self, mass, evals, evecs, gradX, gradY):
        self.mass, self.evals, self.evecs, self.gradX, self.gradY = mass, evals, evecs, gradX, gradY


def diffuse(x: torch.Tensor, ops: Ops, t: torch.Tensor) -> torch.Tensor:
    """Heat diffusion of each channel for its own time t >= 0, in the spectral basis."""
    spec = ops.evecs.T @ (ops.mass[:, None] * x)  # (k, C)
    return ops.evecs @ (torch.exp(-ops.evals[:, None] * t.clamp(min=1e-8)[None, :]) * spec)


class GradientFeatures(nn.Module):
    """tanh(<grad x, A grad x>) per channel with A a learned complex-linear map (rotation-aware)."""

    def __init__(self, width: int):
        super().__init__()
        self.re = nn.Linear(width, width, bias=False)
        self.im = nn.Linear(width, width, bias=False)

    def forward(self, gx: torch.Tensor, gy: torch.Tensor) -> torch.Tensor:
        bx = self.re(gx) - self.im(gy)
        by = self.re(gy) + self.im(gx)
        return torch.tanh(gx * bx + gy * by)


class Block(nn.Module):
    def __init__(self, width: int, dropout: bool):
        super().__init__()
        self.time = nn.Parameter(torch.zeros(width))
        self.grad = GradientFeatures(width)
        layers: list[nn.Module] = []
        sizes = [3 * width, width, width, width]
        for i in range(3):
            if dropout and i > 0:
                layers.append(nn.Dropout(0.5))
            layers.append(nn.Linear(sizes[i], sizes[i + 1]))
            if i < 2:
                layers.append(nn.ReLU())
        self.mlp = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor, ops: Ops) -> torch.Tensor:
        xd = diffuse(x, ops, self.time)
        g = self.grad(sparse_mm(ops.gradX, xd), sparse_mm(ops.gradY, xd))
        return x + self.mlp(torch.cat([x, xd, g], dim=-1))


def sparse_mm(A: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    return torch.sparse.mm(A, x) if A.is_sparse or A.layout == torch.sparse_csr else A @ x


class DiffusionNet(nn.Module):
    """in -> width x blocks -> out, per vertex."""

    def __init__(self, c_in: int, c_out: int, width: int = 128, blocks: int = 4, dropout: bool = True):
        super().__init__()
        self.first = nn.Linear(c_in, width)
        self.blocks = nn.ModuleList(Block(width, dropout) for _ in range(blocks))
        self.last = nn.Linear(width, c_out)

    def forward(self, x: torch.Tensor, ops: Ops) -> torch.Tensor:
        x = self.first(x)
        for block in self.blocks:
            x = block(x, ops)
        return self.last(x)
