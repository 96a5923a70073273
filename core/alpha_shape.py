"""Alpha shapes of plan points (Sampath & Shan 2007): the concave outline the preparation stage gives
each building cluster and the models stage gives each roof. Shared by both stages, so it sits at the
top of core/ (a stage never imports a later one).
"""
from __future__ import annotations

from typing import Optional, Tuple

import numpy as np
from scipy.spatial import Delaunay, cKDTree
from shapely import wkb
from shapely.geometry import MultiLineString, MultiPolygon, Polygon
from shapely.ops import polygonize, unary_union

from .errors import RoofReconError

ALPHA_SPACINGS = 3.0       # default alpha, in point spacings
MIN_ALPHA_M = 0.5          # ... and at least this
DEGENERATE_AREA2_M2 = 1e-12  # twice a triangle's area below this: collinear corners, no circumradius


def unique_rows(rows: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Index of the first occurrence of each distinct row, rows in lexicographic order, and each row's
    rank: np.unique(axis=0, return_index=True, return_inverse=True) without its slow structured sort."""
    order = np.lexsort(rows.T[::-1])
    new = np.ones(len(rows), bool)
    new[1:] = np.any(rows[order[1:]] != rows[order[:-1]], axis=1)
    inverse = np.empty(len(rows), np.int64)
    inverse[order] = np.cumsum(new) - 1
    return order[new], inverse


def _unique_points(xy: np.ndarray) -> np.ndarray:
    """Distinct (x, y) rows, sorted as np.unique(axis=0) sorts them."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return xy[unique_rows(xy)[0]]


def point_spacing_m(xy: np.ndarray) -> float:
    """Median distance from each point to its nearest neighbour in plan (0 for < 2 points)."""
    xy = _unique_points(xy)
    if len(xy) < 2:
        return 0.0
    # Only distances are used: a tree quicker to build (not balanced) gives the very same ones.
    d, _ = cKDTree(xy, balanced_tree=False, compact_nodes=False).query(xy, k=2)
    return float(np.median(d[:, 1]))


def default_alpha_m(spacing_m: float) -> float:
    """Alpha (largest circumradius of a kept triangle) from the point spacing.

    Three spacings bridge the voids of satellite clouds (a fifth of 0.5 m cells empty) while a
    courtyard a few metres wide still opens up as a hole.
    """
    return max(ALPHA_SPACINGS * float(spacing_m), MIN_ALPHA_M)


def alpha_shape(xy: np.ndarray, alpha_m: float) -> Polygon | MultiPolygon:
    """Union of the Delaunay triangles whose circumradius is at most alpha_m (holes kept)."""
    xy = _unique_points(xy)
    return _alpha_shape(xy, _triangulation(xy), alpha_m)


def _triangulation(xy: np.ndarray) -> Optional[Delaunay]:
    """Delaunay triangulation of distinct points about their mean (well conditioned at UTM offsets);
    None for fewer than 3 points or all collinear."""
    if len(xy) < 3:
        return None
    try:
        return Delaunay(xy - xy.mean(axis=0))
    except Exception:  # all points collinear
        return None


def _spacing_from_triangulation(xy: np.ndarray, tri: Optional[Delaunay]) -> Optional[float]:
    """point_spacing_m of distinct points from their triangulation, whose edges hold every point's
    nearest neighbour (distances from the same coordinates, so the same median); None when a point
    is not a vertex of it."""
    if tri is None:
        return None
    indptr, neighbours = tri.vertex_neighbor_vertices
    count = np.diff(indptr)
    if len(count) != len(xy) or not np.all(count > 0):
        return None
    d = xy[neighbours] - np.repeat(xy, count, axis=0)
    nearest = np.minimum.reduceat(np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]), indptr[:-1])
    return float(np.median(nearest))


def _alpha_shape(xy: np.ndarray, tri: Optional[Delaunay], alpha_m: float) -> Polygon | MultiPolygon:
    """alpha_shape of distinct points xy given their _triangulation."""
    if not alpha_m > 0:
        raise RoofReconError(f"Alpha must be positive, got {alpha_m}")
    if tri is None:
        return Polygon()
    origin = xy.mean(axis=0)
    # Corner coordinates as contiguous columns (x and y of corners a, b, c): the same arithmetic as
    # on (T, 2) rows, without strided passes.
    (xa, xb, xc), (ya, yb, yc) = ([v[tri.simplices[:, k]] for k in range(3)]
                                  for v in (tri.points[:, 0].copy(), tri.points[:, 1].copy()))
    la = np.sqrt((xb - xc) ** 2 + (yb - yc) ** 2)
    lb = np.sqrt((xc - xa) ** 2 + (yc - ya) ** 2)
    lc = np.sqrt((xa - xb) ** 2 + (ya - yb) ** 2)
    area2 = np.abs((xb - xa) * (yc - ya) - (yb - ya) * (xc - xa))
    with np.errstate(divide="ignore", invalid="ignore"):
        radius = la * lb * lc / (2.0 * area2)
    keep = (area2 > DEGENERATE_AREA2_M2) & (radius <= alpha_m)
    if not keep.any():
        return Polygon()
    # Boundary edges: those of a kept triangle whose neighbour across them (opposite vertex k) is not kept.
    across = tri.neighbors[keep]
    side = (across < 0) | ~keep[np.maximum(across, 0)]
    simplices = tri.simplices[keep].astype(np.int64)
    edges = np.stack([simplices[:, [1, 2, 0]][side], simplices[:, [2, 0, 1]][side]], axis=1)
    # Edges as one integer key each (lower vertex first), in the order of their keys.
    n = len(xy)
    single = np.sort(edges.min(axis=1) * n + edges.max(axis=1))
    boundary = np.stack([single // n, single % n], axis=1)
    # Boundary edges of a triangulation meet only at vertices: already noded for polygonize.
    faces = list(polygonize([_segments(xy[boundary])]))
    if not faces:
        return Polygon()
    # polygonize also returns the holes as faces: keep the faces covered by kept triangles.
    reps = np.array([f.representative_point().coords[0] for f in faces]) - origin
    a, b, c = (np.column_stack([x[keep], y[keep]]) for x, y in ((xa, ya), (xb, yb), (xc, yc)))
    inside = [f for f, ok in zip(faces, _in_any_triangle(reps, a, b, c)) if ok]
    shape = unary_union(inside) if inside else Polygon()
    return shape.buffer(0) if not shape.is_valid else shape


def _segments(segments: np.ndarray) -> MultiLineString:
    """(n, 2, 2) segments as one MultiLineString, built from WKB in one call (not one object per segment)."""
    head = np.zeros(1, np.dtype([("order", "u1"), ("type", "<u4"), ("n", "<u4")]))
    head[0] = (1, 5, len(segments))
    body = np.zeros(len(segments), np.dtype([("order", "u1"), ("type", "<u4"), ("n", "<u4"), ("xy", "<f8", (4,))]))
    body["order"], body["type"], body["n"] = 1, 2, 2
    body["xy"] = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    return wkb.loads(head.tobytes() + body.tobytes())


def _in_any_triangle(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Whether each point lies in at least one of the triangles (a, b, c), either orientation."""
    def side(u, v):
        return (v[None, :, 0] - u[None, :, 0]) * (p[:, None, 1] - u[None, :, 1]) - \
            (v[None, :, 1] - u[None, :, 1]) * (p[:, None, 0] - u[None, :, 0])
    s1, s2, s3 = side(a, b), side(b, c), side(c, a)
    inside = ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))
    return inside.any(axis=1)


def alpha_shape_with_spacing(xy: np.ndarray, alpha_m: Optional[float] = None):
    """(alpha_shape, point_spacing_m) of xy from one triangulation; alpha_m defaults to
    default_alpha_m of the spacing."""
    distinct = _unique_points(xy)
    tri = _triangulation(distinct)
    spacing = _spacing_from_triangulation(distinct, tri)
    spacing = point_spacing_m(distinct) if spacing is None else spacing
    if alpha_m is None:
        alpha_m = default_alpha_m(spacing)
    return _alpha_shape(distinct, tri, alpha_m), spacing


__all__ = ["unique_rows", "point_spacing_m", "default_alpha_m", "alpha_shape", "alpha_shape_with_spacing"]
