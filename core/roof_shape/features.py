"""Per-point input features of the roof shape network, computed once per sample.

Roof shape is a property of local geometry, so the network sees features that
survive satellite noise: xyz centred on the sample and divided by a FIXED metric
scale (a slope stays a slope whatever the sample's extent), upward normals at a
small and a large neighbourhood, and colour with a presence flag.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
from scipy.spatial import cKDTree

from ..neighbourhood import smallest_eigenvalues
from ..parallel import knn_workers

# Channel order of SampleFeatures.features; stored in the model's JSON.
FEATURE_NAMES = ("x", "y", "z", "nx", "ny", "nz", "nx_large", "ny_large", "nz_large",
                 "red", "green", "blue", "rgb_present",
                 "nx_coarse", "ny_coarse", "nz_coarse", "variation_coarse", "z_above_coarse")
N_FEATURES = len(FEATURE_NAMES)
XYZ_SCALE_M = 15.0
K_SMALL = 16          # neighbours of the edge convolution and the small-scale normal
K_LARGE = 32          # neighbours of the large-scale normal and the dilated pooling
CHUNK = 100_000
COARSE_CELL_M = 1.5   # coarse level: one point per cell, k-NN there spans ~3-4 m of satellite noise
DILATION = 2          # every 2nd of the K_LARGE neighbours: 16 points reaching ~1.4x further
THINNING_CELL_M = 0.7  # the network sees one point per cell in plan (~2 /m2), in training and inference
THINNING_MIN_POINTS = 300
THINNING_TRAINING_CELLS_M = (0.5, 0.9)  # training roofs drawn at densities around it: robust to the source
THINNING_CELL_SHARES = (1.0, 0.8, 0.65, 0.5)  # finer cells tried for a cluster short of THINNING_MIN_POINTS
VARIATION_SCALE = 10.0  # surface variation (0..1/3) times this: 0..~3, like the other channels
HEIGHT_CLIP_M = 3.0     # height off the coarse plane clipped here: trees and smeared rims lie far off it
KNN_THREADS_MIN_POINTS = 50_000   # queries of fewer points on one thread: starting threads costs more


def _workers(n: int) -> int:
    """cKDTree threads of a query of n points (parallel.knn_workers: the task's share of the cores)."""
    return knn_workers() if n > KNN_THREADS_MIN_POINTS else 1


def thinning_cells(xyz: np.ndarray, cell_m: float = THINNING_CELL_M,
                   min_points: int = THINNING_MIN_POINTS) -> Tuple[np.ndarray, np.ndarray]:
    """(kept, owner): sorted indices of one point per occupied cell_m x cell_m cell in plan (the
    highest: walls and points smeared below a roof edge give way to the roof), and for every point
    the position in `kept` of its cell's point.

    Satellite clouds come at 2 to 20 points per m2, often with several heights at one spot (stereo
    noise, smeared edges): one point per cell gives the network the same density and context whatever
    the source, keeps neighbourhoods from collapsing onto one noisy spot, and bounds the cost. A small
    roof is thinned less (cells down to half the size) so that it keeps min_points: a house-sized
    dome needs its points to be told from a hip roof."""
    n = len(xyz)
    if cell_m <= 0 or n == 0:
        return np.arange(n), np.arange(n)
    xy = xyz[:, :2] - xyz[:, :2].min(axis=0)
    for cell_size in cell_m * np.array(THINNING_CELL_SHARES):  # loop over 4 cell sizes
        cell = np.floor(xy / cell_size).astype(np.int64)
        key = cell[:, 0] * (int(cell[:, 1].max()) + 1) + cell[:, 1]
        order = np.lexsort((-xyz[:, 2], key))   # highest first in each cell: the surface a DSM sees
        starts = np.flatnonzero(np.r_[True, key[order][1:] != key[order][:-1]])
        if len(starts) >= min_points:
            break
    first = np.zeros(n, bool)
    first[starts] = True
    group = np.empty(n, np.int64)
    group[order] = np.cumsum(first) - 1
    top = order[starts]
    by_index = np.argsort(top)
    rank = np.empty_like(by_index)
    rank[by_index] = np.arange(len(top))
    return top[by_index], rank[group]


def thin_to_density(xyz: np.ndarray, cell_m: float = THINNING_CELL_M,
                    min_points: int = THINNING_MIN_POINTS) -> np.ndarray:
    """The kept points of thinning_cells."""
    return thinning_cells(xyz, cell_m, min_points)[0]


@dataclass
class Neighbourhoods:
    """k-NN and normals of a whole cluster, computed once and shared by its overlapping tiles."""
    knn: np.ndarray        # (N, K_LARGE) int32, nearest first (self included)
    normals_small: np.ndarray  # (N, 3) from the K_SMALL nearest
    normals_large: np.ndarray  # (N, 3) from the K_LARGE nearest
    coarse: np.ndarray     # (N, 5): normal, surface variation and height above the plane, coarse level


@dataclass
class SampleFeatures:
    features: np.ndarray   # (N, N_FEATURES) float32
    knn: np.ndarray        # (N, K_SMALL) int64 into the sample
    knn_dilated: np.ndarray  # (N, K_LARGE // DILATION) int64 into the sample


def smallest_eigenpairs(cov: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Smallest eigenvalue (n,) and its unit eigenvector (n, 3) of symmetric 3x3 matrices (n, 3, 3),
    in closed form (trigonometric eigenvalue, then the largest cross product of two rows of
    cov - lambda I): 5x faster than LAPACK's per-matrix eigh. Isotropic matrices, with no such
    direction, give +z."""
    a11, a22, a33 = cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2]
    a12, a13, a23 = cov[:, 0, 1], cov[:, 0, 2], cov[:, 1, 2]
    lam, p = smallest_eigenvalues(cov, return_scale=True)
    d1, d2, d3 = a11 - lam, a22 - lam, a33 - lam
    # cross products of rows (0, 1), (0, 2), (1, 2) of cov - lambda I, written out (np.cross: 2x slower)
    cand = np.empty((len(cov), 3, 3))
    cand[:, 0, 0], cand[:, 0, 1], cand[:, 0, 2] = a12 * a23 - a13 * d2, a13 * a12 - d1 * a23, d1 * d2 - a12 * a12
    cand[:, 1, 0], cand[:, 1, 1], cand[:, 1, 2] = a12 * d3 - a13 * a23, a13 * a13 - d1 * d3, d1 * a23 - a12 * a13
    cand[:, 2, 0], cand[:, 2, 1], cand[:, 2, 2] = d2 * d3 - a23 * a23, a23 * a13 - a12 * d3, a12 * a23 - d2 * a13
    norm2 = np.einsum("nij,nij->ni", cand, cand)
    best = norm2.argmax(axis=1)
    top = norm2[np.arange(len(cand)), best]
    out = cand[np.arange(len(cand)), best] / np.sqrt(np.maximum(top, 1e-300))[:, None]
    out[top <= 1e-12 * np.maximum(p, 1e-300) ** 4] = (0.0, 0.0, 1.0)
    return lam, out


def _upward_normals(local: np.ndarray, points: np.ndarray, idx: np.ndarray,
                    k_small: int = K_SMALL) -> Tuple[np.ndarray, np.ndarray]:
    """Upward normals at `points` from the first k_small and from all of their neighbours idx (rows of
    indices into local, nearest first), with one gather: the small neighbourhood's moments are a
    prefix of the large one's."""
    n, k = idx.shape
    nb = local[idx] - points[:, None]   # offsets from the point: moments well conditioned without a mean pass
    first, rest = nb[:, :k_small], nb[:, k_small:]
    m2_small = np.matmul(first.transpose(0, 2, 1), first)  # matmul: 3x faster than einsum
    m2_large = m2_small + np.matmul(rest.transpose(0, 2, 1), rest)
    m1_small = first.sum(axis=1)
    m1_large = m1_small + rest.sum(axis=1)
    cov = np.concatenate([m2_small - m1_small[:, :, None] * m1_small[:, None, :] / k_small,
                          m2_large - m1_large[:, :, None] * m1_large[:, None, :] / k])
    normals = smallest_eigenpairs(cov)[1]
    normals *= np.where(normals[:, 2:3] < 0, -1.0, 1.0)
    return normals[:n], normals[n:]


def cluster_neighbourhoods(xyz: np.ndarray) -> Neighbourhoods:
    """One k-NN query and two normal estimates for all points of a cluster (or training roof)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    n = len(xyz)
    if n < 3:
        up = np.tile([0.0, 0.0, 1.0], (n, 1))
        coarse = np.column_stack([up, np.zeros((n, 2))])
        return Neighbourhoods(np.zeros((n, K_LARGE), np.int32) + np.arange(n, dtype=np.int32)[:, None], up, up,
                              coarse)
    local = xyz - xyz.mean(axis=0)  # well conditioned at UTM offsets
    k = min(K_LARGE, n)
    tree = cKDTree(local)
    knn = np.empty((n, K_LARGE), np.int32)
    normals_small = np.empty((n, 3))
    normals_large = np.empty((n, 3))
    for start in range(0, n, CHUNK):  # chunks bound memory on million-point clusters
        stop = min(start + CHUNK, n)
        _, idx = tree.query(local[start:stop], k=k, workers=_workers(n))
        idx = idx.reshape(stop - start, k)
        if k < K_LARGE:  # tiny clusters: repeat the farthest neighbour to keep shapes fixed
            idx = np.concatenate([idx, np.repeat(idx[:, -1:], K_LARGE - k, axis=1)], axis=1)
        knn[start:stop] = idx
        normals_small[start:stop], normals_large[start:stop] = _upward_normals(local, local[start:stop], idx)
    return Neighbourhoods(knn, normals_small, normals_large, coarse_geometry(local))


def coarse_geometry(local: np.ndarray) -> np.ndarray:
    """Normal, surface variation and height above the fitted plane at a coarse level (one point per
    COARSE_CELL_M cell, K_SMALL neighbours there), given to each point from its nearest coarse point:
    slope and curvature over several metres, where satellite noise averages out."""
    n = len(local)
    cell = np.floor((local[:, :2] - local[:, :2].min(axis=0)) / COARSE_CELL_M).astype(np.int64)
    _, first = np.unique(cell[:, 0] * (int(cell[:, 1].max()) + 1) + cell[:, 1], return_index=True)
    coarse = local[first]
    m = len(coarse)
    out = np.zeros((n, 5))
    out[:, 2] = 1.0
    if m < 3:
        return out
    k = min(K_SMALL, m)
    _, idx = cKDTree(coarse).query(coarse, k=k, workers=_workers(m))
    nb = coarse[idx.reshape(m, k)]
    mean = nb.mean(axis=1)
    nb = nb - mean[:, None]
    cov = np.matmul(nb.transpose(0, 2, 1), nb)
    lam, normal = smallest_eigenpairs(cov)
    normal *= np.where(normal[:, 2:3] < 0, -1.0, 1.0)
    variation = lam / np.maximum(np.trace(cov, axis1=1, axis2=2), 1e-12)
    _, near = cKDTree(coarse[:, :2]).query(local[:, :2], workers=_workers(n))
    out[:, 0:3] = normal[near]
    out[:, 3] = variation[near] * VARIATION_SCALE
    out[:, 4] = np.clip(np.einsum("ni,ni->n", local - mean[near], normal[near]), -HEIGHT_CLIP_M, HEIGHT_CLIP_M)
    return out


def sample_features(xyz: np.ndarray, rgb: Optional[np.ndarray], nbhd: Neighbourhoods,
                    sample: Optional[np.ndarray] = None,
                    xyz_scale_m: float = XYZ_SCALE_M) -> SampleFeatures:
    """Features of one sample (sorted indices `sample` into the cluster; None = all of it).

    Neighbours that fall outside the sample are replaced by the point itself, which
    neither max pooling nor an offset of zero can mistake for geometry.
    """
    n_all = len(xyz)
    sample = np.arange(n_all) if sample is None else np.asarray(sample, np.int64)
    pts = np.asarray(xyz, dtype=np.float64)[sample]
    n = len(pts)
    centre = np.array([pts[:, 0].mean(), pts[:, 1].mean(), np.median(pts[:, 2])])
    feats = np.zeros((n, N_FEATURES), np.float32)
    feats[:, 0:3] = (pts - centre) / xyz_scale_m
    feats[:, 3:6] = nbhd.normals_small[sample]
    feats[:, 6:9] = nbhd.normals_large[sample]
    feats[:, 13:18] = nbhd.coarse[sample]
    if rgb is not None:
        feats[:, 9:12] = np.asarray(rgb, np.float32)[sample]
        feats[:, 12] = 1.0
    glob = nbhd.knn[sample]
    if n == n_all:
        knn = glob.astype(np.int64)
    else:  # global neighbour ids -> positions in the sample (-1: outside), 10x faster than searchsorted
        pos = np.full(n_all, -1, np.int64)
        pos[sample] = np.arange(n)
        knn = pos[glob]
        knn = np.where(knn < 0, np.arange(n)[:, None], knn)
    return SampleFeatures(feats, np.ascontiguousarray(knn[:, :K_SMALL]),
                          np.ascontiguousarray(knn[:, ::DILATION][:, :K_LARGE // DILATION]))


def rotate_features_z(features: np.ndarray, angle_rad: np.ndarray, scale: np.ndarray,
                      shift: np.ndarray) -> np.ndarray:
    """Augmentation on a batch (B, N, C): rotation about z and uniform scale of xyz, xy shift.

    Neighbour indices stay valid: rotation about z and uniform scaling keep distances' order;
    normals rotate with xy and do not change under a uniform scale (slopes are kept).
    """
    out = features.copy()
    c = np.cos(angle_rad)[:, None]
    s = np.sin(angle_rad)[:, None]
    for cols in ((0, 1), (3, 4), (6, 7), (13, 14)):
        x = features[:, :, cols[0]]
        y = features[:, :, cols[1]]
        out[:, :, cols[0]] = c * x - s * y
        out[:, :, cols[1]] = s * x + c * y
    out[:, :, 0:3] *= scale[:, None, None]
    out[:, :, 0:2] += shift[:, None, :]
    return out
