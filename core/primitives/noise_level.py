"""The noise of a cloud's roofs, measured on the points, so that RANSAC thresholds made for
satellite stereo (0.1-0.35 m left after the paper's smoothing) tighten for cleaner clouds such as
airborne lidar (0.01-0.05 m) and widen for wavier ones. With satellite thresholds a lidar roof's
dormers, chimneys and mansard bands fall inside one plane's band and are never modelled; a roof
bent by correlated noise under a wide matching window falls apart into strips along its bends.

The noise is the spread about the dominant plane of roof patches 12 m across, not the roughness of
a k-NN neighbourhood: smoothing leaves satellite roofs locally smooth but wavy over metres, and
that waviness is what a threshold must accept.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial import cKDTree

from ..thresholds import WALL_SLOPE_DEG
from .parameters import RansacParameters

NOMINAL_NOISE_M = 0.06   # the default thresholds hold for roofs at least this noisy (patch estimate) ...
WIDEN_NOISE_M = 0.12     # ... and at most this (Pleiades-like stereo); wavier roofs (a wide matching
#                          window and correlated noise: 0.18 m) widen them, or RANSAC follows each bend
MIN_THRESHOLD_FACTOR = 0.3  # a lidar-clean cloud: threshold 0.15 m of 0.5 m
MAX_THRESHOLD_FACTOR = 2.0  # the widest: threshold 1 m, about a storey's parapet
PATCH_M = 12.0               # plan patch of one noise estimate: a face or two, wider than smoothing
MIN_PATCH_POINTS = 10        # fewer points give no noise estimate
SAMPLE_NEIGHBOURS = 24       # minimal sets: a seed and two of its k nearest in plan
MAD_TO_SIGMA = 1.4826        # a normal distribution's sigma over its median absolute deviation
BAND_SIGMAS = 2.5            # the inlier band is this many sigma of its own inliers ...
BAND_SETTLED_SHARE = 0.02    # ... until it changes by less than this share
MIN_BAND_M = 1e-3


def dominant_plane_noise_m(xyz: np.ndarray, rng: np.random.Generator, hypotheses: int = 256,
                           sample_points: int = 3000, start_m: float = 0.05, max_m: float = 1.0,
                           rounds: int = 12) -> float:
    """Robust spread (1.4826 x MAD) of a roof patch's points about its dominant plane.

    The inlier band starts narrow and is set to 2.5 sigma of its own inliers until it settles:
    a band narrower than the noise holds uniformly spread residuals and widens the next round, a
    wider one shrinks, so neighbouring faces never widen it the way a fixed wide band would.
    NaN for fewer than 10 points or no roof-like plane.
    """
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    if len(xyz) > sample_points:
        xyz = xyz[rng.choice(len(xyz), sample_points, replace=False)]
    if len(xyz) < MIN_PATCH_POINTS:
        return float("nan")
    xyz = xyz - xyz.mean(axis=0)
    # Minimal sets from a seed and two of its plan neighbours: most fall on one face.
    seeds = rng.integers(0, len(xyz), hypotheses)
    k = min(SAMPLE_NEIGHBOURS, len(xyz))
    _, nb = cKDTree(xyz[:, :2]).query(xyz[seeds, :2], k=k)
    pick = nb[np.arange(hypotheses)[:, None], rng.integers(1, k, (hypotheses, 2))]
    a, b, c = xyz[seeds], xyz[pick[:, 0]], xyz[pick[:, 1]]
    normal = np.cross(b - a, c - a)
    length = np.linalg.norm(normal, axis=1)
    ok = length > 1e-9
    normal, a = normal[ok] / length[ok, None], a[ok]
    roof = np.abs(normal[:, 2]) >= np.cos(np.radians(WALL_SLOPE_DEG))
    if not roof.any():
        return float("nan")
    normal, a = normal[roof], a[roof]
    offset = -np.einsum("hi,hi->h", normal, a)
    distance = np.abs(xyz @ normal.T + offset)  # (points, hypotheses)
    band, sigma = start_m, float("nan")
    for _ in range(rounds):
        inliers = distance[:, np.argmax((distance <= band).sum(axis=0))] <= band
        for _ in range(2):  # the minimal set's plane is tilted by the noise: refit on the band
            if np.count_nonzero(inliers) < MIN_PATCH_POINTS:
                return sigma
            centre = xyz[inliers].mean(axis=0)
            normal = np.linalg.svd(xyz[inliers] - centre, full_matrices=False)[2][2]
            residual = (xyz - centre) @ normal
            inliers = np.abs(residual) <= band
        r = residual[inliers]
        sigma = MAD_TO_SIGMA * float(np.median(np.abs(r - np.median(r))))
        new_band = min(BAND_SIGMAS * sigma, max_m)
        if abs(new_band - band) <= BAND_SETTLED_SHARE * band:
            break
        band = max(new_band, MIN_BAND_M)
    return sigma


def lexicographic_keys(rows: np.ndarray) -> np.ndarray:
    """One int64 per row of small non-negative-offset ints, ordered as the rows are lexicographically
    (np.unique of the keys numbers the rows as np.unique(rows, axis=0) does, many times faster)."""
    rows = rows - rows.min(axis=0)
    key = np.zeros(len(rows), np.int64)
    for column, size in zip(rows.T, rows.max(axis=0) + 1):
        key = key * size + column
    return key


def roof_noise_m(xyz: np.ndarray, cluster_id: np.ndarray, seed: int = 0, patch_m: float = PATCH_M,
                 patches: int = 64, min_points: int = 50) -> float:
    """Median dominant-plane noise over the `patches` fullest patch_m x patch_m plan cells of the
    buildings (cluster_id >= 0; a cell holds one building's points); NaN when none has min_points.
    One figure per tile, since a tile comes from one sensor; patches rather than whole buildings,
    so a large complex roof gives faces, not a compromise plane."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    cluster_id = np.asarray(cluster_id).reshape(-1)
    keep = np.flatnonzero(np.isfinite(xyz).all(axis=1) & (cluster_id >= 0))
    if len(keep) == 0:
        return float("nan")
    cell = np.floor(xyz[keep, :2] / patch_m).astype(np.int64)
    _, patch, counts = np.unique(lexicographic_keys(np.c_[cluster_id[keep], cell]), return_inverse=True,
                                 return_counts=True)
    order = np.argsort(patch.reshape(-1), kind="stable")
    groups = np.split(keep[order], np.cumsum(counts)[:-1])
    rng = np.random.default_rng(seed)
    fullest = [i for i in np.argsort(-counts, kind="stable")[:patches] if counts[i] >= min_points]
    noise = [dominant_plane_noise_m(xyz[groups[i]], rng) for i in fullest]
    noise = [n for n in noise if np.isfinite(n)]
    return float(np.median(noise)) if noise else float("nan")


def thresholds_for_noise(params: RansacParameters, noise_m: float) -> RansacParameters:
    """params with the distance threshold, sigma_dis and plane MSE limit scaled with the roofs' noise:
    down for roofs less noisy than NOMINAL_NOISE_M (not below MIN_THRESHOLD_FACTOR), up for roofs
    noisier than WIDEN_NOISE_M (not above MAX_THRESHOLD_FACTOR); unchanged in between and for NaN."""
    if not np.isfinite(noise_m):
        return params
    factor = float(np.clip(noise_m / NOMINAL_NOISE_M, MIN_THRESHOLD_FACTOR, 1.0)) * \
        float(np.clip(noise_m / WIDEN_NOISE_M, 1.0, MAX_THRESHOLD_FACTOR))
    if factor == 1.0:
        return params
    return replace(params, distance_threshold_m=params.distance_threshold_m * factor,
                   sigma_dis_m=params.sigma_dis_m * factor, max_plane_mse_m2=params.max_plane_mse_m2 * factor ** 2)


def parameters_for_cloud(params: RansacParameters, xyz: np.ndarray, cluster_id: np.ndarray,
                         roof_shape: np.ndarray, seed: int = 0):
    """(params tightened by thresholds_for_noise, the measured roof noise in metres) for a cloud's
    building points labelled with a roof shape (0-3), the way "Fit roof primitives" adapts them."""
    roof = np.where(np.asarray(roof_shape).reshape(-1) <= 3, np.asarray(cluster_id).reshape(-1), -1)
    noise = roof_noise_m(xyz, roof, seed=seed)
    return thresholds_for_noise(params, noise), noise
