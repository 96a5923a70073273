"""The paper's pre-processing of roof points (section 5.2): moving-least-squares smoothing and
median filtering against the structured stereo noise, and hole filling where matching failed.

Only roof points should come in. Neighbourhoods are kept to the same cluster and to a height band
around the point, so a lower roof, a wall or the ground next to a roof is never averaged into it.
"""
from __future__ import annotations

import warnings
from typing import Optional, Tuple, Union

import numpy as np
from scipy.spatial import Delaunay, QhullError, cKDTree
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..errors import RoofReconError
from ..parallel import knn_workers, one_blas_thread
from ..progress import NO_PROGRESS, Progress

CHUNK_POINTS = 50_000
# A local fit steeper than this spans a step (a wall, or an eave the matching smeared down): its point
# stays put. Not WALL_SLOPE_DEG (the pitch of a face): the quadratic over radius_m blends the roof with
# what lies beside it, so its slope grows with a step's height over the window. Faces of roofs up to
# 50 degrees never reach it; set to WALL_SLOPE_DEG, benchmark shape accuracy moved by -1.3 to +1.0
# points per scene and 3D IoU by under 0.01 (issue 22): no reason to change it.
STEP_FIT_SLOPE_DEG = 70.0
MLS_RIDGE_SHARE = 1e-3  # ridge regularisation of the fits, times their weight: damps the terms of thin fits


def _neighbours(xyz, radius_m, max_neighbours, cluster_id, height_band_m, start, stop, tree, local):
    """Neighbour indices (c, k) within radius_m in plan, their distances (inf when invalid) and
    a validity mask (same cluster, inside the height band) for points start:stop."""
    k = int(min(max_neighbours, len(xyz)))
    dist, idx = tree.query(local[start:stop, :2], k=k, distance_upper_bound=radius_m, workers=knn_workers())
    dist = dist.reshape(stop - start, k)
    idx = idx.reshape(stop - start, k)
    valid = np.isfinite(dist)
    idx = np.where(valid, idx, start + np.arange(stop - start)[:, None])
    if cluster_id is not None:
        valid &= cluster_id[idx] == cluster_id[start:stop, None]
    if height_band_m is not None:
        valid &= np.abs(local[idx, 2] - local[start:stop, 2][:, None]) <= height_band_m
    return idx, np.where(valid, dist, np.inf), valid


def _polynomial_terms(u, v, order):
    terms = [np.ones_like(u)]
    if order >= 1:
        terms += [u, v]
    if order >= 2:
        terms += [u * u, u * v, v * v]
    return np.stack(terms, axis=-1)


def _solve_positive_definite(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve the (c, m, m) symmetric positive definite systems a x = b by elimination without
    pivoting, vectorised over c: for tiny m this is many times faster than np.linalg.solve's loop."""
    a = a.copy()
    b = b.copy()
    m = a.shape[1]
    for i in range(m):
        factor = a[:, i + 1:, i] / a[:, i, i, None]
        a[:, i + 1:, i:] -= factor[:, :, None] * a[:, None, i, i:]
        b[:, i + 1:] -= factor * b[:, i, None]
    x = np.zeros_like(b)
    for i in range(m - 1, -1, -1):
        x[:, i] = (b[:, i] - np.einsum("cj,cj->c", a[:, i, i + 1:], x[:, i + 1:])) / a[:, i, i]
    return x


def _chunked_neighbours(xyz, radius_m, max_neighbours, cluster_id, height_band_m, origin=None):
    """(start, stop, neighbour indices, distances, valid, local xyz) for chunks of CHUNK_POINTS points:
    their plan neighbours within radius_m in their cluster and height band (none for no points).
    Local coordinates are taken from `origin` (default: the points' mean)."""
    if len(xyz) == 0:
        return
    cluster_id = None if cluster_id is None else np.asarray(cluster_id).reshape(-1)
    local = xyz - (xyz.mean(axis=0) if origin is None else np.asarray(origin, np.float64))
    tree = cKDTree(local[:, :2])  # neighbours in plan: z is what gets filtered
    for start in range(0, len(xyz), CHUNK_POINTS):
        stop = min(start + CHUNK_POINTS, len(xyz))
        idx, dist, valid = _neighbours(xyz, radius_m, max_neighbours, cluster_id, height_band_m,
                                       start, stop, tree, local)
        yield start, stop, idx, dist, valid, local


def moving_least_squares(xyz: np.ndarray, radius_m: float = 1.5, order: int = 2,
                         progress: Progress = NO_PROGRESS, cluster_id: Optional[np.ndarray] = None,
                         height_band_m: Optional[float] = 1.5, max_neighbours: int = 32,
                         origin: Optional[np.ndarray] = None) -> np.ndarray:
    """Smoothed copy of xyz: each point's z moved onto a polynomial z = f(x, y) of `order` fitted by
    Gaussian-weighted least squares to its neighbours within radius_m (at most max_neighbours),
    as PCL's MLS does with a height field. Points with too few neighbours use a lower order.
    `origin` of the local frame (default: the mean): runs of buildings smoothed apart give the
    whole cloud's result to the last bit when they share it."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    if order not in (0, 1, 2):
        raise RoofReconError(f"MLS polynomial order must be 0, 1 or 2, got {order}")
    if not radius_m > 0:
        raise RoofReconError(f"MLS radius must be positive, got {radius_m}")
    out = xyz.copy()
    n = len(xyz)
    for start, stop, idx, dist, valid, local in _chunked_neighbours(xyz, radius_m, max_neighbours, cluster_id,
                                                                   height_band_m, origin):
        weight = np.exp(-(dist / radius_m) ** 2)  # 0 for invalid neighbours (inf distance)
        nb = local[idx]
        centre = local[start:stop]
        u = (nb[..., 0] - centre[:, None, 0]) / radius_m
        v = (nb[..., 1] - centre[:, None, 1]) / radius_m
        dz = nb[..., 2] - centre[:, None, 2]
        shift = np.zeros(stop - start)
        count = valid.sum(axis=1)
        todo = np.ones(stop - start, bool)
        for o in range(order, -1, -1):
            n_terms = (1, 3, 6)[o]
            rows = np.flatnonzero(todo & (count >= n_terms + 1 if o else count >= 1))
            if len(rows) == 0:
                continue
            terms = _polynomial_terms(u[rows], v[rows], o)
            weighted = terms * weight[rows, :, None]
            a = np.matmul(weighted.transpose(0, 2, 1), terms)
            ridge = MLS_RIDGE_SHARE * weight[rows].sum(axis=1)  # damps the non-constant terms of thin fits
            diag = np.arange(1, n_terms)
            a[:, diag, diag] += ridge[:, None]
            b = np.einsum("ckm,ck->cm", weighted, dz[rows])
            coeff = _solve_positive_definite(a, b)
            steep = np.zeros(len(rows), bool)
            if o >= 1:
                steep = np.hypot(coeff[:, 1], coeff[:, 2]) / radius_m > np.tan(np.radians(STEP_FIT_SLOPE_DEG))
            shift[rows] = np.where(steep, 0.0, coeff[:, 0])
            todo[rows] = False
        out[start:stop, 2] += shift
        progress.update(stop / n)
    return out


def median_filter_heights(xyz: np.ndarray, radius_m: float = 1.0, cluster_id: Optional[np.ndarray] = None,
                          height_band_m: Optional[float] = 1.5, max_neighbours: int = 32,
                          progress: Progress = NO_PROGRESS, origin: Optional[np.ndarray] = None) -> np.ndarray:
    """Copy of xyz with each z replaced by the median z of its neighbours within radius_m
    (same cluster and height band): removes the spikes least squares would only spread. `origin`:
    as moving_least_squares'."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    if not radius_m > 0:
        raise RoofReconError(f"Median filter radius must be positive, got {radius_m}")
    out = xyz.copy()
    n = len(xyz)
    for start, stop, idx, _, valid, local in _chunked_neighbours(xyz, radius_m, max_neighbours, cluster_id,
                                                                height_band_m, origin):
        z = np.where(valid, local[idx, 2], np.nan)
        with warnings.catch_warnings():   # a point of a facade may see none of its band among its plan neighbours
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(z, axis=1)
        # more than max_neighbours points stacked in plan (walls seen by the cameras) can crowd a point's
        # own band out of its neighbours: it keeps its height
        med = np.where(np.isfinite(med), med, local[start:stop, 2])
        out[start:stop, 2] = med + (xyz[start:stop, 2] - local[start:stop, 2])
        progress.update(stop / n)
    return out


def fill_holes(xyz: np.ndarray, max_triangle_area_m2: float = 2.0, grid_step_m: float = 0.5,
               cluster_id: Optional[np.ndarray] = None, max_edge_m: float = 6.0,
               return_cluster_id: bool = False,
               progress: Progress = NO_PROGRESS) -> Union[np.ndarray, Tuple[np.ndarray, np.ndarray]]:
    """NEW points (M, 3) filling the holes of each building's roof: the building's points are
    triangulated in plan, and triangles larger than max_triangle_area_m2 get points of a fixed
    grid_step_m grid, their heights interpolated in the triangle. Only holes enclosed by the roof
    are filled: a run of large triangles touching the outline, or any triangle with an edge longer
    than max_edge_m (the gap to a neighbour, a courtyard), is left open."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    if not (max_triangle_area_m2 > 0 and grid_step_m > 0 and max_edge_m > 0):
        raise RoofReconError("Hole filling thresholds and grid step must be positive")
    groups = np.zeros(len(xyz), np.int64) if cluster_id is None else np.asarray(cluster_id).reshape(-1)
    ids = np.unique(groups[groups >= 0])
    order = np.argsort(groups, kind="stable")
    bounds = np.searchsorted(groups[order], np.r_[ids, ids[-1] + 1] if len(ids) else ids)
    parts, part_ids = [np.zeros((0, 3))], [np.zeros(0, np.int32)]
    for i, cid in enumerate(ids):
        members = order[bounds[i]:bounds[i + 1]]
        new = _fill_cluster_holes(xyz[members], max_triangle_area_m2, grid_step_m, max_edge_m)
        parts.append(new)
        part_ids.append(np.full(len(new), cid, np.int32))
        progress.update((i + 1) / len(ids))
    new_xyz = np.concatenate(parts)
    if return_cluster_id:
        return new_xyz, np.concatenate(part_ids)
    return new_xyz


def _fill_cluster_holes(xyz, max_area, step, max_edge):
    empty = np.zeros((0, 3))
    if len(xyz) < 4:
        return empty
    origin = np.floor(xyz[:, :2].min(axis=0) / step) * step  # grid snapped to multiples of step
    xy = xyz[:, :2] - origin
    try:
        tri = Delaunay(xy)
    except (QhullError, ValueError):  # collinear points: nothing to triangulate
        return empty
    s = tri.simplices
    corners = xy[s]                                          # (T, 3, 2)
    edges = np.linalg.norm(corners - np.roll(corners, -1, axis=1), axis=2)
    d1, d2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    area = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    inside = edges.max(axis=1) <= max_edge
    # Large by area, or a sliver whose circumcircle is as empty as a large triangle's: slivers line
    # every void and would otherwise cut a bay of the outline off from the outside.
    with np.errstate(divide="ignore", invalid="ignore"):
        circumradius = edges.prod(axis=1) / (4.0 * area)
    large = inside & ((area > max_area) | (circumradius > np.sqrt(2.0 * max_area)))
    if not large.any():
        return empty
    nbr = tri.neighbors
    opening = np.any((nbr < 0) | ~inside[np.maximum(nbr, 0)], axis=1)
    # Runs of large triangles: a run reaching the outline is a bay of the outline, not a hole.
    t, k = np.nonzero(large[:, None] & (nbr >= 0) & large[np.maximum(nbr, 0)])
    n_tri = len(s)
    graph = coo_matrix((np.ones(len(t), np.int8), (t, nbr[t, k])), shape=(n_tri, n_tri))
    _, run = connected_components(graph, directed=False)
    open_run = np.zeros(run.max() + 1, bool)
    open_run[run[large & opening]] = True
    hole = np.flatnonzero(large & ~open_run[run])
    if len(hole) == 0:
        return empty
    # Grid nodes in each hole triangle's bounding box, kept when inside the triangle.
    lo = np.ceil(corners[hole].min(axis=1) / step).astype(np.int64)
    hi = np.floor(corners[hole].max(axis=1) / step).astype(np.int64)
    size = np.maximum(hi - lo + 1, 0)
    count = size[:, 0] * size[:, 1]
    owner = np.repeat(np.arange(len(hole)), count)
    offset = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    gx = lo[owner, 0] + offset % np.maximum(size[owner, 0], 1)
    gy = lo[owner, 1] + offset // np.maximum(size[owner, 0], 1)
    node = np.stack([gx, gy], axis=1).astype(np.float64) * step
    simplex = hole[owner]
    with one_blas_thread():   # Delaunay.transform: one LU per triangle
        trans = tri.transform[simplex]
    b = np.einsum("nij,nj->ni", trans[:, :2], node - trans[:, 2])
    bary = np.c_[b, 1.0 - b.sum(axis=1)]
    ok = np.all(bary >= -1e-9, axis=1)
    node, bary, simplex = node[ok], bary[ok], simplex[ok]
    _, first = np.unique(np.stack([gx[ok], gy[ok]], axis=1), axis=0, return_index=True)
    node, bary, simplex = node[first], bary[first], simplex[first]
    z = np.einsum("ni,ni->n", bary, xyz[s[simplex], 2])
    # Nodes on top of an existing point add nothing.
    far = cKDTree(xy).query(node, distance_upper_bound=0.5 * step)[0] > 0.5 * step
    return np.c_[node[far] + origin, z[far]]
