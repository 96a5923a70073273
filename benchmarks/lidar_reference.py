"""Real airborne lidar (../shared/data) as a benchmark scene: the original lidar is the reference
(DSM, DTM from class 2, building mask from class 6 and the raised part of the official outlines, as
CORE3D's lidar truth), and a satellite-like
cloud made from it (thinned to a few points per m2, correlated noise, voids) is the input."""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import List, Optional

import numpy as np
from scipy import ndimage

from roofrecon.core.point_cloud import CLASS_BUILDING, CLASS_GROUND
from roofrecon.core.raster import Raster, grid_for_bounds

from roofrecon.core.thresholds import FLAT_ROOF_MAX_SLOPE_DEG as FLAT_MAX_SLOPE_DEG  # noqa: E402  flatter lidar roof points are "flat"
ROOF_FACE_RADIUS_M = 1.5
WALL_MIN_SLOPE_DEG = 70.0
ROBUST_SCALE_M = 0.15    # Cauchy scale of the face fit: lidar noise is a few cm, steps are metres
NOISE_CLASSES = (7, 18)   # ASPRS low and high noise: never part of a surface
SAMPLES = (  # (scene name, file under ../shared/data, its official building outlines or None)
    ("IGN LiDAR HD (RGB)", "ign_lidarhd_rgb/870000_6618000.subset.postValidation.laz",
     "ign_lidarhd_rgb/870000_6618000.subset.postIA.shp"),
    ("IGN St Barth", "ign_st_barth/St_Barth_RGAF09_UTM20N_IGN_1988_SB_subset_100m.laz", None),
    ("AHN Amsterdam 1", "ahn_amsterdam/ahn_2386_9702.laz", "ahn_amsterdam/bag_buildings_demo.csv"),
    ("AHN Amsterdam 2", "ahn_amsterdam/ahn_2397_9705.laz", "ahn_amsterdam/bag_buildings_demo.csv"),
)
RAISED_M = 2.0  # an outline cell counts as building where the lidar surface is this far above the DTM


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


def reference_outlines(path: Optional[str]) -> list:
    """Shapely polygons of a sample's official outlines (BD TOPO shapefile, or the BAG csv of JSON
    coordinate lists); [] when there are none."""
    from shapely.geometry import Polygon

    if path is None or not os.path.isfile(path):
        return []
    if path.endswith(".csv"):
        import csv
        import json

        with open(path, newline="") as f:
            return [Polygon(json.loads(row["polygon"])).buffer(0) for row in csv.DictReader(f)]
    return [p.buffer(0) for p in _shapefile_polygons(path)]


def _shapefile_polygons(path: str) -> list:
    """Polygons (shape types 5, 15, 25; their z and m are ignored) of an ESRI shapefile, read directly: GDAL's Python bindings and
    rasterio's bundled GDAL crash when both are loaded in one process."""
    import struct

    from shapely.geometry import Polygon

    data = open(path, "rb").read()
    polygons, pos = [], 100
    while pos + 8 <= len(data):  # loop over records
        length = struct.unpack(">i", data[pos + 4:pos + 8])[0] * 2
        body = data[pos + 8:pos + 8 + length]
        pos += 8 + length
        if struct.unpack("<i", body[:4])[0] not in (5, 15, 25):   # polygon, polygonZ, polygonM: xy first
            continue
        n_parts, n_points = struct.unpack("<2i", body[36:44])
        parts = list(struct.unpack(f"<{n_parts}i", body[44:44 + 4 * n_parts])) + [n_points]
        xy = np.frombuffer(body, "<f8", 2 * n_points, 44 + 4 * n_parts).reshape(-1, 2)
        rings = [xy[a:b] for a, b in zip(parts[:-1], parts[1:])]
        polygons.append(Polygon(rings[0], rings[1:]))
    return polygons


def reference_rasters(cloud, cell_size_m: float = 0.5, outlines=()):
    """(DSM, DTM, building mask) of a classified lidar cloud on one grid. The mask is class 6, and,
    where official outlines exist, also the outline cells whose lidar surface is raised RAISED_M above
    the DTM: the lidar classes miss buildings (the IGN sample has an outline with no class-6 point,
    a planar 5-8 m high structure with walls all round), the outlines are what the data's README names
    as the reference."""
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
        from roofrecon.core.preparation.ground_filter import dtm_from_ground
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
    if len(outlines):
        from rasterio.features import rasterize

        inside = rasterize([(p, 1) for p in outlines if not p.is_empty], out_shape=shape, transform=transform,
                           fill=0, dtype="uint8").astype(bool)
        building |= inside & (np.maximum(dsm, dtm) - dtm >= RAISED_M)
    # Close the gaps between lidar footprints on roofs; drop specks under 2 m2.
    building = ndimage.binary_closing(building, iterations=2) | building
    labels, n = ndimage.label(building)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    building &= sizes[labels] >= int(2.0 / cell_size_m ** 2)
    dsm = np.maximum(dsm, dtm)
    return (Raster(dsm.astype(np.float32), transform, cloud.crs_wkt, None),
            Raster(dtm.astype(np.float32), transform, cloud.crs_wkt, None),
            Raster(building.astype(np.uint8), transform, cloud.crs_wkt, None))


def robust_face_normals(xyz: np.ndarray, k: int, scale_m: float = ROBUST_SCALE_M, rounds: int = 4) -> np.ndarray:
    """Upward normal of the dominant plane through each point's k nearest neighbours: Cauchy-weighted
    (IRLS) so that at a step edge, a parapet or a chimney the minority of neighbours on the other
    surface does not tilt the fit (a least-squares plane across a 3 m step reads as a 40-degree roof)."""
    from scipy.spatial import cKDTree

    _, nb = cKDTree(xyz).query(xyz, k=k)
    pts = xyz[nb]                                    # (n, k, 3)
    w = np.ones(pts.shape[:2])
    for _ in range(rounds + 1):                      # loop over reweighting rounds
        w = w / w.sum(axis=1, keepdims=True)
        centred = pts - np.einsum("nk,nkd->nd", w, pts)[:, None]
        _, vec = np.linalg.eigh(np.einsum("nk,nki,nkj->nij", w, centred, centred))
        normal = vec[:, :, 0]
        w = 1.0 / (1.0 + (np.einsum("nkd,nd->nk", centred, normal) / scale_m) ** 2)
    return normal * np.where(normal[:, 2:3] < 0, -1.0, 1.0)


def lidar_roof_shapes(cloud) -> np.ndarray:
    """Per-point roof shape truth from the clean lidar's own geometry (these samples have no curved
    roofs): 0 flat, 1 sloped on class-6 points, 255 elsewhere and on walls. The slope is the roof
    surface's over about ROOF_FACE_RADIUS_M (a robust k-NN plane of that reach at the tile's density,
    on the roof points only), not the 24-neighbour normal, which marks chimneys, dormer edges and lidar
    noise on flat roofs as sloped; class-6 points steeper than WALL_MIN_SLOPE_DEG are facades, which a
    satellite DSM does not see. A chimney or parapet point takes the label of the roof around it, as
    the training roofs' clutter does."""
    from roofrecon.core.neighbourhood import estimate_normals

    truth = np.full(len(cloud), 255, np.uint8)
    roof = np.flatnonzero(cloud.classification == CLASS_BUILDING)
    if len(roof) >= 24:
        xyz = cloud.xyz[roof]
        slope_local = np.degrees(np.arccos(np.clip(np.abs(estimate_normals(xyz, 24)[:, 2]), 0.0, 1.0)))
        roof = roof[slope_local <= WALL_MIN_SLOPE_DEG]
        xyz = cloud.xyz[roof]
        density = len(roof) / max(float(np.ptp(xyz[:, 0]) * np.ptp(xyz[:, 1])), 1.0)
        k = int(np.clip(density * np.pi * ROOF_FACE_RADIUS_M ** 2, 24, min(128, len(roof))))
        if len(roof) >= 3:
            slope_face = np.degrees(np.arccos(np.clip(robust_face_normals(xyz, k)[:, 2], 0.0, 1.0)))
            truth[roof] = np.where(slope_face < FLAT_MAX_SLOPE_DEG, 0, 1)
    return truth


def lidar_scenes(shared_data: str, seed: int, density_per_m2: float = 6.0,
                 noise_model=None) -> List[LidarScene]:
    """The real samples that exist, made satellite-like; empty without ../shared/data.

    noise_model: a preset name or NoiseModel of core/synthetic/noise_models.py (its own density);
    None: degrade_to_satellite's defaults at `density_per_m2`, as before the noise models."""
    from roofrecon.core.io.point_cloud_io import read_point_cloud

    try:
        from roofrecon.core.synthetic.satellite_noise import degrade_to_satellite
    except ImportError:
        return []
    scenes = []
    for name, relative, outlines in SAMPLES:
        path = os.path.join(shared_data, relative)
        if not os.path.isfile(path):
            continue
        lidar = read_point_cloud(path)
        dsm, dtm, mask = reference_rasters(
            lidar, outlines=reference_outlines(os.path.join(shared_data, outlines) if outlines else None))
        lidar = lidar.with_dimension("truth_roof_shape", lidar_roof_shapes(lidar))
        if noise_model is None:
            satellite = degrade_to_satellite(lidar, seed=seed, density_per_m2=density_per_m2)
        else:
            from roofrecon.core.synthetic.noise_models import degrade_with_noise_model

            satellite = degrade_with_noise_model(lidar, noise_model, seed=seed)
        satellite.classification[:] = 1   # the input carries no lidar classes
        area = float(np.prod(np.ptp(lidar.xyz[:, :2], axis=0)))
        scenes.append(LidarScene(name, satellite, mask, dsm, dtm, mask, len(lidar), len(satellite) / area))
    return scenes


def shared_data_folder(repo: str) -> Optional[str]:
    folder = os.path.join(os.path.dirname(repo), "shared", "data")
    return folder if os.path.isdir(folder) else None
