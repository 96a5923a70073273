"""The per-point roof shape classifier f({p_i}) -> {y_i} (paper section 3.2).

A PointNet (shared per-point MLP, global max pool, per-point head) made aware of
local geometry, which plain PointNet lacks and roof shape depends on:
- an edge convolution on raw geometry: an MLP of (p_j - p_i, n_j - n_i) over the
  16 nearest neighbours, max-pooled (how normals turn across a neighbourhood is what
  tells a vault from a plane);
- a dilated max pool of the mixed features over a wider neighbourhood (like a
  second PointNet++ set-abstraction scale, without its sampling cost on CPU).
Neighbour indices come precomputed (features.sample_features, cKDTree) so a forward
pass is matrix products and gathers only. Inference runs FoldedRoofShapeNet: the same network in
eval mode with its batch norms folded into the linear layers, on oneDNN.
"""
from __future__ import annotations

from typing import Tuple

import torch
from torch import nn

from .features import N_FEATURES

N_CLASSES = 4
EDGE_OFFSET_SCALE = 10.0  # offsets arrive divided by XYZ_SCALE_M; bring 1-2 m offsets to ~1
PAD_POINTS = 64   # inference pads samples to a multiple: oneDNN builds primitives (~3 ms) for each new shape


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


def _fold(linear: nn.Linear, bn: nn.BatchNorm1d) -> Tuple[torch.Tensor, torch.Tensor]:
    """Weight and bias of linear followed by bn in eval mode, as one linear layer."""
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    return ((linear.weight * scale[:, None]).detach().contiguous(),
            ((linear.bias - bn.running_mean) * scale + bn.bias).detach().contiguous())


def _fold_mlp(seq: nn.Sequential):
    """(weight, bias) per Linear + BatchNorm1d + ReLU triple of an _mlp."""
    return [_fold(seq[i], seq[i + 1]) for i in range(0, len(seq), 3)]


def _max_over_neighbours(x: torch.Tensor) -> torch.Tensor:
    """amax over dim 2 of (B, N, K, C) by halving K: 3x faster than amax for narrow C on CPU."""
    while x.shape[2] > 1 and x.shape[2] % 2 == 0:
        half = x.shape[2] // 2
        x = torch.maximum(x[:, :, :half], x[:, :, half:])
    return x.amax(dim=2)


class FoldedRoofShapeNet:
    """RoofShapeNet's eval-mode forward with each Linear + BatchNorm1d folded into one linear layer
    and the layers run on oneDNN (torch's mkldnn tensors) where torch has it: 3x faster than its
    BLAS on these narrow layers (and OpenBLAS may not know the CPU). Logits match the module's to
    float32 rounding. Read-only once built: threads can share one."""

    def __init__(self, net: RoofShapeNet):
        self.mkldnn = bool(torch.backends.mkldnn.is_available() and torch.backends.mkldnn.enabled)
        with torch.no_grad():
            self.point, self.edge, self.mix, self.wide = (
                _fold_mlp(net.point_mlp), _fold_mlp(net.edge_mlp), _fold_mlp(net.mix), _fold_mlp(net.wide))
            (w1, b1), = _fold_mlp(net.head[0])
            c = self.wide[-1][0].shape[0]
            w_local, self.w_glob, w_point = w1.split([c, c, w1.shape[1] - 2 * c], dim=1)
            self.w_glob = self.w_glob.t().contiguous()
            # the global feature's product is taken once per sample and added before the ReLU
            self.head_first = [(torch.cat([w_local, w_point], dim=1).contiguous(), b1)]
            self.head_rest = _fold_mlp(net.head[2]) + [(net.head[3].weight.detach().contiguous(),
                                                   net.head[3].bias.detach().contiguous())]
        if self.mkldnn:
            for name in ("point", "edge", "mix", "wide", "head_first", "head_rest"):
                setattr(self, name, [(w.to_mkldnn(), b.to_mkldnn()) for w, b in getattr(self, name)])

    def _layers(self, layers, x: torch.Tensor, relu_last: bool = True) -> torch.Tensor:
        """Dense (R, C) through linear layers, ReLU after each (but the last if not relu_last)."""
        if self.mkldnn:
            x = x.to_mkldnn()
        for i, (w, b) in enumerate(layers):  # loop over layers
            x = torch._C._nn.mkldnn_linear(x, w, b) if self.mkldnn else torch.addmm(b, x, w.t())
            if relu_last or i < len(layers) - 1:
                x = torch.relu_(x)  # in place: 3x faster than a new mkldnn tensor
        return x.to_dense() if self.mkldnn else x

    def __call__(self, features: torch.Tensor, knn: torch.Tensor, knn_dilated: torch.Tensor) -> torch.Tensor:
        """As RoofShapeNet.forward in eval mode: features (B, N, C), knn (B, N, K), knn_dilated
        (B, N, Kd) -> logits (B, N, 4)."""
        n_points = features.shape[1]
        pad = -n_points % PAD_POINTS
        if pad:  # copies of the first point: the same global max, and one oneDNN primitive per padded size
            features, knn, knn_dilated = (torch.cat([t, t[:, :1].expand(-1, pad, -1)], dim=1)
                                          for t in (features, knn, knn_dilated))
        b, n, _ = features.shape
        offset = (torch.arange(b) * n).view(b, 1, 1)
        knn = (knn + offset).reshape(-1)
        dilated = (knn_dilated + offset).reshape(-1)
        point = self._layers(self.point, features.reshape(b * n, -1))
        geom = torch.cat([features[..., 0:3] * EDGE_OFFSET_SCALE, features[..., 3:6]], dim=-1).reshape(b * n, -1)
        edges = torch.index_select(geom, 0, knn).view(b * n, -1, geom.shape[-1]) - geom.unsqueeze(1)
        edge = self._layers(self.edge, edges.reshape(-1, geom.shape[-1]))
        edge = _max_over_neighbours(edge.view(b, n, -1, edge.shape[-1])).reshape(b * n, -1)
        mixed = self._layers(self.mix, torch.cat([point, edge], dim=-1))
        wide = torch.index_select(mixed, 0, dilated).view(b * n, -1, mixed.shape[-1]).amax(dim=1)
        local = self._layers(self.wide, torch.cat([mixed, wide], dim=-1))
        glob = local.view(b, n, -1).amax(dim=1, keepdim=True) @ self.w_glob
        y = self._layers(self.head_first, torch.cat([local, point], dim=-1), relu_last=False)
        y = torch.relu_(y.view(b, n, -1) + glob).reshape(b * n, -1)
        return self._layers(self.head_rest, y, relu_last=False).view(b, n, -1)[:, :n_points]


def count_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())
