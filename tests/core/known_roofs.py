"""Roofs with known planes and satellite-like correlated noise, for the primitive-fitting tests.

Tests get it as the `known_roofs` fixture of tests/conftest.py (in importlib mode, tests are no package).
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage


def correlated_noise(xy: np.ndarray, rms_m: float, length_m: float, rng: np.random.Generator,
                     white_share: float = 0.4) -> np.ndarray:
    """Height noise: a smooth random field (correlation length_m) plus white noise, total rms_m."""
    cell = 0.5
    lo = xy.min(axis=0) - 2 * length_m
    shape = tuple(np.ceil((xy.max(axis=0) - lo + 2 * length_m) / cell).astype(int) + 1)
    field = ndimage.gaussian_filter(rng.standard_normal(shape), length_m / cell, mode="wrap")
    field /= max(field.std(), 1e-12)
    ij = np.floor((xy - lo) / cell).astype(int)
    smooth = field[ij[:, 0], ij[:, 1]]
    return rms_m * (np.sqrt(1 - white_share) * smooth + np.sqrt(white_share) * rng.standard_normal(len(xy)))


def _plane(normal_dir, point):
    n = np.asarray(normal_dir, float)
    n /= np.linalg.norm(n)
    return n, float(-n @ np.asarray(point, float))


def gable_wings(wings, density_per_m2: float, noise_rms_m: float, seed: int, colour: bool = True):
    """Union of gable or hip 'wings' (cx, cy, length_x, width_y, eave_z, slope_deg, hip, along_y).

    Each wing's height is the lowest of its roof planes; where wings overlap the higher one wins.
    Returns xyz (N, 3), rgb (N, 3), truth plane id (N,), list of (normal, d) per plane id.
    """
    rng = np.random.default_rng(seed)
    planes, zs, inside, ids = [], [], [], []
    rect = np.array([[w[0] - w[2] / 2, w[1] - w[3] / 2, w[0] + w[2] / 2, w[1] + w[3] / 2] for w in wings])
    lo, hi = rect[:, :2].min(axis=0), rect[:, 2:].max(axis=0)
    n_points = int(density_per_m2 * np.prod(hi - lo))
    xy = lo + rng.random((n_points, 2)) * (hi - lo)
    for (cx, cy, lx, wy, eave, slope, hip, along_y), r in zip(wings, rect):
        t = np.tan(np.radians(slope))
        half_l, half_w = (wy / 2, lx / 2) if along_y else (lx / 2, wy / 2)
        faces = []  # (ridge-across axis, sign): face sloping down towards +-axis
        across = 0 if along_y else 1
        faces += [(across, +1), (across, -1)]
        if hip:
            faces += [(1 - across, +1), (1 - across, -1)]
        wing_z = []
        for axis, sign in faces:
            half = half_w if axis == across else half_l
            # z = eave + t * (half - sign * (q_axis - c_axis))
            c = (cx, cy)[axis]
            normal = np.zeros(3)
            normal[axis] = sign * t
            normal[2] = 1.0
            edge = np.array([cx, cy, eave])
            edge[axis] = c + sign * half
            planes.append(_plane(normal, edge))
            ids.append(len(planes) - 1)
            wing_z.append(eave + t * (half - sign * (xy[:, axis] - c)))
        wing_z = np.array(wing_z)
        zs.append((wing_z.min(axis=0), np.array(ids[-len(faces):])[np.argmin(wing_z, axis=0)]))
        inside.append((xy[:, 0] >= r[0]) & (xy[:, 0] <= r[2]) & (xy[:, 1] >= r[1]) & (xy[:, 1] <= r[3]))
    z = np.full(n_points, -np.inf)
    truth = np.full(n_points, -1)
    for (wz, wid), ins in zip(zs, inside):
        better = ins & (wz > z)
        z[better] = wz[better]
        truth[better] = wid[better]
    keep = truth >= 0
    xy, z, truth = xy[keep], z[keep], truth[keep]
    z = z + correlated_noise(xy, noise_rms_m, 3.0, rng)
    shade = rng.uniform(0.3, 0.8, size=(len(planes), 3))
    rgb = np.clip(shade[truth] + rng.normal(0, 0.05, (len(z), 3)), 0, 1) if colour else None
    return np.column_stack([xy, z]), rgb, truth, planes


def gable(seed=0, noise_rms_m=0.3, density_per_m2=6.0, colour=True):
    return gable_wings([(0.0, 0.0, 20.0, 12.0, 6.0, 30.0, False, False)], density_per_m2, noise_rms_m, seed, colour)


def hip(seed=0, noise_rms_m=0.3, density_per_m2=6.0, colour=True):
    return gable_wings([(0.0, 0.0, 22.0, 14.0, 6.0, 30.0, True, False)], density_per_m2, noise_rms_m, seed, colour)


def l_shape(seed=0, noise_rms_m=0.3, density_per_m2=6.0, colour=True):
    return gable_wings([(0.0, 0.0, 24.0, 10.0, 6.0, 30.0, False, False),
                        (7.0, 11.0, 10.0, 14.0, 6.0, 30.0, False, True)], density_per_m2, noise_rms_m, seed, colour)
