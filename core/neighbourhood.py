"""Local neighbourhoods of points: normals and scatter from the k nearest neighbours."""
from __future__ import annotations

from typing import Tuple

import numpy as np
from scipy.spatial import cKDTree


def local_covariance(xyz: np.ndarray, k: int = 12, chunk: int = 200_000) -> Tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending, (N, 3)) and eigenvectors ((N, 3, 3)) of each point's k-NN covariance."""
    xyz = np.asarray(xyz, dtype=np.float64)
    n = len(xyz)
    k = int(min(max(k, 3), n))
    evals = np.zeros((n, 3))
    evecs = np.tile(np.eye(3), (n, 1, 1))
    if n < 3:
        return evals, evecs
    centre = xyz.mean(axis=0)
    local = xyz - centre  # keep eigen problems well conditioned at UTM offsets
    tree = cKDTree(local)
    for start in range(0, n, chunk):  # chunks bound memory on multi-million-point tiles
        stop = min(start + chunk, n)
        _, idx = tree.query(local[start:stop], k=k, workers=-1)
        nb = local[idx]
        nb = nb - nb.mean(axis=1, keepdims=True)
        cov = np.einsum("nki,nkj->nij", nb, nb) / k
        w, v = np.linalg.eigh(cov)
        evals[start:stop] = w
        evecs[start:stop] = v
    return evals, evecs


def estimate_normals(xyz: np.ndarray, k: int = 12) -> np.ndarray:
    """Unit normals from the k-NN covariance (smallest eigenvector), oriented upwards (z >= 0)."""
    _, evecs = local_covariance(xyz, k)
    normals = evecs[:, :, 0]
    normals = normals * np.where(normals[:, 2:3] < 0, -1.0, 1.0)
    return normals


def surface_variation(evals: np.ndarray) -> np.ndarray:
    """lambda_0 / (lambda_0 + lambda_1 + lambda_2): 0 on a plane, up to 1/3 in isotropic scatter."""
    total = evals.sum(axis=1)
    return np.where(total > 0, evals[:, 0] / np.maximum(total, 1e-18), 0.0)
