"""Real airborne lidar (../shared/data) as a benchmark scene: the original lidar is the reference
(DSM, DTM from class 2, building mask from class 6, as CORE3D's lidar truth), and a satellite-like
cloud made from it (thinned to a few points per m2, correlated noise, voids) is the input."""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import List, Optional

import numpy as np
from scipy import ndimage

from roofrecon.core.point_cloud import CLASS_BUILDING, CLASS_GROUND
from roofrecon.core.raster import Raster, grid_for_bounds

FLAT_MAX_SLOPE_DEG = 5.0  # lidar roof points flatter than this are "flat", the rest "sloped"
ROOF_FACE_RADIUS_M = 1.5
WALL_MIN_SLOPE_DEG = 70.0
NOISE_CLASSES = (7, 18)   # ASPRS low and high noise: never part of a surface
SAMPLES = (  # (scene name, file under ../shared/data)
    ("IGN LiDAR HD (RGB)", "ign_lidarhd_rgb/870000_6618000.subset.postValidation.laz"),
    ("IGN St Barth", "ign_st_barth/St_Barth_RGAF09_UTM20N_IGN_1988_SB_subset_100m.laz"),
    ("AHN Amsterdam 1", "ahn_amsterdam/ahn_2386_9702.laz"),
    ("AHN Amsterdam 2", "ahn_amsterdam/ahn_2397_9705.laz"),
)


@dataclass
class LidarScene:
    name: str
    cloud: object            # the satellite-like PointCloud (pipeline input)
    input_mask: Raster       # building mask given to the pipeline (the reference mask)
    truth_dsm: Raster
    truth_dtm: Raster
    truth_mask: Raster
    original_points: int
    density_per_m2: float


def _filled(grid: np.ndarray) -> np.ndarray:
    """NaN cells from the nearest cell with a value."""
    void = ~np.isfinite(grid)
    if not void.any() or void.all():
        return grid
    idx = ndimage.distance_transform_edt(void, return_distances=False, return_indices=True)
    return grid[idx[0], idx[1]]


def reference_rasters(cloud, cell_size_m: float = 0.5):
    """(DSM, DTM, building mask) of a classified lidar cloud on one grid."""
    keep = ~np.isin(cloud.classification, NOISE_CLASSES)
    xyz, cls = cloud.xyz[keep], cloud.classification[keep]
    transform, shape = grid_for_bounds(*xyz[:, :2].min(axis=0), *xyz[:, :2].max(axis=0), cell_size_m)
    probe = Raster(np.zeros(shape, np.uint8), transform, cloud.crs_wkt)
    row, col, _ = probe.cell_index(xyz[:, :2])
    key = row * shape[1] + col
    dsm = np.full(shape[0] * shape[1], -np.inf)
    np.maximum.at(dsm, key, xyz[:, 2])
    dsm = _filled(np.where(np.isfinite(dsm), dsm, np.nan).reshape(shape))
    try:
        from roofrecon.core.ground_filter import dtm_from_ground
        dtm = dtm_from_ground(xyz[cls == CLASS_GROUND], probe.bounds, cell_size_m, cloud.crs_wkt,
                              smoothing_cells=1).array.astype(np.float64)
        if dtm.shape != shape:
            raise ValueError("grid mismatch")
    except Exception:  # ground filter stage not there: plain mean per cell, nearest fill
        g = cls == CLASS_GROUND
        total = np.bincount(key[g], weights=xyz[g, 2], minlength=dsm.size)
        count = np.bincount(key[g], minlength=dsm.size)
        dtm = _filled(np.where(count > 0, total / np.maximum(count, 1), np.nan).reshape(shape))
    building = np.bincount(key[cls == CLASS_BUILDING], minlength=dsm.size).reshape(shape) > 0
    # Close the gaps between lidar footprints on roofs; drop specks under 2 m2.
    building = ndimage.binary_closing(building, iterations=2) | building
    labels, n = ndimage.label(building)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    building &= sizes[labels] >= int(2.0 / cell_size_m ** 2)
    dsm = np.maximum(dsm, dtm)
    return (Raster(dsm.astype(np.float32), transform, cloud.crs_wkt, None),
            Raster(dtm.astype(np.float32), transform, cloud.crs_wkt, None),
            Raster(building.astype(np.uint8), transform, cloud.crs_wkt, None))


def lidar_roof_shapes(cloud) -> np.ndarray:
    """Per-point roof shape truth from the clean lidar's own geometry (these samples have no curved
    roofs): 0 flat, 1 sloped on class-6 points, 255 elsewhere and on walls. The slope is the roof
    surface's over about ROOF_FACE_RADIUS_M (a k-NN plane of that reach at the tile's density), not
    the 24-neighbour normal, which marks chimneys, dormer edges and lidar noise on flat roofs as sloped;
    class-6 points steeper than WALL_MIN_SLOPE_DEG are facades, which a satellite DSM does not see."""
    from roofrecon.core.neighbourhood import estimate_normals

    truth = np.full(len(cloud), 255, np.uint8)
    roof = np.flatnonzero(cloud.classification == CLASS_BUILDING)
    if len(roof) >= 24:
        xyz = cloud.xyz[roof]
        density = len(roof) / max(float(np.ptp(xyz[:, 0]) * np.ptp(xyz[:, 1])), 1.0)
        k = int(np.clip(density * np.pi * ROOF_FACE_RADIUS_M ** 2, 24, min(128, len(roof))))
        slope_face = np.degrees(np.arccos(np.clip(np.abs(estimate_normals(xyz, k)[:, 2]), 0.0, 1.0)))
        slope_local = np.degrees(np.arccos(np.clip(np.abs(estimate_normals(xyz, 24)[:, 2]), 0.0, 1.0)))
        truth[roof] = np.where(slope_face < FLAT_MAX_SLOPE_DEG, 0, 1)
        truth[roof[slope_local > WALL_MIN_SLOPE_DEG]] = 255
    return truth


def lidar_scenes(shared_data: str, seed: int, density_per_m2: float = 6.0) -> List[LidarScene]:
    """The real samples that exist, made satellite-like; empty without ../shared/data."""
    from roofrecon.core.point_cloud_io import read_point_cloud

    try:
        from roofrecon.core.satellite_noise import degrade_to_satellite
    except ImportError:
        return []
    scenes = []
    for name, relative in SAMPLES:
        path = os.path.join(shared_data, relative)
        if not os.path.isfile(path):
            continue
        lidar = read_point_cloud(path)
        dsm, dtm, mask = reference_rasters(lidar)
        lidar = lidar.with_dimension("truth_roof_shape", lidar_roof_shapes(lidar))
        satellite = degrade_to_satellite(lidar, seed=seed, density_per_m2=density_per_m2)
        satellite.classification[:] = 1   # the input carries no lidar classes
        area = float(np.prod(np.ptp(lidar.xyz[:, :2], axis=0)))
        scenes.append(LidarScene(name, satellite, mask, dsm, dtm, mask, len(lidar), len(satellite) / area))
    return scenes


def shared_data_folder(repo: str) -> Optional[str]:
    folder = os.path.join(os.path.dirname(repo), "shared", "data")
    return folder if os.path.isdir(folder) else None
