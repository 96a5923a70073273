"""Roof boundaries: alpha-shape outlines (core.alpha_shape) of point sets, simplified and regularised.

The paper traces each primitive's boundary with an alpha-shape hull (Sampath & Shan 2007) and
regularises it; here the outline keeps courtyards as holes and snaps edges to the building's
dominant directions (and right angles to them) only where an edge already runs close to one.
"""
from __future__ import annotations

from typing import Optional

import numpy as np
from shapely.geometry import MultiPolygon, Polygon
from shapely.ops import unary_union

from ..alpha_shape import alpha_shape_with_spacing
from .triangulation import points_in_rings

# Regularisation of an outline (regularize_outline, _regularize_ring). "_TOLERANCES": multiples of the
# simplification tolerance (about one point spacing).
MIN_SNAPPED_LENGTH_SHARE = 0.6  # right angles only where edges near the dominant directions make this share of a ring
JOG_TOLERANCES = 2.0           # parallel edges offset by less than this are one edge (a jog of noise)
SHORT_EDGE_JOGS = 3.0          # unsnapped edges shorter than this x the jog tolerance are rounded corners
PARALLEL_SINE = 1e-6           # edges whose directions' cross product is below this are parallel
JOG_MAX_ANGLE_DEG = 10.0       # neighbouring edges closer than this to parallel meet by a step, not a corner
MAX_AREA_CHANGE_SHARE = 0.15   # a regularised outline changing the area by more is refused ...
MAX_SHIFT_TOLERANCES = 3.0     # ... and so is one moving its boundary by more (Hausdorff distance)
MIN_TOLERANCE_M = 0.3          # roof_outline's default tolerance: one point spacing, at least this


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
    if np.sum(length[snap]) < MIN_SNAPPED_LENGTH_SHARE * np.sum(length):
        return coords  # mostly curved or free-form: the data does not support right angles
    tolerance_m = JOG_TOLERANCES * tolerance_m  # jogs and corner cuts smaller than this are noise
    direction = np.where(snap, snapped, angle)
    # Short unsnapped edges are mostly corners the alpha shape rounded off: let neighbours meet.
    keep = snap | (length >= SHORT_EDGE_JOGS * tolerance_m)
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
            if abs(u1[0] * u2[1] - u1[1] * u2[0]) < PARALLEL_SINE and u1 @ u2 > 0:
                offset = abs(u1[0] * (m2 - m1)[1] - u1[1] * (m2 - m1)[0])
                if offset < tolerance_m or min(l1, l2) < SHORT_EDGE_JOGS * tolerance_m:
                    lines[i] = [u1, (m1 * l1 + m2 * l2) / (l1 + l2), l1 + l2]
                    del lines[j]
                    changed = True
                    break
    out = []
    for i in range(len(lines)):
        u1, m1, _ = lines[i - 1]
        u2, m2, _ = lines[i]
        det = u1[0] * (-u2[1]) - u1[1] * (-u2[0])
        if abs(det) < np.sin(np.radians(JOG_MAX_ANGLE_DEG)):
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
            or abs(result.area - simple.area) > MAX_AREA_CHANGE_SHARE * simple.area
            or result.hausdorff_distance(simple) > MAX_SHIFT_TOLERANCES * tolerance_m):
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
    shape, spacing = alpha_shape_with_spacing(xy, alpha_m)
    if tolerance_m is None:
        tolerance_m = max(spacing, MIN_TOLERANCE_M)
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

