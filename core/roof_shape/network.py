"""The per-point roof shape classifier f({p_i}) -> {y_i} (paper section 3.2).

A PointNet (shared per-point MLP, global max pool, per-point head) made aware of
local geometry, which plain PointNet lacks and roof shape depends on:
- an edge convolution on raw geometry: an MLP of (p_j - p_i, n_j - n_i) over the
  16 nearest neighbours, max-pooled (how normals turn across a neighbourhood is what
  tells a vault from a plane);
- a dilated max pool of the mixed features over a wider neighbourhood (like a
  second PointNet++ set-abstraction scale, without its sampling cost on CPU).
Neighbour indices come precomputed (features.sample_features, cKDTree) so a forward
pass is matrix products and gathers only.
"""
from __future__ import annotations

import torch
from torch import nn

from .features import N_FEATURES

N_CLASSES = 4
EDGE_OFFSET_SCALE = 10.0  # offsets arrive divided by XYZ_SCALE_M; bring 1-2 m offsets to ~1


def _mlp(sizes):
    layers = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), nn.BatchNorm1d(b), nn.ReLU(inplace=True)]
    return nn.Sequential(*layers)


def _apply(seq: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """Run a per-point MLP on (..., C) by flattening the leading axes for BatchNorm1d."""
    shape = x.shape
    return seq(x.reshape(-1, shape[-1])).reshape(*shape[:-1], -1)


def _gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x (B, N, C), idx (B, N, K) -> (B, N, K, C)."""
    b, n, c = x.shape
    offset = (torch.arange(b, device=x.device) * n).view(b, 1, 1)
    return x.reshape(b * n, c)[(idx + offset).reshape(-1)].reshape(b, n, idx.shape[-1], c)


class RoofShapeNet(nn.Module):
    def __init__(self, n_features: int = N_FEATURES, width: int = 32, n_classes: int = N_CLASSES):
        super().__init__()
        w = width
        self.point_mlp = _mlp([n_features, w, w])
        self.edge_mlp = _mlp([6, w // 2, w // 2])
        self.mix = _mlp([w + w // 2, 2 * w])
        self.wide = _mlp([4 * w, 2 * w])
        self.head = nn.Sequential(
            _mlp([5 * w, 2 * w]), nn.Dropout(0.3), _mlp([2 * w, w]), nn.Linear(w, n_classes))

    def forward(self, features: torch.Tensor, knn: torch.Tensor, knn_dilated: torch.Tensor) -> torch.Tensor:
        """features (B, N, C), knn (B, N, K), knn_dilated (B, N, Kd) -> logits (B, N, 4)."""
        point = _apply(self.point_mlp, features)
        geom = torch.cat([features[..., 0:3] * EDGE_OFFSET_SCALE, features[..., 3:6]], dim=-1)
        edges = _gather(geom, knn) - geom.unsqueeze(2)
        edge = _apply(self.edge_mlp, edges).amax(dim=2)  # amax: no argmax indices, >10x faster on CPU
        mixed = _apply(self.mix, torch.cat([point, edge], dim=-1))
        wide = _gather(mixed, knn_dilated).amax(dim=2)
        local = _apply(self.wide, torch.cat([mixed, wide], dim=-1))
        glob = local.amax(dim=1, keepdim=True)
        b, n, c = local.shape
        if self.training:
            head_in = torch.cat([local, glob.expand_as(local), point], dim=-1)
            return self.head(head_in.reshape(b * n, -1)).reshape(b, n, -1)
        # Same first head layer, with the global feature's product taken once per sample, not per point.
        first = self.head[0][0]
        w_local, w_glob, w_point = first.weight.split([c, c, point.shape[-1]], dim=1)
        y = (torch.cat([local, point], dim=-1).reshape(b * n, -1) @ torch.cat([w_local, w_point], dim=1).t())
        y = (y.reshape(b, n, -1) + (glob @ w_glob.t()) + first.bias).reshape(b * n, -1)
        return self.head[1:](self.head[0][1:](y)).reshape(b, n, -1)


def count_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())
