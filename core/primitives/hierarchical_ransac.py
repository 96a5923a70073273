"""Multi-cue hierarchical RANSAC for flat and sloped roofs (the paper's section 4.3).

The point pyramid keeps, per 2 x 2 pooling cell, the point of median height; planes are fitted from
the coarsest level down with strict thresholds high up, and a finer point whose parent was fitted and
lies within the distance threshold of that model is taken as fitted, so only the rest is searched.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import List, Optional

import numpy as np
from scipy.spatial import cKDTree

from .multicue_ransac import extract_planes, fit_plane_svd, neighbour_table
from .plane_cleanup import assign_to_best_plane, finish_planes, plan_neighbours
from .parameters import RansacParameters

# A coarse level's points lie 2^l times farther apart, so fewer neighbours span a minimal set and a
# normal there, but at least these.
MIN_SAMPLE_NEIGHBOURS = 8
MIN_NORMAL_NEIGHBOURS = 6


MAX_FAILURES, BETWEEN_FAILURES = 3, 1


def failure_budget(level: int, levels: int) -> int:
    """Candidates rejected in a row before a level stops: the top level (all points) and level 0 (the
    last chance for small faces) allow MAX_FAILURES; a coarse level in between only searches what the
    levels above left and gives up at the first, as level 0 searches it again.

    Giving the top two and level 0 one made the held-out synthetic scenes' planes 1.35x faster than
    level 0 only instead of 1.21x, with the same planes, but lost real roof parts on airborne lidar
    (St Barth: 112 primitives and 75 % of the points fitted instead of 121 and 77 %).
    """
    return MAX_FAILURES if level in (0, levels - 1) else BETWEEN_FAILURES


@dataclass
class PyramidLevel:
    index: np.ndarray    # (N_l,) indices of this level's points into level 0
    parent: np.ndarray   # (N_l,) index of each point's parent on the next coarser level (-1 on top)


@dataclass
class PlaneSegmentation:
    labels: np.ndarray   # (N,) plane index per point, -1 unfitted
    normals: np.ndarray  # (K, 3) unit, z >= 0
    offsets: np.ndarray  # (K,) d of n . p + d = 0
    levels: np.ndarray   # (K,) pyramid level each plane was found on
    timed_out: bool = False


def cell_keys(xy: np.ndarray, cell_m: float) -> np.ndarray:
    """One int64 key per point for its grid cell (row-major; cheaper to sort than index pairs)."""
    ij = np.floor((xy - xy.min(axis=0)) / cell_m).astype(np.int64)
    return ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]


def median_height_pooling(xyz: np.ndarray, cell_size_m: float):
    """Per cell, the index of the point of median height, and each point's cell (= pooled index)."""
    _, cell = np.unique(cell_keys(xyz[:, :2], cell_size_m), return_inverse=True)
    cell = cell.reshape(-1)
    order = np.lexsort((xyz[:, 2], cell))
    counts = np.bincount(cell)
    starts = np.cumsum(counts) - counts
    return order[starts + (counts - 1) // 2], cell


def point_pyramid(xyz: np.ndarray, levels: int, cell_size_m: float, min_points: int = 3) -> List[PyramidLevel]:
    """Level 0 = the given points on their grid of cell_size_m; level l keeps the median-height point
    per 2 x 2 cells of the level below, i.e. per cell of cell_size_m * 2^l.

    A level with fewer than min_points points is not built (small buildings get fewer levels).
    """
    pyramid = [PyramidLevel(np.arange(len(xyz)), np.full(len(xyz), -1))]
    for level in range(1, max(int(levels), 1)):
        below = pyramid[-1]
        keep, cell = median_height_pooling(xyz[below.index], cell_size_m * 2 ** level)
        if len(keep) < min_points or len(keep) == len(below.index):
            break
        below.parent = cell
        pyramid.append(PyramidLevel(below.index[keep], np.full(len(keep), -1)))
    return pyramid


def point_spacing(xy: np.ndarray, cell_m: float = 1.0) -> float:
    """Typical distance between neighbouring points in plan: sqrt(occupied area / points)."""
    if len(xy) < 2:
        return 1.0
    cells = len(np.unique(cell_keys(xy, cell_m)))
    return float(max(np.sqrt(cells * cell_m * cell_m / len(xy)), 1e-3))


def normals_of(xyz: np.ndarray, neighbours: np.ndarray, k: int) -> np.ndarray:
    """Upward normals from the k nearest points (of all points: neighbour_table) of the points that
    have table rows; NaN elsewhere.

    Only the points still to be segmented need normals, which is where the pyramid saves time.
    """
    normals = np.full((len(xyz), 3), np.nan)
    which = np.flatnonzero(neighbours[:, 0] >= 0)
    if len(which) == 0 or len(xyz) < 3:
        return normals
    local = xyz[neighbours[which, :max(k, 3)]]
    local = local - local.mean(axis=1, keepdims=True)
    _, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", local, local))
    n = vec[:, :, 0]
    normals[which] = n * np.where(n[:, 2:3] < 0, -1.0, 1.0)
    return normals


def hierarchical_ransac(xyz: np.ndarray, rgb: Optional[np.ndarray], normals: Optional[np.ndarray],
                        params: RansacParameters, seed: int = 0, weighted: bool = True,
                        levels: Optional[int] = None, slope_range_deg=None,
                        bridge_xy: Optional[np.ndarray] = None) -> PlaneSegmentation:
    """Planes of one building's flat/sloped points, coarse to fine; levels=1 is single-level RANSAC.

    xyz should be local (centred) coordinates. weighted=False gives plain RANSAC (W = 1, no normal
    test). Normals missing are estimated per level from that level's points (coarse levels thus get
    smoother normals), only for the points still to be segmented; given normals are carried along.
    Planes found keep a slope within slope_range_deg (default: 0 to params.max_slope_deg);
    bridge_xy (e.g. the points of a dome on the roof) connect a plane's parts in the connectivity check.
    """
    slope_range_deg = (0.0, params.max_slope_deg) if slope_range_deg is None else slope_range_deg
    rng = np.random.default_rng(seed)
    deadline = time.monotonic() + params.max_seconds_per_building
    levels = params.levels if levels is None else levels
    pyramid = point_pyramid(xyz, levels, params.cell_size_m, params.min_level_points)
    plane_n: List[np.ndarray] = []
    plane_d: List[float] = []
    plane_level: List[int] = []
    labels_above = None
    nrm = normals
    for level in range(len(pyramid) - 1, -1, -1):
        lvl = pyramid[level]
        pts = xyz[lvl.index]
        col = None if rgb is None else rgb[lvl.index]
        labels = np.full(len(pts), -1, np.int64)
        if labels_above is not None:
            labels = propagate_labels(pts, labels_above[lvl.parent], plane_n, plane_d, params.distance_threshold_m)
            refit_planes(pts, labels, plane_n, plane_d)
        # one plan tree per level for the neighbours of the clean-up (none needed on top)
        tree = cKDTree(pts[:, :2]) if plane_n or level == 0 else None
        # a coarse level's points lie 2^l times farther apart: fewer neighbours span a minimal set
        level_params = replace(params, sample_neighbours=max(MIN_SAMPLE_NEIGHBOURS,
                                                             params.sample_neighbours // 2 ** level))
        k_normals = max(MIN_NORMAL_NEIGHBOURS, params.normal_neighbours // 2 ** level)
        estimate = weighted and normals is None  # one k-NN query per point for its normal and minimal sets
        neighbours = neighbour_table(pts, labels < 0,
                                     max(level_params.sample_neighbours, k_normals if estimate else 0))
        nrm = normals[lvl.index] if normals is not None else (
            normals_of(pts, neighbours, k_normals) if weighted else None)
        if plane_n and params.assign_leftovers:  # points next to a plane they fit are not new roofs
            labels = assign_to_best_plane(pts, nrm, labels, np.array(plane_n), np.array(plane_d),
                                          params, weighted, plan_neighbours(pts, which=labels < 0, tree=tree))
        strict = params.coarse_strictness ** level  # strict thresholds high up the pyramid
        ratio = len(pts) / max(len(xyz), 1)
        # a coarse plane needs enough points of its own level to be told from noise; smaller roofs
        # are left to the finer levels
        floor = 3 if level == 0 else params.min_coarse_points
        min_pts = max(floor, int(round(params.min_points * ratio / strict)))
        spacing = point_spacing(pts[:, :2])
        found = extract_planes(pts, nrm, col, labels < 0, level_params, rng, weighted, min_pts,
                               params.max_plane_mse_m2 * strict, params.segmented_ratio,
                               params.component_gap_factor * spacing, deadline,
                               params.max_primitives_per_building - len(plane_n), slope_range_deg, bridge_xy,
                               failure_budget(level, len(pyramid)), neighbours)
        for n, d, members in found:
            labels[members] = len(plane_n)
            plane_n.append(n)
            plane_d.append(d)
            plane_level.append(level)
        labels_above = labels
    gap = params.component_gap_factor * point_spacing(xyz[:, :2])
    labels, plane_n, plane_d, plane_level = finish_planes(xyz, nrm, labels_above, plane_level, params,
                                                          weighted, gap, (0.0, params.max_slope_deg), bridge_xy,
                                                          tree)
    return PlaneSegmentation(labels, plane_n, plane_d, plane_level, time.monotonic() > deadline)


def propagate_labels(pts, parent_labels, plane_n, plane_d, threshold_m: float) -> np.ndarray:
    """A point whose parent was fitted is fitted to the same plane when within the threshold of it."""
    labels = np.full(len(pts), -1, np.int64)
    has = np.flatnonzero(parent_labels >= 0)
    if len(has) == 0:
        return labels
    lab = parent_labels[has]
    n = np.asarray(plane_n)[lab]
    d = np.asarray(plane_d)[lab]
    close = np.abs(np.einsum("ij,ij->i", pts[has], n) + d) < threshold_m
    labels[has[close]] = lab[close]
    return labels


def refit_planes(pts, labels, plane_n, plane_d) -> None:
    """Least-squares refit of every plane on its points of the current level (in place)."""
    for k in range(len(plane_n)):
        members = labels == k
        if members.sum() >= 3:
            plane_n[k], plane_d[k] = fit_plane_svd(pts[members])
