"""The prism decoder: per-face rigid motions from DiffusionNet features, and the ablations' decoders."""

from __future__ import annotations

import torch
from torch import nn

from .diffusion_net import DiffusionNet, Ops


class Procrustes(torch.autograd.Function):
    """Nearest rotation R = U diag(1, 1, det(U V^T)) V^T of each 3 x 3 matrix.

    The backward pass is the polar-factor derivative, whose only denominators are sums of signed
    singular values: finite at repeated singular values, where the generic SVD backward is not.
    """

    @staticmethod
    def forward(ctx, M):
        U, S, Vh = torch.linalg.svd(M)
        d = torch.sign(torch.linalg.det(U) * torch.linalg.det(Vh))
        d = torch.where(d == 0, torch.ones_like(d), d)
        signs = torch.stack([torch.ones_like(d), torch.ones_like(d), d], dim=-1)
        U = U * signs[..., None, :]
        ctx.save_for_backward(U, S * signs, Vh)
        return U @ Vh

    @staticmethod
    def backward(ctx, G):
        U, s, Vh = ctx.saved_tensors
        V = Vh.transpose(-1, -2)
        gamma = U.transpose(-1, -2) @ G @ V
        denom = s[..., :, None] + s[..., None, :]
        denom = torch.where(denom.abs() < 1e-8, torch.full_like(denom, 1e-8), denom)
        Y = (gamma - gamma.transpose(-1, -2)) / denom
        return U @ Y @ Vh


def nearest_rotation(M: torch.Tensor) -> torch.Tensor:
    return Procrustes.apply(M)


def faces_to_vertices(per_face: torch.Tensor, faces: torch.Tensor, n: int) -> torch.Tensor:
    """Plain mean over incident faces of per-face-corner positions (F, 3, 3) -> (n, 3)."""
    out = torch.zeros(n, 3, dtype=per_face.dtype, device=per_face.device)
    out.index_add_(0, faces.reshape(-1), per_face.reshape(-1, 3))
    count = torch.zeros(n, dtype=per_face.dtype, device=per_face.device)
    count.index_add_(0, faces.reshape(-1), torch.ones(faces.numel(), dtype=per_face.dtype, device=per_face.device))
    return out / count[:, None]


class PrismDecoder(nn.Module):
    """xyz ++ latent -> DiffusionNet -> per-face mean -> MLP feat-m-m-m/2-12 -> rotation + translation
    (m = 512 in the public decoder).

    The 3 x 3 block is read as an offset from the identity (I + M), so that the decoder starts close
    to the identity deformation; translations start near zero.
    """

    def __init__(self, latent: int = 512, width: int = 128, blocks: int = 4, feat: int = 512, dropout: bool = True,
                 mlp: int = 512):
        super().__init__()
        self.core = DiffusionNet(3 + latent, feat, width, blocks, dropout)
        self.mlp = nn.Sequential(nn.Linear(feat, mlp), nn.ReLU(), nn.Linear(mlp, mlp), nn.ReLU(),
                                 nn.Linear(mlp, mlp // 2), nn.ReLU(), nn.Linear(mlp // 2, 12))

    def forward(self, xyz: torch.Tensor, latent: torch.Tensor, ops: Ops, faces: torch.Tensor):
        per_vertex = self.core(torch.cat([xyz, latent[None].expand(len(xyz), -1)], dim=-1), ops)
        h = self.mlp(per_vertex[faces].mean(1))  # (F, 12)
        R = nearest_rotation(h[:, :9].reshape(-1, 3, 3) + torch.eye(3, dtype=h.dtype, device=h.device))
        t = h[:, 9:]
        moved = xyz[faces] @ R + t[:, None, :]  # x' = x R + t for each corner of each face
        return faces_to_vertices(moved, faces, len(xyz)), R, t


class OffsetDecoder(nn.Module):
    """Ablations: per-vertex displacement from an MLP or a DiffusionNet on xyz ++ latent."""

    def __init__(self, kind: str, latent: int = 512, width: int = 128, blocks: int = 4, dropout: bool = True):
        super().__init__()
        self.kind = kind
        if kind == "diffusionnet":
            self.net = DiffusionNet(3 + latent, 3, width, blocks, dropout)
        elif kind == "mlp":
            self.net = nn.Sequential(nn.Linear(3 + latent, 512), nn.ReLU(), nn.Linear(512, 512), nn.ReLU(),
                                     nn.Linear(512, 256), nn.ReLU(), nn.Linear(256, 3))
        else:
            raise ValueError(f"unknown decoder {kind!r} (prism, diffusionnet or mlp)")

    def forward(self, xyz: torch.Tensor, latent: torch.Tensor, ops: Ops, faces: torch.Tensor):
        x = torch.cat([xyz, latent[None].expand(len(xyz), -1)], dim=-1)
        offset = self.net(x, ops) if self.kind == "diffusionnet" else self.net(x)
        return xyz + offset, None, None
