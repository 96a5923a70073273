"""Roof boundaries: alpha-shape outlines of point sets, simplified and regularised.

The paper traces each primitive's boundary with an alpha-shape hull (Sampath & Shan 2007) and
regularises it; here the outline keeps courtyards as holes and snaps edges to the building's
dominant directions (and right angles to them) only where an edge already runs close to one.
"""
from __future__ import annotations

from typing import Optional

import numpy as np
from scipy.spatial import Delaunay, cKDTree
from shapely import wkb
from shapely.geometry import MultiLineString, MultiPolygon, Polygon
from shapely.ops import polygonize, unary_union

from ..errors import RoofReconError
from .plan_partition import unique_rows
from .triangulation import points_in_rings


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
    return max(3.0 * float(spacing_m), 0.5)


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
    keep = (area2 > 1e-12) & (radius <= alpha_m)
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


def dominant_direction_deg(polygon: Polygon) -> float:
    """Main direction of a building outline in [0, 90) degrees from the x axis.

    Length-weighted circular mean of edge angles taken modulo 90 degrees (angle x 4), so walls
    at right angles vote for the same direction.
    """
    rings = [np.asarray(polygon.exterior.coords)] + [np.asarray(r.coords) for r in polygon.interiors]
    d = np.concatenate([np.diff(r, axis=0) for r in rings])
    length = np.hypot(d[:, 0], d[:, 1])
    angle = np.arctan2(d[:, 1], d[:, 0])
    theta = np.arctan2(np.sum(length * np.sin(4 * angle)), np.sum(length * np.cos(4 * angle))) / 4.0
    return float(np.degrees(theta) % 90.0)


def _regularize_ring(coords: np.ndarray, direction_deg: float, tolerance_m: float,
                     max_angle_deg: float) -> Optional[np.ndarray]:
    """Snap a simplified ring's edges to the dominant directions; None when it degenerates."""
    pts = coords[:-1] if np.allclose(coords[0], coords[-1]) else coords
    n = len(pts)
    if n < 3:
        return None
    theta = np.radians(direction_deg)
    nxt = np.roll(pts, -1, axis=0)
    d = nxt - pts
    length = np.hypot(d[:, 0], d[:, 1])
    angle = np.arctan2(d[:, 1], d[:, 0])
    # Nearest multiple of 90 degrees from the dominant direction.
    k = np.round((angle - theta) / (np.pi / 2))
    snapped = theta + k * np.pi / 2
    snap = np.abs(angle - snapped) <= np.radians(max_angle_deg)
    if np.sum(length[snap]) < 0.6 * np.sum(length):
        return coords  # mostly curved or free-form: the data does not support right angles
    tolerance_m = 2.0 * tolerance_m  # jogs and corner cuts smaller than this are noise
    direction = np.where(snap, snapped, angle)
    # Short unsnapped edges are mostly corners the alpha shape rounded off: let neighbours meet.
    keep = snap | (length >= 3.0 * tolerance_m)
    if keep.sum() >= 3:
        pts, nxt, length, direction = pts[keep], nxt[keep], length[keep], direction[keep]
    lines = [[np.array([np.cos(a), np.sin(a)]), (pts[i] + nxt[i]) / 2.0, length[i]]
             for i, a in enumerate(direction)]
    # Merge neighbouring parallel edges that are offset by less than the tolerance.
    changed = True
    while changed and len(lines) > 3:
        changed = False
        for i in range(len(lines)):
            j = (i + 1) % len(lines)
            u1, m1, l1 = lines[i]
            u2, m2, l2 = lines[j]
            if abs(u1[0] * u2[1] - u1[1] * u2[0]) < 1e-6 and u1 @ u2 > 0:
                offset = abs(u1[0] * (m2 - m1)[1] - u1[1] * (m2 - m1)[0])
                if offset < tolerance_m or min(l1, l2) < 3.0 * tolerance_m:
                    lines[i] = [u1, (m1 * l1 + m2 * l2) / (l1 + l2), l1 + l2]
                    del lines[j]
                    changed = True
                    break
    out = []
    for i in range(len(lines)):
        u1, m1, _ = lines[i - 1]
        u2, m2, _ = lines[i]
        det = u1[0] * (-u2[1]) - u1[1] * (-u2[0])
        if abs(det) < np.sin(np.radians(10)):
            # Nearly parallel but offset (a jog): step across at the gap between the two edges.
            gap = (m1 + u1 * lines[i - 1][2] / 2.0 + m2 - u2 * lines[i][2] / 2.0) / 2.0
            out.append(m1 + u1 * (u1 @ (gap - m1)))
            out.append(m2 + u2 * (u2 @ (gap - m2)))
            continue
        t = np.linalg.solve(np.array([u1, -u2]).T, m2 - m1)
        out.append(m1 + t[0] * u1)
    ring = np.asarray(out)
    if len(ring) < 3:
        return None
    return np.vstack([ring, ring[:1]])


def regularize_outline(polygon: Polygon, tolerance_m: float, max_angle_deg: float = 15.0,
                       direction_deg: Optional[float] = None) -> Polygon:
    """Simplify (Douglas-Peucker) and snap edges to the dominant building directions.

    An edge within max_angle_deg of the dominant direction or its perpendicular is turned onto
    it; other edges keep their own direction. Falls back to the plain simplification when
    regularising would change the outline by more than a few tolerances.
    """
    if polygon.is_empty or polygon.area <= 0:
        return Polygon()
    simple = polygon.simplify(tolerance_m, preserve_topology=True)
    if simple.is_empty or not isinstance(simple, Polygon):
        return polygon
    if direction_deg is None:
        direction_deg = dominant_direction_deg(simple)
    rings = []
    for ring in [simple.exterior] + list(simple.interiors):
        r = _regularize_ring(np.asarray(ring.coords), direction_deg, tolerance_m, max_angle_deg)
        if r is None:
            if ring is simple.exterior:
                return simple
            continue
        rings.append(r)
    try:
        result = Polygon(rings[0], rings[1:])
    except ValueError:
        return simple
    if not result.is_valid:
        result = result.buffer(0)
    if isinstance(result, MultiPolygon):
        result = max(result.geoms, key=lambda g: g.area)
    if (result.is_empty or not isinstance(result, Polygon)
            or abs(result.area - simple.area) > 0.15 * simple.area
            or result.hausdorff_distance(simple) > 3.0 * tolerance_m):
        return simple
    return result


COURTYARD_MIN_SEEN_SHARE = 0.1


def courtyard_holes(holes, seen_xy: np.ndarray, roof_density_per_m2: float) -> list:
    """The holes of an outline that are courtyards: the cloud sees something other than the roof in
    them (ground, a tree; points of no building), at least COURTYARD_MIN_SEEN_SHARE of the roof's
    point density. A hole where nothing is seen is a void of the stereo matching (shadow, glass, a
    sparse patch), and the roof goes on across it."""
    kept = []
    for ring in holes:  # loop over holes (a few per building)
        seen = int(points_in_rings(seen_xy, [np.asarray(ring.coords)[:-1]]).sum())  # (it boxes them first)
        if seen >= max(3.0, COURTYARD_MIN_SEEN_SHARE * roof_density_per_m2 * Polygon(ring).area):
            kept.append(ring)
    return kept


def roof_outline(xy: np.ndarray, alpha_m: Optional[float] = None, tolerance_m: Optional[float] = None,
                 min_hole_area_m2: float = 10.0, min_part_area_m2: float = 2.0,
                 regularize: bool = True, edge_offset_m: Optional[float] = None,
                 seen_xy: Optional[np.ndarray] = None) -> Polygon | MultiPolygon:
    """Outline of a primitive's or a building's points: alpha shape, simplified, regularised.

    alpha_m defaults to default_alpha_m(point spacing); tolerance_m (simplification and snapping)
    to one point spacing, at least 0.3 m. Holes larger than min_hole_area_m2 (courtyards) stay;
    given seen_xy (the cloud's points of no building near it), only those where something other than
    the roof is seen (courtyard_holes).
    The outermost points sit about half a point spacing inside the real roof edge, so the outline
    is pushed out by edge_offset_m (default: half of sqrt(area per point); 0 keeps it on the points).
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    distinct = _unique_points(xy)
    tri = _triangulation(distinct)  # one triangulation for the spacing and the alpha shape
    spacing = _spacing_from_triangulation(distinct, tri)
    spacing = point_spacing_m(distinct) if spacing is None else spacing
    if alpha_m is None:
        alpha_m = default_alpha_m(spacing)
    if tolerance_m is None:
        tolerance_m = max(spacing, 0.3)
    shape = _alpha_shape(distinct, tri, alpha_m)
    parts = [g for g in getattr(shape, "geoms", [shape]) if not g.is_empty and g.area >= min_part_area_m2]
    out = []
    for part in parts:
        holes = [h for h in part.interiors if Polygon(h).area >= min_hole_area_m2]
        if seen_xy is not None:
            holes = courtyard_holes(holes, seen_xy, len(xy) / max(shape.area, 1e-9))
        part = Polygon(part.exterior, holes)
        if regularize:
            part = regularize_outline(part, tolerance_m)
        offset = edge_offset_m if edge_offset_m is not None else 0.5 * np.sqrt(shape.area / max(len(xy), 1))
        if offset > 0:
            part = part.buffer(offset, join_style=2, mitre_limit=3.0)  # mitre: corners stay square
        if not part.is_empty and part.is_valid and part.area >= min_part_area_m2:
            out.append(part)
    if not out:
        return Polygon()
    if len(out) == 1:
        return out[0]
    merged = unary_union(out)
    return merged if merged.is_valid else merged.buffer(0)

