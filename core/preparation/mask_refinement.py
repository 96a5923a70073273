"""A user's building mask fitted to the point cloud it is used with: footprints from a map or a
cadastre are offset from a satellite cloud by its geolocation error (a translation of a metre or
more, the same for the whole tile), miss recent buildings and cover trees beside the walls.
Regions are judged as wholes (a building, a crown patch), never single points: stereo colour and
roughness are too noisy per point."""
from __future__ import annotations

import copy
from typing import Optional, Tuple

import numpy as np
from affine import Affine
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .building_points import GREEN_LIMIT_FACTOR, OTHER_LIMIT_FACTOR, roughness_split, surface_at
from ..point_cloud import PointCloud
from ..raster import Raster

GREEN_MIN_EXCESS = 0.15      # excess green 2g - r - b of a green point (derive_building_mask's default)
OFFSET_SAMPLE_POINTS = 500_000  # points enough to score a shift; more only cost time
FINE_SHIFT_CELLS = 0.25      # the fine search around the best whole-cell shift steps by this many cells
SHIFT_STEPS_PER_CELL = 4     # 1 / FINE_SHIFT_CELLS, a power of two (scores by integer steps, see mask_offset_m)
EDGE_STEPS = 1e-6            # points closer than this many steps to a step edge are scored in floats
CROWN_MIN_AREA_M2 = 4.0      # the smallest crown patch dropped: a tree about 2 m across
CROWN_CELL_M = 0.5           # cell of the plan area of a patch
GREY_MAX_GREEN_SHARE = 0.05  # a region with fewer green points holds no foliage at all ...
GREY_LIMIT_FACTOR = 1.6      # ... so only its roughness speaks against it: a noisy roof passes


def mask_offset_m(mask: Raster, xy: np.ndarray, high: np.ndarray, max_shift_m: float = 3.0) -> Tuple[float, float]:
    """(dx, dy) in metres that moves the mask onto the cloud: the translation, within max_shift_m
    along each axis, that maximises high points minus low points inside the moved mask (`high`: the
    points at least the building height above the DTM). Whole cells first, then quarter cells."""
    inv = ~mask.transform
    u = inv.a * xy[:, 0] + inv.b * xy[:, 1] + inv.c  # column and row coordinates in the mask grid
    v = inv.d * xy[:, 0] + inv.e * xy[:, 1] + inv.f
    with np.errstate(invalid="ignore"):
        on = mask.valid() & (mask.array > 0)
    reach = int(np.ceil(max_shift_m / mask.cell_size)) + 1
    # Only points that some tried shift puts inside the mask can change the score.
    near = ndimage.binary_dilation(on, np.ones((2 * reach + 1,) * 2, bool)) if on.any() else on
    rows, cols = on.shape
    r0, c0 = np.floor(v).astype(np.int64), np.floor(u).astype(np.int64)
    keep = (r0 >= 0) & (r0 < rows) & (c0 >= 0) & (c0 < cols)
    keep[keep] = near[r0[keep], c0[keep]]
    keep = np.flatnonzero(keep)[::max(int(np.ceil(np.count_nonzero(keep) / OFFSET_SAMPLE_POINTS)), 1)]
    u, v, weight = u[keep], v[keep], np.where(high[keep], 1.0, -1.0)
    if len(u) == 0 or max_shift_m <= 0:
        return 0.0, 0.0

    def plain_score(u, v, weight, du, dv):  # moving the mask by (du, dv) cells puts p on the cell at p - (du, dv)
        r, c = np.floor(v - dv).astype(np.int64), np.floor(u - du).astype(np.int64)
        inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        return float(weight[inside][on[r[inside], c[inside]]].sum())

    cells = max_shift_m / mask.cell_size
    # The shifts are whole multiples of SHIFT_STEPS_PER_CELL steps, and then the cell at v - dv is
    # floor((floor(S v) - S dv) / S): integers computed once per point, a shift and a look-up in the
    # mask padded by the largest shift per step, instead of float arithmetic per point and shift.
    # The same cell as the float expression unless S v lies within EDGE_STEPS of a whole step (v - dv
    # may then round onto a cell edge): those few points are scored by the float expression. Weights
    # are +-1, so the scores are whole numbers, exact in any order of summation.
    steps = SHIFT_STEPS_PER_CELL
    pad = int(np.ceil(cells)) + 2
    padded = np.zeros((rows + 2 * pad, cols + 2 * pad), bool)
    padded[pad:pad + rows, pad:pad + cols] = on
    padded = padded.ravel()
    su, sv = u * steps, v * steps
    qu, qv = np.floor(su), np.floor(sv)
    near_edge = np.minimum(np.minimum(su - qu, qu + 1 - su), np.minimum(sv - qv, qv + 1 - sv)) <= EDGE_STEPS
    edge = np.flatnonzero(near_edge)
    exact = ~near_edge
    qu, qv = qu[exact].astype(np.int64), qv[exact].astype(np.int64)
    is_high = weight[exact] > 0
    width = cols + 2 * pad
    shift_bits = steps.bit_length() - 1    # floor division by S, a power of two, of integers

    def score(du, dv):
        mu, mv = du * steps, dv * steps
        if mu != np.round(mu) or mv != np.round(mv):   # not on the step grid: the float expression only
            return plain_score(u, v, weight, du, dv)
        flat = ((qv - int(np.round(mv))) >> shift_bits) + pad
        flat *= width
        flat += ((qu - int(np.round(mu))) >> shift_bits) + pad
        hits = padded.take(flat)
        total = 2 * np.count_nonzero(hits & is_high) - np.count_nonzero(hits)
        if len(edge):
            total += plain_score(u[edge], v[edge], weight[edge], du, dv)
        return float(total)

    best, best_score = (0.0, 0.0), score(0.0, 0.0)
    for step, span, centre in ((1.0, cells, (0.0, 0.0)), (FINE_SHIFT_CELLS, 1.0, None)):  # coarse, then fine
        centre = best if centre is None else centre
        offsets = np.arange(-np.floor(span / step), np.floor(span / step) + 1) * step
        for du in centre[0] + offsets:  # a few hundred shifts, each vectorised over the points
            for dv in centre[1] + offsets:
                if max(abs(du), abs(dv)) <= cells + 1e-9:
                    s = score(du, dv)
                    if s > best_score:
                        best, best_score = (float(du), float(dv)), s
    # Cells to map units (the mask may be north-up with a negative row step).
    return (mask.transform.a * best[0] + mask.transform.b * best[1],
            mask.transform.d * best[0] + mask.transform.e * best[1])


def shifted(raster: Raster, dx_m: float, dy_m: float) -> Raster:
    """A copy of the raster moved by (dx_m, dy_m) map units (the array is shared)."""
    out = copy.copy(raster)
    out.transform = Affine.translation(dx_m, dy_m) * raster.transform
    return out


def missed_buildings(cloud: PointCloud, height: np.ndarray, selected: np.ndarray, derived: Raster,
                     min_height_m: float = 2.0, clearance_m: float = 2.0, min_area_m2: float = 20.0,
                     surface: Optional[tuple] = None, roughness_split_m: Optional[float] = None) -> np.ndarray:
    """Bool (N,): points of the buildings a mask missed: regions of the mask derived from the points
    (derive_building_mask) that come no closer than clearance_m to the selected points (closer, they
    are the edge of a mapped building: growth's job) and pass whole-region tests: at least
    min_area_m2, and as smooth as the derived mask asks of a cell (with colour: green regions
    smoother, others rougher, regions without a green point rougher still), judged by the median
    roughness of the whole region, which single noisy points cannot sway."""
    add = np.zeros(len(cloud), bool)
    regions, n_regions = ndimage.label(derived.valid() & (derived.array > 0), structure=np.ones((3, 3), bool))
    if n_regions == 0 or not selected.any():
        return add
    row, col, inside = derived.cell_index(cloud.xyz[:, :2])
    region = np.where(inside, regions[row, col], 0)
    with np.errstate(invalid="ignore"):
        candidates = np.flatnonzero((region > 0) & (height >= min_height_m) & ~selected)
    if len(candidates) == 0:
        return add
    dist, _ = cKDTree(cloud.xyz[selected, :2]).query(cloud.xyz[candidates, :2], distance_upper_bound=clearance_m)
    touching = np.bincount(region[candidates], np.isfinite(dist), minlength=n_regions + 1) > 0
    area = np.bincount(regions.ravel(), minlength=n_regions + 1) * derived.cell_size ** 2
    free = np.flatnonzero(~touching & (area >= min_area_m2))
    candidates = candidates[np.isin(region[candidates], free[free > 0])]
    if len(candidates) == 0:
        return add
    # Roughness over the mapped buildings and the candidates: the limit comes from this cloud's roofs.
    pool = np.concatenate([np.flatnonzero(selected), candidates])
    roughness, green = surface_at(cloud, pool, surface)
    limit = roughness_split(roughness, roughness_split_m)
    roughness, green = roughness[-len(candidates):], green[-len(candidates):] > GREEN_MIN_EXCESS
    order = np.argsort(region[candidates], kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(region[candidates][order]) != 0])
    for members in np.split(order, starts[1:]):  # loop over regions, a handful per tile
        # As derive_building_mask: colour, where it exists, says how rough a region may be.
        share = green[members].mean()
        factor = 1.0 if cloud.rgb is None else (
            GREEN_LIMIT_FACTOR if share > 0.5 else GREY_LIMIT_FACTOR if share < GREY_MAX_GREEN_SHARE
            else OTHER_LIMIT_FACTOR)
        if np.median(roughness[members]) <= factor * limit:
            add[candidates[members]] = True
    return add


def crowns_on_buildings(cloud: PointCloud, cluster_id: np.ndarray, link_m: float = 1.0,
                        min_area_m2: float = CROWN_MIN_AREA_M2, surface: Optional[tuple] = None,
                        roughness_split_m: Optional[float] = None) -> np.ndarray:
    """Bool (N,): points of tree crowns over or beside a building inside its cluster, judged as
    patches: green points of a cluster that is not green as a whole, linked within link_m in plan,
    whose patch covers at least min_area_m2 and is rough as a whole (median roughness above the
    cloud's roof/foliage limit). Stereo colour noise scatters green points singly over a roof; a
    crown is a compact, rough green patch. Green roofs (green clusters) are left alone."""
    crowns = np.zeros(len(cloud), bool)
    clustered = np.flatnonzero(np.asarray(cluster_id) >= 0)
    if len(clustered) == 0 or cloud.rgb is None:
        return crowns
    ids = cluster_id[clustered]
    roughness, green = surface_at(cloud, clustered, surface)
    rough = roughness > roughness_split(roughness, roughness_split_m)
    green = green > GREEN_MIN_EXCESS
    green_share = np.bincount(ids, green) / np.bincount(ids)
    candidates = np.flatnonzero(green & (green_share[ids] <= 0.5))
    if len(candidates) == 0:
        return crowns
    xy = cloud.xyz[clustered[candidates], :2]
    pairs = cKDTree(xy).query_pairs(link_m, output_type="ndarray")
    pairs = pairs[ids[candidates[pairs[:, 0]]] == ids[candidates[pairs[:, 1]]]]  # patches stay in one building
    m = len(candidates)
    _, patch = connected_components(coo_matrix((np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])),
                                               shape=(m, m)), directed=False)
    n = patch.max() + 1
    rough_share = np.bincount(patch, rough[candidates], minlength=n) / np.bincount(patch, minlength=n)
    cells = np.unique(np.c_[patch, np.floor(xy / CROWN_CELL_M).astype(np.int64)], axis=0)  # plan area
    area = np.bincount(cells[:, 0], minlength=n) * CROWN_CELL_M ** 2
    crowns[clustered[candidates]] = ((rough_share > 0.5) & (area >= min_area_m2))[patch]
    return crowns
