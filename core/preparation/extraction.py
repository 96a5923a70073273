"""Stage 3 as one call: building points and their clusters from a cloud, its DTM and a building mask,
the chain "Extract building points" runs, so the Processing algorithm, the pipeline benchmark and
the preparation benchmark cannot drift apart.

With a mask: the mask is aligned to the points, the points inside it and high enough above the DTM
are taken, buildings it misses are added from a mask derived from the points, tree crowns it covers
are dropped, and clusters grow over the roof edge it cuts off. Without one, the derived mask is used.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from .building_points import (building_points, derive_building_mask, euclidean_clusters, grow_beyond_mask,
                              height_above_dtm, high_points_surface)
from .mask_refinement import crowns_on_buildings, mask_offset_m, missed_buildings, shifted
from ..point_cloud import PointCloud
from ..progress import NO_PROGRESS, Progress
from ..raster import Raster


@dataclass
class BuildingExtraction:
    selected: np.ndarray                # (N,) bool, building points (some in no cluster: too small)
    cluster_id: np.ndarray              # (N,) int32, 0..n-1, -1 outside clusters
    derived_mask: Optional[Raster]      # the mask made from the points when none was given
    mask_shift_m: Tuple[float, float]   # how far the given mask was moved onto the points
    added_points: int                   # points of buildings the mask misses
    crown_points: int                   # points of tree crowns on mapped buildings, dropped
    grown_points: int                   # points beyond the mask edge that joined their building


def extract_building_points(cloud: PointCloud, dtm: Raster, mask: Optional[Raster] = None,
                            min_height_m: float = 2.0, tolerance_m: float = 2.0, min_points: int = 100,
                            max_points: int = 600_000, seed_height_m: float = 4.0, mask_cell_m: float = 0.5,
                            grow_m: float = 2.0, align_m: float = 3.0, add_missed: bool = True,
                            drop_crowns: bool = True, progress: Progress = NO_PROGRESS,
                            roughness_split_m: Optional[float] = None) -> BuildingExtraction:
    """Building points and clusters (see the module's doc); the CRS of the rasters is checked by
    building_points against cloud.crs_wkt. `roughness_split_m`: the roof/foliage roughness split of
    every test here (None: each test's own, from this cloud)."""
    height = height_above_dtm(cloud.xyz, dtm)  # once, for the mask fit, the selection and the growth
    given = mask is not None
    with np.errstate(invalid="ignore"):
        # roughness and colour once, among all high points, for every test below
        surface = high_points_surface(cloud, height >= min_height_m)

    def derive(part, height_scatter_cue=True):
        return derive_building_mask(cloud, dtm, mask_cell_m, min_height_m, seed_height_m, progress=part,
                                    surface=surface, roughness_split_m=roughness_split_m, height=height,
                                    height_scatter_cue=height_scatter_cue)

    derived = None
    shift = (0.0, 0.0)
    if not given:
        mask = derived = derive(progress.part(0.0, 0.4))
    elif align_m > 0:
        with np.errstate(invalid="ignore"):
            shift = mask_offset_m(mask, cloud.xyz[:, :2], height >= min_height_m, align_m)
        mask = shifted(mask, *shift)
    selected = building_points(cloud.xyz, dtm, mask, min_height_m, cloud.crs_wkt, progress, height)
    added = 0
    if given and add_missed and selected.any():
        # the buildings a given mask missed are found by roughness alone: the height-scatter cue of a
        # derived mask cost 4 s on a 1 km tile here and changed one lidar cell for the worse
        extra = missed_buildings(cloud, height, selected, derive(progress.part(0.0, 0.4), False), min_height_m,
                                 surface=surface, roughness_split_m=roughness_split_m)
        added = int(np.count_nonzero(extra & ~selected))
        selected |= extra
    index = np.flatnonzero(selected)
    ids = np.full(len(cloud), -1, np.int32)
    ids[index] = euclidean_clusters(cloud.xyz[index], tolerance_m, min_points, max_points,
                                    progress.part(0.4, 0.85))
    crowns = 0
    if given and drop_crowns:
        crown = crowns_on_buildings(cloud, ids, surface=surface, roughness_split_m=roughness_split_m)
        crowns = int(np.count_nonzero(crown))
        ids[crown] = -1
        selected &= ~crown
        kept = ids >= 0  # ids stay 0..n-1 when a whole cluster was a tree group
        ids[kept] = np.unique(ids[kept], return_inverse=True)[1].astype(np.int32)
    grown = 0
    if grow_m > 0 and (ids >= 0).any():
        before = int(np.count_nonzero(ids >= 0))
        ids = grow_beyond_mask(cloud, height, ids, min_height_m, max_m=grow_m, surface=surface,
                               roughness_split_m=roughness_split_m)
        grown = int(np.count_nonzero(ids >= 0)) - before
    return BuildingExtraction(selected | (ids >= 0), ids, derived, (float(shift[0]), float(shift[1])),
                              added, crowns, grown)
