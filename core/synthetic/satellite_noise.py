"""Satellite-stereo artefacts: what turns a clean surface into a cloud like one matched from
multi-view satellite images.

The paper (section 5.2) names the difficulties: low height precision with spatially correlated
("structured") noise up to 0.5 m RMS within a roof plane, uneven density with voids where matching
fails (shadows, water, glass), and edges smeared between roofs and ground. The same model makes the
synthetic scene and degrades real airborne lidar (`degrade_to_satellite`), so stages can be tuned on
both with one notion of "satellite-like".
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy import ndimage

from ..point_cloud import CLASS_BUILDING, CLASS_VEGETATION, PointCloud
from ..raster import Raster, grid_for_bounds

SURFACE_CELL_M = 0.5
GRID_MARGIN = 1.06  # sampling grid a little denser than the voids need: never short of the target
MATCHING_WINDOW_CELL_M = 0.25  # grid of the matching-window smoothing: well below its sigma
MIN_MATCHING_WINDOW_M = 0.05   # a window narrower than this leaves the heights as they are
WALL_DENSITY_SHARE = 0.3       # points per m2 of facade, as a share of the roof density, when walls are seen
WALL_MIN_DROP_M = 1.0          # a lidar point this far under its cell's top is on a wall or under an eave


@dataclass(frozen=True)
class StereoArtefacts:
    """Parameters of the satellite-stereo artefact model (metres and degrees)."""
    noise_rms_m: float = 0.4             # total height noise, correlated + white
    correlation_length_m: float = 1.5    # Gaussian smoothing length of the correlated part (matching window)
    white_share: float = 0.75            # share of the noise variance that is uncorrelated per point
    vegetation_noise_m: float = 0.7      # extra white noise on trees (matching fails on foliage)
    smear_m: float = 0.5                 # blur length of height jumps (correlation window of matching)
    void_fraction: float = 0.02          # area share of matching failures (glass, water, no texture)
    void_size_m: float = 2.5             # typical size of those voids
    sun_azimuth_deg: float = 160.0       # where the sun is, clockwise from north; shadows fall opposite
    sun_elevation_deg: float = 55.0
    shadow_void_share: float = 0.15      # share of the cast shadows where matching fails
    noise_variation: float = 0.5         # log-spread of the noise amplitude between areas
    shadow_noise_factor: float = 1.5     # matching in shadows is noisier
    blunder_share: float = 0.01          # mismatched points far off the surface
    blunder_m: float = 1.5               # their typical error (Laplace scale)
    density_variation: float = 0.15      # relative spread of the local point density
    density_length_m: float = 12.0       # size of the denser / sparser patches
    patch_length_m: float = 15.0         # size of the noisier / cleaner areas
    matching_window_m: float = 0.0       # sigma of the Gaussian matching window that rounds ridges and eaves


@dataclass
class ArtefactResult:
    index: np.ndarray      # indices of the points kept
    z: np.ndarray          # their new heights
    in_shadow: np.ndarray  # bool per kept point: inside a cast shadow (darker colour)


def smooth_random_field(shape, sigma_cells: float, rng: np.random.Generator) -> np.ndarray:
    """Gaussian-filtered white noise with unit variance (stationary, also on small grids).

    The white noise extends 4 sigma beyond the grid, and the scale comes from the filter kernel,
    not from the sample, so a grid not much larger than the correlation length stays unbiased.
    """
    if sigma_cells <= 0:
        return rng.standard_normal(shape)
    half = int(np.ceil(4.0 * sigma_cells))
    white = rng.standard_normal((shape[0] + 2 * half, shape[1] + 2 * half))
    impulse = np.zeros((2 * half + 1, 2 * half + 1))
    impulse[half, half] = 1.0
    kernel_norm = np.sqrt(np.sum(ndimage.gaussian_filter(impulse, sigma_cells, mode="constant") ** 2))
    field = ndimage.gaussian_filter(white, sigma_cells, mode="constant")
    return field[half:half + shape[0], half:half + shape[1]] / kernel_norm


def _field_raster(xy: np.ndarray, cell_m: float, length_m: float, rng: np.random.Generator) -> Raster:
    """A unit-variance random field of correlation length `length_m` on a grid covering the points."""
    margin = 2.0 * cell_m
    xmin, ymin = xy.min(axis=0) - margin
    xmax, ymax = xy.max(axis=0) + margin
    transform, shape = grid_for_bounds(xmin, ymin, xmax, ymax, cell_m)
    return Raster(smooth_random_field(shape, length_m / cell_m, rng), transform)


def correlated_noise(xy: np.ndarray, rms_m: float, correlation_length_m: float, white_share: float,
                     rng: np.random.Generator) -> np.ndarray:
    """Height noise: a smooth random field sampled at the points plus a white part, total RMS `rms_m`."""
    n = len(xy)
    if n == 0 or rms_m <= 0:
        return np.zeros(n)
    white_share = float(np.clip(white_share, 0.0, 1.0))
    cell = float(np.clip(correlation_length_m / 3.0, 0.25, 2.0))
    field = _field_raster(xy, cell, correlation_length_m, rng)
    smooth = field.sample_bilinear(xy)
    white = rng.standard_normal(n)
    return rms_m * (np.sqrt(1.0 - white_share) * smooth + np.sqrt(white_share) * white)


def top_surface(xyz: np.ndarray, cell_m: float = SURFACE_CELL_M) -> Raster:
    """Highest point per cell, empty cells filled from the nearest non-empty one."""
    xy = xyz[:, :2]
    transform, (rows, cols) = grid_for_bounds(*xy.min(axis=0), *xy.max(axis=0), cell_m)
    surface = Raster(np.full((rows, cols), -np.inf), transform)
    r, c, _ = surface.cell_index(xy)
    np.maximum.at(surface.array, (r, c), xyz[:, 2])
    empty = ~np.isfinite(surface.array)
    if empty.any() and not empty.all():
        idx = ndimage.distance_transform_edt(empty, return_distances=False, return_indices=True)
        surface.array = surface.array[idx[0], idx[1]]
    return surface


def cast_shadow(surface: Raster, sun_azimuth_deg: float, sun_elevation_deg: float,
                min_depth_m: float = 0.5) -> np.ndarray:
    """Boolean grid of cells in the shadow cast by higher surfaces (ray march towards the sun)."""
    a = surface.array
    rows, cols = a.shape
    cell = surface.cell_size
    rise = cell * np.tan(np.radians(np.clip(sun_elevation_deg, 5.0, 89.0)))
    relief = float(a.max() - a.min())
    steps = int(min(np.ceil(relief / rise), 400))
    az = np.radians(sun_azimuth_deg)
    dc, dr = np.sin(az), -np.cos(az)   # towards the sun; rows grow southwards
    pad = steps + 1
    padded = np.pad(a, pad, mode="edge")
    shadow = np.zeros(a.shape, bool)
    threshold = a + min_depth_m
    for k in range(1, steps + 1):  # loop over march steps, vectorised over cells
        r0 = pad + int(round(k * dr))
        c0 = pad + int(round(k * dc))
        shadow |= padded[r0:r0 + rows, c0:c0 + cols] - k * rise > threshold
    return shadow


def smear_edges(xyz: np.ndarray, surface: Raster, smear_m: float, jump_m: float = 1.0) -> np.ndarray:
    """Heights near height jumps pulled towards a blurred surface: roofs bleed into the ground and
    walls become slopes, as the correlation window of stereo matching does.

    Jumps are where the blurred surface departs from the surface; a Gaussian blur keeps planes,
    so sloped roofs and terrain stay untouched away from their edges.
    """
    if smear_m <= 0 or len(xyz) == 0:
        return xyz[:, 2].copy()
    cell = surface.cell_size
    blurred = ndimage.gaussian_filter(surface.array, smear_m / cell, mode="nearest")
    departure = np.abs(blurred - surface.array)
    weight = np.clip(departure / jump_m, 0.0, 1.0)
    xy = xyz[:, :2]
    w = Raster(weight, surface.transform).sample_bilinear(xy)
    return (1.0 - w) * xyz[:, 2] + w * Raster(blurred, surface.transform).sample_bilinear(xy)


def matching_window_heights(xyz: np.ndarray, sigma_m: float,
                            cell_m: float = MATCHING_WINDOW_CELL_M) -> np.ndarray:
    """Heights after the matching window of dense stereo: a Gaussian window of `sigma_m` over the
    surface, which rounds ridges and eaves and bends roofs towards the ground at their edges.

    A plane fitted by Gaussian-weighted least squares around each cell (normalised convolution of
    the points' moments, so voids carry no weight), read back bilinearly at the points: a plane stays
    exactly a plane whatever the sampling, while a weighted mean would turn the uneven spacing of the
    points into height noise (slope times the offset of the neighbours' centroid).
    """
    z = xyz[:, 2].astype(np.float64)
    if sigma_m < MIN_MATCHING_WINDOW_M or len(xyz) == 0:
        return z.copy()
    xy = xyz[:, :2]
    margin = 3.0 * sigma_m
    transform, shape = grid_for_bounds(*(xy.min(axis=0) - margin), *(xy.max(axis=0) + margin), cell_m)
    grid = Raster(np.zeros(shape), transform)
    r, c, _ = grid.cell_index(xy)
    key = r * shape[1] + c
    cx, cy = grid.cell_centers()
    cx, cy = cx - cx[0, 0], cy - cy[0, 0]  # moments about the grid's corner, in metres
    gx, gy = xy[:, 0] - (transform.c + 0.5 * cell_m), xy[:, 1] - (transform.f - 0.5 * cell_m)
    zc = z - z.mean()

    def moment(values):
        per_cell = np.bincount(key, weights=values, minlength=shape[0] * shape[1]).reshape(shape)
        return ndimage.gaussian_filter(per_cell, sigma_m / cell_m, mode="constant")

    w = moment(np.ones(len(z)))
    held = w > 1e-6 * w.max()
    w_safe = np.where(held, w, 1.0)
    mx, my, mz = moment(gx) / w_safe, moment(gy) / w_safe, moment(zc) / w_safe
    sxx = moment(gx * gx) / w_safe - mx * mx
    sxy = moment(gx * gy) / w_safe - mx * my
    syy = moment(gy * gy) / w_safe - my * my
    sxz = moment(gx * zc) / w_safe - mx * mz
    syz = moment(gy * zc) / w_safe - my * mz
    det = sxx * syy - sxy * sxy
    planar = held & (det > (0.05 * sigma_m ** 2) ** 2)   # points spread in both directions
    det_safe = np.where(planar, det, 1.0)
    ax = np.where(planar, (syy * sxz - sxy * syz) / det_safe, 0.0)
    ay = np.where(planar, (sxx * syz - sxy * sxz) / det_safe, 0.0)
    value = mz + ax * (cx - mx) + ay * (cy - my)
    grid.array = np.where(held, value, 0.0)
    if not held.all():  # cells no point reaches: nearest value, so bilinear reads stay on the surface
        idx = ndimage.distance_transform_edt(~held, return_distances=False, return_indices=True)
        grid.array = grid.array[idx[0], idx[1]]
    return grid.sample_bilinear(xy) + z.mean()


def matching_voids(xy: np.ndarray, in_shadow: np.ndarray, params: StereoArtefacts,
                   rng: np.random.Generator) -> np.ndarray:
    """Boolean per point: lost where matching fails (blobs covering `void_fraction` of the area,
    holes covering `shadow_void_share` of the cast shadows) or to the uneven density of matching."""
    n = len(xy)
    lost = np.zeros(n, bool)
    if n == 0:
        return lost
    cell = float(np.clip(params.void_size_m / 3.0, 0.25, 2.0))
    if params.void_fraction > 0:
        blobs = _field_raster(xy, cell, params.void_size_m, rng)
        lost |= blobs.sample_bilinear(xy) > np.quantile(blobs.array, 1.0 - params.void_fraction)
    if params.shadow_void_share > 0 and in_shadow.any():
        holes = _field_raster(xy, cell, params.void_size_m, rng)
        level = np.quantile(holes.array, 1.0 - params.shadow_void_share)
        lost |= in_shadow & (holes.sample_bilinear(xy) > level)
    if params.density_variation > 0:
        cell = float(np.clip(params.density_length_m / 3.0, 0.5, 4.0))
        patches = _field_raster(xy, cell, params.density_length_m, rng).sample_bilinear(xy)
        keep_prob = np.clip(1.0 - params.density_variation * (1.0 + patches) / 2.0, 0.0, 1.0)
        lost |= rng.random(n) >= keep_prob
    return lost


def expected_keep_fraction(params: StereoArtefacts, shadow_share: float) -> float:
    """Share of the points of a clean surface that survive the voids (to size the sampling grid)."""
    return ((1.0 - params.void_fraction) * (1.0 - shadow_share * params.shadow_void_share)
            * (1.0 - 0.5 * params.density_variation))


def shadow_share(xyz: np.ndarray, params: StereoArtefacts) -> float:
    """Share of the area in cast shadow, from the top surface of the points."""
    if len(xyz) == 0:
        return 0.0
    return float(cast_shadow(top_surface(xyz), params.sun_azimuth_deg, params.sun_elevation_deg).mean())


def noise_amplitude(xy: np.ndarray, in_shadow: np.ndarray, params: StereoArtefacts,
                    rng: np.random.Generator) -> np.ndarray:
    """Relative noise amplitude per point, mean square 1 in the open: some areas match worse
    (poor texture, radiometric differences between views), shadows worst."""
    amplitude = np.ones(len(xy))
    if params.noise_variation > 0 and len(xy):
        cell = float(np.clip(params.patch_length_m / 3.0, 0.5, 4.0))
        s = params.noise_variation
        f = _field_raster(xy, cell, params.patch_length_m, rng).sample_bilinear(xy)
        amplitude = np.exp(s * f)
        # normalised over the points, not in expectation: small tiles see only a few patches
        amplitude /= np.sqrt(np.mean(amplitude ** 2))
    return np.where(in_shadow, params.shadow_noise_factor, 1.0) * amplitude


def satellite_artefacts(xyz: np.ndarray, classification: Optional[np.ndarray], params: StereoArtefacts,
                        rng: np.random.Generator, target_points: Optional[int] = None,
                        known_voids: Optional[np.ndarray] = None) -> ArtefactResult:
    """Apply the stereo model to a clean, near-regular, wall-free top surface.

    Order: smear edges on the clean surface, drop points in voids and shadows (and where
    `known_voids` is set: glass, water the caller knows of), thin at random to `target_points`,
    then add correlated height noise (extra noise on vegetation).
    """
    n = len(xyz)
    if n == 0:
        return ArtefactResult(np.zeros(0, np.int64), np.zeros(0), np.zeros(0, bool))
    surface = top_surface(xyz)
    z = smear_edges(xyz, surface, params.smear_m)
    if params.matching_window_m >= MIN_MATCHING_WINDOW_M:
        z = matching_window_heights(np.column_stack([xyz[:, :2], z]), params.matching_window_m)
    xy = xyz[:, :2]
    shadow_grid = Raster(cast_shadow(surface, params.sun_azimuth_deg, params.sun_elevation_deg),
                         surface.transform)
    in_shadow = shadow_grid.sample(xy, outside=0.0) > 0.5
    lost = matching_voids(xy, in_shadow, params, rng)
    if known_voids is not None:
        lost |= known_voids
    index = np.flatnonzero(~lost)
    if target_points is not None and len(index) > target_points:
        index = np.sort(rng.choice(index, int(target_points), replace=False))
    noise = correlated_noise(xy[index], params.noise_rms_m, params.correlation_length_m,
                             params.white_share, rng)
    z = z[index] + noise * noise_amplitude(xy[index], in_shadow[index], params, rng)
    if params.blunder_share > 0:
        blunder = rng.random(len(z)) < params.blunder_share
        z[blunder] += rng.laplace(0.0, params.blunder_m, int(blunder.sum()))
    if classification is not None and params.vegetation_noise_m > 0:
        veg = classification[index] == CLASS_VEGETATION
        z[veg] += params.vegetation_noise_m * rng.standard_normal(int(veg.sum()))
    return ArtefactResult(index, z, in_shadow[index])


def near_regular_top_points(xyz: np.ndarray, spacing_m: float) -> np.ndarray:
    """Indices of the highest point in each cell of a regular grid: what a nadir-ish DSM sees
    (walls and ground under trees disappear), on a near-regular pattern."""
    xy = xyz[:, :2]
    origin = xy.min(axis=0)
    ij = np.floor((xy - origin) / spacing_m).astype(np.int64)
    key = ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]
    order = np.lexsort((-xyz[:, 2], key))
    first = np.ones(len(order), bool)
    first[1:] = key[order][1:] != key[order][:-1]
    return np.sort(order[first])


def occupied_area_m2(xy: np.ndarray, cell_m: float = 1.0) -> float:
    """Area of the cells holding at least one point."""
    if len(xy) == 0:
        return 0.0
    ij = np.floor((xy - xy.min(axis=0)) / cell_m).astype(np.int64)
    return float(len(np.unique(ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]))) * cell_m ** 2


def degrade_to_satellite(cloud: PointCloud, seed: int = 0, density_per_m2: float = 6.0,
                         noise_rms_m: float = 0.35, correlation_length_m: float = 1.5,
                         void_fraction: float = 0.02, smear_m: float = 0.5,
                         shadow_void_share: float = 0.15, density_variation: float = 0.15,
                         params: Optional[StereoArtefacts] = None, walls_seen: bool = False) -> PointCloud:
    """Make airborne lidar satellite-like: top points on a near-regular grid at about
    `density_per_m2`, smeared edges, voids, shadows, uneven density and correlated height noise.

    Classification, colour and extra dimensions of the kept points are kept; only z changes.
    `params` (a StereoArtefacts) overrides the individual parameters when given. `walls_seen`
    keeps some of the building points under the top surface (facades, as off-nadir views see them).
    """
    if params is None:
        params = StereoArtefacts(noise_rms_m=noise_rms_m, correlation_length_m=correlation_length_m,
                                 void_fraction=void_fraction, smear_m=smear_m,
                                 shadow_void_share=shadow_void_share, density_variation=density_variation)
    if len(cloud) == 0:
        return cloud.subset(np.zeros(0, np.int64))
    area = occupied_area_m2(cloud.xyz[:, :2])
    keep = expected_keep_fraction(params, shadow_share(cloud.xyz, params))
    target = int(round(density_per_m2 * area))
    spacing = 1.0 / np.sqrt(density_per_m2 / keep * GRID_MARGIN)
    for _ in range(4):  # lidar leaves grid cells empty: refine the grid until enough points survive
        top = near_regular_top_points(cloud.xyz, spacing)
        result = satellite_artefacts(cloud.xyz[top], cloud.classification[top], params,
                                     np.random.default_rng(seed), target_points=target)
        if len(result.index) >= 0.99 * target or len(top) >= 0.9 * len(cloud):
            break
        spacing /= np.sqrt(target / max(len(result.index), 1) * GRID_MARGIN)
    kept = top[result.index]
    z = result.z
    if walls_seen:
        wall = facade_points(cloud, top, spacing, density_per_m2, np.random.default_rng(seed + 1))
        white_m = params.noise_rms_m * np.sqrt(params.white_share)
        z = np.concatenate([z, cloud.xyz[wall, 2] + white_m * np.random.default_rng(seed + 2).standard_normal(len(wall))])
        kept = np.concatenate([kept, wall])
    out = cloud.subset(kept)
    out.xyz = out.xyz.copy()
    out.xyz[:, 2] = z
    return out


def facade_points(cloud: PointCloud, top: np.ndarray, spacing_m: float, density_per_m2: float,
                  rng: np.random.Generator) -> np.ndarray:
    """Indices of building points WALL_MIN_DROP_M or more under the top point of their grid cell
    (facades), thinned by WALL_DENSITY_SHARE times the ratio of the target to the lidar density
    (lidar samples a facade at most as densely as the ground: a lower bound on what stays)."""
    xy = cloud.xyz[:, :2]
    origin = xy.min(axis=0)
    ij = np.floor((xy - origin) / spacing_m).astype(np.int64)
    key = ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]
    cell_top = np.full(int(key.max()) + 1, -np.inf)
    np.maximum.at(cell_top, key[top], cloud.xyz[top, 2])
    candidate = np.flatnonzero((cloud.classification == CLASS_BUILDING)
                               & (cloud.xyz[:, 2] < cell_top[key] - WALL_MIN_DROP_M))
    if len(candidate) == 0:
        return candidate
    lidar_density = len(cloud) / max(occupied_area_m2(xy), 1.0)
    keep = rng.random(len(candidate)) < min(1.0, WALL_DENSITY_SHARE * density_per_m2 / lidar_density)
    return candidate[keep]
