"""Local neighbourhoods of points: normals and scatter from the k nearest neighbours."""
from __future__ import annotations

from typing import Optional, Tuple

import numpy as np
from scipy.spatial import cKDTree

from .parallel import knn_workers


def local_covariance(xyz: np.ndarray, k: int = 12, chunk: int = 200_000,
                     rows: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending, (N, 3)) and eigenvectors ((N, 3, 3)) of each point's k-NN covariance;
    with `rows` (indices), of those points only (neighbours still among all points)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    n = len(xyz)
    k = int(min(max(k, 3), n))
    rows = np.arange(n) if rows is None else np.asarray(rows)
    evals = np.zeros((len(rows), 3))
    evecs = np.tile(np.eye(3), (len(rows), 1, 1))
    if n < 3:
        return evals, evecs
    centre = xyz.mean(axis=0)
    local = xyz - centre  # keep eigen problems well conditioned at UTM offsets
    tree = cKDTree(local)
    for start in range(0, len(rows), chunk):  # chunks bound memory on multi-million-point tiles
        stop = min(start + chunk, len(rows))
        _, idx = tree.query(local[rows[start:stop]], k=k, workers=knn_workers())
        nb = local[idx]
        nb = nb - nb.mean(axis=1, keepdims=True)
        cov = np.einsum("nki,nkj->nij", nb, nb) / k
        w, v = np.linalg.eigh(cov)
        evals[start:stop] = w
        evecs[start:stop] = v
    return evals, evecs


def smallest_eigenvalues(cov: np.ndarray, return_scale: bool = False):
    """Smallest eigenvalue (n,) of symmetric 3x3 matrices (n, 3, 3) in closed form (the
    trigonometric solution of the characteristic cubic): several times faster than LAPACK's eigh.
    With return_scale also the spread p of the eigenvalues about their mean (isotropic: ~0)."""
    a11, a22, a33 = cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2]
    a12, a13, a23 = cov[:, 0, 1], cov[:, 0, 2], cov[:, 1, 2]
    q = (a11 + a22 + a33) / 3.0
    p = np.sqrt(np.maximum(((a11 - q) ** 2 + (a22 - q) ** 2 + (a33 - q) ** 2
                            + 2.0 * (a12 ** 2 + a13 ** 2 + a23 ** 2)) / 6.0, 1e-300))
    b11, b22, b33, b12, b13, b23 = (a11 - q) / p, (a22 - q) / p, (a33 - q) / p, a12 / p, a13 / p, a23 / p
    det = b11 * (b22 * b33 - b23 ** 2) - b12 * (b12 * b33 - b23 * b13) + b13 * (b12 * b23 - b22 * b13)
    lam = q + 2.0 * p * np.cos(np.arccos(np.clip(det / 2.0, -1.0, 1.0)) / 3.0 + 2.0 * np.pi / 3.0)
    return (lam, p) if return_scale else lam


def neighbour_covariances(xyz: np.ndarray, k: int, chunk: int = 200_000, in_plan: bool = False):
    """(start, stop, covariances (m, 3, 3)) of each point's k nearest neighbours (in 3D, or in plan
    with in_plan), a chunk of points at a time so that memory stays at chunk x k x 3; none for fewer
    than 3 points."""
    xyz = np.asarray(xyz, dtype=np.float64)
    k = int(min(max(k, 3), len(xyz)))
    if len(xyz) < 3:
        return
    local = xyz - xyz.mean(axis=0)
    search = local[:, :2] if in_plan else local
    tree = cKDTree(search)
    for start in range(0, len(xyz), chunk):
        stop = min(start + chunk, len(xyz))
        _, idx = tree.query(search[start:stop], k=k, workers=knn_workers())
        nb = local[idx]
        nb = nb - nb.mean(axis=1, keepdims=True)
        yield start, stop, np.matmul(nb.transpose(0, 2, 1), nb) / k  # matmul: several times faster than einsum


def local_roughness(xyz: np.ndarray, k: int = 24, chunk: int = 200_000) -> np.ndarray:
    """RMS distance (N,) of each point's k nearest neighbours from their best-fit plane: the square
    root of the smallest eigenvalue of local_covariance, without the eigenvectors."""
    out = np.zeros(len(xyz))
    for start, stop, cov in neighbour_covariances(xyz, k, chunk):
        out[start:stop] = np.sqrt(np.maximum(smallest_eigenvalues(cov), 0.0))
    return out


def height_scatter(xyz: np.ndarray, k: int = 24, chunk: int = 200_000) -> np.ndarray:
    """RMS height (N,) of each point's k nearest neighbours in plan about their least-squares plane
    z = a x + b y + c. Stereo matching fails on foliage in height: a 3D neighbourhood hides that (its
    nearest points are the ones at similar heights, and a plane fit turns towards the vertical), a
    neighbourhood in plan measured in z does not."""
    out = np.zeros(len(xyz))
    for start, stop, cov in neighbour_covariances(xyz, k, chunk, in_plan=True):
        sxx, syy, sxy = cov[:, 0, 0], cov[:, 1, 1], cov[:, 0, 1]
        sxz, syz, szz = cov[:, 0, 2], cov[:, 1, 2], cov[:, 2, 2]
        det = sxx * syy - sxy ** 2
        # variance of z the plane explains, c' C^-1 c with C the plan covariance (0 where degenerate)
        explained = np.divide(syy * sxz ** 2 - 2.0 * sxy * sxz * syz + sxx * syz ** 2, det,
                              out=np.zeros(stop - start), where=det > 1e-12 * (sxx + syy) ** 2)
        out[start:stop] = np.sqrt(np.maximum(szz - explained, 0.0))
    return out


def estimate_normals(xyz: np.ndarray, k: int = 12, rows: Optional[np.ndarray] = None) -> np.ndarray:
    """Unit normals from the k-NN covariance (smallest eigenvector), oriented upwards (z >= 0); with
    `rows`, of those points only ((len(rows), 3))."""
    _, evecs = local_covariance(xyz, k, rows=rows)
    normals = evecs[:, :, 0]
    normals = normals * np.where(normals[:, 2:3] < 0, -1.0, 1.0)
    return normals


def surface_variation(evals: np.ndarray) -> np.ndarray:
    """lambda_0 / (lambda_0 + lambda_1 + lambda_2): 0 on a plane, up to 1/3 in isotropic scatter."""
    total = evals.sum(axis=1)
    return np.where(total > 0, evals[:, 0] / np.maximum(total, 1e-18), 0.0)
