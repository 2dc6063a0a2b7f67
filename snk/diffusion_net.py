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


class BitDropout(nn.Module):
    """Dropout with p = 0.5 whose mask comes from the bits of random 32-bit integers: one draw per 32
    entries. `nn.Dropout` draws one Bernoulli variate per entry, which took 16 % of an SNK iteration on
    500-vertex copies (docs/experiments.md); the masks have the same distribution."""

    SHIFTS = torch.arange(32, dtype=torch.int64)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training:
            return x
        n = x.numel()
        words = torch.randint(0, 2**32, ((n + 31) // 32,), dtype=torch.int64, device=x.device)
        bits = (words[:, None] >> self.SHIFTS.to(x.device)) & 1
        mask = bits.reshape(-1)[:n].reshape(x.shape).to(x.dtype)
        return x * (2.0 * mask)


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
                layers.append(BitDropout())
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
