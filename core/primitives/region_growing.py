"""Region growing on normals, the PCL-style baseline the paper compares its RANSAC with.

As pcl::RegionGrowing: seeds in order of increasing curvature; a region takes a neighbour whose
normal is within the angle threshold of the current seed's normal, and a taken neighbour becomes a
seed itself when its curvature is below the curvature threshold. Regions smaller than min_points are
dropped. 'loose' thresholds under-segment noisy clouds, 'strict' ones over-segment (the paper's Fig. 9).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..neighbourhood import local_covariance, surface_variation


@dataclass(frozen=True)
class RegionGrowingThresholds:
    angle_deg: float
    curvature: float
    neighbours: int = 30


LOOSE = RegionGrowingThresholds(angle_deg=12.0, curvature=0.10)
STRICT = RegionGrowingThresholds(angle_deg=6.0, curvature=0.05)


def region_growing(xyz: np.ndarray, thresholds: RegionGrowingThresholds, min_points: int = 30,
                   normals: np.ndarray = None, max_seconds: float = 10.0) -> np.ndarray:
    """Region label per point (-1 = in no region of min_points or more); breadth-first, vectorised per front."""
    n = len(xyz)
    labels = np.full(n, -1, np.int64)
    if n < 3:
        return labels
    k = int(min(thresholds.neighbours, n))
    evals, evecs = local_covariance(xyz, k)
    if normals is None:
        normals = evecs[:, :, 0]
    curvature = surface_variation(evals)
    normals = np.nan_to_num(normals)
    _, knn = cKDTree(xyz).query(xyz, k=k)
    knn = np.asarray(knn).reshape(n, k)
    cos_min = np.cos(np.radians(thresholds.angle_deg))
    order = np.argsort(curvature, kind="stable")
    deadline = time.monotonic() + max_seconds
    region, cursor = 0, 0  # cursor: position in the curvature order of the next seed
    while time.monotonic() < deadline:
        free = np.flatnonzero(labels[order[cursor:]] == -1)
        if len(free) == 0:
            break
        cursor += int(free[0])
        start = order[cursor]
        labels[start] = region
        front = np.array([start])
        members = [front]
        while len(front):
            nb = knn[front]                                   # (F, k)
            cos = np.abs(np.einsum("fi,fki->fk", normals[front], normals[nb]))
            take = (labels[nb] == -1) & (cos >= cos_min)
            new = np.unique(nb[take])
            labels[new] = region
            members.append(new)
            front = new[curvature[new] < thresholds.curvature]
        members = np.concatenate(members)
        if len(members) < min_points:
            labels[members] = -2  # too small: never a region, never a seed again
        else:
            region += 1
    labels[labels < 0] = -1
    return labels
